"""Per-kernel time of a stretch of Warp work: which launches a control period spends its time in.

``kernel_times(work, device)`` runs ``work()`` once and returns, per kernel name, how often it was
launched and how long it ran. On CUDA the durations are Warp's activity timing (device-side
kernel times from CUDA events, ``wp.timing_begin``); kernels inside a captured graph are not seen
there, so profile with graph capture off. On the CPU, where Warp launches run synchronously on
the calling thread, each ``wp.launch`` is timed on the host instead (Newton's kernels included:
they go through ``wp.launch`` too).

``launch_counts(work)`` counts the kernel launches of ``work()`` by kernel name on any device (no
timing), and ``substep_launches(sim)`` those of the simulation's substeps: what one substep adds
to the captured graph, each launch a node that costs a few microseconds of GPU time on replay
however little it computes.
"""

from __future__ import annotations

import time
from collections import defaultdict
from typing import Callable

import warp as wp


def kernel_times(work: Callable[[], None], device) -> dict[str, dict[str, float]]:
    """``{kernel name: {"launches": n, "ms": total milliseconds}}`` for one call of ``work``."""
    totals: dict[str, dict[str, float]] = defaultdict(lambda: {"launches": 0, "ms": 0.0})
    if wp.get_device(device).is_cuda:
        wp.timing_begin(cuda_filter=wp.TIMING_KERNEL)
        try:
            work()
        finally:
            results = wp.timing_end()
        for r in results:
            totals[r.name]["launches"] += 1
            totals[r.name]["ms"] += r.elapsed
        return dict(totals)
    launch = wp.launch

    def timed_launch(kernel, *args, **kwargs):
        t0 = time.perf_counter()
        out = launch(kernel, *args, **kwargs)
        row = totals[getattr(kernel, "key", str(kernel))]
        row["launches"] += 1
        row["ms"] += 1e3 * (time.perf_counter() - t0)
        return out

    wp.launch = timed_launch  # restored below; the benchmark runs in its own worker process
    try:
        work()
    finally:
        wp.launch = launch
    return dict(totals)


def launch_counts(work: Callable[[], None]) -> dict[str, int]:
    """``{kernel name: launches}`` of one call of ``work``: every ``wp.launch`` and
    ``wp.launch_tiled`` (Newton's included), counted on the host. Memsets and copies are not
    kernels and are not counted."""
    counts: dict[str, int] = defaultdict(int)
    launch, launch_tiled = wp.launch, wp.launch_tiled

    def counted(original):
        def wrapper(kernel, *args, **kwargs):
            counts[getattr(kernel, "key", str(kernel))] += 1
            return original(kernel, *args, **kwargs)
        return wrapper

    wp.launch, wp.launch_tiled = counted(launch), counted(launch_tiled)
    try:
        work()
    finally:
        wp.launch, wp.launch_tiled = launch, launch_tiled
    return dict(counts)


def substep_launches(sim) -> dict[str, float]:
    """``{kernel name: launches per substep}`` of an ``eco.sim.Simulation``'s ``SimSolver.step``,
    averaged over one captured block (``sim.model.capture_substeps`` substeps, the phase of the
    mass-matrix rebuilds included), launched directly (``Simulation.substep``). The substeps are
    real: they advance the simulation's states, contact history and faults (measure after the
    work that counts)."""
    block = sim.model.capture_substeps

    def steps():
        for k in range(block):
            sim.substep(k)

    return {name: n / block for name, n in launch_counts(steps).items()}


def profile_rows(totals: dict[str, dict[str, float]], substeps: int) -> list[dict]:
    """Rows sorted by time: kernel, launches per substep, microseconds per substep, share of the sum."""
    whole = sum(row["ms"] for row in totals.values()) or 1.0
    rows = [
        {"kernel": name, "launches_per_substep": row["launches"] / substeps,
         "us_per_substep": 1e3 * row["ms"] / substeps, "share": row["ms"] / whole}
        for name, row in totals.items()
    ]
    return sorted(rows, key=lambda r: -r["us_per_substep"])
