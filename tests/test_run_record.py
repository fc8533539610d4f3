"""The best design's record: cut from the population's evaluation rollout, it equals the replay
of the design alone, bit for bit on the CPU (the robots are independent worlds)."""

import numpy as np
import torch

from eco.run.config import load_run_config
from eco.run.generation import record_from_frames, record_replay
from eco.sim import build_simulation
from eco.sim.examples import synthetic_robots


def test_record_cut_from_the_population_equals_the_design_replayed_alone():
    config = load_run_config(None, {"record": {"frame_every": 2}})
    specs = synthetic_robots(3, 16, seed=0, voxel_size=config.voxel_size)
    sim = build_simulation(specs, config.sim, device="cpu")
    sim.reset()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.2, 1.2, size=(5, sim.model.joint_count)).astype(np.float32)
    frames = [sim.obs.voxel_position.clone()]
    for t in range(actions.shape[0]):
        sim.step(torch.as_tensor(actions[t]))
        if (t + 1) % 2 == 0:
            frames.append(sim.obs.voxel_position.clone())
    lay = sim.layout
    k = 1  # the middle robot: rows on both sides belong to other robots
    voxel_rows = slice(int(lay.voxel_offset[k]), int(lay.voxel_offset[k + 1]))
    joint_rows = slice(int(lay.joint_offset[k]), int(lay.joint_offset[k + 1]))
    cut = record_from_frames(specs[k], frames, voxel_rows, config)
    alone = record_replay(specs[k], actions[:, joint_rows], config, "cpu")
    assert cut.keys() == alone.keys()
    assert cut["offset"].shape == (3, specs[k].voxel_coords.shape[0], 3)  # steps 0, 2, 4
    assert np.abs(cut["com"][-1] - cut["com"][0]).max() > 1e-4  # the robot moved
    for key in cut:
        np.testing.assert_array_equal(cut[key], alone[key], err_msg=key)
