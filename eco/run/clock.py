"""Wall time per phase of a generation: ``PhaseClock`` accumulates seconds under names.

``with clock("physics"): ...`` adds the block's wall time to ``clock.seconds["physics"]`` and
the process's CPU time (all threads, ``time.process_time``) to ``clock.cpu_seconds["physics"]``
(on a shared machine CPU seconds compare better than wall seconds).
Nested sections are counted in both (a rollout's "physics" inside "learn_rollout"), so parents
hold the sum of their children plus whatever ran between them.

On CUDA, kernels run asynchronously: a section's clock stops when the host leaves the block,
not when the device work it launched is done. ``PhaseClock(sync=...)`` calls ``sync()`` at the
start and end of every section (the benchmark passes ``torch.cuda.synchronize``), which makes the
split exact at the cost of one host synchronisation per section; the run's own clock passes none
and adds no synchronisation.
"""

from __future__ import annotations

import contextlib
import time
from collections import defaultdict
from typing import Callable, Iterator


class PhaseClock:
    """Accumulated wall seconds per phase name (``seconds``: dict name -> [s])."""

    def __init__(self, sync: Callable[[], None] | None = None):
        self.sync = sync
        self.seconds: dict[str, float] = defaultdict(float)
        self.cpu_seconds: dict[str, float] = defaultdict(float)

    @contextlib.contextmanager
    def __call__(self, name: str) -> Iterator[None]:
        if self.sync is not None:
            self.sync()
        start, cpu = time.perf_counter(), time.process_time()
        try:
            yield
        finally:
            if self.sync is not None:
                self.sync()
            self.seconds[name] += time.perf_counter() - start
            self.cpu_seconds[name] += time.process_time() - cpu

    def as_dict(self) -> dict[str, float]:
        """A plain copy of the accumulated seconds."""
        return dict(self.seconds)
