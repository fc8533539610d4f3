"""Morphology: synthetic body plans, the label-grid -> robot compiler, metrics and demo designs.

Numpy and scipy only: this layer imports neither warp nor torch.
"""

from eco.morph.bodyplans import generate_body_plans
from eco.morph.compiler import CompilerThresholds, compile_robot
from eco.morph.demos import DEMO_JOINTS, QUADRUPED_DEMOS, demo_design, demo_names, revoxelize
from eco.morph.metrics import (
    body_size,
    effective_limb_count,
    mass_bias_fraction,
    mass_bias_magnitude,
    mass_bias_metres,
    mass_bias_vector,
    root_bone,
)
from eco.morph.spec import (
    BONE_DENSITY,
    DESIGN_EXTENT,
    EMPTY,
    FIRST_BONE,
    JOINT_LIMIT,
    MAX_BONE_LABELS,
    SOFT,
    SOFT_DENSITY,
    InvalidDesign,
    InvalidReason,
    RobotSpec,
    design_voxel_size,
)

__all__ = [
    "CompilerThresholds",
    "DEMO_JOINTS",
    "QUADRUPED_DEMOS",
    "compile_robot",
    "demo_design",
    "demo_names",
    "effective_limb_count",
    "generate_body_plans",
    "body_size",
    "mass_bias_fraction",
    "mass_bias_magnitude",
    "mass_bias_metres",
    "mass_bias_vector",
    "revoxelize",
    "root_bone",
    "BONE_DENSITY",
    "DESIGN_EXTENT",
    "EMPTY",
    "FIRST_BONE",
    "JOINT_LIMIT",
    "MAX_BONE_LABELS",
    "SOFT",
    "SOFT_DENSITY",
    "InvalidDesign",
    "InvalidReason",
    "RobotSpec",
    "design_voxel_size",
]
