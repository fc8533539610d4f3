"""Fault injection shared by the tests, and the recorder of what they tried and what was handled.

A plain module beside the tests (``tests/`` is on ``sys.path``: pyproject.toml's ``pythonpath``).

**Injection.** ``FileEvents`` replaces ``eco.files.os`` with a proxy that logs the primitives a
write is made of and can kill the process at the N-th (``SimulatedKill``: no later write, no
clean-up) or fail a path's write with an errno (ENOSPC without a full filesystem). ``flipped``,
``bit_flips``, ``zip_field_bits`` and ``cuts`` make bit flips and truncations of a file's bytes;
``files`` and ``temporaries`` say what a directory holds. ``fake_evaluate`` / ``patch_fast_run``
make ``eco.run``'s loop fast and deterministic (it still draws every random stream and steps
AdamW), so that "resumed == uninterrupted" checks the whole checkpoint.

**Recorder.** Every fault test reports each case it tries under a row of ``ROWS`` (what was done,
and what "handled" means there): either the whole test is one case (``@pytest.mark.fault(ROW)``:
handled when the test passes) or each case is a block ``with faults.case(ROW, label):`` of the
``faults`` fixture (tests/conftest.py), handled when the block's assertions held. A case that
fails is counted as tried and not handled, the test goes on with its other cases and fails at the
end naming each failed case: "handled < tried" in the report always comes with a failed test.
``pytest --fault-report PATH`` writes the session's counts as JSON (``Recorder.summary``), from
which ``scripts/fault_table.py`` renders the table of docs/reliability.md (``make fault-report``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import random
import struct
import subprocess
import sys
import types
from pathlib import Path
from typing import Iterator

import numpy as np
import pytest

import eco.files


# ---- the rows of the table ------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Row:
    group: str
    """The kind of fault: kill, bit flips and truncations, damaged content, two writers, disk full, other."""
    fault: str
    """What the tests did (markdown)."""
    check: str
    """What the tests assert for each case ("handled" means these held)."""


KILL, FLIP, DAMAGE, WRITERS, FULL, OTHER = ("kill", "bit flips and truncations", "damaged or crafted content",
                                            "two writers", "disk full", "other")

ROWS: dict[str, Row] = {
    # -- kills
    "kill-run-file-events": Row(KILL, "`eco run` (3 generations) killed at each file event of the run (the process "
                                "dies at an `eco.files` primitive: no later write, no clean-up, its lock released): "
                                "creation, every write, fsync and rename of the three generations, the finish",
                                "resumed (or restarted, when killed while creating) history equals the uninterrupted "
                                "run's record for record; no temporary file left; status finished"),
    "kill-run-process": Row(KILL, "kill -9 of the real `eco run` process inside generation 1",
                            "`--resume` exits 0 and its history equals the uninterrupted run's"),
    "kill-pretrain-file-events": Row(KILL, "`python -m eco.run.pretrain` (3 iterations) killed at each file event: "
                                     "creation, every write, fsync and rename of the three iterations, the finish",
                                     "resumed (or restarted) history, `expert.pt` and `expert.json`'s validation equal "
                                     "the uninterrupted run's; no temporary file left; status finished"),
    "kill-sweep-trial": Row(KILL, "kill -9 of an `eco sweep` trial inside its generation 1",
                            "the sweep reports the trial failed (SIGKILL, its log); the rerun resumes it to the "
                            "uninterrupted history"),
    # -- bit flips and truncations
    "flip-run-checkpoint": Row(FLIP, "`checkpoints/last.pt` of a run: 10 random bits, the first byte, a header byte, "
                               "the last bit; cut to 0, 10, 40, 100 bytes, half, all but one",
                               "`eco run --resume` refused in one line naming the file; no file changed"),
    "flip-run-history": Row(FLIP, "`history.jsonl` of a finished run: random bits, a digit, a letter of a key, the "
                            "digest, a newline; cut at random offsets", "`eco run --resume` restores every line "
                            "verbatim (a damaged line moved verbatim to `history.removed.jsonl`, its record rebuilt "
                            "from `generations/gen_G.npz`)"),
    "flip-run-generation": Row(FLIP, "`generations/gen_00001.npz` whose history line is lost: random bits, one bit of "
                               "every field of the zip's first local header, central directory record and end "
                               "record; cuts", "`eco run --resume` rebuilds the record equal to the lost line, or "
                               "names generation 1 and the file as not rebuildable; the npz unchanged"),
    "flip-run-status": Row(FLIP, "`run.json`: random bits; cuts", "`eco run --resume` refused in one line naming "
                           "run.json and what to do; no file changed"),
    "flip-run-files-viewer": Row(FLIP, "`generations/gen_00000.npz`, `rollouts/gen_00000.npz` (random bits, every "
                                 "zip header field, cuts), `history.jsonl`, `run.json` (random bits, cuts) of a run "
                                 "read by the viewer (`RunView`: status, history, every generation and rollout)",
                                 "what the viewer shows equals what it shows of the undamaged run, or a note names "
                                 "the damaged file; no traceback; no file changed"),
    "flip-run-files-analysis": Row(FLIP, "the same damaged files read by `eco.analysis` (`load_trial`: history, "
                                   "generations, latents, label grids, rollouts)",
                                   "what it reads equals what it reads of the undamaged run, or a note names the "
                                   "damaged file; no traceback; no file changed"),
    "flip-run-files-export": Row(FLIP, "the same damaged npz files and run.json exported (`eco export --animate` "
                                 "of generation 0's best design)", "the same USD file as from the undamaged run, or "
                                 "exit 2 with one line naming the file and nothing written"),
    "flip-pretrain-checkpoint": Row(FLIP, "`checkpoints/last.pt` of a pretraining run: random bits, the first byte, "
                                    "the last bit; cuts", "`python -m eco.run.pretrain --resume` exits 2 with one "
                                    "line naming the file; no file changed"),
    "flip-pretrain-history": Row(FLIP, "`history.jsonl` of a pretraining run: random bits; cuts",
                                 "`eco.analysis.pretrain` reads the same validations or notes the damaged line; "
                                 "`--resume` restores every line verbatim (the record rebuilt from "
                                 "`records/iteration_N.json`)"),
    "flip-pretrain-records": Row(FLIP, "`records/iteration_000002.json` with iteration 2's history line cut off: "
                                 "random bits; cuts", "`--resume` rebuilds the line verbatim, or names iteration 2's "
                                 "record as not rebuildable; never a different record"),
    "flip-pretrain-warm-start": Row(FLIP, "`warm_start.json` of a pretraining run: random bits; cuts",
                                    "`eco.analysis.pretrain` reads the warm start's validation equal to the "
                                    "undamaged one, or notes the file and leaves it out"),
    "flip-expert": Row(FLIP, "an expert file (`GraphTransformerExpert.save`, `expert.pt`, `demo.pretrained_expert`): "
                       "random bits, the first and last byte; cuts", "`GraphTransformerExpert.load` and "
                       "`MixturePolicy.load_expert` refuse in one line naming the file; the file unchanged"),
    "flip-expert-sidecar": Row(FLIP, "an expert's `.json` sidecar: random bits; cuts; garbage",
                               "no reader depends on it: the expert loads with the same weights; the pretraining "
                               "resume is not affected"),
    "flip-vae": Row(FLIP, "a VAE checkpoint (`eco.statefile` `eco.genome.vae/2`): random bits, the first byte, the "
                    "digest, the last bit; cuts", "`load_vae` refuses in one line naming the file, and `eco run "
                    "vae_checkpoint=FILE` exits 2 with that line and no run folder; the file unchanged"),
    "flip-vae-sidecar": Row(FLIP, "a VAE's `.json` sidecar: random bits; cuts; a list",
                            "`eco genome usage --write-sidecar` writes a whole sidecar (a flip that leaves valid JSON "
                            "is kept: a sidecar carries no digest) or exits 2 with one line naming it, before any "
                            "work; the checkpoint still loads"),
    "flip-sweep-files": Row(FLIP, "a finished sweep's `status.json` and a trial's attempt record "
                            "(`logs/C/seed-K.json`): random bits; cuts; a list",
                            "the rerun exits 0, skips the finished trial and writes a whole status.json; the trial "
                            "directory unchanged; the attempt record read as written or as none; "
                            "`eco.analysis.compact` completes"),
    "flip-statefile": Row(FLIP, "every 7th bit of a 201-byte state file", "`eco.statefile.loads` refuses it"),
    # -- damaged or crafted content
    "crafted-run-checkpoint": Row(DAMAGE, "crafted run checkpoints: a torch pickle with a `__reduce__` payload; pickle "
                                  "bytes as a uint8 array; a key naming `os.system` (digest re-sealed); forged CMA-ES "
                                  "fields; generation -3, 10**6, `true`; a CMA-ES generation count off; `aliases` / "
                                  "`views` naming `ask`; NaN weights; an infinite optimiser moment",
                                  "refused in one line, nothing ran (marker file absent), no file changed"),
    "forged-statefile": Row(DAMAGE, "forged state-file headers with a valid digest (a bad array reference, object "
                            "dtype, unknown library, bytes outside the blob, wrong size, a `__reduce__` tag, a bad "
                            "float)", "`eco.statefile.loads` refuses it, naming what is wrong"),
    "damaged-run-history": Row(DAMAGE, "`history.jsonl` of `eco run`: a line cut in the middle, a lost line, a cut-off "
                               "last line, a value of the wrong type, the line of an older run's generation, a lost "
                               "line whose npz is gone too", "every intact record kept verbatim, the damaged line "
                               "moved aside verbatim, the record rebuilt (or named as not rebuildable)"),
    "damaged-run-status": Row(DAMAGE, "`run.json` a list, garbage bytes, cut off, a number",
                              "`eco run --resume` refused in one line naming run.json and what to do; no file changed"),
    "damaged-pretrain-history": Row(DAMAGE, "`history.jsonl` of a pretraining run: a torn line after the checkpoint, "
                                    "a bit-flipped and a cut-off counted line", "every intact record kept verbatim, "
                                    "the damaged lines moved aside verbatim, the records rebuilt"),
    "damaged-files-viewer": Row(DAMAGE, "damaged run files into the viewer: history lines of wrong types or edited "
                                "under their digest, run.json / config.yaml garbage, lists or edited, npz arrays of "
                                "wrong shapes, ranges, dtypes, cut off",
                                "the viewer starts, shows every generation and rollout, a note names the file"),
    "damaged-files-export": Row(DAMAGE, "the same damaged run files into `eco export`",
                                "exit 0 with the file written, or exit 2 in one line and nothing written"),
    "damaged-files-resume": Row(DAMAGE, "those of them in history.jsonl, run.json and config.yaml into `eco run "
                                "--resume`", "resumes, or exits 2 in one line `cannot resume DIR: ...`"),
    "damaged-vae": Row(DAMAGE, "bad VAE files (int weights, NaN weights, a text step, no `state_dict`, a version-1 "
                       "pickle, a directory, ...) into `eco run` and `eco genome train --init`",
                       "one line naming the file, exit 2, no run folder"),
    "damaged-expert": Row(DAMAGE, "bad expert files (truncated, a pickle, a torch file, text, another format, not an "
                          "expert, a directory, NaN weights) into `eco run demo.pretrained_expert=FILE`",
                          "one line naming the file, exit 2, nothing written"),
    # -- two writers
    "writers-run": Row(WRITERS, "`eco run`: another process holding the lock; a second `Run.resume` in the same "
                       "process; a second `Run.start` on the same `--out`",
                       "refused naming the holder's pid and host; no file changed; the lock is free once the holder "
                       "is killed"),
    "writers-pretrain": Row(WRITERS, "`eco.run.pretrain`: another process holding the lock; a second `--resume` "
                            "(the command), `Pretraining.resume` and `Pretraining.start` while a run holds it",
                            "refused in one line naming the holder; no file changed; accepted once the holder ended"),
    "writers-sweep": Row(WRITERS, "a second `eco sweep` into a sweep directory another one holds",
                         "exit 2 in one line naming the holder's pid; no file changed"),
    # -- disk full
    "full-run": Row(FULL, "ENOSPC (injected at `eco.files.os`) at generation 1's arrays, its rollout, its history "
                    "line, its checkpoint, the first checkpoint, the final run.json",
                    "\"disk full at <path>\" in one line; status stopped (where run.json could be written); no partial "
                    "line, no temporary file; resume equals the uninterrupted run"),
    "full-run-tmpfs": Row(FULL, "a real 5 MB tmpfs filling up while `eco run` writes (user + mount namespace)",
                          "\"disk full at <tmpfs>/run/...\", status stopped; after growing the tmpfs, resume equals "
                          "the reference run"),
    "full-pretrain": Row(FULL, "ENOSPC at a pretraining run's iteration-2 checkpoint, `expert.pt`, `expert.json`, "
                         "`records/`, history line, and its final run.json",
                         "exit 3 with one line \"disk full at <path>\" naming the resume command; status stopped "
                         "(where run.json could be written); no temporary file; resume equals the uninterrupted run"),
    # -- other
    "creation-interrupted": Row(OTHER, "a run directory an older eco left half-made (empty subfolders)",
                                "`--out` accepts it, `--resume` points to `--out`"),
    "fragments": Row(OTHER, "a 2 MB fragment of a killed checkpoint write", "removed on resume, an unrelated "
                     "`notes.tmp` kept"),
    "export-failed": Row(OTHER, "a USD export failing over an existing file", "the existing file unchanged, no "
                         "temporary left"),
    "umask": Row(OTHER, "umask 027 over every file of a run", "files 0640, the directory 0750"),
}


# ---- the recorder ---------------------------------------------------------------------------------
class Recorder:
    """What this pytest session tried and handled, per row of ``ROWS``."""

    def __init__(self):
        self.counts = {key: {"tried": 0, "handled": 0, "tests": [], "failures": []} for key in ROWS}

    def add(self, row: str, test: str, handled: bool, failure: str = "") -> None:
        if row not in ROWS:
            raise KeyError(f"fault row {row!r} is not in tests/faults.py ROWS")
        count = self.counts[row]
        count["tried"] += 1
        count["handled"] += bool(handled)
        if test not in count["tests"]:
            count["tests"].append(test)
        if not handled:
            count["failures"].append(f"{test}: {failure}"[:500])

    def summary(self, meta: dict) -> dict:
        """The JSON the table is rendered from: ``meta`` (date, commit, machine, command ...) and each row."""
        rows = [{"row": key, "group": row.group, "fault": row.fault, "check": row.check, **self.counts[key]}
                for key, row in ROWS.items()]
        return {**meta, "rows": rows}


RECORDER = Recorder()


class Cases:
    """The ``faults`` fixture: the cases one test tries (``case``); ``finish`` fails the test if any failed."""

    def __init__(self, test: str, recorder: Recorder = RECORDER):
        self.test, self.recorder = test, recorder
        self.failed: list[str] = []

    @contextlib.contextmanager
    def case(self, row: str, label: str = "") -> Iterator[None]:
        """One case of ``row``: handled when the block ends without an exception. An ``Exception``
        (a failed assertion included) is recorded and kept for ``finish``; the test goes on."""
        if row not in ROWS:
            raise KeyError(f"fault row {row!r} is not in tests/faults.py ROWS")
        try:
            yield
        except (Exception, pytest.fail.Exception) as err:  # noqa: BLE001 (any failure of the case is the finding)
            what = f"{label}: {type(err).__name__}: {' '.join(str(err).split())[:300]}"
            self.recorder.add(row, self.test, False, what)
            self.failed.append(f"{row} {what}")
        except BaseException:
            self.recorder.add(row, self.test, False, f"{label}: interrupted")
            raise
        else:
            self.recorder.add(row, self.test, True)

    def finish(self) -> None:
        if self.failed:
            pytest.fail(f"{len(self.failed)} fault case(s) not handled:\n" + "\n".join(self.failed), pytrace=False)


# ---- bit flips and truncations --------------------------------------------------------------------
def flipped(raw: bytes, bit: int) -> bytes:
    """``raw`` with bit ``bit`` (counted from the first byte's lowest bit) inverted."""
    out = bytearray(raw)
    out[bit // 8] ^= 1 << (bit % 8)
    return bytes(out)


def bit_flips(raw: bytes, count: int, seed: int = 0, extra: tuple[int, ...] = ()) -> list[int]:
    """``count`` distinct random bit positions of ``raw`` and the ``extra`` ones, sorted."""
    rng = np.random.default_rng(seed)
    bits = rng.choice(len(raw) * 8, size=min(count, len(raw) * 8), replace=False).tolist()
    return sorted(set(bits) | {b for b in extra if 0 <= b < len(raw) * 8})


def byte_bits(raw: bytes, offsets: list[int], seed: int = 0) -> list[int]:
    """One random bit in each byte at ``offsets`` (offsets outside ``raw`` left out)."""
    rng = random.Random(seed)
    return [8 * o + rng.randrange(8) for o in offsets if 0 <= o < len(raw)]


def zip_field_bits(raw: bytes, seed: int = 0) -> list[int]:
    """One bit in every field of an npz's (a zip's) first local file header (and its name), its
    first central directory record (and name) and its end-of-central-directory record: the
    places a bit flip does not reach the CRC-checked data."""
    local = [0, 4, 6, 8, 10, 12, 14, 18, 22, 26, 28]  # field offsets of a local file header
    central = [0, 4, 6, 8, 10, 12, 14, 16, 20, 24, 28, 30, 32, 34, 36, 38, 42]
    end = [0, 4, 6, 8, 10, 12, 16, 20]
    name_length = struct.unpack_from("<H", raw, 26)[0]
    offsets = local + [30 + name_length // 2]
    eocd = raw.rfind(b"PK\x05\x06")
    if eocd >= 0:
        start = struct.unpack_from("<I", raw, eocd + 16)[0]
        central_name = struct.unpack_from("<H", raw, start + 28)[0] if start + 30 <= len(raw) else 0
        offsets += [start + o for o in central] + [start + 46 + central_name // 2] + [eocd + o for o in end]
    return byte_bits(raw, offsets, seed)


def cuts(raw: bytes, seed: int = 0, count: int = 3) -> list[int]:
    """Lengths to cut ``raw`` to: 0, 1, 10, 40, 100 bytes, half, all but one, and ``count`` random ones."""
    rng = np.random.default_rng(seed + 1)
    sizes = {0, 1, 10, 40, 100, len(raw) // 2, len(raw) - 1} | set(rng.integers(1, len(raw), size=count).tolist())
    return sorted(s for s in sizes if 0 <= s < len(raw))


def damages(raw: bytes, bits: list[int], sizes: list[int]) -> list[tuple[str, bytes]]:
    """(label, damaged bytes) of each bit flip in ``bits`` and each truncation to ``sizes``."""
    return [(f"bit {b}", flipped(raw, b)) for b in bits] + [(f"cut to {n} bytes", raw[:n]) for n in sizes]


# ---- what a directory holds -------------------------------------------------------------------------------
def files(path: Path) -> dict[str, bytes]:
    """{relative path: bytes} of every file below ``path`` but the lock file (its holder's pid changes)."""
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(Path(path).rglob("*"))
            if p.is_file() and p.name != ".lock"}


def temporaries(path: Path) -> list[Path]:
    """Temporary files of interrupted writes below ``path``, and hidden siblings of an interrupted creation."""
    path = Path(path)
    return [p for p in path.rglob("*.tmp")] + [p for p in path.parent.glob(f".{path.name}.creating-*")]


# ---- another writer -----------------------------------------------------------------------------------------
@contextlib.contextmanager
def held_by_another_process(run_dir: Path) -> Iterator[subprocess.Popen]:
    """A process of its own holding ``run_dir``'s writer lock (``RunDirectory.lock``) until the block
    ends (it is killed then, and with it the lock); yields it (its ``pid`` is what a refusal names)."""
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from eco.run.rundir import RunDirectory as R; "
         "d = R.open(sys.argv[1]); d.lock(); print('locked', flush=True); time.sleep(120)", str(run_dir)],
        cwd=Path(__file__).resolve().parents[1], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        yield holder
    finally:
        holder.kill()
        holder.wait()


# ---- file events and kills ----------------------------------------------------------------------------------
class SimulatedKill(BaseException):
    """The process died here (BaseException: no ``except Exception`` clean-up may catch it)."""


class FileEvents:
    """Replace ``eco.files.os`` with a proxy that logs the primitives a write is made of (fsync of
    a temporary file or of an appended one, os.replace, os.write of an append) and can kill the
    process at the ``kill_at``-th event, or fail the write/fsync of a path containing
    ``fail[0]`` with errno ``fail[1]`` (how ENOSPC is injected without a full filesystem), from its
    ``fail[2]``-th such event on (counted from 0; default 0). The writer locks (``RunLock``)
    taken inside are released when the context ends after a kill, as the kernel releases a dead
    process's locks."""

    EVENTS = ("fsync", "replace", "write")

    def __init__(self, kill_at: int | None = None, fail: tuple | None = None):
        self.kill_at, self.fail = kill_at, fail
        self.log: list[tuple[str, str]] = []
        self.dead = False
        self._paths: dict[int, str] = {}
        self._matched = 0
        self._locks: list = []

    def __enter__(self):
        import os

        from eco.run.rundir import RunLock

        real, me = os, self
        self._acquire = RunLock.acquire

        def acquire(lock, *args, **kwargs):
            me._locks.append(lock)
            return me._acquire(lock, *args, **kwargs)

        RunLock.acquire = acquire

        class Proxy(types.ModuleType):
            def __getattr__(self, name):
                return getattr(real, name)

        proxy = Proxy("os")

        def event(kind, path):
            if me.dead:
                raise SimulatedKill(f"already dead at {kind} {path}")
            me.log.append((kind, path))
            if me.fail and kind in ("write", "fsync") and me.fail[0] in path:
                me._matched += 1
                if me._matched > (me.fail[2] if len(me.fail) > 2 else 0):
                    raise OSError(me.fail[1], os.strerror(me.fail[1]))
            if me.kill_at is not None and len(me.log) - 1 == me.kill_at:
                me.dead = True
                raise SimulatedKill(f"killed at {kind} {path}")

        def open_(path, flags, mode=0o777):
            fd = real.open(path, flags, mode)
            me._paths[fd] = str(path)
            return fd

        def close(fd):
            me._paths.pop(fd, None)
            return real.close(fd)

        def fsync(fd):
            event("fsync", me._paths.get(fd, _fd_path(fd)))
            return real.fsync(fd)

        def write(fd, data):
            path = me._paths.get(fd, _fd_path(fd))
            event("write", path)
            return real.write(fd, data)

        def replace(src, dst):
            event("replace", str(dst))
            return real.replace(src, dst)

        def unlink(path):  # a dead process removes nothing
            if me.dead:
                raise SimulatedKill("dead")
            return real.unlink(path)

        def ftruncate(fd, size):
            if me.dead:
                raise SimulatedKill("dead")
            return real.ftruncate(fd, size)

        proxy.open, proxy.fsync, proxy.write, proxy.replace = open_, fsync, write, replace
        proxy.unlink, proxy.ftruncate, proxy.close = unlink, ftruncate, close
        self._saved = eco.files.os
        eco.files.os = proxy
        return self

    def __exit__(self, *exc):
        from eco.run.rundir import RunLock

        eco.files.os = self._saved
        RunLock.acquire = self._acquire
        if self.dead:
            for lock in self._locks:
                lock.release()
        return False


def _fd_path(fd: int) -> str:
    import os

    try:
        return os.readlink(f"/proc/self/fd/{fd}")
    except OSError:
        return f"fd {fd}"
