"""``eco analysis compact SWEEP_DIR --out DIR``: a compact copy of a sweep to commit.

The copy is a sweep directory that ``eco analysis DIR`` reads as it reads the original,
with the same tables and fitness, routing and morphology figures, at a few hundred kB per trial
instead of megabytes (no checkpoints, no TensorBoard, no per-design latents or label grids).

Copied as they are: ``sweep.yaml``, each ``<condition>/condition.yaml`` and each trial's
``config.yaml`` and ``run.json``; ``history.jsonl`` goes in gzipped (``history.jsonl.gz``, which the
analysis reads as it reads the plain file: the per-epoch PPO records make it ~7 kB a generation).
``status.json`` rows are merged by (condition, seed) into those an earlier copy left in ``--out``, so
that a sweep run across machines or sessions (each run directory compacted where it ran, e.g.
``eco sweep ... --skip-finished-in docs/reproduction/repro-16`` for the rest) accumulates
in one committed copy; an ``--out`` holding another sweep's copy (a different ``sweep.yaml``) is
refused. Each ``generations/gen_*.npz`` is
rewritten (compressed) with every per-design array the analysis reads that the history record does
not hold exactly (the loader reads fitness, validity and routing from the record when the file lacks
them; effective limb count, mass bias and joint count stay in the file), and:

- ``latents``: the population mean only, shape (1, d), float32 — so the latent figure's per-trial
  mean paths are exact, while its PCA axes are those of the means and the ellipses collapse
  (the full run directories give the exact figure). Exception: the generations the top-designs
  figure shows, in the trial it shows (per task, chosen as ``eco.analysis.report`` chooses it), keep
  every design's latent (the genotype bars).
- ``labels``: zero (empty) grids, shape (n, G, G, G) uint8, which compress to almost nothing,
  except the top ``TOP`` designs of those figure generations and the design of the rollout the GIF
  shows.

``rollouts/gen_*.npz``: only the rollout the GIF shows (the last recorded one of the figure trial).
Which trial is shown is decided on the full sweep; on the compact copy the analysis picks the same
one (it depends only on fitness).
"""

from __future__ import annotations

import gzip
import json
import shutil
import sys
from pathlib import Path

import numpy as np

from eco.analysis.figures.common import generation_points
from eco.analysis.figures.designs import pick_trial
from eco.analysis.load import Trial, load_sweeps
from eco.rundata import read_generation_arrays, write_generation_arrays

#: Designs per figure generation whose label grids and latents are kept (the figure's ``top``).
TOP = 5
#: Files copied as they are: per sweep, per condition, per trial.
SWEEP_FILES = ("sweep.yaml",)
CONDITION_FILES = ("condition.yaml",)
TRIAL_FILES = ("config.yaml", "run.json")
#: Written gzipped (``history.jsonl.gz``).
PACKED_FILES = ("history.jsonl",)
#: Generation-file arrays that are not copied as they are.
DROPPED = ("latents", "labels", "reason")


def _shown(sweep) -> dict[Path, dict[str, dict[int, set[int]]]]:
    """Per trial path: ``labels`` (generation -> design indices whose label grids the figures show),
    ``latents`` (generations whose every latent the top-designs figure shows), ``rollouts`` (generations
    whose rollout the GIF shows).

    Every trial keeps the label grids of its top designs at the figure's generations (empty grids
    elsewhere compress to almost nothing), so whichever trial a later report picks, as trials
    accumulate, has its designs; the full latents (the genotype bars) and the rollout are kept for
    the trial picked now (per task, as ``eco.analysis.report`` picks it)."""
    keep: dict[Path, dict[str, dict[int, set[int]]]] = {}
    for task in sweep.tasks():
        conditions = sweep.conditions_of(task)
        trials = [t for c in conditions for t in c.trials]
        if not trials:
            continue
        length = min(t.length for t in trials)
        for other in trials:
            shown = keep.setdefault(other.path.resolve(), {"labels": {}, "latents": {}, "rollouts": {}})
            for g in generation_points(other.length):
                gen = other.generations.get(g)
                if gen is not None:
                    shown["labels"].setdefault(g, set()).update(gen.ranking()[:TOP])
        _, trial = pick_trial(conditions, length)
        if trial is None:
            continue
        shown = keep[trial.path.resolve()]
        for g in generation_points(trial.length):
            if trial.generations.get(g) is not None:
                shown["latents"][g] = set()
        gif = _gif_generation(trial)
        if gif is not None:
            rollout = trial.rollout(gif)
            shown["rollouts"][gif] = set()
            if rollout is not None and "index" in rollout:
                shown["labels"].setdefault(gif, set()).add(int(rollout["index"]))
    return keep


