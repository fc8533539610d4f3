"""eco.analysis.stats' test-inversion CI, equivalence test and detectable difference, and the readings of
eco.analysis.claims' sensitivity table, against closed forms, brute force and hand-computed values."""

from __future__ import annotations

import itertools
from types import SimpleNamespace

import numpy as np
import pytest
from scipy import stats as sps

from eco.analysis import claims
from eco.analysis.stats import BootstrapSettings, compare, detectable_difference, holm, permutation_ci, permutation_p, pooled_sd, tost

SETTINGS = BootstrapSettings()


def _brute_p(a, b, shift=0.0, alternative="two-sided"):
    """Every partition of (a - shift, b), directly: the fraction at least as extreme as the observed difference."""
    x = np.concatenate([np.asarray(a, float) - shift, b])
    n_a = len(a)
    observed = x[:n_a].mean() - x[n_a:].mean()
    null = []
    for chosen in itertools.combinations(range(x.size), n_a):
        mask = np.zeros(x.size, bool)
        mask[list(chosen)] = True
        null.append(x[mask].mean() - x[~mask].mean())
    null = np.array(null)
    tol = 1e-12 * max(1.0, abs(observed))
    greater, less = np.mean(null >= observed - tol), np.mean(null <= observed + tol)
    return {"greater": greater, "less": less, "two-sided": min(1.0, 2 * min(greater, less))}[alternative]


def test_the_permutation_p_is_scipys_exact_test():
    rng = np.random.default_rng(3)
    for _ in range(5):
        a, b = rng.normal(0.5, 0.1, 5), rng.normal(0.6, 0.1, 5)
        scipy_p = sps.permutation_test((a, b), lambda x, y, axis: x.mean(axis) - y.mean(axis), vectorized=True,
                                       permutation_type="independent", n_resamples=9999).pvalue
        d = compare(a, b, SETTINGS)
        assert d.exact and d.p_value == pytest.approx(scipy_p, abs=1e-12)
        assert d.p_value == pytest.approx(_brute_p(a, b), abs=1e-12)


def test_the_ci_is_the_set_of_shifts_the_same_test_does_not_reject():
    """One rule: a shift is inside the 95% CI exactly when the permutation test of (a - shift, b) gives p >= 0.05
    (brute force on a grid, endpoints excluded), so 0 is outside the CI exactly when p < 0.05."""
    rng = np.random.default_rng(4)
    for _ in range(3):
        a, b = rng.normal(0.0, 1.0, 4), rng.normal(1.0, 1.0, 5)
        low, high = permutation_ci(a, b, SETTINGS)
        assert low < a.mean() - b.mean() < high
        for shift in np.linspace(low - 1.0, high + 1.0, 41):
            if min(abs(shift - low), abs(shift - high)) < 1e-9:
                continue
            assert (low <= shift <= high) == (_brute_p(a, b, shift) >= 0.05), shift
    for seed in range(40):  # CI and p never disagree
        r = np.random.default_rng(seed)
        d = compare(r.normal(0, 1, 5), r.normal(r.uniform(0, 2.5), 1, 5), SETTINGS)
        assert (d.low > 0 or d.high < 0) == (d.p_value < 0.05)


def test_the_ci_of_a_pure_shift_is_exact_at_its_known_endpoints():
    """a = b + 10 with b = (0, 1, 2), a and b each 3 trials: 20 partitions; the 95% CI needs 1 + m >= 0.5 of one
    partition on each side, so it is unbounded (m = 0); at 50% confidence (m = 4 steps) it is finite and centred."""
    b = np.array([0.0, 1.0, 2.0])
    a = b + 10.0
    assert permutation_ci(a, b, SETTINGS) == (-np.inf, np.inf)
    low, high = permutation_ci(a, b, SETTINGS, confidence=0.5)
    assert low < 10.0 < high and (10.0 - low) == pytest.approx(high - 10.0)


def test_tost_hand_made_pairs():
    same = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    # a margin wider than the data's spread: only the observed partition is as extreme, 1 / C(10, 5)
    assert tost(same, same, 10.0, SETTINGS) == pytest.approx(1 / 252)
    # no margin: equivalence can never be shown (each one-sided p is at least 1/2 for identical samples)
    assert tost(same, same, 0.0, SETTINGS) >= 0.5
    # 3 vs 3: the smallest one-sided p is 1/20 = 0.05, never below the level
    assert tost(same[:3], same[:3], 100.0, SETTINGS) == pytest.approx(1 / 20)
    # against brute force: the larger of the two one-sided p-values at -margin and +margin
    rng = np.random.default_rng(5)
    a, b = rng.normal(0.0, 1.0, 5), rng.normal(0.3, 1.0, 4)
    for margin in (0.5, 1.0, 2.0):
        expected = max(_brute_p(a, b, -margin, "greater"), _brute_p(a, b, margin, "less"))
        assert tost(a, b, margin, SETTINGS) == pytest.approx(expected, abs=1e-12)
        # TOST p < 0.05 exactly when the 90% test-inversion CI is inside the margin
        low, high = permutation_ci(a, b, SETTINGS, confidence=0.9)
        assert (tost(a, b, margin, SETTINGS) < 0.05) == (-margin < low and high < margin)
    assert permutation_p(a, b, SETTINGS, 1.0, "less") == pytest.approx(_brute_p(a, b, 1.0, "less"))


