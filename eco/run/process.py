"""What a run process does around its work, shared by ``eco.run`` (``Run``), ``eco.run.pretrain``
(``Pretraining``) and ``eco.bench``: the process set-up, the global random streams, and the
writer's side of a run directory (atomic creation, the one-writer lock, resume repairs).

- ``prepare_process(config)``: refuse a missing CUDA device, set torch's thread count, derive the
  run's seeds (``eco.run.config.run_seeds``) and seed torch's, Python's and numpy's global
  generators from them; returns the seeds.
- ``rng_states()`` / ``set_rng_states(states)``: those global generators' states, for a checkpoint
  (plain values and tensors, so an ``eco.statefile`` can hold them).
- ``create_run_directory(out, config, **status)``: a new run directory, made atomically
  (``RunDirectory.create``) with ``config.yaml`` (the resolved config) and ``run.json``, its writer
  lock held; run.json's ``provenance`` says which code made it (``eco.provenance``), and each resume
  adds one to ``provenance_resumed``.
- ``start_run_directory(out, make, status)``: the run made first (what can refuse its config), then
  its directory created as above; ``Run.start`` and ``Pretraining.start`` both use it.
- ``resume_run_directory(path, device, make, counted)``: the lock first (a second writer is
  refused in one line naming the holder), then the run and its checkpoint, then the repairs:
  temporary files of killed writes removed, history lines the checkpoint does not count dropped,
  damaged or repeated ones moved verbatim to ``history.removed.jsonl``, a counted record without an
  intact line rebuilt from the copy the run keeps; each repair printed.
- ``tensorboard_writer(path, purge_step)``: a ``SummaryWriter``, or None without tensorboard.
"""

from __future__ import annotations

import random
import sys
import time
from pathlib import Path
from typing import Any, Callable, TypeVar

import numpy as np
import torch
import yaml

from eco import provenance
from eco.config import ConfigError, to_dict
from eco.files import atomic_write_text, sweep_temporaries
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
    """A new run directory at ``out`` holding ``config.yaml`` (``config``, every field) and ``run.json``
    (``status="running"``, the start time and ``status``), made atomically; it holds its writer lock
    (release it when the run ends). Refused (``RunDirectoryError``) if ``out`` is not empty."""

    def populate(run_dir: RunDirectory) -> None:
        atomic_write_text(run_dir.config_path, yaml.safe_dump(to_dict(config), sort_keys=False))
        run_dir.write_status(status="running", started=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                             provenance=provenance.capture(), **status)

    return RunDirectory.create(out, populate, keep_lock=True)


def start_run_directory(out: str | Path, make: Callable[[RunDirectory], T], status: Callable[[T], dict[str, Any]]) -> T:
    """A new run in ``out``: refused (``RunDirectoryError``) if ``out`` is not empty, then the run is
    made with ``make(RunDirectory(out))`` (everything that can refuse its config, the device, the
    VAE, the body, runs before anything is written), then its directory is created
    (``create_run_directory`` with ``run.config`` and ``status(run)``: atomically, its writer lock
    held) and set as ``run.dir``. ``Run.start`` and ``Pretraining.start`` both start here."""
    RunDirectory.check_new(out)
    run = make(RunDirectory(out))
    run.dir = create_run_directory(out, run.config, **status(run))  # type: ignore[attr-defined]
    return run


def resume_run_directory(path: str | Path, device: str | None, make: Callable[[dict[str, Any], RunDirectory], T],
                         counted: Callable[[T], int]) -> T:
    """Reopen the run directory at ``path`` as its one writer; returns the run, its ``notes`` set.

    Takes the writer lock first (``RunDirectoryError`` naming the holder if another process has
    it; nothing is changed then), reads ``config.yaml`` (``device`` replaces its device when given),
    makes the run with ``make(config_dict, run_dir)`` and, when ``checkpoints/last.pt`` exists,
    calls its ``_load_checkpoint()``; if either raises, the lock is released and nothing is changed. Then: temporary files of killed writes
    are removed, the history keeps the records of the ``counted(run)`` steps the checkpoint counts
    (``RunDirectory.truncate_history``: every intact line verbatim, damaged or repeated ones moved
    to ``history.removed.jsonl``, a counted record left without a line rebuilt from its copy:
    ``run.rebuild_record(generation)`` where the run has one, else ``generations/gen_G.npz``), each
    repair is printed to stderr as ``eco: NOTE`` and kept in
    ``run.notes``, and ``run.json`` says ``running`` again."""
    run_dir = RunDirectory.open(path)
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
    # a run that keeps its records' copies elsewhere than generations/gen_G.npz (the pretraining's
    # records/) names them: rebuild_record(generation) and records_kept_in
    notes += run_dir.truncate_history(counted(run), getattr(run, "rebuild_record", None),
                                      getattr(run, "records_kept_in", "generations/gen_G.npz"))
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
