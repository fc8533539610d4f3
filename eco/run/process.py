"""What a run process does around its work, shared by ``eco.run`` (``Run``), ``eco.run.pretrain``
(``Pretraining``) and ``eco.bench``: the process set-up, the global random streams, and the
writer's side of a run directory (atomic creation, the one-writer lock, resume repairs).

- ``prepare_process(config)``: refuse a missing CUDA device, set torch's thread count, derive the
  run's seeds (``eco.run.config.run_seeds``) and seed torch's, Python's and numpy's global
  generators from them; returns the seeds.
- ``rng_states()`` / ``set_rng_states(states)``: those global generators' states, for a checkpoint
  (plain values and tensors, so an ``eco.statefile`` can hold them).
- ``create_run_directory``, ``start_run_directory``, ``resume_run_directory``:
  ``eco.rundir``'s (what every run folder shares, the VAE trainer's too), here for the run
  directories of ``eco.run`` (``eco.run.rundir.RunDirectory``): atomic creation with
  ``config.yaml`` and ``run.json`` (its ``provenance``), the writer lock, and on resume the lock
  first, then the run and its checkpoint, then the repairs (temporary files removed, history lines
  the checkpoint does not count dropped, damaged or repeated ones moved verbatim to
  ``history.removed.jsonl``, a counted record without an intact line rebuilt from its copy), each
  repair printed.
"""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any, Callable, TypeVar

import numpy as np
import torch

from eco import rundir
from eco.config import ConfigError
from eco.run.config import RunSeeds, run_seeds
from eco.run.rundir import RunDirectory

T = TypeVar("T")


def check_device(device: str) -> None:
    """Refuse a CUDA device that is not there, before any work."""
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(
            f"--device {device} was asked for but no CUDA GPU is visible to torch "
            f"(torch {torch.__version__}, built {'with' if torch.backends.cuda.is_built() else 'without'} CUDA); "
            "use --device cpu or install a CUDA build of torch"
        )


def seed_global_streams(seeds: RunSeeds) -> None:
    """Seed torch's (CPU and CUDA), Python's and numpy's global generators from ``seeds``."""
    torch.manual_seed(seeds.torch)
    random.seed(seeds.python)
    np.random.seed(seeds.numpy)


def prepare_process(config: Any) -> RunSeeds:
    """The set-up every run process does first, from ``config``'s ``device``, ``torch_threads``
    (0: torch's default), ``deterministic`` (absent: False) and ``seed``: device check, thread
    count, the controller's deterministic reductions on or off, seeds, global streams seeded.
    Returns ``run_seeds(config.seed)``."""
    from eco.policy.segment import set_deterministic

    check_device(config.device)
    if config.torch_threads > 0:
        torch.set_num_threads(config.torch_threads)
    set_deterministic(bool(getattr(config, "deterministic", False)))
    seeds = run_seeds(config.seed)
    seed_global_streams(seeds)
    return seeds


def rng_states() -> dict[str, Any]:
    """The global generators' states: ``python`` (``random.getstate()``), ``numpy``, ``torch`` and,
    where CUDA is available, ``cuda`` (one byte tensor per device)."""
    states = {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        states["cuda"] = torch.cuda.get_rng_state_all()
    return states


def set_rng_states(states: dict[str, Any]) -> None:
    """Restore what ``rng_states`` returned (after a state-file round trip: lists for tuples)."""
    python = states["python"]  # (version, 625 ints, gauss_next): random.setstate wants the inner tuple
    random.setstate((python[0], tuple(python[1]), python[2]))
    np.random.set_state(states["numpy"])
    torch.set_rng_state(states["torch"])
    if "cuda" in states and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(states["cuda"])


def create_run_directory(out: str | Path, config: Any, **status: Any) -> RunDirectory:
    """``eco.rundir.create_run_directory`` of an ``eco.run`` run directory (its writer lock held)."""
    return rundir.create_run_directory(out, config, RunDirectory, **status)


def start_run_directory(out: str | Path, make: Callable[[RunDirectory], T], status: Callable[[T], dict[str, Any]]) -> T:
    """``eco.rundir.start_run_directory`` of an ``eco.run`` run directory: ``Run.start`` and
    ``Pretraining.start`` both start here."""
    return rundir.start_run_directory(out, make, status, RunDirectory)


def resume_run_directory(path: str | Path, device: str | None, make: Callable[[dict[str, Any], RunDirectory], T],
                         counted: Callable[[T], int]) -> T:
    """``eco.rundir.resume_run_directory`` of an ``eco.run`` run directory (``checkpoints/last.pt``;
    a counted record without a line rebuilt from ``run.rebuild_record(generation)`` where the run
    has one, else from ``generations/gen_G.npz``)."""
    return rundir.resume_run_directory(path, device, make, counted, RunDirectory)
