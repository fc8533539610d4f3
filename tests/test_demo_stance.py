"""The paper's three quadruped demos stand at zero action (CPU physics).

The pretraining reward (eco.tasks.demo, the paper's Eq. 10) pays for a torso COM above
h_min = 0.15 m and a torso up axis within eta_cos of the world's. A demo that sinks or tips over
at zero action never earns those terms. Each demo starts at 0.20 m (0.22 m at 16^3), rests on
soft-covered feet, and its joints hold a few kilograms against the 6 N m motors (PD gain 10 N m
/ rad): it must settle within 2 cm of its start height, stay above h_min and upright.

The run config gives a G^3 design the voxel size 0.64 m / G, so the body has its 64^3 physical
size at 16^3 and 32^3 too; 64^3 is too slow for a test (minutes on the CPU).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from eco.morph import QUADRUPED_DEMOS, compile_robot, demo_design
from eco.run.config import load_run_config
from eco.sim import build_simulation
from eco.tasks.config import DemoRewardConfig
from eco.tasks.demo_reward import up_z

SECONDS = 3.0


@pytest.mark.parametrize("grid", [16, 32])
def test_quadruped_demos_stand_at_zero_action(grid):
    config = load_run_config(None, {"grid": grid})
    assert config.sim.voxel_size == pytest.approx(0.64 / grid)
    specs = [compile_robot(demo_design(name, grid), voxel_size=config.voxel_size) for name in QUADRUPED_DEMOS]
    sim = build_simulation(specs, config.sim, device="cpu")
    sim.reset()
    root = sim.layout.root_bone
    weights = DemoRewardConfig()
    zero = torch.zeros(sim.model.joint_count)
    poses = [sim.obs.bone_pose[root].double().numpy().copy()]
    for _ in range(int(round(SECONDS * config.sim.control_hz))):
        sim.step(zero)
        poses.append(sim.obs.bone_pose[root].double().numpy().copy())
    poses = np.stack(poses)  # (T + 1, 3 robots, 7)
    height, up = poses[:, :, 2], up_z(torch.from_numpy(poses[:, :, 3:7])).numpy()
    start, end = height[0], height[-1]
    assert not sim.obs.robot_frozen.any()
    for r, name in enumerate(QUADRUPED_DEMOS):
        detail = f"{name} at {grid}^3: start {start[r]:.3f} m, end {end[r]:.3f} m, lowest {height[:, r].min():.3f} m"
        # h_min is 0.75 of the start height at 32^3 (0.68 at 16^3 for the bilateral demos)
        assert start[r] == pytest.approx(0.22 if (grid == 16 and r > 0) else 0.20, abs=0.003), detail
        assert height[:, r].min() >= weights.h_min, detail
        assert start[r] - end[r] < 0.02, detail  # soft feet and tissue settle by about 1 cm
        assert abs(height[-10:, r].max() - height[-10:, r].min()) < 0.005, detail  # at rest in the last second
        assert up[:, r].min() >= weights.eta_cos, f"{detail}; lowest up-cosine {up[:, r].min():.3f}"
