"""The VAE trainer's run folder is an eco.rundir run folder: its format, one writer, resume after an
interruption or a completed run, a damaged history line moved aside, a full disk, an older folder."""

from __future__ import annotations

import json
import shutil

import pytest
import torch

from eco.files import DiskFullError, strip_digest
from eco.genome import load_vae
from eco.genome.checkpoint import read_checkpoint
from eco.genome.config import GenomeConfig, TrainConfig, VAEConfig
from eco.genome.train import Trainer, VAERunDirectory, main
from eco.rundata import TrainingStepRecord
from eco.rundir import REMOVED_FILE, RunDirectoryError

torch.set_num_threads(1)

KEYS = ("step", "generation", "lr", "beta", "loss", "ce", "wce", "kl")
"""What a record says of its step that does not depend on the wall clock."""


def _config(steps: int, **train) -> GenomeConfig:
    # warm-up longer than every run here: the learning rate then does not depend on train.steps, so a
    # run extended after it finished takes the steps of one that was always that long. A checkpoint
    # every 2 steps in every run: a checkpoint measures the latent stats, from which an evaluation
    # draws its random designs, so runs compared have their checkpoints at the same steps
    return GenomeConfig(
        model=VAEConfig(grid=8, latent_size=8, width=4, levels=1, groups=2),
        train=TrainConfig(**{**dict(steps=steps, batch_size=4, lr=3e-3, warmup_steps=20, beta_warmup_steps=0, beta=0.1,
                                    eval_every=3, checkpoint_every=2, eval_count=8, stats_count=8), **train}),
    )


def _quiet(*_):
    pass


def _steps(path) -> list[dict]:
    """The clock-free part of every record of the run folder's history, evaluations included."""
    records = VAERunDirectory(path).read_records(TrainingStepRecord)
    return [{k: r.get(k) for k in KEYS} | {"evaluation": r.evaluation} for r in records]


def _same_weights(a, b) -> None:
    x, y = load_vae(a / "checkpoint.pt"), load_vae(b / "checkpoint.pt")
    assert x.step == y.step
    for (name, u), (_, v) in zip(x.state_dict().items(), y.state_dict().items()):
        assert torch.equal(u, v), name


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    """An uninterrupted 7-step run, a record at every step (evaluations at 3, 6 and 7, checkpoints at 2, 4, 6, 7)."""
    out = tmp_path_factory.mktemp("straight") / "run"
    Trainer(_config(7), out, log=_quiet, command="eco genome train test").run(log_every=1)
    return out


def test_a_training_writes_a_run_folder_of_the_shared_format(straight):
    names = {p.relative_to(straight).as_posix() for p in straight.rglob("*") if p.is_file()}
    assert {"config.yaml", "run.json", "history.jsonl", "checkpoint.pt", ".lock"} <= names
    assert any(n.startswith("tensorboard/events.") for n in names)
    assert not {"metrics.jsonl", REMOVED_FILE} & names and not (straight / "tb").exists()
    status = json.loads((straight / "run.json").read_text())
    assert strip_digest(status) is True  # run.json carries its digest
    assert status["status"] == "finished" and status["kind"] == "vae" and status["steps_done"] == 7
    assert status["command"] == "eco genome train test" and status["stopped"] is None
    assert set(status["provenance"]) >= {"commit", "source_sha256", "torch"}
    lines = (straight / "history.jsonl").read_text().splitlines()
    assert all(json.loads(line)["digest"] for line in lines)
    records = VAERunDirectory(straight).read_records(TrainingStepRecord)
    assert [r.step for r in records] == list(range(1, 8)) and [r.generation for r in records] == list(range(7))
    assert [r.step for r in records if r.evaluation is not None] == [3, 6, 7]
    assert records[-1].evaluation["heldout_loss"] == read_checkpoint(straight / "checkpoint.pt")["metrics"]["heldout_loss"]
    assert all(r.loss == pytest.approx(r.ce + r.wce + r.beta * r.kl) for r in records)  # weighted_ce 1


