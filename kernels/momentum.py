"""Linear-momentum projection of the articulated step (``@wp.kernel`` only).

Featherstone's semi-implicit step integrates joint-space velocities with the mass matrix of the
step's start, H_n qd_{n+1} = H_n qd_n + dt (tau - C_n), so the bones' total linear momentum
P = sum M_b v_b changes by dt (sum of the external forces) plus an O(dt^2) error per step (H and
the bias forces change over the step). Under a periodic gait the error adds up coherently: free
robots with only internal forces drifted up to 1.8 m in 4 s at 4 cm voxels (dt 1.85 ms). The
projection restores the exact momentum balance: before the step it predicts
P_pred = sum M_b v_b + dt sum (f_b + M_b g) (``body_f`` is everything the lattice passes on: springs,
contact, tissue damping reactions), after it shifts every bone of the robot by the same velocity
-(P - P_pred) / sum M_b: the root's free-joint linear velocity (which carries the whole tree) and
every bone's ``body_qd``. The shift leaves hinge rates, angular velocities and positions alone.
Both are per-robot ``@wp.func``; the launches that run them are in ``substep.py``.
"""

import warp as wp


@wp.func
def predict_bone_momentum(
    r: int,
    bone_start: wp.array(dtype=wp.int32),
    body_mass: wp.array(dtype=float),
    body_qd: wp.array(dtype=wp.spatial_vector),
    body_f: wp.array(dtype=wp.spatial_vector),
    gravity: wp.vec3,
    dt: float,
):
    """Sum over robot r's bones of M v + dt (f + M g) [kg m/s]: their linear momentum after the
    step that the forces predict; ``bone_start`` (R+1,)."""
    p = wp.vec3(0.0)
    for b in range(bone_start[r], bone_start[r + 1]):
        m = body_mass[b]
        p += m * wp.spatial_top(body_qd[b]) + dt * (wp.spatial_top(body_f[b]) + m * gravity)
    return p


@wp.func
def project_bone_momentum(
    r: int,
    bone_start: wp.array(dtype=wp.int32),
    root_dof: wp.array(dtype=wp.int32),
    body_mass: wp.array(dtype=float),
    predicted: wp.vec3,
    body_qd: wp.array(dtype=wp.spatial_vector),
    joint_qd: wp.array(dtype=float),
):
    """Shift robot r's bones by -(P - predicted) / M, P their momentum after the step and
    ``predicted`` [kg m/s] ``predict_bone_momentum``'s: the free root's linear joint velocity
    (``joint_qd[root_dof[r] : + 3]``, world COM velocity) and the linear part of every bone's
    ``body_qd``."""
    p = wp.vec3(0.0)
    total = float(0.0)
    for b in range(bone_start[r], bone_start[r + 1]):
        m = body_mass[b]
        p += m * wp.spatial_top(body_qd[b])
        total += m
    shift = (p - predicted) / total
    for b in range(bone_start[r], bone_start[r + 1]):
        twist = body_qd[b]
        body_qd[b] = wp.spatial_vector(wp.spatial_top(twist) - shift, wp.spatial_bottom(twist))
    d = root_dof[r]
    for i in range(3):
        joint_qd[d + i] = joint_qd[d + i] - shift[i]
