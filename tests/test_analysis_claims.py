"""eco.analysis.claims: each claim's planned test on synthetic sweeps whose truth is known, the routing
measures against closed forms, and the block in docs/reproduction.md against its regeneration."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from eco.analysis import claims
from eco.analysis.load import load_sweeps
from eco.analysis.stats import BootstrapSettings
from eco.analysis.synthetic import write_sweep

FAST = BootstrapSettings(n_resamples=999, seed=0)
ROOT = Path(__file__).resolve().parents[1]
GENERATIONS = 6


def _conditions():
    flat = lambda g: 0.3 + 0.02 * g  # noqa: E731
    high = lambda g: 0.6 + 0.05 * g  # noqa: E731
    low = lambda g: 0.2 + 0.01 * g  # noqa: E731
    up = dict(task="upright")
    return {
        # claim 1: the same distribution -> consistent
        "flat-moe4": dict(fitness_mean=flat), "flat-baseline": dict(expert_count=1, fitness_mean=flat, diversity_weight=0.0),
        # claim 2: ECo-MoE far above -> supported
        "upright-moe4": dict(up, fitness_mean=high), "upright-baseline": dict(up, expert_count=1, fitness_mean=low),
        # claim 3: the baseline far above -> not supported, opposite direction
        "potholes-moe4": dict(task="potholes", fitness_mean=low),
        "potholes-baseline": dict(task="potholes", expert_count=1, fitness_mean=high),
        # claim 4: each design's gate concentrated without the diversity loss (top-1 share up), usage still even
        "upright-moe4-nodiv": dict(up, fitness_mean=low, routing_concentration=0.05, diversity_weight=0.0),
        # claim 5: an even gate at K=2, near one-hot gates at K=8 (6 designs then cover few of the 8 experts)
        "upright-moe2": dict(up, expert_count=2, fitness_mean=low, routing_concentration=1000.0),
        "upright-moe8": dict(up, expert_count=8, fitness_mean=low, routing_concentration=0.05),
        # claim 6: the predesign condition is not above the best other (upright-moe4)
        "upright-predesign": dict(up, fitness_mean=low, demo=dict(name="quadruped-radial-8dof", predesign=True)),
        # claim 6b: every CoSteering design is a revoxelized Demo 1, the others cycle through all demos
        "upright-costeering": dict(up, fitness_mean=low, designs=("quadruped-radial-8dof",),
                                   demo=dict(name="quadruped-radial-8dof", predesign=True, pretrained_expert="shipped")),
        # claim 7: the same distribution as upright-moe4 -> not significant
        "upright-moe4-whole": dict(up, fitness_mean=high),
    }


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory):
    return write_sweep(tmp_path_factory.mktemp("claims"),
                       {k: dict(v, generations=GENERATIONS, population=6) for k, v in _conditions().items()}, seeds=5)


@pytest.fixture(scope="module")
def results(sweep_dir):
    return {r.claim.number: r for r in claims.evaluate(load_sweeps([sweep_dir]), FAST)}


@pytest.mark.slow
def test_verdicts_follow_the_constructed_truth(results):
    assert results[1].verdict == "reproduced (equivalent within the margin)"
    assert results[2].verdict == "reproduced"
    assert results[3].verdict == "not reproduced (the opposite, significant)"
    # near one-hot gates per design: top-1 share ~1, and 6 designs a generation leave the usage lumpy (fewer in use)
    assert results[4].verdict == "reproduced"
    assert results[5].verdict.startswith("reproduced")
    assert results[6].verdict == "not reproduced (the opposite, significant)"  # far below upright-moe4
    assert results[6].evidence.endswith(". PretrainOnly: not in this sweep")  # CoSteering is in it
    assert results["6b"].verdict == "reproduced", results["6b"].evidence
    # predesigned initialisations far below the randomly initialised ECo-MoE: the paper's "higher" fails
    assert results["6c"].verdict == "not reproduced (the opposite, significant)"
    assert results["6d"].verdict == "not reproduced (the opposite, significant)"
    assert results["6d"].evidence.startswith("fitness at generation 5: upright-costeering ")
    assert results[7].verdict == "inconclusive at this scale (not significant)"


def test_a_steered_condition_farther_from_the_demo_is_not_reproduced(tmp_path):
    """Claim 6b's direction: here the unsteered condition's designs are all Demo 1 and CoSteering's cycle
    through every demo, so CoSteering is significantly farther from the demo's form."""
    up = dict(task="upright", generations=3, population=4)
    root = write_sweep(tmp_path, {
        "upright-moe4": dict(up, designs=("quadruped-radial-8dof",)),
        "upright-costeering": dict(up, demo=dict(name="quadruped-radial-8dof", predesign=True, pretrained_expert="shipped")),
    }, seeds=4)
    (result,) = [r for r in claims.evaluate(load_sweeps([root]), FAST) if r.claim.number == "6b"]
    assert result.verdict == "not reproduced (the opposite, significant)", result.evidence
    assert result.evidence.startswith("the demo (quadruped-radial-8dof, 16^3): effective limb count ")


