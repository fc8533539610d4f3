"""The run directory: what ``python -m eco.run`` writes and the viewer and resume read.

Layout (``G`` generation number, five digits)::

    RUN/
      config.yaml            the resolved config (every field, defaults included)
      run.json               status: "running" | "finished", eco version, start time, command
      history.jsonl          one JSON object per completed generation, each carrying its own digest
      generations/gen_G.npz  latents, label grids, fitness, validity, reasons, routing, metrics, and
                             ``record``: a copy of the generation's history line (JSON text)
      rollouts/gen_G.npz     recorded rollout of the generation's best design (viewer playback)
      checkpoints/last.pt    policy, optimisers, CMA-ES state, RNG states, generation (atomic;
                             an ``eco.statefile``: plain values and tensors, SHA-256 checked)
      tensorboard/           TensorBoard scalars
      .lock                  held (``flock``) by the one process writing the run: its pid and host
      history.removed.jsonl  lines a resume took out of history.jsonl (damaged, duplicated), verbatim

Fitness fields, per design (n = samples + elites, E = ``ppo.learning_epochs``), in
``generations/gen_G.npz`` (float64 arrays, NaN where missing) and in the ``history.jsonl`` record
(lists, null where missing):

- ``fitness`` (n,): task fitness (the task's ``episode_fitness``, ``eco.tasks``) of the
  deterministic evaluation rollout after the generation's learning; NaN where invalid (did not
  compile, or diverged in the evaluation rollout).
- ``rollout_fitness`` (n, E + 1): task fitness of every rollout of the generation, the E learning
  rollouts then the evaluation rollout (the last column equals ``fitness``); NaN where the design
  did not compile or froze in that rollout.
- ``peak_fitness`` (n,): the maximum over the design's finite rollout fitnesses, the paper's
  "peak fitness achieved by each design"; NaN where invalid. A design that froze only in learning
  rollouts is valid and its peak is over the rollouts it survived.
- ``told_fitness`` (n,): what CMA-ES was told: ``peak_fitness`` or ``fitness`` as
  ``evo.fitness_signal`` chooses (default ``peak``), times c^alpha under evo by demo (Eq. 9).

Morphological metrics per design: ``effective_limb_count``, ``mass_bias`` (the paper's voxel
units), ``mass_bias_m`` [m] and ``mass_bias_fraction`` (of the body's largest bounding-box edge),
the last two comparable across grids; population means of each in the history record.

The history record also holds ``best_fitness`` and ``mean_fitness`` (max and mean of ``fitness``
over the valid designs) and ``mean_peak_fitness`` (mean of ``peak_fitness`` over the valid
designs, the quantity of the paper's fitness curves; also in TensorBoard as
``evo/mean_peak_fitness``); null when no design is valid.

A generation is complete once its checkpoint is written; the order of writes is arrays, rollout,
history line (appended and fsynced), checkpoint (atomic, fsynced), so a run killed at any moment,
or cut off by a power failure, resumes from the last checkpoint and drops any history line
written after it; a history line is on disk before the checkpoint that counts it. A counted
generation whose line is lost or damaged (cut off, edited into a wrong type) gets its record back
on resume from the copy in ``generations/gen_G.npz`` (``RunDirectory.rebuild_record``): a record
is never skipped. Each history line and run.json carry a digest of their content (``digest``: the
first 16 hex digits of a SHA-256, ``eco.files.with_digest``), so that every reader tells a damaged
line or status file that is still JSON (a digit or a letter of a key flipped) from an intact one;
lines and files without a digest (written by an older eco) are read without the check.

One writer per run: ``Run.start`` and ``Run.resume`` hold an OS lock on ``.lock`` (released
when the process ends, however it ends); a second writer is refused with the holder's pid and
host. A new run directory is built as a hidden sibling ``.NAME.creating-XXXX`` and renamed into
place once its config and status are written, so a kill never leaves a half-made directory.
The records and array files themselves are read and written by ``eco.rundata`` (the typed
``GenerationRecord``, ``parse_history_line``, ``write_generation_arrays`` / ``read_generation_arrays``);
this module owns the directory: paths, lock, status, and the repair of history.jsonl on resume.
numpy only: the viewer imports this module.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from eco.files import append_line, atomic_write_json, atomic_write_text, fsync_directory, strip_digest, umask, with_digest
from eco.rundata import (LIST_FIELDS, NUMBER_FIELDS, GenerationRecord, HistoryLineError, LineRecord,  # noqa: F401
                         generation_name,
                         history_line, parse_history_line, read_generation_arrays, record_from_arrays, stored_record,
                         well_typed, write_generation_arrays)

CONFIG_FILE = "config.yaml"
STATUS_FILE = "run.json"
HISTORY_FILE = "history.jsonl"
CHECKPOINT_FILE = "checkpoints/last.pt"
LOCK_FILE = ".lock"
REMOVED_FILE = "history.removed.jsonl"
SUBDIRS = ("generations", "rollouts", "checkpoints")


class RunDirectoryError(ValueError):
    """A path is not a usable run directory; the message says why and what to do."""


class RunLock:
    """An exclusive OS lock (``fcntl.flock``) on ``RUN/.lock``, held until ``release`` or the
    process ends (a kill -9 included). Local file systems only: flock over NFS may not exclude."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self._fd: int | None = None

    @staticmethod
    def holder(path: Path) -> str:
        """Who the lock file says holds it ("pid N on host H since T"), as far as it tells."""
        try:
            info = json.loads(Path(path).read_text() or "{}")
            who = f"pid {info['pid']} on host {info['host']} (since {info['since']})"
        except (OSError, ValueError, KeyError, TypeError):
            return "another process (its lock file names no holder yet: it is starting)"
        if info["host"] == socket.gethostname() and isinstance(info["pid"], int) and not _alive(info["pid"]):
            return f"a process that is starting (the last holder the lock file names, {who}, has ended)"
        return who

    def acquire(self, announce: bool = True) -> "RunLock":
        """Take the lock or raise ``RunDirectoryError`` naming the holder; with ``announce`` write
        this process's pid and host into the lock file (else call ``announce`` once committed)."""
        try:
            import fcntl
        except ImportError:  # not POSIX: no lock (one writer is then up to the user)
            return self
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise RunDirectoryError(
                f"run directory {self.path.parent} is being written by {self.holder(self.path)}; one run "
                "directory takes one writer: wait for that process to end (or stop it), then resume"
            ) from None
        self._fd = fd
        if announce:
            self.announce()
        return self

    def announce(self) -> None:
        """Write this process's pid, host and the time into the held lock file."""
        if self._fd is None:
            return
        info = {"pid": os.getpid(), "host": socket.gethostname(), "since": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, (json.dumps(info) + "\n").encode(), 0)

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None

    @property
    def held(self) -> bool:
        return self._fd is not None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # exists, owned by someone else
        return True
    return True


