"""Mesh export of a design through trimesh: glTF binary (``.glb``), Wavefront OBJ (``.obj``) and STL.

Every mesh written is a closed, 2-manifold surface (trimesh: watertight, winding consistent), so
that printers and mesh tools accept it. Voxels that touch only along an edge or at a corner make
the plain voxel surface non-manifold there (an edge shared by four faces, or two sheets meeting at
one point; trimesh: not watertight, and the STL of the parts fell into 270 pieces). ``closed_surface``
resolves each such contact by a bridge (bridges of contacts close together may join, and so may
add a little more than one cube each): on the lattice refined by 2 (half-voxel cells), every
lattice point whose 2 x 2 x 2 neighbourhood is ambiguous (its occupied cells, or its empty cells,
in more than one face-connected group) gets its 8 half-cells filled (a cube of one voxel edge
centred there), repeated until no point is ambiguous. Then every edge has two faces and every
vertex one fan: a closed 2-manifold, whose volume is the voxels' plus the bridges' (``added``).

- STL (no parts): one surface of the whole body (all parts as one solid, cavities filled: the
  outer surface only), one piece (the compiler keeps one face-connected body; edge and corner
  contacts inside it made the surface non-manifold all the same).
- glb / obj: one closed mesh per part (soft tissue, one per bone), with its colour (soft tissue
  translucent in glb); a part's bridges may reach into a neighbouring part's cells.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from eco.viewer.mesh import SOFT_OPACITY, PartMesh, spec_meshes

#: File suffix -> trimesh file type.
MESH_FORMATS = {".glb": "glb", ".obj": "obj", ".stl": "stl"}


#: 2 x 2 x 2 neighbourhoods: the cell at offset (dx, dy, dz) in {0, 1}^3 is bit 4 dx + 2 dy + dz.
_OFFSETS = [(dx, dy, dz) for dx in (0, 1) for dy in (0, 1) for dz in (0, 1)]


def _groups(cells: list[int]) -> int:
    """Face-connected groups among ``cells`` (bit indices of a 2 x 2 x 2 block)."""
    left, count = set(cells), 0
    while left:
        count += 1
        stack = [left.pop()]
        while stack:
            c = stack.pop()
            for bit in (1, 2, 4):  # face neighbours differ in one offset coordinate
                n = c ^ bit
                if n in left:
                    left.remove(n)
                    stack.append(n)
    return count


#: Pattern (8 bits) -> whether a lattice point with that neighbourhood is non-manifold.
AMBIGUOUS = np.array([_groups([i for i in range(8) if p >> i & 1]) > 1 or _groups([i for i in range(8) if not p >> i & 1]) > 1
                      for p in range(256)], dtype=bool)


def closed_surface(occupied: np.ndarray, fill_cavities: bool = False, max_rounds: int = 10_000):
    """A closed 2-manifold surface around the cells of ``occupied`` (bool, (X, Y, Z)), with the
    bridges of the module docstring. ``fill_cavities``: fill empty regions enclosed by the solid
    (the outer surface only).

    Returns ``corners`` (V, 3) int64 vertex positions in half-voxel units of the grid frame (a
    vertex at ``corners / 2`` voxels), ``faces`` (F, 3) int64 (counter-clockwise seen from outside)
    and ``added`` the half-voxel cells the bridges and filled cavities add (each (a/2)^3)."""
    from eco.viewer.mesh import surface_faces

    occupied = np.asarray(occupied, dtype=bool)
    if not occupied.any():
        return np.zeros((0, 3), np.int64), np.zeros((0, 3), np.int64), 0
    lo = np.argwhere(occupied).min(axis=0)
    hi = np.argwhere(occupied).max(axis=0) + 1
    pad = 2  # half-cells: room for the bridges of the points on the box
    box = occupied[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]]
    fine = np.zeros(tuple(2 * n + 2 * pad for n in box.shape), dtype=bool)
    fine[pad:-pad, pad:-pad, pad:-pad] = box.repeat(2, 0).repeat(2, 1).repeat(2, 2)
    start = int(fine.sum())
    n = np.array(fine.shape) - 1  # lattice points strictly inside the padded block
    for _ in range(max_rounds):
        pattern = np.zeros(tuple(n), dtype=np.uint8)
        for bit, (dx, dy, dz) in enumerate(_OFFSETS):
            pattern |= fine[dx:dx + n[0], dy:dy + n[1], dz:dz + n[2]].astype(np.uint8) << bit
        ambiguous = AMBIGUOUS[pattern]
        if not ambiguous.any():
            break
        for dx, dy, dz in _OFFSETS:
            fine[dx:dx + n[0], dy:dy + n[1], dz:dz + n[2]] |= ambiguous
    else:
        raise RuntimeError(f"closed_surface: still ambiguous after {max_rounds} rounds")
    if fill_cavities:
        from scipy import ndimage

        labels, _ = ndimage.label(~fine)  # face connectivity
        outside = np.unique(np.concatenate([labels[[0, -1]].ravel(), labels[:, [0, -1]].ravel(), labels[:, :, [0, -1]].ravel()]))
        fine |= ~np.isin(labels, outside[outside > 0]) & (labels > 0)
    parts = np.where(fine, 0, -2).astype(np.int32)
    quads, _ = surface_faces(parts)
    corners, inverse = np.unique(quads.reshape(-1, 3), axis=0, return_inverse=True)
    q = inverse.reshape(-1, 4)
    faces = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]]).astype(np.int64)
    corners = corners - pad + 2 * lo  # half-voxel units of the grid frame
    return corners.astype(np.int64), faces, int(fine.sum()) - start


def _trimesh(corners: np.ndarray, faces: np.ndarray, voxel_size: float, color: tuple[int, int, int], alpha: int):
    import trimesh

    mesh = trimesh.Trimesh(vertices=corners.astype(np.float64) * (voxel_size / 2.0), faces=faces, process=False)
    mesh.visual.face_colors = np.tile(np.array([*color, alpha], np.uint8), (len(faces), 1))
    return mesh


def closed_part_trimeshes(spec) -> dict[str, object]:
    """Part name (``soft``, ``bone_<b>``) -> a closed 2-manifold trimesh of that part (``closed_surface``),
    grid frame [m], the part's colour; each carries ``metadata["added_cells"]`` (half-voxel bridge cells)."""
    from eco.viewer.mesh import SOFT_COLOR, bone_color, part_grid

    parts = part_grid(spec.voxel_coords, spec.voxel_bone, spec.grid_size)
    out = {}
    for part in sorted(int(p) for p in np.unique(parts[parts > -2])):
        corners, faces, added = closed_surface(parts == part)
        color = SOFT_COLOR if part < 0 else bone_color(part)
        mesh = _trimesh(corners, faces, spec.voxel_size, color, int(round(255 * SOFT_OPACITY)) if part < 0 else 255)
        mesh.metadata["added_cells"] = added
        out["soft" if part < 0 else f"bone_{part}"] = mesh
    return out


