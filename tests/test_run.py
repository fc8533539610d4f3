"""The co-optimisation loop end to end on CPU: smoke run, kill-and-resume equality, bad inputs."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from eco.rundata import parse_history_line

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "configs" / "smoke.yaml"


def eco_run(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "eco.run", *args], capture_output=True, text=True, cwd=ROOT, timeout=timeout)


def run_cli(capsys, *args) -> tuple[int, str, str]:
    """``python -m eco.run ARGS`` through the command's own ``main`` in this process (what it
    checks is the same; a second interpreter would only spend its start importing torch, Warp and
    Newton again): exit code, stdout, stderr."""
    from eco.run.__main__ import main

    capsys.readouterr()
    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def scientific(history):
    """History records without their wall times (the only part that may differ between runs)."""
    return [{k: v for k, v in record.items() if k != "seconds"} for record in history]


def read_history(run_dir):
    """The records of ``run_dir``'s history.jsonl, each checked against its line's digest (which covers the
    wall times too) and without it (``eco.rundata.parse_history_line``)."""
    lines = (Path(run_dir) / "history.jsonl").read_text().splitlines()
    return [parse_history_line(line) for line in lines]


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "smoke"
    result = eco_run("--config", str(SMOKE), "--out", str(out), "--seed", "3")
    assert result.returncode == 0, result.stderr[-3000:]
    return out, result


@pytest.mark.slow
def test_smoke_run_writes_a_complete_run_directory(smoke_run):
    out, result = smoke_run
    history = read_history(out)
    assert [r["generation"] for r in history] == [0, 1]
    for record in history:
        assert len(record["fitness"]) == len(record["valid"]) == len(record["reason"]) == len(record["routing"])
        assert all(abs(sum(w) - 1.0) < 1e-5 for w in record["routing"])
        for key in ("best_fitness", "mean_fitness", "sigma", "ppo", "seconds", "expert_usage", "valid_fraction"):
            assert key in record
        assert {"decode_compile", "total"} <= set(record["seconds"])
    # generation 1 evaluates the new samples plus the elite of generation 0
    assert sum(history[1]["is_elite"]) == min(1, sum(history[0]["valid"]))
    arrays = np.load(out / "generations" / "gen_00001.npz")
    n = len(history[1]["fitness"])
    assert arrays["latents"].shape[0] == n and arrays["labels"].shape == (n, 16, 16, 16)
    assert arrays["routing"].shape == (n, 4)
    assert (out / "checkpoints" / "last.pt").is_file() and (out / "config.yaml").is_file()
    assert json.loads((out / "run.json").read_text())["status"] == "finished"
    assert "run directory" in result.stdout and "eco view" in result.stdout
    # the resolved controller config (preset small-4 with the smoke config's head override) is in
    # config.yaml: it says exactly what ran
    import yaml

    policy = yaml.safe_load((out / "config.yaml").read_text())["policy"]
    assert policy["expert_count"] == 4 and policy["expert"]["head_widths"] == [16]
    assert policy["expert"]["encoder"]["voxel_pooling"] == "sparse" and "latent_dim" not in policy


@pytest.mark.slow
def test_best_rollout_is_recorded(smoke_run):
    out, _ = smoke_run
    history = read_history(out)
    for record in history:
        path = out / "rollouts" / f"gen_{record['generation']:05d}.npz"
        if record["best_fitness"] is None:
            continue
        rollout = np.load(path)
        frames, voxels = rollout["offset"].shape[:2]
        assert frames == 11 and rollout["com"].shape == (frames, 3)  # 1 s at 10 Hz, plus the start
        assert rollout["labels"].shape == (voxels,) and int(rollout["index"]) == record["best_index"]


@pytest.mark.slow
@pytest.mark.fault("kill-run-process")
def test_killed_run_resumes_to_the_same_history(tmp_path, smoke_run, capsys):
    reference, _ = smoke_run
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "eco.run", "--config", str(SMOKE), "--out", str(out), "--seed", "3", "generations=2"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 300
    history = out / "history.jsonl"
    # kill it as soon as generation 0 is on disk: somewhere inside generation 1
    while time.time() < deadline and proc.poll() is None:
        if history.is_file() and history.read_text().count("\n") >= 1:
            break
        time.sleep(0.05)
    assert proc.poll() is None, f"the run ended (exit {proc.returncode}) before the kill: nothing would be resumed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    # the kill landed: the process died of it (not of its own end), inside generation 1, unfinished
    assert proc.returncode == -signal.SIGKILL, proc.returncode
    assert history.read_text().count("\n") == 1, "the kill must land inside generation 1 (after generation 0 is on disk)"
    assert json.loads((out / "run.json").read_text())["status"] != "finished"
    code, _, err = run_cli(capsys, "--resume", out)  # the killed process is gone; its resume may run here
    assert code == 0, err[-3000:]
    assert scientific(read_history(out)) == scientific(read_history(reference))


@pytest.mark.parametrize(
    "args, message",
    [
        (["evo.populaton_size=4"], "unknown config key evo.populaton_size"),
        (["generations=two"], "generations: expected an integer"),
        (["--device", "cuda"], "no CUDA GPU"),
        (["grid=48"], "no shipped VAE checkpoint for grid 48"),  # 16, 32 and 64 ship
    ],
)
def test_bad_input_is_refused_before_any_work(tmp_path, args, message, capsys):
    out = tmp_path / "never"
    code, _, err = run_cli(capsys, "--config", SMOKE, "--out", out, *args)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert message in err
    assert not out.exists(), "nothing may be written for a refused run"


def test_vae_with_another_grid_is_refused(tmp_path, capsys):
    from eco.genome import shipped_checkpoint

    code, _, err = run_cli(capsys, "--config", SMOKE, "--out", tmp_path / "x", "grid=32", f"vae_checkpoint={shipped_checkpoint()}")
    assert code == 2
    assert "grid 16" in err and "grid 32" in err


@pytest.mark.slow
def test_existing_run_directory_needs_resume(smoke_run, capsys):
    out, _ = smoke_run
    code, _, err = run_cli(capsys, "--config", SMOKE, "--out", out)
    assert code == 2 and "--resume" in err


def test_resume_with_another_vae_file_is_refused_and_changes_nothing(tmp_path, capsys):
    import shutil

    from eco.genome import shipped_checkpoint
    from eco.genome.checkpoint import read_checkpoint, save_checkpoint

    vae = tmp_path / "vae.pt"
    shutil.copy(shipped_checkpoint(), vae)
    out = tmp_path / "run"
    code, _, err = run_cli(capsys, "--config", SMOKE, "--out", out, "generations=1", f"vae_checkpoint={vae}")
    assert code == 0, err[-3000:]
    # the same weights under another file (a re-export): its SHA-256 differs, and resume must say so
    payload = read_checkpoint(vae)
    payload["metrics"] = {}
    save_checkpoint(vae, payload)
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    code, _, err = run_cli(capsys, "--resume", out)
    assert code == 2
    assert "was started with a VAE checkpoint of SHA-256" in err and str(vae) in err
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    # the same weights converted from a version-1 file (eco upgrade FILE --trust) carry
    # the old file's digest as upgraded_from: the run that recorded it resumes
    from eco import statefile
    from eco.run.loop import CHECKPOINT_FORMAT

    recorded = statefile.read(out / "checkpoints" / "last.pt", CHECKPOINT_FORMAT)["vae_sha256"]
    payload["upgraded_from"] = {"format": "eco.genome.vae/1", "sha256": recorded}
    save_checkpoint(vae, payload)
    code, _, err = run_cli(capsys, "--resume", out)
    assert code == 0, err[-3000:]
