"""The settings of the tasks' rewards and fitness: ``FitnessConfig`` and ``DemoRewardConfig``.

``FitnessConfig`` is the ``fitness`` block of a run's config. ``task`` names the registered task
(``eco.tasks.get``); the other fields are read by the locomotion tasks' reward and fitness
(``eco.tasks.locomotion``, ``eco.tasks.upright``), where the formulas are. ``DemoRewardConfig``
holds the demo reward's weights (``eco.tasks.demo``), the ``reward`` block of a pretraining config.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

from eco.config import NON_NEGATIVE, POSITIVE, between, check_fields, checked, invariant


@dataclasses.dataclass(frozen=True)
class FitnessConfig:
    """Reward and fitness of a task."""

    task: str = "flat"
    """The registered task (``eco.tasks.names()``: flat Flat Ground, upright Upright Locomotion (flat
    ground, posture term), potholes Potholes, demo the pretraining reward); a run sets it from its
    ``task``."""
    voxel_size: float = checked(0.01, POSITIVE)
    """Progress is counted in voxels [m per voxel]."""
    reward_floor: float = -0.1
    """Lower bound of the per-step progress reward."""
    still_threshold: float = checked(1e-3, NON_NEGATIVE)
    """A step in which the COM moves less than this [m] is punished."""
    still_penalty: float = -10.0
    """The reward of such a step."""
    still_measure: Literal["displacement", "progress"] = "displacement"
    """What is compared with ``still_threshold``: "displacement" the length of the COM's 3D step
    (the reference), "progress" the magnitude of the step's horizontal progress |d_{t+1} - d_t|
    (bouncing in place counts as still); see ``eco.tasks.locomotion``."""
    low_height: float = 0.05
    """Voxels below this height [m] count as low (Upright)."""
    upright_fitness: Literal["continuous", "reference"] = "continuous"
    """Upright fitness form (see ``eco.tasks.upright``)."""
    upright_scale: float = checked(0.25, POSITIVE)
    """c of the continuous Upright fitness d * c / (f + c)."""

    def __post_init__(self) -> None:
        check_fields(self, construction=True)


@dataclasses.dataclass(frozen=True)
class DemoRewardConfig:
    """Weights and thresholds of the demo reward (Eq. 10; see ``eco.tasks.demo``): the ``reward`` block of a
    pretraining config."""

    move: float = 1.0
    """w_move: weight of the torso's forward velocity [1 / (m/s)] (the paper fixes it at 1)."""
    stand: float = 0.005
    """w_stand: weight of the uprightness indicator (the paper's sweep: 0.005, 0.01, 0.02)."""
    height: float = 0.005
    """w_height: weight of the height indicator (the paper's sweep: 0.005, 0.01, 0.02)."""
    act: float = 1e-4
    """w_act: weight of the action-smoothness penalty -||a_t - a_{t-1}||^2 [1/rad^2] (the paper's
    sweep: 1e-4, 5e-4)."""
    eta_cos: float = invariant(0.9, between(-1, 1, note=" (a cosine)"))
    """cos of the largest torso tilt still counted as upright (0.9: about 26 degrees). The paper
    gives no value."""
    h_min: float = 0.15
    """Lowest torso COM height still counted as standing [m] (the paper's default, 0.75 of the
    demos' 0.20 m start). Used as given, whatever the voxel size."""

    def __post_init__(self) -> None:
        check_fields(self, construction=True)
