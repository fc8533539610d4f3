"""Fault injection on a pretraining run directory (``python -m eco.run.pretrain``), as
tests/test_fault_injection.py does on ``eco run``'s: kills at every file event, bit flips and
truncations of its checkpoint, history, record copies, warm start and the kept expert's sidecar, a
second writer in another process, a full disk at each file an iteration writes. Tiny sizes (two
copies of Demo 2, 0.3 s episodes): a run of 3 iterations takes about a second. Every case is
recorded under tests/faults.py's rows (``make fault-report``)."""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path

import pytest
import torch

from eco.files import DiskFullError
from eco.run.pretrain import load_pretrain_config
from eco.run.pretrain.trainer import Pretraining
from eco.run.rundir import RunDirectory, RunDirectoryError
from faults import FileEvents, SimulatedKill, bit_flips, cuts, damages, files, held_by_another_process, temporaries
from pretrain_helpers import TINY, expert_tensors, scientific

ROOT = Path(__file__).resolve().parents[1]
ITERATIONS = 3
CONFIG = dict(TINY, iterations=ITERATIONS)  # validations after iterations 2 and 3: expert.pt written at 2 (and 3)


def _config():
    return load_pretrain_config(None, CONFIG)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted run: its directory, history and file-event log."""
    out = tmp_path_factory.mktemp("pretrain-reference") / "run"
    with FileEvents() as events:
        history = Pretraining.start(_config(), out).run()
    assert [r["iteration"] for r in history] == list(range(1, ITERATIONS + 1))
    return out, scientific(history), events.log


def _same_expert(a: Path, b: Path) -> bool:
    x, y = expert_tensors(a), expert_tensors(b)
    return x.keys() == y.keys() and all(torch.equal(torch.as_tensor(x[k]), torch.as_tensor(y[k])) for k in x)


def _kept_validation(run: Path) -> dict:
    return json.loads((run / "expert.json").read_text())["validation"]


def _resume_and_release(path: Path) -> Pretraining:
    run = Pretraining.resume(path)
    run.dir.release()
    return run


@pytest.fixture
def finished(tmp_path, reference):
    """A copy of the reference run directory, to damage."""
    import shutil

    out = tmp_path / "run"
    shutil.copytree(reference[0], out)
    (out / ".lock").unlink(missing_ok=True)
    return out


# ---- kills -------------------------------------------------------------------------------------------
@pytest.mark.slow  # about 30 killed runs and their resumes
def test_a_pretraining_killed_at_any_file_event_resumes_to_the_uninterrupted_run(tmp_path, reference, faults):
    out_ref, history, log = reference
    written = " ".join(path for _, path in log)
    assert all(name in written for name in ("last.pt", "expert.pt", "expert.json", "records/", "history.jsonl", "run.json"))
    for k in range(len(log)):
        kind, path = log[k]
        with faults.case("kill-pretrain-file-events", f"event {k} ({kind} {Path(path).name})"):
            out = tmp_path / f"kill-{k}"
            with FileEvents(kill_at=k), pytest.raises(SimulatedKill):
                Pretraining.start(_config(), out).run()
            if not (out / "config.yaml").is_file():  # killed while the directory was being made
                assert not out.exists() or not any(out.iterdir())
                run = Pretraining.start(_config(), out)
            else:
                run = Pretraining.resume(out)
            assert scientific(run.run()) == history
            assert _same_expert(out / "expert.pt", out_ref / "expert.pt")
            assert _kept_validation(out) == _kept_validation(out_ref)
            assert temporaries(out) == []
            assert json.loads((out / "run.json").read_text())["status"] == "finished"


# ---- bit flips and truncations -------------------------------------------------------------------------
def pretrain_cli(capsys, *argv) -> tuple[int, list[str]]:
    from eco.run.pretrain.__main__ import main

    capsys.readouterr()
    code = main([str(a) for a in argv])
    return code, capsys.readouterr().err.strip().splitlines()


def test_bit_flips_and_cuts_of_the_pretraining_checkpoint_are_refused_in_one_line(finished, capsys, faults):
    path = finished / "checkpoints" / "last.pt"
    good = path.read_bytes()
    before = files(finished)
    for label, damaged in damages(good, bit_flips(good, 12, seed=11, extra=(0, 8 * len(good) - 1)), cuts(good, seed=11)):
        with faults.case("flip-pretrain-checkpoint", label):
            path.write_bytes(damaged)
            code, err = pretrain_cli(capsys, "--resume", finished)
            assert code == 2 and len(err) == 1 and str(path) in err[0], err
            assert files(finished) == dict(before, **{"checkpoints/last.pt": damaged})
    path.write_bytes(good)


def test_bit_flips_and_cuts_of_the_pretraining_history_lose_no_record(finished, faults):
    """Read first by eco.analysis.pretrain (the validations it selects by, or a note naming the
    damaged line), then resumed (every line back verbatim)."""
    from eco.analysis.pretrain import load_pretrain_sweep

    path = finished / "history.jsonl"
    good = path.read_bytes()
    lines = good.decode().split("\n")
    (reference_trial,), _ = load_pretrain_sweep(finished)
    for label, damaged in damages(good, bit_flips(good, 16, seed=12), cuts(good, seed=12, count=2)):
        with faults.case("flip-pretrain-history", label):
            path.write_bytes(damaged)
            (trial,), notes = load_pretrain_sweep(finished)
            same = (trial.validations, trial.iterations_done) == (reference_trial.validations, reference_trial.iterations_done)
            assert same or any("history.jsonl" in n for n in notes), notes
            _resume_and_release(finished)
            assert path.read_text().split("\n") == lines
    path.write_bytes(good)


def test_bit_flips_and_cuts_of_a_record_copy_never_rebuild_a_wrong_record(finished, capsys, faults):
    """Iteration 2's history line is cut off and its copy in records/ damaged: the resume rebuilds the
    line verbatim from the copy, or says it cannot; never another record in its place."""
    history = finished / "history.jsonl"
    lines = history.read_text().splitlines()
    path = finished / "records" / "iteration_000002.json"
    good = path.read_bytes()
    for label, damaged in damages(good, bit_flips(good, 16, seed=13), cuts(good, seed=13, count=2)):
        with faults.case("flip-pretrain-records", label):
            path.write_bytes(damaged)
            history.write_text(lines[0] + "\n" + lines[1][:50] + "\n" + lines[2] + "\n")
            capsys.readouterr()
            _resume_and_release(finished)
            err = capsys.readouterr().err
            after = history.read_text().splitlines()
            if after != lines:
                assert after == [lines[0], lines[2]], after[1][:200]
                assert "no record of generation 1" in err and "cannot be rebuilt" in err and str(path) in err, err
            assert path.read_bytes() == damaged
    path.write_bytes(good)


def test_bit_flips_and_cuts_of_a_warm_start_record_are_noted_or_read_as_written(finished, faults):
    """``warm_start.json`` (what the gait warm start writes, with its digest): eco.analysis.pretrain
    reads its validation, which competes for the kept expert as iteration 0, as written, or notes
    the file and leaves it out."""
    from eco.analysis.pretrain import load_pretrain_sweep
    from eco.files import atomic_write_json, with_digest

    path = finished / "warm_start.json"
    validation = {"episode_return": 1.25, "terms": {"move": 0.75}, "upright_fraction": 1.0, "kept": True}
    atomic_write_json(path, with_digest({"search": {"candidates": 4}, "validation": validation}))
    good = path.read_bytes()
    (reference_trial,), notes = load_pretrain_sweep(finished)
    assert notes == [] and reference_trial.validations[0] == (0, validation)
    for label, damaged in damages(good, bit_flips(good, 16, seed=14), cuts(good, seed=14, count=2)):
        with faults.case("flip-pretrain-warm-start", label):
            path.write_bytes(damaged)
            (trial,), notes = load_pretrain_sweep(finished)
            if trial.validations != reference_trial.validations:
                assert any("warm_start.json unreadable" in n for n in notes), notes
                assert trial.validations == reference_trial.validations[1:]
            assert path.read_bytes() == damaged
    path.write_bytes(good)


def test_a_damaged_expert_sidecar_changes_no_reader(finished, faults):
    """No reader depends on ``expert.json`` (the kept expert's description): damaged, the expert still
    loads with its weights and the run still resumes."""
    from eco.policy import GraphTransformerExpert

    path = finished / "expert.json"
    good = path.read_bytes()
    weights = GraphTransformerExpert.load(finished / "expert.pt").state_dict()
    cases = damages(good, bit_flips(good, 6, seed=15), cuts(good, seed=15, count=1)) + [("garbage", b"\xff\x00 not json")]
    for label, damaged in cases:
        with faults.case("flip-expert-sidecar", label):
            path.write_bytes(damaged)
            loaded = GraphTransformerExpert.load(finished / "expert.pt").state_dict()
            assert loaded.keys() == weights.keys() and all(torch.equal(loaded[k], weights[k]) for k in weights)
            assert _resume_and_release(finished).iteration == ITERATIONS
            assert path.read_bytes() == damaged
    path.write_bytes(good)


# ---- two writers -----------------------------------------------------------------------------------------
def test_a_pretraining_held_by_another_process_is_refused_naming_it(finished, capsys, faults):
    with held_by_another_process(finished) as holder, faults.case("writers-pretrain", "another process holds the lock"):
        before = files(finished)
        code, err = pretrain_cli(capsys, "--resume", finished)
        assert code == 2 and len(err) == 1 and f"is being written by pid {holder.pid} on host" in err[0], err
        with pytest.raises(RunDirectoryError, match=f"pid {holder.pid}"):
            Pretraining.resume(finished)
        assert files(finished) == before
    _resume_and_release(finished)  # the holder has ended: accepted


# ---- a full disk ---------------------------------------------------------------------------------------------
# (what fails: a path part and how many such writes/fsyncs pass first, the file named, iterations on disk after it)
FULL_POINTS = [
    ("last.pt", 1, "checkpoints/last.pt", [1, 2]),  # iteration 2's line is written, its checkpoint is not
    ("expert.pt", 0, "expert.pt", [1]),  # the first validation (iteration 2) keeps its expert
    ("expert.json", 0, "expert.json", [1]),
    ("records/.iteration_000002", 0, "records/iteration_000002.json", [1]),
    ("history.jsonl", 2, "history.jsonl", [1]),  # iteration 1's write and fsync pass
    ("run.json", 1, "run.json", [1, 2, 3]),  # the finish: run.json cannot be written, not even "stopped"
]


@pytest.mark.parametrize("part, skip, named, left", FULL_POINTS, ids=[f"{p[0]}-{p[1]}" for p in FULL_POINTS])
def test_a_full_disk_stops_the_pretraining_in_one_line_and_resume_finishes_it(reference, tmp_path, capsys, faults,
                                                                              part, skip, named, left):
    from eco.run.pretrain.__main__ import main

    _, history, _ = reference
    full = tmp_path / "full"
    args = ["--out", str(full), *[f"{k}={json.dumps(v) if isinstance(v, dict) else v}" for k, v in CONFIG.items()]]
    with faults.case("full-pretrain", f"ENOSPC at {part} (after {skip})"):
        capsys.readouterr()
        with FileEvents(fail=(part, errno.ENOSPC, skip)):
            code = main(args)
        err = [line for line in capsys.readouterr().err.strip().splitlines() if not line.startswith("[eco] iteration")]
        assert code == 3 and len(err) == 1 and err[0].startswith(f"error: disk full at {full / named}"), err
        assert err[0].endswith(f"eco pretrain --resume {full}")
        status = json.loads((full / "run.json").read_text())
        if named == "run.json":  # too full to say so: run.json stays as it was
            assert status["status"] == "running"
        else:
            assert status["status"] == "stopped" and status["reason"].startswith("disk full at ")
            assert status["resume"] == f"eco pretrain --resume {full}"
        intact, damaged = RunDirectory(full).scan_history()
        assert [r["iteration"] for _, _, r in intact] == left and damaged == []  # what was written stays, whole
        assert temporaries(full) == []
        assert main(["--resume", str(full)]) == 0  # space freed
        assert scientific(RunDirectory(full).read_history()) == history
        assert json.loads((full / "run.json").read_text())["status"] == "finished"


def test_an_injected_enospc_is_a_disk_full_error_naming_the_file(tmp_path):
    """The injection itself: a failed write raises ENOSPC as an OSError that eco.files turns into
    DiskFullError naming the file (what the cases above rely on)."""
    from eco.files import atomic_write_text

    with FileEvents(fail=("x.txt", errno.ENOSPC)), pytest.raises(DiskFullError, match=f"disk full at {tmp_path / 'x.txt'}"):
        atomic_write_text(tmp_path / "x.txt", "text")
    assert os.listdir(tmp_path) == []
