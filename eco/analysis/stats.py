"""Statistics of the figures: cumulative max, bootstrap CIs over trials, two-condition tests, PCA, routing ranks.

The unit of replication is the trial (one evolutionary run): a condition's curve is the mean over
its trials, its band a bootstrap CI of that mean (``scipy.stats.bootstrap``); two conditions are
compared at a generation by the difference of their trial means with a two-sided permutation test
(independent samples: trials are exchangeable between conditions under the null) and the CI that
inverts that same test (``permutation_ci``: the shifts not rejected), so that 0 is outside the CI
exactly when p < the level. ``tost`` is the equivalence test by two one-sided permutation tests,
``detectable_difference`` the smallest difference a two-sample t test detects with a given power.
"""

from __future__ import annotations

import dataclasses
import itertools
import warnings
from math import comb

import numpy as np
from scipy import stats

__all__ = [
    "BootstrapSettings",
    "Difference",
    "ScatterAccumulator",
    "compare",
    "cumulative_max",
    "detectable_difference",
    "expert_usage",
    "holm",
    "mean_ci",
    "pairs",
    "permutation_ci",
    "permutation_p",
    "rank_sorted",
    "tost",
]


@dataclasses.dataclass(frozen=True)
class BootstrapSettings:
    """How CIs and p-values are computed (stated in every figure and in report.md)."""

    method: str = "BCa"
    """scipy.stats.bootstrap method: ``BCa``, ``percentile`` or ``basic``."""
    n_resamples: int = 9999
    """Bootstrap resamples, and permutation resamples (an exact test when fewer partitions exist)."""
    seed: int = 0
    """Seed of the resampling generator (each call starts afresh from it: results do not depend on call order)."""
    confidence: float = 0.95

    def rng(self) -> np.random.Generator:
        return np.random.default_rng(self.seed)

    def describe(self) -> str:
        return (f"{self.confidence:.0%} bootstrap CI of the mean over trials "
                f"({self.method}, {self.n_resamples} resamples, seed {self.seed})")

    def short(self) -> str:
        return f"{self.confidence:.0%} {self.method} bootstrap CI, {self.n_resamples} resamples, seed {self.seed}"


def cumulative_max(values: np.ndarray, axis: int = -1) -> np.ndarray:
    """Running maximum along ``axis``, skipping NaN (a missing generation keeps the best so far).

    Leading NaN stay NaN. Shape unchanged.
    """
    return np.fmax.accumulate(np.asarray(values, dtype=np.float64), axis=axis)


def _mean(x, axis=-1):
    """Mean along ``axis``, the same float for every order of the same values, on every machine.

    The bootstrap and permutation tests compare resampled statistics with the observed one: with
    few trials many resamples are a reordering of the observed sample (5!/5^5, about 4% of them,
    for 5 trials), equal to it in exact arithmetic. ``np.mean`` sums in an order that depends on
    the input's order and on the CPU's vector width, so those ties fell on either side of the
    observed value by one ulp, and BCa's bias correction (the fraction of resamples below it)
    changed from one machine to another. Sorting first and then adding one element at a time
    (elementwise IEEE additions, exactly rounded on any CPU) makes the ties exact everywhere.
    """
    x = np.sort(np.asarray(x, dtype=np.float64), axis=axis)
    x = np.moveaxis(x, axis, -1)
    total = np.zeros(x.shape[:-1])
    for i in range(x.shape[-1]):
        total = total + x[..., i]
    return total / x.shape[-1]


