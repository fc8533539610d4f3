"""The settings of a task's reward and fitness, shared by the environment and evolution.

``FitnessConfig`` is read by ``eco.env.TaskReward`` (the per-step reward in torch, on the
simulation's device) and by ``eco.evo.fitness`` (its numpy reference and the episode fitness), so
it lives below both: neither layer imports the other. The formulas are in ``eco.evo.fitness``.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

TASKS = ("flat", "upright", "potholes")


@dataclasses.dataclass(frozen=True)
class FitnessConfig:
    """Reward and fitness of a task."""

    task: Literal["flat", "upright", "potholes"] = "flat"
    """Flat Ground, Upright Locomotion (flat ground, posture term) or Potholes."""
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
    (bouncing in place counts as still); see ``eco.evo.fitness``."""
    low_height: float = 0.05
    """Voxels below this height [m] count as low (Upright)."""
    upright_fitness: Literal["continuous", "reference"] = "continuous"
    """Upright fitness form (see ``eco.evo.fitness``)."""
    upright_scale: float = 0.25
    """c of the continuous Upright fitness d * c / (f + c)."""
