"""The latent path figure: population-mean latents per generation on the task's first two principal axes.

PCA is fitted per task on every design's latent of every trial of the task over the common
generations (streamed: a scatter matrix, not every latent held at once); each trial's
population mean per generation is projected on PC1/PC2, with the population's 1-sd ellipse at the
first and last generation. Three orthogonal views as in the paper: (PC1, fitness), (PC1, PC2),
(fitness, PC2), the last two sharing PC2.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Ellipse

from eco.analysis.figures.common import START_COLOR, FigureResult, common_length, new_figure, range_note, save, task_title, wrap
from eco.analysis.figures.fitness import field_phrase
from eco.analysis.load import Condition, Sweep, Trial
from eco.analysis.stats import ScatterAccumulator


@dataclasses.dataclass
class Trace:
    trial: Trial
    mean: np.ndarray
    """Population-mean latent on (PC1, PC2) per generation, shape (L, 2); NaN where unreadable."""
    cov: np.ndarray
    """Population covariance on (PC1, PC2) per generation, shape (L, 2, 2)."""
    fitness: np.ndarray
    """Population-mean fitness per generation, shape (L,)."""


@dataclasses.dataclass
class LatentPanel:
    task: str
    conditions: list[Condition]
    length: int
    range_note: str
    traces: dict[str, list[Trace]]
    explained: np.ndarray
    """Fraction of latent variance on PC1 and PC2."""
    dimension: int
    fields: set[str]


def latent_panel(sweep: Sweep, task: str, notes: list[str]) -> LatentPanel | None:
    """PCA of the task's latents and every trial's projected path; None (with a note) when there are no latents."""
    conditions = sweep.conditions_of(task)
    trials = [t for c in conditions for t in c.trials]
    length = common_length(trials)
    accumulator = ScatterAccumulator()
    widths: dict[Trial, int] = {}
    for t in trials:
        for g in range(length):
            z = t.latents(g)
            if z is None:
                continue
            if accumulator.total is not None and z.shape[1] != accumulator.total.shape[0]:
                notes.append(f"{t.name}: latents of width {z.shape[1]} differ from the task's "
                             f"{accumulator.total.shape[0]}; trial left out of the latent figure")
                widths[t] = -1
                break
            accumulator.add(z)
            widths.setdefault(t, z.shape[1])
    if accumulator.count < 3:
        notes.append(f"latent figure for {task}: fewer than three readable latents; skipped")
        return None
    mean, axes, explained = accumulator.components(2)
    traces: dict[str, list[Trace]] = {}
    for c in conditions:
        for t in c.trials:
            if widths.get(t, -1) < 0:
                continue
            m = np.full((length, 2), np.nan)
            cov = np.full((length, 2, 2), np.nan)
            for g in range(length):
                z = t.latents(g)
                if z is None:
                    continue
                p = (z - mean) @ axes.T
                m[g] = p.mean(axis=0)
                cov[g] = np.cov(p.T) if p.shape[0] > 1 else np.zeros((2, 2))
            traces.setdefault(c.name, []).append(Trace(t, m, cov, t.series("mean_fitness", length)))
    fields = set().union(*(c.fitness_fields() for c in conditions))
    return LatentPanel(task, conditions, length, range_note(trials), traces, explained, int(mean.shape[0]), fields)


def _ellipse(ax, centre, cov, color, alpha):
    if not (np.all(np.isfinite(centre)) and np.all(np.isfinite(cov))):
        return
    values, vectors = np.linalg.eigh(cov)
    values = np.sqrt(np.clip(values, 0.0, None))
    angle = np.degrees(np.arctan2(vectors[1, 1], vectors[0, 1]))
    ax.add_patch(Ellipse(centre, 2 * values[1], 2 * values[0], angle=angle, facecolor=color, edgecolor=color,
                         alpha=alpha, lw=0.8))


def plot_latent(panel: LatentPanel, colors: dict[str, str], out: Path) -> FigureResult:
    fig = new_figure(8.0, 7.2)
    grid = fig.add_gridspec(2, 2, width_ratios=(1.4, 1), height_ratios=(1, 1.4))
    ax_a = fig.add_subplot(grid[0, 0])
    ax_b = fig.add_subplot(grid[1, 0], sharex=ax_a)
    ax_c = fig.add_subplot(grid[1, 1], sharey=ax_b)
    ax_key = fig.add_subplot(grid[0, 1])
    ax_key.axis("off")
    for c in panel.conditions:
        color = colors[c.name]
        for tr in panel.traces.get(c.name, []):
            pc1, pc2, fit = tr.mean[:, 0], tr.mean[:, 1], tr.fitness
            ax_a.plot(pc1, fit, color=color, lw=1.2, alpha=0.85)
            ax_b.plot(pc1, pc2, color=color, lw=1.2, alpha=0.85)
            ax_c.plot(fit, pc2, color=color, lw=1.2, alpha=0.85)
            _ellipse(ax_b, tr.mean[0], tr.cov[0], START_COLOR, 0.10)
            _ellipse(ax_b, tr.mean[-1], tr.cov[-1], color, 0.12)
            for ax, (x, y) in ((ax_a, (pc1, fit)), (ax_b, (pc1, pc2)), (ax_c, (fit, pc2))):
                ok = np.flatnonzero(np.isfinite(x) & np.isfinite(y))
                if ok.size:
                    ax.plot(x[ok[0]], y[ok[0]], marker="^", ms=7, color=START_COLOR, mec="k", mew=0.5, ls="none")
                    ax.plot(x[ok[-1]], y[ok[-1]], marker="X", ms=8, color=color, mec="k", mew=0.6, ls="none")
    pc = [f"PC{i + 1} ({100 * r:.0f}% of variance)" for i, r in enumerate(panel.explained)]
    ax_a.set_ylabel("population-mean fitness")
    ax_a.set_title("A  fitness vs PC1", loc="left", fontweight="bold", fontsize=10)
    ax_b.set_xlabel(pc[0])
    ax_b.set_ylabel(pc[1])
    ax_b.set_title("B  PC1 vs PC2", loc="left", fontweight="bold", fontsize=10)
    ax_c.set_xlabel("population-mean fitness")
    ax_c.set_title("C  fitness vs PC2", loc="left", fontweight="bold", fontsize=10)
    ax_c.tick_params(labelleft=False)
    ax_a.tick_params(labelbottom=False)
    for ax in (ax_a, ax_b, ax_c):
        ax.grid(alpha=0.3)
    handles = [Line2D([], [], color=colors[c.name], lw=2,
                      label=wrap(f"{c.name} ({c.describe()}; n={len(panel.traces.get(c.name, []))})", 44))
               for c in panel.conditions]
    handles += [Line2D([], [], marker="^", color=START_COLOR, mec="k", ls="none", label="first generation"),
                Line2D([], [], marker="X", color="0.4", mec="k", ls="none", label="last generation"),
                Ellipse((0, 0), 1, 1, facecolor=START_COLOR, alpha=0.25, label="population 1-sd (first/last)")]
    ax_key.legend(handles=handles, loc="center", fontsize=7.5, frameon=False)
    ax_key.text(0.5, 0.02, f"{panel.range_note}\nPCA over all designs' latents (d={panel.dimension})\n"
                f"fitness: {field_phrase(panel.fields)}", transform=ax_key.transAxes, ha="center", va="bottom",
                fontsize=7, color="0.35")
    fig.suptitle(f"Evolution in latent design space: {task_title(panel.task)}", fontsize=11)
    name = f"latent_paths_{panel.task}"
    files = save(fig, out, name)
    caption = (f"{task_title(panel.task)}: population-mean latent per generation projected on the first two principal "
               f"components (PCA fitted on every design's latent of every trial of the task, d={panel.dimension}; "
               f"PC1/PC2 explain {100 * panel.explained[0]:.0f}%/{100 * panel.explained[1]:.0f}% of the variance), "
               f"one line per trial (" + ", ".join(f"{c.name} n={len(panel.traces.get(c.name, []))}"
                                                  for c in panel.conditions)
               + f"); {panel.range_note}; ellipses: the population's 1-sd ellipse at the first (green) and last "
               f"generation; fitness: population mean of the {field_phrase(panel.fields)} per generation (no CI: "
               f"each line is one trial).")
    return FigureResult(name, f"Latent design space: {task_title(panel.task)} (paper: latent path figure)", files, caption)
