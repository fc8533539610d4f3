"""Featherstone's articulated-body step in one launch, one thread per articulation (``@wp.kernel`` / ``@wp.func`` only).

``featherstone_step`` (a thin kernel around ``featherstone_articulation``, the step of one
articulation, which ``kernels/substep.py: rigid_substep_fused`` calls too) computes what Newton's
``SolverFeatherstone.step`` computes for the
articulations eco builds (``eco/sim/articulation.py``: a FREE root joint whose parent is the
world, then REVOLUTE joints in topological order, one body per joint, body COMs at the body
origins, no PD targets in Newton, no joint stiffness; ``eco.sim.articulation_solver`` checks all of
it), in the same order and with the same conventions, but in one thread that keeps the
articulation's intermediate quantities in per-thread fixed-size arrays (at most ``MAX_BODIES``
bodies and ``MAX_DOFS`` dofs) instead of about fifteen launches that pass them through memory:

1. forward kinematics of the input coordinates (writes ``body_q`` of the input state, as Newton does),
2. the free root's public velocity (COM linear velocity, world frame) to Featherstone's internal
   one (the velocity of the body point at the root joint's parent frame origin),
3. recursive Newton-Euler with zero joint accelerations in the internal solve frame (world axes,
   origin at the root body's COM): body twists v, velocity-product accelerations a, bias forces
   I a + v x* I v - f_gravity, then, leaf to root, minus the external wrench (``body_f`` and the
   free root's ``joint_f``, a COM wrench in the world frame), the generalized forces
   tau = joint_f - S^T f + the hinge limit spring and damper, and the subtree sums,
4. when ``refresh``: the joint-space mass matrix H (composite rigid bodies: H[i, j] =
   S_i^T Ic S_j, Ic the composite inertia of the deeper joint's subtree; equal to Newton's
   J^T M J) plus the armature on its diagonal, factored (Cholesky, lower triangle) into ``L``,
   which the next substeps reuse, as Newton reuses its factor for ``update_mass_matrix_interval``
   substeps,
5. qdd = H^-1 tau by forward and back substitution with ``L``,
6. semi-implicit Euler of the coordinates (the free root integrates its COM and orientation:
   Newton's ``integrate_generalized_joints``),
7. forward kinematics of the new coordinates with the bodies' public twists (COM linear velocity,
   angular velocity, world frame), and the root's internal velocity back to the public one.

``articulation_fk`` is Newton's ``eval_fk`` of one articulation from its public coordinates and
rates (the forward kinematics after the hinge stops); it and step 7 share ``hinge_child_state``.

Spatial vectors are Newton's: (linear, angular) for twists, (force, torque) for wrenches.
"""

import warp as wp
from newton.math import transform_twist, velocity_at_point

MAX_BODIES = 16
"""Most bodies (= joints) of one articulation the kernel holds (per-thread arrays); the
compiler's bone labels allow 8 bones per robot (``eco.morph.spec.MAX_BONE_LABELS``)."""
MAX_DOFS = 6 + MAX_BODIES - 1
"""Most dofs of one articulation: a free root and ``MAX_BODIES - 1`` hinges."""


@wp.func
def motion_cross(a: wp.spatial_vector, b: wp.spatial_vector):
    """a x b of two twists (linear, angular): (w_a x v_b + v_a x w_b, w_a x w_b)."""
    v_a = wp.spatial_top(a)
    w_a = wp.spatial_bottom(a)
    v_b = wp.spatial_top(b)
    w_b = wp.spatial_bottom(b)
    return wp.spatial_vector(wp.cross(w_a, v_b) + wp.cross(v_a, w_b), wp.cross(w_a, w_b))


@wp.func
def force_cross(a: wp.spatial_vector, b: wp.spatial_vector):
    """a x* b of a twist a (linear, angular) and a wrench b (force, torque): (w_a x f_b, w_a x t_b + v_a x f_b)."""
    v_a = wp.spatial_top(a)
    w_a = wp.spatial_bottom(a)
    f_b = wp.spatial_top(b)
    t_b = wp.spatial_bottom(b)
    return wp.spatial_vector(wp.cross(w_a, f_b), wp.cross(w_a, t_b) + wp.cross(v_a, f_b))


