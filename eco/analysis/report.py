"""The report: every figure that applies to the sweep, and ``report.md`` with their captions and the numbers.

A figure that does not apply (no mixture, no demo condition, no latents) is skipped with a line in
report.md saying why; a figure that fails on the data is also reported there, by name and error,
never as a traceback. Every unreadable file the loader met is listed under "Notes".
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from eco.analysis.figures.common import FigureResult, condition_colors, task_title
from eco.analysis.figures.demo import demo_groups, plot_demo
from eco.analysis.figures.designs import pick_trial, plot_top_designs, write_rollout_gif
from eco.analysis.figures.fitness import difference_rows, field_phrase, plot_fitness, task_panels
from eco.analysis.figures.latent import latent_panel, plot_latent, plot_search_spread
from eco.analysis.figures.prior import plot_prior
from eco.analysis.figures.routing import plot_expert_usage, plot_routing_bars, routing_conditions
from eco.analysis.load import Sweep, load_sweeps
from eco.analysis.stats import BootstrapSettings

__all__ = ["Report", "write_report"]


@dataclasses.dataclass
class Report:
    out: Path
    figures: list[FigureResult]
    skipped: list[str]
    notes: list[str]
    markdown: Path
    seconds: float
    warnings: list[str] = dataclasses.field(default_factory=list)
    """Conditions whose trials come from different code (``Sweep.code_warnings``)."""


def _fmt(x: float, digits: int = 3) -> str:
    if x is None or not np.isfinite(x):
        return "n/a"
    return f"{x:.{digits}g}" if abs(x) < 1e-3 and x != 0 else f"{x:.{digits}f}"


def _p(x: float) -> str:
    if x is None or not np.isfinite(x):
        return "n/a"
    return f"{x:.2g}" if x < 0.01 else f"{x:.3f}"


class _Builder:
    def __init__(self, sweep: Sweep, out: Path, settings: BootstrapSettings, baseline: str | None, gif: bool):
        self.sweep, self.out, self.settings, self.gif = sweep, out, settings, gif
        self.baseline = baseline or sweep.baseline
        self.figures: list[FigureResult] = []
        self.skipped: list[str] = []
        self.notes: list[str] = []
        self.sections: list[str] = []
        self.colors = condition_colors(sweep.conditions)

    def attempt(self, what: str, fn):
        """Run one figure; a failure becomes a line of the report, not a traceback."""
        try:
            return fn()
        except Exception as err:  # the report must come out whatever one figure meets
            self.skipped.append(f"{what}: failed ({type(err).__name__}: {err})")
            return None

    def figure_block(self, result: FigureResult, level: str = "###") -> str:
        images = [f for f in result.files if f.endswith((".png", ".gif"))]
        others = [f for f in result.files if f not in images]
        lines = [f"{level} {result.title}", ""]
        lines += [f"![{result.name}]({f})" for f in images]
        lines += ["", f"*{result.caption}*" + (f" Also: {', '.join(f'[{f}]({f})' for f in others)}." if others else ""), ""]
        return "\n".join(lines)

    # ---- sections -----------------------------------------------------------------------------------
    def trials_section(self) -> str:
        described = any(c.sweep_description for c in self.sweep.conditions)
        lines = ["## Trials", "", "| condition | description | task | trials | generations | fitness field | status |"
                 + (" sweep.yaml says |" if described else ""),
                 "| --- | --- | --- | --- | --- | --- | --- |" + (" --- |" if described else "")]
        for c in self.sweep.conditions:
            lengths = sorted({t.length for t in c.trials})
            span = str(lengths[0]) if len(lengths) == 1 else f"{lengths[0]}-{lengths[-1]}"
            statuses = sorted({t.status.get("status", "unknown") for t in c.trials})
            fields = ", ".join(sorted(c.fitness_fields()))
            seeds = ", ".join(t.seed for t in c.trials)
            lines.append(f"| {c.name} | {c.describe()} | {task_title(c.task)} | {len(c.trials)} ({seeds}) | {span} | "
                         f"{fields} | {', '.join(statuses)} |"
                         + (f" {c.sweep_description or ''} |" if described else ""))
        return "\n".join(lines) + "\n"

    def provenance_section(self) -> str:
        """Which code made the trials (run.json's ``provenance``, ``eco.provenance``), per condition."""
        lines = ["## Code and library versions", "",
                 "From each trial's run.json (`provenance`: the eco checkout's git commit, whether its tree was "
                 "modified, a hash of the eco sources when it was, and the torch, warp and newton versions; a resumed "
                 "trial also lists what each resume ran). \"not recorded\": the run predates the record.", "",
                 "| condition | code and versions | trials |", "| --- | --- | --- |"]
        for c in self.sweep.conditions:
            for line, trials in c.code_versions().items():
                seeds = ", ".join(t.split("/", 1)[-1] for t in trials)
                lines.append(f"| {c.name} | {line} | {len(trials)} ({seeds}) |")
        warnings = self.sweep.code_warnings()
        if warnings:
            lines += ["", "**Warning: trials of one condition come from different code.**", ""] + [f"- {w}" for w in warnings]
        return "\n".join(lines) + "\n"

    def fitness_section(self) -> None:
        panels = task_panels(self.sweep, self.settings)
        if not panels:
            self.skipped.append("fitness figure: no trial has a readable generation")
            return
        result = self.attempt("fitness figure", lambda: plot_fitness(panels, self.settings, self.colors, self.out))
        text = ["## 1. Fitness", ""]
        if result:
            self.figures.append(result)
            text.append(self.figure_block(result))
        text += ["### Final values and differences between conditions", "",
                 "Each trial's value is the cumulative max of its population-mean fitness at the last common generation "
                 f"of the task. CIs of a condition's mean: {self.settings.describe()}. p: two-sided permutation test of "
                 f"the difference of means (independent samples, {self.settings.n_resamples} random partitions, seed "
                 f"{self.settings.seed}, or exact when fewer partitions exist); the CI of a difference inverts that same "
                 f"test (the shifts it does not reject at {1 - self.settings.confidence:.0%}), so it excludes 0 exactly "
                 "when p < 0.05; Holm: Holm-Bonferroni adjusted over the task's comparisons.", ""]
        text += ["| task | condition | trials | generation | fitness field | mean | 95% CI |", "| --- | --- | --- | --- | --- | --- | --- |"]
        for p in panels:
            for c in p.conditions:
                curve = p.curves[c.name]
                text.append(f"| {task_title(p.task)} | {c.name} | {len(c.trials)} | {p.length - 1} | "
                            f"{field_phrase(c.fitness_fields())} | {_fmt(curve.mean[-1])} | "
                            f"[{_fmt(curve.low[-1])}, {_fmt(curve.high[-1])}] |")
        text.append("")
        rows = []
        for p in panels:
            if len(p.conditions) < 2:
                text.append(f"{task_title(p.task)}: one condition only; no difference to test.")
                continue
            for d, holm_p in difference_rows(p, self.settings, self.baseline):
                rows.append(f"| {task_title(p.task)} | {d.a} - {d.b} | {d.n_a} vs {d.n_b} | {p.length - 1} | "
                            f"{_fmt(d.mean_a)} - {_fmt(d.mean_b)} = {_fmt(d.difference)} | [{_fmt(d.low)}, {_fmt(d.high)}] | "
                            f"{_p(d.p_value)}{' (exact)' if d.exact else ''} | {_p(holm_p)} |")
        if any(len(c.trials) < 2 for c in self.sweep.conditions):
            text.append("n/a: a CI needs at least two trials in the condition, a difference's CI and p-value at "
                        "least two trials on each side.")
            text.append("")
        if rows:
            against = f" (each against the baseline {self.baseline})" if self.baseline and any(
                self.baseline == c.name for c in self.sweep.conditions) else " (every pair within a task)"
            text += [f"Differences at the last common generation{against}:", "",
                     "| task | A - B | trials | generation | difference of means | 95% CI (test inversion) | p (permutation) | p (Holm) |",
                     "| --- | --- | --- | --- | --- | --- | --- | --- |"] + rows + [""]
        if self.baseline and not any(self.baseline == c.name for c in self.sweep.conditions):
            text.append(f"The baseline {self.baseline!r} is not a condition of this sweep: every pair is compared.")
        self.sections.append("\n".join(text))

    def latent_section(self) -> None:
        text = ["## 2. Latent design space", ""]
        any_written = False
        for task in self.sweep.tasks():
            panel = self.attempt(f"latent figure ({task})", lambda: latent_panel(self.sweep, task, self.notes))
            if panel is None:
                if not any(s.startswith(f"latent figure ({task})") for s in self.skipped):
                    self.skipped.append(f"latent figure ({task}): no readable latents")
                continue
            result = self.attempt(f"latent figure ({task})", lambda: plot_latent(panel, self.colors, self.out))
            if result:
                self.figures.append(result)
                text.append(self.figure_block(result))
                any_written = True
        spread = self.attempt("latent spread figure", lambda: plot_search_spread(self.sweep, self.settings, self.colors,
                                                                                 self.out))
        if isinstance(spread, str):
            self.skipped.append(spread)
        elif spread:
            self.figures.append(spread)
            text.append(self.figure_block(spread))
            any_written = True
        if any_written:
            self.sections.append("\n".join(text))

    def routing_section(self) -> None:
        conditions = routing_conditions(self.sweep.conditions)
        if not conditions:
            self.skipped.append("routing figures: no condition has a mixture of two or more experts (routing arrays of width >= 2)")
            return
        text = ["## 3. Routing", ""]
        for what, fn in (("routing bars", plot_routing_bars), ("expert usage", plot_expert_usage)):
            result = self.attempt(what, lambda: fn(conditions, self.settings, self.out))
            if result:
                self.figures.append(result)
                text.append(self.figure_block(result))
        self.sections.append("\n".join(text))

    def demo_section(self) -> None:
        groups = demo_groups(self.sweep)
        if not groups:
            self.skipped.append("evo-by-demo figure: no condition's config sets demo.name")
            return
        text = ["## 4. Evolution by demonstration", ""]
        prior = self.attempt("demo prior figure", lambda: plot_prior(self.sweep, self.out))
        if isinstance(prior, str):
            self.skipped.append(prior)
        elif prior:
            self.figures.append(prior)
            text.append(self.figure_block(prior))
        for group in groups:
            result = self.attempt(f"evo-by-demo figure ({group.demo}, {group.task})",
                                  lambda: plot_demo(group, self.settings, self.colors, self.out, self.notes))
            if result:
                self.figures.append(result)
                text.append(self.figure_block(result))
        self.sections.append("\n".join(text))

    def designs_section(self) -> None:
        text = ["## 5. Top designs", ""]
        any_written = False
        for task in self.sweep.tasks():
            conditions = self.sweep.conditions_of(task)
            trials = [t for c in conditions for t in c.trials]
            length = min(t.length for t in trials)
            condition, trial = pick_trial(conditions, length)
            mixture = " with a mixture of experts" if condition.expert_count >= 2 and any(
                c.expert_count < 2 for c in conditions) else ""
            chosen = (f"trial {trial.name}: the trial nearest the median final fitness of {condition.name} "
                      f"({condition.describe()}), the condition{mixture} with the highest mean final fitness on "
                      f"{task_title(task)}")
            result = self.attempt(f"top designs ({task})",
                                  lambda: plot_top_designs(trial, chosen, self.out, f"top_designs_{task}"))
            if isinstance(result, str):
                self.skipped.append(result)
            elif result:
                self.figures.append(result)
                text.append(self.figure_block(result))
                any_written = True
            if not self.gif:
                self.skipped.append(f"rollout GIF ({task}): --no-gif")
                continue
            gif = self.attempt(f"rollout GIF ({task})", lambda: write_rollout_gif(trial, self.out, f"best_rollout_{task}"))
            if isinstance(gif, str):
                self.skipped.append(gif)
            elif gif:
                file, caption = gif
                result = FigureResult(f"best_rollout_{task}", f"Best design's rollout: {task_title(task)}", [file], caption)
                self.figures.append(result)
                text.append(self.figure_block(result))
                any_written = True
        if any_written:
            self.sections.append("\n".join(text))

    def claims_section(self, roots: list[str | Path]) -> None:
        """The paper's claims (``eco.analysis.claims``) as one planned test each, when the sweep holds
        any of their conditions (configs/sweeps/repro-16.yaml's names): written into the report and
        into ``claims.md``, the block docs/reproduction.md carries."""
        from eco.analysis.claims import CLAIMS, claims_markdown

        named = {n for claim in CLAIMS for n in claim.conditions}
        if not named & {c.name for c in self.sweep.conditions}:
            return  # another sweep: the claims are not its question
        block = self.attempt("claims table", lambda: claims_markdown(roots, self.settings))
        if block is not None:  # None: attempt() reported the failure
            (self.out / "claims.md").write_text(block + "\n")
            self.sections.append("\n".join(["## 6. The paper's claims", "",
                                             "One planned test per claim (`eco analysis claims`; also in "
                                             "`claims.md`).", "", block]))

    def markdown(self, seconds: float) -> str:
        roots = ", ".join(f"`{r}`" for r in self.sweep.roots)
        head = [
            "# Sweep report", "",
            f"Sweeps: {roots}. {len(self.sweep.trials)} trials in {len(self.sweep.conditions)} conditions. "
            f"Written by `eco analysis` in {seconds:.0f} s.", "",
            f"Statistics: the unit is the trial. Curves are means over a condition's trials; bands and whiskers are "
            f"{self.settings.describe()} (scipy.stats.bootstrap; where BCa is undefined for a generation, the "
            f"percentile interval stands in; a condition with one trial has no CI). Population means are over the "
            f"designs with a finite value (valid designs, elites included). Fitness is the per-design peak_fitness "
            f"where the run wrote it, else the evaluation fitness; every table and figure says which.", "",
            self.trials_section(),
            self.provenance_section(),
        ]
        tail = []
        if self.skipped:
            tail += ["## Skipped", ""] + [f"- {s}" for s in self.skipped] + [""]
        notes = self.sweep.all_notes() + [n for n in self.notes if n not in self.sweep.all_notes()]
        if notes:
            tail += ["## Notes", ""] + [f"- {n}" for n in notes] + [""]
        return "\n".join(head + self.sections + tail)


def write_report(roots: list[str | Path], out: str | Path, settings: BootstrapSettings | None = None,
                 baseline: str | None = None, gif: bool = True) -> Report:
    """Read the sweeps under ``roots``, write every applicable figure and ``report.md`` into ``out``."""
    start = time.perf_counter()
    settings = settings or BootstrapSettings()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sweep = load_sweeps(roots)
    builder = _Builder(sweep, out, settings, baseline, gif)
    if sweep.conditions:
        builder.fitness_section()
        builder.latent_section()
        builder.routing_section()
        builder.demo_section()
        builder.designs_section()
        builder.claims_section(roots)
    else:
        builder.skipped.append("every figure: no readable trial in the given directories")
    seconds = time.perf_counter() - start
    path = out / "report.md"
    path.write_text(builder.markdown(seconds))
    return Report(out, builder.figures, builder.skipped, sweep.all_notes() + builder.notes, path, seconds,
                  sweep.code_warnings())