def _finished(sweep):
    """``sweep`` with only its finished trials (conditions left without any dropped)."""
    import dataclasses

    conditions = []
    for c in sweep.conditions:
        done = [t for t in c.trials if t.status.get("status") == "finished"]
        if done:
            conditions.append(dataclasses.replace(c, trials=done))
    return dataclasses.replace(sweep, conditions=conditions)


def _gif_generation(trial: Trial) -> int | None:
    """The generation whose rollout ``write_rollout_gif`` shows (the last readable one)."""
    candidates = [g for g in trial.rollout_generations() if g < trial.length or not trial.generations]
    for g in reversed(candidates):
        if trial.rollout(g) is not None:
            return g
    return None


def _in_record(array: np.ndarray, value) -> bool:
    """Whether the history record's ``value`` holds exactly ``array`` (the loader then reads it from there)."""
    if not isinstance(value, list):
        return False
    try:
        recorded = np.asarray([[np.nan if v is None else v for v in row] if isinstance(row, list) else
                               (np.nan if row is None else row) for row in value], dtype=np.float64)
        return recorded.shape == array.shape and np.array_equal(recorded, array.astype(np.float64), equal_nan=True)
    except (TypeError, ValueError):
        return False


def _slim_generation(source: Path, target: Path, shown: set[int] | None, full_latents: bool, record: dict) -> None:
    data = read_generation_arrays(source)
    arrays = {k: v for k, v in data.items() if k not in DROPPED}
    # arrays the history record holds exactly are not stored twice
    arrays = {k: v for k, v in arrays.items() if not _in_record(v, record.get(k))}
    labels, latents = data.get("labels"), data.get("latents")
    if latents is not None and latents.ndim == 2:
        if full_latents:
            arrays["latents"] = latents
        elif latents.shape[0]:
            arrays["latents"] = latents.astype(np.float64).mean(axis=0, keepdims=True).astype(np.float32)
    if labels is not None and labels.ndim == 4:
        slim = np.zeros_like(labels)
        for i in sorted(shown or ()):
            if 0 <= i < labels.shape[0]:
                slim[i] = labels[i]
        arrays["labels"] = slim
    write_generation_arrays(target, **arrays)


def _copy(source: Path, target: Path) -> None:
    if source.is_file():
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(source, target)


def _pack(source: Path, target: Path) -> None:
    """``source`` gzipped into ``target`` + ``.gz`` (no name or time in the header: same bytes for the same file)."""
    if source.is_file():
        target.parent.mkdir(parents=True, exist_ok=True)
        packed = target.with_name(target.name + ".gz")
        with open(packed, "wb") as raw, gzip.GzipFile(filename="", mode="wb", fileobj=raw, compresslevel=9, mtime=0) as f:
            f.write(source.read_bytes())
        if target.is_file():  # a plain copy from before would shadow the packed one
            target.unlink()


def _merge_status(source: Path, target: Path, finished_only: bool = False) -> None:
    """``target``'s status rows with ``source``'s added, a (condition, seed) in both taken from ``source``."""
    def rows(path: Path) -> list[dict]:
        try:
            data = json.loads(path.read_text())
            return [r for r in data.get("trials", []) if isinstance(r, dict)]
        except (OSError, ValueError, AttributeError):
            return []

    merged = {(r.get("condition"), r.get("seed")): r for r in rows(target)}
    merged.update({(r.get("condition"), r.get("seed")): r for r in rows(source)
                   if not finished_only or r.get("state") == "finished"})
    if merged:
        target.write_text(json.dumps({"trials": list(merged.values())}, indent=1) + "\n")


