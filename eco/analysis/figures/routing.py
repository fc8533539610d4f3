"""Routing: rank-sorted mean routing-weight bars per condition, and per-expert usage over generations.

Only conditions with a mixture (K >= 2 from the routing arrays' width). The rank-sorted weights
(each design's weights sorted largest first, averaged over the population) do not depend on which
index an expert has, so they are averaged over trials with a bootstrap CI; the weight per expert
index is specific to one trial (indices are arbitrary between trials), so it is shown for a
representative trial.
"""

from __future__ import annotations

import string
from pathlib import Path

import matplotlib
import numpy as np

from eco.analysis.figures.common import (FigureResult, band, common_length, generation_axis, generation_points, new_figure,
                                         range_note, save, task_title, wrap)
from eco.analysis.load import Condition, Trial
from eco.analysis.stats import BootstrapSettings, cumulative_max, expert_usage, mean_ci, rank_sorted

RANK_COLOR = "#d9534f"
INDEX_COLOR = "#4a7fc1"


def routing_conditions(conditions: list[Condition]) -> list[Condition]:
    """Conditions with a mixture, ordered by expert count then name (routing vs mixture size)."""
    out = [c for c in conditions if c.expert_count >= 2]
    return sorted(out, key=lambda c: (c.task, c.expert_count, c.name))


def _routing(trial: Trial, g: int) -> np.ndarray | None:
    gen = trial.generations.get(g)
    return None if gen is None else gen.routing


def rank_matrix(condition: Condition, g: int, k: int) -> np.ndarray:
    """Rank-sorted mean routing weights of each trial at generation g, shape (trials, K); NaN rows where missing."""
    out = np.full((len(condition.trials), k), np.nan)
    for i, t in enumerate(condition.trials):
        r = _routing(t, g)
        if r is not None and r.shape[1] == k:
            out[i] = rank_sorted(r)
    return out


def representative(condition: Condition, length: int) -> Trial:
    """The trial whose final cumulative-max fitness is nearest the condition's median (ties: first seed)."""
    final = np.array([np.nan_to_num(cumulative_max(t.series("mean_fitness", length))[-1], nan=-np.inf)
                      for t in condition.trials])
    finite = final[np.isfinite(final)]
    if finite.size == 0:
        return condition.trials[0]
    median = np.median(finite)
    return condition.trials[int(np.argmin(np.where(np.isfinite(final), np.abs(final - median), np.inf)))]


def expert_letters(k: int) -> list[str]:
    return list(string.ascii_uppercase[:k])


def plot_routing_bars(conditions: list[Condition], settings: BootstrapSettings, out: Path,
                      name: str = "routing_bars") -> FigureResult:
    trials = [t for c in conditions for t in c.trials]
    length = common_length(trials)
    points = generation_points(length)
    rows, cols = len(conditions), len(points)
    fig = new_figure(2.3 * cols + 0.8, 1.95 * rows + 1.0)
    subfigs = np.atleast_1d(fig.subfigures(rows, 1))
    reps = {}
    for r, c in enumerate(conditions):
        k = c.expert_count
        rep = representative(c, length)
        reps[c.name] = rep
        axes = subfigs[r].subplots(1, cols, squeeze=False, sharey=True)[0]
        subfigs[r].suptitle(f"{c.name}: {task_title(c.task)}, {c.describe()}; n={len(c.trials)} trials, blue: {rep.seed}",
                            x=0.01, ha="left", fontsize=8.5, fontweight="bold")
        for j, g in enumerate(points):
            ax = axes[j]
            mean, low, high = mean_ci(rank_matrix(c, g, k), settings)
            x_rank = np.arange(k)
            err = np.vstack([mean - low, high - mean])
            err = np.where(np.isfinite(err), err, 0.0)
            ax.bar(x_rank, mean, color=RANK_COLOR, width=0.8, yerr=err, capsize=1.5, error_kw={"lw": 0.7})
            usage = _routing(rep, g)
            x_index = np.arange(k) + k + 1
            if usage is not None and usage.shape[1] == k:
                ax.bar(x_index, expert_usage(usage), color=INDEX_COLOR, width=0.8)
            ax.axhline(1.0 / k, color="0.5", lw=0.7, ls="--")
            ax.set_xticks(np.concatenate([x_rank, x_index]),
                          [str(i + 1) for i in range(k)] + expert_letters(k), fontsize=6 if k > 4 else 7)
            ax.set_ylim(0, 1.0)
            ax.tick_params(axis="y", labelsize=7)
            ax.set_title(f"generation {g}", fontsize=8)
            if j == 0:
                ax.set_ylabel("routing weight", fontsize=8)
    fig.suptitle("Routing weight distribution vs mixture size\n"
                 f"red: each design's weights sorted by rank (1 = largest), population mean, mean of the condition's "
                 f"trials, whiskers: {settings.short()}\nblue: mean weight per expert index (A = expert 0) in one "
                 f"representative trial; dashed: even gate 1/K; {range_note(trials)}", fontsize=8.5)
    files = save(fig, out, name)
    caption = ("Rank-sorted mean routing weights (red; each design's gate weights sorted largest first, averaged over "
               f"the population, then over the condition's trials, whiskers {settings.describe()}) and mean weight per "
               f"expert index (blue) in the representative trial (final fitness nearest the condition's median: "
               + ", ".join(f"{c.name} {reps[c.name].seed}" for c in conditions)
               + f") at generations {', '.join(map(str, points))}; {range_note(trials)}; trials "
               + ", ".join(f"{c.name} n={len(c.trials)}" for c in conditions) + ". Expert count from the routing arrays' width.")
    return FigureResult(name, "Routing weights per condition (paper: routing bars, routing vs mixture size)", files, caption)


