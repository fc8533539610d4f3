"""``eco analysis pretrain SWEEP_DIR [--out REPORT.md] [--copy-to DIR]``: the values a pretraining sweep selects.

A pretraining sweep (``program: pretrain``: ``configs/sweeps/pretrain-rewards.yaml``, the paper's
Table 4, and ``pretrain-ppo.yaml``, its Table 5) writes ``DIR/<condition>/seed-<k>/`` run
directories of ``python -m eco.run.pretrain``. Each trial keeps the expert of its best validation
(``Pretraining``: upright for ``validation.min_upright_fraction`` of the steps first, then the
higher return); this module reads those kept validations back and applies the paper's selection
(Appx. B: "validation return and stability", sustained forward motion without falls):

- a condition is **stable** when the kept expert of every seed stays upright for the config's
  ``validation.min_upright_fraction`` of its validation steps;
- the **score** is the kept validation's ``move`` term (the forward-progress term, weight 1 in every
  condition) when the conditions' reward weights differ, since their returns then weigh the other
  terms differently and cannot be compared; else the kept validation return (``--by`` overrides);
- the selected condition is the stable one of the highest mean score over seeds; when none is
  stable, the one of the highest mean score, marked so.

Every file that cannot be read becomes a note, never an exception (a sweep may still be running).
Per trial it reports the kept validation (iteration, return, move term, COM displacement [m],
upright fraction), the last validation, and the CPU seconds so far.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import yaml

from eco.analysis.compact import _copy
from eco.analysis.load import _seed_key
from eco.files import strip_digest
from eco.run.rundir import CONFIG_FILE, HISTORY_FILE, RunDirectory
from eco.rundata import IterationRecord

__all__ = ["PretrainTrial", "Selection", "compact_pretrain_sweep", "load_pretrain_sweep", "main", "select", "selection_markdown"]

#: The file the gait warm start writes (``eco.run.pretrain.trainer.WARM_START_FILE``); its
#: validation competes for the kept expert as iteration 0.
WARM_START_FILE = "warm_start.json"
#: Where a pretraining run keeps a copy of each iteration's history line (``eco.run.pretrain.trainer.RECORDS_FOLDER``).
RECORDS_FOLDER = "records"
#: What a compact copy of a pretraining trial keeps (``compact_pretrain_sweep``): its config,
#: history, warm start, kept expert's sidecar and status, not the weights or checkpoints.
TRIAL_FILES = (CONFIG_FILE, HISTORY_FILE, WARM_START_FILE, "expert.json", "run.json")
#: The sweep-level files a compact copy keeps.
SWEEP_FILES = ("sweep.yaml", "status.json")
SCORES = ("move", "return")


@dataclasses.dataclass
class PretrainTrial:
    """One pretraining run's validations, as read back from its run directory."""

    condition: str
    seed: str
    config: dict[str, Any]
    #: (iteration, validation summary) of every validation, in order; iteration 0 is the warm start's
    validations: list[tuple[int, dict[str, Any]]]
    iterations_done: int
    cpu_seconds: float | None

    @property
    def planned_iterations(self) -> int | None:
        return self.config.get("iterations")

    @property
    def min_upright_fraction(self) -> float:
        return float((self.config.get("validation") or {}).get("min_upright_fraction", 0.0))

    @property
    def kept(self) -> tuple[int, dict[str, Any]] | None:
        """The validation whose expert the run keeps (the last one marked ``kept``), if any."""
        marked = [(i, v) for i, v in self.validations if v.get("kept")]
        return marked[-1] if marked else None

    @property
    def last(self) -> tuple[int, dict[str, Any]] | None:
        return self.validations[-1] if self.validations else None

    def score(self, by: str) -> float | None:
        """The kept validation's move term (``by='move'``) or return (``'return'``); None if nothing is kept."""
        kept = self.kept
        if kept is None:
            return None
        v = kept[1]
        value = (v.get("terms") or {}).get("move") if by == "move" else v.get("episode_return")
        return None if value is None else float(value)

    def upright(self) -> bool:
        kept = self.kept
        return kept is not None and float(kept[1].get("upright_fraction", 0.0)) >= self.min_upright_fraction


