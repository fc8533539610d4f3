"""``python -m eco.run``: the co-optimisation loop (CMA-ES over latents + PPO on the mixture).

The loop itself is not built yet (issue 6). Until it is, the command checks its arguments and
runs the morphology pipeline on its embedded default (synthetic body plans -> compiler ->
morphological metrics), so that the install path and the command already work end to end.
"""

from __future__ import annotations

import argparse
import sys


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m eco.run", description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu", help="cpu or cuda (default cpu)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--grid", type=int, default=16, help="grid size of the preview body plans (default 16)")
    parser.add_argument("--count", type=int, default=16, help="number of preview body plans (default 16)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.device not in ("cpu", "cuda"):
        print(f"error: --device must be cpu or cuda, not {args.device!r}", file=sys.stderr)
        return 2
    from eco.morph.preview import preview_body_plans

    print("eco: the co-optimisation loop (CMA-ES + PPO) is not built yet (issue 6);")
    print(f"running the morphology pipeline on {args.count} synthetic {args.grid}^3 body plans instead.\n")
    preview_body_plans(count=args.count, grid=args.grid, seed=args.seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