def test_one_trial_a_side_gives_no_verdict(tmp_path):
    conditions = {k: dict(v, generations=3, population=4) for k, v in _conditions().items()}
    results = claims.evaluate(load_sweeps([write_sweep(tmp_path, conditions, seeds=1)]), FAST)
    assert {r.claim.number: r.verdict for r in results} == {n: "too few trials" for n in (1, 2, 3, 4, 5, 6, "6b", "6c", "6d", 7)}


@pytest.mark.slow
def test_final_fitness_is_the_cumulative_max_of_the_recorded_population_means(sweep_dir):
    """Against the history records directly: mean of each generation's finite peak fitness, running max."""
    condition = next(c for c in load_sweeps([sweep_dir]).conditions if c.name == "upright-moe4")
    expected = []
    for trial in condition.trials:
        records = [json.loads(line) for line in (trial.path / "history.jsonl").read_text().splitlines()]
        means = [np.mean([v for v in r["peak_fitness"] if v is not None]) for r in records]
        expected.append(max(means[:GENERATIONS]))
    np.testing.assert_allclose(claims.final_fitness(condition, GENERATIONS), expected, rtol=1e-12)


@pytest.mark.parametrize("routing, in_use, top1", [
    (np.tile([1.0, 0.0, 0.0, 0.0], (5, 1)), 1.0, 1.0),  # collapsed onto expert 0
    (np.full((5, 4), 0.25), 4.0, 0.25),  # an even gate
    (np.array([[1.0, 0.0], [0.0, 1.0]]), 2.0, 1.0),  # each design one expert, the population both
    (np.array([[0.75, 0.25], [0.75, 0.25]]), float(np.exp(-(0.75 * np.log(0.75) + 0.25 * np.log(0.25)))), 0.75),
])
def test_routing_measures_closed_forms(routing, in_use, top1):
    gen = SimpleNamespace(routing=routing)
    assert claims.experts_in_use(gen) == pytest.approx(in_use, rel=1e-12)
    assert claims.top1_share(gen) == pytest.approx(top1, rel=1e-12)
    assert claims.experts_in_use(SimpleNamespace(routing=None)) is None


def test_missing_conditions_are_not_run(tmp_path):
    root = write_sweep(tmp_path, {"flat-moe4": dict(generations=3, population=4)}, seeds=2)
    verdicts = {r.claim.number: r.verdict for r in claims.evaluate(load_sweeps([root]), FAST)}
    assert set(verdicts.values()) == {"not run"}


@pytest.mark.slow
def test_the_committed_claims_block_is_what_the_committed_results_give(tmp_path):
    """``python -m eco.analysis docs/reproduction --out DIR`` runs on the committed results and its
    claims table (DIR/claims.md, also a section of DIR/report.md) is docs/reproduction.md's generated
    block: regenerate the block (``eco analysis claims docs/reproduction``) whenever results
    land."""
    from eco.analysis.__main__ import main as analysis_main

    doc, results = ROOT / "docs" / "reproduction.md", ROOT / "docs" / "reproduction"
    assert any(results.glob("*/*/seed-*/run.json")), "the committed results (docs/reproduction/*/*/seed-*) are missing"
    text = doc.read_text()
    assert claims.BEGIN in text and claims.END in text, "docs/reproduction.md has no generated claims block"
    committed = text[text.index(claims.BEGIN):text.index(claims.END) + len(claims.END)]
    out = tmp_path / "report"
    assert analysis_main([str(results), "--out", str(out), "--no-gif", "--resamples", "9999"]) == 0
    regenerated = (out / "claims.md").read_text().strip()
    assert regenerated == committed
    report = (out / "report.md").read_text()
    assert committed in report and "![fitness](fitness.png)" in report
    assert regenerated == claims.claims_markdown([results])  # the claims module alone says the same


