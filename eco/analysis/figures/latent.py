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

from eco.analysis.figures.common import (
    START_COLOR,
    FigureResult,
    band,
    common_length,
    generation_axis,
    new_figure,
    range_note,
    save,
    task_title,
    wrap,
)
from eco.analysis.figures.fitness import field_phrase
from eco.analysis.load import Condition, Sweep, Trial
from eco.analysis.stats import BootstrapSettings, ScatterAccumulator, mean_ci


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
    # the notes go under the title, not under the legend (a tall legend covered them)
    fig.suptitle(f"Evolution in latent design space: {task_title(panel.task)}\n"
                 f"{panel.range_note}; PCA over all designs' latents (d={panel.dimension}); fitness: "
                 f"{field_phrase(panel.fields)}", fontsize=9)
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


def search_spread(sweep: Sweep, task: str) -> tuple[list[Condition], int, dict[str, np.ndarray]] | None:
    """Per condition of ``task``, each trial's CMA-ES step size sigma per generation, shape (trials, length);
    None when no trial recorded it (history ``sigma``)."""
    conditions = sweep.conditions_of(task)
    length = common_length([t for c in conditions for t in c.trials])
    values = {}
    for c in conditions:
        rows = np.array([[float(t.history.get(g, {}).get("sigma", np.nan)) if isinstance(
            t.history.get(g, {}).get("sigma"), (int, float)) else np.nan for g in range(length)] for t in c.trials])
        if np.isfinite(rows).any():
            values[c.name] = rows
    return (conditions, length, values) if values else None


def plot_search_spread(sweep: Sweep, settings: BootstrapSettings, colors: dict[str, str], out: Path,
                       name: str = "latent_spread") -> FigureResult | str:
    """The latent paths' per-generation spread as the search distribution's: CMA-ES's step size sigma per
    generation, one panel per task, mean over trials with its bootstrap band.

    The compact copies keep each generation's population-mean latent only (every design's latent at four
    generations of one trial per task), so the designs' own spread cannot be measured for most trials; sigma
    is recorded for every generation. It is in units of the initial per-dimension std (the VAE's latent std,
    or the demo prior's sigma^P): the designs' spread along latent dimension i is sigma * std0_i * sqrt(C_ii),
    C the covariance CMA-ES adapts (not recorded)."""
    panels = [(task, found) for task in sweep.tasks() if (found := search_spread(sweep, task)) is not None]
    if not panels:
        return "latent spread figure: no trial's history records CMA-ES's sigma"
    count = len(panels)
    legends = [len(found[0]) for _, found in panels]
    lines = max(-(-n // (1 if n <= 4 else 2)) for n in legends) + 1
    fig = new_figure(max(6.5, 4.2 * count + 0.4), 3.0 + 0.19 * lines)
    grid = fig.add_gridspec(2, count, height_ratios=[2.5, 0.19 * lines])
    for i, (task, (conditions, length, values)) in enumerate(panels):
        ax = fig.add_subplot(grid[0, i])
        x = np.arange(length)
        for c in conditions:
            if c.name not in values:
                continue
            mean, low, high = mean_ci(values[c.name], settings)
            label = c.name + (f", {c.demo_variant}" if c.demo_variant else "") + f" (n={len(c.trials)})"
            band(ax, x, mean, low, high, colors[c.name], label)
        ax.set_title(f"{task_title(task)}", loc="left", fontweight="bold")
        generation_axis(ax)
        if i == 0:
            ax.set_ylabel("CMA-ES step size sigma\n(units of the initial std)")
        ax.grid(alpha=0.3)
        holder = fig.add_subplot(grid[1, i])
        holder.axis("off")
        handles, labels = ax.get_legend_handles_labels()
        holder.legend(handles, labels, fontsize=8, loc="upper center", ncol=1 if len(labels) <= 4 else 2,
                      frameon=False, borderaxespad=0.0, handlelength=1.6, columnspacing=1.0)
    fig.suptitle("Spread of the latent search per generation: CMA-ES step size sigma\n"
                 f"mean over trials; bands: {settings.short()}", fontsize=10)
    files = save(fig, out, name)
    caption = ("The latent paths' per-generation spread, as the search distribution's: CMA-ES's step size sigma "
               "per generation (history `sigma`), mean over each condition's trials with "
               f"{settings.describe()}. sigma is in units of the initial per-dimension std (the VAE's latent std; "
               "for PredesignOnly and CoSteering the demo prior's sigma^P), so the "
               "designs' spread along latent dimension i is sigma std0_i sqrt(C_ii), C the adapted covariance, which "
               "the runs do not record. The compact copies keep only each generation's population-mean latent "
               "(every design's at four generations of one trial per task): the designs' measured spread, the "
               "latent figures' ellipses, needs the full run directories.")
    return FigureResult(name, "Latent search spread per generation (CMA-ES sigma)", files, caption)