def compact_sweep(sweep_dir: str | Path, out: str | Path, finished_only: bool = False) -> list[Path]:
    """Write the compact copy of ``sweep_dir`` into ``out`` (created; trials already in it are kept,
    those of ``sweep_dir`` overwritten).

    Returns the trial directories written. Trials with no readable generation are left out, as the
    analysis leaves them out; with ``finished_only`` so are trials whose run.json does not say
    finished (a sweep still running elsewhere). Raises ValueError if ``out`` holds another sweep's copy.
    """
    root, out = Path(sweep_dir).resolve(), Path(out)
    if out.resolve() == root:
        raise ValueError("--out is the sweep directory itself")
    for name in SWEEP_FILES:
        mine, theirs = root / name, out / name
        if mine.is_file() and theirs.is_file() and mine.read_bytes() != theirs.read_bytes():
            raise ValueError(f"{theirs} is another sweep's {name}: give an empty --out or the copy of this sweep")
    sweep = load_sweeps([root])
    # what the figures show is chosen among the trials that are copied: with finished_only, a trial
    # still running (shorter) would shift the common length and the pick
    copied = _finished(sweep) if finished_only else sweep
    keep = _shown(copied)
    out.mkdir(parents=True, exist_ok=True)
    for name in SWEEP_FILES:
        _copy(root / name, out / name)
    _merge_status(root / "status.json", out / "status.json", finished_only)
    written = []
    for trial in copied.trials:
        rel = trial.path.resolve().relative_to(root)
        target = out / rel
        if rel.parts:
            for name in CONDITION_FILES:
                _copy(trial.path.parent / name, target.parent / name)
        for name in TRIAL_FILES:
            _copy(trial.path / name, target / name)
        for name in PACKED_FILES:
            _pack(trial.path / name, target / name)
        shown = keep.get(trial.path.resolve(), {"labels": {}, "latents": {}, "rollouts": {}})
        for g in trial.dir.generations_on_disk():
            source = trial.dir.generation_path(g)
            try:
                _slim_generation(source, target / source.relative_to(trial.path), shown["labels"].get(g), g in shown["latents"],
                                 trial.history.get(g, {}))
            except Exception as err:  # a damaged file stays out; the analysis falls back to the history
                print(f"eco.analysis.compact: {source}: skipped ({type(err).__name__}: {err})", file=sys.stderr)
        for g in shown["rollouts"]:
            source = trial.dir.rollout_path(g)
            _copy(source, target / source.relative_to(trial.path))
        written.append(target)
    return written


def _size(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def main(argv: list[str] | None = None) -> int:
    from eco import cli

    parser = cli.parser("analysis compact", "A compact copy of a sweep to commit: what eco analysis reads, without checkpoints.")
    parser.add_argument("sweep", help="a sweep directory (eco sweep --out DIR)")
    parser.add_argument("--out", required=True, help="where the compact copy goes (e.g. docs/reproduction/repro-16)")
    parser.add_argument("--finished-only", action="store_true", help="leave out trials that have not finished")
    args = parser.parse_args(argv)
    try:
        trials = compact_sweep(args.sweep, args.out, finished_only=args.finished_only)
    except ValueError as err:
        return cli.fail("analysis compact", err)
    sizes = [_size(t) for t in trials]
    total = _size(Path(args.out))
    mean = sum(sizes) / len(sizes) if sizes else 0
    print(f"eco analysis compact: {len(trials)} trials into {args.out}: {total / 1e6:.2f} MB, "
          f"{mean / 1e3:.0f} kB per trial on average (largest {max(sizes, default=0) / 1e3:.0f} kB)")
    return 0