def body_trimesh(spec):
    """One closed 2-manifold trimesh of the whole body (every part, cavities filled; ``closed_surface``),
    grid frame [m]; ``metadata["added_cells"]`` counts the half-voxel cells added."""
    from eco.viewer.mesh import part_grid

    parts = part_grid(spec.voxel_coords, spec.voxel_bone, spec.grid_size)
    corners, faces, added = closed_surface(parts > -2, fill_cavities=True)
    mesh = _trimesh(corners, faces, spec.voxel_size, (200, 200, 200), 255)
    mesh.metadata["added_cells"] = added
    return mesh


def part_trimesh(part: PartMesh):
    """A ``trimesh.Trimesh`` of one part (vertices [m], the part's colour; soft tissue translucent)."""
    import trimesh

    mesh = trimesh.Trimesh(vertices=np.asarray(part.vertices, np.float64), faces=np.asarray(part.faces, np.int64),
                           process=False)
    alpha = int(round(255 * SOFT_OPACITY)) if part.bone < 0 else 255
    mesh.visual.face_colors = np.tile(np.array([*part.color, alpha], np.uint8), (len(part.faces), 1))
    return mesh


def design_meshes(spec) -> dict[str, object]:
    """Part name (``soft``, ``bone_<b>``) -> trimesh of a ``RobotSpec``'s plain voxel surface (the
    viewer's and USD's ``part_meshes``: volume exactly the part's voxels, but not 2-manifold where its
    voxels touch only along an edge or at a corner), grid frame [m]. The files are written from
    ``closed_part_trimeshes`` and ``body_trimesh`` instead."""
    return {part.name: part_trimesh(part) for part in spec_meshes(spec)}


def design_to_mesh_file(spec, path: str | Path) -> Path:
    """Write a ``RobotSpec``'s part meshes to ``path`` (.glb, .obj or .stl, by suffix); returns it."""
    import trimesh

    path = Path(path)
    kind = MESH_FORMATS.get(path.suffix.lower())
    if kind is None:
        raise ValueError(f"{path}: a mesh file must end in {', '.join(MESH_FORMATS)}")
    path.parent.mkdir(parents=True, exist_ok=True)
    if kind == "stl":  # no parts in STL: one closed surface of the whole body
        data = body_trimesh(spec).export(file_type="stl")
    else:
        scene = trimesh.Scene()
        for name, mesh in closed_part_trimeshes(spec).items():
            scene.add_geometry(mesh, node_name=name, geom_name=name)
        data = scene.export(file_type=kind)
    path.write_bytes(data if isinstance(data, bytes) else data.encode())
    return path
