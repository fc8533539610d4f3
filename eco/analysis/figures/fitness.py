"""Panels D-F of the task-environments figure: cumulative max of the population-mean fitness per task."""

from __future__ import annotations

import dataclasses
import string
from pathlib import Path

import numpy as np

from eco.analysis.figures.common import (FigureResult, band, common_length, generation_axis, new_figure, range_note, save,
                                         task_title, wrap)
from eco.analysis.load import Condition, Sweep
from eco.analysis.stats import BootstrapSettings, Difference, compare, cumulative_max, holm, mean_ci, pairs


def field_phrase(fields: set[str]) -> str:
    """Which per-design fitness a figure shows."""
    if fields == {"peak_fitness"}:
        return "peak fitness"
    if fields == {"fitness"}:
        return "evaluation fitness (these runs wrote no peak_fitness)"
    return "peak fitness where the run wrote it, else evaluation fitness"


@dataclasses.dataclass
class Curve:
    values: np.ndarray
    """Per trial, shape (trials, generations)."""
    mean: np.ndarray
    low: np.ndarray
    high: np.ndarray


@dataclasses.dataclass
class TaskPanel:
    task: str
    conditions: list[Condition]
    length: int
    range_note: str
    fields: set[str]
    curves: dict[str, Curve]

    @property
    def final(self) -> dict[str, np.ndarray]:
        """Per condition, each trial's value at the last common generation."""
        return {name: c.values[:, -1] for name, c in self.curves.items()}


def cumulative_fitness(condition: Condition, length: int) -> np.ndarray:
    """Each trial's cumulative max of the population-mean fitness, shape (trials, length)."""
    return np.stack([cumulative_max(t.series("mean_fitness", length)) for t in condition.trials])


def task_panels(sweep: Sweep, settings: BootstrapSettings) -> list[TaskPanel]:
    panels = []
    for task in sweep.tasks():
        conditions = sweep.conditions_of(task)
        trials = [t for c in conditions for t in c.trials]
        length = common_length(trials)
        if length == 0:
            continue
        curves = {}
        for c in conditions:
            values = cumulative_fitness(c, length)
            mean, low, high = mean_ci(values, settings)
            curves[c.name] = Curve(values, mean, low, high)
        fields = set().union(*(c.fitness_fields() for c in conditions))
        panels.append(TaskPanel(task, conditions, length, range_note(trials), fields, curves))
    return panels


def _legend_layout(panel: TaskPanel) -> tuple[int, list[str]]:
    """Columns and wrapped labels of a panel's legend (two columns when there are many conditions)."""
    columns = 1 if len(panel.conditions) <= 4 else 2
    width = 48 if columns == 1 else 30
    # short: the name says the condition (the report's trials table describes each); the evo-by-demo variant added
    return columns, [wrap(f"{c.name}" + (f", {c.demo_variant}" if c.demo_variant else "") + f" (n={len(c.trials)})", width)
                     for c in panel.conditions]


def plot_fitness(panels: list[TaskPanel], settings: BootstrapSettings, colors: dict[str, str], out: Path,
                 name: str = "fitness") -> FigureResult:
    count = len(panels)
    layouts = [_legend_layout(p) for p in panels]
    # the legends sit in a row of their own below the panels (their x labels stay clear): its height is the
    # tallest legend's, in lines
    lines = max(-(-sum(label.count("\n") + 1 for label in labels) // columns) + 1 for columns, labels in layouts)
    legend_height = 0.19 * lines
    fig = new_figure(max(6.5, 4.2 * count + 0.4), 3.3 + legend_height)
    grid = fig.add_gridspec(2, count, height_ratios=[3.3 - 0.8, legend_height])
    axes = [fig.add_subplot(grid[0, i]) for i in range(count)]
    fields = set().union(*(p.fields for p in panels))
    letters = string.ascii_uppercase[3:]  # the paper's D, E, F
    for i, (ax, panel) in enumerate(zip(axes, panels)):
        x = np.arange(panel.length)
        columns, labels = layouts[i]
        for c, label in zip(panel.conditions, labels):
            curve = panel.curves[c.name]
            band(ax, x, curve.mean, curve.low, curve.high, colors[c.name], label)
        ax.set_title(f"{letters[i % len(letters)]}  {task_title(panel.task)}", loc="left", fontweight="bold")
        generation_axis(ax)
        if i == 0:
            ax.set_ylabel(f"cumulative max of\npopulation-mean {('peak fitness' if fields == {'peak_fitness'} else 'fitness')}")
        ax.grid(alpha=0.3)
        ax.text(0.01, 0.99, panel.range_note, transform=ax.transAxes, fontsize=7, va="top", color="0.35")
        holder = fig.add_subplot(grid[1, i])
        holder.axis("off")
        handles, names = ax.get_legend_handles_labels()
        holder.legend(handles, names, fontsize=8, loc="upper center", ncol=columns, frameon=False,
                      borderaxespad=0.0, handlelength=1.6, columnspacing=1.0)
    fig.suptitle(wrap(f"Cumulative max of the population-mean {field_phrase(fields)}", int(11 * fig.get_figwidth()))
                 + "\n" + wrap(f"mean over trials; bands: {settings.short()}", int(11 * fig.get_figwidth())), fontsize=10)
    files = save(fig, out, name)
    caption = (f"Cumulative max over generations of the population-mean {field_phrase(fields)} (valid designs; "
               f"elites included), mean over each condition's trials; shaded: {settings.describe()}. Conditions as "
               "in the trials table (experts, diversity loss, evo-by-demo variant). "
               + " ".join(f"{task_title(p.task)}: {p.range_note}, trials "
                          + ", ".join(f"{c.name} n={len(c.trials)}" for c in p.conditions) + "."
                          for p in panels))
    return FigureResult(name, "Fitness per task (paper: task environments, panels D-F)", files, caption)


def difference_rows(panel: TaskPanel, settings: BootstrapSettings, baseline: str | None) -> list[tuple[Difference, float]]:
    """Every pair of the task's conditions (or each against ``baseline``) at the last common generation,
    with the Holm-adjusted p-value over the task's comparisons."""
    names = [c.name for c in panel.conditions]
    final = panel.final
    diffs = [compare(final[a], final[b], settings, (a, b)) for a, b in pairs(names, baseline)]
    adjusted = holm([d.p_value for d in diffs])
    return list(zip(diffs, adjusted))
