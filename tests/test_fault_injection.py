"""Fault injection on a run directory: kills at file events, bit flips, truncations, crafted
checkpoints, damaged history lines, concurrent writers, interrupted creation, a full disk.

The loop runs in process with a fast stand-in for ``evaluate_generation`` (deterministic, and it
draws from every random stream a real generation draws from: the loop's generator, numpy's,
Python's and torch's global generators, PPO's generator, and it steps the AdamW optimiser), so
that "resumed == uninterrupted" checks the whole checkpoint. A kill is simulated at a file
primitive of ``eco.files`` (the process dies there: no later write, no clean-up of temporary
files, no truncation of a partial line); the disk-full test runs on a real 5 MB tmpfs in a user
namespace where the machine allows it (``unshare -r -m``), else ENOSPC is injected at ``os.write``.
The injection helpers are tests/faults.py's; every case is recorded under a row of its ``ROWS``, from
which ``make fault-report`` regenerates the table of docs/reliability.md.
"""

from __future__ import annotations

import errno
import json
import os
import random
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from eco.config import ConfigError
from eco.files import DiskFullError
from eco.run import loop
from eco.run.generation import GenerationResult
from eco.run.rundir import RunDirectory, RunDirectoryError
from faults import FileEvents, SimulatedKill, bit_flips, cuts, damages, files, held_by_another_process, temporaries, zip_field_bits

ROOT = Path(__file__).resolve().parents[1]
GENERATIONS = 3


# ---- a fast, deterministic run ---------------------------------------------------------------------
def fake_evaluate(latents, vae, learner, config, rng, progress=None) -> GenerationResult:
    """Fitness from the latents, the controller's weights and every random stream; one AdamW step."""
    n = len(latents)
    params = [p for p in learner.policy.parameters() if p.requires_grad]
    loss = sum((p.float() ** 2).sum() for p in params) * 1e-3
    learner.actor_optimizer.zero_grad()
    loss.backward()
    learner.actor_optimizer.step()
    with torch.no_grad():
        drift = float(torch.randn(1)) + float(torch.rand(1, generator=learner.generator))
        weight = float(sum(p.double().sum() for p in params))
    noise = rng.normal(size=n) + np.random.rand(n) + random.random()
    fitness = -np.sum(latents[:, :8] ** 2, axis=1) + 1e-3 * noise + 1e-6 * weight + 1e-4 * drift
    valid = np.arange(n) % 3 != 1
    fitness = np.where(valid, fitness, np.nan)
    k = learner.policy.expert_count
    grid = config.grid
    return GenerationResult(
        labels=np.zeros((n, grid, grid, grid), np.uint8), valid=valid,
        reason=["" if v else "disconnected" for v in valid], fitness=fitness, raw_fitness=fitness,
        rollout_fitness=np.stack([fitness, fitness], axis=1), peak_fitness=fitness,
        routing=np.full((n, k), 1.0 / k), effective_limb_count=np.where(valid, 2.0, np.nan),
        mass_bias=np.where(valid, 0.5, np.nan), joint_count=np.where(valid, 2, 0), ppo=[{"loss": float(loss.detach())}],
        seconds={"decode_compile": 0.0}, best=int(np.nanargmax(fitness)),
        rollout={"com": np.zeros((3, 3)), "labels": np.zeros(5, np.uint8)},
    )


@pytest.fixture(scope="module")
def config():
    from eco.run.config import load_run_config

    return load_run_config(ROOT / "configs" / "smoke.yaml", {"generations": GENERATIONS, "seed": 5})


_VAE_LOADER = loop.load_run_vae
_VAES: dict = {}


def _load_vae_once(config):
    """The run's VAE, loaded once per path and device for the whole module."""
    key = (str(loop.vae_path(config)), config.device)
    if key not in _VAES:
        # building the model draws its initial weights: keep the seeded streams untouched, so
        # that the first run of the module draws what every later one draws
        states = random.getstate(), np.random.get_state()
        with torch.random.fork_rng(devices=[]):
            _VAES[key] = _VAE_LOADER(config)
        random.setstate(states[0])
        np.random.set_state(states[1])
    return _VAES[key]


def _patch(mp) -> None:
    mp.setattr(loop, "load_run_vae", _load_vae_once)
    mp.setattr(loop, "evaluate_generation", fake_evaluate)
    mp.setattr(loop.Run, "_writer_", lambda self: None)  # TensorBoard is not under test


@pytest.fixture(autouse=True)
def fast(monkeypatch):
    _patch(monkeypatch)


def scientific(history):
    return [{k: v for k, v in r.items() if k != "seconds"} for r in history]


@pytest.fixture(scope="module")
def reference(tmp_path_factory, config):
    """The uninterrupted run: its history (without wall times)."""
    mp = pytest.MonkeyPatch()
    _patch(mp)
    try:
        out = tmp_path_factory.mktemp("reference") / "run"
        with FileEvents() as events:
            history = loop.Run.start(config, out).run()
    finally:
        mp.undo()
    assert [r["generation"] for r in history] == list(range(GENERATIONS))
    return scientific(history), events.log


