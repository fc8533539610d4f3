"""Reading a run directory for the viewer and the exporter, tolerating a run that is still being written.

Bounded: generations are cached least-recently-used up to ``CACHE_BYTES`` of arrays, a design is
compiled only when it is asked for (``Generation.specs()`` is a lazy sequence), and a generation
file whose arrays would exceed ``MAX_GENERATION_BYTES`` decompressed or ``MAX_DESIGNS`` designs
is not loaded (a note says so): such a file is not one ``python -m eco.run`` writes.

numpy, eco.morph and eco.run.rundir only (never eco.rl / eco.evo).
"""

from __future__ import annotations

import collections
import dataclasses
import math
import operator
import time
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from eco.morph import compile_robot
from eco.run.rundir import RunDirectory, RunDirectoryError

__all__ = ["Generation", "RunView", "RunDirectoryError"]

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
        self.refresh()

    # ---- reading ---------------------------------------------------------------------------------
    def _read_config(self) -> dict[str, Any]:
        try:
            import yaml

            data = yaml.safe_load(self.dir.config_path.read_text())
            return data if isinstance(data, dict) else {}
        except Exception:  # a config being written or unreadable: the notes say so
            return {}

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
        self.status = self.dir.read_status()
        self.history = self.dir.read_history()
        self.config = self._read_config()
        self.generations = gens
        return True

    @property
    def voxel_size(self) -> float:
        for source in (self.status, self.config):
            v = source.get("voxel_size")
            if isinstance(v, (int, float)) and v > 0:
                return float(v)
        return 0.64 / self.grid

    @property
    def grid(self) -> int:
        for source in (self.status, self.config):
            g = source.get("grid")
            if isinstance(g, int) and g > 0:
                return g
        for number in self.generations[:1]:  # neither file says: the label grids do
            gen = self.generation(number)
            if gen is not None:
                return gen.grid
        return 16

    @property
    def expert_count(self) -> int | None:
        k = self.status.get("expert_count")
        return int(k) if isinstance(k, int) else None

    @property
    def planned_generations(self) -> int | None:
        g = self.config.get("generations")
        return int(g) if isinstance(g, int) else None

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
            arrays = self.dir.load_generation(number)
            if "labels" not in arrays or arrays["labels"].ndim != 4:
                raise ValueError("it has no (n, G, G, G) label grids")
        except Exception as err:  # truncated, corrupt or foreign file: note it, never crash
            self._bad[number] = f"generation {number}: {path.name} cannot be read ({err})"
            return None
        self._bad.pop(number, None)
        known = any(isinstance(src.get(k), (int, float)) for src in (self.status, self.config) for k in ("voxel_size", "grid"))
        voxel_size = self.voxel_size if known else 0.64 / arrays["labels"].shape[1]  # the run's default rule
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
        if not self.dir.rollout_path(number).is_file():
            return None
        try:
            data = self.dir.load_rollout(number)
        except Exception:
            return None
        needed = ("com", "offset", "voxel_coords", "labels")
        return data if all(k in data for k in needed) else None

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
        if not self.config:
            notes.append("config.yaml cannot be parsed; voxel size and grid are taken from run.json or the arrays.")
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
        if pending:
            notes.append(f"Generation {pending[-1]} is being written (arrays on disk, history line not yet).")
        notes.extend(self._bad.values())
        return notes
