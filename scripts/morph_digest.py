"""Bit-identity check of the design generator, the demos and the compiler across a code change.

    python scripts/morph_digest.py [COUNT]     # prints one SHA-256 (16 hex digits) and the time taken

Run it with each code state on ``PYTHONPATH`` (e.g. ``git worktree add /tmp/base REV`` and
``PYTHONPATH=/tmp/base python scripts/morph_digest.py``; run as a file, not with ``-m``, so that
``PYTHONPATH`` picks the code) and compare the digests. Hashed: ``2 * COUNT`` (default 200)
generated designs at each of 8³, 16³ and 32³ and ``COUNT // 2`` at 64³ (seeds 1 and 2), every demo
at 16³, 32³ and 64³, and for every design its compile result: each field of the ``RobotSpec``, or
the invalid design's reason and message. Used for the data-stream speed-up of 2026-12-24 (before
and after: ``6e51f183231243a9`` at COUNT 200; docs/benchmarks.md). About 2 s per 100 designs a grid
on one core.
"""

from __future__ import annotations

import dataclasses
import hashlib
import sys
import time

import numpy as np

from eco.morph import compile_robot, generate_body_plans
from eco.morph.demos import demo_design, demo_names


def add_compiled(digest, labels: np.ndarray) -> None:
    """Hash the compile result of one design: every RobotSpec field, or the InvalidDesign's repr."""
    result = compile_robot(labels)
    digest.update(repr(bool(result)).encode())
    if not result:
        digest.update(repr(result).encode())
        return
    for field in dataclasses.fields(result):
        value = getattr(result, field.name)
        digest.update(np.ascontiguousarray(value).tobytes() if isinstance(value, np.ndarray) else repr(value).encode())


def main(count: int) -> str:
    digest = hashlib.sha256()
    for grid in (8, 16, 32, 64):
        for seed in (1, 2):
            designs = generate_body_plans(count if grid < 64 else max(count // 4, 1), grid, seed)
            digest.update(designs.tobytes())
            for labels in designs:
                add_compiled(digest, labels)
    for name in demo_names():
        for grid in (16, 32, 64):
            labels = demo_design(name, grid)
            digest.update(labels.tobytes())
            add_compiled(digest, labels)
    return digest.hexdigest()[:16]


if __name__ == "__main__":
    start = time.perf_counter()
    print(main(int(sys.argv[1]) if len(sys.argv) > 1 else 200), f"({time.perf_counter() - start:.1f} s)")
