"""Which code made a run: the eco checkout's git commit and whether its tree was modified, a hash of the
eco sources as they were, and the versions of Python, torch, warp and newton.

``capture()`` returns a plain dict (JSON-ready) that ``eco.run.process.create_run_directory`` writes into
run.json as ``provenance`` (and ``resume_run_directory`` appends to ``provenance_resumed``: a resumed run may
run newer code); ``eco.analysis`` reads it to warn when one condition's trials come from different code.
Nothing here imports torch, warp or newton (the versions come from the installed packages' metadata, or
from an already imported module), and nothing raises: a field that cannot be found is None.

Fields:

- ``commit``: ``git rev-parse HEAD`` of the checkout eco was imported from (None when eco is not in a git
  checkout, or git is missing).
- ``modified``: True when tracked files differ from that commit (``git status --porcelain
  --untracked-files=no``), with ``modified_files`` the first few of them; None without git.
- ``source_sha256``: SHA-256 over the paths and bytes of every ``eco/**/*.py`` file, sorted by path: equal
  for the same sources whether or not they were committed (so two modified trees can still be compared).
- ``python``, ``torch``, ``warp``, ``newton``: versions (None when not installed).
"""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path
from typing import Any

__all__ = ["PACKAGES", "capture", "code_key", "describe"]

#: Installed distributions whose versions are recorded: field name -> distribution name.
PACKAGES = {"torch": "torch", "warp": "warp-lang", "newton": "newton"}
#: Modified files listed at most (the count is always given).
LISTED = 8

_PACKAGE_DIR = Path(__file__).resolve().parent


def _git(args: list[str], cwd: Path) -> str | None:
    try:
        done = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout if done.returncode == 0 else None


def _version(field: str, distribution: str) -> str | None:
    module = sys.modules.get(field)
    version = getattr(module, "__version__", None) if module is not None else None
    if isinstance(version, str):
        return version
    try:
        from importlib import metadata

        return metadata.version(distribution)
    except Exception:  # not installed, or broken metadata
        return None


def source_sha256(package_dir: Path = _PACKAGE_DIR) -> str | None:
    """SHA-256 over the relative paths and contents of the package's ``*.py`` files, in path order."""
    digest = hashlib.sha256()
    try:
        files = sorted(package_dir.rglob("*.py"))
        for path in files:
            digest.update(str(path.relative_to(package_dir)).encode() + b"\0")
            digest.update(path.read_bytes() + b"\0")
    except OSError:
        return None
    return digest.hexdigest()


def capture(package_dir: Path = _PACKAGE_DIR) -> dict[str, Any]:
    """The provenance record of the running code (see the module docstring)."""
    root = package_dir.parent
    head = _git(["rev-parse", "HEAD"], root)
    status = _git(["status", "--porcelain", "--untracked-files=no"], root) if head is not None else None
    changed = [line[3:] for line in status.splitlines() if line.strip()] if status is not None else None
    record: dict[str, Any] = {
        "commit": head.strip() if head else None,
        "modified": (bool(changed) if changed is not None else None),
    }
    if changed:
        record["modified_files"] = changed[:LISTED] + ([f"... {len(changed) - LISTED} more"] if len(changed) > LISTED else [])
    record["source_sha256"] = source_sha256(package_dir)
    record["python"] = sys.version.split()[0]
    for field, distribution in PACKAGES.items():
        record[field] = _version(field, distribution)
    return record


def code_key(record: dict[str, Any] | None) -> tuple | None:
    """What identifies the code of a record: (commit, modified, source hash) and the library versions; None
    for no record."""
    if not isinstance(record, dict):
        return None
    return (record.get("commit"), record.get("modified"), record.get("source_sha256"),
            *(record.get(field) for field in PACKAGES))


def describe(record: dict[str, Any] | None) -> str:
    """One line: ``commit abc1234 (modified), torch 2.13.0+cpu, warp 1.20.1, newton 1.8.0`` or ``not recorded``."""
    if not isinstance(record, dict):
        return "not recorded"
    commit = record.get("commit")
    code = f"commit {commit[:10]}" if isinstance(commit, str) else "no git commit"
    if record.get("modified"):
        code += " (modified)"
    source = record.get("source_sha256")
    if isinstance(source, str) and (record.get("modified") or not isinstance(commit, str)):
        code += f", sources {source[:10]}"
    versions = ", ".join(f"{field} {record.get(field) or 'absent'}" for field in PACKAGES)
    return f"{code}, {versions}"
