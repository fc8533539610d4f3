"""The structure-aware Featherstone mass-matrix products on CUDA (about 5 min).

Builds the same robots twice on one device, ``SimConfig(block_mass_product=True)`` (P = M J and
H = J^T P one thread per entry from their nonzero terms, ``kernels/articulation.py``) and
``False`` (Newton's dense products, one thread per articulation), and writes one JSON line per
result to ``--out`` as soon as it exists:

- ``equal``: after ``--periods`` control periods with the same random hinge targets, whether node
  positions, bone poses and Featherstone's H are bit for bit equal (on the CPU they are:
  ``tests/test_sim_mass_product.py``; CUDA's FMA contraction is not checked anywhere else);
- ``timing``: captured-graph wall time per substep [us] of each, best of ``--repeats``, interleaved;
- ``profile``: one period launched kernel by kernel under Warp's activity timing, us per substep.

Usage (one H100, repo as cwd; scripts/gpu/check.sh's step mass-matrix): python3 scripts/gpu/mass_matrix.py --out "$OUT/mass_matrix.jsonl"
[--robots 64 --grid 64 --periods 5 --repeats 5]. Expected run time: about 5 minutes (two 64 x 64^3
builds with their CUDA kernel compiles, ~1-2 min each, then a few simulated seconds).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository's eco, not an installed one


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True)
    p.add_argument("--device", default="cuda")
    p.add_argument("--robots", type=int, default=64)
    p.add_argument("--grid", type=int, default=64)
    p.add_argument("--periods", type=int, default=5)
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    import numpy as np
    import torch
    import warp as wp

    from eco.bench.profile import kernel_times, profile_rows
    from eco.sim import SimConfig, build_simulation
    from eco.sim.examples import synthetic_robots

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)

    def emit(record):
        line = json.dumps(record)
        print(line, flush=True)
        with out.open("a") as f:
            f.write(line + "\n")

    wp.config.quiet = True
    specs = synthetic_robots(args.robots, args.grid, seed=0)
    sims = {}
    for structured in (True, False):
        t0 = time.perf_counter()
        sims[structured] = build_simulation(specs, SimConfig(block_mass_product=structured), device=args.device)
        emit({"built": structured, "build_s": time.perf_counter() - t0, "nodes": sims[structured].model.node_count,
              "substeps": sims[structured].model.substeps, "graph": sims[structured].graph is not None,
              "mass_matrix_interval": sims[structured].solver.featherstone.update_mass_matrix_interval})
    rng = np.random.default_rng(0)
    sim = sims[True]
    lo, hi = sim.obs.joint_lower.cpu().numpy(), sim.obs.joint_upper.cpu().numpy()
    targets = [torch.as_tensor(rng.uniform(lo, hi).astype(np.float32), device=sim.actions.device)
               for _ in range(args.periods)]
    for s in sims.values():
        s.reset()
        for t in targets:
            s.step(t)
        wp.synchronize_device(s.model.device)
    a, b = sims[True], sims[False]
    emit({"equal": {"voxel_position": bool(torch.equal(a.obs.voxel_position, b.obs.voxel_position)),
                    "bone_pose": bool(torch.equal(a.obs.bone_pose, b.obs.bone_pose)),
                    "H": bool(np.array_equal(a.solver.featherstone.H.numpy(), b.solver.featherstone.H.numpy())),
                    "max_abs_dx": float((a.obs.voxel_position - b.obs.voxel_position).abs().max())}})
    best = {True: float("inf"), False: float("inf")}
    for _ in range(args.repeats):
        for structured, s in sims.items():
            s.reset()
            wp.synchronize_device(s.model.device)
            t0 = time.perf_counter()
            for t in targets:
                s.step(t)
            wp.synchronize_device(s.model.device)
            best[structured] = min(best[structured], (time.perf_counter() - t0) / (len(targets) * s.model.substeps) * 1e6)
    emit({"timing_us_per_substep": {"structured": best[True], "dense": best[False]}})
    for structured, s in sims.items():
        rows = profile_rows(kernel_times(s.launch_period, s.model.device), s.model.substeps)
        emit({"profile": "structured" if structured else "dense", "rows": rows[:12]})


if __name__ == "__main__":
    main()
