"""The README's layout section matches the tree.

The section is the first code block after ``## Layout``: one entry a line, a path and its
description. An unindented entry is a top-level file or folder; an indented entry is a path
inside the last unindented folder above it (``eco/`` for the package's modules and packages).
Every listed path exists and is tracked by git; every tracked top-level folder (dot-folders
aside) and every package of ``eco/`` is listed.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def layout_entries(readme_text: str) -> list[str]:
    """Paths listed in the layout block of ``readme_text``, relative to the repository root.

    Folders keep their trailing ``/``. Raises ``ValueError`` if the section or its code block
    is missing, or if a line has no description.
    """
    lines = readme_text.splitlines()
    try:
        start = lines.index("## Layout")
    except ValueError:
        raise ValueError("README has no '## Layout' section") from None
    fence = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("```")), None)
    if fence is None or any(line.startswith("## ") for line in lines[start + 1:fence]):
        raise ValueError("the '## Layout' section has no code block")
    entries: list[str] = []
    parent = ""
    for line in lines[fence + 1:]:
        if line.startswith("```"):
            return entries
        if not line.strip():
            continue
        fields = line.split(maxsplit=1)
        if len(fields) < 2:
            raise ValueError(f"layout line without a description: {line!r}")
        name = fields[0]
        if line[0].isspace():
            if not parent:
                raise ValueError(f"indented layout line under no folder: {line!r}")
            entries.append(parent + name)
        else:
            entries.append(name)
            parent = name if name.endswith("/") else ""
    raise ValueError("the layout code block is not closed")


def tracked_files() -> list[str]:
    """Paths git tracks in the repository, relative to its root."""
    out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, check=True,
                         stdout=subprocess.PIPE).stdout.decode()
    return [p for p in out.split("\0") if p]


def layout_problems(entries: list[str], files: list[str]) -> list[str]:
    """What disagrees between the listed ``entries`` and the tracked ``files``; empty when they match."""
    file_set = set(files)
    folders = {"/".join(p.split("/")[:i]) + "/" for p in files for i in range(1, p.count("/") + 1)}
    problems = []
    listed = set(entries)
    for entry in entries:
        if entry not in (folders if entry.endswith("/") else file_set):
            problems.append(f"listed but not in the tree: {entry}")
    top_folders = {p.split("/")[0] + "/" for p in files if "/" in p and not p.startswith(".")}
    for folder in sorted(top_folders - listed):
        problems.append(f"top-level folder not listed: {folder}")
    packages = {p[:-len("__init__.py")] for p in files
                if p.startswith("eco/") and p.count("/") == 2 and p.endswith("/__init__.py")}
    for package in sorted(packages - listed):
        problems.append(f"package not listed: {package}")
    return problems


def test_readme_layout_matches_tree():
    entries = layout_entries((ROOT / "README.md").read_text())
    assert layout_problems(entries, tracked_files()) == []


def test_layout_check_reports_missing_and_stale_entries():
    readme = "\n".join([
        "# x", "## Layout", "", "```",
        "README.md   this page",
        "eco/        the package",
        "  sim/      physics",
        "  gone/     removed long ago",
        "```", "",
    ])
    files = ["README.md", "eco/__init__.py", "eco/sim/__init__.py", "eco/rl/__init__.py",
             "scripts/tool.py", ".ci/run"]
    entries = layout_entries(readme)
    assert entries == ["README.md", "eco/", "eco/sim/", "eco/gone/"]
    assert layout_problems(entries, files) == [
        "listed but not in the tree: eco/gone/",
        "top-level folder not listed: scripts/",
        "package not listed: eco/rl/",
    ]