def plot_expert_usage(conditions: list[Condition], settings: BootstrapSettings, out: Path,
                      name: str = "expert_usage") -> FigureResult:
    trials = [t for c in conditions for t in c.trials]
    length = common_length(trials)
    cols = len(conditions)
    fig = new_figure(3.2 * cols + 0.6, 5.4)
    axes = fig.subplots(2, cols, squeeze=False, sharex=True)
    x = np.arange(length)
    reps = {}
    cmap = matplotlib.colormaps["tab10"]
    shades = matplotlib.colormaps["Reds_r"]
    for j, c in enumerate(conditions):
        k = c.expert_count
        rep = representative(c, length)
        reps[c.name] = rep
        usage = np.full((length, k), np.nan)
        for g in range(length):
            r = _routing(rep, g)
            if r is not None and r.shape[1] == k:
                usage[g] = expert_usage(r)
        ax = axes[0, j]
        for e in range(k):
            ax.plot(x, usage[:, e], color=cmap(e % 10), lw=1.5, label=expert_letters(k)[e])
        ax.axhline(1.0 / k, color="0.5", lw=0.7, ls="--")
        ax.set_title(wrap(f"{c.name} ({task_title(c.task)}): {c.describe()}", 40), fontsize=8.5)
        ax.set_ylim(0, 1)
        ax.legend(fontsize=6.5, ncol=min(k, 4), loc="upper right", title=f"expert ({rep.seed})", title_fontsize=6.5)
        ax.grid(alpha=0.3)
        ax = axes[1, j]
        ranks = np.stack([np.stack([rank_matrix(c, g, k)[:, e] for g in range(length)], axis=1) for e in range(k)])
        for e in range(k):
            mean, low, high = mean_ci(ranks[e], settings)
            band(ax, x, mean, low, high, shades(0.75 * e / max(k - 1, 1)), f"rank {e + 1}", lw=1.5)
        ax.axhline(1.0 / k, color="0.5", lw=0.7, ls="--")
        ax.set_ylim(0, 1)
        generation_axis(ax)
        ax.legend(fontsize=6.5, ncol=min(k, 4), loc="upper right")
        ax.grid(alpha=0.3)
        if j == 0:
            axes[0, j].set_ylabel("mean weight per expert index\n(representative trial)", fontsize=8)
            ax.set_ylabel("rank-sorted mean weight\n(mean of trials, CI)", fontsize=8)
    fig.suptitle(wrap(f"Per-expert usage over generations; bottom: bands {settings.short()}; {range_note(trials)}",
                      int(12 * fig.get_figwidth())), fontsize=9)
    files = save(fig, out, name)
    caption = ("Top: mean routing weight of each expert index over the population per generation in the representative "
               "trial (" + ", ".join(f"{c.name} {reps[c.name].seed}" for c in conditions) + "). Bottom: rank-sorted "
               f"mean routing weights per generation, mean of the condition's trials, bands {settings.describe()}; "
               f"{range_note(trials)}; trials " + ", ".join(f"{c.name} n={len(c.trials)}" for c in conditions) + ".")
    return FigureResult(name, "Per-expert usage over generations", files, caption)
