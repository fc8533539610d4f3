"""Voxel surface meshes (numpy only): the exposed faces of each body part, shared by viewer and USD export.

A design is split into parts: soft tissue and one part per bone. A face of a voxel is kept when the
neighbouring cell across it is not in the same part (empty, another bone, or soft tissue), so each
part is a closed surface and the bones stay visible through translucent soft tissue. Vertices lie
on the voxel lattice and are shared within a part; triangles wind counter-clockwise seen from
outside (outward normals).
"""

from __future__ import annotations

import dataclasses

import numpy as np

#: Per-bone colours (RGB 0..255), cycled for more bones.
BONE_COLORS = (
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40),
    (148, 103, 189), (140, 86, 75), (227, 119, 194), (188, 189, 34),
    (23, 190, 207), (127, 127, 127),
)
#: Soft tissue colour (RGB 0..255) and opacity.
SOFT_COLOR = (250, 160, 140)
SOFT_OPACITY = 0.35


def bone_color(bone: int) -> tuple[int, int, int]:
    return BONE_COLORS[bone % len(BONE_COLORS)]


@dataclasses.dataclass(frozen=True)
class PartMesh:
    """One part's surface: ``vertices`` (V, 3) float32 [m] in the grid frame, ``faces`` (F, 3) uint32."""

    name: str
    """``soft`` or ``bone_<b>``."""
    bone: int
    """Bone index, -1 for soft tissue."""
    vertices: np.ndarray
    faces: np.ndarray
    corner_index: np.ndarray
    """Integer lattice corner (i, j, k) of each vertex, shape (V, 3), int32 (for deforming meshes)."""

    @property
    def color(self) -> tuple[int, int, int]:
        return SOFT_COLOR if self.bone < 0 else bone_color(self.bone)


# Corner offsets of a face normal to axis a, in the (u, v) = ((a+1)%3, (a+2)%3) plane, CCW about +a.
_QUAD_UV = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=np.int64)


def part_grid(voxel_coords: np.ndarray, voxel_part: np.ndarray, grid_size: int) -> np.ndarray:
    """Grid (G, G, G) int32 of part ids: -2 empty, -1 soft, b >= 0 bone b."""
    grid = np.full((grid_size,) * 3, -2, dtype=np.int32)
    c = np.asarray(voxel_coords, dtype=np.int64)
    grid[c[:, 0], c[:, 1], c[:, 2]] = np.asarray(voxel_part, dtype=np.int32)
    return grid


