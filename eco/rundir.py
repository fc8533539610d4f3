"""A run folder: what every eco process that trains into a folder shares, whatever it trains.

``eco run`` (``eco.run.rundir.RunDirectory``: generations, rollouts), ``eco pretrain`` and
``eco genome train`` (``eco.genome.train.VAERunDirectory``) write run folders of one format::

    RUN/
      config.yaml            the resolved config (every field, defaults included)
      run.json               status: "running" | "stopped" | "finished", start time, ``provenance`` (the
                             code that made it, ``eco.provenance``; a resume appends to
                             ``provenance_resumed``), what the run adds; with its digest
      history.jsonl          one JSON line per record (a typed ``eco.rundata.LineRecord``: a generation,
                             a pretraining iteration, a logged VAE step), each carrying its own digest
      history.removed.jsonl  lines a resume took out of history.jsonl (damaged, repeated), verbatim
      tensorboard/           TensorBoard scalars (``tensorboard_writer``)
      .lock                  held (``flock``) by the one process writing the run: its pid and host
      CHECKPOINT             the run's checkpoint (``RunDirectory.CHECKPOINT_FILE``), written last

One writer per run folder: ``start_run_directory`` and ``resume_run_directory`` hold an OS lock on
``.lock`` (released when the process ends, however it ends); a second writer is refused with the
holder's pid and host. A new folder is built as a hidden sibling ``.NAME.creating-XXXX`` and
renamed into place once its config and status are written, so a kill never leaves a half-made
folder. A record is counted once the checkpoint after it is written (history line appended and
fsynced first): a resume keeps the lines the checkpoint counts, drops those written after it
(the resumed run writes them again) and moves damaged or repeated ones, verbatim, to
``history.removed.jsonl``; nothing intact is lost. A full disk or an interruption (Ctrl-C) marks
run.json ``stopped`` with the command that resumes (``RunDirectory.stop_for``).

Each history line and run.json carry a digest of their content (``digest``: the first 16 hex
digits of a SHA-256, ``eco.files.with_digest``), so that every reader tells a damaged line that is
still JSON from an intact one; lines and files of an eco from before the digests carry none and
are read as before. The records themselves are typed and read by ``eco.rundata``.

The lowest layer that knows run folders (``eco.files``, ``eco.provenance``, ``eco.rundata`` and
PyYAML; torch only inside ``tensorboard_writer``): ``eco.genome`` and ``eco.run`` both build on it,
and the viewer reads through it.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, TypeVar

from eco.files import (
    DiskFullError,
    append_line,
    atomic_write_json,
    atomic_write_text,
    fsync_directory,
    is_disk_full,
    strip_digest,
    sweep_temporaries,
    umask,
    with_digest,
)
from eco.rundata import GenerationRecord, HistoryLineError, LineRecord, history_line, parse_history_line, well_typed

CONFIG_FILE = "config.yaml"
STATUS_FILE = "run.json"
HISTORY_FILE = "history.jsonl"
LOCK_FILE = ".lock"
REMOVED_FILE = "history.removed.jsonl"
TENSORBOARD_FOLDER = "tensorboard"

T = TypeVar("T")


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


def _is_interrupted_creation(path: Path, subdirs: tuple[str, ...]) -> bool:
    """A directory an older eco left when killed while creating it: its subfolders, no config, no files at all."""
    return (path.is_dir() and not (path / CONFIG_FILE).exists() and any((path / sub).is_dir() for sub in subdirs)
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
    """Paths, writer lock, status and history of one run folder. A kind of run names its checkpoint
    (``CHECKPOINT_FILE``), the subfolders a new folder gets (``SUBDIRS``), the command that writes it
    (``WRITER``, named in messages) and whether every step the checkpoint counts has a record
    (``DENSE_HISTORY``): ``eco.run.rundir.RunDirectory``, ``eco.genome.train.VAERunDirectory``."""

    CHECKPOINT_FILE = "checkpoint.pt"
    SUBDIRS: tuple[str, ...] = ()
    WRITER = "eco"
    DENSE_HISTORY = True
    """Whether every generation below the count the checkpoint gives has a history record (a run's
    generations, a pretraining's iterations): a resume then rebuilds a counted record whose line is
    lost (``rebuild_record``) or notes it. False where records are kept only at some steps (a VAE
    training's logged steps): a resume then only drops, keeps and moves lines."""
    PARTIAL_REBUILD = "rebuilt in part"
    """How ``truncate_history`` describes a record ``rebuild_record`` returned as "partial"."""
    RECORDS_KEPT_IN = "the run's copies"
    """Where ``rebuild_record`` reads (named in ``truncate_history``'s notes)."""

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
        return self.path / self.CHECKPOINT_FILE

    @property
    def tensorboard_path(self) -> Path:
        return self.path / TENSORBOARD_FOLDER

    # ---- creation / validation -------------------------------------------------------------
    @classmethod
    def check_new(cls, path: str | Path) -> None:
        """Refuse a path that holds something already (resume it instead). A directory an
        interrupted creation left (no config, no files) counts as empty."""
        path = Path(path)
        if path.exists() and not path.is_dir():
            raise RunDirectoryError(
                f"--out {path} is a file, not a directory: a run directory is a folder that {cls.WRITER} creates; "
                "choose another --out (a path that does not exist yet, or an empty folder)"
            )
        if path.exists() and any(path.iterdir()) and not _is_interrupted_creation(path, cls.SUBDIRS):
            raise RunDirectoryError(
                f"run directory {path} already exists; pass --resume {path} to continue it, or choose another --out"
            )

    @classmethod
    def create(cls, path: str | Path, populate: Callable[["RunDirectory"], None] | None = None,
               keep_lock: bool = False) -> "RunDirectory":
        """A new run directory at ``path``, made atomically: built as a hidden sibling (subfolders,
        then ``populate(run)``, which writes config and status), then renamed into place. Refuses a
        non-empty existing one (resume it instead). With ``keep_lock`` the returned directory holds
        its writer lock (``start_run_directory``)."""
        path = Path(path)
        cls.check_new(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        _sweep_creations(path)
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.creating-", dir=path.parent))
        os.chmod(tmp, 0o777 & ~umask())  # mkdtemp makes 0700; a run directory gets mkdir's mode
        run = cls(tmp)
        try:
            run._lock = RunLock(tmp / LOCK_FILE).acquire()
            for sub in cls.SUBDIRS:
                (tmp / sub).mkdir()
            if populate is not None:
                populate(run)
            if _is_interrupted_creation(path, cls.SUBDIRS):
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
            raise RunDirectoryError(f"{run.path} is not a directory; expected a run directory written by {cls.WRITER}")
        if not run.config_path.is_file():
            if _is_interrupted_creation(run.path, cls.SUBDIRS):
                raise RunDirectoryError(
                    f"{run.path} is not a run directory yet: it has no {CONFIG_FILE}, its creation was interrupted before "
                    f"any file was written, so there is nothing to resume; start the run again with --out {run.path} "
                    "(it accepts this directory)"
                )
            raise RunDirectoryError(
                f"{run.path} is not a run directory: it has no {CONFIG_FILE} (written by {cls.WRITER})"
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

    def stop_for(self, err: BaseException, resume: str) -> DiskFullError | None:
        """After ``err`` ended a run: a full disk or an interruption (Ctrl-C) marks run.json ``stopped``,
        with why and ``resume`` (the command that continues it); on a disk too full even for that, it
        stays as it was. Returns the ``DiskFullError`` ("disk full at <path>") to raise for a full disk,
        else None (re-raise ``err``)."""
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
        ``IterationRecord`` (a pretraining's), ``TrainingStepRecord`` (a VAE training's) or
        ``LineRecord`` (generation and best fitness of any)."""
        return [kind.from_dict(record) for record in self.read_history()]

    def append_history(self, record: "LineRecord | dict[str, Any]") -> None:
        """Append one record's line (``LineRecord.to_json_line``: with its digest) and fsync it
        (before the checkpoint that counts it is written)."""
        line = record.to_json_line() if isinstance(record, LineRecord) else history_line(record)
        append_line(self.history_path, line)

    def truncate_history(self, generations: int,
                         rebuild: Callable[[int], tuple[dict[str, Any] | None, str]] | None = None,
                         kept_in: str | None = None) -> list[str]:
        """Keep the records of generations < ``generations`` (after a resume); returns notes for the user.

        Every intact line of those generations is kept verbatim, in order. Damaged lines and
        repeated records of one generation are moved, verbatim, to ``history.removed.jsonl``;
        lines of generations >= ``generations`` (not counted by the checkpoint; the resumed run
        writes them again) are dropped. In a dense history (``DENSE_HISTORY``) a counted generation
        left without a record is rebuilt (``rebuild(g)``, by default ``rebuild_record``; ``kept_in``
        names where it keeps its copies, by default ``RECORDS_KEPT_IN``) and put in its place. The notes say what was moved, what
        was rebuilt and which generations (their copy missing or damaged too) could not be."""
        rebuild, kept_in = rebuild or self.rebuild_record, kept_in or self.RECORDS_KEPT_IN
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
        missing = sorted(set(range(generations)) - seen) if self.DENSE_HISTORY else []
        exact, partial, lost = [], [], []
        for g in missing:  # a record the checkpoint counts is never skipped: rebuild it from its copy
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
                         f"counts {generations}: {self.PARTIAL_REBUILD}")
        for g, why in lost:
            notes.append(f"{self.history_path} has no record of generation {g} although the checkpoint counts "
                         f"{generations}, and it cannot be rebuilt: {why}; the run goes on, that generation stays "
                         f"without a record (restore the file from a copy and resume again to rebuild it)")
        atomic_write_text(self.history_path, "".join(line + "\n" for _, line in kept))
        return notes

    def rebuild_record(self, generation: int) -> tuple[dict[str, Any] | None, str]:
        """The history record of ``generation`` from a copy the run keeps: ``(record, "exact")``,
        ``(record, "partial")``, or ``(None, why)``; a run folder of this class keeps none."""
        return None, "this run keeps no copy of its records"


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


# ---- a writer's life: start, resume, TensorBoard ------------------------------------------------
def create_run_directory(out: str | Path, config: Any, directory: type[RunDirectory] = RunDirectory,
                         **status: Any) -> RunDirectory:
    """A new run folder (a ``directory``) at ``out`` holding ``config.yaml`` (``config``, a config
    dataclass: every field) and ``run.json`` (``status="running"``, the start time, ``provenance``
    and ``status``), made atomically; it holds its writer lock (release it when the run ends).
    Refused (``RunDirectoryError``) if ``out`` is not empty."""
    import yaml

    from eco import provenance
    from eco.config import to_dict

    def populate(run_dir: RunDirectory) -> None:
        atomic_write_text(run_dir.config_path, yaml.safe_dump(to_dict(config), sort_keys=False))
        run_dir.write_status(status="running", started=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                             provenance=provenance.capture(), **status)

    return directory.create(out, populate, keep_lock=True)


def start_run_directory(out: str | Path, make: Callable[[RunDirectory], T], status: Callable[[T], dict[str, Any]],
                        directory: type[RunDirectory] = RunDirectory) -> T:
    """A new run in ``out``: refused (``RunDirectoryError``) if ``out`` is not empty, then the run is
    made with ``make(directory(out))`` (everything that can refuse its config or its starting
    files runs before anything is written), then its folder is created (``create_run_directory``
    with ``run.config`` and ``status(run)``: atomically, its writer lock held) and set as
    ``run.dir``. ``Run.start``, ``Pretraining.start`` and a new VAE training start here."""
    directory.check_new(out)
    run = make(directory(out))
    run.dir = create_run_directory(out, run.config, directory, **status(run))  # type: ignore[attr-defined]
    return run


def resume_run_directory(path: str | Path, device: str | None, make: Callable[[dict[str, Any], RunDirectory], T],
                         counted: Callable[[T], int], directory: type[RunDirectory] = RunDirectory) -> T:
    """Reopen the run folder (a ``directory``) at ``path`` as its one writer; returns the run, its ``notes`` set.

    Takes the writer lock first (``RunDirectoryError`` naming the holder if another process has
    it; nothing is changed then), reads ``config.yaml`` (``device`` replaces its device when given),
    makes the run with ``make(config_dict, run_dir)`` and, when the checkpoint exists, calls its
    ``_load_checkpoint()``; if either raises, the lock is released and nothing is changed. Then:
    temporary files of killed writes are removed, the history keeps the records of the
    ``counted(run)`` generations the checkpoint counts (``RunDirectory.truncate_history``: every
    intact line verbatim, damaged or repeated ones moved to ``history.removed.jsonl``, in a dense
    history a counted record left without a line rebuilt from its copy: ``run.rebuild_record(generation)``
    where the run has one, else the directory's), each repair is printed to stderr as ``eco: NOTE``
    and kept in ``run.notes``, and ``run.json`` says ``running`` again."""
    import yaml

    from eco import provenance

    run_dir = directory.open(path)
    run_dir.read_status(strict=True)  # a damaged run.json is refused before anything is touched
    run_dir.lock(announce=False)  # the holder's name is written once the checkpoint is accepted
    try:
        data = yaml.safe_load(run_dir.config_path.read_text())
        if device is not None:
            data["device"] = device
        run = make(data, run_dir)
        if run_dir.checkpoint_path.is_file():
            run._load_checkpoint()  # type: ignore[attr-defined]
    except BaseException:
        run_dir.release()
        raise
    run_dir.announce()
    notes = []
    swept = sweep_temporaries(run_dir.path)
    if swept:
        names = ", ".join(str(p.relative_to(run_dir.path)) for p in swept[:4]) + (" ..." if len(swept) > 4 else "")
        notes.append(f"removed {len(swept)} temporary file(s) of interrupted writes: {names}")
    # a run that keeps its records' copies elsewhere than the directory's (the pretraining's
    # records/) names them: rebuild_record(generation) and records_kept_in
    notes += run_dir.truncate_history(counted(run), getattr(run, "rebuild_record", None),
                                      getattr(run, "records_kept_in", None))
    for note in notes:
        print(f"eco: {note}", file=sys.stderr, flush=True)
    resumed = run_dir.read_status().get("provenance_resumed")
    resumed = (resumed if isinstance(resumed, list) else []) + [
        dict(provenance.capture(), resumed=time.strftime("%Y-%m-%dT%H:%M:%S%z"))]  # a resume may run newer code
    run_dir.write_status(status="running", drop=("stopped", "reason", "resume"), provenance_resumed=resumed)
    run.notes = notes  # type: ignore[attr-defined]
    return run


def tensorboard_writer(path: Path, purge_step: int):
    """A TensorBoard ``SummaryWriter`` on ``path`` that drops events from ``purge_step`` on (written
    by an interrupted process after its last checkpoint); False when tensorboard is not installed."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is optional at run time
        return False
    return SummaryWriter(str(path), purge_step=purge_step)
