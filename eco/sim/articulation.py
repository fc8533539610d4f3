"""The robots' skeletons as Newton articulations: one builder for the simulator and the VBD benchmark.

Robot r of a ``PopulationLayout`` becomes, in the current world of a ``newton.ModelBuilder``:
one link per bone (layout order: the root, then the child of each hinge in hinge order, which is
Featherstone's body order), a free joint on the root, one revolute joint per hinge (anchor and
axis from the layout, frames aligned with the world at the compiled pose) and one articulation
over those joints.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from .layout import PopulationLayout


@dataclass(frozen=True)
class HingeGains:
    """Newton joint gains of the hinges; None leaves Newton's default.

    ``limit_ke`` [N m / rad] and ``limit_kd`` [N m s / rad] are (J,) per hinge of the population
    (global hinge index) or None; ``target_ke`` / ``target_kd`` are Newton's own PD (0 when the
    simulator applies its PD as ``joint_f``); ``armature`` [kg m^2] the motor rotor inertia.
    """

    limit_ke: np.ndarray | None = None
    limit_kd: np.ndarray | None = None
    target_ke: float = 0.0
    target_kd: float = 0.0
    armature: float | None = None


def capped_hinge_gains(config, inertia: np.ndarray, dt: float) -> dict[str, np.ndarray]:
    """The hinge gain law: ``config``'s (a ``SimConfig``) PD and limit gains, capped per hinge so
    that an explicit substep ``dt`` [s] stays stable for hinges of effective inertia ``inertia``
    (J,) [kg m^2]. Semi-implicit Euler needs kd dt / I < 2 and sqrt(ke / I) dt < 2; the PD is kept
    well inside (omega dt <= 0.3, kd dt / I <= 0.25), the limit spring at omega dt <= 1.
    Returns ``target_ke`` [N m / rad], ``target_kd`` [N m s / rad], ``limit_ke``, ``limit_kd``, (J,) each."""
    return {
        "target_ke": np.minimum(config.joint_target_ke, 0.09 * inertia / dt**2),
        "target_kd": np.minimum(config.joint_target_kd, 0.25 * inertia / dt),
        "limit_ke": np.minimum(config.joint_limit_ke, inertia / dt**2),
        "limit_kd": np.minimum(config.joint_limit_kd, 0.25 * inertia / dt),
    }


def add_robot_articulation(builder, layout: PopulationLayout, r: int, gains: HingeGains) -> tuple[list[int], int, list[int]]:
    """Add robot ``r``'s bones, root free joint, hinges and articulation to ``builder``'s current
    world (call between ``begin_world`` and ``end_world``).

    Returns (Newton body id of each of the robot's bones in layout order, the root joint id, the
    revolute joint id of each of its hinges in layout order).
    """
    lay = layout
    b0, b1 = int(lay.bone_offset[r]), int(lay.bone_offset[r + 1])
    body_ids = []
    for b in range(b0, b1):
        body_ids.append(
            builder.add_link(
                xform=wp.transform(wp.vec3(*lay.bone_com[b]), wp.quat_identity()),
                com=wp.vec3(0.0, 0.0, 0.0),
                inertia=wp.mat33(*lay.bone_inertia[b].reshape(-1)),
                mass=float(lay.bone_mass[b]),
                label=f"robot_{r}/bone_{int(lay.bone_spec_index[b])}",
            )
        )
    # body k of the robot is the child of its k-th joint (free root joint first)
    root = builder.add_joint_free(body_ids[int(lay.root_bone[r]) - b0], label=f"robot_{r}/root")
    hinges = []
    j0 = int(lay.joint_offset[r])
    for j in range(j0, int(lay.joint_offset[r + 1])):
        p, c = int(lay.joint_parent[j]), int(lay.joint_child[j])
        anchor = lay.joint_anchor[j]
        optional = {}
        if gains.limit_ke is not None:
            optional["limit_ke"] = float(gains.limit_ke[j])
        if gains.limit_kd is not None:
            optional["limit_kd"] = float(gains.limit_kd[j])
        if gains.armature is not None:
            optional["armature"] = gains.armature
        hinges.append(builder.add_joint_revolute(
            body_ids[p - b0],
            body_ids[c - b0],
            parent_xform=wp.transform(wp.vec3(*(anchor - lay.bone_com[p])), wp.quat_identity()),
            child_xform=wp.transform(wp.vec3(*(anchor - lay.bone_com[c])), wp.quat_identity()),
            axis=wp.vec3(*lay.joint_axis[j]),
            limit_lower=float(lay.joint_lower[j]),
            limit_upper=float(lay.joint_upper[j]),
            target_ke=gains.target_ke,
            target_kd=gains.target_kd,
            label=f"robot_{r}/hinge_{j - j0}",
            **optional,
        ))
    builder.add_articulation([root, *hinges], label=f"robot_{r}")
    return body_ids, root, hinges
