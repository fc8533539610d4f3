"""``python -m eco.bench morph``: body-plan generator and compiler throughput, validity per grid.

Runs on the calling process's one thread (numpy/scipy here are single-threaded; BLAS threads are
capped at 1 before numpy loads). Prints a table and, last, one JSON object with the figures.
"""

from __future__ import annotations

import collections
import json
import os
import platform
import time

from eco import cli


def main(argv: list[str] | None = None) -> int:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    parser = cli.parser("bench morph", __doc__.splitlines()[0])
    parser.add_argument("--grids", type=int, nargs="+", default=[16, 32, 64], help="grid sizes (default 16 32 64)")
    parser.add_argument("--designs", type=int, default=1000, help="designs per grid for the compiler (default 1000)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    from eco.morph import compile_robot, generate_body_plans

    results = {"machine": f"{platform.machine()} {platform.processor() or ''}".strip(), "cpu_count": os.cpu_count()}
    print(f"{'grid':>5} {'generate/s':>11} {'compile/s':>10} {'valid':>7}  rejected by rule")
    for grid in args.grids:
        start = time.perf_counter()
        plans = generate_body_plans(args.designs, grid, args.seed)
        generate_rate = args.designs / (time.perf_counter() - start)
        start = time.perf_counter()
        outcomes = [compile_robot(p) for p in plans]
        compile_rate = args.designs / (time.perf_counter() - start)
        reasons = collections.Counter(o.reason.value for o in outcomes if not o)
        valid = sum(1 for o in outcomes if o) / args.designs
        print(f"{grid:5d} {generate_rate:11.1f} {compile_rate:10.1f} {valid:7.3f}  {dict(reasons)}")
        results[f"grid{grid}"] = {
            "designs": args.designs,
            "generate_per_s": round(generate_rate, 1),
            "compile_per_s": round(compile_rate, 1),
            "valid_fraction": round(valid, 4),
            "rejected": dict(reasons),
        }
    print(json.dumps(results))
    return 0
