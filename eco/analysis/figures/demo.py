"""Evo by demo: effective limb count, mass bias and fitness over generations per variant, with the demo's values.

The demo's own values come from compiling the demo design at the trials' grid and voxel size
(``compile_robot(demo_design(name, grid), voxel_size)``, then ``effective_limb_count`` /
``mass_bias_magnitude``), drawn as dashed reference lines. The mass bias is in voxels, the
paper's unit, with metres on a second axis when the trials share one voxel size. Conditions of the same task without a
demo are drawn alongside, as in the paper (ECo-MoE and the baseline).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from eco.analysis.figures.common import (DEMO_REFERENCE_COLOR, FigureResult, band, common_length, generation_axis, new_figure,
                                         range_note, save, task_title, wrap)
from eco.analysis.figures.fitness import cumulative_fitness, field_phrase
from eco.analysis.load import Condition, Sweep
from eco.analysis.stats import BootstrapSettings, mean_ci
from eco.morph.spec import design_voxel_size


@dataclasses.dataclass
class DemoGroup:
    task: str
    demo: str
    variants: list[Condition]
    others: list[Condition]

    @property
    def conditions(self) -> list[Condition]:
        return self.variants + self.others


def demo_groups(sweep: Sweep) -> list[DemoGroup]:
    groups = []
    for task in sweep.tasks():
        conditions = sweep.conditions_of(task)
        demos = sorted({c.demo_name for c in conditions if c.demo_name})
        for demo in demos:
            variants = [c for c in conditions if c.demo_name == demo]
            others = [c for c in conditions if c.demo_name is None]
            groups.append(DemoGroup(task, demo, variants, others))
    return groups


def demo_reference(demo: str, grid: int, voxel_size: float) -> tuple[float, float] | str:
    """(effective limb count, mass bias [voxels]) of the compiled demo, or the reason it cannot be had."""
    from eco.morph import compile_robot, demo_design, effective_limb_count, mass_bias_magnitude

    try:
        spec = compile_robot(demo_design(demo, grid), voxel_size)
    except Exception as err:
        return f"demo {demo!r} at {grid}^3 cannot be built ({type(err).__name__}: {err})"
    if not spec:
        return f"demo {demo!r} at {grid}^3 does not compile ({getattr(spec, 'reason', spec)})"
    return effective_limb_count(spec), mass_bias_magnitude(spec)


def plot_demo(group: DemoGroup, settings: BootstrapSettings, colors: dict[str, str], out: Path,
              notes: list[str]) -> FigureResult:
    trials = [t for c in group.conditions for t in c.trials]
    length = common_length(trials)
    x = np.arange(length)
    fig = new_figure(13.0, 4.3)
    axes = fig.subplots(1, 3)
    references = {}
    for t in group.variants[0].trials if group.variants else []:
        grid = t.grid or (t.labels(0).shape[1] if t.labels(0) is not None else None)
        voxel = t.voxel_size or (design_voxel_size(grid) if grid else None)
        if grid and voxel and (grid, voxel) not in references:
            references[(grid, voxel)] = demo_reference(group.demo, grid, voxel)
    metrics = [("effective_limb_count", "effective limb count $N_{eff}$", "E"),
               ("mass_bias", "mass-bias-vector magnitude [voxels]", "F")]
    for ax, (key, label, letter) in zip(axes[:2], metrics):
        for c in group.conditions:
            values = np.stack([t.series(key, length) for t in c.trials])
            mean, low, high = mean_ci(values, settings)
            tag = f"{c.name} ({c.demo_variant or c.describe()}; n={len(c.trials)})"
            band(ax, x, mean, low, high, colors[c.name], tag if key == "effective_limb_count" else None)
        for (grid, voxel), ref in references.items():
            if isinstance(ref, str):
                if ref not in notes:
                    notes.append(ref)
                continue
            value = ref[0] if key == "effective_limb_count" else ref[1]
            ax.axhline(value, color=DEMO_REFERENCE_COLOR, ls="--", lw=1.5,
                       label=f"the demo ({group.demo}, {grid}^3)" if key == "effective_limb_count" else None)
            lo, hi = ax.get_ylim()
            above = value < lo + 0.7 * (hi - lo)  # the label on the side of the line that has room
            ax.annotate(f"demo {value:.2f}", (1.0, value), xycoords=("axes fraction", "data"), xytext=(-3, 3 if above else -3),
                        textcoords="offset points", ha="right", va="bottom" if above else "top", fontsize=7,
                        color=DEMO_REFERENCE_COLOR)
        ax.set_title(f"{letter}  {label.split(' [')[0]}", loc="left", fontweight="bold", fontsize=10)
        ax.set_ylabel(label)
        if key == "mass_bias" and len(references) == 1:
            # voxels are the paper's unit but do not compare across grids: metres on the right
            voxel = next(iter(references))[1]
            right = ax.secondary_yaxis("right", functions=(lambda v, a=voxel: v * a, lambda m, a=voxel: m / a))
            right.set_ylabel(f"[m] (voxel {voxel * 100:g} cm)")
    ax = axes[2]
    for c in group.conditions:
        mean, low, high = mean_ci(cumulative_fitness(c, length), settings)
        band(ax, x, mean, low, high, colors[c.name], None)
    fields = set().union(*(c.fitness_fields() for c in group.conditions))
    ax.set_title("G  fitness", loc="left", fontweight="bold", fontsize=10)
    ax.set_ylabel("cumulative max of population-mean fitness")
    for ax in axes:
        generation_axis(ax)
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=min(4, len(labels)), fontsize=7.5, frameon=False)
    fig.suptitle(f"Evo by demo ({group.demo}), {task_title(group.task)}: population means per generation; "
                 f"bands: {settings.short()}\n" + wrap(f"{range_note(trials)}; fitness: {field_phrase(fields)}", 150),
                 fontsize=9.5)
    name = f"evo_by_demo_{group.task}_{group.demo}"
    files = save(fig, out, name)
    ref_text = "; ".join(f"at {g}^3: N_eff {r[0]:.2f}, mass bias {r[1]:.2f} voxels" for (g, _), r in references.items()
                         if not isinstance(r, str)) or "not available"
    caption = (f"Evo by demo with {group.demo} on {task_title(group.task)}: population-mean effective limb count (E), "
               f"mass-bias-vector magnitude (F, voxel units) over valid designs, and the cumulative max of the "
               f"population-mean {field_phrase(fields)} (G), mean over trials with {settings.describe()}; variants "
               + ", ".join(f"{c.name} = {c.demo_variant} (n={len(c.trials)})" for c in group.variants)
               + (", compared with " + ", ".join(f"{c.name} ({c.describe()}, n={len(c.trials)})" for c in group.others)
                  if group.others else "")
               + f"; {range_note(trials)}. Dashed: the demo's own values ({ref_text}).")
    return FigureResult(name, f"Evo by demo: {group.demo} on {task_title(group.task)}", files, caption)
