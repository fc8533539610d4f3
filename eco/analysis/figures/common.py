"""What every figure shares: colours per condition, the common generation range, saving PNG + SVG.

Figures are built on ``matplotlib.figure.Figure`` directly (no pyplot): no global state, no GUI
backend, whatever backend the caller has chosen.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from eco import tasks
from eco.analysis.load import Condition, Trial

#: Per-bone colours (RGB 0..1), cycled; the viewer's palette (viewer/mesh.py), so designs look alike in both.
BONE_COLORS = np.array([
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40),
    (148, 103, 189), (140, 86, 75), (227, 119, 194), (188, 189, 34),
    (23, 190, 207), (127, 127, 127),
]) / 255.0
#: Soft tissue (the viewer's colour) and its opacity in renderings.
SOFT_COLOR = np.array((250, 160, 140)) / 255.0
SOFT_ALPHA = 0.18

#: The paper's colours: ECo-MoE blue, baseline red, then the rest of tab10.
MOE_COLOR = "#1f77b4"
BASELINE_COLOR = "#d62728"
OTHER_COLORS = ["#9467bd", "#e6b400", "#2ca02c", "#ff7f0e", "#17becf", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22"]
DEMO_REFERENCE_COLOR = "#ff7f0e"
START_COLOR = "#2ca02c"

DPI = 150


@dataclasses.dataclass
class FigureResult:
    """A written figure: its files (relative to the report folder) and the caption report.md gives it."""

    name: str
    title: str
    files: list[str]
    caption: str


def condition_colors(conditions: list[Condition]) -> dict[str, str]:
    """Baseline-like (one expert) conditions red, the first mixture blue, the rest distinct colours."""
    colors: dict[str, str] = {}
    for task in dict.fromkeys(c.task for c in conditions):
        colors.update(_task_colors([c for c in conditions if c.task == task]))
    return colors


def _task_colors(conditions: list[Condition]) -> dict[str, str]:
    colors: dict[str, str] = {}
    others = iter(OTHER_COLORS * 4)
    used_blue = used_red = False
    for c in conditions:
        if c.expert_count <= 1 and not used_red and c.demo_name is None:
            colors[c.name], used_red = BASELINE_COLOR, True
        elif c.expert_count > 1 and not used_blue and c.demo_name is None:
            colors[c.name], used_blue = MOE_COLOR, True
        else:
            colors[c.name] = next(others)
    return colors


def task_title(task: str) -> str:
    """The registered task's title (``Task.title``, "Flat Ground"), or the name itself for a task
    that this eco does not know (a run directory written with a task of another version)."""
    try:
        return tasks.get(task).title
    except tasks.UnknownTaskError:
        return task


def common_length(trials: list[Trial]) -> int:
    return min((t.length for t in trials), default=0)


def range_note(trials: list[Trial]) -> str:
    """A sentence on the generation range a figure over ``trials`` uses."""
    lengths = sorted({t.length for t in trials})
    n = common_length(trials)
    if not lengths:
        return "no generations"
    if len(lengths) == 1:
        return f"generations 0-{n - 1}"
    return (f"trials have {lengths[0]}-{lengths[-1]} generations; the figure uses the common range "
            f"0-{n - 1}")


def generation_points(length: int, count: int = 4) -> list[int]:
    """``count`` generations spread over 0..length-1 (0, 1/3, 2/3, last for four), distinct."""
    if length <= 0:
        return []
    points = [int(round(i * (length - 1) / (count - 1))) for i in range(count)]
    return sorted(set(points))


def new_figure(width: float, height: float) -> Figure:
    return Figure(figsize=(width, height), layout="constrained", dpi=DPI)


def save(fig: Figure, out: Path, name: str, svg: bool = True) -> list[str]:
    """Write ``name.png`` (and ``name.svg``) under ``out``; returns the file names."""
    out.mkdir(parents=True, exist_ok=True)
    files = [f"{name}.png"]
    fig.savefig(out / files[0], dpi=DPI, facecolor="white")
    if svg:
        files.append(f"{name}.svg")
        fig.savefig(out / files[1], facecolor="white")
    return files


def band(ax, x, mean, low, high, color, label, lw=1.8):
    """A mean line with its CI as a shaded band (NaN gaps are left open)."""
    few = len(x) <= 5  # a line of one or two points is hard to see without markers
    ax.plot(x, mean, color=color, lw=lw, label=label, marker="o" if few else None, ms=3.5)
    ok = np.isfinite(low) & np.isfinite(high)
    if ok.any():
        ax.fill_between(x, np.where(ok, low, np.nan), np.where(ok, high, np.nan), color=color, alpha=0.2, lw=0)


def wrap(text: str, width: int) -> str:
    """``text`` broken into lines of at most ``width`` characters (figure titles and legend entries)."""
    import textwrap

    return "\n".join(textwrap.wrap(text, width, break_on_hyphens=False)) or text


def generation_axis(ax) -> None:
    """Label an x axis of generations, with integer ticks only."""
    from matplotlib.ticker import MaxNLocator

    ax.set_xlabel("generation")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))


def trials_phrase(conditions: list[Condition]) -> str:
    return ", ".join(f"{c.name} n={len(c.trials)}" for c in conditions)
