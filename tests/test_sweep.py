"""python -m eco.sweep on CPU: a tiny sweep through the local pool and a local Ray cluster, a trial
killed mid-run and resumed to the uninterrupted history, reruns that skip finished trials, and
sweep files refused with one-line errors before anything is written."""

import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
import yaml

from eco.files import DIGEST_KEY
from eco.run.rundir import RunDirectory
from eco.sweep.__main__ import main as sweep_main
from eco.sweep.spec import SweepError, load_sweep

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "configs" / "smoke.yaml"
TIMING_FIELDS = ("seconds",)
"""History fields that hold wall times (the only ones that may differ between equal runs)."""

# Two conditions x two seeds of the CI smoke run with half-second episodes (about 10 s a trial,
# most of it importing torch, Warp and Newton).
TINY = {
    "description": "test sweep",
    "base": str(SMOKE),
    "seeds": 2,
    "overrides": {"episode_seconds": 0.5},
    "conditions": {
        "moe": {"overrides": {"policy_preset": "small-4"}},
        "baseline": {"overrides": {"policy_preset": "small-1", "ppo.diversity_weight": 0.0}},
    },
}


def write_sweep(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def eco_sweep(*args, timeout=600, env=None):
    return subprocess.run([sys.executable, "-m", "eco.sweep", *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT, timeout=timeout, env=env)


def sweep_here(*args) -> SimpleNamespace:
    """``python -m eco.sweep ARGS`` through its own ``main`` in this process, as ``eco_sweep`` returns
    it (``returncode``, ``stdout``, ``stderr``). The trials are processes of their own either way;
    a second interpreter for the sweep itself would only import torch, Warp and Newton again to
    resolve the trials' configs."""
    out, err = io.StringIO(), io.StringIO()
    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = sweep_main([str(a) for a in args])
    finally:
        os.chdir(cwd)
    return SimpleNamespace(returncode=code, stdout=out.getvalue(), stderr=err.getvalue())


def scientific(run_dir: Path) -> list[dict]:
    """A trial's history without its wall times (and the lines' digests, which cover them)."""
    lines = (run_dir / "history.jsonl").read_text().splitlines()
    return [{k: v for k, v in json.loads(line).items() if k not in TIMING_FIELDS + (DIGEST_KEY,)} for line in lines]


def snapshot(folder: Path) -> dict[Path, tuple[bytes, int]]:
    return {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in folder.rglob("*")
            if p.is_file() and p.name != "status.json" and p.name != ".lock"}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return write_sweep(tmp_path_factory.mktemp("sweeps") / "tiny.yaml", TINY)


@pytest.fixture(scope="module")
def local_sweep(tiny, tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "sweep"
    result = sweep_here(tiny, "--out", out, "--workers", "2")
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return out, result


@pytest.mark.slow
def test_local_pool_writes_one_run_directory_per_trial(local_sweep):
    out, result = local_sweep
    status = json.loads((out / "status.json").read_text())["trials"]
    assert [(t["condition"], t["seed"]) for t in status] == [("moe", 0), ("baseline", 0), ("moe", 1), ("baseline", 1)]
    for trial in status:
        run = out / trial["condition"] / f"seed-{trial['seed']}"
        assert trial["state"] == "finished" and trial["generation"] == 2 and trial["dir"] == str(run)
        assert json.loads((run / "run.json").read_text())["status"] == "finished"
        assert json.loads((run / "run.json").read_text())["expert_count"] == (4 if trial["condition"] == "moe" else 1)
        config = yaml.safe_load((run / "config.yaml").read_text())
        assert config["seed"] == trial["seed"] and config["episode_seconds"] == 0.5
        assert [r["generation"] for r in scientific(run)] == [0, 1]
        assert (run / "checkpoints" / "last.pt").is_file()
        log = out / "logs" / trial["condition"] / f"seed-{trial['seed']}.log"
        assert trial["log"] == str(log) and "eco view" in log.read_text() and "exit status 0" in log.read_text()
    # seeds give different trials, the same seed of another condition too
    assert scientific(out / "moe" / "seed-0") != scientific(out / "moe" / "seed-1")
    assert "4 trials: 4 finished" in result.stdout
    # the resolved sweep in DIR is a sweep file that names the same sweep
    from eco.sweep.sweepdir import SweepDirectory

    resolved = load_sweep(out / "sweep.yaml")
    assert [c.name for c in resolved.conditions] == ["moe", "baseline"] and resolved.seeds == (0, 1)
    SweepDirectory(out).check(resolved)


@pytest.mark.slow
def test_rerun_skips_finished_trials(local_sweep, tiny):
    out, _ = local_sweep
    before = snapshot(out)
    result = sweep_here(tiny, "--out", out)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "4 finished (4 skipped as finished before)" in result.stdout
    after = snapshot(out)
    changed = [p for p in before if p.parent != out and before[p] != after.get(p)]
    assert not changed, f"a rerun touched {changed}"


@pytest.mark.slow
def test_trials_finished_in_a_compact_copy_are_skipped_elsewhere(local_sweep, tiny, tmp_path):
    """A sweep continued in another session, where only the committed compact copy of its finished
    trials survives, runs only the others; a trial whose copy has another config is not skipped."""
    from eco.analysis.compact import compact_sweep

    out, _ = local_sweep
    copy = tmp_path / "copy"
    compact_sweep(out, copy)
    (copy / "moe" / "seed-1" / "history.jsonl.gz").unlink()  # this one's results did not survive
    config = copy / "baseline" / "seed-1" / "config.yaml"
    config.write_text(config.read_text().replace("episode_seconds: 0.5", "episode_seconds: 0.6"))
    fresh = tmp_path / "fresh"
    result = sweep_here(tiny, "--out", fresh, "--skip-finished-in", copy, "--dry-run")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "2 start, 2 skip" in result.stdout, result.stdout
    rows = {line.split()[0]: line for line in result.stdout.splitlines() if line.split() and "/seed-" in line.split()[0]}
    assert "finished in" in rows["moe/seed-0"] and "finished in" in rows["baseline/seed-0"]
    assert "finished in" not in rows["moe/seed-1"] and "finished in" not in rows["baseline/seed-1"]
    assert not fresh.exists()
    missing = sweep_here(tiny, "--out", fresh, "--skip-finished-in", tmp_path / "nowhere")
    assert missing.returncode == 2 and "nowhere: not a directory" in missing.stderr and not fresh.exists()


@pytest.mark.slow
def test_rerun_into_the_directory_of_another_sweep_is_refused(local_sweep, tmp_path, capsys):
    out, _ = local_sweep
    other = write_sweep(tmp_path / "other.yaml", {**TINY, "overrides": {"episode_seconds": 0.5, "generations": 3}})
    assert sweep_main([str(other), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "holds another sweep" in err and "generations" in err
    assert f"--out {out}" in err and "sweep.yaml" in err  # how to fix it
    fewer = write_sweep(tmp_path / "fewer.yaml", {**TINY, "seeds": 1})
    assert sweep_main([str(fewer), "--out", str(out)]) == 2
    assert "seeds" in capsys.readouterr().err


@pytest.mark.slow
def test_ray_cluster_runs_the_same_trials(local_sweep, tiny, tmp_path):
    import ray  # noqa: F401  (a test dependency: the dev extra installs it)
    reference, _ = local_sweep
    # both conditions at seed 1 (not the default seed): two trials on two Ray workers at once, each
    # equal to the local pool's; the other two trials would only repeat the same check
    sweep = write_sweep(tmp_path / "ray.yaml", {**TINY, "seeds": [1]})
    out = tmp_path / "ray"
    result = eco_sweep(sweep, "--out", out, "--ray", "--workers", "2", env={**os.environ, "RAY_USAGE_STATS_ENABLED": "0"})
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "a local Ray cluster" in result.stdout and "2 trials: 2 finished" in result.stdout
    for condition in ("moe", "baseline"):
        assert scientific(out / condition / "seed-1") == scientific(reference / condition / "seed-1")


@pytest.mark.slow
@pytest.mark.fault("kill-sweep-trial")
def test_killed_trial_is_resumed_to_the_uninterrupted_history(local_sweep, tmp_path):
    reference, _ = local_sweep
    sweep = write_sweep(tmp_path / "one.yaml", {**TINY, "seeds": [1], "conditions": {"moe": TINY["conditions"]["moe"]}})
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "eco.sweep", str(sweep), "--out", str(out)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    checkpoint = out / "moe" / "seed-1" / "checkpoints" / "last.pt"
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None and not checkpoint.is_file():
        time.sleep(0.02)
    assert proc.poll() is None, f"the sweep ended (exit {proc.returncode}) before the kill: nothing would be resumed"
    assert checkpoint.is_file(), "generation 0 did not finish within 300 s"
    # generation 0 is complete: kill the trial's eco.run inside generation 1
    pid = json.loads((out / "logs" / "moe" / "seed-1.json").read_text())["pid"]
    os.kill(pid, signal.SIGKILL)  # raises ProcessLookupError if the trial had already ended
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 1, stdout[-3000:] + stderr[-3000:]
    log = out / "logs" / "moe" / "seed-1.log"
    assert "failed" in stdout and "SIGKILL" in stdout and str(log) in stdout
    assert len(scientific(out / "moe" / "seed-1")) == 1, "the kill must land inside generation 1"
    assert json.loads((out / "status.json").read_text())["trials"][0]["state"] == "failed"

    result = sweep_here(sweep, "--out", out)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "resumed" in result.stdout and "1 finished (1 resumed)" in result.stdout
    assert "--resume" in log.read_text().split("# eco.sweep ")[-1]
    assert scientific(out / "moe" / "seed-1") == scientific(reference / "moe" / "seed-1")


# ---- planning (no trial runs) ---------------------------------------------------------------------------
@pytest.mark.slow
def test_trial_directories_are_planned_from_what_they_hold(local_sweep, tmp_path):
    """Finished: skip; a checkpoint: resume; no config.yaml or no checkpoint: restart afresh; another config: refused."""
    import shutil

    from eco.sweep.sweepdir import normal
    from eco.sweep.trials import Trial, clear_for_restart, plan

    reference, _ = local_sweep
    condition = load_sweep(reference / "sweep.yaml").condition("moe")
    expected = normal(condition.resolve(0))

    def trial(path):
        return Trial("moe", 0, path, tmp_path / "log", tmp_path / "attempt", generations=2)

    run = tmp_path / "run"
    shutil.copytree(reference / "moe" / "seed-0", run)
    t = trial(run)
    plan(t, expected)
    assert (t.action, t.state, t.generation) == ("skip", "finished", 2)
    assert t.best_fitness == max(r["best_fitness"] for r in scientific(run) if r["best_fitness"] is not None)
    RunDirectory(run).write_status(status="running")  # as its writer marks it (run.json carries a digest)
    plan(t, expected)
    assert t.action == "resume"
    plan(t, normal(condition.resolve(1)))
    assert t.action == "none" and t.state == "failed" and "differs at seed" in t.note
    (run / "checkpoints" / "last.pt").unlink()
    plan(t, expected)
    assert t.action == "restart" and t.generation == 0
    (run / "config.yaml").unlink()
    plan(t, expected)
    assert t.action == "restart" and "no config.yaml" in t.note
    clear_for_restart(t)
    assert not run.exists()
    plan(t, expected)
    assert t.action == "start"


def test_local_pool_gives_each_trial_one_gpu(tmp_path):
    from eco.sweep.executors import LocalExecutor

    pool = LocalExecutor(3, gpus=["0", "1"])
    code = "import os, time; time.sleep(0.3); print('gpu', os.environ['CUDA_VISIBLE_DEVICES'])"
    futures = [pool.submit(["-c", code], str(tmp_path), str(tmp_path / f"{i}.log"), str(tmp_path / f"{i}.json")) for i in range(3)]
    assert [f.result(timeout=60) for f in futures] == [0, 0, 0]
    pool.shutdown()
    gpus = sorted(line.split()[1] for i in range(3) for line in (tmp_path / f"{i}.log").read_text().splitlines() if line.startswith("gpu"))
    assert gpus in (["0", "0", "1"], ["0", "1", "1"])  # three workers round robin over two GPUs
    assert all(json.loads((tmp_path / f"{i}.json").read_text())["returncode"] == 0 for i in range(3))


def test_default_workers():
    from eco.sweep.executors import default_workers
    from eco.sweep.spec import Resources

    cores = len(os.sched_getaffinity(0))
    assert default_workers(Resources(num_cpus=1.0), None) == cores
    assert default_workers(Resources(num_cpus=float(cores * 2)), None) == 1
    assert default_workers(Resources(num_cpus=1.0), ["0", "1", "2"]) == 3


def test_ray_missing_says_how_to_install_it(monkeypatch):
    from eco.sweep.executors import import_ray

    monkeypatch.setitem(sys.modules, "ray", None)  # makes `import ray` raise ImportError
    with pytest.raises(SweepError, match=r"pip install 'eco\[ray\]'"):
        import_ray()


# ---- sweep-file validation -------------------------------------------------------------------------------
def _with(**changes):
    data = json.loads(json.dumps(TINY))
    for key, value in changes.items():
        node = data
        *parents, last = key.split("/")
        for part in parents:
            node = node[part]
        if value is _DROP:
            del node[last]
        else:
            node[last] = value
    return data


_DROP = object()


@pytest.mark.parametrize(
    "data, message",
    [
        (_with(seed=3), "unknown sweep key seed"),
        (_with(baseline="base"), "baseline: 'base' is not one of the conditions (moe, baseline)"),
        (_with(**{"conditions/moe/overide": {}}), "unknown sweep key conditions.moe.overide"),
        (_with(resources={"gpus": 1}), "unknown sweep key resources.gpus"),
        (_with(seeds="two"), "seeds: 'two' matches none of"),
        (_with(seeds=[0, 0]), "seeds = [0, 0] lists a seed twice"),
        (_with(seeds=0), "seeds = 0 must be at least 1"),
        (_with(seeds=_DROP), "missing key seeds"),
        (_with(conditions=_DROP), "missing key conditions"),
        (_with(conditions={}), "conditions is empty"),
        (_with(conditions=["moe"]), "conditions: expected dict"),
        (_with(**{"conditions/moe": "small-4"}), "conditions.moe: expected a mapping"),
        (_with(resources={"num_gpus": "one"}), "resources.num_gpus"),
        (_with(base="no-such.yaml"), "base: base config no-such.yaml does not exist"),
        (_with(base=_DROP), "conditions.moe: no base config"),
        (_with(**{"conditions/baseline/base": "missing.yaml"}), "conditions.baseline.base: base config missing.yaml"),
        (_with(conditions={"../up": {}}), "'../up' is not a usable condition name"),
        (_with(conditions={"a b": {}}), "'a b' is not a usable condition name"),
        (_with(conditions={".hidden": {}}), "'.hidden' is not a usable condition name"),
        (_with(conditions={"logs": {}}), "'logs' is reserved"),
        (_with(conditions={"moe": {}, "MoE": {}}), "differ only in case"),
        (_with(**{"conditions/moe/overrides": {"seed": 4}}), "conditions.moe: seed may not be overridden"),
        (_with(**{"conditions/moe/overrides": {"ppo.batch_size": 8, "ppo": {"batch_size": 4}}}), "ppo.batch_size is given twice"),
        # the last condition's typo is caught before any trial of the first runs
        (_with(**{"conditions/baseline/overrides": {"ppo.batchsize": 8}}), "conditions.baseline: unknown config key ppo.batchsize"),
        (_with(**{"conditions/baseline/overrides": {"generations": "two"}}), "conditions.baseline: generations: expected an integer"),
        (_with(**{"conditions/baseline/overrides": {"policy_preset": "small-3"}}),
         "conditions.baseline: policy_preset = 'small-3' is not one of"),
        (_with(**{"conditions/baseline/overrides": {"demo.name": "tripod", "demo.predesign": True}}),
         "conditions.baseline: demo.name 'tripod'"),
        (_with(**{"conditions/baseline/overrides": {"ppo.seed": 5}}), "conditions.baseline"),
    ],
)
def test_bad_sweep_files_are_refused_naming_the_key(tmp_path, data, message):
    path = write_sweep(tmp_path / "bad.yaml", data)
    with pytest.raises(SweepError) as err:
        load_sweep(path)
    text = str(err.value)
    assert message in text and "\n" not in text and text.startswith(str(path))


def test_duplicate_condition_names_are_refused(tmp_path):
    path = tmp_path / "dup.yaml"
    path.write_text(f"base: {SMOKE}\nseeds: 1\nconditions:\n  moe: {{}}\n  baseline: {{}}\n  moe: {{}}\n")
    with pytest.raises(SweepError, match=r"key 'moe' appears twice \(line 6\)"):
        load_sweep(path)


def test_refused_sweep_exits_2_and_writes_nothing(tmp_path, capsys):
    path = write_sweep(tmp_path / "bad.yaml", _with(**{"conditions/baseline/overrides": {"evo.populaton_size": 4}}))
    out = tmp_path / "out"
    assert sweep_main([str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("eco sweep: error: ") and len(err.strip().splitlines()) == 1 and "evo.populaton_size" in err
    assert not out.exists()
    (tmp_path / "not-a-sweep").mkdir()
    (tmp_path / "not-a-sweep" / "x").write_text("x")
    assert sweep_main([str(write_sweep(tmp_path / "ok.yaml", TINY)), "--out", str(tmp_path / "not-a-sweep")]) == 2
    assert "holds no sweep.yaml" in capsys.readouterr().err


def test_shipped_sweep_files_are_valid():
    for path in sorted((ROOT / "configs" / "sweeps").glob("*.yaml")):
        sweep = load_sweep(path)
        assert len(sweep.conditions) >= 1 and sweep.seeds
    smoke = load_sweep(ROOT / "configs" / "sweeps" / "smoke.yaml")
    assert [c.name for c in smoke.conditions] == ["moe", "baseline", "predesign"] and smoke.seeds == (0, 1)
    assert [c.config.policy_preset for c in smoke.conditions] == ["small-4", "small-1", "small-4"] and smoke.baseline == "baseline"
    assert smoke.condition("predesign").config.demo.predesign and smoke.condition("baseline").config.ppo.diversity_weight == 0.0


def test_the_more_seeds_sweep_is_repro_16s_claims_1_to_3_at_seeds_5_to_14():
    """configs/sweeps/repro-16-seeds.yaml: the six conditions of claims 1-3 exactly as repro-16.yaml has them (the
    same condition config, so eco.analysis pools their trials) and seeds 5..14, none of repro-16's."""
    more = load_sweep(ROOT / "configs" / "sweeps" / "repro-16-seeds.yaml")
    first = load_sweep(ROOT / "configs" / "sweeps" / "repro-16.yaml")
    names = ["flat-moe4", "flat-baseline", "upright-moe4", "upright-baseline", "potholes-moe4", "potholes-baseline"]
    assert [c.name for c in more.conditions] == names and more.seeds == tuple(range(5, 15))
    assert not set(more.seeds) & set(first.seeds)
    for name in names:
        assert more.condition(name).data == first.condition(name).data, name
        assert more.condition(name).resolve(7) == first.condition(name).resolve(7), name


def test_unreachable_ray_address_is_refused_at_once(monkeypatch):
    """ray.init waits minutes on an address where nothing listens (and ignores SIGTERM meanwhile)."""
    from eco.sweep.executors import _check_reachable

    with pytest.raises(SweepError, match=r"--ray 127.0.0.1:1: nothing answers at 127.0.0.1:1"):
        _check_reachable("127.0.0.1:1")
    monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:1")
    with pytest.raises(SweepError, match=r"--ray auto: nothing answers at 127.0.0.1:1"):
        _check_reachable("auto")
    with pytest.raises(SweepError, match="not an address"):
        _check_reachable("ray://head:port")