def surface_faces(parts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exposed quads of a part grid (-2 empty).

    Returns ``quads`` (Q, 4, 3) int64 lattice corners (CCW seen from outside) and ``part`` (Q,)
    the part id of the voxel each quad belongs to.
    """
    g = parts.shape
    padded = np.full(tuple(s + 2 for s in g), -2, dtype=parts.dtype)
    padded[1:-1, 1:-1, 1:-1] = parts
    inner = padded[1:-1, 1:-1, 1:-1]
    quads, owner = [], []
    for axis in range(3):
        u, v = (axis + 1) % 3, (axis + 2) % 3
        for sign in (1, -1):
            sl = [slice(1, -1)] * 3
            sl[axis] = slice(1 + sign, g[axis] + 1 + sign)
            neighbour = padded[tuple(sl)]
            exposed = (inner != -2) & (inner != neighbour)
            idx = np.argwhere(exposed)
            if idx.size == 0:
                continue
            base = idx.copy()
            if sign > 0:
                base[:, axis] += 1
            corners = np.repeat(base[:, None, :], 4, axis=1)
            corners[:, :, u] += _QUAD_UV[:, 0]
            corners[:, :, v] += _QUAD_UV[:, 1]
            if sign < 0:
                corners = corners[:, ::-1]
            quads.append(corners)
            owner.append(inner[exposed])
    if not quads:
        return np.zeros((0, 4, 3), dtype=np.int64), np.zeros(0, dtype=np.int32)
    return np.concatenate(quads), np.concatenate(owner)


def _quads_to_mesh(quads: np.ndarray, voxel_size: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    corners, inverse = np.unique(quads.reshape(-1, 3), axis=0, return_inverse=True)
    q = inverse.reshape(-1, 4)
    faces = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]]).astype(np.uint32)
    return (corners * voxel_size).astype(np.float32), faces, corners.astype(np.int32)


def part_meshes(voxel_coords: np.ndarray, voxel_bone: np.ndarray, grid_size: int, voxel_size: float) -> list[PartMesh]:
    """Surface meshes: soft tissue first (if any), then one per bone in bone order.

    ``voxel_bone``: (N,) bone index per voxel, -1 for soft tissue.
    """
    parts = part_grid(voxel_coords, voxel_bone, grid_size)
    quads, owner = surface_faces(parts)
    out = []
    for part in np.unique(owner):
        vertices, faces, corners = _quads_to_mesh(quads[owner == part], voxel_size)
        name = "soft" if part < 0 else f"bone_{int(part)}"
        out.append(PartMesh(name, int(part), vertices, faces, corners))
    return out


def spec_meshes(spec) -> list[PartMesh]:
    """Surface meshes of a ``RobotSpec`` (grid frame, metres)."""
    return part_meshes(spec.voxel_coords, spec.voxel_bone, spec.grid_size, spec.voxel_size)


def label_meshes(labels: np.ndarray, voxel_size: float) -> list[PartMesh]:
    """Surface meshes of a raw label grid (an invalid design): soft, and one part per bone label."""
    labels = np.asarray(labels)
    coords = np.argwhere(labels > 0)
    values = labels[labels > 0].astype(np.int32)
    return part_meshes(coords, np.where(values >= 2, values - 2, -1), labels.shape[0], voxel_size)


def corner_voxels(corners: np.ndarray, voxel_coords: np.ndarray, grid_size: int) -> tuple[np.ndarray, np.ndarray]:
    """For each lattice corner, the (up to 8) voxels that touch it.

    Returns ``index`` (V, 8) int64 into ``voxel_coords`` (-1 where that cell is not a voxel) and
    ``offset`` (V, 8, 3) the corner minus the voxel centre in voxel units (±0.5).
    """
    lookup = np.full((grid_size + 2,) * 3, -1, dtype=np.int64)
    c = np.asarray(voxel_coords, dtype=np.int64)
    lookup[c[:, 0] + 1, c[:, 1] + 1, c[:, 2] + 1] = np.arange(len(c))
    deltas = np.array([[dx, dy, dz] for dx in (-1, 0) for dy in (-1, 0) for dz in (-1, 0)], dtype=np.int64)
    cells = corners[:, None, :].astype(np.int64) + deltas[None]  # voxel index of the 8 cells around the corner
    index = lookup[cells[..., 0] + 1, cells[..., 1] + 1, cells[..., 2] + 1]
    offset = corners[:, None, :] - (cells + 0.5)
    return index, offset


class Deformer:
    """Moves one part's lattice corners with its voxels; see ``deform_vertices`` (precomputed gathers)."""

    def __init__(self, corners: np.ndarray, voxel_coords: np.ndarray, grid_size: int, voxel_size: float,
                 only: np.ndarray | None = None):
        index, offset = corner_voxels(corners, voxel_coords, grid_size)
        if only is not None:
            index = np.where((index >= 0) & only[np.maximum(index, 0)], index, -1)
        self.mask = (index >= 0).astype(np.float64)
        self.count = np.maximum(self.mask.sum(axis=1, keepdims=True), 1.0)
        self.index = np.maximum(index, 0)
        self.offset = offset * voxel_size

    def __call__(self, positions: np.ndarray) -> np.ndarray:
        pos = np.asarray(positions, dtype=np.float64)
        gathered = pos[..., self.index, :] + self.offset  # (..., V, 8, 3)
        return ((gathered * self.mask[..., None]).sum(axis=-2) / self.count).astype(np.float32)


def deform_vertices(corners: np.ndarray, voxel_coords: np.ndarray, positions: np.ndarray, grid_size: int,
                    voxel_size: float, only: np.ndarray | None = None) -> np.ndarray:
    """Vertex positions of a deformed voxel mesh.

    Each lattice corner moves with the mean of the voxels that touch it (``positions`` (N, 3) or
    (F, N, 3) voxel centres [m]), keeping its rest offset from each. ``only``: (N,) bool, which
    voxels may drive corners (e.g. the part's own voxels). Returns (V, 3) or (F, V, 3) float32.
    """
    return Deformer(corners, voxel_coords, grid_size, voxel_size, only)(positions)
