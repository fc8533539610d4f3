"""Bit-identity check of the simulator across a code change, on the CPU.

    python scripts/sim_bit_identity.py save DIR        # trajectories of the code on PYTHONPATH / cwd
    python scripts/sim_bit_identity.py compare A B     # np.array_equal of every saved array

To compare two code states: run ``save`` once with each (e.g. ``git archive REV | tar -x -C /tmp/base``
and ``PYTHONPATH=/tmp/base python scripts/sim_bit_identity.py save /tmp/ref``), then ``compare``.
Three cases, 20 control periods each, random hinge targets (seeded): a mix of example robots and
synthetic 16^3 designs with the default config (graph replay); two 4 cm synthetic designs on
potholes with mass-matrix interval 3 launched directly; a chain and a column on the both-ends spring
path without momentum projection, block mass product or tissue damping. Saved per case: voxel
positions (20, V, 3), bone poses (20, B, 7) and every other observation, concatenated. About 1 min.
"""

from __future__ import annotations

import glob
import os
import sys

import numpy as np


def save(out: str) -> None:
    import torch
    import warp as wp

    wp.config.quiet = True
    torch.set_num_threads(1)
    import eco
    from eco.sim import SimConfig, build_simulation
    from eco.sim.examples import a_frame_robot, chain_robot, column_robot, synthetic_robots

    print(f"eco from {os.path.dirname(eco.__file__)}")
    os.makedirs(out, exist_ok=True)
    cases = {
        "mixed": ([chain_robot(), chain_robot(bone_count=3, axes=("z", "y")), a_frame_robot(), column_robot()]
                  + synthetic_robots(3, 16, seed=5), SimConfig(), True),
        "potholes_direct": (synthetic_robots(2, 16, seed=2, voxel_size=0.04),
                            SimConfig(terrain="potholes", voxel_size=0.04, mass_matrix_interval=3,
                                      torque_limit=10.0), False),
        "both_ends_noproj": ([chain_robot(), column_robot()],
                             SimConfig(spring_evaluation="both_ends", momentum_projection=False,
                                       block_mass_product=False, tissue_damping=0.0), True),
    }
    choices = np.array([-1.4, -0.7, 0.0, 0.7, 1.4], np.float32)
    for name, (specs, config, capture) in cases.items():
        sim = build_simulation(specs, config, device="cpu", capture=capture)
        rng = np.random.default_rng(1)
        x, pose, rest = [], [], []
        for _ in range(20):
            sim.step(torch.as_tensor(choices[rng.integers(0, 5, sim.model.joint_count)]))
            o = sim.obs
            x.append(o.voxel_position.numpy().copy())
            pose.append(o.bone_pose.numpy().copy())
            rest.append(np.concatenate([o.joint_angle.numpy(), o.voxel_strain.numpy(), o.robot_com.numpy().ravel(),
                                        o.robot_low_fraction.numpy(), o.voxel_velocity.numpy().ravel(),
                                        o.bone_twist.numpy().ravel()]))
        np.save(f"{out}/{name}_x.npy", np.stack(x))
        np.save(f"{out}/{name}_bq.npy", np.stack(pose))
        np.save(f"{out}/{name}_obs.npy", np.stack(rest))
        print(f"{name}: {sim.model.substeps} substeps of {sim.model.dt:.3g} s, graph {sim.graph is not None}, "
              f"frozen {int(sim.obs.robot_frozen.sum())}, max displacement {float(np.abs(x[-1] - x[0]).max()):.3f} m")


def compare(a: str, b: str) -> bool:
    files = sorted(glob.glob(f"{a}/*.npy"))
    if not files:
        raise SystemExit(f"{a} holds no .npy files: run `save` first")
    ok = True
    for f in files:
        x, y = np.load(f, allow_pickle=False), np.load(os.path.join(b, os.path.basename(f)), allow_pickle=False)
        same = x.shape == y.shape and np.array_equal(x, y, equal_nan=True)
        ok &= same
        print(os.path.basename(f), x.shape, "identical" if same else "DIFFERENT")
    print("ALL IDENTICAL" if ok else "MISMATCH")
    return ok


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "save":
        save(sys.argv[2])
    elif len(sys.argv) == 4 and sys.argv[1] == "compare":
        sys.exit(0 if compare(sys.argv[2], sys.argv[3]) else 1)
    else:
        raise SystemExit(__doc__.split("\n\n")[1])
