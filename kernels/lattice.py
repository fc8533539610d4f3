"""Soft lattice: spring forces, gathered per node, terrain contact, symplectic Euler (``@wp.kernel`` only).

The tissue damping, which couples soft nodes to bones, is applied after this update, implicitly
(``kernels/coupling.py``).

Every occupied voxel is a node; every 26-neighbour pair (except bone-bone pairs) is a spring.
Two equivalent update paths, both gathers (no atomics, fixed summation order, deterministic):

- ``lattice_link_forces`` + ``lattice_step``: each spring is evaluated once per substep (by
  the thread of its first node, writing the spring's own slot), then every node sums its
  incident springs' forces.
  Half the arithmetic: the faster path on CPUs.
- ``lattice_step_cells``: each node evaluates its own springs from its neighbours' states, so
  every spring is computed at both ends. No per-spring buffer through memory: the faster path on
  GPUs. The neighbours are looked up in the node's robot's box of cells
  (``eco.sim.layout.cell_grid``), in the link list's order: 4 bytes per node streamed (its cell)
  instead of 4 per link (26 for an inner node), and neighbouring nodes read overlapping cells (on
  an H200, 4% faster than reading the link list, with the same sums bit for bit).

In both, the two ends of a spring get exactly opposite forces (the formula is antisymmetric in
floating point), so the lattice conserves momentum to the last bit.

Spring kinds: 0 face, 1 edge, 2 corner (rest length, stiffness and damping per kind).
Node i's incident springs are ``node_link[node_link_start[i] : node_link_start[i + 1]]``, each
``spring * 2 + side`` (side 0: i is the spring's first node and receives +f, side 1: -f).
The neighbour CSR ``link_start`` / ``link_packed`` (``neighbour * 4 + kind``) serves the strain.
"""

import warp as wp

from .contact import ContactParams, terrain_contact_force

# the lattice update is the hot loop: fast math and no adjoint code
wp.set_module_options(
    {"fast_math": True, "optimization_level": 3, "enable_backward": False}
)


@wp.kernel
def lattice_link_forces(
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    spring_start: wp.array(dtype=wp.int32),
    spring_packed: wp.array(dtype=wp.int32),
    link_rest: wp.vec3,
    link_stiffness: wp.vec3,
    link_damping: wp.vec3,
    spring_force: wp.array(dtype=wp.vec3),
):
    """Force [N] of each spring s = (a, b) on its first node a, one thread per node a over its
    springs ``spring_start[a]:spring_start[a+1]`` (``spring_packed[s]`` = b * 4 + kind):
    f = -(k (|d| - L) + c (v_a - v_b) . n) n, d = x_a - x_b. Node a's x, v are loaded once for
    all its springs (a while loop: Warp's runtime ``range`` costs more per iteration on CPUs)."""
    a = wp.tid()
    xa = x[a]
    va = v[a]
    s = spring_start[a]
    end = spring_start[a + 1]
    while s < end:
        packed = spring_packed[s]
        b = packed >> 2
        kind = packed & 3
        spring_force[s] = spring_force_on(xa, va, x[b], v[b], link_rest[kind], link_stiffness[kind], link_damping[kind])
        s += 1


@wp.func
def spring_force_on(xi: wp.vec3, vi: wp.vec3, xj: wp.vec3, vj: wp.vec3, rest: float, k: float, c: float):
    """Force [N] on node i of the spring (i, j): -(k (|d| - L) + c (v_i - v_j) . n) n, d = x_i - x_j."""
    d = xi - xj
    length_sq = wp.max(wp.dot(d, d), 1.0e-18)
    inv_length = 1.0 / wp.sqrt(length_sq)
    stretch = length_sq * inv_length - rest  # |d| - L
    rate = wp.dot(vi - vj, d) * inv_length  # (v_i - v_j) . n
    return (-(k * stretch + c * rate) * inv_length) * d


@wp.func
def contact_and_integrate(
    i: int,
    xi: wp.vec3,
    vi: wp.vec3,
    f_springs: wp.vec3,
    m: float,
    bone: int,
    body_contact_mass: wp.array(dtype=float),
    gravity: wp.vec3,
    dt: float,
    contact: ContactParams,
    anchor: wp.array(dtype=wp.vec4),
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
    f_out: wp.array(dtype=wp.vec3),
):
    """Add gravity (soft nodes) and terrain contact (``kernels.contact``) to the spring force;
    integrate soft nodes (``bone`` < 0) with symplectic Euler (v' = v + dt f / m, x' = x + dt v');
    bone nodes keep x, v (their motion comes from their bone).

    The tissue damping is not here: it is implicit in the velocity this writes, and applied after
    the bones' reduction (``kernels.coupling.tissue_damping_apply``).

    ``f_out[i]`` is the force the node passes to a bone [N]: a bone node's total force; 0 for a
    soft node."""
    f = f_springs
    carried = m
    if bone < 0:
        f = f + m * gravity
    else:
        carried = body_contact_mass[bone]
    f = f + terrain_contact_force(i, xi, vi, m, carried, dt, contact, anchor)
    if bone < 0:
        v_new = vi + dt / m * f
        v_out[i] = v_new
        x_out[i] = xi + dt * v_new
        f_out[i] = wp.vec3(0.0)
    else:
        v_out[i] = vi
        x_out[i] = xi
        f_out[i] = f


@wp.func
def hold_frozen_node(i: int, xi: wp.vec3, anchor: wp.array(dtype=wp.vec4), x_out: wp.array(dtype=wp.vec3),
                     v_out: wp.array(dtype=wp.vec3), f_out: wp.array(dtype=wp.vec3)):
    """A frozen robot's node stays put, at rest, with no force and no contact."""
    x_out[i] = xi
    v_out[i] = wp.vec3(0.0)
    f_out[i] = wp.vec3(0.0)
    anchor[i] = wp.vec4(0.0)