def test_update_replaces_only_the_block_and_refuses_a_document_without_markers(tmp_path, capsys):
    root = write_sweep(tmp_path / "s", {"flat-moe4": dict(generations=3, population=4)}, seeds=2)
    doc = tmp_path / "doc.md"
    doc.write_text(f"# before\n\n{claims.BEGIN}\nold table\n{claims.END}\n\nafter\n")
    assert claims.main([str(root), "--update", str(doc)]) == 0
    text = doc.read_text()
    assert text.startswith("# before\n\n" + claims.BEGIN) and text.endswith(claims.END + "\n\nafter\n")
    assert "old table" not in text and "| 1 |" in text
    bare = tmp_path / "bare.md"
    bare.write_text("no markers here\n")
    assert claims.main([str(root), "--update", str(bare)]) == 2
    assert bare.read_text() == "no markers here\n"
    assert "has no block between" in capsys.readouterr().err


def test_smallest_p_of_the_exact_permutation_test():
    assert claims.smallest_p(2, 2) == pytest.approx(1 / 3)
    assert claims.smallest_p(3, 3) == pytest.approx(0.1)
    assert claims.smallest_p(4, 4) == pytest.approx(2 / 70)
    assert claims.smallest_p(5, 5) == pytest.approx(2 / 252)


def test_no_difference_with_too_few_trials_to_show_one_is_inconclusive(tmp_path):
    flat = lambda g: 0.3 + 0.02 * g  # noqa: E731
    root = write_sweep(tmp_path, {"flat-moe4": dict(generations=3, population=4, fitness_mean=flat),
                                  "flat-baseline": dict(generations=3, population=4, expert_count=1, fitness_mean=flat,
                                                        diversity_weight=0.0)}, seeds=3)
    (result,) = [r for r in claims.evaluate(load_sweeps([root]), FAST) if r.claim.number == 1]
    assert result.verdict == "inconclusive at this scale (3 vs 3 trials cannot reach p < 0.05)"


# ---- the bounded Upright fitness F' = d_T f_max / clip(f, f_min, f_max), recomputed from d_T and f ----------
@pytest.mark.parametrize("distance, low, expected", [
    (1.0, 0.5, 1.0),  # f >= 0.25: d_T, as the reference
    (1.0, 0.25, 1.0),  # continuous at 0.25 (the reference jumps from 4 d_T to d_T there)
    (1.0, 0.1, 2.5),  # 0.25 / 0.1: the reference's d_T / f = 10, times 0.25
    (2.0, 0.125, 4.0),  # 2 x 0.25 / 0.125
    (1.0, 0.05, 5.0),  # f_min: the cap
    (1.0, 0.0, 5.0),  # bounded below f_min (the reference's d_T / f is infinite at 0)
    (0.0, 0.01, 0.0),
    (np.nan, 0.1, np.nan), (1.0, np.nan, np.nan),  # a part missing: no fitness
])
def test_bounded_upright_fitness_hand_computed(distance, low, expected):
    value = claims.bounded_upright_fitness(distance, low)
    assert (np.isnan(value) and np.isnan(expected)) or value == pytest.approx(expected, rel=1e-15)


def test_bounded_upright_fitness_pulls_as_the_reference_between_f_min_and_025():
    f = np.linspace(0.05, 0.2499, 50)
    ratio = claims.bounded_upright_fitness(1.0, f[:, None]) / claims.bounded_upright_fitness(1.0, f[None, :])
    np.testing.assert_allclose(ratio, (1.0 / f[:, None]) / (1.0 / f[None, :]), rtol=1e-12)  # the reference's d_T / f
    assert claims.UPRIGHT_CLEARANCE == (0.05, 0.25)


def _upright_pair(low_moe, low_base, generations=4, population=4):
    same = lambda g: 0.1 + 0.02 * g  # noqa: E731  the recorded fitness: the same for both conditions
    return {"upright-moe4": dict(task="upright", fitness_mean=same, fitness_sd=0.0, low_fraction=low_moe,
                                 generations=generations, population=population),
            "upright-baseline": dict(task="upright", expert_count=1, fitness_mean=same, fitness_sd=0.0,
                                     low_fraction=low_base, diversity_weight=0.0, generations=generations,
                                     population=population)}


