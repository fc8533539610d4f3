"""Hinge actuation, hard stops, the skeleton's angular momentum and hinge observations (``@wp.kernel`` /
``@wp.func`` only; the per-robot launches of the substep are in ``substep.py``)."""

import warp as wp


@wp.func
def hinge_pd_torque(
    j: int,
    frozen: int,
    target: wp.array(dtype=float),
    joint_coord: wp.array(dtype=wp.int32),
    joint_dof: wp.array(dtype=wp.int32),
    joint_lower: wp.array(dtype=float),
    joint_upper: wp.array(dtype=float),
    joint_q: wp.array(dtype=float),
    joint_qd: wp.array(dtype=float),
    joint_ke: wp.array(dtype=float),
    joint_kd: wp.array(dtype=float),
    torque_limit: float,
    joint_f: wp.array(dtype=float),
):
    """joint_f[dof of j] = clamp(ke_j (clamp(target, lower, upper) - q) - kd qd, -limit, limit)
    [N m] on hinge j, 0 when its robot is ``frozen``; returns 1 when the target is non-finite (no
    torque then, and the caller flags the robot as faulty: it is frozen at the end of the period)."""
    dof = joint_dof[j]
    goal = target[j]
    fault = int(0)
    if frozen != 0:
        joint_f[dof] = 0.0
    elif not wp.isfinite(goal):
        fault = 1
        joint_f[dof] = 0.0
    else:
        clamped = wp.clamp(goal, joint_lower[j], joint_upper[j])
        tau = joint_ke[j] * (clamped - joint_q[joint_coord[j]]) - joint_kd[j] * joint_qd[dof]
        joint_f[dof] = wp.clamp(tau, -torque_limit, torque_limit)
    return fault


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


@wp.func
def hinge_limit_stop(
    j: int,
    joint_coord: wp.array(dtype=wp.int32),
    joint_dof: wp.array(dtype=wp.int32),
    joint_lower: wp.array(dtype=float),
    joint_upper: wp.array(dtype=float),
    joint_q: wp.array(dtype=float),
    joint_qd: wp.array(dtype=float),
):
    """Hard stop of hinge j after the articulation step: an angle past a limit is put back on it
    and a rate still going outward is zeroed (a perfectly inelastic stop); returns 1 when it
    stopped (the forward kinematics and ``restore_skeleton_angular_momentum`` follow in
    ``SimSolver.step``). The limit spring alone cannot hold: an explicit spring is stable only up
    to k = I / dt^2 with I the bones' own hinge inertia, and the tissue carried by a bone, which
    that bound leaves out, pushed 16^3 hinges 0.16 rad past their limits under bang-bang targets."""
    c = joint_coord[j]
    d = joint_dof[j]
    q = joint_q[c]
    stopped = int(0)
    if q > joint_upper[j]:
        joint_q[c] = joint_upper[j]
        joint_qd[d] = wp.min(joint_qd[d], 0.0)
        stopped = 1
    elif q < joint_lower[j]:
        joint_q[c] = joint_lower[j]
        joint_qd[d] = wp.max(joint_qd[d], 0.0)
        stopped = 1
    return stopped


@wp.func
def skeleton_com(r: int, bone_start: wp.array(dtype=wp.int32), body_mass: wp.array(dtype=float),
                 body_q: wp.array(dtype=wp.transform)):
    """Centre of mass of robot r's bones [m]."""
    total = float(0.0)
    moment = wp.vec3(0.0)
    for b in range(bone_start[r], bone_start[r + 1]):
        total += body_mass[b]
        moment += body_mass[b] * wp.transform_get_translation(body_q[b])
    return moment / total


@wp.func
def skeleton_angular_momentum(
    r: int,
    bone_start: wp.array(dtype=wp.int32),
    body_mass: wp.array(dtype=float),
    body_inertia: wp.array(dtype=wp.mat33),
    body_q: wp.array(dtype=wp.transform),
    body_qd: wp.array(dtype=wp.spatial_vector),
):
    """Angular momentum of robot r's bones about their centre of mass [kg m^2/s]:
    sum M_b (c_b - c) x v_b + R_b I_b R_b^T w_b."""
    com = skeleton_com(r, bone_start, body_mass, body_q)
    total = wp.vec3(0.0)
    for b in range(bone_start[r], bone_start[r + 1]):
        X = body_q[b]
        R = wp.quat_to_matrix(wp.transform_get_rotation(X))
        twist = body_qd[b]
        total += body_mass[b] * wp.cross(wp.transform_get_translation(X) - com, wp.spatial_top(twist))
        total += R * body_inertia[b] * wp.transpose(R) * wp.spatial_bottom(twist)
    return total


@wp.func
def restore_skeleton_angular_momentum(
    r: int,
    bone_start: wp.array(dtype=wp.int32),
    root_bone: wp.array(dtype=wp.int32),
    root_dof: wp.array(dtype=wp.int32),
    body_mass: wp.array(dtype=float),
    body_inertia: wp.array(dtype=wp.mat33),
    body_q: wp.array(dtype=wp.transform),
    momentum_before: wp.vec3,
    body_qd: wp.array(dtype=wp.spatial_vector),
    joint_qd: wp.array(dtype=float),
):
    """After a hinge stop of robot r: give its skeleton the common rotation rate
    dw = I_c^-1 (L_before - L_now) about the bones' centre of mass c (L_before =
    ``momentum_before`` [kg m^2/s], from before the stops), so that the stop is internal, as a
    real one is (it zeroed a hinge rate with the root's velocity unchanged, which alone spun free
    robots up to |L| ~ sum m |r| |v|). I_c is the bones' inertia about c; each bone gets
    v_b += dw x (c_b - c), w_b += dw, and the free root's joint velocity (world COM velocity,
    world angular velocity) the same, so the hinge rates and the linear momentum
    (sum M_b dw x (c_b - c) = 0) are unchanged. With one hinge this is exactly the mass-weighted
    inelastic stop (one zero rate, six momenta: one solution)."""
    com = skeleton_com(r, bone_start, body_mass, body_q)
    eye = wp.identity(n=3, dtype=float)
    inertia = wp.mat33(0.0)
    now = wp.vec3(0.0)
    for b in range(bone_start[r], bone_start[r + 1]):
        X = body_q[b]
        R = wp.quat_to_matrix(wp.transform_get_rotation(X))
        I_w = R * body_inertia[b] * wp.transpose(R)
        d = wp.transform_get_translation(X) - com
        twist = body_qd[b]
        inertia += I_w + body_mass[b] * (wp.dot(d, d) * eye - wp.outer(d, d))
        now += body_mass[b] * wp.cross(d, wp.spatial_top(twist)) + I_w * wp.spatial_bottom(twist)
    dw = wp.inverse(inertia) * (momentum_before - now)
    for b in range(bone_start[r], bone_start[r + 1]):
        d = wp.transform_get_translation(body_q[b]) - com
        twist = body_qd[b]
        body_qd[b] = wp.spatial_vector(wp.spatial_top(twist) + wp.cross(dw, d), wp.spatial_bottom(twist) + dw)
    dv = wp.cross(dw, wp.transform_get_translation(body_q[root_bone[r]]) - com)
    k = root_dof[r]
    for i in range(3):
        joint_qd[k + i] = joint_qd[k + i] + dv[i]
        joint_qd[k + 3 + i] = joint_qd[k + 3 + i] + dw[i]