def test_holm_on_known_p_values():
    # sorted 0.005, 0.01, 0.03, 0.04: x4, x3, x2, x1 = 0.02, 0.03, 0.06, 0.04 -> running max 0.02, 0.03, 0.06, 0.06
    np.testing.assert_allclose(holm([0.01, 0.04, 0.03, 0.005]), [0.03, 0.06, 0.06, 0.02])
    np.testing.assert_allclose(holm([0.5, 0.9]), [1.0, 1.0])


def test_detectable_difference_known_answers():
    # 5 vs 5, two-sided 5%, 80% power: d = 2.024 (G*Power's value for the two-sample t test)
    assert detectable_difference(1.0, 5, 5) == pytest.approx(2.0244, abs=1e-4)
    assert detectable_difference(0.1, 5, 5) == pytest.approx(0.20244, abs=1e-5)  # linear in the SD
    # large samples: the normal approximation (z_0.975 + z_0.8) sd sqrt(2 / n)
    n = 20000
    z = sps.norm.ppf(0.975) + sps.norm.ppf(0.8)
    assert detectable_difference(1.0, n, n) == pytest.approx(z * np.sqrt(2 / n), rel=1e-3)
    # at that difference the t test's power is 0.8 (its definition), by the noncentral t directly
    delta, se = detectable_difference(1.0, 6, 4), np.sqrt(1 / 6 + 1 / 4)
    crit = sps.t.ppf(0.975, 8)
    assert sps.nct.sf(crit, 8, delta / se) + sps.nct.cdf(-crit, 8, delta / se) == pytest.approx(0.8, abs=1e-9)
    assert np.isnan(detectable_difference(1.0, 1, 5)) and detectable_difference(0.0, 5, 5) == 0.0
    assert pooled_sd(np.array([1.0, 3.0]), np.array([2.0, 4.0, 6.0])) == pytest.approx(np.sqrt((2 + 8) / 3))


def _hand_condition():
    """Two generations of four designs; design 3 is a re-evaluated elite, one design a generation invalid."""
    history = {
        0: {"peak_fitness": [1.0, 2.0, None, 4.0], "fitness": [0.5, 1.0, None, 3.0],
            "valid": [True, True, False, True], "is_elite": [False, False, False, True]},
        1: {"peak_fitness": [3.0, None, 1.0, 1.0], "fitness": [2.0, None, 1.0, 0.0],
            "valid": [True, False, True, True], "is_elite": [False, False, False, True]},
    }
    return SimpleNamespace(trials=[SimpleNamespace(history=history)])


@pytest.mark.parametrize("reading, expected", [
    (claims.READINGS[0], 7 / 3),  # max(mean(1, 2, 4), mean(3, 1, 1))
    (claims.READINGS[1], 7 / 4),  # invalid as 0: max((1 + 2 + 0 + 4) / 4, (3 + 0 + 1 + 1) / 4)
    (claims.READINGS[2], 2.0),  # elites out: max(mean(1, 2), mean(3, 1))
    (claims.READINGS[3], 1.5),  # evaluation fitness: max(mean(0.5, 1, 3), mean(2, 1, 0))
    (claims.READINGS[4], 2.0),  # mean of the last 10 (here both) generations: mean(7/3, 5/3)
])
def test_readings_hand_computed(reading, expected):
    assert claims.reading_fitness(_hand_condition(), 2, reading)[0] == pytest.approx(expected, rel=1e-12)


def test_the_planned_reading_is_the_claims_table_value(tmp_path):
    from eco.analysis.load import load_sweeps
    from eco.analysis.synthetic import write_sweep

    root = write_sweep(tmp_path, {"flat-moe4": dict(generations=4, population=6)}, seeds=3)
    (condition,) = load_sweeps([root]).conditions
    np.testing.assert_allclose(claims.reading_fitness(condition, 4, claims.READINGS[0]),
                               claims.final_fitness(condition, 4), rtol=1e-12)


def test_search_spread_reads_sigma_per_generation(tmp_path):
    """The latent-spread figure's data: each trial's recorded CMA-ES sigma per generation; none recorded, a line."""
    import dataclasses

    from eco.analysis.figures.latent import plot_search_spread, search_spread
    from eco.analysis.load import load_sweeps
    from eco.analysis.synthetic import write_sweep
    from eco.rundata import GenerationRecord

    root = write_sweep(tmp_path / "s", {"flat-moe4": dict(generations=3, population=4)}, seeds=2)
    paths = [root / "flat-moe4" / f"seed-{seed}" / "history.jsonl" for seed in (0, 1)]
    records = [[GenerationRecord.from_json_line(line) for line in path.read_text().splitlines()] for path in paths]
    for path, rows in zip(paths, records):  # lines without sigma (an older eco's)
        path.write_text("".join(dataclasses.replace(r, absent=r.absent | {"sigma"}).to_json_line() + "\n" for r in rows))
    assert isinstance(plot_search_spread(load_sweeps([root]), BootstrapSettings(n_resamples=199), {}, tmp_path), str)
    for seed, (path, rows) in enumerate(zip(paths, records)):
        path.write_text("".join(dataclasses.replace(r, sigma=1.0 + 0.1 * r.generation + seed).to_json_line() + "\n"
                                for r in rows))
    _, length, values = search_spread(load_sweeps([root]), "flat")
    assert length == 3
    np.testing.assert_allclose(values["flat-moe4"], [[1.0, 1.1, 1.2], [2.0, 2.1, 2.2]])
