"""Node-terrain contact: penalty normal force and stick-slip Coulomb friction (``@wp.func`` only).

Every lattice node is a sphere of radius a/2 against the terrain. Normal: a penalty spring and
damper that never pulls, ``fn = max(ke depth - kd vn, 0)``. Tangential: an elastic anchor (the
Cundall-Strack spring): when a node first touches, an anchor is dropped at its position; while it
sticks, the tangential force is the spring and damper toward that anchor,
``ft = -ke d_t - kd v_t`` (``d_t`` the tangential part of x - anchor). When |ft| exceeds
``mu_s fn`` the node slides: ``ft`` is cut to ``mu_d fn`` along the same direction and the anchor
is dragged along so that the spring alone gives that force; a sliding node sticks again once the
trial force falls to ``mu_d fn``.

Why an anchor rather than "the force that stops the node this substep": that force is
``m v_t / dt`` with the node's own mass, so it cannot hold a bone node, which moves with its whole
bone and the loads the joints pass on to it: friction then acts as a damper that scales with
1/dt and the result depends on the substep. The anchor force depends on displacement only, holds
any load below ``mu_s fn`` for bone and soft nodes alike, and converges as dt shrinks.

Per-node contact state ``anchor`` (vec4): xyz the anchor [m], w 0 no contact, 1 sticking,
2 sliding. Each node reads and writes only its own entry (no races, deterministic).

Damping: ``kd = 2 zeta sqrt(ke m_c)`` with ``m_c`` the mass that the contact spring carries: a
soft node's own mass, or for a bone node its bone's mass shared among the bone's nodes that
touched the terrain in the previous substep (``body_contact_mass``). With the soft-node mass a
heavy bone resting on a few nodes was under-damped by the square root of the mass ratio. The
damper is capped at ``m_node / dt``, the most an explicit substep can apply to a node without
reversing its velocity (so it is stable even when many nodes of a bone land in one substep);
the cap binds only for heavy bones at coarse substeps and lifts as dt shrinks.
"""

import warp as wp

from .terrain import TERRAIN_NONE, TerrainParams, terrain_sdf

CONTACT_NONE = wp.constant(0)
CONTACT_STICK = wp.constant(1)
CONTACT_SLIDE = wp.constant(2)


@wp.struct
class ContactParams:
    """Terrain and contact constants of one simulation (SI units), passed to the lattice kernels
    as one argument; built on the host by ``eco.sim.terrain.contact_params``."""

    terrain: TerrainParams
    """The ground (``kernels.terrain``)."""
    radius: float
    """Contact radius of a node: half the voxel edge [m]."""
    stiffness: float
    """Normal and tangential penalty stiffness ke per node [N/m]."""
    damping_ratio: float
    """zeta of the normal and tangential dampers relative to the carried mass [-]."""
    static_friction: float
    """mu_s [-]."""
    dynamic_friction: float
    """mu_d [-]."""


@wp.func
def terrain_contact_force(
    i: int,
    xi: wp.vec3,
    vi: wp.vec3,
    node_mass: float,
    carried_mass: float,
    dt: float,
    params: ContactParams,
    anchor: wp.array(dtype=wp.vec4),
):
    """Contact force [N] on node i at (xi, vi) (``node_mass`` its own mass, ``carried_mass`` the
    mass its contact carries [kg], ``dt`` the substep [s]); updates ``anchor[i]``."""
    state = anchor[i]
    force = wp.vec3(0.0)
    new_state = wp.vec4(0.0)
    if params.terrain.kind != TERRAIN_NONE and xi[2] < params.radius:
        dist, normal = terrain_sdf(xi, params.terrain)
        depth = params.radius - dist
        if depth > 0.0:
            ke = params.stiffness
            # capped at m / dt: even if every node of a bone touched at once, an explicit step
            # would not reverse the bone's velocity (its mass is at least the sum of its nodes')
            kd = wp.min(2.0 * params.damping_ratio * wp.sqrt(ke * carried_mass), node_mass / dt)
            vn = wp.dot(vi, normal)
            fn = wp.max(ke * depth - kd * vn, 0.0)
            # a new contact anchors where it touched
            a = xi
            if state[3] > 0.5:
                a = wp.vec3(state[0], state[1], state[2])
            d = xi - a
            d_t = d - wp.dot(d, normal) * normal
            v_t = vi - vn * normal
            ft = -ke * d_t - kd * v_t
            limit = params.static_friction * fn
            if state[3] > 1.5:
                limit = params.dynamic_friction * fn
            ft_len = wp.length(ft)
            mode = float(CONTACT_STICK)
            if ft_len > limit:
                # slide: Coulomb force along the trial direction, anchor dragged so that the
                # spring alone gives it (-ke (x - a') = ft, tangentially)
                ft = ft * (params.dynamic_friction * fn / ft_len)
                a = xi + ft / ke
                mode = float(CONTACT_SLIDE)
            new_state = wp.vec4(a[0], a[1], a[2], mode)
            force = fn * normal + ft
    anchor[i] = new_state
    return force