@wp.func
def spatial_inertia_at(m: float, inertia: wp.mat33, rotation: wp.quat, c: wp.vec3):
    """Spatial inertia (linear, angular) of a body of mass ``m`` [kg] and COM inertia ``inertia``
    (body axes) [kg m^2], rotated by ``rotation`` and with its COM at ``c`` from the reference
    point [m], in world axes about that point:
    [[m 1, -m [c]x], [m [c]x, R I R^T - m [c]x [c]x]]."""
    R = wp.quat_to_matrix(rotation)
    Iw = R @ inertia @ wp.transpose(R)
    C = wp.skew(c)
    mC = m * C
    A = Iw - mC @ C
    # fmt: off
    return wp.spatial_matrix(
        m,        0.0,      0.0,      -mC[0, 0], -mC[0, 1], -mC[0, 2],
        0.0,      m,        0.0,      -mC[1, 0], -mC[1, 1], -mC[1, 2],
        0.0,      0.0,      m,        -mC[2, 0], -mC[2, 1], -mC[2, 2],
        mC[0, 0], mC[0, 1], mC[0, 2], A[0, 0],   A[0, 1],   A[0, 2],
        mC[1, 0], mC[1, 1], mC[1, 2], A[1, 0],   A[1, 1],   A[1, 2],
        mC[2, 0], mC[2, 1], mC[2, 2], A[2, 0],   A[2, 1],   A[2, 2],
    )
    # fmt: on


@wp.func
def hinge_passive_torque(q: float, qd: float, lower: float, upper: float, limit_ke: float, limit_kd: float,
                         damping: float):
    """Newton's joint drive with no PD target: past a limit the spring ke (limit - q) and the
    damper -kd qd, and the joint damping -damping qd [N m]."""
    limit_f = float(0.0)
    damping_f = float(0.0)
    if q < lower:
        limit_f = limit_ke * (lower - q)
        damping_f = -limit_kd * qd
    elif q > upper:
        limit_f = limit_ke * (upper - q)
        damping_f = -limit_kd * qd
    return limit_f + damping_f - damping * qd


@wp.func
def free_public_to_internal(v_com: wp.vec3, omega: wp.vec3, X_wpj: wp.transform, x_com: wp.vec3):
    """The free joint's internal linear velocity: that of the body point at the joint's parent
    frame origin, in that frame's axes, from the COM velocity ``v_com`` (COM at ``x_com``, world)."""
    r = wp.quat_rotate_inv(wp.transform_get_rotation(X_wpj), x_com - wp.transform_get_translation(X_wpj))
    return v_com - wp.cross(omega, r)


@wp.func
def hinge_child_state(X_parent: wp.transform, v_parent: wp.spatial_vector, X_pj: wp.transform, X_cj: wp.transform,
                      axis: wp.vec3, q: float, qd: float):
    """Pose and public twist (COM linear velocity, angular velocity, world) of a hinge's child body
    from its parent's (``X_parent``, ``v_parent``; COMs at the body origins), the joint's parent and
    child frames ``X_pj`` / ``X_cj``, its axis (joint frame), angle ``q`` [rad] and rate ``qd``
    [rad/s]: Newton's ``eval_fk`` of a REVOLUTE joint, term for term."""
    X_wpj = X_parent * X_pj
    X_wcj = X_wpj * wp.transform(wp.vec3(), wp.quat_from_axis_angle(axis, q))
    X_k = X_wcj * wp.transform_inverse(X_cj)
    x_k = wp.transform_get_translation(X_k)
    v_origin = velocity_at_point(v_parent, x_k - wp.transform_get_translation(X_parent))
    w_joint = wp.transform_vector(X_wpj, axis * qd)
    lin_joint = wp.transform_vector(X_wpj, wp.vec3()) + wp.cross(w_joint, x_k - wp.transform_get_translation(X_wcj))
    return X_k, wp.spatial_vector(v_origin + lin_joint, wp.spatial_bottom(v_parent) + w_joint)


