"""Energy audit of the 16^3 physics: energy balance and COM rise of VAE designs under passive, random or square-wave targets.

python scripts/energy_audit.py --designs 8 --seconds 2 --mode passive|random|square [--terrain flat]
Prints per design: max excess E(t)-E(0)-W(t) [J], W at end, E(0), max COM rise, max voxel height.
"""
import argparse
import json
import sys
import time

import numpy as np
import torch

from eco.genome import load_vae, shipped_checkpoint
from eco.morph import compile_robot
from eco.morph.compiler import InvalidDesign
from eco.sim import SimConfig, build_simulation, control_steps
from eco.sim.energy import run_audit

A = 0.04


def vae_designs(count, seed):
    vae = load_vae(shipped_checkpoint())
    rng = np.random.default_rng(seed)
    mean, std = np.asarray(vae.latent_mean, np.float64), np.asarray(vae.latent_std, np.float64)
    specs = []
    while len(specs) < count:
        z = mean + std * rng.standard_normal((16, mean.shape[0]))
        for lab in vae.decode(z):
            s = compile_robot(lab, voxel_size=A)
            if not isinstance(s, InvalidDesign):
                specs.append(s)
    return specs[:count]


def evolved_designs(pattern="/work/main/runs/repro-16/*/seed-*/generations/gen_*.npz"):
    """Valid designs of evolution runs' generation files, best fitness first (labels re-compiled
    at 4 cm; identical label grids once)."""
    import glob
    found = {}
    for f in sorted(glob.glob(pattern)):
        d = np.load(f, allow_pickle=False)  # a run's generation files hold no objects: nothing unpickled
        for lab, ok, fit in zip(d["labels"], d["valid"], d["fitness"]):
            if ok and np.isfinite(fit):
                key = lab.tobytes()
                if key not in found or found[key][0] < fit:
                    found[key] = (float(fit), lab)
    specs = []
    for _fit, lab in sorted(found.values(), key=lambda t: -t[0]):
        s = compile_robot(lab, voxel_size=A)
        if not isinstance(s, InvalidDesign):
            specs.append(s)
    return specs


def example_designs():
    from eco.sim.examples import a_frame_robot, chain_robot, column_robot, demo_robot
    out = [a_frame_robot(voxel_size=A), column_robot(height=6, width=3, voxel_size=A),
           chain_robot(3, 3, 2, 1, ("y", "z"), voxel_size=A)]
    for name in ("quadruped-radial-8dof", "quadruped-bilateral-4dof", "quadruped-bilateral-8dof"):
        out.append(demo_robot(name, grid=16, voxel_size=A))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--designs", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--mode", default="random")
    ap.add_argument("--terrain", default="flat")
    ap.add_argument("--set", action="append", default=[], help="SimConfig field=value")
    ap.add_argument("--json", default=None)
    ap.add_argument("--every", type=int, default=1)
    ap.add_argument("--source", default="vae", help="vae | evolved (the repro-16 sweep's best) | examples")
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    specs = {"vae": lambda: vae_designs(a.designs, a.seed), "evolved": evolved_designs, "examples": example_designs}[a.source]()
    if a.source != "vae":
        specs = specs[: a.designs]
    kw = {}
    for s in a.set:
        k, v = s.split("=")
        kw[k] = None if v == "None" else (float(v) if k not in ("mass_matrix_interval",) else int(v))
    cfg = SimConfig(voxel_size=A, terrain=a.terrain, **kw)
    sim = build_simulation(specs, cfg, device="cpu", capture=False)
    J = sim.model.joint_count
    rng = np.random.default_rng(a.seed + 1000)
    periods = control_steps(a.seconds, cfg.control_hz)
    angles = np.array([-1.4, -0.7, 0.0, 0.7, 1.4])
    if a.mode == "passive":
        seq = np.zeros((periods, J))
    elif a.mode == "random":
        seq = angles[rng.integers(0, 5, (periods, J))]
    elif a.mode == "square":
        phase = rng.integers(0, 2, J)
        seq = np.array([np.where(((p // 2) + phase) % 2 == 0, 1.4, -1.4) for p in range(periods)])
    t0 = time.time()
    res = run_audit(sim, lambda p: seq[p], periods, record_every=a.every)
    lay = sim.model.layout
    ex = res.excess
    out = []
    e0 = res.energy[0]
    for r in range(sim.model.robot_count):
        m = lay.voxel_mass[lay.voxel_robot == r].sum()
        k = int(np.argmax(ex[:, r]))
        rec = dict(robot=r, voxels=int((lay.voxel_robot == r).sum()), mass=float(m), joints=int((lay.joint_robot == r).sum()),
                   max_excess=float(ex[k, r]), t_max=float(res.time[k]), min_excess=float(ex[:, r].min()),
                   excess_end=float(ex[-1, r]), work_end=float(res.work[-1, r]),
                   work_max=float(res.work[:, r].max()), dE_end=float(res.energy[-1, r] - e0[r]),
                   com_rise=float(res.com_z[:, r].max() - res.com_z[0, r]),
                   lift_bound=float((res.work[:, r].max() + max(0, 0)) / (m * 9.81)),
                   frozen=bool(res.frozen[r]), e0=float(e0[r]))
        out.append(rec)
        print(json.dumps(rec))
    print("SUMMARY max_excess %.4g  min_excess %.4g  max_work %.4g" % (max(o["max_excess"] for o in out),
          min(o["min_excess"] for o in out), max(o["work_max"] for o in out)))
    print(f"seconds {time.time() - t0:.1f} dt {sim.model.dt:.3e} substeps {sim.model.substeps}", file=sys.stderr)
    if a.json:
        np.savez(a.json, time=res.time, energy=res.energy, work=res.work, com_z=res.com_z,
                 kinetic=np.stack([p.kinetic for p in res.parts]), gravity=np.stack([p.gravity for p in res.parts]),
                 elastic=np.stack([p.elastic for p in res.parts]), contact=np.stack([p.contact for p in res.parts]),
                 limit=np.stack([p.limit for p in res.parts]))
    return out


if __name__ == "__main__":
    main()