def _read_trial(path: Path, condition: str, seed: str, notes: list[str]) -> PretrainTrial | None:
    try:
        config = yaml.safe_load((path / CONFIG_FILE).read_text()) or {}
    except (OSError, yaml.YAMLError) as err:
        notes.append(f"{condition}/{seed}: {CONFIG_FILE} unreadable ({type(err).__name__}); trial left out")
        return None
    validations: list[tuple[int, dict[str, Any]]] = []
    warm = path / WARM_START_FILE
    if warm.exists():
        try:
            record = json.loads(warm.read_text())
            if not isinstance(record, dict) or strip_digest(record) is False:
                raise ValueError("not the JSON object the warm start wrote (damaged)")
            if isinstance(record.get("validation"), dict):
                validations.append((0, record["validation"]))
        except (OSError, ValueError) as err:
            notes.append(f"{condition}/{seed}: {WARM_START_FILE} unreadable ({type(err).__name__}); its validation is left out")
    done, cpu = 0, None
    intact, damaged = RunDirectory(path).scan_history()
    for n, _ in damaged:
        notes.append(f"{condition}/{seed}: {HISTORY_FILE} line {n} is not JSON or not a history record; skipped")
    for record in (IterationRecord.from_dict(line) for _, _, line in intact):
        done = max(done, int(record.get("iteration", 0)))  # an older line may lack a field: get, not the attribute
        cpu = record.get("cpu_seconds", cpu)
        if isinstance(record.get("validation"), dict):
            validations.append((int(record.iteration), record.get("validation")))
    # what the run says it did: run.json's iterations_done (at its finish), the copies of its records
    said = RunDirectory(path).read_status().get("iterations_done")
    copies = len(list((path / RECORDS_FOLDER).glob("iteration_*.json")))
    expected = max(said if isinstance(said, int) and not isinstance(said, bool) else 0, copies)
    if len(intact) < expected:
        notes.append(f"{condition}/{seed}: {HISTORY_FILE} holds {len(intact)} intact record(s) of the {expected} "
                     f"iterations the run wrote (cut off or damaged; a resume rebuilds them from {RECORDS_FOLDER}/)")
    return PretrainTrial(condition, seed, config, validations, done, cpu)


def load_pretrain_sweep(root: str | Path) -> tuple[list[PretrainTrial], list[str]]:
    """Every ``root/<condition>/seed-<k>/`` pretraining trial (or ``root`` itself, one run directory)
    in condition, then seed order, and notes on what could not be read."""
    root = Path(root)
    notes: list[str] = []
    if (root / CONFIG_FILE).exists():
        trial = _read_trial(root, root.name, "seed-?", notes)
        return ([trial] if trial else []), notes
    trials = []
    for condition in sorted(p for p in root.iterdir() if p.is_dir() and p.name not in ("logs", "report")):
        for seed in sorted((p for p in condition.glob("seed-*") if p.is_dir()), key=lambda p: _seed_key(p.name)):
            trial = _read_trial(seed, condition.name, seed.name, notes)
            if trial is not None:
                trials.append(trial)
    return trials, notes


def compact_pretrain_sweep(root: str | Path, dest: str | Path) -> int:
    """Copy the small files of every trial of the pretraining sweep ``root`` (``TRIAL_FILES``,
    ``SWEEP_FILES``) to ``dest``, laid out as ``root`` is, so that ``load_pretrain_sweep(dest)``
    reads it as the sweep; returns the bytes copied. Refuses a ``dest`` inside ``root``."""
    root, dest = Path(root).resolve(), Path(dest).resolve()
    if dest == root or root in dest.parents:
        raise ValueError(f"the copy {dest} must lie outside the sweep {root}")
    copied = 0
    sources = [root / name for name in SWEEP_FILES]
    for trial in sorted(root.glob(f"*/seed-*/{CONFIG_FILE}")):
        sources += [trial.parent / name for name in TRIAL_FILES]
    for source in sources:
        if source.is_file():
            _copy(source, dest / source.relative_to(root))
            copied += source.stat().st_size
    return copied


def _weights(trial: PretrainTrial) -> tuple:
    reward = trial.config.get("reward") or {}
    return tuple(sorted((k, v) for k, v in reward.items()))


@dataclasses.dataclass
class ConditionSummary:
    """A condition's kept validations over its seeds (means over the seeds that kept an expert)."""

    name: str
    trials: list[PretrainTrial]
    score: float | None
    scores: list[float | None]
    stable: bool
    com_forward: float | None
    upright_fraction: float | None


@dataclasses.dataclass
class Selection:
    """The summaries, best first, and the selected condition (None when no trial kept an expert)."""

    by: str
    conditions: list[ConditionSummary]
    selected: str | None
    selected_stable: bool
    notes: list[str]


def _mean(values: list[float | None]) -> float | None:
    kept = [v for v in values if v is not None and math.isfinite(v)]
    return sum(kept) / len(kept) if kept else None


def select(trials: list[PretrainTrial], by: str | None = None, notes: list[str] | None = None) -> Selection:
    """The paper's selection (module docstring) over ``trials``; ``by`` None: ``move`` when the
    conditions' reward weights differ, else ``return``."""
    if by is not None and by not in SCORES:
        raise ValueError(f"by must be one of {SCORES}, not {by!r}")
    if by is None:
        by = "move" if len({_weights(t) for t in trials}) > 1 else "return"
    groups: dict[str, list[PretrainTrial]] = {}
    for t in trials:
        groups.setdefault(t.condition, []).append(t)
    summaries = []
    for name, group in groups.items():
        scores = [t.score(by) for t in group]
        kept = [t.kept[1] for t in group if t.kept is not None]
        summaries.append(ConditionSummary(
            name=name, trials=group, score=_mean(scores), scores=scores,
            stable=all(t.upright() for t in group),
            com_forward=_mean([v.get("com_forward") for v in kept]),
            upright_fraction=_mean([v.get("upright_fraction") for v in kept])))
    # stable first, then the higher mean score; a condition without a score last
    summaries.sort(key=lambda s: (not s.stable, s.score is None, -(s.score or 0.0), s.name))
    scored = [s for s in summaries if s.score is not None]
    selected = scored[0] if scored else None
    return Selection(by=by, conditions=summaries, selected=selected.name if selected else None,
                     selected_stable=bool(selected and selected.stable), notes=list(notes or []))