@wp.func
def articulation_fk(
    a: int,
    articulation_start: wp.array(dtype=int),
    articulation_end: wp.array(dtype=int),
    joint_q_start: wp.array(dtype=int),
    joint_qd_start: wp.array(dtype=int),
    joint_ancestor: wp.array(dtype=int),
    joint_child: wp.array(dtype=int),
    joint_X_p: wp.array(dtype=wp.transform),
    joint_X_c: wp.array(dtype=wp.transform),
    joint_axis: wp.array(dtype=wp.vec3),
    joint_q: wp.array(dtype=float),
    joint_qd: wp.array(dtype=float),
    body_q: wp.array(dtype=wp.transform),
    body_qd: wp.array(dtype=wp.spatial_vector),
):
    """Forward kinematics of articulation ``a`` from ``joint_q`` / ``joint_qd`` (Newton's public
    convention: the free root's linear velocity is its COM's, world frame) into ``body_q`` and
    ``body_qd`` (COM twists, world): what Newton's ``eval_fk`` writes for it, with the same
    operations (the root's twist is its joint velocity in the root joint's parent frame; Newton's
    COM / origin shifts add zeros, the COMs being at the body origins)."""
    start = articulation_start[a]
    c0 = joint_q_start[start]
    d0 = joint_qd_start[start]
    X_pj = joint_X_p[start]
    X_j = wp.transform(
        wp.vec3(joint_q[c0 + 0], joint_q[c0 + 1], joint_q[c0 + 2]),
        wp.quat(joint_q[c0 + 3], joint_q[c0 + 4], joint_q[c0 + 5], joint_q[c0 + 6]),
    )
    root = joint_child[start]
    body_q[root] = X_pj * X_j * wp.transform_inverse(joint_X_c[start])
    body_qd[root] = wp.spatial_vector(
        wp.transform_vector(X_pj, wp.vec3(joint_qd[d0 + 0], joint_qd[d0 + 1], joint_qd[d0 + 2])),
        wp.transform_vector(X_pj, wp.vec3(joint_qd[d0 + 3], joint_qd[d0 + 4], joint_qd[d0 + 5])),
    )
    for i in range(start + 1, articulation_end[a]):
        parent = joint_child[joint_ancestor[i]]
        dof = joint_qd_start[i]
        X_k, tw_k = hinge_child_state(body_q[parent], body_qd[parent], joint_X_p[i], joint_X_c[i], joint_axis[dof],
                                      joint_q[joint_q_start[i]], joint_qd[dof])
        body_q[joint_child[i]] = X_k
        body_qd[joint_child[i]] = tw_k


