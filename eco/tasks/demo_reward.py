"""The demo reward (Eq. 10, ``eco.tasks.demo``) in torch: per step on the simulation's device, and
over a finished trajectory on the host. Equal to the bit to its numpy reference
(``tests/reference_rewards.py``): float64, per-robot sums over joints left to right (``eco.tasks.exact``)."""

from __future__ import annotations

import numpy as np
import torch

from eco.tasks.base import StepView
from eco.tasks.config import DemoRewardConfig
from eco.tasks.exact import F64, joint_table

#: The reward's terms, in Eq. 10's order.
TERMS = ("move", "stand", "height", "act")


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
