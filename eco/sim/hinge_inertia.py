"""Effective inertia of every hinge of a free-floating rigid skeleton (numpy).

The inertia that a torque on hinge j meets when every other degree of freedom (the root's six,
the other hinges) is free: I_j = 1 / (H^-1)_jj, H the skeleton's joint-space mass matrix at the
given pose. It is what the explicit stability of a stiff hinge spring (PD, limit) depends on:
omega = sqrt(k / I_j). Soft tissue only adds inertia (and only below its own frequencies), and
motor armature adds at least its own value, so I_j of the bare bones is a lower bound for the
simulated hinge at this pose.
"""

from __future__ import annotations

import numpy as np


def _skew(r: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


def skeleton_hinge_inertia(
    bone_offset: np.ndarray,
    joint_offset: np.ndarray,
    root_bone: np.ndarray,
    bone_mass: np.ndarray,
    bone_com: np.ndarray,
    bone_inertia: np.ndarray,
    joint_parent: np.ndarray,
    joint_child: np.ndarray,
    joint_anchor: np.ndarray,
    joint_axis: np.ndarray,
) -> np.ndarray:
    """(J,) effective inertia [kg m^2] of every hinge, armature excluded.

    Flat population arrays (as in ``PopulationLayout``): ``bone_offset`` / ``joint_offset`` (R+1,)
    robot slices, ``root_bone`` (R,) global root bone, ``bone_mass`` (B,) [kg], ``bone_com``
    (B, 3) [m], ``bone_inertia`` (B, 3, 3) about the COM, world axes [kg m^2], ``joint_parent`` /
    ``joint_child`` (J,) global bones, ``joint_anchor`` (J, 3) [m], ``joint_axis`` (J, 3) unit.
    Generalised velocities per robot: root COM velocity (3), root angular velocity (3), hinge
    rates (J_r); a bone's COM velocity is v_root + w_root x (c - c_root) + sum over the hinges on
    its path to the root of qd_j u_j x (c - anchor_j), its angular velocity w_root + sum qd_j u_j.
    """
    out = np.zeros(joint_parent.shape[0])
    for r in range(root_bone.shape[0]):
        b0, b1 = int(bone_offset[r]), int(bone_offset[r + 1])
        j0, j1 = int(joint_offset[r]), int(joint_offset[r + 1])
        if j1 == j0:
            continue
        n = 6 + j1 - j0
        inbound = {int(joint_child[j]): j for j in range(j0, j1)}
        root = int(root_bone[r])
        H = np.zeros((n, n))
        for b in range(b0, b1):
            c = bone_com[b]
            Jv = np.zeros((3, n))
            Jw = np.zeros((3, n))
            Jv[:, 0:3] = np.eye(3)
            Jv[:, 3:6] = -_skew(c - bone_com[root])
            Jw[:, 3:6] = np.eye(3)
            k = b
            while k != root:
                j = inbound[k]
                Jw[:, 6 + j - j0] = joint_axis[j]
                Jv[:, 6 + j - j0] = np.cross(joint_axis[j], c - joint_anchor[j])
                k = int(joint_parent[j])
            H += bone_mass[b] * Jv.T @ Jv + Jw.T @ bone_inertia[b] @ Jw
        out[j0:j1] = 1.0 / np.diag(np.linalg.inv(H))[6:]
    return out
