"""The "still" penalty (-10 when the COM moved less than 1 mm in a control step) under both
``FitnessConfig.still_measure`` choices, on hand-computed trajectories (voxel size 1 cm, so a
2 mm step away from the start is a progress reward of 0.2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from eco.config import ConfigError, from_dict
from eco.tasks import FitnessConfig
from reference_rewards import package_step_rewards as step_rewards

A = 0.01  # voxel size [m]
DISPLACEMENT = FitnessConfig(task="flat", voxel_size=A)
PROGRESS = FitnessConfig(task="flat", voxel_size=A, still_measure="progress")


def test_the_default_is_the_references_displacement():
    assert FitnessConfig().still_measure == "displacement"
    assert from_dict(FitnessConfig, {"still_measure": "progress"}).still_measure == "progress"
    with pytest.raises(ConfigError, match="still_measure"):
        from_dict(FitnessConfig, {"still_measure": "speed"})


def test_pure_vertical_bouncing():
    # 1 cm up, 1 cm down, 1 cm up: no horizontal motion at all
    com = np.array([[0.0, 0.0, 0.10], [0.0, 0.0, 0.11], [0.0, 0.0, 0.10], [0.0, 0.0, 0.11]])
    assert step_rewards(com, DISPLACEMENT).tolist() == [0.0, 0.0, 0.0]  # it moved 10 mm: its progress, 0
    assert step_rewards(com, PROGRESS).tolist() == [-10.0, -10.0, -10.0]  # no progress: still


def test_a_two_millimetre_horizontal_step_is_not_still():
    com = np.array([[0.0, 0.0, 0.1], [0.002, 0.0, 0.1], [0.002, 0.002, 0.1]])
    # step 2: d goes from 2 mm to 2 sqrt(2) mm, progress (2 sqrt(2) - 2) mm = 0.83 mm < 1 mm
    second = (2 * math.sqrt(2) - 2) * 1e-3
    assert second < 1e-3
    assert step_rewards(com, DISPLACEMENT).tolist() == pytest.approx([0.2, second / A])  # 2 mm steps both
    assert step_rewards(com, PROGRESS).tolist() == pytest.approx([0.2, -10.0])


def test_small_steps_and_bouncing_while_creeping():
    # 0.5 mm forward: still under both; 0.5 mm forward while rising 5 mm: moved, but little progress
    com = np.array([[0.0, 0.0, 0.1], [0.0005, 0.0, 0.1], [0.001, 0.0, 0.105]])
    assert step_rewards(com, DISPLACEMENT).tolist() == pytest.approx([-10.0, 0.05])
    assert step_rewards(com, PROGRESS).tolist() == pytest.approx([-10.0, -10.0])


def test_a_step_back_gets_the_floor_under_both_measures():
    # out 5 mm, then 2 mm back towards the start: progress -0.2 voxels, floored at -0.1; 0.5 mm back: still
    com = np.array([[0.0, 0.0, 0.1], [0.005, 0.0, 0.1], [0.003, 0.0, 0.1], [0.0025, 0.0, 0.1]])
    assert step_rewards(com, DISPLACEMENT).tolist() == pytest.approx([0.5, -0.1, -10.0])
    assert step_rewards(com, PROGRESS).tolist() == pytest.approx([0.5, -0.1, -10.0])


def test_circling_at_a_constant_distance_from_the_start():
    # 1 cm out along x, then a 3 mm chord of the circle of radius 1 cm around the start: d unchanged
    theta = 2 * math.asin(0.0015 / 0.01)
    com = np.array([[0.0, 0.0, 0.1], [0.01, 0.0, 0.1], [0.01 * math.cos(theta), 0.01 * math.sin(theta), 0.1]])
    assert np.linalg.norm(com[2] - com[1]) == pytest.approx(0.003)
    assert step_rewards(com, DISPLACEMENT).tolist() == pytest.approx([1.0, 0.0], abs=1e-12)
    assert step_rewards(com, PROGRESS).tolist() == pytest.approx([1.0, -10.0])


def test_upright_subtracts_the_low_fraction_under_both_measures():
    com = np.array([[0.0, 0.0, 0.10], [0.0, 0.0, 0.11], [0.003, 0.0, 0.11]])
    low = np.array([0.25, 0.5])
    assert step_rewards(com, FitnessConfig(task="upright", voxel_size=A), low).tolist() == pytest.approx([-0.25, -0.2])
    progress = FitnessConfig(task="upright", voxel_size=A, still_measure="progress")
    assert step_rewards(com, progress, low).tolist() == pytest.approx([-10.25, -0.2])


def test_batched_population():
    bounce = np.array([[0.0, 0.0, 0.10], [0.0, 0.0, 0.11]])
    walk = np.array([[0.0, 0.0, 0.10], [0.02, 0.0, 0.10]])
    coms = np.stack([bounce, walk])
    assert np.allclose(step_rewards(coms, PROGRESS), [[-10.0], [2.0]])
    assert np.allclose(step_rewards(coms, DISPLACEMENT), [[0.0], [2.0]])
