"""Two-way coupling between bones (Newton rigid bodies) and their lattice nodes (``@wp.kernel`` only).

Each bone's body frame has its origin at the bone's centre of mass, so ``body_q`` translation is
the COM and ``body_qd`` = (COM linear velocity, angular velocity), both in world frame.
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


@wp.kernel
def bone_wrench_partial(
    chunk_body: wp.array(dtype=wp.int32),
    chunk_start: wp.array(dtype=wp.int32),
    wrench_node: wp.array(dtype=wp.int32),
    node_body: wp.array(dtype=wp.int32),
    x: wp.array(dtype=wp.vec3),
    f: wp.array(dtype=wp.vec3),
    anchor: wp.array(dtype=wp.vec4),
    body_q: wp.array(dtype=wp.transform),
    partial: wp.array(dtype=wp.spatial_vector),
    partial_contacts: wp.array(dtype=wp.int32),
):
    """Wrench (sum f, sum (x - com) x f) of the nodes ``wrench_node[chunk_start[c]:chunk_start[c+1]]``
    (a bone's own nodes, and the soft nodes attached to it when tissue damping is on), and how
    many of its own nodes touch the terrain (contact state ``anchor[i][3]`` > 0, ``kernels.contact``).

    Nodes are sorted by bone and chunks never straddle two bones; summing in a fixed order makes
    the reduction deterministic (no float atomics).
    """
    c = wp.tid()
    com = wp.transform_get_translation(body_q[chunk_body[c]])
    force = wp.vec3(0.0)
    torque = wp.vec3(0.0)
    touching = int(0)
    t = chunk_start[c]
    end = chunk_start[c + 1]
    while t < end:  # a while loop: Warp's runtime ``range`` costs more per iteration on CPUs
        i = wrench_node[t]
        fi = f[i]
        force += fi
        torque += wp.cross(x[i] - com, fi)
        if node_body[i] >= 0 and anchor[i][3] > 0.5:
            touching += 1
        t += 1
    partial[c] = wp.spatial_vector(force, torque)
    partial_contacts[c] = touching


@wp.kernel
def bone_wrench_sum(
    body_chunk_start: wp.array(dtype=wp.int32),
    partial: wp.array(dtype=wp.spatial_vector),
    partial_contacts: wp.array(dtype=wp.int32),
    body_mass: wp.array(dtype=float),
    body_f: wp.array(dtype=wp.spatial_vector),
    body_contact_mass: wp.array(dtype=float),
):
    """body_f[b] = sum of the partial wrenches of bone b's chunks (fixed order) [N, N m], and the
    mass each of its touching nodes carries in the next substep's contact damping:
    M_b / (touching nodes) [kg] (the whole M_b while none touches: the first node to land)."""
    b = wp.tid()
    total = wp.spatial_vector()
    touching = int(0)
    for c in range(body_chunk_start[b], body_chunk_start[b + 1]):
        total += partial[c]
        touching += partial_contacts[c]
    body_f[b] = total
    body_contact_mass[b] = body_mass[b] / float(wp.max(touching, 1))
