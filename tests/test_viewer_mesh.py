"""Viewer internals without a browser: voxel surface meshes, the run reader, the page built in process
for several grid sizes, and the layering rule (the viewer never imports eco.rl / eco.evo)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from eco.morph import compile_robot, demo_design
from eco.viewer.demo_run import write_demo_run
from eco.viewer.mesh import deform_vertices, label_meshes, spec_meshes, surface_faces
from eco.viewer.rundata import RunDirectoryError, RunView


def _edges_closed(faces: np.ndarray) -> bool:
    f = faces.astype(np.int64)
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    return bool(np.all(counts % 2 == 0))


def test_single_voxel_is_a_closed_outward_cube():
    labels = np.zeros((3, 3, 3), dtype=np.uint8)
    labels[1, 1, 1] = 1
    (part,) = label_meshes(labels, 0.5)
    assert part.name == "soft" and len(part.vertices) == 8 and len(part.faces) == 12
    np.testing.assert_allclose(part.vertices.min(axis=0), 0.5)
    np.testing.assert_allclose(part.vertices.max(axis=0), 1.0)
    v = part.vertices[part.faces].astype(np.float64)
    normals = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    outward = (v.mean(axis=1) - 0.75) * normals
    assert np.all(outward.sum(axis=1) > 0)


def test_only_exposed_faces_are_kept():
    parts = np.full((4, 4, 4), -2, dtype=np.int32)
    parts[:2, :2, :2] = -1  # a 2x2x2 soft block: 24 outer quads, no inner ones
    quads, owner = surface_faces(parts)
    assert len(quads) == 24 and np.all(owner == -1)
    parts[1, 1, 1] = 0  # a bone voxel inside the corner: 3 outer + 3 inner faces are its own
    quads, owner = surface_faces(parts)
    assert (owner == 0).sum() == 6 and (owner == -1).sum() == 21 + 3


@pytest.mark.parametrize("grid", [16, 32])
def test_design_meshes_one_per_bone_and_closed(grid):
    spec = compile_robot(demo_design("quadruped-radial-8dof", grid), 0.64 / grid)
    parts = spec_meshes(spec)
    assert [p.name for p in parts] == ["soft"] + [f"bone_{b}" for b in range(spec.bone_count)]
    for p in parts:
        assert _edges_closed(p.faces), p.name
        assert p.vertices.dtype == np.float32 and p.faces.dtype == np.uint32
        assert p.faces.max() < len(p.vertices)
    # far fewer faces than 12 per voxel: only the surface
    assert sum(len(p.faces) for p in parts) < 12 * spec.voxel_count / 2


def test_deformed_vertices_follow_the_voxels():
    spec = compile_robot(demo_design("quadruped-radial-8dof", 16), 0.04)
    soft = spec_meshes(spec)[0]
    rest = deform_vertices(soft.corner_index, spec.voxel_coords, spec.voxel_positions, spec.grid_size, spec.voxel_size)
    np.testing.assert_allclose(rest, soft.vertices, atol=1e-6)
    moved = deform_vertices(soft.corner_index, spec.voxel_coords, spec.voxel_positions[None] + [0.1, 0, 0.2],
                            spec.grid_size, spec.voxel_size)
    np.testing.assert_allclose(moved[0], soft.vertices + np.float32([0.1, 0, 0.2]), atol=1e-6)


def test_run_view_reads_a_run_and_refuses_other_paths(tmp_path):
    with pytest.raises(RunDirectoryError):
        RunView(tmp_path)
    run = tmp_path / "run"
    write_demo_run(run, grid=16, generations=2, population=6, status="running", planned=5)
    view = RunView(run)
    assert view.generations == [0, 1] and view.grid == 16 and view.voxel_size == pytest.approx(0.04)
    assert any("Run in progress: 2 of 5" in n for n in view.notes())
    assert any("probably stopped" in n for n in view.notes(now=1e12))
    gen = view.generation(1)
    ranks = gen.ranking()
    assert ranks and all(gen.valid[i] for i in ranks)
    assert list(gen.fitness[ranks]) == sorted(gen.fitness[ranks], reverse=True)
    assert view.rollout(1)["offset"].dtype == np.float16
    # a half-written history line and a broken generation file are tolerated
    with open(run / "history.jsonl", "a") as f:
        f.write('{"generation": 2, "best_')
    (run / "generations" / "gen_00002.npz").write_bytes(b"\0" * 10)
    assert view.refresh()
    assert len(view.history) == 2 and view.generation(2) is None
    notes = " ".join(view.notes())
    assert "cannot be read" in notes and "Generation 2 is being written" in notes


@pytest.mark.parametrize("grid", [16, 24, 32])
def test_page_in_process_for_any_grid(tmp_path, grid):
    from eco.viewer.app import serve

    run = tmp_path / f"run{grid}"
    write_demo_run(run, grid=grid, generations=1, population=6 if grid == 16 else 3)
    server, viewer = serve(str(run), "127.0.0.1", 0, poll_seconds=0.2)
    try:
        assert server.get_host() == "127.0.0.1"
        s = viewer.summary
        assert s["generation"] == 0 and s["designs"] == (6 if grid == 16 else 3) and s["meshes"] > s["designs"]
        assert 'data-experts="4"' in viewer.design_html.content
        assert 'data-frames="24"' in viewer.rollout_html.content and viewer._playback
        viewer._show_frame(5)
        assert viewer._play_frame == 5
        gen = viewer.generation
        best = gen.ranking()[0]
        name, data = viewer.usd_bytes(best)
        assert name.endswith(".usda") and data.startswith(b"#usda") and b"PhysicsRevoluteJoint" in data
        assert b"timeSamples" in data  # the best design is the recorded rollout's: animated
        invalid = [i for i in range(gen.size) if not gen.valid[i]]
        if invalid:
            assert viewer.usd_bytes(invalid[0]) is None
    finally:
        viewer.close()
        server.stop()


def test_viewer_and_exporter_do_not_import_learning_layers():
    code = (
        "import sys, json; import eco.view, eco.export, eco.viewer.app, eco.viewer.usd, eco.viewer.rundata, "
        "eco.viewer.mesh, eco.viewer.charts, eco.viewer.browser; "
        "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'warp', 'newton', 'viser', 'pxr', 'trimesh') "
        "or m.startswith(('eco.rl', 'eco.evo', 'eco.policy', 'eco.sim', 'eco.genome')))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True,
                         cwd=Path(__file__).resolve().parents[1])
    assert json.loads(out.stdout) == []
