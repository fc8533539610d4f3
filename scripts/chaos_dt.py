"""Chaos and substep dependence of open-loop displacements (physics audit).

PYTHONPATH=. python scripts/chaos_dt.py --designs 20 --out /tmp/audit/chaos.npz [--factors 1,2,4,8]

For each substep factor k (dt = dt_default / k), every design runs 4 s with two open-loop target
sequences (square wave +-1.4 rad, period 0.4 s, random phase per hinge; random targets from the
policy's 5 angles every 0.1 s) and the fitness quantity d_T (horizontal COM distance from the start
at the end, eco.tasks.locomotion) is recorded. At the factors of --perturb-at (default 1) the same runs are repeated with the soft
nodes' initial velocities perturbed by 1e-9 m/s (random directions): the COM separation over time
and |d_T - d_T'| measure the sensitivity to the initial state.
"""
import argparse
import sys
import time

import numpy as np
import torch

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from energy_audit import vae_designs  # noqa: E402

from eco.sim import SimConfig, build_simulation, control_steps  # noqa: E402

A = 0.04


def sequences(J, periods, seed):
    rng = np.random.default_rng(seed)
    phase = rng.integers(0, 4, J)
    square = np.array([np.where(((p + phase) // 2) % 2 == 0, 1.4, -1.4) for p in range(periods)])
    angles = np.array([-1.4, -0.7, 0.0, 0.7, 1.4])
    rand = angles[rng.integers(0, 5, (periods, J))]
    return {"square": square, "random": rand}


def rollout(sim, seq, perturb=0.0, seed=0):
    sim.reset()
    if perturb:
        v = sim.states[0].v.numpy()
        soft = sim.model.layout.voxel_bone < 0
        d = np.random.default_rng(seed).standard_normal(v.shape)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        v[soft] = (perturb * d[soft]).astype(np.float32)
        sim.states[0].v.assign(v)
    com = [sim.obs.robot_com.double().numpy().copy()]
    for p in range(seq.shape[0]):
        sim.step(torch.as_tensor(seq[p], dtype=torch.float32))
        com.append(sim.obs.robot_com.double().numpy().copy())
    com = np.stack(com, axis=1)  # (R, T+1, 3)
    d_T = np.linalg.norm(com[:, -1, :2] - com[:, 0, :2], axis=1)
    return com, d_T, sim.obs.robot_frozen.numpy().astype(bool)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--designs", type=int, default=20)
    ap.add_argument("--factors", default="1,2,4,8")
    ap.add_argument("--terrain", default="flat")
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--gravity", type=float, default=-9.81)
    ap.add_argument("--out", required=True)
    ap.add_argument("--perturb-at", default="1")
    a = ap.parse_args()
    perturb_at = [int(f) for f in a.perturb_at.split(",") if f]
    torch.set_num_threads(1)
    specs = vae_designs(a.designs, 0)
    base = SimConfig(voxel_size=A, terrain=a.terrain, gravity=a.gravity)
    dt0 = base.substep_dt()
    periods = control_steps(a.seconds, base.control_hz)
    results = {}
    for k in [int(f) for f in a.factors.split(",")]:
        t0 = time.time()
        sim = build_simulation(specs, SimConfig(voxel_size=A, terrain=a.terrain, gravity=a.gravity, dt=dt0 / k), device="cpu")
        seqs = sequences(sim.model.joint_count, periods, 1)
        for name, seq in seqs.items():
            com, d, fr = rollout(sim, seq)
            results[f"d_{name}_k{k}"], results[f"frozen_{name}_k{k}"] = d, fr
            results[f"com_{name}_k{k}"] = com
            if k in perturb_at:
                comp, dp, _ = rollout(sim, seq, perturb=1e-9, seed=7)
                results[f"dp_{name}_k{k}"] = dp
                results[f"sep_{name}_k{k}"] = np.linalg.norm(comp - com, axis=2)  # (R, T+1)
        print(f"k {k} dt {sim.model.dt:.3e} {time.time() - t0:.0f} s", flush=True)
        for name in seqs:
            d = results[f"d_{name}_k{k}"]
            frozen = results[f"frozen_{name}_k{k}"].sum()
            print(f"  {name}: d_T mean {d.mean():.3f} median {np.median(d):.3f} max {d.max():.3f} m; frozen {frozen}", flush=True)
            if f"dp_{name}_k{k}" in results:
                dd = np.abs(results[f"dp_{name}_k{k}"] - d)
                print(f"  {name}: |d_T - d_T(1e-9 perturbed)| median {np.median(dd):.3g} max {dd.max():.3g} m", flush=True)
        np.savez(a.out, **results)


if __name__ == "__main__":
    main()
