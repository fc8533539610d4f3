"""Per-robot reductions, fault detection and freezing (``@wp.kernel`` / ``@wp.func`` only).

Fault flags are written with plain stores of the value 1 (every writer writes the same value), so
the result is deterministic without atomics.
"""

import warp as wp


@wp.func
def vec_ok(p: wp.vec3, limit: float):
    return wp.isfinite(p) and wp.length(p) <= limit


@wp.kernel
def robot_summary_partial(
    chunk_start: wp.array(dtype=wp.int32),
    x: wp.array(dtype=wp.vec3),
    node_mass: wp.array(dtype=float),
    low_height: float,
    weighted_out: wp.array(dtype=wp.vec4),
    low_out: wp.array(dtype=wp.int32),
):
    """Per chunk of nodes (chunks never straddle two robots): (sum m x, sum m) and the count of
    nodes with centre below low_height. Fixed-order sums: deterministic without atomics."""
    c = wp.tid()
    weighted = wp.vec3(0.0)
    mass = float(0.0)
    low = int(0)
    for i in range(chunk_start[c], chunk_start[c + 1]):
        p = x[i]
        weighted += node_mass[i] * p
        mass += node_mass[i]
        if p[2] < low_height:
            low += 1
    weighted_out[c] = wp.vec4(weighted[0], weighted[1], weighted[2], mass)
    low_out[c] = low


@wp.kernel
def robot_summary(
    robot_chunk_start: wp.array(dtype=wp.int32),
    node_start: wp.array(dtype=wp.int32),
    weighted: wp.array(dtype=wp.vec4),
    low: wp.array(dtype=wp.int32),
    com_out: wp.array(dtype=wp.vec3),
    low_fraction_out: wp.array(dtype=float),
):
    """Mass-weighted COM of all voxels [m] and fraction of voxels with centre below the low height, per robot."""
    r = wp.tid()
    total = wp.vec4(0.0)
    count = int(0)
    for c in range(robot_chunk_start[r], robot_chunk_start[r + 1]):
        total += weighted[c]
        count += low[c]
    com_out[r] = wp.vec3(total[0], total[1], total[2]) / wp.max(total[3], 1.0e-12)
    low_fraction_out[r] = float(count) / float(wp.max(node_start[r + 1] - node_start[r], 1))


@wp.kernel
def detect_node_faults(
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    node_robot: wp.array(dtype=wp.int32),
    max_distance: float,
    max_speed: float,
    robot_fault: wp.array(dtype=wp.int32),
):
    """Flag the robot of a node that is non-finite, too far from the origin or too fast."""
    i = wp.tid()
    if not (vec_ok(x[i], max_distance) and vec_ok(v[i], max_speed)):
        robot_fault[node_robot[i]] = 1


@wp.kernel
def detect_body_faults(
    body_q: wp.array(dtype=wp.transform),
    body_qd: wp.array(dtype=wp.spatial_vector),
    body_robot: wp.array(dtype=wp.int32),
    max_distance: float,
    max_speed: float,
    robot_fault: wp.array(dtype=wp.int32),
):
    """Flag the robot of a bone whose pose or twist is non-finite, too far or too fast."""
    b = wp.tid()
    X = body_q[b]
    twist = body_qd[b]
    ok = vec_ok(wp.transform_get_translation(X), max_distance)
    ok = ok and wp.isfinite(wp.transform_get_rotation(X))
    ok = ok and vec_ok(wp.spatial_top(twist), max_speed)
    # angular speed: allow max_speed per 1 cm of lever arm
    ok = ok and vec_ok(wp.spatial_bottom(twist), max_speed * 100.0)
    if not ok:
        robot_fault[body_robot[b]] = 1


@wp.kernel
def latch_faults(robot_fault: wp.array(dtype=wp.int32), robot_frozen: wp.array(dtype=wp.int32)):
    """A faulty robot becomes frozen for good (until reset); the fault flag is consumed."""
    r = wp.tid()
    if robot_fault[r] != 0:
        robot_frozen[r] = 1
        robot_fault[r] = 0


@wp.kernel
def snapshot_or_restore_nodes(
    node_robot: wp.array(dtype=wp.int32),
    robot_frozen: wp.array(dtype=wp.int32),
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    x_saved: wp.array(dtype=wp.vec3),
):
    """Healthy robot: save x. Frozen robot: restore the last healthy x, zero velocity."""
    i = wp.tid()
    if robot_frozen[node_robot[i]] != 0:
        x[i] = x_saved[i]
        v[i] = wp.vec3(0.0)
    else:
        x_saved[i] = x[i]


@wp.kernel
def snapshot_or_restore_coords(
    coord_robot: wp.array(dtype=wp.int32),
    robot_frozen: wp.array(dtype=wp.int32),
    q: wp.array(dtype=float),
    q_saved: wp.array(dtype=float),
):
    """Same as for nodes, for generalized coordinates (joint_q)."""
    c = wp.tid()
    if robot_frozen[coord_robot[c]] != 0:
        q[c] = q_saved[c]
    else:
        q_saved[c] = q[c]


@wp.kernel
def hold_frozen_dofs(
    dof_robot: wp.array(dtype=wp.int32),
    robot_frozen: wp.array(dtype=wp.int32),
    qd: wp.array(dtype=float),
):
    """Frozen robot: zero generalized velocity."""
    d = wp.tid()
    if robot_frozen[dof_robot[d]] != 0:
        qd[d] = 0.0


@wp.kernel
def snapshot_or_restore_bodies(
    body_robot: wp.array(dtype=wp.int32),
    robot_frozen: wp.array(dtype=wp.int32),
    body_q: wp.array(dtype=wp.transform),
    body_qd: wp.array(dtype=wp.spatial_vector),
    body_q_saved: wp.array(dtype=wp.transform),
):
    """Healthy robot: save the bone pose. Frozen: restore it, zero twist."""
    b = wp.tid()
    if robot_frozen[body_robot[b]] != 0:
        body_q[b] = body_q_saved[b]
        body_qd[b] = wp.spatial_vector()
    else:
        body_q_saved[b] = body_q[b]


@wp.func
def hold_frozen_robot(
    r: int,
    coord_start: wp.array(dtype=wp.int32),
    dof_start: wp.array(dtype=wp.int32),
    bone_start: wp.array(dtype=wp.int32),
    joint_q_saved: wp.array(dtype=float),
    body_q_saved: wp.array(dtype=wp.transform),
    joint_q: wp.array(dtype=float),
    joint_qd: wp.array(dtype=float),
    body_q: wp.array(dtype=wp.transform),
    body_qd: wp.array(dtype=wp.spatial_vector),
):
    """Frozen robot r back at its last healthy state: generalized coordinates and bone poses the
    saved ones, generalized velocities and bone twists zero (``*_start`` (R+1,): robot r's rows)."""
    for c in range(coord_start[r], coord_start[r + 1]):
        joint_q[c] = joint_q_saved[c]
    for d in range(dof_start[r], dof_start[r + 1]):
        joint_qd[d] = 0.0
    for b in range(bone_start[r], bone_start[r + 1]):
        body_q[b] = body_q_saved[b]
        body_qd[b] = wp.spatial_vector()