def _number(value: float | None, form: str = "{:.3f}") -> str:
    return "–" if value is None else form.format(value)


def selection_markdown(selection: Selection, title: str) -> str:
    """The selection as a markdown section: the rule, the pick, a row per condition (best first)."""
    by = "the kept validation's move term" if selection.by == "move" else "the kept validation return"
    lines = [f"## {title}", ""]
    if selection.selected is None:
        lines.append("No trial has kept an expert yet.")
    else:
        stable = "" if selection.selected_stable else (" No condition is stable (every seed's kept expert upright "
                                                      "for the config's min_upright_fraction), so this pick is not upright.")
        lines.append(f"Selected: **{selection.selected}** (the highest mean of {by} over seeds among the stable "
                     f"conditions).{stable}")
    lines += ["", "| condition | stable | score (mean) | per seed | COM forward [m] | upright | kept at iteration | "
              "last validation return | iterations | CPU-min |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for s in selection.conditions:
        per_seed = ", ".join(_number(v) for v in s.scores)
        kept_at = ", ".join(str(t.kept[0]) if t.kept else "–" for t in s.trials)
        last = ", ".join(_number(t.last[1].get("episode_return")) if t.last else "–" for t in s.trials)
        done = ", ".join(f"{t.iterations_done}/{t.planned_iterations}" for t in s.trials)
        cpu = _mean([None if t.cpu_seconds is None else t.cpu_seconds / 60.0 for t in s.trials])
        lines.append(f"| {s.name} | {'yes' if s.stable else 'no'} | {_number(s.score)} | {per_seed} | "
                     f"{_number(s.com_forward)} | {_number(s.upright_fraction, '{:.0%}')} | {kept_at} | {last} | "
                     f"{done} | {_number(cpu, '{:.1f}')} |")
    if selection.notes:
        lines += ["", "Notes:", *[f"- {n}" for n in selection.notes]]
    return "\n".join(lines) + "\n"


def selection_json(selection: Selection) -> dict[str, Any]:
    """The selection as plain data (what ``--json`` writes)."""
    return {
        "by": selection.by, "selected": selection.selected, "selected_stable": selection.selected_stable,
        "conditions": [{
            "name": s.name, "stable": s.stable, "score": s.score, "scores": s.scores, "com_forward": s.com_forward,
            "upright_fraction": s.upright_fraction,
            "trials": [{"seed": t.seed, "kept_iteration": t.kept[0] if t.kept else None,
                        "kept": t.kept[1] if t.kept else None, "iterations_done": t.iterations_done,
                        "planned_iterations": t.planned_iterations, "cpu_seconds": t.cpu_seconds,
                        "validation_returns": [[i, v.get("episode_return")] for i, v in t.validations]}
                       for t in s.trials]} for s in selection.conditions],
        "notes": selection.notes,
    }


def main(argv: list[str] | None = None) -> int:
    from eco import cli

    parser = cli.parser("analysis pretrain", "The values a pretraining sweep (program: pretrain) selects, "
                                             "by the paper's rule (Appx. B): a markdown table, best first.")
    parser.add_argument("sweep", metavar="SWEEP_DIR", help="a pretraining sweep directory (or one run directory)")
    parser.add_argument("--out", metavar="REPORT.md", default=None, help="write the table here (None: print it)")
    parser.add_argument("--json", metavar="FILE", default=None, help="also write the selection as JSON")
    parser.add_argument("--by", choices=SCORES, default=None,
                        help="score: move (the move term) or return (None: move when reward weights differ)")
    parser.add_argument("--title", default=None, help="the section title (None: the sweep directory's name)")
    parser.add_argument("--copy-to", metavar="DIR", default=None,
                        help="also copy the trials' small files (config, history, warm start, sidecars; no weights) to DIR")
    args = parser.parse_args(argv)
    root = Path(args.sweep)
    if not root.is_dir():
        return cli.fail("analysis pretrain", f"{root} is not a directory; give a pretraining sweep directory")
    trials, notes = load_pretrain_sweep(root)
    if not trials:
        return cli.fail("analysis pretrain", f"{root} holds no pretraining trial (<condition>/seed-<k>/{CONFIG_FILE}); "
                                             "run eco sweep on a program: pretrain sweep file first")
    selection = select(trials, args.by, notes)
    text = selection_markdown(selection, args.title or root.resolve().name)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text)
        print(f"wrote {args.out}: selected {selection.selected}")
    else:
        print(text, end="")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(selection_json(selection), indent=1) + "\n")
    if args.copy_to:
        try:
            copied = compact_pretrain_sweep(root, args.copy_to)
        except ValueError as err:
            return cli.fail("analysis pretrain", f"--copy-to: {err}")
        print(f"copied {copied / 2**20:.2f} MiB of {len(trials)} trial(s) to {args.copy_to}")
    return 0
