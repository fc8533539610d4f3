"""The paper's fitness metric: every rollout's task fitness per design, its peak over the
generation, what CMA-ES is told (evo.fitness_signal), and where the arrays are stored."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from eco.config import ConfigError
from eco.env import Trajectory
from eco.evo import peak_fitness
from eco.run import generation
from eco.run.config import load_run_config
from eco.run.generation import rollout_fitness, rollout_parts, told_fitness
from eco.run.loop import Run
from eco.run.rundir import RunDirectory
from eco.rundata import parse_history_line

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "configs" / "smoke.yaml"
EPOCHS = 2
# seed 2 with 6 samples decodes to 4 designs that compile (indices 1-4) and 2 that do not (0, 5)
SETTINGS = {"seed": 2, "evo": {"population_size": 6}, "ppo": {"learning_epochs": EPOCHS}}


def trajectory(distance, frozen=None, low=None):
    """A hand-made rollout: robot k ends ``distance[k]`` m from its start along x (3 control steps)."""
    distance = np.asarray(distance, dtype=np.float64)
    r = distance.size
    com = np.zeros((r, 4, 3))
    com[:, :, 2] = 0.1
    com[:, -1, 0] = distance
    return Trajectory(com=com, root_pose=np.zeros((r, 4, 7)), low_fraction=np.zeros((r, 3)) if low is None else low,
                      actions=np.zeros((3, 1)), frozen=np.zeros(r, bool) if frozen is None else np.asarray(frozen))


# ---- the pieces ------------------------------------------------------------------------------
def test_peak_is_the_max_over_finite_rollouts():
    rollouts = np.array([
        [1.0, 3.0, 2.0],
        [np.nan, 5.0, 1.0],  # froze in the first rollout
        [np.nan, np.nan, np.nan],  # never simulated (did not compile)
        [np.inf, 2.0, 0.5],  # a non-finite fitness is no peak
        [4.0, 6.0, np.nan],  # diverged in the evaluation rollout: invalid below
    ])
    assert np.array_equal(peak_fitness(rollouts), [3.0, 5.0, np.nan, 2.0, 6.0], equal_nan=True)
    valid = np.array([True, True, False, True, False])
    assert np.array_equal(peak_fitness(rollouts, valid), [3.0, 5.0, np.nan, 2.0, np.nan], equal_nan=True)
    with pytest.raises(ValueError, match="shape"):
        peak_fitness(np.zeros(3))


def test_rollout_fitness_is_the_episode_fitness_and_nan_where_frozen():
    config = load_run_config(SMOKE)
    scores = rollout_fitness(trajectory([0.3, 0.2, 0.1], frozen=[False, True, False]), config)
    assert np.array_equal(scores, [0.3, np.nan, 0.1], equal_nan=True)
    # upright: d_T * c / (f + c), f the mean low fraction (c = 0.25)
    upright = load_run_config(SMOKE, {"task": "upright"})
    low = np.array([[0.25, 0.25, 0.25], [0.0, 0.0, 0.0]])
    assert np.allclose(rollout_fitness(trajectory([0.4, 0.2], low=low), upright), [0.2, 0.2])


def test_rollout_parts_are_the_final_distance_and_mean_low_fraction_nan_where_frozen():
    low = np.array([[0.25, 0.25, 0.25], [0.0, 0.3, 0.6], [1.0, 1.0, 1.0]])
    distance, mean_low = rollout_parts(trajectory([0.4, 0.2, 0.1], frozen=[False, False, True], low=low))
    assert np.array_equal(distance, [0.4, 0.2, np.nan], equal_nan=True)
    assert np.allclose(mean_low, [0.25, 0.3, np.nan], equal_nan=True)
    # the upright fitness is made of exactly these: d_T c / (f + c)
    upright = load_run_config(SMOKE, {"task": "upright"})
    c = upright.fitness.upright_scale
    assert np.allclose(rollout_fitness(trajectory([0.4, 0.2], low=low[:2]), upright), distance[:2] * c / (mean_low[:2] + c))
    no_low = dataclasses.replace(trajectory([0.4]), low_fraction=None)
    assert np.isnan(rollout_parts(no_low)[1]).all() and rollout_parts(no_low)[0][0] == 0.4


def test_told_fitness_follows_the_signal_and_the_demo_augmentation_applies_to_it():
    evaluation = np.array([1.0, np.nan, 2.0])
    peak = np.array([3.0, np.nan, 2.5])
    routing = np.array([[0.5, 0.5], [1.0, 0.0], [0.1, 0.9]])
    config = load_run_config(SMOKE)
    assert config.evo.fitness_signal == "peak"
    assert np.array_equal(told_fitness(evaluation, peak, routing, config), peak, equal_nan=True)
    by_evaluation = dataclasses.replace(config, evo=dataclasses.replace(config.evo, fitness_signal="evaluation"))
    assert np.array_equal(told_fitness(evaluation, peak, routing, by_evaluation), evaluation, equal_nan=True)
    demo = dataclasses.replace(config, demo=dataclasses.replace(config.demo, pretrained_expert="expert.pt", alpha=2.0))
    assert np.allclose(told_fitness(evaluation, peak, routing, demo), [3.0 * 0.25, np.nan, 2.5 * 0.01], equal_nan=True)
    demo_evaluation = dataclasses.replace(demo, evo=by_evaluation.evo)
    assert np.allclose(told_fitness(evaluation, peak, routing, demo_evaluation), [0.25, np.nan, 0.02], equal_nan=True)


def test_the_signal_is_a_checked_config_key():
    assert load_run_config(SMOKE, {"evo": {"fitness_signal": "evaluation"}}).evo.fitness_signal == "evaluation"
    with pytest.raises(ConfigError, match="fitness_signal"):
        load_run_config(SMOKE, {"evo": {"fitness_signal": "best"}})


def test_the_paper_configs_tell_the_peak():
    for path in sorted((ROOT / "configs" / "paper").glob("*.yaml")):
        assert load_run_config(path).evo.fitness_signal == "peak", path.name


# ---- a generation with scripted rollouts -----------------------------------------------------
def scripted_distance(call: int, robots: int) -> np.ndarray:
    """Rollout ``call``'s end distance [m] per robot, the peak in another rollout for each robot."""
    k = np.arange(robots)
    return 0.01 * (1 + (k + call) % 3) + 0.001 * k


