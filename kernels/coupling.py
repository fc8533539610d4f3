"""Two-way coupling between bones (Newton rigid bodies) and their lattice nodes (``@wp.kernel`` only).

Each bone's body frame has its origin at the bone's centre of mass, so ``body_q`` translation is
the COM and ``body_qd`` = (COM linear velocity, angular velocity), both in world frame.

Tissue damping (rate c [1/s]) is the one term that ties every soft node to a bone: each soft node i
is damped toward the rigid motion of its attached bone b, u_i = v_i - (v_b + w_b x r_i),
r_i = x_i - com_b, and b takes the reaction. Explicit, it is unstable once the damped soft mass
and its second moment are large against the bone's mass and inertia (a 2-voxel bone under a 360-
voxel column exploded in 7 substeps): the bone's relative-velocity mode is multiplied by
1 - c dt (1 + m_soft / M_b) (and likewise for rotation), whose magnitude passes 1 for small bones.
Here it is backward Euler on the group (bone b + its soft nodes) with the bone's own spatial
inertia M_b (6x6 about its COM) and the nodes' masses, every other force explicit: with
v*_i the node velocities after the other forces and xi*_b the bone's twist after its nodes'
forces and gravity (its joints' are Featherstone's), the implicit twist xi^_b solves

    (M_b + alpha S_b) xi^_b = M_b xi*_b + alpha P_b,   alpha = c dt / (1 + c dt),

S_b = sum m_i G_i^T G_i the soft nodes' spatial inertia about com_b and P_b = sum m_i G_i^T v*_i
their spatial momentum (G_i xi = v + w x r_i); each node gets v_i = v*_i - alpha (v*_i - G_i xi^_b)
and the bone the opposite wrench, W_b = M_b (xi^_b - xi*_b) / dt (equal and opposite to the nodes'
momentum change: momentum and angular momentum are conserved).

Stability (by construction, for every c, dt and mass ratio): as a force this is F = -K y on the
group's velocities y, K = (M - M (M + dt D)^-1 M) / dt with M the group's mass matrix and D >= 0
the damping matrix, so every eigenvalue of dt M^-1 K is dt lambda / (1 + dt lambda) in [0, 1):
one substep multiplies every damped mode by a factor in (0, 1], never overshooting. Featherstone
applies W_b to the articulated skeleton, whose joint-space mass matrix J^T blockdiag(M_b) J +
armature is at least the bones' own (a body's effective inertia only grows when joints tie it to
others), so by the Rayleigh quotient the factor stays in (0, 1] for the joined bones too.
"""

import warp as wp


@wp.kernel
def bone_node_kinematics(
    bone_node: wp.array(dtype=wp.int32),
    node_body: wp.array(dtype=wp.int32),
    node_local: wp.array(dtype=wp.vec3),
    body_q: wp.array(dtype=wp.transform),
    body_qd: wp.array(dtype=wp.spatial_vector),
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
):
    """Place bone node ``bone_node[t]`` on its bone: x = X_b p_local, v = v_com + w x (x - com)."""
    i = bone_node[wp.tid()]
    b = node_body[i]
    X = body_q[b]
    p = wp.transform_point(X, node_local[i])
    com = wp.transform_get_translation(X)
    twist = body_qd[b]
    x[i] = p
    v[i] = wp.spatial_top(twist) + wp.cross(wp.spatial_bottom(twist), p - com)


