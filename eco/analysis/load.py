"""Reading sweeps: trial run directories grouped into conditions, tolerant of damage and runs in progress.

A sweep directory holds ``DIR/<condition>/seed-<k>/`` run directories (written by ``python -m
eco.sweep``; ``DIR/sweep.yaml`` describes the sweep). ``DIR/<condition>/`` may itself be a run
directory (one trial), and so may ``DIR`` (one condition of one trial). Every file that cannot be
read becomes a note naming it, never an exception: a history line that is not JSON, a generation
file that is truncated or lacks a key, a config that does not parse.

Per design and generation a trial keeps the fitness (``peak_fitness`` where the run wrote it,
else the evaluation ``fitness``; NaN where invalid), validity, routing weights ``(n, K)`` and the
morphological metrics; latents, label grids and rollouts are read on demand (they are large at
64³). numpy, PyYAML, eco.run.rundir only.
"""

from __future__ import annotations

import dataclasses
import gzip
import re
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from eco.run.rundir import CONFIG_FILE, HISTORY_FILE, RunDirectory, RunDirectoryError
from eco.rundata import HistoryLineError, parse_history_line, read_generation_arrays

__all__ = ["Condition", "GenerationData", "Sweep", "Trial", "load_sweeps", "load_trial"]

#: The fitness fields a run may write per design, preferred first.
FITNESS_FIELDS = ("peak_fitness", "fitness")

#: The paper's tasks in the order of its figures' panels (other tasks follow, sorted by name).
TASK_ORDER = ("flat", "upright", "potholes")


@dataclasses.dataclass
class GenerationData:
    """The small per-design arrays of one generation (n designs, K experts)."""

    number: int
    fitness: np.ndarray
    """Per-design fitness, shape (n,), float64 [m or task units]; NaN for invalid designs."""
    fitness_field: str
    """Which field ``fitness`` holds: ``peak_fitness`` or ``fitness`` (evaluation fitness)."""
    valid: np.ndarray
    """Shape (n,), bool."""
    routing: np.ndarray | None
    """Gate weights w(z), shape (n, K), float64; None when the run has no mixture (K < 2) or did not write it."""
    effective_limb_count: np.ndarray | None
    """Per design, shape (n,), NaN where invalid; None when not written."""
    mass_bias: np.ndarray | None
    """Mass-bias-vector magnitude per design [voxels], shape (n,); None when not written."""
    best_index: int | None = None

    @property
    def size(self) -> int:
        return int(self.fitness.shape[0])

    def mean_fitness(self) -> float:
        """Population mean over the designs with a finite fitness (NaN when there are none)."""
        f = self.fitness[np.isfinite(self.fitness)]
        return float(f.mean()) if f.size else float("nan")

    def ranking(self) -> list[int]:
        """Indices of the valid designs with finite fitness, best first."""
        ok = np.flatnonzero(self.valid & np.isfinite(self.fitness))
        return [int(i) for i in ok[np.argsort(-self.fitness[ok], kind="stable")]]


def _nested(config: dict[str, Any], dotted: str, default: Any = None) -> Any:
    node: Any = config
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return default
        node = node[part]
    return node