# ---- file events and kills -------------------------------------------------------------------------------
@pytest.mark.slow  # about a minute on a loaded 2-core machine: every event of the run killed, and its resume
def test_kill_at_every_file_event_then_resume_equals_the_uninterrupted_run(tmp_path, config, reference, faults):
    history, log = reference
    written = " ".join(path for _, path in log)
    assert all(name in written for name in ("creating", "gen_00001", "rollouts", "history.jsonl", "last.pt", "run.json"))
    for k in range(len(log)):
        with faults.case("kill-run-file-events", f"event {k} ({log[k][0]} {Path(log[k][1]).name})"):
            out = tmp_path / f"kill-{k}"
            with FileEvents(kill_at=k) as events, pytest.raises(SimulatedKill):
                loop.Run.start(config, out).run()
            kind, path = events.log[-1]
            if not (out / "config.yaml").is_file():
                # killed while the directory was being made: nothing at --out, and --out starts it again
                assert not out.exists() or not any(out.iterdir())
                run = loop.Run.start(config, out)
            else:
                run = loop.Run.resume(out)
            resumed = scientific(run.run())
            assert resumed == history, f"kill at event {k} ({kind} {path})"
            assert temporaries(out) == [], f"kill at event {k}: temporary files left"
            assert json.loads((out / "run.json").read_text())["status"] == "finished"


# ---- the checkpoint: bit flips, truncations, crafted files ------------------------------------------------
@pytest.fixture
def finished(tmp_path, config, reference):
    out = tmp_path / "run"
    loop.Run.start(config, out).run()
    return out


