"""Atomic file writes: a reader (the viewer, a resumed run, a VAE load) never sees half a file.

The lowest layer beside ``eco.config`` (numpy only), so that every layer writes files one way.

Every write goes to a temporary file ``.NAME.<random>.tmp`` in the same directory, is flushed and
fsynced, gets the mode of any new file under the user's umask (0666 & ~umask, the mode ``open``
gives ``history.jsonl``), replaces the target with ``os.replace`` (atomic on POSIX and Windows),
and the directory is fsynced so that the rename survives a power cut. A write that fails removes
its temporary file; one killed leaves it behind, and ``sweep_temporaries`` removes such fragments.
A full disk (ENOSPC, EDQUOT) raises ``DiskFullError`` naming the file being written.
"""

from __future__ import annotations

import errno
import hashlib
import io
import json
import os
import re
import tempfile
from pathlib import Path
from typing import Any, Callable

import numpy as np

FULL = (errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC))
TEMPORARY = re.compile(r"^\..+\.[a-z0-9_]{8}\.tmp$")
"""Names of ``atomic_write``'s temporary files (``tempfile.mkstemp``'s 8 random characters)."""


class DiskFullError(OSError):
    """No space left (or quota exceeded) while writing ``path``; ``str`` is "disk full at <path> ..."."""

    def __init__(self, path: str | Path, detail: str = ""):
        super().__init__(errno.ENOSPC, f"disk full at {path}{detail}")
        self.path = Path(path)

    def __str__(self) -> str:
        return self.strerror


def is_disk_full(err: BaseException) -> bool:
    return isinstance(err, OSError) and err.errno in FULL


def umask() -> int:
    """This process's umask (read from /proc on Linux, else by setting it briefly)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def file_mode() -> int:
    """The mode of a new file under this process's umask: 0o666 & ~umask."""
    return 0o666 & ~umask()


def fsync_directory(path: str | Path) -> None:
    """Flush a directory's entries (a rename, a new file) to disk; a no-op where directories cannot be opened."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write(path: str | Path, write: Callable[[io.BufferedWriter], None]) -> None:
    """Call ``write(file)`` on a temporary file, then move it to ``path``; ``DiskFullError`` on a full disk."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as err:
        if is_disk_full(err):
            raise DiskFullError(path) from err
        raise
    try:
        if hasattr(os, "fchmod"):
            os.fchmod(fd, file_mode())  # mkstemp makes 0600
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as err:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if is_disk_full(err):
            raise DiskFullError(path) from err
        raise
    fsync_directory(path.parent)


def append_line(path: str | Path, line: str) -> None:
    """Append ``line`` (and a newline) to a text file and fsync it; ``DiskFullError`` on a full disk,
    after cutting the file back to its length before (no partial line is left)."""
    path = Path(path)
    data = (line + "\n").encode("utf-8")
    try:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)  # the umask applies
    except OSError as err:
        if is_disk_full(err):
            raise DiskFullError(path) from err
        raise
    try:
        start = os.lseek(fd, 0, os.SEEK_END)
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view) :]
            os.fsync(fd)
        except OSError as err:
            os.ftruncate(fd, start)
            if is_disk_full(err):
                raise DiskFullError(path) from err
            raise
    finally:
        os.close(fd)
    if start == 0:
        fsync_directory(path.parent)


def sweep_temporaries(folder: str | Path) -> list[Path]:
    """Remove the temporary files of killed ``atomic_write`` calls under ``folder`` (recursively);
    returns what was removed. Only call it while no writer is active there (hold the run lock)."""
    removed = []
    for p in Path(folder).rglob(".*.tmp"):
        if p.is_file() and not p.is_symlink() and TEMPORARY.match(p.name):
            p.unlink()
            removed.append(p)
    return removed


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    atomic_write(path, lambda f: f.write(data))


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n")


def atomic_savez(path: str | Path, **arrays: np.ndarray) -> None:
    """``np.savez_compressed`` to ``path`` atomically."""
    atomic_write(path, lambda f: np.savez_compressed(f, **arrays))


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def to_json_line(obj: Any) -> str:
    """One compact JSON line; NaN and inf become null (JSON has neither)."""

    def clean(value: Any) -> Any:
        if isinstance(value, float) and not np.isfinite(value):
            return None
        if isinstance(value, np.generic):
            return clean(value.item())
        if isinstance(value, np.ndarray):
            return clean(value.tolist())
        if isinstance(value, dict):
            return {str(k): clean(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(v) for v in value]
        return value

    return json.dumps(clean(obj), sort_keys=True, allow_nan=False, default=_json_default)


DIGEST_KEY = "digest"
"""The key under which a JSON object written by eco carries its own digest (``with_digest``)."""


def _digest(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def with_digest(obj: dict[str, Any]) -> dict[str, Any]:
    """``obj`` as plain JSON values (``to_json_line``'s: NaN and inf null) with its digest under
    ``DIGEST_KEY``: the first 16 hex digits of the SHA-256 of ``to_json_line`` of the rest. A
    reader (``strip_digest``) then tells a damaged file or line that is still JSON (a digit or a
    letter of a key flipped) from an intact one, however the object was laid out on disk."""
    text = to_json_line({k: v for k, v in obj.items() if k != DIGEST_KEY})
    plain = json.loads(text)
    plain[DIGEST_KEY] = _digest(text)
    return plain


def strip_digest(obj: Any) -> bool | None:
    """Remove the digest from ``obj`` (a JSON object just parsed); True when it matches the rest,
    False when it does not (damaged or edited) or when a key one character away from
    ``DIGEST_KEY`` stands in its place (a flip in the key itself), None when there is none
    (written before digests, or by hand) or ``obj`` is not an object."""
    if not isinstance(obj, dict):
        return None
    if DIGEST_KEY not in obj:
        near = any(isinstance(k, str) and len(k) == len(DIGEST_KEY) and sum(a != b for a, b in zip(k, DIGEST_KEY)) == 1
                   for k in obj)
        return False if near else None
    stored = obj.pop(DIGEST_KEY)
    return stored == _digest(to_json_line(obj))
