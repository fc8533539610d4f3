"""The locomotion reward and fitness that Flat Ground, Upright Locomotion and Potholes share.

Inputs are trajectories sampled at the control rate: the whole-body voxel COM c_t [m], t = 0..T
(index 0 at the start), and d_t = |c_t - c_0| over x and y, the horizontal distance from the start.

- reward_t = max(reward_floor, (d_{t+1} - d_t) / voxel_size) (progress in voxels per step, -0.1
  at the least), or ``still_penalty`` (-10) instead when the COM moved less than
  ``still_threshold`` (1 mm) in that step: a robot that stands still is punished
  (``eco.tasks.progress.ProgressReward``). What "moved" measures is ``still_measure``. "displacement" (default): the
  length of the COM's 3D step, |c_{t+1} - c_t|, which is what the reference's code tests (the norm
  of the COM's step, z included): a robot bouncing in place moves, so it earns its (zero) progress
  rather than the penalty. "progress": the step's horizontal progress |d_{t+1} - d_t|, the
  reward's own quantity: bouncing in place, or circling at a constant distance from the start, is
  still. The magnitude, not the signed progress: the reference's floor of -0.1 is there for steps
  back towards the start, and under a signed test every such step would be "still" (-10) and the
  floor would never apply.
- fitness = d_T, the horizontal distance from the start at the end of the episode
  (``final_distance``) [m].

Upright Locomotion changes both (``eco.tasks.upright``). The reward is computed step by step in
torch on the simulation's device (``eco.tasks.progress``); the fitness once per rollout in numpy
on the host (here).
"""

from __future__ import annotations

import numpy as np


def final_distance(com: np.ndarray) -> np.ndarray:
    """d_T: the horizontal distance [m] of the COM from its start at the episode's end, shape (...)
    for ``com`` (..., T+1, 3) [m]."""
    com = np.asarray(com, dtype=np.float64)
    return np.linalg.norm(com[..., :, :2] - com[..., :1, :2], axis=-1)[..., -1]
