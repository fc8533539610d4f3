"""Morphology: synthetic body plans, the label-grid -> robot compiler, metrics and demo designs.

Numpy and scipy only: this layer imports neither warp nor torch.
"""

from eco.morph.spec import (
    BONE_DENSITY,
    EMPTY,
    FIRST_BONE,
    JOINT_LIMIT,
    MAX_BONE_LABELS,
    SOFT,
    SOFT_DENSITY,
    InvalidDesign,
    InvalidReason,
    RobotSpec,
)

__all__ = [
    "BONE_DENSITY",
    "EMPTY",
    "FIRST_BONE",
    "JOINT_LIMIT",
    "MAX_BONE_LABELS",
    "SOFT",
    "SOFT_DENSITY",
    "InvalidDesign",
    "InvalidReason",
    "RobotSpec",
]
