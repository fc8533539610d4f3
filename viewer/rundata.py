"""Reading a run directory for the viewer and the exporter, tolerating a run that is still being written.

Bounded: generations are cached least-recently-used up to ``CACHE_BYTES`` of arrays, a design is
compiled only when it is asked for (``Generation.specs()`` is a lazy sequence), and a generation
file whose arrays would exceed ``MAX_GENERATION_BYTES`` decompressed or ``MAX_DESIGNS`` designs
is not loaded (a note says so): such a file is not one ``python -m eco.run`` writes.

numpy, eco.morph, eco.rundata and eco.run.rundir only (never eco.rl / eco.evo).
"""

from __future__ import annotations

import collections
import dataclasses
import json
import math
import operator
import time
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from eco.files import strip_digest
from eco.morph import compile_robot
from eco.morph.compiler import check_label_grid
from eco.morph.spec import FIRST_BONE, MAX_BONE_LABELS, design_voxel_size
from eco.run.rundir import RunDirectory, RunDirectoryError
from eco.rundata import NUMBER_FIELDS, HistoryLineError, parse_history_line
from eco.rundata import is_number as _is_number

__all__ = ["Generation", "RunView", "RunDirectoryError", "read_history_lines", "check_generation_arrays", "check_rollout"]

#: A run whose status says "running" but that has written nothing for this long is probably stopped.
STALE_SECONDS = 600.0
#: Bytes of generation arrays kept in memory (least recently viewed dropped first; the newest always kept).
CACHE_BYTES = 512 * 2**20
#: Largest generation file loaded: decompressed bytes of all its arrays, and designs in it.
MAX_GENERATION_BYTES = 1024 * 2**20
MAX_DESIGNS = 20_000


class LazySpecs(Sequence):
    """``compile_robot`` of each design's label grid, compiled when first indexed, then kept."""

    def __init__(self, labels: np.ndarray, voxel_size: float):
        self._labels, self._voxel_size = labels, voxel_size
        self._specs: dict[int, Any] = {}

    def __len__(self) -> int:
        return int(self._labels.shape[0])

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        i = operator.index(index)
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(f"design {index} out of range 0..{len(self) - 1}")
        if i not in self._specs:
            self._specs[i] = compile_robot(self._labels[i], self._voxel_size)
        return self._specs[i]

    @property
    def compiled(self) -> int:
        """How many designs have been compiled so far."""
        return len(self._specs)


def generation_file_size(path: Path) -> tuple[int, int]:
    """(decompressed bytes of every array, designs) declared by a generation ``.npz``, read from the
    array headers only (nothing is decompressed beyond them); ValueError when it is not an npz of arrays."""
    total, designs = 0, 0
    with zipfile.ZipFile(path) as archive:
        for info in archive.infolist():
            with archive.open(info) as f:
                version = np.lib.format.read_magic(f)
                read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
                shape, _, dtype = read(f, max_header_size=10_000)
            total += math.prod(shape) * dtype.itemsize
            if info.filename == "labels.npy" and shape:
                designs = int(shape[0])
    return total, designs

def _first_line(err: BaseException) -> str:
    return " ".join(str(err).split()) or type(err).__name__


def read_history_lines(path: Path, being_written: bool = True) -> tuple[list[dict[str, Any]], list[str]]:
    """The usable records of a history.jsonl and a note per damaged line (naming the file and line).

    A record must be a JSON object with a non-negative integer ``generation`` whose line digest,
    where it has one, matches (``eco.files.strip_digest``); a field of
    ``NUMBER_FIELDS`` that is not a number (or null) becomes None, an ``expert_usage`` that is not
    a list of numbers is dropped, both with a note. A last line without its newline that does not
    parse is a line being written: skipped without a note while ``being_written`` (the run says it
    is running), else noted as cut off.
    """
    name = path.name
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        return [], []
    except OSError as err:
        return [], [f"{name} cannot be read ({err.strerror or err}); the curves are left out."]
    records, notes = [], []
    lines = raw.split(b"\n")
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        last = number == len(lines)  # no newline after it: maybe being written
        try:
            record = parse_history_line(line)
        except UnicodeDecodeError:
            notes.append(f"{name} line {number} is not UTF-8 text; it is skipped.")
            continue
        except HistoryLineError as err:
            if err.kind != "json":
                notes.append(f"{name} line {number} {err}; it is skipped.")
            elif not (last and being_written):
                notes.append(f"{name} line {number} is not valid JSON{' (cut off)' if last else ''}; it is skipped.")
            continue
        generation = record["generation"]
        bad = [k for k in NUMBER_FIELDS if record.get(k) is not None and not _is_number(record[k])]
        for key in bad:
            record[key] = None
        usage = record.get("expert_usage")
        if usage is not None and not (isinstance(usage, list) and all(_is_number(u) for u in usage)):
            record.pop("expert_usage")
            bad.append("expert_usage")
        if bad:
            notes.append(f"{name} line {number} (generation {generation}): {', '.join(bad)} not a number; left out.")
        records.append(record)
    return records, notes


