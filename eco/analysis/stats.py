"""Statistics of the figures: cumulative max, bootstrap CIs over trials, two-condition tests, PCA, routing ranks.

The unit of replication is the trial (one evolutionary run): a condition's curve is the mean over
its trials, its band a bootstrap CI of that mean (``scipy.stats.bootstrap``); two conditions are
compared at a generation by the difference of their trial means, with a bootstrap CI of the
difference and a two-sided permutation test (``scipy.stats.permutation_test``, independent
samples: trials are exchangeable between conditions under the null).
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
    "expert_usage",
    "holm",
    "mean_ci",
    "pairs",
    "rank_sorted",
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
    p_value: float
    """Two-sided permutation p-value of the difference of means (NaN with fewer than 2 trials a side)."""
    exact: bool
    """True when the permutation test enumerated every partition of the trials."""


def compare(a: np.ndarray, b: np.ndarray, settings: BootstrapSettings, names: tuple[str, str] = ("A", "B")) -> Difference:
    """Difference of means of two independent samples (trial values), its bootstrap CI and permutation p-value."""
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
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ci = stats.bootstrap((a, b), _difference, vectorized=True, n_resamples=settings.n_resamples,
                                     confidence_level=settings.confidence, method=settings.method,
                                     rng=settings.rng()).confidence_interval
                low, high = float(ci.low), float(ci.high)
                if not (np.isfinite(low) and np.isfinite(high)):
                    ci = stats.bootstrap((a, b), _difference, vectorized=True, n_resamples=settings.n_resamples,
                                         confidence_level=settings.confidence, method="percentile",
                                         rng=settings.rng()).confidence_interval
                    low, high = float(ci.low), float(ci.high)
                test = stats.permutation_test((a, b), _difference, permutation_type="independent", vectorized=True,
                                              alternative="two-sided", n_resamples=settings.n_resamples,
                                              rng=settings.rng())
            p = float(test.pvalue)
            exact = comb(a.size + b.size, a.size) <= settings.n_resamples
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
