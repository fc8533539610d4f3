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
def test_files_read_back_with_the_voxels_and_bridges_volume(spec, tmp_path, suffix):
    import trimesh

    from eco.viewer.mesh_export import body_trimesh, closed_part_trimeshes

    path = design_to_mesh_file(spec, tmp_path / f"design{suffix}")
    loaded = trimesh.load(str(path), force="mesh", process=False)
    added = body_trimesh(spec).metadata["added_cells"] if suffix == ".stl" else \
        sum(m.metadata["added_cells"] for m in closed_part_trimeshes(spec).values())
    assert loaded.volume == pytest.approx(spec.voxel_count * A**3 + added * (A / 2) ** 3, rel=1e-4)


# ---- closed, manifold surfaces (issue 43, item 5) -------------------------------------------------------------
def _closed(mesh) -> bool:
    """Watertight and consistently wound once coincident vertices are merged (what a mesh tool does)."""
    mesh = mesh.copy()
    mesh.merge_vertices()
    return bool(mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0)


def _pieces(mesh) -> int:
    mesh = mesh.copy()
    mesh.merge_vertices()
    return len(mesh.split(only_watertight=False))


def _components(occupied: np.ndarray) -> int:
    from scipy import ndimage

    return int(ndimage.label(occupied, structure=np.ones((3, 3, 3)))[1])  # 26-connected


def _obj_objects(path) -> dict[str, object]:
    """The named objects (``o NAME``) of an OBJ file as trimeshes (trimesh's loader joins them)."""
    import trimesh

    vertices, objects, name = [], {}, None
    for line in path.read_text().splitlines():
        head, _, rest = line.partition(" ")
        if head == "v":
            vertices.append([float(x) for x in rest.split()[:3]])
        elif head == "o":
            name = rest.strip()
            objects[name] = []
        elif head == "f":
            objects[name].append([int(token.split("/")[0]) - 1 for token in rest.split()])
    out = {}
    for key, faces in objects.items():
        faces = np.array(faces)
        used, inverse = np.unique(faces, return_inverse=True)
        out[key] = trimesh.Trimesh(np.array(vertices)[used], inverse.reshape(faces.shape), process=False)
    return out


def _generated_designs(count: int = 24):
    """Designs of the kind evolution explores: decoded from random latents of the shipped 16^3 VAE
    (rough, with edge- and corner-touching voxels), and synthetic body plans."""
    import torch

    from eco.genome import load_vae, shipped_checkpoint
    from eco.morph.bodyplans import generate_body_plans

    vae = load_vae(shipped_checkpoint(16))
    generator = torch.Generator().manual_seed(4)
    z = vae.latent_mean + vae.latent_std * torch.randn(4 * count, vae.latent_mean.shape[0], generator=generator)
    labels = list(vae.decode(z)) + list(generate_body_plans(8, 16, seed=2))
    specs = [s for s in (compile_robot(np.asarray(x), A) for x in labels) if s]
    assert len(specs) >= count // 2, len(specs)
    return specs[:count] + specs[-4:]


@pytest.fixture(scope="module")
def generated():
    return _generated_designs()


def test_stl_of_generated_designs_is_one_closed_manifold_surface(generated, tmp_path):
    import trimesh

    from eco.viewer.mesh import part_grid
    from eco.viewer.mesh_export import body_trimesh

    touching = 0
    for i, spec in enumerate(generated):
        occupied = part_grid(spec.voxel_coords, spec.voxel_bone, spec.grid_size) > -2
        path = design_to_mesh_file(spec, tmp_path / f"d{i}.stl")
        mesh = trimesh.load(str(path), force="mesh")
        assert _closed(mesh), i
        assert _pieces(mesh) == _components(occupied) == 1, i  # edge- and corner-touching voxels joined
        added = body_trimesh(spec).metadata["added_cells"]
        touching += added > 0
        assert mesh.volume == pytest.approx(spec.voxel_count * A**3 + added * (A / 2) ** 3, rel=1e-6), i
    assert touching > 0, "no generated design had an edge or corner contact: the bridges went untested"


@pytest.mark.parametrize("suffix", [".glb", ".obj"])
def test_every_part_of_generated_designs_is_closed_in_glb_and_obj(generated, tmp_path, suffix):
    import trimesh

    for i, spec in enumerate(generated):
        path = design_to_mesh_file(spec, tmp_path / f"d{i}{suffix}")
        parts = trimesh.load(str(path), force="scene").geometry if suffix == ".glb" else _obj_objects(path)
        names = ({"soft"} if np.any(spec.voxel_bone < 0) else set()) | {f"bone_{b}" for b in range(spec.bone_count)}
        assert set(parts) == names, (i, sorted(parts))
        for name, mesh in parts.items():
            assert _closed(mesh), (i, name)


@pytest.mark.parametrize("case", ["edge", "corner", "edge-and-corner", "checkerboard", "random", "cavity"])
def test_closed_surface_of_adversarial_cells(case):
    import trimesh

    from eco.viewer.mesh_export import closed_surface

    grid = np.zeros((6, 6, 6), bool)
    if case == "edge":
        grid[1, 1, 1] = grid[2, 2, 1] = True
    elif case == "corner":
        grid[1, 1, 1] = grid[2, 2, 2] = True
    elif case == "edge-and-corner":
        grid[1, 1, 1] = grid[2, 2, 1] = grid[3, 3, 2] = grid[2, 1, 3] = True
    elif case == "checkerboard":
        i, j, k = np.indices((6, 6, 6))
        grid = (i + j + k) % 2 == 0
    elif case == "random":
        grid = np.random.default_rng(0).random((8, 8, 8)) < 0.3
    else:
        grid[1:5, 1:5, 1:5] = True
        grid[2:4, 2:4, 2:4] = False  # an enclosed hole
    for fill in (False, True):
        corners, faces, added = closed_surface(grid, fill_cavities=fill)
        mesh = trimesh.Trimesh(corners.astype(float) / 2, faces, process=False)
        assert _closed(mesh), (case, fill)
        assert mesh.volume == pytest.approx(grid.sum() + added / 8), (case, fill)
        # bridges only add cells: they never split the body; they may join cells one gap apart
        # whose bridges touch (edge-and-corner), but join every contact
        assert _pieces(mesh) <= _components(grid) + (case == "cavity" and not fill), (case, fill)  # + the hole's shell
        if case in ("edge", "corner", "checkerboard"):
            assert _pieces(mesh) == 1, (case, fill)
        if case == "cavity":
            assert (added, _pieces(mesh)) == ((8 * 8, 1) if fill else (0, 2))


def test_unknown_suffix_is_refused(spec, tmp_path):
    with pytest.raises(ValueError, match="must end in .glb, .obj, .stl"):
        design_to_mesh_file(spec, tmp_path / "design.ply")
