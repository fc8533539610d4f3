"""``python -m eco.run.pretrain`` end to end on CPU at tiny sizes: the run directory, resume bit
identity, the kept checkpoint, the config (no silent overrides), bad input, one writer per run
directory and history repair on resume (issue 20's protections, as ``eco.run`` has them)."""

import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from eco.config import ConfigError
from eco.run.pretrain import load_pretrain_config, validation_seeds
from eco.run.pretrain.trainer import Pretraining
from eco.run.rundir import RunDirectoryError
from pretrain_helpers import TINY, expert_tensors, files, read_checkpoint, scientific

ROOT = Path(__file__).resolve().parents[1]

#: {iteration: expert 0's parameters right after that iteration's validation} of the ``straight`` run
VALIDATED_WEIGHTS: dict[int, dict[str, torch.Tensor]] = {}


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    """A run of 4 iterations never interrupted; the weights each validation saw go to VALIDATED_WEIGHTS."""
    out = tmp_path_factory.mktemp("pretrain") / "straight"
    run = Pretraining.start(load_pretrain_config(None, TINY), out)
    step = run.step

    def step_and_keep_weights():
        record = step()
        if record.validation is not None:
            VALIDATED_WEIGHTS[record.iteration] = {k: v.detach().clone() for k, v in run.policy.experts[0].state_dict().items()}
        return record

    run.step = step_and_keep_weights  # run() calls self.step(); what it computes and writes is unchanged
    history = run.run()
    return out, history


@pytest.mark.slow
def test_run_directory_holds_config_history_checkpoint_and_expert(straight):
    out, history = straight
    assert [r["iteration"] for r in history] == [1, 2, 3, 4]
    config = yaml.safe_load((out / "config.yaml").read_text())
    # the resolved config: every field, the paper's PPO values and the reward as given
    assert config["ppo"]["gamma"] == 0.99 and config["ppo"]["gae_lambda"] == 0.95
    assert config["ppo"]["entropy_weight"] == 0.01 and config["ppo"]["critic_lr"] == 6e-5
    assert config["ppo"]["actor_lr"] == 1e-3  # the override, not a CLI default
    assert config["reward"] == {"move": 1.0, "stand": 0.005, "height": 0.005, "act": 1e-4, "eta_cos": 0.9, "h_min": 0.15}
    for record in history:
        train = record["train"]
        # the return is the sum of the weighted terms' episode sums
        assert train["episode_return"] == pytest.approx(sum(train["terms"].values()), rel=1e-9, abs=1e-12)
        assert set(train["terms"]) == {"move", "stand", "height", "act"}
        assert 0.0 <= train["upright_fraction"] <= 1.0
        for key in ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction", "explained_variance"):
            assert key in record["ppo"]
    # validation after iterations 2 and 4 (every 2, and the last)
    assert [r["validation"] is not None for r in history] == [False, True, False, True]
    checkpoint = read_checkpoint(out / "checkpoints" / "last.pt")
    assert checkpoint["iteration"] == 4
    assert {"policy", "critic", "actor_optimizer", "critic_optimizer", "generator"} <= set(checkpoint["learner"])
    assert json.loads((out / "run.json").read_text())["status"] == "finished"
    assert any((out / "tensorboard").iterdir())


@pytest.mark.slow
def test_kept_expert_is_the_best_validation_checkpoint(straight):
    out, history = straight
    validated = [r for r in history if r["validation"] is not None]
    returns = [r["validation"]["episode_return"] for r in validated]
    best = validated[int(np.argmax(returns))]
    sidecar = json.loads((out / "expert.json").read_text())
    assert sidecar["iteration"] == best["iteration"]
    assert sidecar["validation"]["episode_return"] == max(returns) == history[-1]["best_validation_return"]
    # the weights: expert.pt holds the parameters the best validation ran with, and those differ
    # from every other validated iteration's (so the comparison tells the checkpoints apart)
    assert sorted(VALIDATED_WEIGHTS) == [r["iteration"] for r in validated]
    kept = expert_tensors(out / "expert.pt")
    for iteration, weights in VALIDATED_WEIGHTS.items():
        assert set(kept) == set(weights)
        same = all(torch.equal(torch.as_tensor(kept[k]), weights[k]) for k in weights)
        assert same == (iteration == best["iteration"]), iteration
    # the file loads as expert 0 of a run's mixture of the same preset, with those weights
    from eco.policy import GraphTransformerExpert

    expert = GraphTransformerExpert.load(out / "expert.pt")
    loaded = expert.state_dict()
    assert all(torch.equal(loaded[k], VALIDATED_WEIGHTS[best["iteration"]][k]) for k in loaded)