def test_a_non_empty_out_is_refused_without_resume_and_nothing_changes(straight, tmp_path, capsys):
    copy = tmp_path / "run"
    shutil.copytree(straight, copy)
    before = {p: p.read_bytes() for p in copy.rglob("*") if p.is_file()}
    with pytest.raises(RunDirectoryError, match="already exists; pass --resume"):
        Trainer(_config(7), copy, log=_quiet)
    tiny = ["model.grid=8", "model.levels=1", "model.width=4", "model.latent_size=8", "model.groups=2", "train.steps=1"]
    assert main(["--out", str(copy), "--threads", "1", *tiny]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("eco genome train: error: run directory") and "--resume" in err
    assert before == {p: p.read_bytes() for p in copy.rglob("*") if p.is_file()}


def test_an_interrupted_run_resumes_to_the_same_steps_bit_for_bit(straight, tmp_path, monkeypatch):
    """Ctrl-C after step 5, the last checkpoint at step 4: run.json says stopped; the resume drops the
    record of step 5 (written after the checkpoint), takes steps 5-7 again, and the history and the
    weights are those of the run never interrupted."""
    out = tmp_path / "run"
    trainer = Trainer(_config(7), out, log=_quiet)
    record = Trainer.record

    def interrupt_after_5(self, row):
        record(self, row)
        if row.step == 5:
            raise KeyboardInterrupt

    monkeypatch.setattr(Trainer, "record", interrupt_after_5)
    with pytest.raises(KeyboardInterrupt):
        trainer.run(log_every=1)
    monkeypatch.undo()
    status = json.loads((out / "run.json").read_text())
    assert status["status"] == "stopped" and status["reason"] == "interrupted" and "--resume" in status["resume"]
    assert [r["step"] for r in _steps(out)] == [1, 2, 3, 4, 5]
    resumed = Trainer(_config(7), out, resume=True, log=_quiet)
    assert resumed.step == 4 and resumed.notes == []  # nothing damaged: the uncounted line is just dropped
    assert [r["step"] for r in _steps(out)] == [1, 2, 3, 4]
    resumed.run(log_every=1)
    assert _steps(out) == _steps(straight)
    _same_weights(out, straight)
    status = json.loads((out / "run.json").read_text())
    assert status["status"] == "finished" and "reason" not in status and len(status["provenance_resumed"]) == 1


def test_a_finished_run_extended_takes_the_steps_of_the_longer_run(straight, tmp_path):
    out = tmp_path / "run"
    Trainer(_config(4), out, log=_quiet).run(log_every=1)  # its last step is evaluated: at_end
    Trainer(_config(7), out, resume=True, log=_quiet).run(log_every=1)
    ours, reference = _steps(out), _steps(straight)
    assert [r["step"] for r in ours] == list(range(1, 8))
    assert ours[3]["evaluation"] is not None and reference[3]["evaluation"] is None  # step 4 ended the first run
    ours[3]["evaluation"] = None
    assert ours == reference
    _same_weights(out, straight)


def test_a_second_writer_is_refused_naming_the_holder_and_changes_nothing(straight, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(straight, out)
    (out / ".lock").unlink()
    holder = Trainer(_config(9), out, resume=True, log=_quiet)
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    with pytest.raises(RunDirectoryError, match=r"being written by pid \d+ on host .*one writer"):
        Trainer(_config(9), out, resume=True, log=_quiet)
    assert before == {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    holder.run(log_every=1)  # the holder is undisturbed, and gives the folder back when done
    Trainer(_config(9), out, resume=True, log=_quiet).close()


def test_a_damaged_history_line_is_moved_aside_and_the_run_goes_on(straight, tmp_path, capsys):
    out = tmp_path / "run"
    shutil.copytree(straight, out)
    lines = (out / "history.jsonl").read_text().splitlines()
    damaged = lines[2].replace('"kl":', '"kl":1', 1)  # still JSON, no longer its digest
    cut = lines[5][:40]  # a line cut off
    (out / "history.jsonl").write_text("\n".join(lines[:2] + [damaged] + lines[3:5] + [cut] + lines[6:]) + "\n")
    resumed = Trainer(_config(9), out, resume=True, log=_quiet)
    assert len(resumed.notes) == 1 and f"moved 2 damaged line(s) (line 3, 6) to {REMOVED_FILE}" in resumed.notes[0]
    assert "eco: " + resumed.notes[0] in capsys.readouterr().err
    assert (out / REMOVED_FILE).read_text() == damaged + "\n" + cut + "\n"  # verbatim
    resumed.run(log_every=1)
    assert [r["step"] for r in _steps(out)] == [1, 2, 4, 5, 7, 8, 9]
    assert _steps(out)[:5] == [r for r in _steps(straight) if r["step"] not in (3, 6)]


def test_a_full_disk_stops_the_run_and_a_resume_continues_once_space_is_freed(straight, tmp_path, monkeypatch):
    import eco.rundir

    out = tmp_path / "run"
    trainer = Trainer(_config(7), out, log=_quiet)
    append = eco.rundir.append_line

    def full_at_step_6(path, line):
        if json.loads(line)["step"] == 6:
            raise OSError(28, "No space left on device", str(path))
        append(path, line)

    monkeypatch.setattr(eco.rundir, "append_line", full_at_step_6)
    with pytest.raises(DiskFullError, match="disk full at .*history.jsonl"):
        trainer.run(log_every=1)
    monkeypatch.undo()
    status = json.loads((out / "run.json").read_text())
    assert status["status"] == "stopped" and status["reason"].startswith("disk full at")
    Trainer(_config(7), out, resume=True, log=_quiet).run(log_every=1)
    assert _steps(out) == _steps(straight)
    _same_weights(out, straight)


def test_a_run_folder_of_an_older_eco_resumes_and_keeps_its_log(straight, tmp_path):
    """A folder as an older eco wrote it (config.yaml, metrics.jsonl, tb/, checkpoint.pt; no run.json
    or history.jsonl) resumes: its log stays as it was, the new files go on from its step."""
    out = tmp_path / "run"
    Trainer(_config(4), out, log=_quiet).run(log_every=1)
    for name in ("run.json", "history.jsonl", ".lock"):
        (out / name).unlink()
    (out / "tensorboard").rename(out / "tb")
    old_log = '{"step": 4, "loss": 1.0}\n'
    (out / "metrics.jsonl").write_text(old_log)
    lines = []
    Trainer(_config(7), out, resume=True, log=lines.append).run(log_every=1)
    assert any("a run folder of an older eco" in line and "metrics.jsonl" in line for line in lines)
    assert (out / "metrics.jsonl").read_text() == old_log and (out / "tb").is_dir()
    assert _steps(out) == _steps(straight)[4:]
    _same_weights(out, straight)
    status = json.loads((out / "run.json").read_text())
    assert status["kind"] == "vae" and "adopted" in status and status["status"] == "finished"


def test_the_tensorboard_writer_purges_the_steps_after_the_resumed_checkpoint(tmp_path, monkeypatch):
    import eco.genome.train as train_module

    purges = []
    real = train_module.tensorboard_writer
    monkeypatch.setattr(train_module, "tensorboard_writer",
                        lambda path, purge_step: purges.append(purge_step) or real(path, purge_step))
    out = tmp_path / "run"
    Trainer(_config(2), out, log=_quiet).run(log_every=1)
    Trainer(_config(3), out, resume=True, log=_quiet).run(log_every=1)
    assert purges == [1, 3]


@pytest.mark.parametrize("status, who", [({"status": "finished"}, "eco run"), ({"kind": "pretrain"}, "eco pretrain")])
def test_a_resume_into_a_run_folder_of_another_kind_is_refused_and_changes_nothing(tmp_path, status, who):
    """``eco genome train --resume`` on an evolution or pretraining run would start a VAE there and
    drop that run's history as uncounted lines: refused, naming what wrote it."""
    out = tmp_path / "run"
    out.mkdir()
    (out / "config.yaml").write_text("seed: 0\n")
    (out / "run.json").write_text(json.dumps(status))
    (out / "history.jsonl").write_text('{"generation": 0, "best_fitness": 1.0}\n')
    before = {p: p.read_bytes() for p in out.rglob("*")}
    with pytest.raises(RunDirectoryError, match=f"not a VAE training's run folder .*written by {who}"):
        Trainer(_config(2), out, resume=True, log=_quiet)
    assert before == {p: p.read_bytes() for p in out.rglob("*")}


def test_a_damaged_run_json_is_refused_on_resume_and_changes_nothing(straight, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(straight, out)
    (out / "run.json").write_text((out / "run.json").read_text().replace('"vae"', '"vea"'))  # no longer its digest
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    with pytest.raises(RunDirectoryError, match="run.json does not match its digest"):
        Trainer(_config(9), out, resume=True, log=_quiet)
    assert before == {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
