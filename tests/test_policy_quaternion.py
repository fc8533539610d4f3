"""Quaternion order of the observation: the simulator (Newton/Warp ``body_q``) stores x y z w, the
batch's bone features hold w x y z (``eco.policy.batch``). Known rotations made by Warp go through
the loop's ``observation_batch`` and must come out as the rotation they are."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from eco.env.observe import VoxelSample, observation_batch
from eco.policy.batch import BONE_ORIENTATION
from eco.tasks.demo_reward import up_z


def _rotation_wxyz(q):
    """Rotation matrix (3, 3) of a unit quaternion given as (w, x, y, z) (the textbook formula)."""
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def _warp_xyzw(axis, angle):
    """Warp's own quaternion of a rotation: its storage order is the simulator's."""
    import warp as wp

    return [float(c) for c in wp.quat_from_axis_angle(wp.vec3(*axis), angle)]


def _fake_sim(orientations_xyzw):
    """A stand-in for ``eco.sim.Simulation``: one robot, two bones, one hinge, three voxels."""
    bones = len(orientations_xyzw)
    obs = SimpleNamespace(
        robot_com=torch.zeros(1, 3),
        bone_com=torch.tensor([[0.0, 0.0, 0.1], [0.05, 0.0, 0.1]]),
        bone_orientation=torch.tensor(orientations_xyzw, dtype=torch.float32),
        bone_linear_velocity=torch.zeros(bones, 3),
        bone_angular_velocity=torch.zeros(bones, 3),
        bone_mass=torch.ones(bones),
        joint_anchor=torch.tensor([[0.025, 0.0, 0.1]]),
        joint_axis=torch.tensor([[0.0, 1.0, 0.0]]),
        joint_lower=torch.tensor([-1.5]),
        joint_upper=torch.tensor([1.5]),
        joint_angle=torch.tensor([0.0]),
        voxel_position=torch.tensor([[0.0, 0.0, 0.1], [0.05, 0.0, 0.1], [0.02, 0.0, 0.1]]),
        voxel_velocity=torch.zeros(3, 3),
        voxel_strain=torch.zeros(3),
    )
    layout = SimpleNamespace(
        bone_robot=torch.zeros(bones, dtype=torch.int64),
        joint_robot=torch.zeros(1, dtype=torch.int64),
        joint_parent=torch.tensor([0]),
        joint_child=torch.tensor([1]),
        voxel_robot=torch.zeros(3, dtype=torch.int64),
    )
    return SimpleNamespace(obs=obs, layout=layout)


def test_warp_stores_quaternions_xyzw():
    s = math.sin(math.pi / 4)
    assert _warp_xyzw((0.0, 0.0, 1.0), math.pi / 2) == pytest.approx([0.0, 0.0, s, s])
    assert _warp_xyzw((1.0, 0.0, 0.0), math.pi / 3) == pytest.approx([0.5, 0.0, 0.0, math.cos(math.pi / 6)])


def test_observation_holds_the_known_rotations_as_wxyz():
    about_z = _warp_xyzw((0.0, 0.0, 1.0), math.pi / 2)  # x -> y
    about_x = _warp_xyzw((1.0, 0.0, 0.0), math.pi / 2)  # z -> -y
    sim = _fake_sim([about_z, about_x])
    sample = VoxelSample(index=torch.arange(3), bone=torch.tensor([0, 1, 0]))
    batch = observation_batch(sim, sample, torch.zeros(1, 4))
    q = batch.bone_features[:, BONE_ORIENTATION].double().numpy()
    s = math.sin(math.pi / 4)
    assert q[0] == pytest.approx([s, 0.0, 0.0, s], abs=1e-6)  # w, x, y, z
    assert q[1] == pytest.approx([s, s, 0.0, 0.0], abs=1e-6)
    assert _rotation_wxyz(q[0]) @ np.array([1.0, 0.0, 0.0]) == pytest.approx([0.0, 1.0, 0.0], abs=1e-6)
    assert _rotation_wxyz(q[1]) @ np.array([0.0, 0.0, 1.0]) == pytest.approx([0.0, -1.0, 0.0], abs=1e-6)
    # the simulator's view is not reordered in place
    assert torch.equal(sim.obs.bone_orientation, torch.tensor([about_z, about_x], dtype=torch.float32))


def test_the_pretraining_reward_reads_the_simulators_xyzw():
    about_x = np.array(_warp_xyzw((1.0, 0.0, 0.0), math.pi / 2))
    tilted = np.array(_warp_xyzw((0.0, 1.0, 0.0), math.pi / 6))
    # <u_body, z>: the z entry of the body's +z axis in the world (about x by 90 degrees: lying on its side)
    assert float(up_z(torch.tensor(about_x))) == pytest.approx(0.0, abs=1e-6)
    assert float(up_z(torch.tensor(tilted))) == pytest.approx(math.cos(math.pi / 6), abs=1e-6)
    assert float(up_z(torch.tensor([0.0, 0.0, 0.0, 1.0]))) == 1.0
    upside_down = np.array(_warp_xyzw((1.0, 0.0, 0.0), math.pi))
    assert float(up_z(torch.tensor(upside_down))) == pytest.approx(-1.0, abs=1e-6)