def _is_interrupted_creation(path: Path) -> bool:
    """A directory an older eco left when killed while creating it: its subfolders, no config, no files at all."""
    return (path.is_dir() and not (path / CONFIG_FILE).exists() and any((path / sub).is_dir() for sub in SUBDIRS)
            and not any(p.is_file() for p in path.rglob("*")))


def _clear(path: Path) -> None:
    """Remove the empty folders (and a lock file) of an interrupted creation, deepest first."""
    for p in sorted(path.rglob("*"), key=lambda q: len(q.parts), reverse=True):
        if p.name == LOCK_FILE and p.is_file():
            p.unlink()
        elif p.is_dir():
            p.rmdir()


def _sweep_creations(path: Path) -> None:
    """Remove ``.NAME.creating-*`` siblings whose creator has died (their lock is free)."""
    for tmp in path.parent.glob(f".{path.name}.creating-*"):
        if not tmp.is_dir() or tmp.is_symlink():
            continue
        lock = RunLock(tmp / LOCK_FILE)
        try:
            lock.acquire()
        except RunDirectoryError:
            continue  # still being created by a live process
        lock.release()
        shutil.rmtree(tmp, ignore_errors=True)


class RunDirectory:
    """Paths and readers/writers of one run directory."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._lock: RunLock | None = None

    # ---- paths ---------------------------------------------------------------------------
    @property
    def config_path(self) -> Path:
        return self.path / CONFIG_FILE

    @property
    def status_path(self) -> Path:
        return self.path / STATUS_FILE

    @property
    def history_path(self) -> Path:
        return self.path / HISTORY_FILE

    @property
    def checkpoint_path(self) -> Path:
        return self.path / CHECKPOINT_FILE

    @property
    def tensorboard_path(self) -> Path:
        return self.path / "tensorboard"

    def generation_path(self, generation: int) -> Path:
        return self.path / "generations" / generation_name(generation)

    def rollout_path(self, generation: int) -> Path:
        return self.path / "rollouts" / generation_name(generation)

    # ---- creation / validation -------------------------------------------------------------
    @classmethod
    def check_new(cls, path: str | Path) -> None:
        """Refuse a path that holds something already (resume it instead). A directory an
        interrupted creation left (no config, no files) counts as empty."""
        path = Path(path)
        if path.exists() and not path.is_dir():
            raise RunDirectoryError(
                f"--out {path} is a file, not a directory: a run directory is a folder that eco run creates; "
                "choose another --out (a path that does not exist yet, or an empty folder)"
            )
        if path.exists() and any(path.iterdir()) and not _is_interrupted_creation(path):
            raise RunDirectoryError(
                f"run directory {path} already exists; pass --resume {path} to continue it, or choose another --out"
            )

    @classmethod
    def create(cls, path: str | Path, populate: Callable[["RunDirectory"], None] | None = None,
               keep_lock: bool = False) -> "RunDirectory":
        """A new run directory at ``path``, made atomically: built as a hidden sibling (subfolders,
        then ``populate(run)``, which writes config and status), then renamed into place. Refuses a
        non-empty existing one (resume it instead). With ``keep_lock`` the returned directory holds
        its writer lock (``Run.start``)."""
        path = Path(path)
        cls.check_new(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        _sweep_creations(path)
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.creating-", dir=path.parent))
        os.chmod(tmp, 0o777 & ~umask())  # mkdtemp makes 0700; a run directory gets mkdir's mode
        run = cls(tmp)
        try:
            run._lock = RunLock(tmp / LOCK_FILE).acquire()
            for sub in SUBDIRS:
                (tmp / sub).mkdir()
            if populate is not None:
                populate(run)
            if _is_interrupted_creation(path):
                _clear(path)
            try:
                os.rename(tmp, path)  # replaces an empty directory; fails on a non-empty one
            except OSError as err:
                raise RunDirectoryError(
                    f"run directory {path} was created by another process while this one was being made "
                    f"({err.strerror}); choose another --out, or --resume {path}"
                ) from None
        except BaseException:
            run.release()
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        fsync_directory(path.parent)
        run.path = path
        if not keep_lock:
            run.release()
        return run

    @classmethod
    def open(cls, path: str | Path) -> "RunDirectory":
        """An existing run directory (it must hold a config)."""
        run = cls(path)
        if not run.path.is_dir():
            raise RunDirectoryError(f"{run.path} is not a directory; expected a run directory written by python -m eco.run")
        if not run.config_path.is_file():
            if _is_interrupted_creation(run.path):
                raise RunDirectoryError(
                    f"{run.path} is not a run directory yet: it has no {CONFIG_FILE}, its creation was interrupted before "
                    f"any file was written, so there is nothing to resume; start the run again with --out {run.path} "
                    "(it accepts this directory)"
                )
            raise RunDirectoryError(
                f"{run.path} is not a run directory: it has no {CONFIG_FILE} (written by python -m eco.run)"
            )
        return run

    # ---- the writer lock ----------------------------------------------------------------------
    def lock(self, announce: bool = True) -> None:
        """Become the run's one writer (``RunLock``); ``RunDirectoryError`` names the current one.
        ``announce=False`` leaves the lock file's contents as they are until ``announce()`` (a
        resume refused for another reason then changes no file)."""
        if self._lock is None or not self._lock.held:
            self._lock = RunLock(self.path / LOCK_FILE).acquire(announce=announce)

    def announce(self) -> None:
        if self._lock is not None:
            self._lock.announce()

    def release(self) -> None:
        if self._lock is not None:
            self._lock.release()

    # ---- status ------------------------------------------------------------------------------
    def write_status(self, drop: tuple[str, ...] = (), **fields: Any) -> None:
        """Update run.json with ``fields``, removing the keys in ``drop`` (written with its digest)."""
        status = self.read_status()
        status.update(fields)
        for key in drop:
            status.pop(key, None)
        atomic_write_json(self.status_path, with_digest(status))

    def stop_for(self, err: BaseException, resume: str) -> "DiskFullError | None":
        """After ``err`` ended a run: a full disk or an interruption (Ctrl-C) marks run.json ``stopped``,
        with why and ``resume`` (the command that continues it); on a disk too full even for that, it
        stays as it was. Returns the ``DiskFullError`` ("disk full at <path>") to raise for a full disk,
        else None (re-raise ``err``)."""
        from eco.files import DiskFullError, is_disk_full

        full = err if isinstance(err, DiskFullError) else (
            DiskFullError(getattr(err, "filename", None) or self.path) if is_disk_full(err) else None)
        reason = str(full) if full is not None else ("interrupted" if isinstance(err, KeyboardInterrupt) else None)
        if reason is not None:
            try:
                self.write_status(status="stopped", stopped=time.strftime("%Y-%m-%dT%H:%M:%S%z"), reason=reason,
                                  resume=resume)
            except (OSError, RunDirectoryError):
                pass
        return full

    def read_status(self, strict: bool = False) -> dict[str, Any]:
        """run.json as a dict (without its digest); {} when there is none. A run.json that is not a
        JSON object (garbage bytes, a list, a number, cut off) or does not match its digest (a bit
        flip that left it JSON, an edit) reads as {}, or with ``strict`` (a resume, before it takes
        the run) is refused (``RunDirectoryError``) with what to do."""
        try:
            raw = self.status_path.read_bytes()
        except FileNotFoundError:
            return {}
        except OSError as err:
            if not strict:
                return {}
            raise RunDirectoryError(f"{self.status_path} cannot be read: {err.strerror or err}") from None
        try:
            status = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):
            status, what = None, f"is not JSON text ({len(raw)} bytes)"
        else:
            what = f"holds a JSON {_json_kind(status)}, not an object"
        if strip_digest(status) is False:
            status, what = None, "does not match its digest (damaged, or edited by hand)"
        if not isinstance(status, dict):
            if not strict:
                return {}
            raise RunDirectoryError(
                f"{self.status_path} {what}: it is the run's status file (status, start time, eco version), "
                f"damaged or replaced; restore it from a copy, or delete it and run the command again (a resume "
                f"writes a new one)"
            )
        return status

    # ---- history -----------------------------------------------------------------------------
    def scan_history(self) -> tuple[list[tuple[int, str, dict[str, Any]]], list[tuple[int, str]]]:
        """Every line of ``history.jsonl``: ``(intact, damaged)``, intact ``(line number, text, record)``
        (a JSON object with an integer ``generation`` whose ``NUMBER_FIELDS`` are numbers or null,
        ``LIST_FIELDS`` lists, and whose digest, where it has one, matches; the record without
        its digest), damaged ``(line number, text)``; lines from 1."""
        if not self.history_path.is_file():
            return [], []
        intact, damaged = [], []
        text = self.history_path.read_bytes().decode("utf-8", errors="replace")
        for number, line in enumerate(text.split("\n"), start=1):
            if not line.strip():
                continue
            try:
                record = parse_history_line(line)
            except HistoryLineError:
                record = None
            if record is not None and well_typed(record):
                intact.append((number, line, record))
            else:
                damaged.append((number, line))
        return intact, damaged

    def read_history(self) -> list[dict[str, Any]]:
        """Every intact history record, in file order; a damaged line (a run being written has a
        partial last one) is skipped without losing the records after it."""
        return [record for _, _, record in self.scan_history()[0]]

    def read_records(self, kind: type[LineRecord] = GenerationRecord) -> list[LineRecord]:
        """``read_history`` as typed records: ``eco.rundata.GenerationRecord`` (a run's),
        ``IterationRecord`` (a pretraining's) or ``LineRecord`` (generation and best fitness of either)."""
        return [kind.from_dict(record) for record in self.read_history()]

    def append_history(self, record: "LineRecord | dict[str, Any]") -> None:
        """Append one record's line (``LineRecord.to_json_line``: with its digest) and fsync it
        (before the checkpoint that counts it is written)."""
        line = record.to_json_line() if isinstance(record, LineRecord) else history_line(record)
        append_line(self.history_path, line)

    def truncate_history(self, generations: int,
                         rebuild: Callable[[int], tuple[dict[str, Any] | None, str]] | None = None,
                         kept_in: str = "generations/gen_G.npz") -> list[str]:
        """Keep the records of generations < ``generations`` (after a resume); returns notes for the user.

        Every intact line of those generations is kept verbatim, in order. Damaged lines and
        repeated records of one generation are moved, verbatim, to ``history.removed.jsonl``;
        lines of generations >= ``generations`` (not counted by the checkpoint; the resumed run
        writes them again) are dropped. A counted generation left without a record is rebuilt
        (``rebuild(g)``, by default ``rebuild_record``; ``kept_in`` names where it keeps its copies)
        and put in its place. The notes say what was moved, what was rebuilt and which generations
        (their file missing or damaged too) could not be."""
        rebuild = rebuild or self.rebuild_record
        intact, damaged = self.scan_history()
        kept, seen, repeated = [], set(), []
        for number, line, record in intact:
            g = record["generation"]
            if g >= generations:
                continue
            if g in seen:
                repeated.append((number, line))
                continue
            seen.add(g)
            kept.append((g, line))
        notes = []
        removed = sorted(damaged + repeated)
        if removed:
            for _, line in removed:
                append_line(self.path / REMOVED_FILE, line)
            lines = ", ".join(str(n) for n, _ in removed)
            what = ([f"{len(damaged)} damaged"] if damaged else []) + ([f"{len(repeated)} repeated"] if repeated else [])
            notes.append(f"{self.history_path}: moved {' and '.join(what)} line(s) (line {lines}) to {REMOVED_FILE}; "
                         "every intact record is kept")
        missing = sorted(set(range(generations)) - seen)
        exact, partial, lost = [], [], []
        for g in missing:  # a record the checkpoint counts is never skipped: rebuild it from the generation's file
            record, how = rebuild(g)
            if record is None:
                lost.append((g, how))
                continue
            (exact if how == "exact" else partial).append(g)
            line = history_line(record)
            at = next((i for i, (h, _) in enumerate(kept) if h > g), len(kept))
            kept.insert(at, (g, line))
        if exact:
            notes.append(f"{self.history_path} had no record of generation(s) {_ranges(exact)} although the checkpoint "
                         f"counts {generations}: rebuilt from the record kept in {kept_in} (exact)")
        if partial:
            notes.append(f"{self.history_path} had no record of generation(s) {_ranges(partial)} although the checkpoint "
                         f"counts {generations}: rebuilt from the arrays of generations/gen_G.npz (written by an older "
                         "eco: fitness, validity, routing and metrics; no PPO statistics, sigma or wall times)")
        for g, why in lost:
            notes.append(f"{self.history_path} has no record of generation {g} although the checkpoint counts "
                         f"{generations}, and it cannot be rebuilt: {why}; the run goes on, that generation stays "
                         f"without a record (restore the file from a copy and resume again to rebuild it)")
        atomic_write_text(self.history_path, "".join(line + "\n" for _, line in kept))
        return notes

    def rebuild_record(self, generation: int) -> tuple[dict[str, Any] | None, str]:
        """The history record of ``generation`` from ``generations/gen_G.npz``: ``(record, "exact")``
        from the copy of its record the loop stores there (``record``, one JSON line), else
        ``(record, "partial")`` from its arrays (a file of an older eco: no ``ppo``, ``seconds`` or
        ``sigma``; ``rebuilt`` says so), else ``(None, why)``."""
        path = self.generation_path(generation)
        if not path.is_file():
            return None, f"{path} is missing"
        try:
            arrays = self.load_generation(generation)
        except Exception as err:  # noqa: BLE001 (a damaged npz: zip, header or value errors of any kind)
            return None, f"{path} cannot be read ({type(err).__name__})"
        record = stored_record(arrays, generation)
        if record is not None:
            return record, "exact"
        try:
            return record_from_arrays(generation, arrays), "partial"
        except (KeyError, ValueError, TypeError, IndexError) as err:
            return None, f"{path} lacks what a record needs ({type(err).__name__}: {str(err)[:120]})"

    # ---- per-generation arrays -----------------------------------------------------------------
    def save_generation(self, generation: int, **arrays: np.ndarray) -> None:
        """``generations/gen_G.npz`` (``eco.rundata.write_generation_arrays``)."""
        write_generation_arrays(self.generation_path(generation), **arrays)

    def load_generation(self, generation: int, **options: Any) -> dict[str, np.ndarray]:
        """The arrays of ``generations/gen_G.npz`` (``eco.rundata.read_generation_arrays``: ``keys``, ``skip``)."""
        return read_generation_arrays(self.generation_path(generation), **options)

    def save_rollout(self, generation: int, **arrays: np.ndarray) -> None:
        write_generation_arrays(self.rollout_path(generation), **arrays)

    def load_rollout(self, generation: int) -> dict[str, np.ndarray]:
        return read_generation_arrays(self.rollout_path(generation))

    def generations_on_disk(self) -> list[int]:
        """Generation numbers whose array file exists, sorted."""
        folder = self.path / "generations"
        if not folder.is_dir():
            return []
        out = []
        for f in folder.glob("gen_*.npz"):
            try:
                out.append(int(f.stem.split("_")[1]))
            except (IndexError, ValueError):
                continue
        return sorted(out)


def _json_kind(value: Any) -> str:
    return {list: "list", str: "string", bool: "boolean", type(None): "null"}.get(type(value), "number")


def _ranges(numbers: list[int]) -> str:
    """[1, 2, 3, 7] -> "1-3, 7"."""
    out, start = [], None
    for i, n in enumerate(numbers):
        if start is None:
            start = n
        if i + 1 == len(numbers) or numbers[i + 1] != n + 1:
            out.append(str(start) if start == n else f"{start}-{n}")
            start = None
    return ", ".join(out)
