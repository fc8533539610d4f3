"""The demo reward (Eq. 10, ``eco.tasks.demo``) on a hand-made trajectory, and its numpy reference
(``reference_rewards``) on the same."""

import numpy as np
import pytest
import torch

from eco.env import Trajectory
from eco.tasks.config import DemoRewardConfig
from eco.tasks.demo_reward import DemoReward, up_z
from reference_rewards import demo_rewards, rotate_up


def test_rotate_up_of_known_rotations():
    identity = np.array([0.0, 0.0, 0.0, 1.0])
    about_x_90 = np.array([np.sin(np.pi / 4), 0.0, 0.0, np.cos(np.pi / 4)])
    assert np.allclose(rotate_up(identity), [0, 0, 1])
    assert np.allclose(rotate_up(about_x_90), [0, -1, 0], atol=1e-12)
    assert up_z(torch.tensor(identity)).item() == 1.0  # the package's <u_body, z>
    assert up_z(torch.tensor(about_x_90)).item() == pytest.approx(0.0, abs=1e-12)


def test_reward_components_by_hand():
    upright = [0.0, 0.0, 0.0, 1.0]
    tilted = [np.sin(np.pi / 4), 0.0, 0.0, np.cos(np.pi / 4)]  # lying on its side
    # one robot, two steps: moves +0.05 m then +0.02 m along x; height 0.2 -> 0.2 -> 0.1
    root = np.array([[[0.0, 0, 0.2, *upright], [0.05, 0, 0.2, *upright], [0.07, 0, 0.1, *tilted]]])
    actions = np.array([[0.0, 0.7], [1.4, 0.7]])  # (T, J): two joints of robot 0
    trajectory = Trajectory(com=root[:, :, :3], root_pose=root, low_fraction=np.zeros((1, 2)), actions=actions,
                            frozen=np.zeros(1, bool))
    w = DemoRewardConfig()
    r = demo_rewards(trajectory, w, period=0.1, joint_robot=np.array([0, 0]))
    # step 0: move 0.5 m/s, standing, high, no action change
    # step 1: move 0.2 m/s, tilted, below 0.75 * 0.2, action change 1.4^2
    expected = [0.5 + w.stand + w.height, 0.2 - w.act * 1.4**2]
    assert r.shape == (1, 2)
    assert np.allclose(r[0], expected)
    assert r[0, 1] == pytest.approx(0.2 - 1e-4 * 1.96)
    # the package's reward, step by step in torch, gives the same numbers
    c = DemoReward(w, 0.1, np.array([0, 0])).episode_components(root, actions)
    ours = w.move * c["move"] + w.stand * c["stand"] + w.height * c["height"] + w.act * c["act"]
    assert np.array_equal(ours, r)
    assert c["stand"].tolist() == [[1.0, 0.0]] and c["height"].tolist() == [[1.0, 0.0]]