@wp.func
def featherstone_articulation(
    a: int,
    articulation_start: wp.array(dtype=int),
    articulation_end: wp.array(dtype=int),
    joint_q_start: wp.array(dtype=int),
    joint_qd_start: wp.array(dtype=int),
    joint_ancestor: wp.array(dtype=int),
    joint_child: wp.array(dtype=int),
    joint_X_p: wp.array(dtype=wp.transform),
    joint_X_c: wp.array(dtype=wp.transform),
    joint_axis: wp.array(dtype=wp.vec3),
    body_mass: wp.array(dtype=float),
    body_inertia: wp.array(dtype=wp.mat33),
    body_world: wp.array(dtype=wp.int32),
    gravity: wp.array(dtype=wp.vec3),
    joint_limit_lower: wp.array(dtype=float),
    joint_limit_upper: wp.array(dtype=float),
    joint_limit_ke: wp.array(dtype=float),
    joint_limit_kd: wp.array(dtype=float),
    joint_damping: wp.array(dtype=float),
    joint_armature: wp.array(dtype=float),
    joint_f: wp.array(dtype=float),
    joint_q: wp.array(dtype=float),
    joint_qd: wp.array(dtype=float),
    body_f: wp.array(dtype=wp.spatial_vector),
    dt: float,
    refresh: int,
    # outputs
    body_q_in: wp.array(dtype=wp.transform),
    L: wp.array3d(dtype=float),
    joint_q_out: wp.array(dtype=float),
    joint_qd_out: wp.array(dtype=float),
    body_q_out: wp.array(dtype=wp.transform),
    body_qd_out: wp.array(dtype=wp.spatial_vector),
):
    """One Featherstone step of articulation ``a`` (module docstring): reads ``joint_q``,
    ``joint_qd`` (public convention), ``body_f`` (COM wrenches, world) and ``joint_f`` (dofs)
    [SI]; writes ``body_q_in`` (the input's poses), ``L[a]`` (when ``refresh`` is 1: the
    Cholesky factor of H + armature, rows and columns 0..n-1) and the new ``joint_q_out``,
    ``joint_qd_out``, ``body_q_out``, ``body_qd_out``."""
    start = articulation_start[a]
    end = articulation_end[a]
    nb = end - start
    d0 = joint_qd_start[start]
    c0 = joint_q_start[start]
    n = joint_qd_start[end] - d0

    X = wp.empty(shape=MAX_BODIES, dtype=wp.transform)  # body poses (COM frames), world
    v = wp.empty(shape=MAX_BODIES, dtype=wp.spatial_vector)  # twists, solve frame
    acc = wp.empty(shape=MAX_BODIES, dtype=wp.spatial_vector)  # velocity-product accelerations
    f = wp.empty(shape=MAX_BODIES, dtype=wp.spatial_vector)  # bias forces
    ft = wp.zeros(shape=MAX_BODIES, dtype=wp.spatial_vector)  # the children's transmitted wrenches
    Ic = wp.empty(shape=MAX_BODIES, dtype=wp.spatial_matrix)  # spatial (then composite) inertias
    S = wp.empty(shape=MAX_DOFS, dtype=wp.spatial_vector)  # motion subspace columns, solve frame
    qd = wp.empty(shape=MAX_DOFS, dtype=float)  # internal joint velocities
    tau = wp.empty(shape=MAX_DOFS, dtype=float)
    qdd = wp.empty(shape=MAX_DOFS, dtype=float)

    # 1. forward kinematics of the input: X_wc = X_wp X_pj X_j(q) X_cj^-1
    root_q = wp.transform(
        wp.vec3(joint_q[c0 + 0], joint_q[c0 + 1], joint_q[c0 + 2]),
        wp.quat(joint_q[c0 + 3], joint_q[c0 + 4], joint_q[c0 + 5], joint_q[c0 + 6]),
    )
    X_root_pj = joint_X_p[start]
    X[0] = X_root_pj * root_q * wp.transform_inverse(joint_X_c[start])
    for k in range(1, nb):
        i = start + k
        p = joint_ancestor[i] - start
        X_j = wp.transform(wp.vec3(), wp.quat_from_axis_angle(joint_axis[joint_qd_start[i]], joint_q[joint_q_start[i]]))
        X[k] = X[p] * joint_X_p[i] * X_j * wp.transform_inverse(joint_X_c[i])
    for k in range(nb):
        body_q_in[joint_child[start + k]] = X[k]

    # 2. the root's internal velocity; hinges' are their public rates
    origin = wp.transform_get_translation(X[0])  # solve frame origin: the root COM
    omega0 = wp.vec3(joint_qd[d0 + 3], joint_qd[d0 + 4], joint_qd[d0 + 5])
    v_int = free_public_to_internal(wp.vec3(joint_qd[d0 + 0], joint_qd[d0 + 1], joint_qd[d0 + 2]), omega0,
                                    X_root_pj, origin)
    for e in range(3):
        qd[e] = v_int[e]
        qd[3 + e] = omega0[e]
    for e in range(6, n):
        qd[e] = joint_qd[d0 + e]

    # 3. RNEA with qdd = 0, forward: twists, accelerations, bias forces
    for k in range(nb):
        i = start + k
        child = joint_child[i]
        X_wpj = X_root_pj
        if k > 0:
            X_wpj = X[joint_ancestor[i] - start] * joint_X_p[i]
        X_wpj_s = wp.transform(wp.transform_get_translation(X_wpj) - origin, wp.transform_get_rotation(X_wpj))
        v_j = wp.spatial_vector()
        v_parent = wp.spatial_vector()
        a_parent = wp.spatial_vector()
        if k == 0:
            v_j = transform_twist(X_wpj_s, wp.spatial_vector(qd[0], qd[1], qd[2], qd[3], qd[4], qd[5]))
            for e in range(6):
                unit = wp.spatial_vector()
                unit[e] = 1.0
                S[e] = transform_twist(X_wpj_s, unit)
        else:
            p = joint_ancestor[i] - start
            v_parent = v[p]
            a_parent = acc[p]
            e = joint_qd_start[i] - d0
            S[e] = transform_twist(X_wpj_s, wp.spatial_vector(wp.vec3(), joint_axis[joint_qd_start[i]]))
            v_j = S[e] * qd[e]
        v_k = v_parent + v_j
        a_k = a_parent + motion_cross(v_k, v_j)
        m = body_mass[child]
        x_com = wp.transform_get_translation(X[k]) - origin
        I_k = spatial_inertia_at(m, body_inertia[child], wp.transform_get_rotation(X[k]), x_com)
        f_g = m * gravity[body_world[child]]
        v[k] = v_k
        acc[k] = a_k
        Ic[k] = I_k
        f[k] = I_k * a_k + force_cross(v_k, I_k * v_k) - wp.spatial_vector(f_g, wp.cross(x_com, f_g))

    # 3. backward: minus the external wrench, tau, the wrench each joint passes to its parent
    for offset in range(nb):
        k = nb - 1 - offset
        i = start + k
        child = joint_child[i]
        f_ext = body_f[child]
        if k == 0:  # the free root's joint_f is a COM wrench on its body (Newton's public convention)
            f_ext = f_ext + wp.spatial_vector(joint_f[d0 + 0], joint_f[d0 + 1], joint_f[d0 + 2],
                                              joint_f[d0 + 3], joint_f[d0 + 4], joint_f[d0 + 5])
        force = wp.spatial_top(f_ext)
        x_com = wp.transform_get_translation(X[k]) - origin
        f_k = f[k] + ft[k] - wp.spatial_vector(force, wp.spatial_bottom(f_ext) + wp.cross(x_com, force))
        if k == 0:
            for e in range(6):
                tau[e] = -wp.dot(S[e], f_k)
        else:
            dof = joint_qd_start[i]
            e = dof - d0
            drive = hinge_passive_torque(joint_q[joint_q_start[i]], qd[e], joint_limit_lower[dof],
                                         joint_limit_upper[dof], joint_limit_ke[dof], joint_limit_kd[dof],
                                         joint_damping[dof])
            tau[e] = -wp.dot(S[e], f_k) + drive + joint_f[dof]
            p = joint_ancestor[i] - start
            ft[p] = ft[p] + f_k

    # 4. H = S^T Ic S (+ armature) and its Cholesky factor, in place in L[a]
    if refresh != 0:
        for offset in range(nb - 1):
            k = nb - 1 - offset
            p = joint_ancestor[start + k] - start
            Ic[p] = Ic[p] + Ic[k]
        for r in range(n):
            for c in range(r + 1):
                L[a, r, c] = 0.0
        for k in range(nb):
            i = start + k
            e0 = joint_qd_start[i] - d0
            e1 = joint_qd_start[i + 1] - d0
            for e in range(e0, e1):
                F = Ic[k] * S[e]
                for g in range(e0, e + 1):  # this joint's dofs
                    L[a, e, g] = wp.dot(S[g], F)
                j = joint_ancestor[i]
                while j != -1:  # the ancestors' dofs
                    for g in range(joint_qd_start[j] - d0, joint_qd_start[j + 1] - d0):
                        L[a, e, g] = wp.dot(S[g], F)
                    j = joint_ancestor[j]
        for c in range(n):
            s = L[a, c, c] + joint_armature[d0 + c]
            for k in range(c):
                l_ck = L[a, c, k]
                s -= l_ck * l_ck
            s = wp.sqrt(s)
            inv_s = 1.0 / s
            L[a, c, c] = s
            for r in range(c + 1, n):
                t = L[a, r, c]
                for k in range(c):
                    t -= L[a, r, k] * L[a, c, k]
                L[a, r, c] = t * inv_s

    # 5. qdd = (L L^T)^-1 tau
    for r in range(n):
        s = tau[r]
        for c in range(r):
            s -= L[a, r, c] * qdd[c]
        qdd[r] = s / L[a, r, r]
    for offset in range(n):
        r = n - 1 - offset
        s = qdd[r]
        for c in range(r + 1, n):
            s -= L[a, c, r] * qdd[c]
        qdd[r] = s / L[a, r, r]

    # 6. semi-implicit Euler: hinges qd += qdd dt, q += qd dt; the root by its COM
    for k in range(1, nb):
        i = start + k
        e = joint_qd_start[i] - d0
        qd_new = qd[e] + qdd[e] * dt
        joint_qd_out[d0 + e] = qd_new  # hinge rates: internal = public
        joint_q_out[joint_q_start[i]] = joint_q[joint_q_start[i]] + qd_new * dt
    v_origin0 = wp.vec3(qd[0], qd[1], qd[2])
    omega = wp.vec3(qd[3], qd[4], qd[5])
    a_origin0 = wp.vec3(qdd[0], qdd[1], qdd[2])
    alpha = wp.vec3(qdd[3], qdd[4], qdd[5])
    p_root = wp.transform_get_translation(root_q)
    r_root = wp.transform_get_rotation(root_q)
    r_com = wp.transform_point(wp.transform_inverse(joint_X_c[start]), wp.vec3())
    x_c = p_root + wp.quat_rotate(r_root, r_com)
    v_c = v_origin0 + wp.cross(omega, x_c)
    a_c = a_origin0 + wp.cross(alpha, x_c) + wp.cross(omega, v_c)
    omega_new = omega + alpha * dt
    v_c_new = v_c + a_c * dt
    r_new = wp.normalize(r_root + wp.quat(omega_new, 0.0) * r_root * 0.5 * dt)
    x_c_new = x_c + v_c_new * dt
    p_new = x_c_new - wp.quat_rotate(r_new, r_com)
    v_parent_new = v_c_new - wp.cross(omega_new, x_c_new)
    for e in range(3):
        joint_q_out[c0 + e] = p_new[e]
    joint_q_out[c0 + 3] = r_new[0]
    joint_q_out[c0 + 4] = r_new[1]
    joint_q_out[c0 + 5] = r_new[2]
    joint_q_out[c0 + 6] = r_new[3]

    # 7. forward kinematics of the output with public (COM, world) twists
    X_j0 = wp.transform(p_new, r_new)
    X0 = X_root_pj * X_j0 * wp.transform_inverse(joint_X_c[start])
    x0 = wp.transform_get_translation(X0)
    v_j_world = transform_twist(X_root_pj, wp.spatial_vector(v_parent_new, omega_new))
    tw = wp.spatial_vector(velocity_at_point(v_j_world, x0), wp.spatial_bottom(v_j_world))
    X[0] = X0
    v[0] = tw
    body_q_out[joint_child[start]] = X0
    body_qd_out[joint_child[start]] = tw
    for k in range(1, nb):
        i = start + k
        p = joint_ancestor[i] - start
        dof = joint_qd_start[i]
        X_k, tw_k = hinge_child_state(X[p], v[p], joint_X_p[i], joint_X_c[i], joint_axis[dof],
                                      joint_q_out[joint_q_start[i]], joint_qd_out[dof])
        X[k] = X_k
        v[k] = tw_k
        body_q_out[joint_child[i]] = X_k
        body_qd_out[joint_child[i]] = tw_k

    # the root's public velocity: its COM's, from the new pose
    v_pub = v_parent_new + wp.cross(omega_new, wp.quat_rotate_inv(wp.transform_get_rotation(X_root_pj),
                                                                 x0 - wp.transform_get_translation(X_root_pj)))
    for e in range(3):
        joint_qd_out[d0 + e] = v_pub[e]
        joint_qd_out[d0 + 3 + e] = omega_new[e]


