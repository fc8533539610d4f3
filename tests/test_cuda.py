"""The CUDA path end to end (every test marked ``cuda``: skipped without a GPU; ``scripts/gpu/check.sh``
runs them first in every GPU window): runs of the embedded default and of every paper config,
kill and resume, a sweep, pretraining, the benchmarks, the readers of a CUDA run directory, and
the rollouts' freedom from host synchronisation (``torch.cuda.set_sync_debug_mode("error")``)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAPER_CONFIGS = sorted((ROOT / "configs" / "paper").glob("*.yaml"))
#: every paper config shrunk to a two-generation check of its code path (its grid, VAE, task,
#: controller preset and demo settings stay as written)
SHRINK = ["generations=2", "evo.population_size=4", "evo.elite_count=1", "episode_seconds=0.3",
          "ppo.learning_epochs=1", "ppo.steps_per_epoch=2", "ppo.batch_size=8", "voxel_samples=256"]

pytestmark = pytest.mark.cuda


def eco(*args, timeout=900, check=True) -> subprocess.CompletedProcess:
    result = subprocess.run([sys.executable, "-m", "eco.cli", *map(str, args)], capture_output=True, text=True,
                            cwd=ROOT, timeout=timeout)
    if check:
        assert result.returncode == 0, f"eco {' '.join(map(str, args))}\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
    return result


def history(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "history.jsonl").read_text().splitlines() if line.strip()]


@pytest.fixture(scope="module")
def cuda_run(tmp_path_factory) -> Path:
    """The embedded default on CUDA, two generations."""
    out = tmp_path_factory.mktemp("cuda") / "default"
    eco("run", "--device", "cuda", "--out", out, "generations=2")
    return out


def test_the_embedded_default_runs_on_cuda(cuda_run):
    records = history(cuda_run)
    assert [r["generation"] for r in records] == [0, 1]
    assert json.loads((cuda_run / "run.json").read_text())["status"] == "finished"
    assert any(r["best_fitness"] is not None for r in records)
    assert (cuda_run / "config.yaml").read_text().count("device: cuda") == 1


def test_a_cuda_run_directory_is_read_by_view_export_and_analysis(cuda_run, tmp_path):
    eco("export", cuda_run, "--out", tmp_path / "best.stl", "--format", "stl")
    assert (tmp_path / "best.stl").stat().st_size > 0
    eco("analysis", cuda_run, "--out", tmp_path / "report", "--no-gif")
    assert (tmp_path / "report" / "report.md").is_file()
    from eco.viewer.rundata import RunView  # the viewer's reader (no server)

    view = RunView(cuda_run)
    assert view.generations == [0, 1] and len(view.history) == 2


def test_a_cuda_run_directory_exports_to_usd(cuda_run, tmp_path):
    pytest.importorskip("pxr", reason="usd-core is not installed on this GPU machine (it is on every CPU install)")
    eco("export", cuda_run, "--out", tmp_path / "best.usda")
    assert "def " in (tmp_path / "best.usda").read_text()


def test_a_killed_cuda_run_resumes_to_the_end(tmp_path):
    out = tmp_path / "killed"
    process = subprocess.Popen([sys.executable, "-m", "eco.cli", "run", "--device", "cuda", "--out", str(out),
                                "--config", str(ROOT / "configs" / "smoke.yaml"), "generations=4"],
                               cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline and process.poll() is None:
        if (out / "history.jsonl").is_file() and len(history(out)) >= 1:
            break
        time.sleep(0.2)
    assert process.poll() is None, "the run ended before it could be killed"
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    killed_at = len(history(out))
    assert killed_at < 4 and json.loads((out / "run.json").read_text())["status"] != "finished"
    eco("run", "--resume", out)
    assert [r["generation"] for r in history(out)] == [0, 1, 2, 3]
    assert json.loads((out / "run.json").read_text())["status"] == "finished"


@pytest.mark.slow
@pytest.mark.parametrize("config", PAPER_CONFIGS, ids=[p.stem for p in PAPER_CONFIGS])
def test_every_paper_config_runs_two_generations_on_cuda(config, tmp_path):
    from eco.run.config import load_run_config, pretrained_expert_path

    resolved = load_run_config(config, {})
    expert = pretrained_expert_path(resolved)
    if expert is not None and not Path(expert).is_file():
        pytest.skip(f"{config.name} needs the {resolved.grid}^3 demo expert {expert} (issue 42 pretrains it)")
    out = tmp_path / config.stem
    eco("run", "--config", config, "--device", "cuda", "--out", out, *SHRINK)
    assert [r["generation"] for r in history(out)] == [0, 1]


def test_a_sweep_runs_on_cuda(tmp_path):
    eco("sweep", ROOT / "configs" / "sweeps" / "smoke.yaml", "--device", "cuda", "--out", tmp_path / "sweep",
        "--workers", "2")
    trials = sorted((tmp_path / "sweep").glob("*/seed-*/history.jsonl"))
    assert len(trials) == 6 and all(len(p.read_text().splitlines()) == 4 for p in trials)


def test_pretraining_runs_on_cuda(tmp_path):
    out = tmp_path / "pretrain"
    eco("pretrain", "--config", ROOT / "configs" / "pretrain" / "demo1-16.yaml", "--device", "cuda", "--out", out,
        "robots=4", "episode_seconds=0.3", "voxel_samples=64", "iterations=2", "ppo.batch_size=8",
        "ppo.steps_per_epoch=2", "validation.every=1", "validation.robots=2", "validation.seconds=0.3",
        "warm_start.candidates=4", "warm_start.steps=4")
    assert (out / "expert.pt").is_file()


def test_the_benchmarks_run_on_cuda():
    result = eco("bench", "generation", "--config", ROOT / "configs" / "paper" / "upright-moe.yaml", "--device", "cuda",
                 "--synthetic-designs", "grid=16", "evo.population_size=4", "evo.elite_count=1", "episode_seconds=0.3",
                 "ppo.learning_epochs=1", "ppo.steps_per_epoch=2", "ppo.batch_size=8")
    record = json.loads(result.stdout.strip().splitlines()[-1])
    assert record["device"] == "cuda" and record["valid"] > 0 and record["peak_memory_kind"] == "device"
    # our stack only: Newton's VBD kernels take minutes to compile for CUDA (the CPU suite runs both)
    result = eco("bench", "sim", "--device", "cuda", "--robots", "2", "--grid", "16", "--seconds", "0.1",
                 "--stacks", "ours", "--profile")
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    assert summary["stacks"]["ours"]["node_substeps_per_s"] > 0


def test_learning_and_evaluation_rollouts_never_synchronise_with_the_host():
    """One warm-up episode (allocations, cuDNN's algorithm choice), then the steps of a learning
    rollout (sampled actions, critic values, storage) and of an evaluation rollout (modes) with
    every synchronising torch call an error. The paper's 4-expert controller (dense-grid U-Net
    voxel branch, evaluated at the bones) on 16^3 synthetic designs."""
    import numpy as np
    import torch

    from eco.bench.generation import synthetic_labels
    from eco.env.observe import fixed_voxel_sample
    from eco.morph import compile_robot
    from eco.policy import Critic, MixturePolicy
    from eco.rl import PPO, RolloutStorage
    from eco.run.config import load_run_config, policy_config
    from eco.run.generation import population_env, voxel_sample_generator
    from eco.sim import build_simulation

    config = load_run_config(ROOT / "configs" / "paper" / "upright-moe.yaml",
                             {"grid": 16, "device": "cuda", "episode_seconds": 0.5, "voxel_samples": 512})
    labels = synthetic_labels(3, 16, config.voxel_size, seed=0)
    specs = [compile_robot(grid, voxel_size=config.voxel_size) for grid in labels]
    sim = build_simulation(specs, config.sim, device="cuda")
    sim.reset()
    sample = fixed_voxel_sample(sim, config.voxel_samples, voxel_sample_generator(np.random.default_rng(0)))
    latent = torch.randn(3, 512, device="cuda")
    controller = policy_config(config, 512)
    learner = PPO(MixturePolicy(controller).cuda(), Critic(controller.critic).cuda(), config.ppo)
    env = population_env(sim, sample, latent, config.control_steps, config)

    def steps(deterministic: bool, storage, strict: bool = True) -> None:
        batch = env.reset()
        torch.cuda.synchronize()
        torch.cuda.set_sync_debug_mode("error" if strict else 0)
        try:
            for _ in range(env.steps):
                act = learner.act(batch, deterministic=deterministic, values=storage is not None)
                next_batch, rewards, dones, _ = env.step(act.actions)
                if storage is not None:
                    storage.add(batch, act.actions, act.log_probs, act.values, rewards, dones)
                batch = next_batch
        finally:
            torch.cuda.set_sync_debug_mode(0)

    # warm-up: allocations, cuDNN's choices and the acting steps' CUDA graphs (a capture synchronises)
    steps(False, RolloutStorage(capacity=env.steps), strict=False)
    steps(True, None, strict=False)
    steps(False, RolloutStorage(capacity=env.steps))
    steps(True, None)
    assert env.trajectory().com.shape == (3, env.steps + 1, 3)


def test_a_replayed_acting_step_is_the_eager_step_bit_for_bit():
    """``eco.rl.graphs``: two learners with the same weights and seed, one launching each
    acting step eagerly and one replaying CUDA graphs, see the same observations; every step's
    actions, log-probabilities, values and gate weights are equal bit for bit (the deterministic
    segment ops: the default ones add with float atomics, whose order no two launches share),
    so are their generators' states afterwards (a checkpoint continues either way), and an
    in-place change of the weights (what the optimisers do) reaches the replays. A population of
    another structure gets its own graph."""
    import copy

    import numpy as np
    import torch

    from eco.bench.generation import synthetic_labels
    from eco.env.observe import fixed_voxel_sample
    from eco.morph import compile_robot
    from eco.policy import Critic, MixturePolicy
    from eco.policy.segment import deterministic_segments
    from eco.rl import PPO
    from eco.run.config import load_run_config, policy_config
    from eco.run.generation import population_env, voxel_sample_generator
    from eco.sim import build_simulation

    config = load_run_config(ROOT / "configs" / "paper" / "upright-moe.yaml",
                             {"grid": 16, "device": "cuda", "episode_seconds": 0.4, "voxel_samples": 512})
    controller = policy_config(config, 512)
    torch.manual_seed(0)
    policy, critic = MixturePolicy(controller).cuda(), Critic(controller.critic).cuda()
    eager = PPO(policy, critic, config.ppo, cuda_graphs=False)
    graphed = PPO(copy.deepcopy(policy), copy.deepcopy(critic), config.ppo, cuda_graphs=True)
    labels = synthetic_labels(4, 16, config.voxel_size, seed=0)

    def env_of(count: int):
        specs = [compile_robot(grid, voxel_size=config.voxel_size) for grid in labels[:count]]
        sim = build_simulation(specs, config.sim, device="cuda")
        sim.reset()
        sample = fixed_voxel_sample(sim, config.voxel_samples, voxel_sample_generator(np.random.default_rng(count)))
        return population_env(sim, sample, torch.randn(count, 512, device="cuda"), config.control_steps, config)

    def episode(env, deterministic: bool, values: bool) -> None:
        batch = env.reset()
        for _ in range(env.steps):
            a, b = eager.act(batch, deterministic, values), graphed.act(batch, deterministic, values)
            for name in ("actions", "log_probs", "values", "gate_weights"):
                x, y = getattr(a, name), getattr(b, name)
                assert (x is None) == (y is None), name
                if x is not None:
                    assert torch.equal(x, y), f"{name} differ at step {env.step_index}"
            batch = env.step(a.actions)[0]

    with deterministic_segments(True):
        three = env_of(3)
        episode(three, False, True)
        episode(three, True, False)
        assert graphed.act_graphs.failed is None and graphed.act_graphs.captures == 2
        assert torch.equal(eager.generator.get_state(), graphed.generator.get_state())
        with torch.no_grad():
            for learner in (eager, graphed):
                for p in list(learner.policy.parameters()) + list(learner.critic.parameters()):
                    p.mul_(0.9)
        episode(three, False, True)
        assert graphed.act_graphs.captures == 2  # the same graphs, the new weights
        episode(env_of(2), False, True)
        assert graphed.act_graphs.captures == 3
        assert torch.equal(eager.generator.get_state(), graphed.generator.get_state())

