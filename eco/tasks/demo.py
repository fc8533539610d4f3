"""The demo reward (the paper's Eq. 10, Appx. B): the pretraining reward of evo by demo's expert.

r_t = w_move c_move + w_stand c_stand + w_height c_height + w_act c_act with

- c_move = (x_{t+1} - x_t) . d / dt, the torso (root bone) COM velocity along d = +x [m/s];
- c_stand = 1[<u_body, u_world> >= eta_cos], the torso's up axis (its +z) against the world's;
- c_height = 1[h_t >= h_min], h the torso COM height [m] after the step;
- c_act = -||a_t - a_{t-1}||^2 over the robot's target angles [rad^2] (0 at t = 0).

``DemoReward`` computes it per step in torch on the simulation's device (the pretraining's PPO
reward, ``eco.run.pretrain``) and, for the pretraining's summaries, over a finished trajectory on
the host (``episode_components``: the same function, step by step). The weights are a
``DemoRewardConfig`` (the pretraining config's ``reward`` block). As a task (``Demo``, registered as
``demo`` with the default weights) its episode fitness is the episode's return, sum_t r_t.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from eco.tasks.base import RewardFn, StepView, Task, register
from eco.tasks.config import FitnessConfig
from eco.tasks.exact import F64, joint_table

#: The reward's terms, in Eq. 10's order.
TERMS = ("move", "stand", "height", "act")


@dataclasses.dataclass(frozen=True)
class DemoRewardConfig:
    """Weights and thresholds of the demo reward (Eq. 10; see ``eco.tasks.demo``)."""

    move: float = 1.0
    """w_move: weight of the torso's forward velocity [1 / (m/s)] (the paper fixes it at 1)."""
    stand: float = 0.005
    """w_stand: weight of the uprightness indicator (the paper's sweep: 0.005, 0.01, 0.02)."""
    height: float = 0.005
    """w_height: weight of the height indicator (the paper's sweep: 0.005, 0.01, 0.02)."""
    act: float = 1e-4
    """w_act: weight of the action-smoothness penalty -||a_t - a_{t-1}||^2 [1/rad^2] (the paper's
    sweep: 1e-4, 5e-4)."""
    eta_cos: float = 0.9
    """cos of the largest torso tilt still counted as upright (0.9: about 26 degrees). The paper
    gives no value."""
    h_min: float = 0.15
    """Lowest torso COM height still counted as standing [m] (the paper's default, 0.75 of the
    demos' 0.20 m start). Used as given, whatever the voxel size."""

    def __post_init__(self) -> None:
        if not -1.0 <= self.eta_cos <= 1.0:
            raise ValueError(f"reward.eta_cos must be a cosine in [-1, 1], got {self.eta_cos}")


def up_z(quat_xyzw: torch.Tensor) -> torch.Tensor:
    """The world z component of the body's +z axis, <u_body, z>, for quaternions (..., 4) xyzw: (...)."""
    x, y = quat_xyzw[..., 0], quat_xyzw[..., 1]
    return 1 - 2 * (x * x + y * y)  # the third column of the rotation matrix, its z entry


def upright(root_pose: torch.Tensor, eta_cos: float) -> torch.Tensor:
    """The paper's uprightness test per pose, <u_body, z> >= eta_cos: (..., 7) poses (COM [m],
    xyzw quaternion) -> (...) bool."""
    return up_z(root_pose[..., 3:7]) >= eta_cos