@wp.kernel(enable_backward=False)
def featherstone_step(
    articulation_start: wp.array(dtype=int),
    articulation_end: wp.array(dtype=int),
    joint_q_start: wp.array(dtype=int),
    joint_qd_start: wp.array(dtype=int),
    joint_ancestor: wp.array(dtype=int),
    joint_child: wp.array(dtype=int),
    joint_X_p: wp.array(dtype=wp.transform),
    joint_X_c: wp.array(dtype=wp.transform),
    joint_axis: wp.array(dtype=wp.vec3),
    body_mass: wp.array(dtype=float),
    body_inertia: wp.array(dtype=wp.mat33),
    body_world: wp.array(dtype=wp.int32),
    gravity: wp.array(dtype=wp.vec3),
    joint_limit_lower: wp.array(dtype=float),
    joint_limit_upper: wp.array(dtype=float),
    joint_limit_ke: wp.array(dtype=float),
    joint_limit_kd: wp.array(dtype=float),
    joint_damping: wp.array(dtype=float),
    joint_armature: wp.array(dtype=float),
    joint_f: wp.array(dtype=float),
    joint_q: wp.array(dtype=float),
    joint_qd: wp.array(dtype=float),
    body_f: wp.array(dtype=wp.spatial_vector),
    dt: float,
    refresh: int,
    # outputs
    body_q_in: wp.array(dtype=wp.transform),
    L: wp.array3d(dtype=float),
    joint_q_out: wp.array(dtype=float),
    joint_qd_out: wp.array(dtype=float),
    body_q_out: wp.array(dtype=wp.transform),
    body_qd_out: wp.array(dtype=wp.spatial_vector),
):
    """One Featherstone step of articulation ``tid`` (``featherstone_articulation``)."""
    featherstone_articulation(wp.tid(), articulation_start, articulation_end, joint_q_start, joint_qd_start,
                              joint_ancestor, joint_child, joint_X_p, joint_X_c, joint_axis, body_mass, body_inertia,
                              body_world, gravity, joint_limit_lower, joint_limit_upper, joint_limit_ke, joint_limit_kd,
                              joint_damping, joint_armature, joint_f, joint_q, joint_qd, body_f, dt, refresh, body_q_in,
                              L, joint_q_out, joint_qd_out, body_q_out, body_qd_out)
