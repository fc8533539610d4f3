"""``eco bench <name> [options]`` (``python -m eco.bench``): run one benchmark and print its figures.

Each benchmark module (listed in ``BENCHMARKS``) exposes ``main(argv) -> int``; its last printed
line is one JSON object with the measured figures.
"""

from __future__ import annotations

import importlib
import sys

BENCHMARKS = {
    "generation": ("eco.bench.generation", "one generation of a run config, wall and CPU time per phase"),
    "morph": ("eco.bench.morph", "body-plan generator and compiler throughput, validity rate per grid size"),
    "sim": ("eco.bench.sim", "batched soft-robot physics: ours vs Newton's VBD and generic stacks"),
    "census": ("eco.bench.census", "diverged fraction of random decoded designs under random targets"),
    "policy": ("eco.policy.bench", "forward / forward+backward time of the paper controllers"),
    "vae": ("eco.genome.bench", "VAE training throughput (designs/s)"),
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in BENCHMARKS:
        if argv and argv[0] not in ("-h", "--help"):
            print(f"eco bench: error: unknown benchmark {argv[0]!r}; choose one of {', '.join(BENCHMARKS)}", file=sys.stderr)
        print("usage: eco bench <name> [options]   (eco bench <name> --help for its options)\n\nbenchmarks:")
        for name, (_, what) in BENCHMARKS.items():
            print(f"  {name:8s} {what}")
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    module = importlib.import_module(BENCHMARKS[argv[0]][0])
    return int(module.main(argv[1:]) or 0)


if __name__ == "__main__":
    sys.exit(main())
