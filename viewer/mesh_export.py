"""Mesh export of a design through trimesh: glTF binary (``.glb``), Wavefront OBJ (``.obj``) and STL.

Each body part (soft tissue, one per bone; ``eco.viewer.mesh.part_meshes``) is one closed voxel
surface with outward normals: its enclosed volume is the part's voxel count times voxel_size^3.
A part whose voxels touch only along an edge or at a corner shares that edge between four faces,
so it is closed but not 2-manifold there (trimesh's ``is_watertight`` is then False); a part
without such contacts is watertight. glb and obj keep the parts as named meshes with their colours
(soft tissue translucent in glb); STL has no parts or colours, so the parts are concatenated.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from eco.viewer.mesh import SOFT_OPACITY, PartMesh, spec_meshes

#: File suffix -> trimesh file type.
MESH_FORMATS = {".glb": "glb", ".obj": "obj", ".stl": "stl"}


def part_trimesh(part: PartMesh):
    """A ``trimesh.Trimesh`` of one part (vertices [m], the part's colour; soft tissue translucent)."""
    import trimesh

    mesh = trimesh.Trimesh(vertices=np.asarray(part.vertices, np.float64), faces=np.asarray(part.faces, np.int64),
                           process=False)
    alpha = int(round(255 * SOFT_OPACITY)) if part.bone < 0 else 255
    mesh.visual.face_colors = np.tile(np.array([*part.color, alpha], np.uint8), (len(part.faces), 1))
    return mesh


def design_meshes(spec) -> dict[str, object]:
    """Part name (``soft``, ``bone_<b>``) -> trimesh of a ``RobotSpec``'s surface, grid frame [m]."""
    return {part.name: part_trimesh(part) for part in spec_meshes(spec)}


def design_to_mesh_file(spec, path: str | Path) -> Path:
    """Write a ``RobotSpec``'s part meshes to ``path`` (.glb, .obj or .stl, by suffix); returns it."""
    import trimesh

    path = Path(path)
    kind = MESH_FORMATS.get(path.suffix.lower())
    if kind is None:
        raise ValueError(f"{path}: a mesh file must end in {', '.join(MESH_FORMATS)}")
    meshes = design_meshes(spec)
    path.parent.mkdir(parents=True, exist_ok=True)
    if kind == "stl":
        data = trimesh.util.concatenate(list(meshes.values())).export(file_type="stl")
    else:
        scene = trimesh.Scene()
        for name, mesh in meshes.items():
            scene.add_geometry(mesh, node_name=name, geom_name=name)
        data = scene.export(file_type=kind)
    path.write_bytes(data if isinstance(data, bytes) else data.encode())
    return path