def test_every_bit_flip_and_truncation_of_the_checkpoint_is_refused_and_changes_nothing(finished, faults):
    checkpoint = finished / "checkpoints" / "last.pt"
    good = checkpoint.read_bytes()
    before = files(finished)
    flips = bit_flips(good, 10, seed=0, extra=(0, 8 * 40 + 3, len(good) * 8 - 1))
    for label, damaged in damages(good, flips, [0, 10, 40, 100, len(good) // 2, len(good) - 1]):
        with faults.case("flip-run-checkpoint", label):
            checkpoint.write_bytes(damaged)
            with pytest.raises(ConfigError, match="damaged|not an eco state file") as err:
                loop.Run.resume(finished)
            assert "\n" not in str(err.value) and str(checkpoint) in str(err.value)
            assert files(finished) == dict(before, **{"checkpoints/last.pt": damaged})
    checkpoint.write_bytes(good)
    assert files(finished) == before


def _resume_and_release(path: Path) -> None:
    loop.Run.resume(path).dir.release()


def _first_digit_after(text: str, key: str) -> int:
    """Offset of the first digit after ``key`` in ``text``."""
    at = text.index(key) + len(key)
    return next(i for i in range(at, len(text)) if text[i].isdigit())


def test_bit_flips_and_cuts_of_the_history_lose_no_record(finished, faults):
    """A flip anywhere in history.jsonl, also one that leaves valid JSON (a digit, a letter of a key,
    the line's digest), and a cut at any length: the resume puts back every line verbatim."""
    path = finished / "history.jsonl"
    good = path.read_bytes()
    text = good.decode()
    lines = text.split("\n")[:-1]
    special = (8 * text.index("\n"), 8 * _first_digit_after(text, '"best_fitness": '), 8 * (text.index('"digest"') + 3) + 1,
               8 * (text.index('"digest": "') + 13), 8 * _first_digit_after(text, '"generation": ') + 1)
    for label, damaged in damages(good, bit_flips(good, 16, seed=3, extra=special), cuts(good, seed=3, count=2)):
        with faults.case("flip-run-history", label):
            path.write_bytes(damaged)
            (finished / "history.removed.jsonl").unlink(missing_ok=True)
            _resume_and_release(finished)
            assert path.read_text().split("\n") == lines + [""]
            removed = finished / "history.removed.jsonl"
            moved = removed.read_text().split("\n")[:-1] if removed.is_file() else []  # lines whole lost: none
            assert set(moved) <= set(damaged.decode("utf-8", errors="replace").split("\n")), moved  # verbatim
    path.write_bytes(good)


@pytest.mark.slow  # about 60 resumes: 10-20 s
def test_bit_flips_and_cuts_of_a_generation_file_never_rebuild_a_wrong_record(finished, faults, capsys):
    """Generation 1's history line is lost and its npz damaged (a flip in the compressed data or in any
    field of the zip's headers, a cut): the resume rebuilds the record exactly or says it cannot."""
    history = finished / "history.jsonl"
    lines = history.read_text().splitlines()
    path = finished / "generations" / "gen_00001.npz"
    good = path.read_bytes()
    bits = sorted(set(bit_flips(good, 12, seed=4, extra=(0, 8 * len(good) - 1)) + zip_field_bits(good, seed=4)))
    for label, damaged in damages(good, bits, cuts(good, seed=4)):
        with faults.case("flip-run-generation", label):
            path.write_bytes(damaged)
            history.write_text(lines[0] + "\n" + lines[2] + "\n")
            capsys.readouterr()
            _resume_and_release(finished)
            err = capsys.readouterr().err
            after = history.read_text().splitlines()
            if after == lines:  # rebuilt exactly from the copy of its line the npz keeps
                assert "generation(s) 1 although" in err and "(exact)" in err, err
            else:  # never another record in its place
                assert after == [lines[0], lines[2]], after[1][:200]
                assert "no record of generation 1" in err and "cannot be rebuilt" in err and str(path) in err, err
            assert path.read_bytes() == damaged
    path.write_bytes(good)
    history.write_text("\n".join(lines) + "\n")


def test_bit_flips_and_cuts_of_run_json_are_refused_in_one_line(finished, faults):
    path = finished / "run.json"
    good = path.read_bytes()
    before = files(finished)
    for label, damaged in damages(good, bit_flips(good, 16, seed=5, extra=(0,)), cuts(good, seed=5)):
        with faults.case("flip-run-status", label):
            path.write_bytes(damaged)
            if damaged == good[:-1]:  # only the final newline is gone: the same status, still whole
                _resume_and_release(finished)
                assert json.loads(path.read_text())["status"] == "running"
                continue
            with pytest.raises(RunDirectoryError) as err:
                loop.Run.resume(finished)
            message = str(err.value)
            assert "\n" not in message and str(path) in message and "restore it from a copy, or delete it" in message
            assert files(finished) == dict(before, **{"run.json": damaged})
    path.write_bytes(good)


class _Payload:
    """Pickles to a call of ``os.system("touch MARKER")``: unpickling it creates ``marker``."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {shlex.quote(str(self.marker))}",))


def _rewrite(checkpoint: Path, change) -> None:
    from eco import statefile

    state = statefile.read(checkpoint, loop.CHECKPOINT_FORMAT)
    change(state)
    statefile.write(checkpoint, state, loop.CHECKPOINT_FORMAT)


def _add_raw_key(checkpoint: Path, key: str, value) -> None:
    """Add ``key: value`` (raw JSON) to the header's tree and re-seal the digest, as a forger would."""
    import hashlib

    from eco import statefile

    raw = checkpoint.read_bytes()
    body = raw[len(statefile.MAGIC) + 32:]
    n = int.from_bytes(body[:8], "little")
    header = json.loads(body[8:8 + n])
    header["tree"][key] = value
    text = json.dumps(header).encode()
    body = len(text).to_bytes(8, "little") + text + body[8 + n:]
    checkpoint.write_bytes(statefile.MAGIC + hashlib.sha256(body).digest() + body)


@pytest.mark.fault("crafted-run-checkpoint")
@pytest.mark.parametrize("craft", ["pickle-file", "pickle-in-key", "reduce-key", "forged-cma-fields", "generation--3",
                                   "generation-10**6", "generation-true", "cma-generation-mismatch", "cma-alias-ask",
                                   "cma-view-ask", "nan-weights", "inf-optimiser-state"])
def test_crafted_checkpoints_are_refused_and_run_nothing(finished, craft, tmp_path):
    import pickle

    checkpoint = finished / "checkpoints" / "last.pt"
    marker = tmp_path / "code-ran"  # what the crafted code would create (outside the run directory)
    if craft == "pickle-file":  # the version-1 format, a torch pickle, with code in it
        torch.save({"version": 2, "generation": 1, "x": _Payload(marker)}, checkpoint)
        message = "pickle"
    elif craft == "pickle-in-key":  # a state file cannot hold bytes at all: forge them as an array of uint8
        _rewrite(checkpoint, lambda s: s["search"].__setitem__("es", np.frombuffer(pickle.dumps(_Payload(marker)), np.uint8)))
        message = "does not fit|malformed"
    elif craft == "reduce-key":  # one key added to a sealed file, naming a callable the way pickle does
        _add_raw_key(checkpoint, "x", {"__reduce__": ["os.system", [f"touch {shlex.quote(str(marker))}"]]})
        message = "unknown tag"
    elif craft == "forged-cma-fields":
        _rewrite(checkpoint, lambda s: s["search"]["es"]["fields"].__setitem__("opts", {"randn": "os.system"}))
        message = "not a CMA-ES state field"
    elif craft.startswith("generation-") and craft != "generation-true":
        value = -3 if craft == "generation--3" else 10**6
        _rewrite(checkpoint, lambda s: s.__setitem__("generation", value))
        message = "outside 0..3"
    elif craft == "generation-true":
        _rewrite(checkpoint, lambda s: s.__setitem__("generation", True))
        message = "outside 0..3"
    elif craft == "cma-alias-ask":  # an alias naming a method replaced it by an array: 'numpy.float64' object is not callable
        _rewrite(checkpoint, lambda s: s["search"]["es"]["aliases"].append(["mean", "ask"]))
        message = "does not name two CMA-ES state fields"
    elif craft == "cma-view-ask":
        _rewrite(checkpoint, lambda s: s["search"]["es"]["views"].append(["C", "tell", 0, [2], [8], True]))
        message = "does not name two CMA-ES state fields"
    elif craft == "nan-weights":  # the policy sampled from NaN probabilities: a RuntimeError deep in torch
        def poison(s):
            weights = s["learner"]["policy"]
            key = next(k for k, v in weights.items() if v.is_floating_point() and v.numel() > 1)
            weights[key][0] = float("nan")
        _rewrite(checkpoint, poison)
        message = r"holds NaN or infinite values in learner\.policy\."
    elif craft == "inf-optimiser-state":
        def poison(s):
            state = s["learner"]["actor_optimizer"]["state"]
            first = next(iter(state.values()))
            first["exp_avg"].view(-1)[0] = float("inf")
        _rewrite(checkpoint, poison)
        message = r"holds NaN or infinite values in learner\.actor_optimizer\.state"
    else:
        _rewrite(checkpoint, lambda s: s.__setitem__("generation", 2))
        message = "holds a CMA-ES state of 3 generations"
    before = files(finished)
    with pytest.raises(ConfigError, match=message):
        loop.Run.resume(finished)
    assert not marker.exists(), "the crafted checkpoint ran code"
    assert files(finished) == before


# ---- history damage and power cuts ----------------------------------------------------------------------------
@pytest.mark.fault("damaged-run-history")
def test_a_damaged_history_line_loses_no_intact_record(tmp_path, config, reference, capsys):
    from eco.run.config import load_run_config

    config6 = load_run_config(ROOT / "configs" / "smoke.yaml", {"generations": 6, "seed": 5})
    out = tmp_path / "six"
    full = loop.Run.start(config6, out).run()
    lines = (out / "history.jsonl").read_text().splitlines()
    cut = lines[1][: len(lines[1]) // 2]
    (out / "history.jsonl").write_text("\n".join([lines[0], cut] + lines[2:]) + "\n")
    run = loop.Run.resume(out)
    # every intact line verbatim, and the damaged one's record rebuilt exactly from gen_00001.npz
    assert (out / "history.jsonl").read_text().splitlines() == lines
    assert (out / "history.removed.jsonl").read_text() == cut + "\n"
    err = capsys.readouterr().err
    assert "line 2" in err and "no record of generation(s) 1" in err and "rebuilt" in err
    assert run.run()[-1]["generation"] == 5 and len(full) == 6


def test_a_history_line_is_synced_before_the_checkpoint_that_counts_it(tmp_path, config, reference):
    _, log = reference
    order = [(kind, Path(path).name) for kind, path in log if kind == "fsync" and ("history" in path or "last.pt" in path)]
    # per generation: the history line's fsync, then the checkpoint's
    names = ["history" if "history" in name else "checkpoint" for _, name in order]
    assert names == ["history", "checkpoint"] * GENERATIONS


@pytest.mark.fault("damaged-run-history")
def test_a_checkpoint_without_its_history_line_gets_the_record_back(finished, capsys):
    lines = (finished / "history.jsonl").read_text().splitlines()
    (finished / "history.jsonl").write_text("\n".join(lines[:-1]) + "\n")  # a power cut lost the last line
    loop.Run.resume(finished)
    err = capsys.readouterr().err
    assert f"no record of generation(s) {GENERATIONS - 1}" in err and "rebuilt" in err
    assert (finished / "history.jsonl").read_text().splitlines() == lines


@pytest.mark.fault("damaged-run-history")
def test_a_cut_off_last_history_line_is_moved_aside_and_its_record_rebuilt(finished, reference, capsys):
    lines = (finished / "history.jsonl").read_text().splitlines()
    cut = lines[-1][: len(lines[-1]) // 3]
    (finished / "history.jsonl").write_text("\n".join(lines[:-1] + [cut]))  # no newline: cut off mid-write
    run = loop.Run.resume(finished)
    assert (finished / "history.jsonl").read_text().splitlines() == lines
    assert (finished / "history.removed.jsonl").read_text() == cut + "\n"
    assert scientific(run.run()) == reference[0]  # nothing left to run; the whole history is there


@pytest.mark.fault("damaged-run-history")
def test_a_history_record_of_the_wrong_type_is_moved_aside_and_rebuilt(finished, capsys):
    from eco.run.__main__ import summary

    lines = (finished / "history.jsonl").read_text().splitlines()
    record = json.loads(lines[1])
    record["best_fitness"] = "high"  # an edited line: summary() formatted it with :.4f (ValueError)
    edited = json.dumps(record)
    (finished / "history.jsonl").write_text("\n".join([lines[0], edited] + lines[2:]) + "\n")
    run = loop.Run.resume(finished)
    assert (finished / "history.jsonl").read_text().splitlines() == lines
    assert (finished / "history.removed.jsonl").read_text() == edited + "\n"
    assert "run directory" in summary(run.run(), finished)


@pytest.mark.fault("damaged-run-history")
def test_a_record_of_an_older_run_is_rebuilt_from_its_arrays(finished, capsys):
    from eco.run.__main__ import summary

    lines = (finished / "history.jsonl").read_text().splitlines()
    path = finished / "generations" / "gen_00001.npz"
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files if k != "record"}  # an npz written before the record was kept
    np.savez(path, **arrays)
    (finished / "history.jsonl").write_text("\n".join([lines[0]] + lines[2:]) + "\n")
    run = loop.Run.resume(finished)
    assert "no PPO statistics" in capsys.readouterr().err
    history = run.run()
    assert [r["generation"] for r in history] == list(range(GENERATIONS))
    old, new = json.loads(lines[1]), history[1]
    for key in ("fitness", "told_fitness", "peak_fitness", "valid", "reason", "is_elite", "routing", "best_fitness",
                "mean_fitness", "mean_peak_fitness", "best_index", "valid_fraction", "diverged", "effective_limb_count"):
        assert new[key] == old[key], key
    assert new["sigma"] is None and "rebuilt" in new
    assert "run directory" in summary(history, finished)  # a record without sigma prints too


@pytest.mark.fault("damaged-run-status")
@pytest.mark.parametrize("content", [b"[1, 2, 3]", b"\xff\xfe\x00garbage", b"{\"status\": ", b"42"])
def test_a_damaged_run_json_is_refused_in_one_line_and_changes_nothing(finished, content):
    (finished / "run.json").write_bytes(content)
    before = files(finished)
    with pytest.raises(RunDirectoryError) as err:
        loop.Run.resume(finished)
    text = str(err.value)
    assert "run.json" in text and "status file" in text and ("object" in text or "not JSON" in text)
    assert "attribute" not in text and "codec" not in text
    assert files(finished) == before
    assert RunDirectory(finished).read_status() == {}  # the lenient reader (sweep, analysis) reads no status


def test_out_naming_a_file_is_not_told_to_resume(tmp_path, config):
    out = tmp_path / "notes.txt"
    out.write_text("mine")
    with pytest.raises(RunDirectoryError) as err:
        loop.Run.start(config, out)
    assert "is a file, not a directory" in str(err.value) and "--resume" not in str(err.value)
    assert out.read_text() == "mine"


@pytest.mark.fault("damaged-run-history")
def test_a_lost_record_whose_arrays_are_gone_too_is_named(finished, capsys):
    lines = (finished / "history.jsonl").read_text().splitlines()
    (finished / "history.jsonl").write_text("\n".join([lines[0]] + lines[2:]) + "\n")
    (finished / "generations" / "gen_00001.npz").unlink()
    loop.Run.resume(finished)
    err = capsys.readouterr().err
    assert "generation 1" in err and "cannot be rebuilt" in err and "gen_00001.npz is missing" in err


# ---- one writer -----------------------------------------------------------------------------------------------
@pytest.mark.fault("writers-run")
def test_a_second_writer_is_refused_naming_the_holder(finished):
    with held_by_another_process(finished) as holder:
        before = files(finished)
        with pytest.raises(RunDirectoryError, match=f"pid {holder.pid} on host"):
            loop.Run.resume(finished)
        assert files(finished) == before
    loop.Run.resume(finished).dir.release()  # the dead holder's lock is gone


@pytest.mark.fault("writers-run")
def test_two_writers_in_one_process_are_refused_too(finished):
    first = loop.Run.resume(finished)
    with pytest.raises(RunDirectoryError, match=f"pid {os.getpid()}"):
        loop.Run.resume(finished)
    first.dir.release()


@pytest.mark.fault("writers-run")
def test_concurrent_starts_on_one_directory_make_one_run(tmp_path, config):
    out = tmp_path / "race"
    a = loop.Run.start(config, out)
    with pytest.raises(RunDirectoryError, match="already exists|being written"):
        loop.Run.start(config, out)
    a.dir.release()


# ---- creation, fragments -----------------------------------------------------------------------------------------
@pytest.mark.fault("creation-interrupted")
def test_an_interrupted_creation_of_an_older_eco_is_accepted_by_out(tmp_path, config):
    out = tmp_path / "half"
    for sub in ("generations", "rollouts", "checkpoints"):
        (out / sub).mkdir(parents=True)
    with pytest.raises(RunDirectoryError, match=f"start the run again with --out {out}"):
        loop.Run.resume(out)
    loop.Run.start(config, out).dir.release()
    assert (out / "config.yaml").is_file()


@pytest.mark.fault("fragments")
def test_fragments_of_killed_writes_are_swept_on_resume(finished, capsys):
    fragment = finished / "checkpoints" / ".last.pt.abcd1234.tmp"
    fragment.write_bytes(b"\0" * 2_000_000)
    keep = finished / "checkpoints" / "notes.tmp"  # not an atomic_write fragment: left alone
    keep.write_text("mine")
    loop.Run.resume(finished).dir.release()
    assert not fragment.exists() and keep.exists()
    assert "removed 1 temporary file" in capsys.readouterr().err


# ---- file modes ----------------------------------------------------------------------------------------------
@pytest.mark.fault("umask")
def test_every_file_gets_the_umask_mode(tmp_path, config):
    old = os.umask(0o027)
    try:
        out = tmp_path / "modes"
        loop.Run.start(config, out).run()
    finally:
        os.umask(old)
    modes = {str(p.relative_to(out)): p.stat().st_mode & 0o777 for p in out.rglob("*") if p.is_file() and p.name != ".lock"}
    assert set(modes.values()) == {0o640}, modes
    assert (out.stat().st_mode & 0o777) == 0o750


# ---- a full disk --------------------------------------------------------------------------------------------
# (what fails: a path part and how many such writes/fsyncs succeed first, the file named, generations on disk after it)
FULL_POINTS = [
    ("generations/.gen_00001", 0, "generations/gen_00001.npz", [0]),  # (atomic writes go to .NAME.XXXXXXXX.tmp)
    ("rollouts/.gen_00001", 0, "rollouts/gen_00001.npz", [0]),
    ("history.jsonl", 2, "history.jsonl", [0]),  # generation 0's write and fsync pass, generation 1's write fails
    ("last.pt", 0, "checkpoints/last.pt", [0]),  # the first checkpoint: generation 0's line is there, not counted
    ("last.pt", 1, "checkpoints/last.pt", [0, 1]),
    ("run.json", 1, "run.json", [0, 1, 2]),  # the finish: run.json cannot be written, not even "stopped"
]


@pytest.mark.parametrize("part, skip, named, left", FULL_POINTS, ids=[f"{p[0]}-{p[1]}" for p in FULL_POINTS])
def test_disk_full_stops_the_run_with_one_line_and_resume_works_once_space_is_freed(tmp_path, config, reference, faults,
                                                                                     part, skip, named, left):
    history, _ = reference
    with faults.case("full-run", f"ENOSPC at {part} (after {skip})"):
        out = tmp_path / "full"
        with FileEvents(fail=(part, errno.ENOSPC, skip)):
            run = loop.Run.start(config, out)
            with pytest.raises(DiskFullError) as caught:
                run.run()
        message = str(caught.value)
        assert message.startswith(f"disk full at {out / named}") and "\n" not in message, message
        status = json.loads((out / "run.json").read_text())
        if named == "run.json":  # the disk is too full for the stop to be written: run.json stays as it was
            assert status["status"] == "running"
        else:
            assert status["status"] == "stopped" and status["reason"].startswith("disk full at ")
        intact, damaged = RunDirectory(out).scan_history()
        assert [r["generation"] for _, _, r in intact] == left and damaged == []  # what was written stays, whole
        assert temporaries(out) == []
        assert scientific(loop.Run.resume(out).run()) == history
        assert json.loads((out / "run.json").read_text())["status"] == "finished"


UNSHARE = shutil.which("unshare")


def _can_mount_tmpfs() -> bool:
    if UNSHARE is None:
        return False
    probe = subprocess.run([UNSHARE, "-r", "-m", "sh", "-c", "mount -t tmpfs -o size=64k tmpfs /mnt 2>/dev/null || "
                            "mount -t tmpfs -o size=64k tmpfs /tmp"], capture_output=True)
    return probe.returncode == 0


@pytest.mark.slow
@pytest.mark.fault("full-run-tmpfs")
@pytest.mark.skipif(not _can_mount_tmpfs(), reason="no unprivileged user+mount namespace for a small tmpfs")
def test_a_real_full_filesystem(tmp_path):
    """A 5 MB tmpfs (user namespace, no root): the run stops with "disk full at", resume works after
    the filesystem is grown."""
    mount = tmp_path / "small"
    mount.mkdir()
    script = f"""
set -e
mount -t tmpfs -o size=5m tmpfs {mount}
cd {ROOT}
{sys.executable} - <<'EOF'
import json, subprocess, sys
sys.path.insert(0, "tests")
import test_fault_injection as h
from eco.run import loop
from eco.run.config import load_run_config
loop.load_run_vae, loop.evaluate_generation = h._load_vae_once, h.fake_evaluate
loop.Run._writer_ = lambda self: None
config = load_run_config("configs/smoke.yaml", {{"generations": 3, "seed": 5}})
ref = h.scientific(loop.Run.start(config, "{tmp_path}/ref").run())
out = "{mount}/run"
try:
    loop.Run.start(config, out).run()
    print("NOT FULL")
except h.DiskFullError as err:
    print("ERROR", err)
print("STATUS", json.loads(open(out + "/run.json").read())["status"])
subprocess.run(["mount", "-o", "remount,size=64m", "{mount}"], check=True)
print("EQUAL", h.scientific(loop.Run.resume(out).run()) == ref)
EOF
"""
    result = subprocess.run([UNSHARE, "-r", "-m", "sh", "-c", script], capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    lines = result.stdout.splitlines()
    assert any(x.startswith(f"ERROR disk full at {mount}/run/") for x in lines), result.stdout
    assert "STATUS stopped" in lines and "EQUAL True" in lines


# ---- eco.export -------------------------------------------------------------------------------------------
@pytest.mark.fault("export-failed")
def test_a_failed_export_leaves_the_existing_file_as_it_was(tmp_path, monkeypatch):
    from eco.morph import compile_robot, demo_design
    from eco.viewer import usd

    spec = compile_robot(demo_design("quadruped-radial-8dof", 16), 0.04)
    out = tmp_path / "best.usda"
    usd.design_to_usd(spec, out)
    good = out.read_bytes()
    real = usd._write_stage

    def fails_halfway(*args, **kwargs):
        real(*args, **kwargs)  # the stage is on disk (at the temporary path) ...
        raise OSError(errno.ENOSPC, "No space left on device")  # ... when the disk fills

    monkeypatch.setattr(usd, "_write_stage", fails_halfway)
    with pytest.raises(OSError):
        usd.design_to_usd(spec, out)
    assert out.read_bytes() == good and sorted(p.name for p in tmp_path.iterdir()) == ["best.usda"]
    monkeypatch.setattr(usd, "_write_stage", real)
    usd.design_to_usd(spec, out, name="Other")
    assert b"Other" in out.read_bytes() and sorted(p.name for p in tmp_path.iterdir()) == ["best.usda"]


# ---- version-1 checkpoints ---------------------------------------------------------------------------------
def test_a_trusted_version_1_checkpoint_is_upgraded_and_continues_exactly(tmp_path, config, reference):
    import pickle

    from eco import statefile
    from eco.evo import LatentSearch
    from eco.run.upgrade import main as upgrade_main

    history, _ = reference
    out = tmp_path / "v1"
    run = loop.Run.start(config, out)
    for _ in range(2):
        run.step()
    run.dir.release()
    # what eco wrote before: a torch pickle with the pycma object pickled inside
    state = statefile.read(out / "checkpoints" / "last.pt", loop.CHECKPOINT_FORMAT)
    search = state["search"]
    es = LatentSearch.from_state_dict(search)._es
    state["version"] = 1
    state["search"] = {k: search[k] for k in ("config", "rng_state", "pending", "elite_latents", "elite_fitness", "mean0", "std0")}
    state["search"]["es"] = pickle.dumps(es)
    torch.save(state, out / "checkpoints" / "last.pt")
    with pytest.raises(ConfigError, match="eco upgrade"):
        loop.Run.resume(out)
    assert upgrade_main([str(out)]) == 2  # without --trust nothing is loaded
    assert upgrade_main([str(out), "--trust"]) == 0
    assert (out / "checkpoints" / "last.v1.pt").is_file()
    assert scientific(loop.Run.resume(out).run()) == history


# ---- an edited config.yaml on resume ----------------------------------------------------------------------------
def _edit_config(run: Path, change) -> None:
    import yaml

    data = yaml.safe_load((run / "config.yaml").read_text())
    change(data)
    (run / "config.yaml").write_text(yaml.safe_dump(data, sort_keys=False))


@pytest.mark.parametrize("key, value", [("evo.population_size", 8), ("episode_seconds", 2.0), ("task", "upright"),
                                        ("policy.expert.head_widths", [32]), ("sim.youngs_modulus", 5.0e4)])
def test_a_resume_refuses_an_edit_of_a_key_that_defines_the_experiment(finished, key, value, capsys):
    from eco.run.__main__ import main
    from eco.run.config import load_run_config

    def change(data):
        *path, name = key.split(".")
        node = data
        for part in path:
            node = node[part]
        node[name] = value

    _edit_config(finished, change)
    before = files(finished)
    capsys.readouterr()
    assert main(["--resume", str(finished)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("eco run: error:")
    assert f"{key}:" in err and "when the run started" in err and "eco run --config" in err and "--out NEW_DIR" in err
    if key == "task":
        assert "fitness.task" not in err and "sim.terrain" not in err  # the key the user wrote, not what it derives
    assert files(finished) == before
    # the advice works: a new run from the edited config.yaml with the change on the command line
    command = err.split("eco run --config ", 1)[1].split()
    overrides = dict(item.split("=", 1) for item in command[3:])
    from eco.config import parse_overrides

    resolved = load_run_config(command[0], parse_overrides([f"{k}={v}" for k, v in overrides.items()]))
    section, _, name = key.rpartition(".")
    got = resolved
    for part in key.split("."):
        got = got[part] if isinstance(got, dict) else getattr(got, part)
    assert list(got) == value if isinstance(value, list) else got == value


def test_a_resume_takes_an_edit_of_generations(finished, config, capsys):
    _edit_config(finished, lambda data: data.update(generations=GENERATIONS + 1))
    history = loop.Run.resume(finished).run()
    assert [r["generation"] for r in history] == list(range(GENERATIONS + 1))


def test_a_checkpoint_without_a_copy_of_the_config_is_checked_against_run_json(finished):
    from eco import statefile

    path = finished / "checkpoints" / "last.pt"
    state = statefile.read(path, loop.CHECKPOINT_FORMAT)
    del state["config"]  # written by an eco from before the copy was kept
    statefile.write(path, state, loop.CHECKPOINT_FORMAT)
    _edit_config(finished, lambda data: data.update(task="upright"))
    with pytest.raises(ConfigError, match=r"task: 'flat' when the run started, 'upright' now"):
        loop.Run.resume(finished)


def test_a_deciding_key_on_the_command_line_rederives_what_it_decides(finished):
    from eco.run.config import derived_values, load_run_config

    config = load_run_config(finished / "config.yaml", {"task": "upright", "seed": 9})
    assert config.fitness.task == "upright" and config.sim.terrain == "flat" and config.ppo.seed == derived_values(config)["ppo.seed"]
    with pytest.raises(ConfigError, match="fitness.task"):  # set against its decider on the command line: still refused
        load_run_config(finished / "config.yaml", {"task": "upright", "fitness": {"task": "flat"}})


# ---- a sweep's own files: status.json, attempt records, its lock -------------------------------------------
@pytest.fixture
def finished_sweep(tmp_path):
    """A sweep of one condition and one seed (the smoke config, 3 generations) whose trial finished:
    the trial run here with the fast stand-in, status.json written by a rerun, an attempt record as
    ``run_trial_process`` leaves it. Returns (sweep file, sweep directory, trial directory)."""
    import yaml

    from eco.run.config import load_run_config
    from eco.sweep.spec import load_sweep
    from eco.sweep.sweepdir import SweepDirectory
    from eco.sweep.trials import _write_json

    sweep_file = tmp_path / "one.yaml"
    sweep_file.write_text(yaml.safe_dump({"description": "fault test", "base": str(ROOT / "configs" / "smoke.yaml"),
                                          "seeds": [5], "overrides": {"generations": GENERATIONS},
                                          "conditions": {"c": {"overrides": {}}}}))
    out = tmp_path / "sweep"
    directory = SweepDirectory(out)
    directory.write(load_sweep(sweep_file))
    trial = directory.trial_dir("c", 5)
    loop.Run.start(load_run_config(directory.condition_config("c"), {"seed": 5}), trial).run()
    attempt = directory.attempt_path("c", 5)
    attempt.parent.mkdir(parents=True)
    _write_json(attempt, {"pid": 4242, "host": "elsewhere", "started": 1.0, "returncode": 0, "ended": 2.0})
    assert _sweep(sweep_file, out)[0] == 0
    return sweep_file, out, trial


def _sweep(sweep_file: Path, out: Path) -> tuple[int, str]:
    import contextlib
    import io

    from eco.sweep.__main__ import main as sweep_main

    printed = io.StringIO()
    with contextlib.redirect_stdout(printed), contextlib.redirect_stderr(printed):
        code = sweep_main([str(sweep_file), "--out", str(out)])
    return code, printed.getvalue()


def test_damaged_status_and_attempt_files_of_a_sweep_are_rewritten_or_never_read(finished_sweep, tmp_path, faults):
    from eco.analysis.compact import main as compact_main
    from eco.sweep.trials import read_attempt_file

    sweep_file, out, trial = finished_sweep
    status, attempt = out / "status.json", out / "logs" / "c" / "seed-5.json"
    kept = files(trial)
    for path in (status, attempt):
        good = path.read_bytes()
        cases = damages(good, bit_flips(good, 10, seed=6), cuts(good, seed=6, count=1)) + [("a JSON list", b"[1, 2]\n")]
        for i, (label, damaged) in enumerate(cases):
            with faults.case("flip-sweep-files", f"{path.name} {label}"):
                path.write_bytes(damaged)
                code, printed = _sweep(sweep_file, out)
                assert code == 0 and "1 skip" in printed and "Traceback" not in printed, printed[-2000:]
                rows = json.loads(status.read_text())["trials"]  # written whole again
                assert [(r["condition"], r["seed"], r["state"]) for r in rows] == [("c", 5, "finished")]
                assert files(trial) == kept
                if path == attempt:
                    assert attempt.read_bytes() == damaged  # a skipped trial's record is not read (a rerun replaces it)
                    record = read_attempt_file(attempt)  # what a running sweep reads of it: the record as written, or none
                    assert record is None or record == json.loads(damaged), record
                if i % 6 == 0:
                    status.write_bytes(damaged if path == status else status.read_bytes())
                    copy = tmp_path / f"copy-{path.name}-{i}"
                    assert compact_main([str(out), "--out", str(copy)]) == 0
                    assert (copy / "c" / "seed-5" / "history.jsonl.gz").is_file()
        path.write_bytes(good)


def test_a_second_sweep_into_a_held_sweep_directory_is_refused_in_one_line(finished_sweep, faults, capsys):
    from eco.sweep.sweepdir import SweepDirectory

    sweep_file, out, trial = finished_sweep
    before = files(out)
    holder = SweepDirectory(out)
    holder.lock()  # another eco sweep writing into it (an flock on its own open file: refused here as anywhere)
    try:
        with faults.case("writers-sweep", "a second eco sweep into the same --out"):
            code, printed = _sweep(sweep_file, out)
            lines = printed.strip().splitlines()
            assert code == 2 and len(lines) == 1 and f"(pid {os.getpid()}) is running into {out}" in lines[0], printed
            assert files(out) == before
    finally:
        holder._lock.close()
    assert _sweep(sweep_file, out)[0] == 0  # the holder has ended: accepted
