"""Mesh export through trimesh (``eco export --format glb|obj|stl``): each part is a closed surface
whose enclosed volume is its voxel count times voxel_size^3 (divergence theorem on the voxel
faces), and the files read back with the same volumes."""

from __future__ import annotations

import numpy as np
import pytest

from eco.morph import compile_robot, demo_design
from eco.viewer.mesh_export import design_meshes, design_to_mesh_file

A = 0.04  # voxel edge [m] at grid 16


@pytest.fixture(scope="module")
def spec():
    spec = compile_robot(demo_design("quadruped-radial-8dof", 16), A)
    assert spec
    return spec


def _voxels(spec, name: str) -> int:
    bone = -1 if name == "soft" else int(name.split("_")[1])
    return int(np.sum(spec.voxel_bone == bone))


def test_part_volumes_are_voxel_counts(spec):
    meshes = design_meshes(spec)
    assert set(meshes) == ({"soft"} if np.any(spec.voxel_bone < 0) else set()) | {f"bone_{b}" for b in range(spec.bone_count)}
    for name, mesh in meshes.items():
        assert mesh.volume == pytest.approx(_voxels(spec, name) * A**3, rel=1e-5), name
        assert mesh.is_winding_consistent, name


def test_a_box_part_is_watertight():
    from eco.viewer.mesh import part_meshes
    from eco.viewer.mesh_export import part_trimesh

    coords = np.argwhere(np.ones((4, 4, 3), bool))  # one 4 x 4 x 3 bone: no edge-only contacts
    (part,) = part_meshes(coords, np.zeros(len(coords), np.int64), 16, A)
    mesh = part_trimesh(part)
    assert mesh.is_watertight and mesh.volume == pytest.approx(48 * A**3)
    # 2 (4x4) + 4 (4x3) unit squares, two triangles each
    assert len(mesh.faces) == 2 * (2 * 16 + 4 * 12)


@pytest.mark.parametrize("suffix", [".glb", ".obj", ".stl"])
def test_files_read_back_with_the_same_volume(spec, tmp_path, suffix):
    import trimesh

    path = design_to_mesh_file(spec, tmp_path / f"design{suffix}")
    loaded = trimesh.load(str(path), force="mesh", process=False)
    assert loaded.volume == pytest.approx(spec.voxel_count * A**3, rel=1e-4)


def test_unknown_suffix_is_refused(spec, tmp_path):
    with pytest.raises(ValueError, match="must end in .glb, .obj, .stl"):
        design_to_mesh_file(spec, tmp_path / "design.ply")