def _bootstrap(data: np.ndarray, settings: BootstrapSettings, method: str) -> tuple[np.ndarray, np.ndarray]:
    """CI of the mean of each column of ``data`` (trials, columns), all finite, trials >= 2."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # degenerate columns: handled by the caller
        res = stats.bootstrap((data,), _mean, axis=0, vectorized=True, n_resamples=settings.n_resamples,
                              confidence_level=settings.confidence, method=method, rng=settings.rng())
    return np.atleast_1d(res.confidence_interval.low), np.atleast_1d(res.confidence_interval.high)


def mean_ci(values: np.ndarray, settings: BootstrapSettings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over trials and its bootstrap CI, per column.

    ``values`` shape (trials,) or (trials, columns); NaN entries (a trial missing that column) are
    left out of that column. A column with fewer than two values has a NaN CI; one whose values
    are all equal has the CI [value, value]; where BCa is undefined (it can be with few trials)
    the percentile interval stands in. Returns ``mean, low, high``, each shape (columns,) (or
    scalars for 1-D input).
    """
    values = np.asarray(values, dtype=np.float64)
    scalar = values.ndim == 1
    data = values[:, None] if scalar else values
    columns = data.shape[1]
    finite = np.isfinite(data)
    count = finite.sum(axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.where(count > 0, np.nansum(data, axis=0) / np.maximum(count, 1), np.nan)
    low = np.full(columns, np.nan)
    high = np.full(columns, np.nan)
    spread = np.nanmax(np.where(finite, data, -np.inf), axis=0) - np.nanmin(np.where(finite, data, np.inf), axis=0)
    constant = (count >= 2) & (spread <= 1e-12 * np.maximum(1.0, np.abs(np.nan_to_num(mean))))
    low[constant] = high[constant] = mean[constant]
    todo = (count >= 2) & ~constant
    full = todo & (count == data.shape[0])
    groups = [np.flatnonzero(full)] + [np.array([j]) for j in np.flatnonzero(todo & ~full)]
    for cols in groups:
        if cols.size == 0:
            continue
        block = data[:, cols]
        if cols.size == 1:
            block = block[np.isfinite(block[:, 0])]
        lo, hi = _bootstrap(block, settings, settings.method)
        bad = ~(np.isfinite(lo) & np.isfinite(hi))
        if bad.any() and settings.method != "percentile":
            plo, phi = _bootstrap(block[:, bad], settings, "percentile")
            lo[bad], hi[bad] = plo, phi
        low[cols], high[cols] = lo, hi
    if scalar:
        return float(mean[0]), float(low[0]), float(high[0])
    return mean, low, high


def _difference(a, b, axis=-1):
    return _mean(a, axis=axis) - _mean(b, axis=axis)


class _Partitions:
    """The permutation distribution of the difference of means of ``a`` and ``b``, as a function of a shift.

    Every partition S of the pooled trials into groups of sizes n_a and n_b (all of them when there are
    at most ``settings.n_resamples``, the test is then exact; else the observed partition and
    ``n_resamples`` random ones drawn with ``settings.seed``) has, for the samples (a - d, b), the
    difference D_S(d) = D_S(0) - d c_S, c_S = k_S / n_a - (n_a - k_S) / n_b with k_S the number of a's
    trials it puts in group A (c = 1 for the observed partition only). So D_S(d) >= D_obs(d) exactly
    when d >= t_S = (D_obs(0) - D_S(0)) / (1 - c_S): the one-sided p-values are step functions of d with
    steps at the t_S, and the interval of shifts the test does not reject is two order statistics of them.
    """

    def __init__(self, a: np.ndarray, b: np.ndarray, settings: BootstrapSettings):
        a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        n_a, n_b = a.size, b.size
        n = n_a + n_b
        pooled = np.concatenate([a, b])
        self.exact = comb(n, n_a) <= settings.n_resamples
        if self.exact:
            masks = np.zeros((comb(n, n_a), n), dtype=bool)
            for row, chosen in enumerate(itertools.combinations(range(n), n_a)):
                masks[row, list(chosen)] = True  # row 0 is the observed partition
        else:
            rng = settings.rng()
            order = np.argsort(rng.random((settings.n_resamples, n)), axis=1)
            masks = np.zeros((settings.n_resamples + 1, n), dtype=bool)
            masks[0, :n_a] = True
            np.put_along_axis(masks[1:], order[:, :n_a], True, axis=1)
        k = masks[:, :n_a].sum(axis=1)
        sums = masks.astype(np.float64) @ pooled
        d0 = sums / n_a - (pooled.sum() - sums) / n_b
        c = k / n_a - (n_a - k) / n_b
        self.count = masks.shape[0]
        self.observed = float(_difference(a, b))
        self.null = d0[1:]
        with np.errstate(divide="ignore", invalid="ignore"):
            self.thresholds = np.sort((self.observed - d0[1:]) / (1.0 - c[1:]))
        self._gamma = abs(self.observed) * 100 * np.finfo(np.float64).eps  # ties, as scipy's permutation_test

    def greater(self, shift: float = 0.0) -> float:
        """One-sided p of the test of (a - shift) against b, alternative: a's mean exceeds b's by more than shift."""
        if shift == 0.0:
            hits = np.count_nonzero(self.null >= self.observed - self._gamma)
        else:
            hits = np.count_nonzero(self.thresholds <= shift)
        return (1 + hits) / self.count

    def less(self, shift: float = 0.0) -> float:
        """One-sided p, alternative: a's mean exceeds b's by less than ``shift``."""
        if shift == 0.0:
            hits = np.count_nonzero(self.null <= self.observed + self._gamma)
        else:
            hits = np.count_nonzero(self.thresholds >= shift)
        return (1 + hits) / self.count

    def two_sided(self, shift: float = 0.0) -> float:
        return min(1.0, 2.0 * min(self.greater(shift), self.less(shift)))

    def interval(self, confidence: float) -> tuple[float, float]:
        """The shifts the two-sided test at level 1 - confidence does not reject (closed interval)."""
        need = int(np.ceil((1.0 - confidence) * self.count / 2.0 - 1e-9)) - 1  # steps needed on each side
        if need <= 0:
            return -np.inf, np.inf
        t = self.thresholds
        return float(t[need - 1]), float(t[t.size - need])


def permutation_p(a: np.ndarray, b: np.ndarray, settings: BootstrapSettings, shift: float = 0.0,
                  alternative: str = "two-sided") -> float:
    """Permutation p-value of the difference of means of (a - shift) and b (``two-sided``, ``greater``, ``less``)."""
    part = _Partitions(a, b, settings)
    return {"two-sided": part.two_sided, "greater": part.greater, "less": part.less}[alternative](shift)


def permutation_ci(a: np.ndarray, b: np.ndarray, settings: BootstrapSettings,
                   confidence: float | None = None) -> tuple[float, float]:
    """CI of mean(a) - mean(b) that inverts the two-sided permutation test: every shift d for which the test
    of (a - d) against b has p >= 1 - confidence (``settings.confidence`` by default)."""
    return _Partitions(a, b, settings).interval(settings.confidence if confidence is None else confidence)


def tost(a: np.ndarray, b: np.ndarray, margin: float, settings: BootstrapSettings) -> float:
    """Equivalence p-value of |mean(a) - mean(b)| < ``margin`` by two one-sided permutation tests.

    The larger of the p of H0 "difference <= -margin" (alternative greater) and of H0 "difference >=
    margin" (alternative less): below alpha exactly when the (1 - 2 alpha) test-inversion CI lies inside
    (-margin, margin).
    """
    part = _Partitions(a, b, settings)
    return max(part.greater(-abs(margin)), part.less(abs(margin)))


def detectable_difference(sd: float, n_a: int, n_b: int, alpha: float = 0.05, power: float = 0.8) -> float:
    """The smallest true difference of means that a two-sided two-sample t test at level ``alpha`` detects
    with probability ``power``, for normal trials of standard deviation ``sd`` (noncentral t, exact under
    normality and equal variances). NaN when it cannot be computed (fewer than 2 trials a side, sd not finite)."""
    if not (np.isfinite(sd) and sd >= 0) or n_a < 2 or n_b < 2:
        return float("nan")
    if sd == 0:
        return 0.0
    from scipy.optimize import brentq

    df = n_a + n_b - 2
    se = sd * np.sqrt(1.0 / n_a + 1.0 / n_b)
    crit = stats.t.ppf(1.0 - alpha / 2.0, df)

    def shortfall(delta):
        ncp = delta / se
        return stats.nct.sf(crit, df, ncp) + stats.nct.cdf(-crit, df, ncp) - power

    high = (crit + 3.0) * se
    while shortfall(high) < 0:  # scipy's nct is NaN far out: widen the bracket only as far as needed
        high *= 1.5
    if not np.isfinite(shortfall(high)):
        return float("nan")
    return float(brentq(shortfall, 0.0, high, xtol=1e-12 * se))


def pooled_sd(a: np.ndarray, b: np.ndarray) -> float:
    """Pooled standard deviation of two samples (finite values; NaN with fewer than 3 in all)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    df = a.size + b.size - 2
    if df < 1 or a.size < 1 or b.size < 1:
        return float("nan")
    ss = ((a - a.mean()) ** 2).sum() + ((b - b.mean()) ** 2).sum()
    return float(np.sqrt(ss / df))


@dataclasses.dataclass(frozen=True)
class Difference:
    """Condition A minus condition B at one generation (trial means)."""

    a: str
    b: str
    n_a: int
    n_b: int
    mean_a: float
    mean_b: float
    difference: float
    low: float
    high: float
    """The CI that inverts the permutation test (``permutation_ci``): 0 is outside it exactly when p < 1 - confidence."""
    p_value: float
    """Two-sided permutation p-value of the difference of means (NaN with fewer than 2 trials a side)."""
    exact: bool
    """True when the permutation test enumerated every partition of the trials."""


def compare(a: np.ndarray, b: np.ndarray, settings: BootstrapSettings, names: tuple[str, str] = ("A", "B")) -> Difference:
    """Difference of means of two independent samples (trial values), its permutation p-value and the CI that
    inverts the same test."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    mean_a = float(a.mean()) if a.size else float("nan")
    mean_b = float(b.mean()) if b.size else float("nan")
    diff = mean_a - mean_b
    low = high = p = float("nan")
    exact = False
    if a.size >= 2 and b.size >= 2:
        pooled = np.concatenate([a, b])
        if np.ptp(pooled) <= 1e-12 * max(1.0, abs(pooled.mean())):
            low = high = diff
            p = 1.0
            exact = True
        else:
            part = _Partitions(a, b, settings)
            p = float(part.two_sided())
            low, high = part.interval(settings.confidence)
            exact = part.exact
    return Difference(names[0], names[1], int(a.size), int(b.size), mean_a, mean_b, diff, low, high, p, exact)


def holm(p_values: list[float]) -> list[float]:
    """Holm-Bonferroni adjusted p-values (NaN entries are left out and stay NaN)."""
    p = np.asarray(p_values, dtype=np.float64)
    out = np.full(p.shape, np.nan)
    idx = np.flatnonzero(np.isfinite(p))
    if idx.size == 0:
        return out.tolist()
    order = idx[np.argsort(p[idx], kind="stable")]
    m = order.size
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        out[i] = running
    return out.tolist()


def pairs(names: list[str], baseline: str | None) -> list[tuple[str, str]]:
    """Pairs to compare: each condition against ``baseline`` when given (and present), else every pair."""
    if baseline is not None and baseline in names:
        return [(n, baseline) for n in names if n != baseline]
    return list(itertools.combinations(names, 2))


class ScatterAccumulator:
    """PCA from streamed rows: running sum and scatter matrix in float64 (no need to hold every latent).

    ``add(rows)`` with rows shape (n, d); ``components(k)`` gives the mean (d,), the first k principal
    axes (k, d) (unit rows, each signed so that its largest-magnitude loading is positive) and the
    fraction of variance each explains.
    """

    def __init__(self):
        self.count = 0
        self.total: np.ndarray | None = None
        self.scatter: np.ndarray | None = None

    def add(self, rows: np.ndarray) -> None:
        rows = np.asarray(rows, dtype=np.float64)
        if rows.ndim != 2 or rows.shape[0] == 0:
            return
        if self.total is None:
            d = rows.shape[1]
            self.total = np.zeros(d)
            self.scatter = np.zeros((d, d))
        elif rows.shape[1] != self.total.shape[0]:
            raise ValueError(f"rows of width {rows.shape[1]}, expected {self.total.shape[0]}")
        self.count += rows.shape[0]
        self.total += rows.sum(axis=0)
        self.scatter += rows.T @ rows

    def components(self, k: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.count < 2 or self.total is None:
            raise ValueError("PCA needs at least two rows")
        mean = self.total / self.count
        cov = (self.scatter - self.count * np.outer(mean, mean)) / (self.count - 1)
        values, vectors = np.linalg.eigh(cov)
        order = np.argsort(values)[::-1]
        values, vectors = np.clip(values[order], 0.0, None), vectors[:, order]
        axes = vectors[:, :k].T.copy()
        for row in axes:
            if row[np.argmax(np.abs(row))] < 0:
                row *= -1
        total = values.sum()
        ratio = values[:k] / total if total > 0 else np.zeros(k)
        return mean, axes, ratio


def rank_sorted(routing: np.ndarray) -> np.ndarray:
    """Mean over designs of each design's routing weights sorted largest first, shape (K,).

    ``routing`` shape (n, K): rank 1 is the design's most-weighted expert, whichever index it is
    (the paper's reddish bars); one expert doing everything gives (1, 0, ..., 0), an even gate 1/K each.
    """
    routing = np.asarray(routing, dtype=np.float64)
    return np.sort(routing, axis=1)[:, ::-1].mean(axis=0)


def expert_usage(routing: np.ndarray) -> np.ndarray:
    """Mean routing weight of each expert index over designs, shape (K,) (the paper's bluish bars)."""
    return np.asarray(routing, dtype=np.float64).mean(axis=0)
