"""The settings of the locomotion tasks' reward and fitness (``FitnessConfig``).

``FitnessConfig`` is the ``fitness`` block of a run's config. ``task`` names the registered task
(``eco.tasks.get``); the other fields are read by the locomotion tasks' reward and fitness
(``eco.tasks.locomotion``, ``eco.tasks.upright``), where the formulas are.
"""

from __future__ import annotations

import dataclasses
from typing import Literal


@dataclasses.dataclass(frozen=True)
class FitnessConfig:
    """Reward and fitness of a task."""

    task: str = "flat"
    """The registered task (``eco.tasks.names()``: flat Flat Ground, upright Upright Locomotion (flat
    ground, posture term), potholes Potholes, demo the pretraining reward); a run sets it from its
    ``task``."""
    voxel_size: float = 0.01
    """Progress is counted in voxels [m per voxel]."""
    reward_floor: float = -0.1
    """Lower bound of the per-step progress reward."""
    still_threshold: float = 1e-3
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
    upright_scale: float = 0.25
    """c of the continuous Upright fitness d * c / (f + c)."""
