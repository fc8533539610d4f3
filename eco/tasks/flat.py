"""Flat Ground: walk as far from the start as possible on the plane z = 0 (6 N m motors).

Reward: the progress reward of ``eco.tasks.locomotion``; fitness d_T, the final horizontal
distance from the start [m].
"""

from __future__ import annotations

import numpy as np

from eco.tasks.base import RewardFn, Task, register
from eco.tasks.config import FitnessConfig
from eco.tasks.locomotion import final_distance


class Flat(Task):
    """Flat Ground (see the module docstring)."""

    name = "flat"
    title = "Flat Ground"
    terrain = "flat"
    torque_limit = 6.0

    def reward(self, config: FitnessConfig, sim=None) -> RewardFn:
        from eco.tasks.progress import ProgressReward  # torch, loaded where a reward is made

        return ProgressReward(config)

    def episode_fitness(self, trajectory, config: FitnessConfig) -> np.ndarray:
        return final_distance(trajectory.com)


FLAT = register(Flat())