def _float_array(value: Any, n: int | None = None) -> np.ndarray | None:
    """A JSON list with nulls (or an array) as float64 with NaN; None when it is not one."""
    if value is None:
        return None
    try:
        arr = np.asarray([np.nan if v is None else v for v in value] if isinstance(value, list) else value, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    if arr.ndim != 1 or (n is not None and arr.shape[0] != n):
        return None
    return arr


class Trial:
    """One run directory of a sweep, read once; ``notes`` say what could not be read."""

    def __init__(self, path: str | Path, condition: str, seed: str):
        self.path = Path(path)
        self.dir = RunDirectory(self.path)
        self.condition = condition
        self.seed = seed
        self.notes: list[str] = []
        self.config: dict[str, Any] = {}
        self.status: dict[str, Any] = {}
        self.history: dict[int, dict[str, Any]] = {}
        self.generations: dict[int, GenerationData] = {}
        self._latent_cache: dict[int, np.ndarray | None] = {}
        self._read()

    # ---- identity --------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return f"{self.condition}/{self.seed}"

    @property
    def task(self) -> str:
        for value in (self.config.get("task"), _nested(self.config, "fitness.task"), self.status.get("task")):
            if isinstance(value, str) and value:
                return value
        return "unknown"

    @property
    def grid(self) -> int | None:
        for source in (self.config, self.status):
            g = source.get("grid")
            if isinstance(g, int) and g > 0:
                return g
        return None

    @property
    def voxel_size(self) -> float | None:
        for source in (self.config, self.status):
            v = source.get("voxel_size")
            if isinstance(v, (int, float)) and v > 0:
                return float(v)
        return None

    @property
    def demo_name(self) -> str | None:
        name = _nested(self.config, "demo.name")
        return name if isinstance(name, str) and name else None

    @property
    def planned_generations(self) -> int | None:
        g = self.config.get("generations")
        return int(g) if isinstance(g, int) else None

    @property
    def running(self) -> bool:
        return self.status.get("status") == "running"

    # ---- generations ---------------------------------------------------------------------------
    @property
    def length(self) -> int:
        """Number of generations 0..L-1 spanned by readable data (gaps inside read as missing)."""
        return max(self.generations) + 1 if self.generations else 0

    @property
    def missing(self) -> list[int]:
        return [g for g in range(self.length) if g not in self.generations]

    @property
    def expert_count(self) -> int:
        """K from the routing arrays' width (1 when the run has no mixture)."""
        widths = {gen.routing.shape[1] for gen in self.generations.values() if gen.routing is not None}
        if widths:
            return max(widths)
        k = self.status.get("expert_count")
        return int(k) if isinstance(k, int) else 1

    @property
    def fitness_fields(self) -> set[str]:
        return {gen.fitness_field for gen in self.generations.values()}

    def series(self, statistic: str, length: int | None = None) -> np.ndarray:
        """Per-generation population statistic, shape (length,), NaN where missing.

        ``statistic``: ``mean_fitness``, ``effective_limb_count`` or ``mass_bias`` (population means
        over the designs with finite values).
        """
        length = self.length if length is None else length
        out = np.full(length, np.nan)
        for g, gen in self.generations.items():
            if g >= length:
                continue
            if statistic == "mean_fitness":
                out[g] = gen.mean_fitness()
            else:
                values = getattr(gen, statistic)
                if values is not None and np.any(np.isfinite(values)):
                    out[g] = float(np.nanmean(values))
        return out

    def latents(self, generation: int) -> np.ndarray | None:
        """Latents of a generation, shape (n, d), float64; None (with a note) when unreadable."""
        if generation in self._latent_cache:
            return self._latent_cache[generation]
        z = None
        path = self.dir.generation_path(generation)
        try:
            z = np.asarray(read_generation_arrays(path, keys=("latents",), require=("latents",))["latents"], dtype=np.float64)
            if z.ndim != 2:
                raise ValueError(f"latents have shape {z.shape}, expected (n, d)")
        except Exception as err:  # missing, truncated, no such key: a note, not a crash
            self.notes.append(f"{self._rel(path)}: latents cannot be read ({_short(err)})")
            z = None
        self._latent_cache[generation] = z
        return z

    def labels(self, generation: int) -> np.ndarray | None:
        """Label grids of a generation, shape (n, G, G, G), uint8; None (with a note) when unreadable."""
        path = self.dir.generation_path(generation)
        try:
            labels = read_generation_arrays(path, keys=("labels",), require=("labels",))["labels"]
            if labels.ndim != 4:
                raise ValueError(f"labels have shape {labels.shape}, expected (n, G, G, G)")
            return labels
        except Exception as err:
            self.notes.append(f"{self._rel(path)}: label grids cannot be read ({_short(err)})")
            return None

    def rollout(self, generation: int) -> dict[str, np.ndarray] | None:
        """The best design's recorded rollout of a generation; None when absent, a note when damaged."""
        path = self.dir.rollout_path(generation)
        if not path.is_file():
            return None
        try:
            out = read_generation_arrays(path)
            for key in ("com", "offset", "labels"):
                if key not in out:
                    raise ValueError(f"it has no {key!r} array")
            if out["offset"].ndim != 3 or out["com"].shape[0] != out["offset"].shape[0]:
                raise ValueError("com and offset frames do not match")
            return out
        except Exception as err:
            self.notes.append(f"{self._rel(path)}: rollout cannot be read ({_short(err)})")
            return None

    def rollout_generations(self) -> list[int]:
        folder = self.path / "rollouts"
        out = []
        for f in folder.glob("gen_*.npz") if folder.is_dir() else []:
            try:
                out.append(int(f.stem.split("_")[1]))
            except (IndexError, ValueError):
                continue
        return sorted(out)

    @property
    def provenance(self) -> list[dict[str, Any]]:
        """The code records of run.json (``eco.provenance``): the start's, then one per resume; [] when the run
        recorded none (runs made before 2026-12-25)."""
        records = [self.status.get("provenance")]
        resumed = self.status.get("provenance_resumed")
        records += resumed if isinstance(resumed, list) else []
        return [r for r in records if isinstance(r, dict)]

    # ---- reading -------------------------------------------------------------------------------------
    def _rel(self, path: Path) -> str:
        return str(path)

    def _read(self) -> None:
        self._read_config()
        try:
            self.status = self.dir.read_status(strict=True)
        except RunDirectoryError as err:  # damaged or replaced: a note, and no status
            self.notes.append(f"{err}; read without it")
            self.status = {}
        self._read_history()
        on_disk = self.dir.generations_on_disk()
        for g in sorted(set(on_disk) | set(self.history)):
            gen = self._read_generation(g, g in on_disk)
            if gen is not None:
                self.generations[g] = gen
        if self.missing:
            self.notes.append(f"{self.name}: generation(s) {_ranges(self.missing)} unreadable or absent; read as missing")
        if len(self.fitness_fields) > 1:
            self.notes.append(f"{self.name}: some generations have peak_fitness, others only fitness")
        if self.running:
            planned = self.planned_generations
            self.notes.append(f"{self.name}: run in progress ({self.length}{f' of {planned}' if planned else ''} generations so far)")

    def _read_config(self) -> None:
        path = self.dir.config_path
        try:
            import yaml

            data = yaml.safe_load(path.read_text())
            if not isinstance(data, dict):
                raise ValueError("not a mapping")
            self.config = data
        except Exception as err:
            self.notes.append(f"{self._rel(path)}: config cannot be read ({_short(err)}); task and grid from run.json")
            self.config = {}

    def _read_history(self) -> None:
        path = self.dir.history_path
        packed = path.with_name(path.name + ".gz")  # a compact copy's (eco.analysis.compact)
        if not path.is_file() and packed.is_file():
            path = packed
        if not path.is_file():
            self.notes.append(f"{self._rel(path)}: missing; values come from the generation files")
            return
        try:
            if path is packed:
                with gzip.open(path, "rt", encoding="utf-8", errors="replace") as f:
                    text = f.read()
            else:
                text = path.read_text(errors="replace")
        except (OSError, EOFError) as err:
            self.notes.append(f"{self._rel(path)}: cannot be read ({_short(err)})")
            return
        lines = text.splitlines()
        bad = []
        for number, line in enumerate(lines, start=1):
            if not line.strip():
                continue
            try:
                record = parse_history_line(line)
                g = record["generation"]
            except HistoryLineError:
                # the last line of a run being written may be partial: not worth a note
                if number < len(lines) or text.endswith("\n") or not self.running:
                    bad.append(number)
                continue
            self.history[g] = record
        if bad:
            self.notes.append(f"{self._rel(path)}: line(s) {_ranges(bad)} are not JSON records or do not match their digest; skipped")
        lacking = sorted(set(self.dir.generations_on_disk()) - set(self.history))
        if lacking and not self.running:
            self.notes.append(f"{self._rel(path)}: no record of generation(s) {_ranges(lacking)} whose arrays are on disk "
                              "(cut off or damaged); their values come from the generation files")

    def _read_generation(self, g: int, on_disk: bool) -> GenerationData | None:
        arrays: dict[str, np.ndarray] = {}
        path = self.dir.generation_path(g)
        if on_disk:
            try:
                arrays = read_generation_arrays(path, skip=("labels", "latents", "reason"), require=("labels",))
            except Exception as err:
                self.notes.append(f"{self._rel(path)}: cannot be read ({_short(err)}); using its history record")
                arrays = {}
        record = self.history.get(g, {})
        fitness, field = None, None
        for name in FITNESS_FIELDS:
            for source in (arrays.get(name), record.get(name)):
                fitness = _float_array(source)
                if fitness is not None:
                    field = name
                    break
            if fitness is not None:
                break
        if fitness is None:
            if on_disk and arrays:
                self.notes.append(f"{self._rel(path)}: no fitness array; generation {g} skipped")
            return None
        n = fitness.shape[0]
        valid = arrays.get("valid", record.get("valid"))
        try:
            valid = np.asarray(valid, dtype=bool) if valid is not None else np.isfinite(fitness)
            if valid.shape != (n,):
                raise ValueError
        except (TypeError, ValueError):
            valid = np.isfinite(fitness)
        fitness = np.where(valid, fitness, np.nan)
        routing = arrays.get("routing", record.get("routing"))
        try:
            routing = np.asarray(routing, dtype=np.float64) if routing is not None else None
            if routing is not None and (routing.ndim != 2 or routing.shape[0] != n or routing.shape[1] < 2):
                routing = None
        except (TypeError, ValueError):
            routing = None
        best = record.get("best_index")
        return GenerationData(
            number=g,
            fitness=fitness,
            fitness_field=field,
            valid=valid,
            routing=routing,
            effective_limb_count=_float_array(arrays.get("effective_limb_count"), n),
            mass_bias=_float_array(arrays.get("mass_bias"), n),
            best_index=int(best) if isinstance(best, int) else None,
        )


@dataclasses.dataclass
class Condition:
    """The trials of one condition of a sweep."""

    name: str
    trials: list[Trial]
    sweep_description: str | None = None
    """The condition's description in its sweep.yaml, if any."""

    @property
    def task(self) -> str:
        tasks = sorted({t.task for t in self.trials})
        return tasks[0] if len(tasks) == 1 else "+".join(tasks)

    @property
    def expert_count(self) -> int:
        return max((t.expert_count for t in self.trials), default=1)

    @property
    def demo_name(self) -> str | None:
        names = {t.demo_name for t in self.trials}
        return next(iter(names)) if len(names) == 1 else None

    @property
    def config(self) -> dict[str, Any]:
        return self.trials[0].config if self.trials else {}

    @property
    def demo_variant(self) -> str | None:
        """The paper's name of an evo-by-demo variant (PretrainOnly, PredesignOnly, CoSteering)."""
        if self.demo_name is None:
            return None
        predesign = bool(_nested(self.config, "demo.predesign"))
        expert = bool(_nested(self.config, "demo.pretrained_expert"))
        return {(True, True): "CoSteering", (True, False): "PredesignOnly", (False, True): "PretrainOnly"}.get(
            (predesign, expert), "demo prior only"
        )

    @property
    def diversity_weight(self) -> float | None:
        w = _nested(self.config, "ppo.diversity_weight")
        return float(w) if isinstance(w, (int, float)) else None

    def describe(self) -> str:
        """A short description from the config: experts, diversity loss, demo variant."""
        parts = [f"K={self.expert_count}"]
        if self.expert_count > 1 and self.diversity_weight is not None:
            parts.append("no diversity loss" if self.diversity_weight == 0 else f"diversity {self.diversity_weight:g}")
        if self.demo_name:
            parts.append(f"{self.demo_variant} ({self.demo_name})")
        return ", ".join(parts)

    def fitness_fields(self) -> set[str]:
        return set().union(*(t.fitness_fields for t in self.trials)) if self.trials else set()

    def code_versions(self) -> dict[str, list[str]]:
        """``eco.provenance.describe`` of every code record of the condition's trials -> the trials (names)
        that ran it (a resumed trial under each of its records; "not recorded" for a trial without one)."""
        from eco.provenance import describe

        out: dict[str, list[str]] = {}
        for trial in self.trials:
            records = trial.provenance or [None]
            for line in dict.fromkeys(describe(r) for r in records):
                out.setdefault(line, []).append(trial.name)
        return out

    def code_warning(self) -> str | None:
        """A warning when the condition's trials (or one trial's start and resumes) come from different code
        (commit, modification, sources or torch / warp / newton versions); None when one version made them all
        or none recorded it."""
        from eco.provenance import code_key, describe

        keys: dict[Any, str] = {}
        for trial in self.trials:
            for record in trial.provenance or [None]:
                keys.setdefault(code_key(record), describe(record))
        if len(keys) < 2 or set(keys) == {None}:
            return None
        return (f"condition {self.name}: its trials come from {len(keys)} different code versions: "
                + "; ".join(sorted(keys.values())))


@dataclasses.dataclass
class Sweep:
    """Every condition found in the given sweep directories, with the notes of reading them."""

    roots: list[Path]
    conditions: list[Condition]
    notes: list[str]
    baseline: str | None = None
    """A condition named as the baseline by a sweep.yaml (``baseline: NAME``), if any."""
    descriptions: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def trials(self) -> list[Trial]:
        return [t for c in self.conditions for t in c.trials]

    def tasks(self) -> list[str]:
        found = {c.task for c in self.conditions}
        return [t for t in TASK_ORDER if t in found] + sorted(found - set(TASK_ORDER))

    def conditions_of(self, task: str) -> list[Condition]:
        return [c for c in self.conditions if c.task == task]

    def code_warnings(self) -> list[str]:
        """``Condition.code_warning`` of every condition that has one."""
        return [w for w in (c.code_warning() for c in self.conditions) if w]

    def all_notes(self) -> list[str]:
        out = list(self.notes)
        for t in self.trials:
            out.extend(n for n in t.notes if n not in out)
        return out


def _short(err: BaseException) -> str:
    text = str(err).strip().splitlines()[0] if str(err).strip() else ""
    text = text[:160]
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def _ranges(numbers: Iterable[int]) -> str:
    numbers = sorted(set(numbers))
    parts, start, prev = [], None, None
    for n in numbers:
        if start is None:
            start = prev = n
        elif n == prev + 1:
            prev = n
        else:
            parts.append(f"{start}" if start == prev else f"{start}-{prev}")
            start = prev = n
    if start is not None:
        parts.append(f"{start}" if start == prev else f"{start}-{prev}")
    return ", ".join(parts)


def _is_run(path: Path) -> bool:
    return ((path / CONFIG_FILE).is_file() or (path / HISTORY_FILE).is_file() or (path / f"{HISTORY_FILE}.gz").is_file()
            or (path / "generations").is_dir())


def _seed_key(name: str) -> tuple:
    m = re.search(r"(\d+)$", name)
    return (0, int(m.group(1)), name) if m else (1, 0, name)


def load_trial(path: str | Path, condition: str, seed: str) -> Trial:
    return Trial(path, condition, seed)


def _read_sweep_yaml(root: Path, notes: list[str]) -> dict[str, Any]:
    path = root / "sweep.yaml"
    if not path.is_file():
        return {}
    try:
        import yaml

        data = yaml.safe_load(path.read_text())
        return data if isinstance(data, dict) else {}
    except Exception as err:
        notes.append(f"{path}: cannot be read ({_short(err)}); conditions are taken from the folders")
        return {}


def _condition_descriptions(description: dict[str, Any]) -> dict[str, str]:
    """Per condition, the ``description`` a sweep.yaml gives it (conditions as a mapping or a list of mappings)."""
    conditions = description.get("conditions")
    items = conditions.items() if isinstance(conditions, dict) else (
        ((c.get("name"), c) for c in conditions if isinstance(c, dict)) if isinstance(conditions, list) else ())
    return {str(name): str(body["description"]) for name, body in items
            if isinstance(body, dict) and isinstance(body.get("description"), str)}


def _condition_order(description: dict[str, Any]) -> list[str]:
    """Condition names in the order a sweep.yaml lists them (a list of names or of {name: ...}, or a mapping)."""
    conditions = description.get("conditions")
    if isinstance(conditions, dict):
        return [str(k) for k in conditions]
    if isinstance(conditions, list):
        out = []
        for item in conditions:
            if isinstance(item, str):
                out.append(item)
            elif isinstance(item, dict) and isinstance(item.get("name"), str):
                out.append(item["name"])
        return out
    return []


def _sweeps_under(root: Path) -> list[Path]:
    """``[root]``, or the sweep directories directly under ``root`` when ``root`` is a folder of
    sweeps (no ``sweep.yaml`` and no run directory of its own, some child with a ``sweep.yaml``)."""
    if not root.is_dir() or (root / "sweep.yaml").is_file() or _is_run(root):
        return [root]
    sweeps = sorted(p for p in root.iterdir() if p.is_dir() and (p / "sweep.yaml").is_file())
    return sweeps or [root]


def _condition_file(path: Path) -> Any:
    """A condition folder's ``condition.yaml`` (what ``python -m eco.sweep`` writes: the base config with the
    condition's overrides, seeds apart) as data, comments aside; None when absent or unreadable."""
    try:
        import yaml

        data = yaml.safe_load(path.read_text())
    except Exception:
        return None
    return data if isinstance(data, dict) else None


def _same_condition(cond: str, roots: set[Path], found: list[tuple[Path, str, str, Path]], notes: list[str]) -> bool:
    """Whether condition ``cond``, found under several sweep roots, is one condition whose seeds were run
    in several sweeps (e.g. ``repro-16`` seeds 0-4 and ``repro-16-seeds`` seeds 5-14): every root's
    ``<cond>/condition.yaml`` reads as the same config and no seed folder is in two roots. Otherwise its
    trials stay apart, each condition named after its root (a note says why when the configs agree)."""
    configs = [_condition_file(root / cond / "condition.yaml") for root in sorted(roots)]
    if any(c is None for c in configs) or any(c != configs[0] for c in configs[1:]):
        return False
    seeds = [seed for root, name, seed, _ in found if name == cond]
    if len(set(seeds)) != len(seeds):
        notes.append(f"condition {cond}: the same config under {', '.join(str(r) for r in sorted(roots))}, but a seed "
                     "repeats across them; kept apart (named after each root)")
        return False
    return True


def load_sweeps(roots: Iterable[str | Path]) -> Sweep:
    """Discover and read every trial under the given sweep directories.

    Layouts: ``ROOT/<condition>/<seed>/`` run directories (the sweep's), ``ROOT/<condition>/`` a
    run directory, or ``ROOT`` itself a run directory (its folder name is the condition). A ROOT
    that is none of these but holds sweep directories (folders with a ``sweep.yaml``, e.g.
    ``docs/reproduction`` holding ``repro-16``) stands for those sweeps. A condition name found
    under two roots is one condition when its ``condition.yaml`` is the same config in each and no
    seed repeats (more seeds of one condition, run as another sweep: its trials are pooled, in seed
    order); otherwise it is qualified with the root's folder name.
    """
    roots = [sweep for r in roots for sweep in _sweeps_under(Path(r))]
    notes: list[str] = []
    found: list[tuple[Path, str, str, Path]] = []  # root, condition, seed, path
    baseline = None
    descriptions: dict[str, Any] = {}
    order: list[str] = []
    texts: dict[tuple[Path, str], str] = {}
    for root in roots:
        if not root.is_dir():
            notes.append(f"{root}: not a directory; skipped")
            continue
        description = _read_sweep_yaml(root, notes)
        descriptions[str(root)] = description
        if isinstance(description.get("baseline"), str) and baseline is None:
            baseline = description["baseline"]
        order.extend(_condition_order(description))
        texts.update({(root, name): text for name, text in _condition_descriptions(description).items()})
        if _is_run(root):
            found.append((root, root.name, "seed-0", root))
            continue
        for cond in sorted(p for p in root.iterdir() if p.is_dir()):
            if _is_run(cond):
                found.append((root, cond.name, "seed-0", cond))
                continue
            seeds = sorted((p for p in cond.iterdir() if p.is_dir() and _is_run(p)), key=lambda p: _seed_key(p.name))
            for seed in seeds:
                found.append((root, cond.name, seed.name, seed))
    owners: dict[str, set[Path]] = {}
    for root, cond, _, _ in found:
        owners.setdefault(cond, set()).add(root)
    merged = {cond for cond, where in owners.items() if len(where) > 1 and _same_condition(cond, where, found, notes)}
    groups: dict[str, list[Trial]] = {}
    described: dict[str, str] = {}
    for root, cond, seed, path in found:
        name = cond if len(owners[cond]) == 1 or cond in merged else f"{root.name}/{cond}"
        groups.setdefault(name, []).append(Trial(path, name, seed))
        if (root, cond) in texts:
            described[name] = texts[(root, cond)]
    conditions = []
    for name, trials in groups.items():
        if name in merged:
            trials = sorted(trials, key=lambda t: _seed_key(t.seed))
        usable = [t for t in trials if t.length > 0]
        for t in trials:
            if t.length == 0:
                notes.append(f"{t.path}: no readable generation yet; trial left out")
        if usable:
            conditions.append(Condition(name, usable, described.get(name)))
    rank = {name: i for i, name in enumerate(order)}
    conditions.sort(key=lambda c: (rank.get(c.name, len(rank)), c.name))
    if not found:
        notes.append("no run directories found under " + ", ".join(map(str, roots)))
    return Sweep(roots=roots, conditions=conditions, notes=notes, baseline=baseline, descriptions=descriptions)
