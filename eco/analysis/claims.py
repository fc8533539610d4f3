"""``eco analysis claims SWEEP_DIR... [--out FILE]``: the paper's claims, one planned test each.

The report (``eco analysis``) compares every pair of conditions of a task; a claim of the
paper is one planned comparison, so it is tested alone here, at the 5% level, without a correction
over unrelated claims (each claim's comparison is stated in its row). The conditions are those of
``configs/sweeps/repro-16.yaml`` (``CLAIMS`` names them); a claim whose conditions are not in the
given sweeps is listed as not run.

Per-trial quantities (the unit of every statistic is the trial):

- **fitness**: the cumulative max of the population-mean fitness at the last generation the compared
  conditions share, as in the report's fitness table (peak fitness where the run wrote it).
- **top-1 share**: the mean over designs of the routing weight of each design's most-weighted expert
  (the first of the paper's reddish rank-sorted bars): 1 when every design follows one expert, 1/K for
  an even gate.
- **experts in use**: exp(H(u)), H the entropy [nats] of the population's expert usage u (the mean
  routing weight of each expert index, the paper's bluish bars): K when the population spreads evenly
  over K experts, 1 when it has collapsed onto one expert index.
- **effective limb count** and **mass bias** [voxels of the run's grid]: population means, as the
  evo-by-demo figure.
- **form distance** (claim 6b): per trial, the absolute difference between the late mean of each of those
  two and the demo's own value (its design compiled at the trials' grid, as the evo-by-demo figure's
  dashed lines); the steered condition is compared with every other condition of its task, on both.

The routing and morphology quantities are averaged over the last ``LATE`` generations the compared
conditions share (the paper reads its routing figures late in evolution; one generation is noisy).

Verdicts (the rules of docs/reproduction.md, "Verdict rules"): *reproduced* (a difference in the
paper's direction with p < 0.05; for claim 1, a claim of no difference, equivalence within
``EQUIVALENCE_MARGIN`` of the comparison condition's mean by two one-sided permutation tests,
TOST p < 0.05), *not reproduced* (a significant difference against the paper; for claim 1, any
significant difference), *inconclusive at this scale* (neither), *too few trials* (a compared
condition has fewer than 2 finished trials), *not run* (a condition is missing). Differences: the
two-sided permutation test of ``eco.analysis.stats.compare`` and the CI that inverts it (so the CI
and p never disagree). Beside the planned p: the Holm-adjusted p over the directional fitness claims
(``HOLM_FAMILY``), and each two-condition claim's smallest difference detectable with 80% power
(``eco.analysis.stats.detectable_difference``, the trials' pooled SD). ``sensitivity`` redoes every
fitness claim under the readings the paper leaves open (``READINGS``), the last of which recomputes
the Upright claims' fitness as ``bounded_upright_fitness`` (the reference's pull toward clearance,
continuous and bounded) from each rollout's recorded d_T and f, where the trials recorded them.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from eco.analysis.load import Condition, Sweep, load_sweeps
from eco.analysis.stats import (
    BootstrapSettings,
    Difference,
    compare,
    cumulative_max,
    detectable_difference,
    expert_usage,
    holm,
    permutation_ci,
    pooled_sd,
    rank_sorted,
    tost,
)
from eco.morph.spec import design_voxel_size

LATE = 10
"""Generations at the end of the shared range over which routing and morphology are averaged."""
ALPHA = 0.05
POWER = 0.8
"""Power at which the smallest detectable difference is stated (two-sided, level ``ALPHA``)."""
EQUIVALENCE_MARGIN = 0.10
"""Claim 1's equivalence margin, a fraction of the comparison (second) condition's mean, fixed in advance."""
HOLM_FAMILY = (2, 3, 6, "6c", "6d", 7)
"""The directional fitness claims over which the Holm-adjusted p is given beside the planned p."""

BEGIN, END = "<!-- claims:begin (eco analysis claims) -->", "<!-- claims:end -->"
"""Markers of the generated block in docs/reproduction.md (the regeneration test compares it)."""


@dataclasses.dataclass(frozen=True)
class Claim:
    number: int | str
    text: str
    kind: str
    """``more`` (a > b), ``same`` (no difference), ``collapse`` (routing of b concentrates, a spreads),
    ``spread`` (routing vs K, descriptive), ``demo`` (a has the highest fitness of the task), ``form`` (a's
    designs are closer to its demo's form than every other condition of the task)."""
    conditions: tuple[str, ...]


CLAIMS = (
    Claim(1, "Flat Ground: ECo-MoE and the 1-expert baseline reach about the same fitness", "same",
          ("flat-moe4", "flat-baseline")),
    Claim(2, "Upright Locomotion: ECo-MoE reaches higher fitness than the baseline", "more",
          ("upright-moe4", "upright-baseline")),
    Claim(3, "Potholes: ECo-MoE reaches higher fitness than the baseline", "more",
          ("potholes-moe4", "potholes-baseline")),
    Claim(4, "Without the diversity loss the gate collapses onto fewer experts", "collapse",
          ("upright-moe4", "upright-moe4-nodiv")),
    Claim(5, "With 2, 4 and 8 experts at a matched budget, a smaller share of the experts is used as K grows", "spread",
          ("upright-moe2", "upright-moe4", "upright-moe8")),
    Claim(6, "Evo by demo (Demo 1): PredesignOnly reaches the highest Upright fitness", "demo",
          ("upright-predesign",)),
    Claim("6b", "Evo by demo (Demo 1): CoSteering moves evolution closest to the demo's form (effective limb count, "
          "mass bias)", "form", ("upright-costeering",)),
    # The paper's text on Fig. 5G: "Evo-by-demo with a predesigned initialization (CoSteering and
    # PredesignOnly) achieved significantly higher fitness than the basic, randomly initialized ECo-MoE"
    Claim("6c", "Evo by demo (Demo 1): PredesignOnly reaches higher Upright fitness than the randomly initialised ECo-MoE",
          "more", ("upright-predesign", "upright-moe4")),
    Claim("6d", "Evo by demo (Demo 1): CoSteering reaches higher Upright fitness than the randomly initialised ECo-MoE",
          "more", ("upright-costeering", "upright-moe4")),
    Claim(7, "(not the paper's) Eq. 4 as a mixture of whole-action policies: fitness against the per-joint form", "more",
          ("upright-moe4-whole", "upright-moe4")),
)


# ---- per-trial quantities ----------------------------------------------------------------------------
def final_fitness(condition: Condition, length: int) -> np.ndarray:
    """Each trial's cumulative max of the population-mean fitness at generation ``length - 1``, shape (trials,)."""
    return np.array([cumulative_max(t.series("mean_fitness", length))[length - 1] for t in condition.trials])


def _late_mean(values_of, condition: Condition, length: int) -> np.ndarray:
    """Per trial, the mean of ``values_of(generation_data)`` over the last ``LATE`` generations < ``length``."""
    out = []
    for t in condition.trials:
        values = [values_of(t.generations[g]) for g in range(max(0, length - LATE), length) if g in t.generations]
        values = [v for v in values if v is not None and np.isfinite(v)]
        out.append(float(np.mean(values)) if values else np.nan)
    return np.array(out)


def _routing(gen) -> np.ndarray | None:
    if gen.routing is None:
        return None
    r = np.asarray(gen.routing, dtype=np.float64)
    r = r[np.all(np.isfinite(r), axis=1)] if r.ndim == 2 else r[:0]
    return r if r.shape[0] else None


def top1_share(gen) -> float | None:
    r = _routing(gen)
    return None if r is None else float(rank_sorted(r)[0])


def experts_in_use(gen) -> float | None:
    r = _routing(gen)
    if r is None:
        return None
    u = expert_usage(r)
    u = u[u > 0] / u.sum()
    return float(np.exp(-(u * np.log(u)).sum()))


def _population_mean(name: str):
    def value(gen) -> float | None:
        v = getattr(gen, name)
        return float(np.nanmean(v)) if v is not None and np.any(np.isfinite(v)) else None
    return value


# ---- formatting -----------------------------------------------------------------------------------------
def _f(x: float, digits: int = 3) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def _p(p: float) -> str:
    return "n/a" if not np.isfinite(p) else ("< 0.001" if p < 0.001 else f"{p:.3f}")


def _mean_ci(values: np.ndarray, settings: BootstrapSettings) -> str:
    from eco.analysis.stats import mean_ci

    values = values[np.isfinite(values)]
    if values.size < 2:
        return f"{_f(values.mean() if values.size else np.nan)} (n={values.size})"
    mean, low, high = mean_ci(values[:, None], settings)
    return f"{_f(mean[0])} [{_f(low[0])}, {_f(high[0])}] (n={values.size})"


def _diff(d: Difference) -> str:
    return f"{_f(d.difference)} [{_f(d.low)}, {_f(d.high)}], p {_p(d.p_value)}{' (exact)' if d.exact else ''}"


def _mdd(a: np.ndarray, b: np.ndarray, reference: float | None = None) -> tuple[float, str]:
    """The smallest difference detectable at ``POWER`` (two-sided ``ALPHA``) with these trials' pooled SD."""
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    m = detectable_difference(pooled_sd(a, b), a.size, b.size, ALPHA, POWER)
    text = _f(m)
    if reference is not None and np.isfinite(m) and np.isfinite(reference) and reference != 0:
        text += f" ({abs(m / reference):.0%} of {_f(reference)})"
    return m, text


# ---- the claims ------------------------------------------------------------------------------------------
@dataclasses.dataclass
class ClaimResult:
    claim: Claim
    evidence: str
    verdict: str
    p_value: float = float("nan")
    """The planned test's two-sided p (directional fitness claims; NaN otherwise)."""
    holm: float = float("nan")
    """Holm-adjusted p over ``HOLM_FAMILY`` (NaN outside it)."""
    detectable: str = "n/a"
    """The smallest difference detectable with 80% power, as text."""
    planned: str = ""
    """The planned test's p as the table prints it when it is not ``p_value`` (claim 1: the TOST p)."""


def evaluate(sweep: Sweep, settings: BootstrapSettings) -> list[ClaimResult]:
    by_name = {c.name: c for c in sweep.conditions}
    results = []
    for claim in CLAIMS:
        missing = [n for n in claim.conditions if n not in by_name]
        if missing:
            results.append(ClaimResult(claim, f"condition(s) {', '.join(missing)} not in the sweep", "not run"))
            continue
        conditions = [by_name[n] for n in claim.conditions]
        if claim.kind in ("demo", "form"):
            conditions = sweep.conditions_of(conditions[0].task)
        length = min(t.length for c in conditions for t in c.trials)
        results.append(_evaluate_one(claim, [by_name[n] for n in claim.conditions], conditions, length, settings))
    family = [r for r in results if r.claim.number in HOLM_FAMILY and np.isfinite(r.p_value)]
    for r, adjusted in zip(family, holm([r.p_value for r in family])):
        r.holm = adjusted
        significant = r.verdict == "reproduced" or r.verdict.startswith("not reproduced (the opposite")
        if significant and adjusted >= ALPHA:
            r.verdict += f" (not after Holm over the {len(family)} directional claims)"
    return results


TOO_FEW = "too few trials"
INCONCLUSIVE = "inconclusive at this scale (not significant)"


def smallest_p(n_a: int, n_b: int) -> float:
    """The smallest two-sided p-value the exact permutation test of a difference of means can give
    with ``n_a`` and ``n_b`` trials: 2 / C(n_a + n_b, n_a) (the two most extreme partitions)."""
    import math

    return min(1.0, 2.0 / math.comb(n_a + n_b, n_a))


def _unreachable(n_a: int, n_b: int) -> str:
    return f"inconclusive at this scale ({n_a} vs {n_b} trials cannot reach p < {ALPHA})"


def _directional(toward: bool, p: float) -> str:
    """The verdict on a claimed difference: its direction as the paper's (``toward``) and its p-value."""
    if p >= ALPHA:
        return INCONCLUSIVE
    return "reproduced" if toward else "not reproduced (the opposite, significant)"


def fitness_verdict(kind: str, fa: np.ndarray, fb: np.ndarray, settings: BootstrapSettings, names: tuple[str, str],
                    few: bool = False) -> tuple[Difference, str, str]:
    """The planned test of a two-condition fitness claim (``more``: a above b; ``same``: no difference) and its
    verdict by the rules: ``(difference, verdict, extra evidence)``."""
    d = compare(fa, fb, settings, names)
    extra = ""
    n_a, n_b = int(np.isfinite(fa).sum()), int(np.isfinite(fb).sum())
    if few or not np.isfinite(d.p_value):
        return d, TOO_FEW, extra
    if kind == "same":
        margin = EQUIVALENCE_MARGIN * abs(d.mean_b)
        p_eq = tost(fa[np.isfinite(fa)], fb[np.isfinite(fb)], margin, settings)
        low, high = permutation_ci(fa[np.isfinite(fa)], fb[np.isfinite(fb)], settings, 1.0 - 2.0 * ALPHA)
        extra = (f"; equivalence margin +-{_f(margin)} ({EQUIVALENCE_MARGIN:.0%} of {names[1]}'s mean): "
                 f"{1.0 - 2.0 * ALPHA:.0%} CI [{_f(low)}, {_f(high)}], TOST p {_p(p_eq)}")
        if p_eq < ALPHA:
            return d, "reproduced (equivalent within the margin)", extra
        if d.p_value < ALPHA:
            return d, "not reproduced (significant difference)", extra
        if smallest_p(n_a, n_b) >= ALPHA:
            return d, _unreachable(n_a, n_b), extra
        return d, "inconclusive at this scale (neither equivalent within the margin nor significantly different)", extra
    if smallest_p(n_a, n_b) >= ALPHA:
        # no difference could have come out significant: neither its absence nor its sign says much
        return d, _unreachable(n_a, n_b), extra
    return d, _directional(d.difference > 0, d.p_value), extra


def _evaluate_one(claim: Claim, named: list[Condition], task_conditions: list[Condition], length: int,
                  settings: BootstrapSettings) -> ClaimResult:
    at = f"generation {length - 1}"
    few = min(len(c.trials) for c in named) < 2
    if claim.kind in ("more", "same"):
        a, b = named
        fa, fb = final_fitness(a, length), final_fitness(b, length)
        d, verdict, extra = fitness_verdict(claim.kind, fa, fb, settings, (a.name, b.name), few)
        evidence = (f"fitness at {at}: {a.name} {_mean_ci(fa, settings)}, {b.name} {_mean_ci(fb, settings)}; "
                    f"difference {_diff(d)}{extra}")
        planned = f"TOST {extra[extra.index('TOST p') + 7:]}" if "TOST p" in extra else ""
        return ClaimResult(claim, evidence, verdict, d.p_value if claim.kind == "more" else float("nan"),
                           detectable=_mdd(fa, fb, d.mean_b)[1], planned=planned)
    if claim.kind == "collapse":
        a, b = named
        parts, significant, against, detectable = [], [], [], []
        for label, fn, collapsed_when in (("top-1 share", top1_share, "higher"), ("experts in use", experts_in_use, "lower")):
            va, vb = _late_mean(fn, a, length), _late_mean(fn, b, length)
            d = compare(vb, va, settings, (b.name, a.name))
            parts.append(f"{label} (last {LATE} generations to {at}): {a.name} {_mean_ci(va, settings)}, "
                         f"{b.name} {_mean_ci(vb, settings)}; {b.name} - {a.name} {_diff(d)}")
            detectable.append(f"{label} {_mdd(vb, va)[1]}")
            toward = d.difference > 0 if collapsed_when == "higher" else d.difference < 0
            significant.append(bool(toward and np.isfinite(d.p_value) and d.p_value < ALPHA))
            against.append(bool(not toward and np.isfinite(d.p_value) and d.p_value < ALPHA))
        verdict = (TOO_FEW if few else "reproduced" if all(significant) else "partly reproduced (one measure)"
                   if any(significant) else "not reproduced (the opposite, significant)" if any(against) else INCONCLUSIVE)
        return ClaimResult(claim, "; ".join(parts), verdict, detectable="; ".join(detectable))
    if claim.kind == "spread":
        parts, fractions = [], []
        for c in named:
            k = c.expert_count
            v = _late_mean(experts_in_use, c, length)
            t1 = _late_mean(top1_share, c, length)
            fractions.append(float(np.nanmean(v)) / k if np.any(np.isfinite(v)) else np.nan)
            parts.append(f"K={k}: experts in use {_mean_ci(v, settings)} = {_f(fractions[-1], 2)} of K, "
                         f"top-1 share {_mean_ci(t1, settings)}")
        decreasing = all(np.isfinite(fractions)) and all(x > y for x, y in zip(fractions, fractions[1:]))
        verdict = (TOO_FEW if few else "reproduced (the share of experts in use falls as K grows)" if decreasing
                   else "not reproduced (the share of experts in use does not fall with K)")
        return ClaimResult(claim, f"last {LATE} generations to {at}: " + "; ".join(parts), verdict)
    if claim.kind == "demo":
        (demo,) = named
        others = [c for c in task_conditions if c.name != demo.name]
        fd = final_fitness(demo, length)
        best_other = max(others, key=lambda c: float(np.nanmean(final_fitness(c, length))))
        fo = final_fitness(best_other, length)
        d = compare(fd, fo, settings, (demo.name, best_other.name))
        limbs = _late_mean(_population_mean("effective_limb_count"), demo, length)
        bias = _late_mean(_population_mean("mass_bias"), demo, length)
        evidence = (f"fitness at {at}: {demo.name} {_mean_ci(fd, settings)}; the best other Upright condition "
                    f"{best_other.name} {_mean_ci(fo, settings)}; difference {_diff(d)}. Form of {demo.name} (last "
                    f"{LATE} generations): effective limb count {_mean_ci(limbs, settings)}, mass bias "
                    f"{_mean_ci(bias, settings)} voxels")
        absent = [v for v in ("PretrainOnly", "CoSteering") if v not in {c.demo_variant for c in task_conditions}]
        if absent:
            evidence += f". {' and '.join(absent)}: not in this sweep"
        few = few or len(best_other.trials) < 2
        _, verdict, _ = fitness_verdict("more", fd, fo, settings, (demo.name, best_other.name), few)
        if verdict == "reproduced" and absent:
            verdict = f"reproduced for PredesignOnly ({' and '.join(absent)} not run)"
        return ClaimResult(claim, evidence, verdict, d.p_value, detectable=_mdd(fd, fo, d.mean_b)[1])
    if claim.kind == "form":
        return _evaluate_form(claim, named[0], task_conditions, length, settings, few)
    raise ValueError(f"unknown claim kind {claim.kind!r}")


def _form_distances(condition: Condition, reference: tuple[float, float], length: int) -> dict[str, np.ndarray]:
    """Per trial, |late-mean effective limb count - the demo's| and |late-mean mass bias - the demo's| [voxels]."""
    return {"limb-count distance": np.abs(_late_mean(_population_mean("effective_limb_count"), condition, length) - reference[0]),
            "mass-bias distance": np.abs(_late_mean(_population_mean("mass_bias"), condition, length) - reference[1])}


def _evaluate_form(claim: Claim, steered: Condition, task_conditions: list[Condition], length: int,
                   settings: BootstrapSettings, few: bool) -> ClaimResult:
    """Claim 6b: the steered condition's designs are nearer the demo's form than those of every other condition
    of the task, on both measures (each a planned comparison of per-trial distances; all must be significant)."""
    from eco.analysis.figures.demo import demo_reference

    at = f"generation {length - 1}"
    trial = steered.trials[0]
    grid = trial.grid or 16
    voxel = trial.voxel_size or design_voxel_size(grid)
    reference = demo_reference(steered.demo_name or "", grid, voxel)
    if isinstance(reference, str):
        return ClaimResult(claim, reference, "not run")
    others = [c for c in task_conditions if c.name != steered.name]
    if not others:
        return ClaimResult(claim, f"no other {steered.task} condition to compare with", "not run")
    mine = _form_distances(steered, reference, length)
    parts = [f"the demo ({steered.demo_name}, {grid}^3): effective limb count {_f(reference[0], 2)}, mass bias "
             f"{_f(reference[1], 2)} voxels; per-trial distances from it over the last {LATE} generations to {at}: "
             f"{steered.name} ({steered.demo_variant}) " + ", ".join(f"{k} {_mean_ci(v, settings)}" for k, v in mine.items())]
    toward, against, reachable = [], [], []
    detectable: dict[str, list[float]] = {measure: [] for measure in mine}
    for other in others:
        theirs = _form_distances(other, reference, length)
        few = few or len(other.trials) < 2
        reachable.append(smallest_p(len(steered.trials), len(other.trials)) < ALPHA)
        for measure in mine:
            d = compare(theirs[measure], mine[measure], settings, (other.name, steered.name))
            parts.append(f"{other.name} - {steered.name} {measure} {_diff(d)}")
            detectable[measure].append(_mdd(theirs[measure], mine[measure])[0])
            significant = np.isfinite(d.p_value) and d.p_value < ALPHA
            toward.append(bool(significant and d.difference > 0))
            against.append(bool(significant and d.difference < 0))
    if few:
        verdict = TOO_FEW
    elif all(toward):
        verdict = "reproduced"
    elif any(against) and not any(toward):
        verdict = "not reproduced (the opposite, significant)"
    elif any(toward):
        verdict = f"partly reproduced ({sum(toward)} of {len(toward)} comparisons)"
    elif not any(reachable):
        verdict = f"inconclusive at this scale (too few trials a side to reach p < {ALPHA})"
    else:
        verdict = INCONCLUSIVE
    spans = [f"{measure} {_f(np.nanmin(v))}-{_f(np.nanmax(v))}" for measure, v in detectable.items()
             if np.any(np.isfinite(v))]
    return ClaimResult(claim, "; ".join(parts), verdict,
                       detectable=(f"over the {len(others)} comparisons: " + "; ".join(spans)) if spans else "n/a")


# ---- sensitivity to the readings the paper leaves open ----------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Reading:
    """How a trial's fitness value is read from its per-design records."""

    label: str
    invalid: str = "omit"
    """``omit``: invalid designs are left out of the population mean; ``worst``: counted as 0, the worst
    fitness (a distance)."""
    elites: str = "in"
    """``in``: the re-evaluated elites count in the population mean; ``out``: only the new samples."""
    field: str = "peak_fitness"
    """``peak_fitness`` (a design's best rollout) or ``fitness`` (the evaluation rollout's)."""
    summary: str = "cummax"
    """``cummax``: the cumulative max of the population mean at the last generation; ``late``: the mean of
    the population means of the last ``LATE`` generations."""
    refit: str | None = None
    """None: the recorded fitness; ``upright-bounded``: every rollout's fitness recomputed as
    ``bounded_upright_fitness(d_T, f)`` from the recorded ``rollout_distance`` and ``rollout_low_fraction``
    (then ``field`` picks the peak over a design's rollouts or the evaluation rollout's, as for the recorded
    fitness). Applies to Upright claims only; a trial whose records lack the two parts is not recorded."""


UPRIGHT_CLEARANCE = (0.05, 0.25)
"""(f_min, f_max) of ``bounded_upright_fitness``, fixed in advance (2026-12-25): f_max = 0.25 is the
reference's threshold, f_min = 0.05 the cap on its pull (a 5x gain at most)."""


def bounded_upright_fitness(distance, low_fraction, clearance: tuple[float, float] = UPRIGHT_CLEARANCE) -> np.ndarray:
    """An Upright fitness whose pull toward clearance matches the reference's, made continuous and bounded:
    F' = d_T f_max / clip(f, f_min, f_max), (f_min, f_max) = ``clearance`` (0.05, 0.25).

    The reference's F = d_T / f when f < 0.25 else d_T jumps by 4x at f = 0.25 and is unbounded as f -> 0.
    F' equals d_T for f >= f_max (as the reference there), is continuous at f_max (f_max / f_max = 1), and on
    [f_min, f_max] is the reference's d_T / f times the constant f_max, so its relative pull toward low f is
    the reference's there (F'(d, f1) / F'(d, f2) = f2 / f1, the same ratio, the same ranking of designs); below
    f_min it stays at 5 d_T (bounded: d_T <= F' <= d_T f_max / f_min). ``distance`` d_T [m] and
    ``low_fraction`` f [-] broadcast; NaN in either gives NaN. E.g. (d, f) = (1, 0.5) -> 1, (1, 0.25) -> 1,
    (1, 0.1) -> 2.5, (1, 0.05) -> 5, (1, 0) -> 5, (2, 0.125) -> 4."""
    f_min, f_max = clearance
    distance = np.asarray(distance, dtype=np.float64)
    low = np.asarray(low_fraction, dtype=np.float64)
    return distance * f_max / np.clip(low, f_min, f_max)


READINGS = (
    Reading("planned (invalid out, elites in, peak, cumulative max)"),
    Reading("invalid designs as 0", invalid="worst"),
    Reading("elites out", elites="out"),
    Reading("evaluation fitness", field="fitness"),
    Reading(f"mean of the last {LATE} generations", summary="late"),
    Reading(f"Upright F' = d_T {UPRIGHT_CLEARANCE[1]:g} / clip(f, {UPRIGHT_CLEARANCE[0]:g}, {UPRIGHT_CLEARANCE[1]:g})",
            refit="upright-bounded"),
)

NOT_RECORDED = "not recorded"
"""A cell whose reading needs fields the trials' records lack (``refit``: d_T and f apart)."""
NOT_APPLICABLE = "does not apply"
"""A cell whose reading does not apply to the claim (``refit`` outside Upright)."""
REFIT_FIELDS = ("rollout_distance", "rollout_low_fraction")
"""The per-rollout fields a ``refit`` reading recomputes the fitness from (``eco.rundata``, recorded since 2026-12-25)."""

UPRIGHT_REFERENCE_NOTE = (
    "Last column: an Upright fitness whose pull toward clearance matches the reference's (d_T / f below f = 0.25), "
    f"made continuous and bounded, F' = d_T {UPRIGHT_CLEARANCE[1]:g} / clip(f, {UPRIGHT_CLEARANCE[0]:g}, "
    f"{UPRIGHT_CLEARANCE[1]:g}) (f the rollout's mean low-voxel fraction; F' = d_T at f >= 0.25, at most 5 d_T), "
    "recomputed for every rollout from its recorded d_T and f, then read as planned; "
    f"\"{NOT_RECORDED}\" where the trials' histories hold only F = d_T c / (f + c) (runs before 2026-12-25 "
    f"did not record d_T and f apart), \"{NOT_APPLICABLE}\" outside Upright.")


def _record_array(record: dict, key: str, n: int | None = None) -> np.ndarray | None:
    value = record.get(key)
    if not isinstance(value, list):
        return None
    try:
        arr = np.array([np.nan if v is None else v for v in value], dtype=np.float64)
    except (TypeError, ValueError):
        return None
    return arr if arr.ndim == 1 and (n is None or arr.shape[0] == n) else None


def _record_table(record: dict, key: str) -> np.ndarray | None:
    """A (n, rollouts) list-of-lists field of a history record as float64 (None as NaN); None when absent or ragged."""
    value = record.get(key)
    if not isinstance(value, list) or not all(isinstance(row, list) for row in value):
        return None
    try:
        arr = np.array([[np.nan if v is None else v for v in row] for row in value], dtype=np.float64)
    except (TypeError, ValueError):
        return None
    return arr if arr.ndim == 2 else None


def refit_rollouts(record: dict, refit: str) -> np.ndarray | None:
    """Every rollout's fitness recomputed under ``refit`` from a history record, shape (n, rollouts), NaN where
    a part is missing (the design was not simulated or froze); None when the record lacks the parts."""
    if refit != "upright-bounded":
        raise ValueError(f"unknown refit {refit!r}")
    distance, low = (_record_table(record, key) for key in REFIT_FIELDS)
    if distance is None or low is None or distance.shape != low.shape:
        return None
    return bounded_upright_fitness(distance, low)


def _refit_field(record: dict, reading: Reading) -> np.ndarray | None:
    """The reading's per-design field (n,) from the recomputed rollout fitnesses: the peak over a valid design's
    finite rollouts (``peak_fitness``, as ``eco.evo.peak_fitness``) or the evaluation (last) rollout's."""
    table = refit_rollouts(record, reading.refit)
    if table is None or table.shape[1] == 0:
        return None
    if reading.field == "fitness":
        return table[:, -1]
    finite = np.isfinite(table)
    return np.where(finite.any(axis=1), np.where(finite, table, -np.inf).max(axis=1), np.nan)


def records_refit(condition: Condition, length: int) -> bool:
    """Whether every trial's records of generations < ``length`` hold the parts a ``refit`` reading needs."""
    return all(all(isinstance(t.history.get(g, {}).get(key), list) for g in range(length) for key in REFIT_FIELDS)
               for t in condition.trials)


def reading_fitness(condition: Condition, length: int, reading: Reading) -> np.ndarray:
    """Each trial's fitness value under ``reading`` at generation ``length - 1``, shape (trials,), from the
    history records (NaN for a trial whose records lack the reading's field)."""
    out = []
    for trial in condition.trials:
        means = np.full(length, np.nan)
        for g in range(length):
            record = trial.history.get(g)
            if record is None:
                continue
            f = _record_array(record, reading.field) if reading.refit is None else _refit_field(record, reading)
            if f is None:
                continue
            valid = _record_array(record, "valid", f.size)
            valid = np.isfinite(f) if valid is None else valid.astype(bool) & np.isfinite(f)
            f = np.where(valid, f, 0.0 if reading.invalid == "worst" else np.nan)
            if reading.elites == "out":
                elite = _record_array(record, "is_elite", f.size)
                if elite is not None:
                    f = f[~elite.astype(bool)]
            if np.any(np.isfinite(f)):
                means[g] = float(np.nanmean(f))
        if reading.summary == "late":
            late = means[max(0, length - LATE):]
            out.append(float(np.nanmean(late)) if np.any(np.isfinite(late)) else np.nan)
        else:
            out.append(float(cumulative_max(means)[length - 1]))
    return np.array(out)


_SHORT = {"reproduced": "reproduced", "not reproduced (the opposite, significant)": "opposite (significant)",
          "not reproduced (significant difference)": "not reproduced (different)", TOO_FEW: "too few"}


def _short_verdict(verdict: str) -> str:
    if verdict.startswith("reproduced (equivalent"):
        return "reproduced (equivalent)"
    return _SHORT.get(verdict, "inconclusive" if verdict.startswith("inconclusive") else verdict)


def sensitivity(sweep: Sweep, settings: BootstrapSettings) -> list[tuple[Claim, list[tuple[Reading, Difference | None, str, str]]]]:
    """Every fitness claim's planned test under each of ``READINGS``: per claim, (reading, difference,
    verdict, what the equivalence test adds) in ``READINGS``' order (the first is the planned reading).
    A ``refit`` reading (the bounded Upright fitness) outside Upright gives (reading, None, ``NOT_APPLICABLE``,
    ""), and where a compared condition's trials lack d_T and f apart (``records_refit``) (reading, None,
    ``NOT_RECORDED``, ""): no value is made up for them."""
    by_name = {c.name: c for c in sweep.conditions}
    out = []
    for claim in CLAIMS:
        if claim.kind not in ("more", "same", "demo") or any(n not in by_name for n in claim.conditions):
            continue
        named = [by_name[n] for n in claim.conditions]
        task_conditions = sweep.conditions_of(named[0].task) if claim.kind == "demo" else named
        length = min(t.length for c in task_conditions for t in c.trials)
        rows = []
        for reading in READINGS:
            if reading.refit is not None:
                skip = (NOT_APPLICABLE if any(c.task != "upright" for c in task_conditions)
                        else NOT_RECORDED if not all(records_refit(c, length) for c in task_conditions) else None)
                if skip is not None:
                    rows.append((reading, None, skip, ""))
                    continue
            if claim.kind == "demo":
                values = {c.name: reading_fitness(c, length, reading) for c in task_conditions}
                others = [c for c in task_conditions if c.name != named[0].name]
                best = max(others, key=lambda c: float(np.nanmean(values[c.name])))
                pair, kind = (named[0], best), "more"
            else:
                pair, kind = tuple(named), claim.kind
                values = {c.name: reading_fitness(c, length, reading) for c in pair}
            few = min(len(c.trials) for c in pair) < 2
            d, verdict, extra = fitness_verdict(kind, values[pair[0].name], values[pair[1].name], settings,
                                                (pair[0].name, pair[1].name), few)
            rows.append((reading, d, verdict, extra))
        out.append((claim, rows))
    return out


def _changes(table) -> list[tuple[Claim, list[str]]]:
    """Per claim of a ``sensitivity`` table, the readings (as "label -> short verdict") that change its verdict."""
    out = []
    for claim, cells in table:
        verdicts = [_short_verdict(v) for _, _, v, _ in cells]
        out.append((claim, [f"{reading.label} -> {v}" for (reading, d, _, _), v in zip(cells[1:], verdicts[1:])
                            if d is not None and v != verdicts[0]]))  # a reading without a value changes nothing
    return out


def sensitivity_markdown(sweep: Sweep, settings: BootstrapSettings, table=None) -> str:
    """The sensitivity table (markdown) of ``sensitivity(sweep, settings)`` (or of ``table``, its result)."""
    table = sensitivity(sweep, settings) if table is None else table
    if not table:
        return ""
    head = ["### Sensitivity to the readings the paper leaves open", "",
            "Each fitness claim's planned test (the same rules) with one reading changed at a time: invalid designs "
            "counted as 0 (the worst fitness) instead of left out of the population mean; the re-evaluated elites "
            "left out; the evaluation rollout's fitness instead of the peak over a design's rollouts; the mean of the "
            f"last {LATE} generations' population means instead of the cumulative max at the last generation; "
            "the Upright fitness recomputed as F' (below). Cells: "
            "difference [95% CI], two-sided permutation p (claim 1 also TOST p), short verdict; claim 6: against the "
            "best other Upright condition under that reading. Survives: every reading gives the planned verdict (no "
            "Holm correction here; a reading without a value changes nothing). " + UPRIGHT_REFERENCE_NOTE, "",
            "| claim | " + " | ".join(r.label for r in READINGS) + " | survives |",
            "| --- | " + " | ".join("---" for _ in READINGS) + " | --- |"]
    rows = []
    for claim, cells in table:
        texts = []
        for _reading, d, verdict, extra in cells:
            if d is None:
                texts.append(verdict)
                continue
            cell = f"{_f(d.difference)} [{_f(d.low)}, {_f(d.high)}], p {_p(d.p_value)}"
            if "TOST p" in extra:
                cell += ", TOST " + extra[extra.index("TOST p") + 5:]
            if claim.kind == "demo":
                cell += f" vs {d.b}"
            texts.append(f"{cell}: {_short_verdict(verdict)}")
        changed = dict(_changes([(claim, cells)]))[claim]
        survives = "yes" if not changed else "no: " + ", ".join(changed)
        rows.append(f"| {claim.number} | " + " | ".join(texts) + f" | {survives} |")
    tail = ["", "Claims 4, 5 and 6b measure routing and form, not fitness: these readings do not apply to them."]
    return "\n".join(head + rows + tail + [""])


def _code_line(sweep: Sweep) -> str:
    """Which code made the trials, in one line (run.json's ``provenance``)."""
    versions: dict[str, int] = {}
    for c in sweep.conditions:
        for line, trials in c.code_versions().items():
            versions[line] = versions.get(line, 0) + len(trials)
    text = "Code and library versions of the trials: " + "; ".join(
        f"{line} ({n} trial{'s' if n != 1 else ''})" for line, n in versions.items()) + "."
    warnings = sweep.code_warnings()
    if warnings:
        text += f" **Warning**: {len(warnings)} condition(s) mix code versions (the report lists them)."
    return text


def claims_markdown(roots: list[str | Path], settings: BootstrapSettings | None = None) -> str:
    """The generated block of docs/reproduction.md, markers included."""
    settings = settings or BootstrapSettings()
    sweep = load_sweeps(roots)
    results = evaluate(sweep, settings)
    table = sensitivity(sweep, settings)
    robust = {claim.number: changed for claim, changed in _changes(table)}
    rows = [f"| {r.claim.number} | {r.claim.text} | {r.evidence} | "
            f"{_p(r.p_value) if np.isfinite(r.p_value) else r.planned or '-'} | "
            f"{_p(r.holm) if np.isfinite(r.holm) else '-'} | {r.detectable} | **{r.verdict}**"
            + ("" if r.claim.number not in robust else "; survives every reading" if not robust[r.claim.number]
               else "; changes under: " + ", ".join(robust[r.claim.number])) + " |" for r in results]
    trials = sum(len(c.trials) for c in sweep.conditions)
    head = [BEGIN, "",
            f"{trials} trials in {len(sweep.conditions)} conditions; values: mean over trials with the "
            f"{settings.short()} (descriptive); differences: [the {settings.confidence:.0%} CI that inverts the "
            f"permutation test], p: two-sided permutation test; level {ALPHA}. Planned p: the planned test's "
            f"(claim 1: its TOST p); Holm p: adjusted over the directional fitness claims "
            f"{', '.join(str(n) for n in HOLM_FAMILY)}. Detectable: the smallest difference a two-sided {ALPHA:.0%} "
            f"test detects with {POWER:.0%} power at these trial counts and the trials' pooled SD (noncentral t), as "
            "a share of the comparison condition's mean.", "",
            _code_line(sweep), "",
            "| claim | the paper says | evidence | planned p | Holm p | detectable (80% power) | verdict |",
            "| --- | --- | --- | --- | --- | --- | --- |"]
    return "\n".join(head + rows + ["", sensitivity_markdown(sweep, settings, table), END])


def main(argv: list[str] | None = None) -> int:
    from eco import cli

    parser = cli.parser("analysis claims", "The paper's claims, one planned test each: the markdown block of docs/reproduction.md.")
    parser.add_argument("sweeps", nargs="+", help="sweep directories (full or compact copies)")
    parser.add_argument("--out", help="write the block here (default: print it)")
    parser.add_argument("--update", metavar="DOC", help="replace the block between the markers in DOC "
                        "(e.g. docs/reproduction.md) in place")
    args = parser.parse_args(argv)
    for root in args.sweeps:
        if not Path(root).is_dir():
            return cli.fail("analysis claims", f"{root} is not a directory")
    text = claims_markdown(args.sweeps)
    if args.update:
        doc = Path(args.update)
        old = doc.read_text() if doc.is_file() else ""
        if BEGIN not in old or END not in old[old.find(BEGIN):]:
            return cli.fail("analysis claims", f"{doc} has no block between {BEGIN} and {END}; "
                            "add the two marker lines where the table belongs")
        start, end = old.index(BEGIN), old.index(END, old.index(BEGIN)) + len(END)
        tmp = doc.with_name(doc.name + ".tmp")
        tmp.write_text(old[:start] + text + old[end:])
        tmp.replace(doc)  # atomic: a failed write leaves the document as it was
        print(f"updated the claims block of {doc}")
    if args.out:
        Path(args.out).write_text(text + "\n")
    elif not args.update:
        print(text)
    return 0
