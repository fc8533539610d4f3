"""Terrain signed distance and contact normal (``@wp.func`` only).

Terrain kinds (``terrain_kind``): 0 none, 1 flat plane z = 0, 2 potholes. The potholes field is a
checkerboard of square columns of edge ``cell``: cell (i, j) = (floor(x / cell), floor(y / cell))
has its top at z = 0 when i + j is even and at z = -depth when odd, inside |x|, |y| < half_field;
outside the field the ground is flat at 0. The walls between cells are real surfaces: the
distance is the exact signed distance to the union of the columns around the point.
The terrain's constants travel as one ``TerrainParams`` struct (built on the host by
``eco.sim.terrain.terrain_params``).
"""

import warp as wp

TERRAIN_NONE = wp.constant(0)
TERRAIN_FLAT = wp.constant(1)
TERRAIN_POTHOLES = wp.constant(2)


@wp.struct
class TerrainParams:
    """The terrain of one simulation (SI units)."""

    kind: int
    """0 none, 1 flat, 2 potholes."""
    cell: float
    """Pothole cell edge [m]."""
    depth: float
    """Pothole depth [m]."""
    half_cells: int
    """Pothole cells from the field's centre to its edge."""


@wp.func
def pothole_top(i: int, j: int, half_cells: int, depth: float):
    """Top height [m] of pothole column (i, j)."""
    if i < -half_cells or i >= half_cells or j < -half_cells or j >= half_cells:
        return 0.0
    if (i + j) % 2 != 0:
        return -depth
    return 0.0


@wp.func
def column_sdf(p: wp.vec3, x0: float, y0: float, cell: float, top: float):
    """Signed distance [m] from p to the column [x0, x0+cell] x [y0, y0+cell] x [top - 1, top],
    and the outward unit normal at the closest point."""
    bottom = top - 1.0
    c = wp.vec3(x0 + 0.5 * cell, y0 + 0.5 * cell, 0.5 * (top + bottom))
    e = wp.vec3(0.5 * cell, 0.5 * cell, 0.5 * (top - bottom))
    r = p - c
    d = wp.vec3(wp.abs(r[0]) - e[0], wp.abs(r[1]) - e[1], wp.abs(r[2]) - e[2])
    s = wp.vec3(wp.sign(r[0]), wp.sign(r[1]), wp.sign(r[2]))
    outside = wp.vec3(wp.max(d[0], 0.0), wp.max(d[1], 0.0), wp.max(d[2], 0.0))
    out_len = wp.length(outside)
    if out_len > 0.0:
        return out_len, wp.cw_mul(outside, s) / out_len
    # inside: the nearest face is the one with the largest (least negative) d
    if d[0] >= d[1] and d[0] >= d[2]:
        return d[0], wp.vec3(s[0], 0.0, 0.0)
    if d[1] >= d[2]:
        return d[1], wp.vec3(0.0, s[1], 0.0)
    return d[2], wp.vec3(0.0, 0.0, s[2])


@wp.func
def terrain_sdf(p: wp.vec3, terrain: TerrainParams):
    """Signed distance [m] from p to the terrain (positive above) and the unit contact normal."""
    cell = terrain.cell
    depth = terrain.depth
    half_cells = terrain.half_cells
    if terrain.kind == TERRAIN_FLAT:
        return p[2], wp.vec3(0.0, 0.0, 1.0)
    # potholes: exact distance to the union of the 3 x 3 columns around p
    i = int(wp.floor(p[0] / cell))
    j = int(wp.floor(p[1] / cell))
    best = float(1.0e6)
    normal = wp.vec3(0.0, 0.0, 1.0)
    for di in range(-1, 2):
        for dj in range(-1, 2):
            ci = i + di
            cj = j + dj
            top = pothole_top(ci, cj, half_cells, depth)
            dist, n = column_sdf(p, float(ci) * cell, float(cj) * cell, cell, top)
            if dist < best:
                best = dist
                normal = n
    return best, normal


@wp.kernel
def terrain_query(
    points: wp.array(dtype=wp.vec3),
    terrain: TerrainParams,
    distance_out: wp.array(dtype=float),
    normal_out: wp.array(dtype=wp.vec3),
):
    """Signed distance [m] and contact normal of the terrain at each point (for tests and tools)."""
    i = wp.tid()
    dist, normal = terrain_sdf(points[i], terrain)
    distance_out[i] = dist
    normal_out[i] = normal