@pytest.fixture
def scripted(monkeypatch):
    """Rollouts whose fitness is known: the real rollout (PPO learns on it), then the COM replaced
    by ``scripted_distance``; robot 0 freezes in the first learning rollout, the last robot in the
    evaluation rollout."""
    real = generation.run_episode
    calls = []

    def run_episode(sim, learner, sample, latent, steps, config, deterministic, storage=None, **kwargs):
        result = real(sim, learner, sample, latent, steps, config, deterministic, storage, **kwargs)
        call = len(calls) % (EPOCHS + 1)
        assert deterministic == (call == EPOCHS), "the evaluation rollout comes after the learning rollouts"
        r = result.com.shape[0]
        com = np.zeros_like(result.com)
        com[:, -1, 0] = scripted_distance(call, r)
        frozen = np.zeros(r, bool)
        if call == 0:
            frozen[0] = True
        if call == EPOCHS:
            frozen[-1] = True
        calls.append(call)
        return dataclasses.replace(result, com=com, frozen=frozen)

    monkeypatch.setattr(generation, "run_episode", run_episode)
    return calls


def spy_tell(run):
    told = []
    real = run.search.tell

    def tell(sample_fitness, elite_fitness=None):
        told.append((np.array(sample_fitness, dtype=np.float64), None if elite_fitness is None else np.array(elite_fitness)))
        return real(sample_fitness, elite_fitness)

    run.search.tell = tell
    return told


def expected(compiled: np.ndarray) -> np.ndarray:
    """The (n, EPOCHS + 1) rollout fitness the script gives to designs ``compiled`` (bool (n,))."""
    index = np.flatnonzero(compiled)
    table = np.full((compiled.size, EPOCHS + 1), np.nan)
    for call in range(EPOCHS + 1):
        table[index, call] = scripted_distance(call, index.size)
    table[index[0], 0] = np.nan
    table[index[-1], EPOCHS] = np.nan
    return table


def one_generation(tmp_path, name, **overrides):
    config = load_run_config(SMOKE, {**SETTINGS, "generations": 1, **overrides})
    run = Run.start(config, tmp_path / name)
    told = spy_tell(run)
    run.step()
    history = [parse_history_line(line) for line in (run.dir.path / "history.jsonl").read_text().splitlines()]
    assert len(history) == 1
    return run, history[0], told  # the record as written (JSON: null where NaN), its digest checked