@wp.kernel
def lattice_step(
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    node_mass: wp.array(dtype=float),
    node_body: wp.array(dtype=wp.int32),
    node_robot: wp.array(dtype=wp.int32),
    robot_frozen: wp.array(dtype=wp.int32),
    body_contact_mass: wp.array(dtype=float),
    node_link_start: wp.array(dtype=wp.int32),
    node_link: wp.array(dtype=wp.int32),
    spring_force: wp.array(dtype=wp.vec3),
    gravity: wp.vec3,
    dt: float,
    contact: ContactParams,
    anchor: wp.array(dtype=wp.vec4),
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
    f_out: wp.array(dtype=wp.vec3),
):
    """One substep for node i from the per-spring forces of ``lattice_link_forces``:
    f = sum of +-spring forces + gravity + contact; soft nodes integrate, bone
    nodes only report f (their motion comes from the bone). Shapes: nodes (V,), springs (S,).
    f_out [N]: what each node passes to a bone (``contact_and_integrate``); it excludes gravity
    on bone nodes (Newton applies it to the bone's mass).
    """
    i = wp.tid()
    xi = x[i]
    vi = v[i]
    if robot_frozen[node_robot[i]] != 0:
        hold_frozen_node(i, xi, anchor, x_out, v_out, f_out)
        return
    # two accumulators (even / odd incidences) break the add latency chain; fixed order, deterministic
    f_even = wp.vec3(0.0)
    f_odd = wp.vec3(0.0)
    start = node_link_start[i]
    end = node_link_start[i + 1]
    l = start
    while l + 1 < end:
        p0 = node_link[l]
        p1 = node_link[l + 1]
        # branch-free sign: +f on the spring's first node, -f on its second
        f_even = f_even + (1.0 - 2.0 * float(p0 & 1)) * spring_force[p0 >> 1]
        f_odd = f_odd + (1.0 - 2.0 * float(p1 & 1)) * spring_force[p1 >> 1]
        l += 2
    if l < end:
        p0 = node_link[l]
        f_even = f_even + (1.0 - 2.0 * float(p0 & 1)) * spring_force[p0 >> 1]
    contact_and_integrate(i, xi, vi, f_even + f_odd, node_mass[i], node_body[i], body_contact_mass, gravity, dt,
                          contact, anchor, x_out, v_out, f_out)


@wp.kernel
def lattice_step_cells(
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    node_mass: wp.array(dtype=float),
    node_body: wp.array(dtype=wp.int32),
    node_robot: wp.array(dtype=wp.int32),
    robot_frozen: wp.array(dtype=wp.int32),
    body_contact_mass: wp.array(dtype=float),
    node_cell: wp.array(dtype=wp.int32),
    cell_node: wp.array(dtype=wp.int32),
    robot_neighbour_offset: wp.array(dtype=wp.int32),
    neighbour_kind: wp.array(dtype=wp.int32),
    link_rest: wp.vec3,
    link_stiffness: wp.vec3,
    link_damping: wp.vec3,
    gravity: wp.vec3,
    dt: float,
    contact: ContactParams,
    anchor: wp.array(dtype=wp.vec4),
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
    f_out: wp.array(dtype=wp.vec3),
):
    """Same substep as ``lattice_step``, every spring evaluated at both of its ends: node i's
    neighbours are found in its robot's box of cells: ``cell_node[node_cell[i] + robot_neighbour_offset[26 r + k]]`` is neighbour k of
    ``NEIGHBOUR_OFFSETS`` (node * 2 + 1 for a bone node, -1 for an empty cell; kind
    ``neighbour_kind[k]``), and a bone node skips its bone neighbours (no bone-bone springs), as
    the link list does. Shapes: nodes (V,), cells (all robots' boxes,), offsets (R * 26,)."""
    i = wp.tid()
    xi = x[i]
    vi = v[i]
    r = node_robot[i]
    if robot_frozen[r] != 0:
        hold_frozen_node(i, xi, anchor, x_out, v_out, f_out)
        return
    bone = node_body[i]
    cell = node_cell[i]
    base = r * 26
    f = wp.vec3(0.0)
    k = int(0)
    while k < 26:
        packed = cell_node[cell + robot_neighbour_offset[base + k]]
        if packed >= 0 and (bone < 0 or (packed & 1) == 0):
            j = packed >> 1
            kind = neighbour_kind[k]
            f = f + spring_force_on(xi, vi, x[j], v[j], link_rest[kind], link_stiffness[kind], link_damping[kind])
        k += 1
    contact_and_integrate(i, xi, vi, f, node_mass[i], bone, body_contact_mass, gravity, dt, contact, anchor,
                          x_out, v_out, f_out)


@wp.kernel
def lattice_strain(
    x: wp.array(dtype=wp.vec3),
    link_start: wp.array(dtype=wp.int32),
    link_packed: wp.array(dtype=wp.int32),
    link_rest: wp.vec3,
    strain_out: wp.array(dtype=float),
):
    """Mean engineering strain |(|d| - L) / L| over a node's links [-], shape (V,); 0 without links."""
    i = wp.tid()
    xi = x[i]
    start = link_start[i]
    end = link_start[i + 1]
    total = float(0.0)
    l = start
    while l < end:
        packed = link_packed[l]
        rest = link_rest[packed & 3]
        total += wp.abs(wp.length(xi - x[packed >> 2]) - rest) / rest
        l += 1
    if end > start:
        total = total / float(end - start)
    strain_out[i] = total
