"""Hinge actuation and hinge observations (``@wp.kernel`` only)."""

import warp as wp


@wp.kernel
def joint_pd_torque(
    target: wp.array(dtype=float),
    joint_coord: wp.array(dtype=wp.int32),
    joint_dof: wp.array(dtype=wp.int32),
    joint_lower: wp.array(dtype=float),
    joint_upper: wp.array(dtype=float),
    joint_robot: wp.array(dtype=wp.int32),
    robot_frozen: wp.array(dtype=wp.int32),
    joint_q: wp.array(dtype=float),
    joint_qd: wp.array(dtype=float),
    joint_ke: wp.array(dtype=float),
    joint_kd: wp.array(dtype=float),
    torque_limit: float,
    robot_fault: wp.array(dtype=wp.int32),
    joint_f: wp.array(dtype=float),
):
    """tau = clamp(ke_j (clamp(target, lower, upper) - q) - kd qd, -limit, limit) [N m] on hinge j.

    A non-finite target flags the robot as faulty (it is frozen at the end of the period) and
    applies no torque.
    """
    j = wp.tid()
    dof = joint_dof[j]
    r = joint_robot[j]
    goal = target[j]
    if robot_frozen[r] != 0:
        joint_f[dof] = 0.0
        return
    if not wp.isfinite(goal):
        robot_fault[r] = 1
        joint_f[dof] = 0.0
        return
    goal = wp.clamp(goal, joint_lower[j], joint_upper[j])
    tau = joint_ke[j] * (goal - joint_q[joint_coord[j]]) - joint_kd[j] * joint_qd[dof]
    joint_f[dof] = wp.clamp(tau, -torque_limit, torque_limit)


@wp.kernel
def joint_observe(
    joint_coord: wp.array(dtype=wp.int32),
    joint_parent_body: wp.array(dtype=wp.int32),
    joint_anchor_local: wp.array(dtype=wp.vec3),
    joint_axis_local: wp.array(dtype=wp.vec3),
    joint_q: wp.array(dtype=float),
    body_q: wp.array(dtype=wp.transform),
    angle: wp.array(dtype=float),
    anchor: wp.array(dtype=wp.vec3),
    axis: wp.array(dtype=wp.vec3),
):
    """Hinge angle [rad], world anchor [m] and world unit axis of hinge j, from its parent bone."""
    j = wp.tid()
    X = body_q[joint_parent_body[j]]
    angle[j] = joint_q[joint_coord[j]]
    anchor[j] = wp.transform_point(X, joint_anchor_local[j])
    axis[j] = wp.transform_vector(X, joint_axis_local[j])


@wp.kernel
def hinge_limit_stop(
    joint_coord: wp.array(dtype=wp.int32),
    joint_dof: wp.array(dtype=wp.int32),
    joint_lower: wp.array(dtype=float),
    joint_upper: wp.array(dtype=float),
    joint_robot: wp.array(dtype=wp.int32),
    robot_frozen: wp.array(dtype=wp.int32),
    joint_q: wp.array(dtype=float),
    joint_qd: wp.array(dtype=float),
):
    """Hard stop of hinge j after the articulation step: an angle past a limit is put back on it
    and a rate still going outward is zeroed (a perfectly inelastic stop; the forward kinematics
    and the momentum projection follow in ``SimSolver.step``). The limit spring alone cannot hold:
    an explicit spring is stable only up to k = I / dt^2 with I the bones' own hinge inertia, and
    the tissue carried by a bone, which that bound leaves out, pushed 16^3 hinges 0.16 rad past
    their limits under bang-bang targets."""
    j = wp.tid()
    if robot_frozen[joint_robot[j]] != 0:
        return
    c = joint_coord[j]
    d = joint_dof[j]
    q = joint_q[c]
    if q > joint_upper[j]:
        joint_q[c] = joint_upper[j]
        joint_qd[d] = wp.min(joint_qd[d], 0.0)
    elif q < joint_lower[j]:
        joint_q[c] = joint_lower[j]
        joint_qd[d] = wp.max(joint_qd[d], 0.0)