@wp.func
def add_wrench_node(
    i: int,
    com: wp.vec3,
    node_body: wp.array(dtype=wp.int32),
    node_mass: wp.array(dtype=float),
    x: wp.array(dtype=wp.vec3),
    v_free: wp.array(dtype=wp.vec3),
    f: wp.array(dtype=wp.vec3),
    anchor: wp.array(dtype=wp.vec4),
    force: wp.vec3,
    torque: wp.vec3,
    touching: int,
    mass: float,
    first: wp.vec3,
    second: wp.mat33,
    linear: wp.vec3,
    angular: wp.vec3,
):
    """Node i's share of the bone-wrench partial sums (``bone_wrench_partial``) added to them: a
    bone node's force, torque about ``com`` and contact; a soft node's mass, first and second
    moments about ``com`` and spatial momentum. Returns the eight sums in their argument order."""
    r = x[i] - com
    if node_body[i] >= 0:
        fi = f[i]
        force += fi
        torque += wp.cross(r, fi)
        if anchor[i][3] > 0.5:
            touching += 1
    else:
        m = node_mass[i]
        mv = m * v_free[i]
        mass += m
        first += m * r
        second += m * (wp.dot(r, r) * wp.identity(n=3, dtype=float) - wp.outer(r, r))
        linear += mv
        angular += wp.cross(r, mv)
    return force, torque, touching, mass, first, second, linear, angular


@wp.func
def sum_chunk_nodes(
    t: int,
    end: int,
    step: int,
    com: wp.vec3,
    wrench_node: wp.array(dtype=wp.int32),
    node_body: wp.array(dtype=wp.int32),
    node_mass: wp.array(dtype=float),
    x: wp.array(dtype=wp.vec3),
    v_free: wp.array(dtype=wp.vec3),
    f: wp.array(dtype=wp.vec3),
    anchor: wp.array(dtype=wp.vec4),
):
    """The eight bone-wrench partial sums (``add_wrench_node``) over the wrench nodes
    ``wrench_node[t], wrench_node[t + step], ...`` before ``end``, in that order."""
    force, torque, touching = wp.vec3(0.0), wp.vec3(0.0), int(0)
    mass, first, second = float(0.0), wp.vec3(0.0), wp.mat33(0.0)
    linear, angular = wp.vec3(0.0), wp.vec3(0.0)
    while t < end:  # a while loop: Warp's runtime ``range`` costs more per iteration on CPUs
        force, torque, touching, mass, first, second, linear, angular = add_wrench_node(
            wrench_node[t], com, node_body, node_mass, x, v_free, f, anchor,
            force, torque, touching, mass, first, second, linear, angular)
        t += step
    return force, torque, touching, mass, first, second, linear, angular


@wp.func
def store_partials(
    c: int,
    force: wp.vec3,
    torque: wp.vec3,
    touching: int,
    mass: float,
    first: wp.vec3,
    second: wp.mat33,
    linear: wp.vec3,
    angular: wp.vec3,
    partial: wp.array(dtype=wp.spatial_vector),
    partial_contacts: wp.array(dtype=wp.int32),
    partial_soft_mass: wp.array(dtype=wp.vec4),
    partial_soft_second: wp.array(dtype=wp.mat33),
    partial_soft_momentum: wp.array(dtype=wp.spatial_vector),
):
    """Chunk c's sums into the reduction's five arrays (the soft mass and first moment as a vec4)."""
    partial[c] = wp.spatial_vector(force, torque)
    partial_contacts[c] = touching
    partial_soft_mass[c] = wp.vec4(first[0], first[1], first[2], mass)
    partial_soft_second[c] = second
    partial_soft_momentum[c] = wp.spatial_vector(linear, angular)