class DemoReward:
    """The demo reward (Eq. 10) in torch: w_move c_move + w_stand c_stand + w_height c_height +
    w_act c_act. Returns (R,) float64.

    ``weights`` a ``DemoRewardConfig``; ``period`` the control step [s]; ``joint_robot`` (J,) the
    robot of each joint (contiguous per robot, ascending; numpy or a tensor, best on the
    simulation's device). Its only history, the previous step's target angles, comes in the
    ``StepView``.
    """

    def __init__(self, weights: DemoRewardConfig, period: float, joint_robot):
        self.weights, self.period = weights, float(period)
        self.table = joint_table(torch.as_tensor(joint_robot))  # (R', J_max), built once

    def components(self, view: StepView) -> dict[str, torch.Tensor]:
        """The unweighted components c (R,) float64 of the step, by term name (``TERMS``).
        ``view`` needs ``root_before``, ``root_after``, ``angles`` and ``previous_angles``; the
        action change is formed in the angles' own precision, then widened to float64."""
        w = self.weights
        root = view.root_after
        if view.previous_angles is None:
            change = torch.zeros_like(view.angles, dtype=F64)
        else:
            change = (view.angles - view.previous_angles).to(F64)
        robots = root.shape[0]
        if self.table.device != change.device:
            self.table = self.table.to(change.device)
        squares = torch.cat([change * change, change.new_zeros(1)])[self.table]  # (R', J_max), zero padded
        act = torch.zeros(squares.shape[0], dtype=F64, device=change.device)
        for k in range(squares.shape[1]):  # from 0, left to right in joint order, as bincount adds
            act = act + squares[:, k]
        if act.shape[0] < robots:  # the last robots have no joints
            act = torch.cat([act, act.new_zeros(robots - act.shape[0])])
        return {
            "move": (root[:, 0] - view.root_before[:, 0]) / self.period,
            "stand": upright(root, w.eta_cos).to(F64),
            "height": (root[:, 2] >= w.h_min).to(F64),
            "act": -act,
        }

    def __call__(self, view: StepView) -> torch.Tensor:
        w, c = self.weights, self.components(view)
        return w.move * c["move"] + w.stand * c["stand"] + w.height * c["height"] + w.act * c["act"]

    def episode_components(self, root_pose: np.ndarray, angles: np.ndarray) -> dict[str, np.ndarray]:
        """The components c (R, T) float64 of a finished trajectory on the host, by term name:
        ``root_pose`` (R, T+1, 7) the torso's COM [m] and xyzw quaternion after each step (index
        0 at the start), ``angles`` (T, J) the target angles [rad] of each step (float32 or
        float64: the action change is formed in that precision). Step by step, as ``components``."""
        root = torch.as_tensor(np.asarray(root_pose, dtype=np.float64))
        angles = torch.as_tensor(np.asarray(angles))
        steps = angles.shape[0]
        out: dict[str, list[torch.Tensor]] = {name: [] for name in TERMS}
        for t in range(steps):
            view = StepView(com_start=None, com_before=None, com_after=None, root_before=root[:, t],
                            root_after=root[:, t + 1], low_fraction=None, angles=angles[t],
                            previous_angles=angles[t - 1] if t > 0 else None, step=t)
            for name, value in self.components(view).items():
                out[name].append(value)
        robots = root.shape[0]
        return {name: torch.stack(v, dim=1).numpy() if v else np.zeros((robots, 0)) for name, v in out.items()}


def weighted_terms(components: dict[str, np.ndarray], weights: DemoRewardConfig) -> dict[str, np.ndarray]:
    """w_k c_k per term, each of the components' shape."""
    return {name: getattr(weights, name) * components[name] for name in TERMS}


class Demo(Task):
    """The demo reward as a task: flat ground, 6 N m motors, Eq. 10 under ``weights`` per step,
    the episode's return as its fitness."""

    name = "demo"
    title = "Demo reward"
    terrain = "flat"
    torque_limit = 6.0

    def __init__(self, weights: DemoRewardConfig = DemoRewardConfig()):
        self.weights = weights

    def reward(self, config: FitnessConfig | None, sim) -> RewardFn:
        """Eq. 10 under this task's weights for ``sim``'s joints and control period (``config`` unused)."""
        return DemoReward(self.weights, 1.0 / sim.config.control_hz, sim.layout.joint_robot)

    def episode_fitness(self, trajectory, config: FitnessConfig | None = None) -> np.ndarray:
        """The episode's return sum_t r_t of each robot, from ``trajectory.rewards`` (..., T)."""
        if trajectory.rewards is None:
            raise ValueError("the demo task's fitness is the episode's return: the trajectory needs its rewards")
        return np.asarray(trajectory.rewards, dtype=np.float64).sum(axis=-1)


DEMO = register(Demo())
