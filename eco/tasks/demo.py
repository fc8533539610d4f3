"""The demo reward (the paper's Eq. 10, Appx. B): the pretraining reward of evo by demo's expert.

r_t = w_move c_move + w_stand c_stand + w_height c_height + w_act c_act with

- c_move = (x_{t+1} - x_t) . d / dt, the torso (root bone) COM velocity along d = +x [m/s];
- c_stand = 1[<u_body, u_world> >= eta_cos], the torso's up axis (its +z) against the world's;
- c_height = 1[h_t >= h_min], h the torso COM height [m] after the step;
- c_act = -||a_t - a_{t-1}||^2 over the robot's target angles [rad^2] (0 at t = 0).

``eco.tasks.demo_reward.DemoReward`` computes it in torch, per step on the simulation's device
(the pretraining's PPO reward, ``eco.run.pretrain``) and, for the pretraining's summaries, over a
finished trajectory on the host (``episode_components``: the same function, step by step). The
weights are an ``eco.tasks.config.DemoRewardConfig`` (the pretraining config's ``reward`` block).
As a task (``Demo``, registered as ``demo`` with the default weights) its episode fitness is the
episode's return, sum_t r_t.
"""

from __future__ import annotations

import numpy as np

from eco.tasks.base import RewardFn, Task, register
from eco.tasks.config import DemoRewardConfig, FitnessConfig


class Demo(Task):
    """The demo reward as a task: flat ground, 6 N m motors, Eq. 10 under ``weights`` per step,
    the episode's return as its fitness."""

    name = "demo"
    title = "Demo reward"
    terrain = "flat"
    torque_limit = 6.0
    fitness_unit = ""  # a return: a sum of the weighted terms of Eq. 10

    def __init__(self, weights: DemoRewardConfig = DemoRewardConfig()):
        self.weights = weights

    def reward(self, config: FitnessConfig | None, sim) -> RewardFn:
        """Eq. 10 under this task's weights for ``sim``'s joints and control period (``config`` unused)."""
        from eco.tasks.demo_reward import DemoReward  # torch, loaded where a reward is made

        return DemoReward(self.weights, sim.model.config.control_period, sim.layout.joint_robot)

    def episode_fitness(self, trajectory, config: FitnessConfig | None = None) -> np.ndarray:
        """The episode's return sum_t r_t of each robot, from ``trajectory.rewards`` (..., T)."""
        if trajectory.rewards is None:
            raise ValueError("the demo task's fitness is the episode's return: the trajectory needs its rewards")
        return np.asarray(trajectory.rewards, dtype=np.float64).sum(axis=-1)


DEMO = register(Demo())