@wp.kernel
def bone_wrench_partial(
    chunk_body: wp.array(dtype=wp.int32),
    chunk_start: wp.array(dtype=wp.int32),
    wrench_node: wp.array(dtype=wp.int32),
    node_body: wp.array(dtype=wp.int32),
    node_mass: wp.array(dtype=float),
    x: wp.array(dtype=wp.vec3),
    v_free: wp.array(dtype=wp.vec3),
    f: wp.array(dtype=wp.vec3),
    anchor: wp.array(dtype=wp.vec4),
    body_q: wp.array(dtype=wp.transform),
    partial: wp.array(dtype=wp.spatial_vector),
    partial_contacts: wp.array(dtype=wp.int32),
    partial_soft_mass: wp.array(dtype=wp.vec4),
    partial_soft_second: wp.array(dtype=wp.mat33),
    partial_soft_momentum: wp.array(dtype=wp.spatial_vector),
):
    """Over the nodes ``wrench_node[chunk_start[c]:chunk_start[c+1]]`` (a bone's own nodes, and
    the soft nodes attached to it when tissue damping is on): the wrench (sum f, sum (x - com) x f)
    of its own nodes, how many of them touch the terrain (contact state ``anchor[i][3]`` > 0,
    ``kernels.contact``), and the soft nodes' moments about the bone's COM for the implicit tissue
    damping: (sum m r, sum m) as a vec4, sum m (|r|^2 I - r r^T), and the spatial momentum
    (sum m v*, sum m r x v*), r = x - com, v* = ``v_free`` (their velocity before the damping).
    One thread per chunk, in node order (``sum_chunk_nodes``).

    Nodes are sorted by bone and chunks never straddle two bones; summing in a fixed order makes
    the reduction deterministic (no float atomics).
    """
    c = wp.tid()
    com = wp.transform_get_translation(body_q[chunk_body[c]])
    force, torque, touching, mass, first, second, linear, angular = sum_chunk_nodes(
        chunk_start[c], chunk_start[c + 1], 1, com, wrench_node, node_body, node_mass, x, v_free, f, anchor)
    store_partials(c, force, torque, touching, mass, first, second, linear, angular, partial, partial_contacts,
                   partial_soft_mass, partial_soft_second, partial_soft_momentum)


@wp.kernel
def bone_wrench_partial_block(
    chunk_body: wp.array(dtype=wp.int32),
    chunk_start: wp.array(dtype=wp.int32),
    wrench_node: wp.array(dtype=wp.int32),
    node_body: wp.array(dtype=wp.int32),
    node_mass: wp.array(dtype=float),
    x: wp.array(dtype=wp.vec3),
    v_free: wp.array(dtype=wp.vec3),
    f: wp.array(dtype=wp.vec3),
    anchor: wp.array(dtype=wp.vec4),
    body_q: wp.array(dtype=wp.transform),
    partial: wp.array(dtype=wp.spatial_vector),
    partial_contacts: wp.array(dtype=wp.int32),
    partial_soft_mass: wp.array(dtype=wp.vec4),
    partial_soft_second: wp.array(dtype=wp.mat33),
    partial_soft_momentum: wp.array(dtype=wp.spatial_vector),
):
    """``bone_wrench_partial`` with a block of threads per chunk (``wp.launch_tiled``): lane k
    sums the chunk's nodes k, k + block, k + 2 block, ... and the block adds the lanes' sums
    (``wp.tile_sum``, a tree in a fixed order for a given block size, no atomics). Adjacent lanes
    read adjacent nodes, and a chunk can be long without one thread walking it alone. On the CPU
    a block is one thread, so the sums are ``bone_wrench_partial``'s, bit for bit."""
    c, lane = wp.tid()
    com = wp.transform_get_translation(body_q[chunk_body[c]])
    force, torque, touching, mass, first, second, linear, angular = sum_chunk_nodes(
        chunk_start[c] + lane, chunk_start[c + 1], wp.block_dim(), com, wrench_node, node_body, node_mass, x, v_free,
        f, anchor)
    force = wp.tile_sum(wp.tile(force, preserve_type=True))[0]
    torque = wp.tile_sum(wp.tile(torque, preserve_type=True))[0]
    touching = wp.tile_sum(wp.tile(touching))[0]
    mass = wp.tile_sum(wp.tile(mass))[0]
    first = wp.tile_sum(wp.tile(first, preserve_type=True))[0]
    second = wp.tile_sum(wp.tile(second, preserve_type=True))[0]
    linear = wp.tile_sum(wp.tile(linear, preserve_type=True))[0]
    angular = wp.tile_sum(wp.tile(angular, preserve_type=True))[0]
    if lane == 0:
        store_partials(c, force, torque, touching, mass, first, second, linear, angular, partial, partial_contacts,
                       partial_soft_mass, partial_soft_second, partial_soft_momentum)


