"""Damaged run files: the viewer starts anyway with a note naming the file, ``eco export`` and
``eco run --resume`` refuse in one line (exit 2) or carry on, never a traceback.

Each case copies one small synthetic run directory (``write_demo_run``), damages one file and
starts the viewer in this process on a free loopback port (``eco.viewer.app.serve``, no browser:
the page's state is the viewer's own, as ``test_viewer.py`` reads it in Chromium).
"""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from eco.files import DIGEST_KEY
from eco.viewer.demo_run import write_demo_run
from eco.viewer.rundata import RunView, check_rollout, read_history_lines


@pytest.fixture(scope="module")
def pristine(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("damaged") / "run"
    write_demo_run(path, grid=16, generations=2, population=4, experts=2, latent_dim=8)
    return path


def _npz(path: Path, **arrays) -> None:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    path.write_bytes(buffer.getvalue())


def _load(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def _edit_npz(path: Path, **changes) -> None:
    arrays = _load(path)
    for key, value in changes.items():
        if value is None:
            arrays.pop(key, None)
        else:
            arrays[key] = value
    _npz(path, **arrays)


def _history_line(run: Path, text: bytes) -> None:
    lines = (run / "history.jsonl").read_bytes().splitlines(keepends=True)
    (run / "history.jsonl").write_bytes(lines[0] + text + b"\n" + b"".join(lines[1:]))


def _record(run: Path, **changes) -> bytes:
    """Line 1's record with ``changes``, as a line written by hand or by an eco from before the lines'
    digests (none: with line 1's digest the edit would be caught as damage, ``history-edited-digest``)."""
    record = json.loads((run / "history.jsonl").read_bytes().splitlines()[0])
    record.pop(DIGEST_KEY)
    record.update(changes)
    return json.dumps(record).encode()


def _edited(run: Path) -> bytes:
    """Line 1 with a value changed and its digest kept (a bit flip that leaves valid JSON)."""
    return (run / "history.jsonl").read_bytes().splitlines()[0].replace(b'"generation": 0', b'"generation": 1')


G0, R0 = "generations/gen_00000.npz", "rollouts/gen_00000.npz"

# (name, damage(run), the file the note must name (None: no note expected))
DAMAGES = [
    ("history-json-list", lambda r: _history_line(r, b"[1, 2, 3]"), "history.jsonl line 2 is a JSON list"),
    ("history-json-scalar", lambda r: _history_line(r, b"3"), "history.jsonl line 2 is a JSON int"),
    ("history-invalid-utf8", lambda r: _history_line(r, b'{"generation": 1, "x": "\xff\xfe"}'), "history.jsonl line 2 is not UTF-8"),
    ("history-garbage", lambda r: _history_line(r, b"{{{ not json"), "history.jsonl line 2 is not valid JSON"),
    ("history-string-fitness", lambda r: _history_line(r, _record(r, generation=1, best_fitness="abc")), "best_fitness not a number"),
    ("history-string-sigma", lambda r: _history_line(r, _record(r, generation=1, sigma=[1])), "sigma not a number"),
    ("history-bool-generation", lambda r: _history_line(r, _record(r, generation=True)), "has generation True"),
    ("history-string-generation", lambda r: _history_line(r, _record(r, generation="one")), "has generation 'one'"),
    ("history-negative-generation", lambda r: _history_line(r, _record(r, generation=-4)), "has generation -4"),
    ("history-edited-digest", lambda r: _history_line(r, _edited(r)), "history.jsonl line 2 does not match its digest"),
    ("status-edited-digest", lambda r: (r / "run.json").write_text((r / "run.json").read_text().replace('"grid": 16', '"grid": 32')),
     "run.json does not match its digest"),
    ("history-usage-strings", lambda r: _history_line(r, _record(r, generation=1, expert_usage=["a", "b"])), "expert_usage not a number"),
    ("history-usage-dict", lambda r: _history_line(r, _record(r, generation=1, expert_usage={"a": 1})), "expert_usage not a number"),
    ("history-directory", lambda r: ((r / "history.jsonl").unlink(), (r / "history.jsonl").mkdir()), "history.jsonl cannot be read"),
    ("history-binary", lambda r: (r / "history.jsonl").write_bytes(bytes(range(256))), "history.jsonl line"),
    ("status-invalid-json", lambda r: (r / "run.json").write_text("{oops"), "run.json cannot be read"),
    ("status-list", lambda r: (r / "run.json").write_text("[1, 2]"), "run.json holds a JSON list"),
    ("status-invalid-utf8", lambda r: (r / "run.json").write_bytes(b'{"status": "\xff"}'), "run.json cannot be read"),
    ("status-directory", lambda r: ((r / "run.json").unlink(), (r / "run.json").mkdir()), "run.json cannot be read"),
    ("status-wrong-types", lambda r: (r / "run.json").write_text(json.dumps(
        {"status": 3, "grid": "sixteen", "voxel_size": -1, "expert_count": "x"})), "Unknown run status 3"),
    ("config-invalid-yaml", lambda r: (r / "config.yaml").write_text("a: [1"), "config.yaml cannot be parsed"),
    ("config-binary", lambda r: (r / "config.yaml").write_bytes(b"\x89PNG\x00\xff"), "config.yaml cannot be parsed"),
    ("config-list", lambda r: (r / "config.yaml").write_text("- 1\n"), "config.yaml holds a list"),
    ("config-wrong-types", lambda r: (r / "config.yaml").write_text("generations: abc\ngrid: [1]\nvoxel_size: x\n"), None),
    ("generation-truncated", lambda r: (r / G0).write_bytes((r / G0).read_bytes()[:200]), "gen_00000.npz cannot be read"),
    ("generation-text", lambda r: (r / G0).write_text("hello"), "gen_00000.npz cannot be read"),
    ("generation-labels-out-of-range", lambda r: _edit_npz(r / G0, labels=_load(r / G0)["labels"].astype(np.int64) * 40),
     "labels must lie in 0..9 (0 empty, 1 soft, 2..9 bone ids), found values in 0..320"),
    ("generation-labels-negative", lambda r: _edit_npz(r / G0, labels=_load(r / G0)["labels"].astype(np.int16) - 1),
     "found values in -1..7"),
    ("generation-labels-float", lambda r: _edit_npz(r / G0, labels=_load(r / G0)["labels"].astype(np.float32)), "integer labels"),
    ("generation-labels-3d", lambda r: _edit_npz(r / G0, labels=np.zeros((4, 16, 16), np.uint8)), "no (n, G, G, G) label grids"),
    ("generation-labels-not-cubic", lambda r: _edit_npz(r / G0, labels=np.zeros((4, 16, 8, 16), np.uint8)), "cubic"),
    ("generation-no-designs", lambda r: _edit_npz(r / G0, labels=np.zeros((0, 16, 16, 16), np.uint8)), "holds 0 designs"),
    ("generation-no-labels", lambda r: _edit_npz(r / G0, labels=None), "no (n, G, G, G) label grids"),
    ("generation-bad-per-design", lambda r: _edit_npz(
        r / G0, fitness=np.array(["a", "b"]), valid=np.ones(7, bool), routing=np.full((4, 2), np.nan),
        latents=np.zeros(3), reason=np.zeros(4), is_elite=np.zeros((4, 2))), None),
    ("rollout-zero-frames",
     lambda r: _edit_npz(r / R0, com=np.zeros((0, 3)), offset=np.zeros((0, _load(r / R0)["voxel_coords"].shape[0], 3))),
     "com has shape (0, 3)"),
    ("rollout-coords-out-of-range", lambda r: _edit_npz(r / R0, voxel_coords=_load(r / R0)["voxel_coords"] + 100), "outside the grid"),
    ("rollout-offset-mismatch", lambda r: _edit_npz(r / R0, offset=np.zeros((2, 3, 3))), "offset has shape (2, 3, 3)"),
    ("rollout-nan", lambda r: _edit_npz(r / R0, com=_load(r / R0)["com"] * np.nan), "non-finite"),
    ("rollout-index-string", lambda r: _edit_npz(r / R0, index=np.array("best")), "index is"),
    ("rollout-frame-dt", lambda r: _edit_npz(r / R0, frame_dt=np.float64(-1)), "frame_dt is"),
    ("rollout-missing-key", lambda r: _edit_npz(r / R0, labels=None), "it lacks labels"),
    ("rollout-truncated", lambda r: (r / R0).write_bytes((r / R0).read_bytes()[:100]), "rollouts/gen_00000.npz"),
    ("rollout-labels-float", lambda r: _edit_npz(r / R0, labels=_load(r / R0)["labels"].astype(np.float64)), "labels has shape"),
]


def _damaged(pristine: Path, tmp_path: Path, damage) -> Path:
    run = tmp_path / "run"
    shutil.copytree(pristine, run)
    damage(run)
    return run


@pytest.mark.fault("damaged-files-viewer")
@pytest.mark.parametrize("name, damage, note", DAMAGES, ids=[d[0] for d in DAMAGES])
def test_viewer_starts_on_a_damaged_run_with_a_note(pristine, tmp_path, name, damage, note):
    from eco.viewer.app import serve

    run = _damaged(pristine, tmp_path, damage)
    server, viewer = serve(str(run), "127.0.0.1", 0, poll_seconds=60.0, generation=0)
    try:
        notes = viewer.view.notes()
        shown = viewer.status_html.content
        for number in viewer.view.generations:  # every generation and its rollout can be shown
            viewer._show_generation(number)
        viewer.view.rollout(0)
        notes = viewer.view.notes()
        if note is not None:
            assert any(note in n for n in notes), notes
        assert 'data-status="error"' not in shown
        # the other generation is still there
        assert viewer.view.generation(1) is not None
    finally:
        viewer.close()
        server.stop()


@pytest.mark.fault("damaged-files-export")
@pytest.mark.parametrize("name, damage, note", DAMAGES, ids=[d[0] for d in DAMAGES])
def test_export_on_a_damaged_run_is_one_line_or_works(pristine, tmp_path, capsys, name, damage, note):
    from eco.viewer.export_cli import main as export_main

    run = _damaged(pristine, tmp_path, damage)
    # generation 1 is never damaged: it exports (checked on one damage of each file, to keep it short)
    others = name in ("history-json-list", "status-list", "config-binary", "generation-truncated", "rollout-zero-frames")
    for generation in ("0", "1") if others else ("0",):
        out = tmp_path / f"design-{generation}.usda"
        code = export_main([str(run), "--generation", generation, "--out", str(out), "--animate"])
        captured = capsys.readouterr()
        assert "Traceback" not in captured.err
        if code == 0:
            assert out.is_file() and captured.out.startswith("wrote ")
        else:
            lines = captured.err.strip().splitlines()
            assert code == 2 and len(lines) == 1 and lines[0].startswith("eco export: error: "), captured.err
            assert not out.exists()
    assert (tmp_path / "design-1.usda").is_file() or not others


def test_history_reader_unit():
    assert check_rollout({"com": np.zeros((1, 3)), "offset": np.zeros((1, 1, 3)), "voxel_coords": np.zeros((1, 3), int),
                          "labels": np.ones(1, np.uint8)}, 16) is None


def test_history_reader_keeps_good_lines_and_skips_a_line_being_written(tmp_path):
    path = tmp_path / "history.jsonl"
    path.write_bytes(b'{"generation": 0, "best_fitness": 0.5}\n[1]\n{"generation": 1, "best_fitness": "x"}\n{"generation": 2, "be')
    records, notes = read_history_lines(path)
    assert [r["generation"] for r in records] == [0, 1]
    assert records[0]["best_fitness"] == 0.5 and records[1]["best_fitness"] is None
    assert notes == ["history.jsonl line 2 is a JSON list, not a record; it is skipped.",
                     "history.jsonl line 3 (generation 1): best_fitness not a number; left out."]
    assert RunView  # imported for the module's readers


RESUME_CASES = ["history-json-list", "history-invalid-utf8", "history-string-generation", "history-directory",
                "status-list", "status-invalid-json", "config-invalid-yaml", "config-binary", "config-list",
                "config-wrong-types", "history-edited-digest", "status-edited-digest"]


@pytest.mark.fault("damaged-files-resume")
@pytest.mark.parametrize("name", RESUME_CASES)
def test_resume_of_a_damaged_run_is_one_line_or_resumes(pristine, tmp_path, capsys, name):
    """``eco run --resume`` on a damaged run directory: either it resumes (the damage is in a file
    it repairs or rewrites) or one line ``eco run: error: cannot resume DIR: ...``, never a traceback.
    Only the construction runs here (``_build``), not the generations."""
    from eco.run.__main__ import _build, build_parser

    damage = dict((d[0], d[1]) for d in DAMAGES)[name]
    run = _damaged(pristine, tmp_path, damage)
    started: list = []
    from eco import cli

    code = cli.guarded("run", lambda: _build(build_parser().parse_args(["--resume", str(run)]), started))
    err = capsys.readouterr().err
    assert "Traceback" not in err
    if code == 0:
        assert started and started[0].generation == 0
    else:
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and lines[0].startswith(f"eco run: error: cannot resume {run}: "), err
