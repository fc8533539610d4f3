"""``eco genome train|export|evaluate|usage|probe`` (``python -m eco.genome ...``): the VAE genome's tools.

Each subcommand is the ``main(argv)`` of its module (``TOOLS``).
"""

from __future__ import annotations

import sys

#: subcommand -> (module with ``main(argv)``, what it does)
TOOLS = {
    "train": ("eco.genome.train", "train the VAE on synthetic body plans (checkpoints, resume)"),
    "export": ("eco.genome.export", "export a training checkpoint for shipping (fp16 weights + JSON sidecar)"),
    "evaluate": ("eco.genome.evaluate", "quality metrics of a VAE checkpoint on held-out designs"),
    "usage": ("eco.genome.usage", "how much of its latent space a VAE uses: spread per dimension, active dimensions"),
    "probe": ("eco.genome.probe", "capacity probe: how well a VAE config fits a fixed set of designs"),
}


def main(argv: list[str] | None = None) -> int:
    from eco.cli import dispatch

    return dispatch("eco genome", TOOLS, argv)


if __name__ == "__main__":
    sys.exit(main())