def test_peak_and_rollout_fitness_of_a_generation_are_stored_and_told(tmp_path, scripted):
    run, record, told = one_generation(tmp_path, "peak")
    n = len(record["fitness"])
    compiled = np.array([r in ("", "diverged") for r in record["reason"]])
    assert n == 6 and compiled.sum() >= 3, "the test needs at least three designs that compile"
    table = expected(compiled)
    last = np.flatnonzero(compiled)[-1]
    # the last robot froze in the evaluation rollout: invalid, as before; robot 0 only in a learning one
    assert record["reason"][last] == "diverged" and not record["valid"][last]
    assert record["valid"] == list(compiled & (np.arange(n) != last))
    peak = np.where(record["valid"], np.where(np.isnan(table), -np.inf, table).max(axis=1), np.nan)

    arrays = run.dir.load_generation(0)
    assert arrays["rollout_fitness"].shape == (n, EPOCHS + 1) and arrays["rollout_fitness"].dtype == np.float64
    assert arrays["peak_fitness"].shape == (n,) and arrays["peak_fitness"].dtype == np.float64
    assert np.allclose(arrays["rollout_fitness"], table, equal_nan=True, rtol=0, atol=1e-12)
    assert np.allclose(arrays["peak_fitness"], peak, equal_nan=True, rtol=0, atol=1e-12)
    assert np.allclose(arrays["fitness"], np.where(record["valid"], table[:, -1], np.nan), equal_nan=True, atol=1e-12)
    assert np.allclose(arrays["told_fitness"], peak, equal_nan=True, atol=1e-12)

    h = record
    assert len(h["rollout_fitness"]) == n and all(len(row) == EPOCHS + 1 for row in h["rollout_fitness"])
    as_array = np.array([[np.nan if v is None else v for v in row] for row in h["rollout_fitness"]])
    assert np.allclose(as_array, table, equal_nan=True, atol=1e-12)
    assert [v is None for v in h["peak_fitness"]] == [not v for v in h["valid"]]
    assert np.allclose([v for v in h["peak_fitness"] if v is not None], peak[np.isfinite(peak)], atol=1e-12)
    assert h["mean_peak_fitness"] == pytest.approx(np.nanmean(peak), abs=1e-12)
    assert h["mean_peak_fitness"] > h["mean_fitness"]

    # d_T and f of every rollout, apart: on Flat Ground d_T is the fitness, and both are missing where it is
    for parts in (arrays, {k: np.array([[np.nan if v is None else v for v in row] for row in h[k]])
                           for k in ("rollout_distance", "rollout_low_fraction")}):
        assert parts["rollout_distance"].shape == parts["rollout_low_fraction"].shape == (n, EPOCHS + 1)
        assert np.array_equal(parts["rollout_distance"], table, equal_nan=True)
        low = parts["rollout_low_fraction"]
        assert np.array_equal(np.isnan(low), np.isnan(table)) and np.all((low[~np.isnan(low)] >= 0) & (low[~np.isnan(low)] <= 1))

    # CMA-ES got the peaks of its samples (generation 0 has no elites)
    assert len(told) == 1
    assert np.allclose(told[0][0], peak, equal_nan=True, atol=1e-12) and told[0][1].size == 0


def test_the_evaluation_signal_tells_the_evaluation_rollout(tmp_path, scripted):
    _, record, told = one_generation(tmp_path, "evaluation", evo={**SETTINGS["evo"], "fitness_signal": "evaluation"})
    table = expected(np.array([r in ("", "diverged") for r in record["reason"]]))
    assert np.allclose(told[0][0], np.where(record["valid"], table[:, -1], np.nan), equal_nan=True, atol=1e-12)
    assert np.allclose(np.array(record["told_fitness"], dtype=float), told[0][0], equal_nan=True)
    assert not np.allclose(told[0][0], np.array(record["peak_fitness"], dtype=float), equal_nan=True)


def test_under_evo_by_demo_the_peak_is_augmented(tmp_path, scripted):
    donor = Run.start(load_run_config(SMOKE, SETTINGS), tmp_path / "donor")
    expert = tmp_path / "expert.pt"
    donor.policy.experts[0].save(expert)
    _, record, told = one_generation(tmp_path, "demo", demo={"pretrained_expert": str(expert), "alpha": 2.0})
    peak = np.array(record["peak_fitness"], dtype=float)
    c = np.array(record["routing"])[:, 0]
    assert np.allclose(told[0][0], peak * c**2, equal_nan=True, atol=1e-12)


@pytest.mark.slow
def test_resume_gives_the_same_history_and_arrays(tmp_path):
    config = load_run_config(SMOKE, {**SETTINGS, "generations": 2})
    whole = Run.start(config, tmp_path / "whole")
    reference = whole.run()
    cut = Run.start(config, tmp_path / "cut")
    cut.step()
    cut.dir.release()  # the cut run's process ends: one run directory, one writer
    resumed = Run.resume(tmp_path / "cut").run()

    def scientific(history):
        return [{k: v for k, v in r.items() if k != "seconds"} for r in history]

    assert scientific(resumed) == scientific(reference)
    assert all("peak_fitness" in r and "rollout_fitness" in r and "mean_peak_fitness" in r for r in resumed)
    for g in (0, 1):
        a, b = whole.dir.load_generation(g), RunDirectory(tmp_path / "cut").load_generation(g)
        for key in ("rollout_fitness", "peak_fitness", "told_fitness", "fitness"):
            assert np.array_equal(a[key], b[key], equal_nan=True), key