@wp.func
def sum_partials(
    start: int,
    end: int,
    partial: wp.array(dtype=wp.spatial_vector),
    partial_contacts: wp.array(dtype=wp.int32),
    partial_soft_mass: wp.array(dtype=wp.vec4),
    partial_soft_second: wp.array(dtype=wp.mat33),
    partial_soft_momentum: wp.array(dtype=wp.spatial_vector),
):
    """The five partial sums of the bone-wrench reduction added up over rows ``start:end``, in order."""
    total = wp.spatial_vector()
    touching = int(0)
    soft = wp.vec4(0.0)
    second = wp.mat33(0.0)
    momentum = wp.spatial_vector()
    for c in range(start, end):
        total += partial[c]
        touching += partial_contacts[c]
        soft += partial_soft_mass[c]
        second += partial_soft_second[c]
        momentum += partial_soft_momentum[c]
    return total, touching, soft, second, momentum


@wp.kernel
def bone_wrench_group(
    group_start: wp.array(dtype=wp.int32),
    partial: wp.array(dtype=wp.spatial_vector),
    partial_contacts: wp.array(dtype=wp.int32),
    partial_soft_mass: wp.array(dtype=wp.vec4),
    partial_soft_second: wp.array(dtype=wp.mat33),
    partial_soft_momentum: wp.array(dtype=wp.spatial_vector),
    group_wrench: wp.array(dtype=wp.spatial_vector),
    group_contacts: wp.array(dtype=wp.int32),
    group_soft_mass: wp.array(dtype=wp.vec4),
    group_soft_second: wp.array(dtype=wp.mat33),
    group_soft_momentum: wp.array(dtype=wp.spatial_vector),
):
    """The middle level of the bone-wrench reduction: each of ``bone_wrench_partial``'s five sums
    added up over the chunks ``group_start[g]:group_start[g+1]`` (one bone's, in a fixed order)."""
    g = wp.tid()
    total, touching, soft, second, momentum = sum_partials(
        group_start[g], group_start[g + 1], partial, partial_contacts, partial_soft_mass, partial_soft_second,
        partial_soft_momentum)
    group_wrench[g] = total
    group_contacts[g] = touching
    group_soft_mass[g] = soft
    group_soft_second[g] = second
    group_soft_momentum[g] = momentum


