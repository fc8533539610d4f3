"""CPU cost of each kernel of a substep, free of Python launch overhead (a profiling aid).

    python scripts/kernel_replay.py [--robots 14] [--grid 16] [--voxel-size 0.04] [--dense]

Records the launches of one captured block of substeps (``Simulation._launch_block``), then
times each launch alone, replayed 40 times from its own captured graph (best of 3, process CPU
time), and prints microseconds per substep per kernel. ``eco.bench sim --profile`` on the CPU
times launches on the host, which includes 30-45 us of Python per launch; this does not.
``--dense``: Newton's dense P = M J instead of the block-diagonal product.
"""

from __future__ import annotations

import argparse
import collections
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--robots", type=int, default=14)
    p.add_argument("--grid", type=int, default=16)
    p.add_argument("--voxel-size", type=float, default=0.04)
    p.add_argument("--dense", action="store_true")
    args = p.parse_args()
    import warp as wp

    from eco.run.progress import quiet_warp
    from eco.sim import SimConfig, build_simulation
    from eco.sim.examples import synthetic_robots

    quiet_warp()
    specs = synthetic_robots(args.robots, args.grid, seed=0, voxel_size=args.voxel_size)
    sim = build_simulation(specs, SimConfig(voxel_size=args.voxel_size, block_mass_product=not args.dense))
    for _ in range(2):
        sim.step()
    t0 = time.process_time()
    for _ in range(10):
        sim.step()
    print(f"{sim.model.node_count} nodes, {sim.model.substeps} substeps/period: replayed period "
          f"{1e6 * (time.process_time() - t0) / 10 / sim.model.substeps:.0f} CPU us per substep")
    calls, launch = [], wp.launch

    def record(kernel, *a, **k):
        calls.append((kernel, a, k))
        return launch(kernel, *a, **k)

    wp.launch = record
    try:
        for k in range(sim.model.capture_substeps):
            sim.substep(k)
    finally:
        wp.launch = launch
    per: dict[str, float] = collections.defaultdict(float)
    repeats = 40
    for kernel, a, k in calls:
        with wp.ScopedCapture(device=sim.model.device) as cap:
            for _ in range(repeats):
                launch(kernel, *a, **k)
        wp.capture_launch(cap.graph)
        best = float("inf")
        for _ in range(3):
            t0 = time.process_time()
            wp.capture_launch(cap.graph)
            best = min(best, time.process_time() - t0)
        per[getattr(kernel, "key", str(kernel))] += best / repeats / sim.model.capture_substeps
    total = sum(per.values())
    for name, seconds in sorted(per.items(), key=lambda kv: -kv[1]):
        print(f"  {name[:50]:50s} {1e6 * seconds:8.1f} us/substep {seconds / total:6.1%}")
    print(f"  {'sum':50s} {1e6 * total:8.1f} us/substep")
    return 0


if __name__ == "__main__":
    sys.exit(main())
