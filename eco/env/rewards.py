"""Per-step rewards in torch, on the simulation's device: twins of the numpy reward functions.

``PopulationEnv`` calls a reward function once per control step with a ``StepView`` (the state
before and after the step, float64) and stores what it returns as that step's reward. Two are
here, each equal to the bit to its numpy original applied to the finished trajectory
(``tests/test_env_population.py``):

- ``TaskReward``: ``eco.evo.step_rewards`` (the task's progress reward, every ``still_measure``
  and the Upright low-voxel term); ``eco.evo`` keeps the episode fitness.
- ``DemoReward``: ``eco.run.pretrain.reward.demo_rewards`` (the pretraining reward, Eq. 10), whose
  action-smoothness term needs the previous step's target angles (the view carries them).

Bit equality: the arithmetic is float64, in the numpy functions' order. Norms of 2- and 3-vectors
are written out as ``sqrt((x0*x0 + x1*x1) + x2*x2)``: this is the sum ``np.linalg.norm`` forms
(numpy adds fewer than 8 terms left to right). The square root is ``exact_sqrt``: torch's own
float64 ``sqrt`` (and ``linalg.vector_norm``) on the CPU is off by one ulp on about 1% of inputs
(torch 2.13, AVX2; numpy's and libm's are correctly rounded), so its result is corrected exactly.
Per-robot sums over joints (numpy's ``bincount``, left to right in joint order) are formed the
same way: joints of a robot are gathered into a (R, J_max) table padded with zeros and summed
column by column (x + 0.0 == x exactly).
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import torch

from eco.tasks import FitnessConfig

F64 = torch.float64


@dataclasses.dataclass(frozen=True)
class StepView:
    """One control step of R robots as a reward function sees it (all on the simulation's device).

    ``com_start`` (R, 3) the whole-body COM at the episode's start [m]; ``com_before``,
    ``com_after`` (R, 3) before and after the step [m]; ``root_before``, ``root_after`` (R, 7) the
    root bone's COM [m] and xyzw quaternion; ``low_fraction`` (R,) the fraction of voxels below
    the low height after the step [-] (all float64, converted from the simulator's float32);
    ``angles`` (J,) float32 the step's target angles [rad]; ``previous_angles`` (J,) float32 the
    previous step's, None at the episode's first step; ``step`` the step's index t (0-based).
    """

    com_start: torch.Tensor
    com_before: torch.Tensor
    com_after: torch.Tensor
    root_before: torch.Tensor
    root_after: torch.Tensor
    low_fraction: torch.Tensor
    angles: torch.Tensor
    previous_angles: torch.Tensor | None
    step: int


RewardFn = Callable[[StepView], torch.Tensor]
"""A per-step reward: ``StepView`` -> (R,) float64 rewards of the step."""


def _split(a: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Veltkamp's split of float64 ``a`` into two 26-bit halves, ``hi + lo == a`` exactly."""
    c = 134217729.0 * a  # 2**27 + 1
    hi = c - (c - a)
    return hi, a - hi


def _square_error(y: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    """``y * y - p`` exactly, where ``p = y * y`` rounded (Dekker's product, no FMA needed)."""
    hi, lo = _split(y)
    return ((hi * hi - p) + 2.0 * (hi * lo)) + lo * lo


def _above_midpoint(x: torch.Tensor, y: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Whether sqrt(x) > y + u / 2 (u > 0 the gap from y to its upper neighbour), decided exactly.

    x - (y + u/2)^2 = (x - p) - e - y u - u^2 / 4 with y^2 = p + e exact; every term is an
    integer multiple of u^2 / 4 below 2^57 of them (y is within an ulp of sqrt(x), so x - p is
    exact), so the sum is formed exactly in int64."""
    p = y * y
    e = _square_error(y, p)
    scale = lambda v: (((v / u) / u) * 4.0).to(torch.int64)  # exact: powers of two, integer results
    n = scale(x - p) - scale(e) - ((y / u) * 4.0).to(torch.int64) - 1
    return n > 0


def exact_sqrt(x: torch.Tensor) -> torch.Tensor:
    """The correctly rounded square root of float64 ``x`` >= 0 (what numpy and libm return).

    torch's float64 ``sqrt`` on the CPU is not always correctly rounded (this build's vectorised
    kernel is off by one ulp on about 1% of inputs), so its result y is corrected by one exact
    test against each neighbouring midpoint (``_above_midpoint``). Inputs below 1e-280 (where u^2
    would underflow) or above 1e280, inf and NaN keep torch's result; there exact equality is not
    claimed. Same shape."""
    y = torch.sqrt(x)
    inf = torch.full_like(y, float("inf"))
    up, down = torch.nextafter(y, inf), torch.nextafter(y, -inf)
    safe = (x > 1e-280) & (x < 1e280)
    one = torch.ones_like(y)
    gap_up = torch.where(safe, up - y, one)
    gap_down = torch.where(safe, y - down, one)
    down_safe = torch.where(safe, down, one)
    round_up = safe & _above_midpoint(x, y, gap_up)
    round_down = safe & ~_above_midpoint(x, down_safe, gap_down)
    return torch.where(round_up, up, torch.where(round_down, down, y))


def norm_rows(x: torch.Tensor) -> torch.Tensor:
    """Euclidean norm over the last axis (2 or 3 entries) as ``np.linalg.norm`` forms it: squares
    summed left to right, correctly rounded square root (``exact_sqrt``): (..., k) -> (...)."""
    total = x[..., 0] * x[..., 0]
    for i in range(1, x.shape[-1]):
        total = total + x[..., i] * x[..., i]
    return exact_sqrt(total)


def horizontal_distance(com: torch.Tensor, start: torch.Tensor) -> torch.Tensor:
    """Horizontal distance [m] of ``com`` (R, 3) from ``start`` (R, 3), float64: (R,)."""
    return norm_rows(com[..., :2] - start[..., :2])


class TaskReward:
    """The task's per-step reward (``eco.evo.step_rewards``, see ``eco.evo.fitness``) in torch:
    max(floor, (d_{t+1} - d_t) / voxel_size), the still penalty where the COM moved less than the
    threshold, minus the step's low-voxel fraction on Upright. Returns (R,) float64."""

    def __init__(self, config: FitnessConfig):
        if config.still_measure not in ("displacement", "progress"):
            raise ValueError(f"still_measure must be displacement or progress, got {config.still_measure!r}")
        self.config = config

    def __call__(self, view: StepView) -> torch.Tensor:
        c = self.config
        step_progress = horizontal_distance(view.com_after, view.com_start) - horizontal_distance(view.com_before, view.com_start)
        progress = torch.clamp_min(step_progress / c.voxel_size, c.reward_floor)  # np.maximum, NaN kept
        if c.still_measure == "progress":
            moved = step_progress.abs()
        else:
            moved = norm_rows(view.com_after - view.com_before)
        reward = torch.where(moved < c.still_threshold, c.still_penalty, progress)
        if c.task == "upright":
            reward = reward - view.low_fraction
        return reward


def joint_table(joint_robot: torch.Tensor) -> torch.Tensor:
    """The robots' joints as a (R, J_max) table of joint indices in joint order, padded with J
    (one past the last joint: gather from a vector with a trailing 0 to pad with zeros).
    ``joint_robot`` (J,) integer, each robot's joints contiguous and the robots in ascending
    order (the simulation's layout); R = its largest entry + 1."""
    joint_robot = joint_robot.to(torch.int64)
    joints = joint_robot.shape[0]
    if joints and bool((joint_robot[1:] < joint_robot[:-1]).any()):
        raise ValueError("joint_robot must list each robot's joints contiguously, robots in ascending order")
    if joints == 0:
        return torch.zeros(0, 1, dtype=torch.int64, device=joint_robot.device)
    count = torch.bincount(joint_robot)
    start = torch.cumsum(count, 0) - count
    column = torch.arange(int(count.max()), device=joint_robot.device)
    index = start[:, None] + column[None, :]
    return torch.where(column[None, :] < count[:, None], index, joints)


class DemoReward:
    """The pretraining reward (Eq. 10, ``eco.run.pretrain.reward.demo_rewards``) in torch:
    w_move c_move + w_stand c_stand + w_height c_height + w_act c_act. Returns (R,) float64.

    ``weights`` a ``eco.run.pretrain.config.DemoReward``; ``period`` the control step [s];
    ``joint_robot`` (J,) the robot of each joint (contiguous per robot, ascending; numpy or a
    tensor, best on the simulation's device). Its only history, the previous step's target
    angles, comes in the ``StepView``.
    """

    def __init__(self, weights, period: float, joint_robot):
        self.weights, self.period = weights, float(period)
        self.table = joint_table(torch.as_tensor(joint_robot))  # (R', J_max), built once

    def components(self, view: StepView) -> dict[str, torch.Tensor]:
        """The unweighted components c (R,) of the step, by term name (``eco.run.pretrain.reward.TERMS``)."""
        w = self.weights
        root = view.root_after
        x, y = root[:, 3], root[:, 4]
        up_z = 1 - 2 * (x * x + y * y)  # the body's +z axis, world z component (rotate_up)
        if view.previous_angles is None:
            change = torch.zeros_like(view.angles, dtype=F64)
        else:
            change = (view.angles - view.previous_angles).to(F64)  # float32 difference, as numpy's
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
            "stand": (up_z >= w.eta_cos).to(F64),
            "height": (root[:, 2] >= w.h_min).to(F64),
            "act": -act,
        }

    def __call__(self, view: StepView) -> torch.Tensor:
        w, c = self.weights, self.components(view)
        return w.move * c["move"] + w.stand * c["stand"] + w.height * c["height"] + w.act * c["act"]
