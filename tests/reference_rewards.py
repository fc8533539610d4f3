"""Reference implementations in numpy of the tasks' per-step rewards (``eco.tasks``), applied to a
finished trajectory at once: the package computes every reward step by step in torch, and the
tests check it against these, bit for bit (``test_env_population.py``) and on hand-computed
trajectories (``test_evo.py``, ``test_fitness_still.py``, ``test_pretrain_reward.py``).

Imported by its bare name (``tests/`` is on pytest's ``pythonpath``, pyproject.toml).
Shapes: R robots (or any leading axes), T control steps, J joints of the population.
"""

from __future__ import annotations

import numpy as np

#: The demo reward's terms, in Eq. 10's order.
TERMS = ("move", "stand", "height", "act")


def horizontal_distance(com: np.ndarray) -> np.ndarray:
    """d_t: horizontal distance [m] of the COM (..., T+1, 3) from its start, shape (..., T+1)."""
    com = np.asarray(com, dtype=np.float64)
    return np.linalg.norm(com[..., :, :2] - com[..., :1, :2], axis=-1)


def step_rewards(com: np.ndarray, config, low_fraction: np.ndarray | None = None) -> np.ndarray:
    """The locomotion tasks' per-step rewards (``eco.tasks.locomotion``; ``config`` a
    ``FitnessConfig``), shape (..., T): max(floor, (d_{t+1} - d_t) / voxel_size), the still penalty
    where the COM moved less than the threshold, minus the low-voxel fraction (..., T) on upright."""
    com = np.asarray(com, dtype=np.float64)
    distance = horizontal_distance(com)
    step_progress = np.diff(distance, axis=-1)  # d_{t+1} - d_t [m]
    progress = np.maximum(config.reward_floor, step_progress / config.voxel_size)
    if config.still_measure == "progress":
        moved = np.abs(step_progress)
    elif config.still_measure == "displacement":
        moved = np.linalg.norm(np.diff(com, axis=-2), axis=-1)
    else:
        raise ValueError(f"still_measure must be displacement or progress, got {config.still_measure!r}")
    reward = np.where(moved < config.still_threshold, config.still_penalty, progress)
    if config.task == "upright":
        if low_fraction is None:
            raise ValueError("the upright task needs the per-step low-voxel fraction")
        reward = reward - np.asarray(low_fraction, dtype=np.float64)
    return reward


def rotate_up(quat_xyzw: np.ndarray) -> np.ndarray:
    """The body's +z axis in the world for quaternions (..., 4) xyzw: shape (..., 3)."""
    x, y, z, w = np.moveaxis(quat_xyzw, -1, 0)
    # third column of the rotation matrix of a unit quaternion
    return np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=-1)


def upright(root_pose: np.ndarray, eta_cos: float) -> np.ndarray:
    """The paper's uprightness test per pose: <u_body, z> >= eta_cos; (..., 7) poses -> (...) bool."""
    return rotate_up(root_pose[..., 3:7])[..., 2] >= eta_cos


def demo_components(trajectory, weights, period: float, joint_robot: np.ndarray) -> dict[str, np.ndarray]:
    """The demo reward's unweighted components c (R, T) by term name (``eco.tasks.demo``, Eq. 10)
    of a trajectory (``root_pose`` (R, T+1, 7), ``actions`` (T, J)); ``weights`` a
    ``DemoRewardConfig``; ``period`` the control step [s]; ``joint_robot`` (J,) each joint's robot."""
    root = trajectory.root_pose
    actions = trajectory.actions
    change = np.zeros_like(actions, dtype=np.float64)
    change[1:] = actions[1:] - actions[:-1]
    robot_count = root.shape[0]
    act = -np.stack([np.bincount(joint_robot, weights=c * c, minlength=robot_count) for c in change], axis=1)
    return {
        "move": np.diff(root[:, :, 0], axis=1) / period,
        "stand": upright(root[:, 1:], weights.eta_cos).astype(np.float64),
        "height": (root[:, 1:, 2] >= weights.h_min).astype(np.float64),
        "act": act.reshape(robot_count, -1),
    }


def demo_rewards(trajectory, weights, period: float, joint_robot: np.ndarray) -> np.ndarray:
    """The demo reward's per-step rewards r_t (R, T): sum_k w_k c_k in ``TERMS`` order."""
    c = demo_components(trajectory, weights, period, joint_robot)
    terms = {name: getattr(weights, name) * c[name] for name in TERMS}
    return terms["move"] + terms["stand"] + terms["height"] + terms["act"]


def package_step_rewards(com: np.ndarray, config, low_fraction: np.ndarray | None = None) -> np.ndarray:
    """The package's own per-step rewards of the task ``config.task`` (``eco.tasks``, in torch, step
    by step as an episode computes them) of a COM trajectory (..., T+1, 3) [m] and low-voxel
    fractions (..., T): shape (..., T) float64. For the closed-form tests of the rewards."""
    import torch

    from eco import tasks
    from eco.tasks import StepView

    com = torch.as_tensor(np.asarray(com, dtype=np.float64))
    steps = com.shape[-2] - 1
    low = None if low_fraction is None else torch.as_tensor(np.asarray(low_fraction, dtype=np.float64))
    reward = tasks.get(config.task).reward(config, None)
    out = []
    for t in range(steps):
        view = StepView(com_start=com[..., 0, :], com_before=com[..., t, :], com_after=com[..., t + 1, :],
                        root_before=None, root_after=None, low_fraction=None if low is None else low[..., t],
                        angles=None, previous_angles=None, step=t)
        out.append(reward(view))
    return torch.stack(out, dim=-1).numpy() if out else np.zeros(com.shape[:-2] + (0,))
