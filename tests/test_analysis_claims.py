"""eco.analysis.claims: each claim's planned test on synthetic sweeps whose truth is known, the routing
measures against closed forms, and the block in docs/reproduction.md against its regeneration."""

from __future__ import annotations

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
