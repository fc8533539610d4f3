"""Upright Locomotion: walk on flat ground with the body held up, few voxels near the ground.

f_t is the fraction of the robot's voxels below ``SimConfig.low_height`` (5 cm) after step t.

- reward_t: the progress reward of ``eco.tasks.locomotion`` minus f_t.
- fitness, ``upright_fitness = continuous`` (default): F = d_T c / (f + c), f the episode's mean
  low-voxel fraction and c = ``upright_scale`` (0.25): continuous in f, bounded by d_T, and
  rewarding lower fractions everywhere. ``reference``: F = d_T / f when f < 0.25 else d_T
  (discontinuous at 0.25 and unbounded as f -> 0; kept for comparison with the reference only).
"""

from __future__ import annotations

import numpy as np

from eco.tasks.base import RewardFn, Task, register
from eco.tasks.config import FitnessConfig
from eco.tasks.locomotion import final_distance


class Upright(Task):
    """Upright Locomotion (see the module docstring)."""

    name = "upright"
    title = "Upright Locomotion"
    terrain = "flat"
    torque_limit = 6.0

    def reward(self, config: FitnessConfig, sim=None) -> RewardFn:
        from eco.tasks.progress import UprightReward  # torch, loaded where a reward is made

        return UprightReward(config)

    def episode_fitness(self, trajectory, config: FitnessConfig) -> np.ndarray:
        if trajectory.low_fraction is None:
            raise ValueError("the upright task needs the per-step low-voxel fraction")
        distance = final_distance(trajectory.com)
        mean_low = np.asarray(trajectory.low_fraction, dtype=np.float64).mean(axis=-1)
        if config.upright_fitness == "reference":
            with np.errstate(divide="ignore"):
                return np.where(mean_low < 0.25, distance / mean_low, distance)
        c = config.upright_scale
        return distance * c / (mean_low + c)


UPRIGHT = register(Upright())
