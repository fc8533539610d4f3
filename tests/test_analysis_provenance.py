"""eco.provenance (which code made a run) and eco.analysis' use of it: run.json's record, the warning when one
condition's trials come from different code, and the report's list of versions."""

from __future__ import annotations

import json
import shutil
import subprocess

import pytest

from eco import provenance
from eco.analysis.load import load_sweeps
from eco.analysis.synthetic import write_sweep


def _git(cwd, *args):
    subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True,
                   env={"GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t",
                        "GIT_COMMITTER_EMAIL": "t@t", "PATH": "/usr/bin:/bin"})


@pytest.mark.skipif(shutil.which("git") is None, reason="needs git")
def test_capture_records_the_commit_and_a_modified_tree(tmp_path):
    package = tmp_path / "repo" / "eco"
    package.mkdir(parents=True)
    (package / "a.py").write_text("x = 1\n")
    _git(package.parent, "init", "-q")
    _git(package.parent, "add", ".")
    _git(package.parent, "commit", "-qm", "one")
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=package.parent, capture_output=True, text=True).stdout.strip()
    clean = provenance.capture(package)
    assert clean["commit"] == head and clean["modified"] is False and "modified_files" not in clean
    (package / "a.py").write_text("x = 2\n")
    dirty = provenance.capture(package)
    assert dirty["commit"] == head and dirty["modified"] is True and dirty["modified_files"] == ["eco/a.py"]
    assert dirty["source_sha256"] != clean["source_sha256"]  # the sources tell two modified trees apart
    assert provenance.code_key(dirty) != provenance.code_key(clean)
    assert set(provenance.PACKAGES) <= set(clean) and clean["python"]
    assert provenance.describe(dirty).startswith(f"commit {head[:10]} (modified), sources ")


def test_capture_outside_a_checkout_and_describe(tmp_path):
    package = tmp_path / "eco"
    package.mkdir()
    (package / "a.py").write_text("x = 1\n")
    record = provenance.capture(package)
    assert record["commit"] is None and record["modified"] is None and len(record["source_sha256"]) == 64
    assert provenance.describe(None) == "not recorded"
    line = provenance.describe({"commit": "0123456789abcdef", "modified": False, "torch": "2.13.0+cpu",
                                "warp": "1.20.1", "newton": None})
    assert line == "commit 0123456789, torch 2.13.0+cpu, warp 1.20.1, newton absent"
    assert json.dumps(provenance.capture())  # JSON-ready


def test_create_run_directory_writes_the_record(tmp_path):
    from eco.run.process import create_run_directory

    run_dir = create_run_directory(tmp_path / "run", {"seed": 0}, task="flat")
    try:
        status = json.loads((tmp_path / "run" / "run.json").read_text())
    finally:
        run_dir.release()
    assert status["status"] == "running" and status["task"] == "flat"
    assert status["provenance"] == {**provenance.capture(), "source_sha256": status["provenance"]["source_sha256"]}
    assert status["provenance"]["torch"]


def _stamp(trial_dir, record):
    path = trial_dir / "run.json"
    status = json.loads(path.read_text())
    status["provenance"] = record
    path.write_text(json.dumps(status))


def test_analysis_warns_when_a_conditions_trials_come_from_different_code(tmp_path, capsys):
    root = write_sweep(tmp_path / "s", {"flat-moe4": dict(generations=3, population=4),
                                        "flat-baseline": dict(generations=3, population=4, expert_count=1)}, seeds=2)
    one = {"commit": "a" * 40, "modified": False, "source_sha256": "s1", "torch": "2.13.0", "warp": "1.20.1",
           "newton": "1.8.0"}
    # no record anywhere: nothing to warn about, and the report says "not recorded"
    sweep = load_sweeps([root])
    assert sweep.code_warnings() == []
    assert {c.name: c.code_versions() for c in sweep.conditions}["flat-moe4"] == {
        "not recorded": ["flat-moe4/seed-0", "flat-moe4/seed-1"]}
    for seed in (0, 1):
        _stamp(root / "flat-moe4" / f"seed-{seed}", one)
        _stamp(root / "flat-baseline" / f"seed-{seed}", dict(one, newton="1.9.0" if seed else "1.8.0"))
    warnings = load_sweeps([root]).code_warnings()
    assert len(warnings) == 1 and warnings[0].startswith("condition flat-baseline: its trials come from 2 different")
    assert "newton 1.9.0" in warnings[0] and "newton 1.8.0" in warnings[0]

    from eco.analysis.__main__ import main

    assert main([str(root), "--out", str(tmp_path / "r"), "--no-gif", "--resamples", "199"]) == 0
    assert "warning: condition flat-baseline: its trials come from 2" in capsys.readouterr().err
    report = (tmp_path / "r" / "report.md").read_text()
    assert "## Code and library versions" in report and "commit aaaaaaaaaa, torch 2.13.0, warp 1.20.1, newton 1.9.0" in report
    assert "**Warning: trials of one condition come from different code.**" in report


def test_a_resume_on_other_code_is_a_second_version(tmp_path):
    root = write_sweep(tmp_path / "s", {"flat-moe4": dict(generations=3, population=4)}, seeds=1)
    trial = root / "flat-moe4" / "seed-0"
    one = {"commit": "a" * 40, "modified": False, "source_sha256": "s1", "torch": "t", "warp": "w", "newton": "n"}
    _stamp(trial, one)
    status = json.loads((trial / "run.json").read_text())
    status["provenance_resumed"] = [dict(one, resumed="later")]
    (trial / "run.json").write_text(json.dumps(status))
    assert load_sweeps([root]).code_warnings() == []  # the same code resumed it
    status["provenance_resumed"] = [dict(one, commit="b" * 40, resumed="later")]
    (trial / "run.json").write_text(json.dumps(status))
    (warning,) = load_sweeps([root]).code_warnings()
    assert "commit aaaaaaaaaa" in warning and "commit bbbbbbbbbb" in warning