@pytest.mark.slow
@pytest.mark.fault("damaged-pretrain-history")
def test_resume_continues_bit_identically(straight, tmp_path, capsys):
    out, history = straight
    cut = tmp_path / "cut"
    run = Pretraining.start(load_pretrain_config(None, TINY), cut)
    run.step()
    run.step()
    run.step()  # iteration 3 writes its history line and checkpoint
    run.dir.release()  # the writer lock goes with the process that is "killed" here
    kept = (cut / "history.jsonl").read_text().splitlines()
    assert len(kept) == 3
    # after the last checkpoint: iteration 4's whole line (killed before its checkpoint: dropped,
    # the resumed run writes it again), then a line torn in the middle by the kill (damaged: moved,
    # verbatim, to history.removed.jsonl, never silently deleted)
    line4 = (out / "history.jsonl").read_text().splitlines()[3]
    torn = line4[: len(line4) // 2]
    with open(cut / "history.jsonl", "a") as f:
        f.write(line4 + "\n" + torn)
    capsys.readouterr()
    resumed = Pretraining.resume(cut)
    assert resumed.iteration == 3
    assert (cut / "history.jsonl").read_text().splitlines() == kept  # verbatim
    assert (cut / "history.removed.jsonl").read_text() == torn + "\n"
    err = capsys.readouterr().err
    assert "moved 1 damaged line(s) (line 5) to history.removed.jsonl" in err and err.startswith("eco: ")
    assert resumed.notes == [line[len("eco: "):] for line in err.strip().splitlines()]
    resumed.run()
    assert scientific(resumed.dir.read_history()) == scientific(history)
    for name, tensor in expert_tensors(out / "expert.pt").items():
        assert torch.equal(tensor, expert_tensors(cut / "expert.pt")[name]), name
    a = read_checkpoint(out / "checkpoints" / "last.pt")["learner"]
    b = read_checkpoint(cut / "checkpoints" / "last.pt")["learner"]
    for name, tensor in a["policy"].items():
        assert torch.equal(tensor, b["policy"][name]), name
    for name, tensor in a["critic"].items():
        assert torch.equal(tensor, b["critic"][name]), name


def test_validation_seeds_are_held_out_from_the_training_streams():
    from eco.run.config import run_seeds

    held_out = set(validation_seeds(0, 4))
    training = set(vars(run_seeds(0)).values())
    assert len(held_out) == 4 and not held_out & training
    assert validation_seeds(0, 2) == validation_seeds(0, 4)[:2] and validation_seeds(1, 2) != validation_seeds(0, 2)


def test_config_errors_name_the_key():
    with pytest.raises(ConfigError, match="reward.w_stand"):
        load_pretrain_config(None, {"reward": {"w_stand": 0.01}})
    with pytest.raises(ConfigError, match="demo = 'tripod' is not one of"):
        load_pretrain_config(None, {"demo": "tripod"})
    with pytest.raises(ConfigError, match="iterations = 0 must be at least 1"):
        load_pretrain_config(None, {"iterations": 0})
    with pytest.raises(ConfigError, match="eta_cos"):
        load_pretrain_config(None, {"reward": {"eta_cos": 1.5}})
    # h_min is used as given, at any voxel size (the old code rescaled it silently)
    assert load_pretrain_config(None, {"voxel_size": 0.02}).reward.h_min == 0.15


def pretrain_cli(capsys, *argv) -> tuple[int, list[str]]:
    """``python -m eco.run.pretrain ARGV`` in this process (the command's own ``main``, without a
    second interpreter's imports): its exit code and stderr lines."""
    from eco.run.pretrain.__main__ import main

    capsys.readouterr()
    code = main([str(a) for a in argv])
    return code, capsys.readouterr().err.strip().splitlines()


@pytest.mark.slow
def test_cli_refuses_a_used_directory_and_mixed_resume(straight, capsys):
    out, _ = straight
    before = files(out)
    code, err = pretrain_cli(capsys, "--out", out)
    assert code == 2 and len(err) == 1 and "already exists" in err[0] and f"--resume {out}" in err[0]
    code, err = pretrain_cli(capsys, "--resume", out, "iterations=9")
    assert code == 2 and len(err) == 1 and "--resume takes the run directory's own config" in err[0]
    assert files(out) == before


@pytest.mark.slow
def test_a_pretraining_sweep_runs_through_eco_sweep(tmp_path, capsys, monkeypatch):
    from eco.sweep.__main__ import main as sweep_main

    base = tmp_path / "tiny.yaml"
    base.write_text(yaml.safe_dump(dict(TINY, iterations=2, validation={"every": 1, "robots": 1})))
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text(yaml.safe_dump({
        "program": "pretrain", "base": str(base), "seeds": 1,
        "conditions": {"stand0.02": {"overrides": {"reward.stand": 0.02}}},
    }))
    out = tmp_path / "out"
    # eco.sweep's own main in this process (its trial, python -m eco.run.pretrain, is a process of
    # its own as always): a second interpreter would only import what this one has
    monkeypatch.chdir(ROOT)
    code = sweep_main([str(sweep), "--out", str(out), "--workers", "1"])
    printed = capsys.readouterr()
    assert code == 0, printed.out[-3000:] + printed.err[-3000:]
    assert "best validation return" in printed.out + printed.err and " m\n" not in printed.out + printed.err
    trial = out / "stand0.02" / "seed-0"
    config = yaml.safe_load((trial / "config.yaml").read_text())
    assert config["reward"]["stand"] == 0.02 and config["seed"] == 0
    history = [json.loads(line) for line in (trial / "history.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in history] == [1, 2] and (trial / "expert.pt").is_file()
    status = json.loads((out / "status.json").read_text())["trials"]
    assert status[0]["state"] == "finished" and status[0]["best_fitness"] == history[-1]["best_validation_return"]
    # a rerun skips the finished trial
    assert sweep_main([str(sweep), "--out", str(out)]) == 0
    again = capsys.readouterr().out
    assert "1 skip" in again, again[-2000:]
    # the selection reads the trial's kept validation back
    from eco.analysis.pretrain import load_pretrain_sweep, select

    trials, notes = load_pretrain_sweep(out)
    assert notes == [] and len(trials) == 1 and trials[0].iterations_done == 2
    sidecar = json.loads((trial / "expert.json").read_text())
    assert trials[0].kept[0] == sidecar["iteration"] == history[-1]["best_iteration"]
    assert trials[0].kept[1]["episode_return"] == pytest.approx(history[-1]["best_validation_return"])
    assert select(trials).selected == "stand0.02"


def test_shipped_pretraining_sweeps_are_the_papers_grids():
    from eco.sweep.spec import load_sweep

    rewards = load_sweep(ROOT / "configs" / "sweeps" / "pretrain-rewards.yaml")
    grid = {(c.config.reward.stand, c.config.reward.height, c.config.reward.act) for c in rewards.conditions}
    assert rewards.program == "pretrain" and len(grid) == 18
    assert {g[0] for g in grid} == {g[1] for g in grid} == {0.005, 0.01, 0.02} and {g[2] for g in grid} == {1e-4, 5e-4}
    short = load_sweep(ROOT / "configs" / "sweeps" / "pretrain-rewards-short.yaml")
    assert {(c.config.reward.stand, c.config.reward.height, c.config.reward.act) for c in short.conditions} == grid
    assert tuple(short.seeds) == (0,) and all(c.config.iterations == 50 for c in short.conditions)
    ppo = load_sweep(ROOT / "configs" / "sweeps" / "pretrain-ppo.yaml")
    grid = {(c.config.ppo.actor_lr, c.config.ppo.critic_lr, c.config.ppo.gae_lambda) for c in ppo.conditions}
    assert len(grid) == 36 and {g[2] for g in grid} == {0.8, 0.9, 0.95, None}
    assert all(c.config.ppo.gamma == 0.99 and c.config.ppo.entropy_weight == 0.01 for c in ppo.conditions)


def test_time_limit_bootstrap_ends_the_returns_with_the_value_of_the_last_state(tmp_path):
    from eco.env.observe import observation_batch
    from eco.rl import RolloutStorage
    from eco.run.generation import run_episode

    config = load_pretrain_config(None, dict(TINY, bootstrap_time_limit=True, ppo={"gae_lambda": None}))
    run = Pretraining.start(config, tmp_path / "run")
    storage = RolloutStorage()
    trajectory = run_episode(run.sim, run.learner, run.sample, run.latent, config.control_steps, config, False, storage,
                             config.task.reward(None, run.sim))
    value_after = run.learner.values(observation_batch(run.sim, run.sample, run.latent))
    last = run._bootstrap(storage, trajectory)
    samples = storage.finish(last, 0.99, None)
    robots = config.robots
    rewards = storage.rewards  # (T, R)
    # G_{T-1} = r_{T-1} + gamma V(s_T): the time limit is not a terminal state
    assert torch.allclose(samples.returns[-robots:], rewards[-1] + 0.99 * value_after)
    assert torch.all(storage.dones[-1] == 0) and not torch.allclose(value_after, torch.zeros_like(value_after))
    # without it, the last step's return is its reward alone
    terminal = RolloutStorage()
    run_episode(run.sim, run.learner, run.sample, run.latent, config.control_steps, config, False, terminal,
                config.task.reward(None, run.sim))
    ended = terminal.finish(None, 0.99, None)
    assert torch.allclose(ended.returns[-robots:], terminal.rewards[-1])


def test_validation_selection_prefers_upright_then_return():
    from eco.run.pretrain.trainer import better_validation

    tumbling = {"episode_return": 4.5, "upright_fraction": 0.2}
    standing = {"episode_return": 4.0, "upright_fraction": 1.0}
    walking = {"episode_return": 6.0, "upright_fraction": 0.9}
    assert better_validation(tumbling, None, 0.8)
    assert better_validation(standing, tumbling, 0.8) and not better_validation(tumbling, standing, 0.8)
    assert better_validation(walking, standing, 0.8)
    # by return alone (the default 0): the tumbling body's higher return wins
    assert better_validation(tumbling, standing, 0.0)
    # a tie keeps what is kept; an all-frozen validation never wins
    assert not better_validation(dict(standing), standing, 0.8)
    assert not better_validation({"episode_return": None, "frozen": 2}, None, 0.8)
    with pytest.raises(ConfigError, match="min_upright_fraction"):
        load_pretrain_config(None, {"validation": {"min_upright_fraction": 1.5}})


def test_a_second_pretraining_writer_is_refused_in_one_line_naming_the_holder(tmp_path, capsys, faults):
    out = tmp_path / "locked"
    first = Pretraining.start(load_pretrain_config(None, dict(TINY, iterations=1)), out)  # holds the writer lock
    try:
        before = files(out)
        # the command: one line, exit 2, the holder named, nothing in the directory changed (the
        # lock is an flock on its own open file, so a second opener is refused in this process as
        # in any other; tests/test_fault_injection.py has a holder in another process)
        with faults.case("writers-pretrain", "a second --resume (the command)"):
            code, err = pretrain_cli(capsys, "--resume", out)
            assert code == 2 and len(err) == 1, err
            assert f"is being written by pid {os.getpid()} on host" in err[0] and "one writer" in err[0]
            assert files(out) == before
        with faults.case("writers-pretrain", "a second Pretraining.resume"):
            with pytest.raises(RunDirectoryError, match=f"pid {os.getpid()}"):
                Pretraining.resume(out)
            assert files(out) == before
        with faults.case("writers-pretrain", "a second Pretraining.start"):
            with pytest.raises(RunDirectoryError, match="already exists"):
                Pretraining.start(load_pretrain_config(None, TINY), out)
            assert files(out) == before
        first.run()  # finishes and releases the lock
    finally:
        first.dir.release()
    again = Pretraining.resume(out)  # the first writer has ended: accepted
    again.dir.release()
    assert again.iteration == 1 and [r["iteration"] for r in again.dir.read_history()] == [1]


@pytest.mark.fault("damaged-pretrain-history")
def test_a_damaged_counted_history_line_is_kept_apart_and_its_record_rebuilt(tmp_path, capsys):
    """Lines of iterations the checkpoint counts, damaged (a bit flip in line 2, the last line cut
    off): each is moved verbatim to history.removed.jsonl and its record rebuilt from the copy the
    run keeps in records/ (as eco.run rebuilds from generations/gen_G.npz): no record is lost."""
    out = tmp_path / "damaged"
    run = Pretraining.start(load_pretrain_config(None, dict(TINY, iterations=3)), out)
    run.run()
    lines = (out / "history.jsonl").read_text().splitlines()
    assert len(lines) == 3 and sorted(p.name for p in (out / "records").iterdir()) == [
        "iteration_000001.json", "iteration_000002.json", "iteration_000003.json"]
    flipped = lines[1].replace('"train"', '"tr\x01in', 1).replace("{", "[", 1)  # no longer a JSON object
    cut = lines[2][: len(lines[2]) // 3]
    (out / "history.jsonl").write_text(lines[0] + "\n" + flipped + "\n" + cut)
    capsys.readouterr()
    resumed = Pretraining.resume(out)
    resumed.dir.release()
    assert resumed.iteration == 3
    assert (out / "history.jsonl").read_text().splitlines() == lines  # every record, verbatim
    assert (out / "history.removed.jsonl").read_text().splitlines() == [flipped, cut]
    err = capsys.readouterr().err
    assert "moved 2 damaged line(s) (line 2, 3) to history.removed.jsonl" in err
    assert "rebuilt from the record kept in records/iteration_N.json (exact)" in err
    assert "cannot be rebuilt" not in err


def test_a_resume_refuses_an_edited_key_that_defines_the_pretraining(tmp_path, capsys):
    """As ``eco run --resume`` (the same check_resume_config): config.yaml may change only the
    pretraining's RESUME_MAY_CHANGE keys; any other edit is refused in one line naming the key, its
    value then and now, and the command that starts a new run with it; nothing changed."""
    out = tmp_path / "edited"
    Pretraining.start(load_pretrain_config(None, dict(TINY, iterations=1)), out).run()
    config_path = out / "config.yaml"
    original = yaml.safe_load(config_path.read_text())
    config_path.write_text(yaml.safe_dump(dict(original, robots=3), sort_keys=False))
    before = files(out)
    code, err = pretrain_cli(capsys, "--resume", out)
    assert code == 2 and len(err) == 1, err
    assert "robots: 2 when the run started, 3 now" in err[0] and "eco pretrain --config" in err[0]
    assert files(out) == before
    config_path.write_text(yaml.safe_dump(dict(original, iterations=2), sort_keys=False))  # a longer run: allowed
    resumed = Pretraining.resume(out)
    resumed.run()
    assert [r["iteration"] for r in resumed.dir.read_history()] == [1, 2]


def test_ctrl_c_marks_the_pretraining_stopped_and_resume_finishes_it(tmp_path):
    """As eco.run's: an interruption in an iteration marks run.json stopped (why, and the resume
    command), releases the writer lock and keeps what was written; --resume carries on from the
    last checkpoint."""
    out = tmp_path / "interrupted"
    run = Pretraining.start(load_pretrain_config(None, dict(TINY, iterations=2)), out)
    step = run.step

    def interrupted_second():
        if run.iteration == 1:
            raise KeyboardInterrupt
        return step()

    run.step = interrupted_second
    with pytest.raises(KeyboardInterrupt):
        run.run()
    status = json.loads((out / "run.json").read_text())
    assert status["status"] == "stopped" and status["reason"] == "interrupted"
    assert status["resume"] == f"eco pretrain --resume {out}"
    resumed = Pretraining.resume(out)  # the lock went with the interrupted run
    assert resumed.iteration == 1
    resumed.run()
    assert [r["iteration"] for r in resumed.dir.read_history()] == [1, 2]
    assert json.loads((out / "run.json").read_text())["status"] == "finished"
