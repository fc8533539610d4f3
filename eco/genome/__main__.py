"""``eco genome train|export|evaluate|usage`` (``python -m eco.genome ...``): the VAE genome's tools.

Each subcommand is also its own module: ``python -m eco.genome.train``, ``.export``, ``.evaluate``, ``.usage``.
"""

from __future__ import annotations

import sys

#: subcommand -> (module with ``main(argv)``, what it does)
TOOLS = {
    "train": ("eco.genome.train", "train the VAE on synthetic body plans (checkpoints, resume)"),
    "export": ("eco.genome.export", "export a training checkpoint for shipping (fp16 weights + JSON sidecar)"),
    "evaluate": ("eco.genome.evaluate", "quality metrics of a VAE checkpoint on held-out designs"),
    "usage": ("eco.genome.usage", "how much of its latent space a VAE uses: spread per dimension, active dimensions"),
}


def main(argv: list[str] | None = None) -> int:
    from eco.cli import dispatch

    return dispatch("eco genome", TOOLS, argv)


if __name__ == "__main__":
    sys.exit(main())