@wp.kernel
def bone_wrench_sum(
    body_group_start: wp.array(dtype=wp.int32),
    partial: wp.array(dtype=wp.spatial_vector),
    partial_contacts: wp.array(dtype=wp.int32),
    partial_soft_mass: wp.array(dtype=wp.vec4),
    partial_soft_second: wp.array(dtype=wp.mat33),
    partial_soft_momentum: wp.array(dtype=wp.spatial_vector),
    body_mass: wp.array(dtype=float),
    body_inertia: wp.array(dtype=wp.mat33),
    body_q: wp.array(dtype=wp.transform),
    body_qd: wp.array(dtype=wp.spatial_vector),
    tissue_damping: float,
    gravity: wp.vec3,
    dt: float,
    body_f: wp.array(dtype=wp.spatial_vector),
    body_contact_mass: wp.array(dtype=float),
    body_damped_twist: wp.array(dtype=wp.spatial_vector),
):
    """body_f[b] = sum of the wrenches of bone b's groups of chunks (``bone_wrench_group``; the
    inputs named ``partial*`` are those group sums, in a fixed order) plus the reaction
    of its soft nodes' tissue damping [N, N m]; the mass each of its touching nodes carries in the
    next substep's contact damping: M_b / (touching nodes) [kg] (the whole M_b while none touches:
    the first node to land); and the bone's implicit twist xi^_b that the damping drives its soft
    nodes toward (module docstring).

    The 6x6 system (M_b + alpha S) xi^ = M_b xi* + alpha P (xi* the bone's twist after its
    nodes' forces and gravity, as if it were free: a body falling with its tissue is not damped),
    with M_b = diag(M I, I_w) and
    S = [[m I, -[s]x], [[s]x, J]] (s = sum m r, J = sum m (|r|^2 I - r r^T)), is solved by its
    Schur complement on the angular part: with a = M + alpha m,
    (I_w + alpha J + alpha^2 / a [s]x [s]x) w^ = L - alpha / a s x p,  v^ = (p + alpha s x w^) / a,
    (p, L) the right-hand side's linear and angular parts. The complement is symmetric positive
    definite (I_w > 0, and J + alpha / a [s]x[s]x >= 0 since a >= alpha m), so the solve is defined
    for every body, tissue or none.
    """
    b = wp.tid()
    total, touching, soft, second, momentum = sum_partials(
        body_group_start[b], body_group_start[b + 1], partial, partial_contacts, partial_soft_mass,
        partial_soft_second, partial_soft_momentum)
    twist = body_qd[b]
    damped = twist
    if tissue_damping > 0.0:
        h = tissue_damping * dt
        alpha = h / (1.0 + h)
        M = body_mass[b]
        R = wp.quat_to_matrix(wp.transform_get_rotation(body_q[b]))
        inertia = R * body_inertia[b] * wp.transpose(R)  # about the COM, world axes
        s = wp.vec3(soft[0], soft[1], soft[2])
        a = M + alpha * soft[3]
        # the bone's momentum after this substep's other forces on it (its nodes' and gravity;
        # the joints' are left to Featherstone): M_b xi* = M_b xi + dt (f + M g, tau)
        p_star = M * wp.spatial_top(twist) + dt * (wp.spatial_top(total) + M * gravity)
        L_star = inertia * wp.spatial_bottom(twist) + dt * wp.spatial_bottom(total)
        p = p_star + alpha * wp.spatial_top(momentum)
        L = L_star + alpha * wp.spatial_bottom(momentum)
        eye = wp.identity(n=3, dtype=float)
        ss = wp.outer(s, s) - wp.dot(s, s) * eye  # [s]x [s]x
        schur = inertia + alpha * second + (alpha * alpha / a) * ss
        w_hat = wp.inverse(schur) * (L - (alpha / a) * wp.cross(s, p))
        v_hat = (p + alpha * wp.cross(s, w_hat)) / a
        damped = wp.spatial_vector(v_hat, w_hat)
        # the reaction of the nodes' damping: M_b (xi^ - xi*) / dt
        total += wp.spatial_vector(M * v_hat - p_star, inertia * w_hat - L_star) / dt
    body_f[b] = total
    body_contact_mass[b] = body_mass[b] / float(wp.max(touching, 1))
    body_damped_twist[b] = damped


@wp.kernel
def tissue_damping_apply(
    node_body: wp.array(dtype=wp.int32),
    node_attached: wp.array(dtype=wp.int32),
    node_robot: wp.array(dtype=wp.int32),
    robot_frozen: wp.array(dtype=wp.int32),
    x: wp.array(dtype=wp.vec3),
    body_q: wp.array(dtype=wp.transform),
    body_damped_twist: wp.array(dtype=wp.spatial_vector),
    tissue_damping: float,
    dt: float,
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
):
    """The implicit tissue damping of soft node i (module docstring): with xi^ the implicit twist
    of its attached bone (``bone_wrench_sum``) and u = v* - (v^ + w^ x r) its velocity relative to
    that motion, v' = v* - alpha u and x' = x* - dt alpha u (alpha = c dt / (1 + c dt)), so that
    the relative velocity is divided by 1 + c dt (backward Euler). ``x_out``, ``v_out`` hold the
    node's x*, v* from the lattice step and are updated in place; bone nodes and frozen robots'
    nodes are left alone."""
    i = wp.tid()
    if node_body[i] >= 0 or robot_frozen[node_robot[i]] != 0:
        return
    b = node_attached[i]
    h = tissue_damping * dt
    alpha = h / (1.0 + h)
    twist = body_damped_twist[b]
    r = x[i] - wp.transform_get_translation(body_q[b])
    vi = v_out[i]
    delta = -alpha * (vi - (wp.spatial_top(twist) + wp.cross(wp.spatial_bottom(twist), r)))
    v_out[i] = vi + delta
    x_out[i] = x_out[i] + dt * delta