def _read_json_object(path: Path) -> tuple[dict[str, Any], str | None]:
    """A JSON object file, or ({}, a note naming the file) when it is missing, unreadable or not an object."""
    try:
        data = json.loads(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        return {}, None
    except (OSError, UnicodeDecodeError, ValueError) as err:
        return {}, f"{path.name} cannot be read ({_first_line(err)[:160]}); its fields are left out."
    if not isinstance(data, dict):
        return {}, f"{path.name} holds a JSON {type(data).__name__}, not an object; its fields are left out."
    if strip_digest(data) is False:
        return {}, f"{path.name} does not match its digest (damaged); its fields are left out."
    return data, None


def check_generation_arrays(arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The arrays of a generation file, checked: ``labels`` (n, G, G, G) integer labels in range
    (``check_label_grid``); per-design arrays of another length or kind are dropped (so the page
    shows defaults for them). Raises ValueError when the labels are unusable."""
    labels = arrays.get("labels")
    if labels is None or labels.ndim != 4:
        raise ValueError("it has no (n, G, G, G) label grids")
    n = labels.shape[0]
    if n == 0:
        raise ValueError("it holds 0 designs")
    check_label_grid(labels[0])  # shape (G, G, G) and integer dtype
    lo, hi = int(labels.min()), int(labels.max())
    top = FIRST_BONE + MAX_BONE_LABELS - 1
    if lo < 0 or hi > top:
        raise ValueError(f"its labels lie in {lo}..{hi}, outside 0..{top} (0 empty, 1 soft, 2..{top} bone ids)")
    out = {"labels": labels.astype(np.uint8)}
    kinds = {"fitness": "f", "told_fitness": "f", "effective_limb_count": "f", "mass_bias": "f", "joint_count": "f",
             "valid": "b", "is_elite": "b", "reason": "U"}
    for key, value in arrays.items():
        if key == "labels":
            continue
        kind = kinds.get(key)
        if key in ("routing", "latents"):
            ok = value.ndim == 2 and value.shape[0] == n and np.issubdtype(value.dtype, np.number)
            if ok and key == "routing":
                ok = bool(np.all(np.isfinite(value)))
        elif kind == "f":
            ok = value.shape == (n,) and np.issubdtype(value.dtype, np.number) and value.dtype != np.bool_
        elif kind == "b":
            ok = value.shape == (n,) and (value.dtype == np.bool_ or np.issubdtype(value.dtype, np.integer))
        elif kind == "U":
            ok = value.shape == (n,) and value.dtype.kind in "US"
        else:
            ok = True
        if ok:
            out[key] = value
    return out


def check_rollout(data: dict[str, np.ndarray], grid: int | None) -> str | None:
    """What is wrong with a recorded rollout (``record_replay``'s arrays), or None when it is usable:
    ``com`` (T, 3) with T >= 1, ``offset`` (T, V, 3), ``voxel_coords`` (V, 3) integers in 0..grid-1,
    ``labels`` (V,), finite numbers, a scalar integer ``index`` and a positive ``frame_dt``."""
    needed = ("com", "offset", "voxel_coords", "labels")
    missing = [k for k in needed if k not in data]
    if missing:
        return f"it lacks {', '.join(missing)}"
    com, offset, coords, labels = (np.asarray(data[k]) for k in needed)
    if com.ndim != 2 or com.shape[1] != 3 or com.shape[0] < 1:
        return f"com has shape {com.shape}, expected (frames >= 1, 3)"
    if coords.ndim != 2 or coords.shape[1] != 3 or coords.shape[0] < 1 or not np.issubdtype(coords.dtype, np.integer):
        return f"voxel_coords has shape {coords.shape} and dtype {coords.dtype}, expected (voxels >= 1, 3) integers"
    if offset.shape != (com.shape[0], coords.shape[0], 3):
        return f"offset has shape {offset.shape}, expected {(com.shape[0], coords.shape[0], 3)}"
    if labels.shape != (coords.shape[0],) or not np.issubdtype(labels.dtype, np.integer):
        return f"labels has shape {labels.shape} and dtype {labels.dtype}, expected ({coords.shape[0]},) integers"
    if not (np.issubdtype(com.dtype, np.number) and np.issubdtype(offset.dtype, np.number)):
        return "com or offset is not numeric"
    if not (np.all(np.isfinite(com)) and np.all(np.isfinite(offset))):
        return "com or offset holds non-finite numbers"
    top = grid if grid is not None else int(coords.max()) + 1
    if coords.min() < 0 or coords.max() >= top:
        return f"voxel_coords lie in {int(coords.min())}..{int(coords.max())}, outside the grid 0..{top - 1}"
    if "index" in data:
        index = np.asarray(data["index"])
        if index.shape != () or not np.issubdtype(index.dtype, np.integer):
            return f"index is {index!r}, expected one integer"
    if "frame_dt" in data:
        dt = np.asarray(data["frame_dt"])
        if dt.shape != () or not np.issubdtype(dt.dtype, np.number) or not (np.isfinite(dt) and dt > 0):
            return f"frame_dt is {dt!r}, expected one positive number [s]"
    return None


@dataclasses.dataclass
class Generation:
    """One generation's arrays and its designs compiled for display."""

    number: int
    arrays: dict[str, np.ndarray]
    voxel_size: float
    _specs: LazySpecs | None = None

    @property
    def nbytes(self) -> int:
        return int(sum(np.asarray(a).nbytes for a in self.arrays.values()))

    @property
    def size(self) -> int:
        return int(self.arrays["labels"].shape[0])

    @property
    def grid(self) -> int:
        return int(self.arrays["labels"].shape[1])

    def _array(self, key: str, default: Any) -> np.ndarray:
        if key in self.arrays:
            return np.asarray(self.arrays[key])
        return np.full(self.size, default)

    @property
    def fitness(self) -> np.ndarray:
        return self._array("fitness", np.nan).astype(np.float64)

    @property
    def valid(self) -> np.ndarray:
        return self._array("valid", True).astype(bool)

    @property
    def reason(self) -> list[str]:
        return [str(r) for r in self._array("reason", "")]

    @property
    def is_elite(self) -> np.ndarray:
        return self._array("is_elite", False).astype(bool)

    @property
    def routing(self) -> np.ndarray | None:
        r = self.arrays.get("routing")
        return None if r is None or r.ndim != 2 or r.shape[1] == 0 else np.asarray(r, dtype=np.float64)

    @property
    def latents(self) -> np.ndarray | None:
        z = self.arrays.get("latents")
        return None if z is None else np.asarray(z, dtype=np.float64)

    def specs(self) -> LazySpecs:
        """RobotSpec or InvalidDesign per design, a sequence that compiles a design when it is first
        indexed (the viewer shows at most ``max_designs`` of a generation)."""
        if self._specs is None:
            self._specs = LazySpecs(self.arrays["labels"], self.voxel_size)
        return self._specs

    def ranking(self) -> list[int]:
        """Design indices of the valid designs with finite fitness, best first (rank 0 = best)."""
        f = self.fitness
        ok = np.flatnonzero(self.valid & np.isfinite(f))
        return [int(i) for i in ok[np.argsort(-f[ok], kind="stable")]]

    def rank_of(self, index: int) -> int | None:
        ranks = self.ranking()
        return ranks.index(index) if index in ranks else None


class RunView:
    """A run directory as the viewer sees it: status, history, generations, notes for the page.

    ``RunView(path)`` raises ``RunDirectoryError`` when ``path`` is not a run directory.
    """

    def __init__(self, path: str | Path, cache_bytes: int = CACHE_BYTES):
        self.dir = RunDirectory.open(path)
        self.path = self.dir.path
        self.cache_bytes = cache_bytes
        self._cache: collections.OrderedDict[int, tuple[float, Generation]] = collections.OrderedDict()
        self._bad: dict[int, str] = {}
        self.status: dict[str, Any] = {}
        self.history: list[dict[str, Any]] = []
        self.generations: list[int] = []
        self.config: dict[str, Any] = {}
        self._stamp: tuple | None = None
        self._file_notes: dict[str, str] = {}
        self._history_notes: list[str] = []
        self._rollout_notes: dict[int, str] = {}
        self.refresh()

    # ---- reading ---------------------------------------------------------------------------------
    def _read_config(self) -> dict[str, Any]:
        try:
            import yaml

            data = yaml.safe_load(self.dir.config_path.read_bytes().decode("utf-8"))
        except Exception as err:  # noqa: BLE001 (a config being written or unreadable: the notes say so)
            self._file_notes["config"] = f"config.yaml cannot be parsed ({_first_line(err)[:160]}); voxel size and grid are taken from run.json or the arrays."
            return {}
        if not isinstance(data, dict):
            self._file_notes["config"] = f"config.yaml holds a {type(data).__name__}, not a mapping; voxel size and grid are taken from run.json or the arrays."
            return {}
        return data

    def refresh(self) -> bool:
        """Re-read status, history and the list of generations; True when anything changed."""
        def mtime(p: Path) -> float:
            try:
                return p.stat().st_mtime
            except OSError:
                return 0.0

        gens = self.dir.generations_on_disk()
        stamp = (mtime(self.dir.status_path), mtime(self.dir.history_path), mtime(self.dir.config_path), tuple(gens))
        if stamp == self._stamp:
            return False
        self._stamp = stamp
        self._file_notes = {}
        self.status, note = _read_json_object(self.dir.status_path)
        if note:
            self._file_notes["status"] = note
        self.history, self._history_notes = read_history_lines(self.dir.history_path, self.running)
        self.config = self._read_config()
        self.generations = gens
        return True

    @property
    def voxel_size(self) -> float:
        for source in (self.status, self.config):
            v = source.get("voxel_size")
            if _is_number(v) and np.isfinite(v) and v > 0:
                return float(v)
        return design_voxel_size(self.grid)

    @property
    def grid(self) -> int:
        for source in (self.status, self.config):
            g = source.get("grid")
            if isinstance(g, int) and not isinstance(g, bool) and 0 < g <= 1024:
                return g
        for number in self.generations[:1]:  # neither file says: the label grids do
            gen = self.generation(number)
            if gen is not None:
                return gen.grid
        return 16

    @property
    def expert_count(self) -> int | None:
        k = self.status.get("expert_count")
        return int(k) if isinstance(k, int) and not isinstance(k, bool) and k > 0 else None

    @property
    def planned_generations(self) -> int | None:
        g = self.config.get("generations")
        return int(g) if isinstance(g, int) and not isinstance(g, bool) and g > 0 else None

    @property
    def running(self) -> bool:
        return self.status.get("status") == "running"

    def last_write(self) -> float:
        """Time of the newest write in the run directory (seconds since the epoch)."""
        paths = [self.dir.status_path, self.dir.history_path] + [self.dir.generation_path(g) for g in self.generations[-1:]]
        times = []
        for p in paths:
            try:
                times.append(p.stat().st_mtime)
            except OSError:
                pass
        return max(times, default=0.0)

    def generation(self, number: int) -> Generation | None:
        """A generation's arrays (cached until its file changes); None when missing or unreadable."""
        path = self.dir.generation_path(number)
        try:
            stamp = path.stat().st_mtime
        except OSError:
            return None
        cached = self._cache.get(number)
        if cached is not None and cached[0] == stamp:
            self._cache.move_to_end(number)
            return cached[1]
        try:
            size, designs = generation_file_size(path)
            if size > MAX_GENERATION_BYTES or designs > MAX_DESIGNS:
                self._bad[number] = (f"generation {number}: {path.name} holds {designs} designs in {size / 2**20:.0f} MB of "
                                     f"arrays (the viewer loads at most {MAX_DESIGNS} designs and "
                                     f"{MAX_GENERATION_BYTES // 2**20} MB): not loaded; python -m eco.run does not write such files")
                return None
            arrays = check_generation_arrays(self.dir.load_generation(number))
        except Exception as err:  # noqa: BLE001 (truncated, corrupt or foreign file: note it, never crash)
            self._bad[number] = f"generation {number}: {path.name} cannot be read ({_first_line(err)[:200]})"
            return None
        self._bad.pop(number, None)
        known = any(_is_number(src.get(k)) for src in (self.status, self.config) for k in ("voxel_size", "grid"))
        voxel_size = self.voxel_size if known else design_voxel_size(arrays["labels"].shape[1])  # the run's default rule
        gen = Generation(number, arrays, voxel_size)
        self._cache[number] = (stamp, gen)
        self._cache.move_to_end(number)
        self._evict()
        return gen

    def _evict(self) -> None:
        """Drop the least recently viewed generations beyond ``cache_bytes`` (the newest stays)."""
        total = sum(g.nbytes for _, g in self._cache.values())
        while total > self.cache_bytes and len(self._cache) > 1:
            _, (_, gen) = self._cache.popitem(last=False)
            total -= gen.nbytes

    @property
    def cached_bytes(self) -> int:
        return sum(g.nbytes for _, g in self._cache.values())

    def rollout(self, number: int) -> dict[str, np.ndarray] | None:
        """The recorded best-design rollout of a generation; None when missing or unreadable."""
        path = self.dir.rollout_path(number)
        if not path.is_file():
            return None
        try:
            data = self.dir.load_rollout(number)
        except Exception as err:  # noqa: BLE001 (truncated, corrupt or foreign file)
            self._rollout_notes[number] = f"rollout of generation {number}: rollouts/{path.name} cannot be read ({_first_line(err)[:200]})"
            return None
        gen = self.generation(number)
        problem = check_rollout(data, gen.grid if gen is not None else None)
        if problem is not None:
            self._rollout_notes[number] = f"rollout of generation {number}: rollouts/{path.name} is not shown: {problem}"
            return None
        self._rollout_notes.pop(number, None)
        return data

    def record(self, number: int) -> dict[str, Any] | None:
        for r in self.history:
            if r.get("generation") == number:
                return r
        return None

    # ---- what the page says about the run ------------------------------------------------------------
    def notes(self, now: float | None = None) -> list[str]:
        """Sentences about the state of the run (in progress, incomplete, unreadable files)."""
        now = time.time() if now is None else now
        notes = []
        status = self.status.get("status")
        done = len(self.generations)
        planned = self.planned_generations
        of = f" of {planned}" if planned else ""
        if not self.status:
            notes.append("run.json is missing or unreadable: the run is being created, or was not written by python -m eco.run.")
        notes.extend(self._file_notes.values())
        if not self.config and "config" not in self._file_notes:
            notes.append("config.yaml is empty; voxel size and grid are taken from run.json or the arrays.")
        if status == "running":
            stale = now - self.last_write() > STALE_SECONDS
            if stale:
                notes.append(f"Incomplete run: status is 'running' but nothing was written for over "
                             f"{int(STALE_SECONDS // 60)} minutes ({done}{of} generations on disk); it was probably "
                             "stopped. Continue it with python -m eco.run --resume.")
            else:
                notes.append(f"Run in progress: {done}{of} generations written so far; live mode follows new generations.")
        elif status == "stopped":
            why = self.status.get("reason") or "no reason recorded"
            notes.append(f"Run stopped ({why}) after {done}{of} generations; continue it with "
                         f"python -m eco.run --resume {self.path}.")
        elif status == "finished":
            if planned and done < planned:
                notes.append(f"Run marked finished but only {done}{of} generations are on disk.")
        elif self.status:
            notes.append(f"Unknown run status {status!r}.")
        if done == 0:
            notes.append("No generation has been written yet.")
        recorded = {r.get("generation") for r in self.history}
        pending = [g for g in self.generations if g not in recorded]
        if pending and self.running:
            notes.append(f"Generation {pending[-1]} is being written (arrays on disk, history line not yet).")
        elif pending:
            notes.append(f"history.jsonl has no record of generation(s) {', '.join(map(str, pending))} although their "
                         "arrays are on disk: the file is cut off or damaged (a resume rebuilds the records).")
        notes.extend(self._history_notes)
        notes.extend(self._bad.values())
        notes.extend(self._rollout_notes.values())
        return notes
