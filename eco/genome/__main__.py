"""``eco genome train|export|evaluate`` (``python -m eco.genome ...``): the VAE genome's tools.

Each subcommand is also its own module: ``python -m eco.genome.train``, ``.export``, ``.evaluate``.
"""

from __future__ import annotations

import importlib
import sys

#: subcommand -> (module with ``main(argv)``, what it does)
TOOLS = {
    "train": ("eco.genome.train", "train the VAE on synthetic body plans (checkpoints, resume)"),
    "export": ("eco.genome.export", "export a training checkpoint for shipping (fp16 weights + JSON sidecar)"),
    "evaluate": ("eco.genome.evaluate", "quality metrics of a VAE checkpoint on held-out designs"),
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    usage = "usage: eco genome {train,export,evaluate} [options]\n\nsubcommands:\n" + "\n".join(
        f"  {name:<9} {what}" for name, (_, what) in TOOLS.items())
    if not argv or argv[0] in ("-h", "--help"):
        print(usage)
        return 0 if argv else 2
    if argv[0] not in TOOLS:
        print(usage, file=sys.stderr)
        print(f"eco genome: error: unknown subcommand {argv[0]!r}; choose one of {', '.join(TOOLS)}", file=sys.stderr)
        return 2
    return int(importlib.import_module(TOOLS[argv[0]][0]).main(argv[1:]) or 0)


if __name__ == "__main__":
    sys.exit(main())
