"""The pretraining reward (the paper's Eq. 10, Appx. B) and the uprightness test.

r_t = w_move c_move + w_stand c_stand + w_height c_height + w_act c_act with

- c_move = (x_{t+1} - x_t) . d / dt, the torso (root bone) COM velocity along d = +x [m/s];
- c_stand = 1[<u_body, u_world> >= eta_cos], the torso's up axis (its +z) against the world's;
- c_height = 1[h_t >= h_min], h the torso COM height [m] after the step;
- c_act = -||a_t - a_{t-1}||^2 over the robot's target angles [rad^2] (0 at t = 0).

numpy only; shapes: R robots, T control steps, J joints of the population.
"""

from __future__ import annotations

import numpy as np

from eco.run.pretrain.config import DemoReward

#: The reward's terms, in Eq. 10's order.
TERMS = ("move", "stand", "height", "act")


def rotate_up(quat_xyzw: np.ndarray) -> np.ndarray:
    """The body's +z axis in the world for quaternions (..., 4) xyzw: shape (..., 3)."""
    x, y, z, w = np.moveaxis(quat_xyzw, -1, 0)
    # third column of the rotation matrix of a unit quaternion
    return np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=-1)


def upright(root_pose: np.ndarray, eta_cos: float) -> np.ndarray:
    """The paper's uprightness test per pose: <u_body, z> >= eta_cos; (..., 7) poses -> (...) bool."""
    return rotate_up(root_pose[..., 3:7])[..., 2] >= eta_cos


def reward_components(trajectory, weights: DemoReward, period: float, joint_robot: np.ndarray) -> dict[str, np.ndarray]:
    """The unweighted components c (R, T) of Eq. 10, by term name (``TERMS``), of a ``Trajectory``
    (``root_pose`` (R, T+1, 7), ``actions`` (T, J)); ``period`` the control step [s];
    ``joint_robot`` (J,) the robot of each joint."""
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


def weighted_terms(components: dict[str, np.ndarray], weights: DemoReward) -> dict[str, np.ndarray]:
    """w_k c_k (R, T) per term."""
    return {name: getattr(weights, name) * components[name] for name in TERMS}


def demo_rewards(trajectory, weights: DemoReward, period: float, joint_robot: np.ndarray) -> np.ndarray:
    """Per-step rewards r_t (R, T) of Eq. 10 (see the module docstring)."""
    terms = weighted_terms(reward_components(trajectory, weights, period, joint_robot), weights)
    return terms["move"] + terms["stand"] + terms["height"] + terms["act"]