def test_the_bounded_upright_reading_recomputes_the_fitness_from_recorded_parts(tmp_path):
    """Both conditions record the same fitness, so the planned reading gives a difference of 0; their rollouts
    recorded f = 0.1 (ECo-MoE) and 0.3 (the baseline), so under F' every ECo-MoE rollout counts 2.5 d_T and
    every baseline rollout d_T. At the last generation (3) every valid design's rollouts have d_T = 0.16 and
    0.21 (the synthetic peak, + 0.05): peaks 2.5 x 0.21 = 0.525 and 0.21, a difference of 0.315."""
    flat = dict(fitness_mean=lambda g: 0.3, generations=4, population=4)
    root = write_sweep(tmp_path, {**_upright_pair(0.1, 0.3), "flat-moe4": flat,
                                  "flat-baseline": dict(flat, expert_count=1, diversity_weight=0.0)}, seeds=3)
    sweep = load_sweeps([root])
    by_name = {c.name: c for c in sweep.conditions}
    reading = claims.READINGS[-1]
    assert reading.refit == "upright-bounded" and claims.records_refit(by_name["upright-moe4"], 4)
    np.testing.assert_allclose(claims.reading_fitness(by_name["upright-moe4"], 4, reading), [0.525] * 3, rtol=1e-12)
    np.testing.assert_allclose(claims.reading_fitness(by_name["upright-baseline"], 4, reading), [0.21] * 3, rtol=1e-12)
    evaluation = dataclasses.replace(reading, field="fitness")  # the evaluation rollout's d_T is the recorded fitness
    np.testing.assert_allclose(claims.reading_fitness(by_name["upright-moe4"], 4, evaluation), [0.4] * 3, rtol=1e-12)
    table = {claim.number: cells for claim, cells in claims.sensitivity(sweep, FAST)}
    planned, refit = table[2][0], table[2][-1]
    assert planned[1].difference == pytest.approx(0.0, abs=1e-12)
    assert refit[0] is reading and refit[1].difference == pytest.approx(0.315, rel=1e-12)
    assert refit[2].startswith("inconclusive")  # 3 vs 3 trials cannot reach p < 0.05
    assert table[1][-1][1:3] == (None, claims.NOT_APPLICABLE)  # Flat Ground: F' does not apply
    text = claims.sensitivity_markdown(sweep, FAST)
    assert "0.315 [" in text and claims.NOT_APPLICABLE in text and claims.NOT_RECORDED in text  # (the note)


def test_the_bounded_upright_reading_is_not_recorded_for_older_trials(tmp_path):
    """Trials whose histories hold only F (runs before d_T and f were recorded apart): the cell says so, no value
    is made up, and it does not count as a reading that changes the verdict."""
    root = write_sweep(tmp_path, _upright_pair(None, None), seeds=3)
    sweep = load_sweeps([root])
    assert not claims.records_refit(sweep.conditions[0], 4)
    assert np.isnan(claims.reading_fitness(sweep.conditions[0], 4, claims.READINGS[-1])).all()
    ((claim, cells),) = claims.sensitivity(sweep, FAST)
    assert claim.number == 2 and cells[-1][1:3] == (None, claims.NOT_RECORDED)
    assert dict(claims._changes([(claim, cells)]))[claim] == []
    row = next(line for line in claims.sensitivity_markdown(sweep, FAST).splitlines() if line.startswith("| 2 |"))
    assert f"| {claims.NOT_RECORDED} | yes |" in row


def test_the_bounded_upright_reading_survives_compaction(tmp_path):
    from eco.analysis.compact import compact_sweep

    root = write_sweep(tmp_path / "full", _upright_pair(0.1, 0.3), seeds=2)
    compact_sweep(root, tmp_path / "compact")
    full, compact = load_sweeps([root]), load_sweeps([tmp_path / "compact"])
    for a, b in zip(full.conditions, compact.conditions):
        assert claims.records_refit(b, 4)
        np.testing.assert_array_equal(claims.reading_fitness(a, 4, claims.READINGS[-1]),
                                      claims.reading_fitness(b, 4, claims.READINGS[-1]))
