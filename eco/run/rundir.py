"""The run directory: what ``python -m eco.run`` writes and the viewer and resume read.

Layout (``G`` generation number, five digits)::

    RUN/
      config.yaml            the resolved config (every field, defaults included)
      run.json               status: "running" | "finished", eco version, start time, command
      history.jsonl          one JSON object per completed generation, each carrying its own digest
      generations/gen_G.npz  latents, label grids, fitness, validity, reasons, routing, metrics, and
                             ``record``: a copy of the generation's history line (JSON text)
      rollouts/gen_G.npz     recorded rollout of the generation's best design (viewer playback)
      checkpoints/last.pt    policy, optimisers, CMA-ES state, RNG states, generation (atomic;
                             an ``eco.statefile``: plain values and tensors, SHA-256 checked)
      tensorboard/           TensorBoard scalars
      .lock                  held (``flock``) by the one process writing the run: its pid and host
      history.removed.jsonl  lines a resume took out of history.jsonl (damaged, duplicated), verbatim

Fitness fields, per design (n = samples + elites, E = ``ppo.learning_epochs``), in
``generations/gen_G.npz`` (float64 arrays, NaN where missing) and in the ``history.jsonl`` record
(lists, null where missing):

- ``fitness`` (n,): task fitness (the task's ``episode_fitness``, ``eco.tasks``) of the
  deterministic evaluation rollout after the generation's learning; NaN where invalid (did not
  compile, or diverged in the evaluation rollout).
- ``rollout_fitness`` (n, E + 1): task fitness of every rollout of the generation, the E learning
  rollouts then the evaluation rollout (the last column equals ``fitness``); NaN where the design
  did not compile or froze in that rollout.
- ``peak_fitness`` (n,): the maximum over the design's finite rollout fitnesses, the paper's
  "peak fitness achieved by each design"; NaN where invalid. A design that froze only in learning
  rollouts is valid and its peak is over the rollouts it survived.
- ``rollout_distance`` and ``rollout_low_fraction`` (n, E + 1): the two parts a locomotion fitness
  is made of, per rollout as ``rollout_fitness``: d_T, the COM's final horizontal distance from its
  start [m], and f, the episode's mean fraction of voxels below ``sim.low_height`` [-]; recorded
  for every task (Flat Ground's fitness is d_T; Upright's is F(d_T, f)), read by nothing that runs,
  so that an analysis can recompute the fitness under another F'(d_T, f) (``eco.analysis.claims``).
  NaN where ``rollout_fitness`` is NaN for want of a simulation (not compiled, frozen). Runs from
  before 2026-12-25 lack them (their records list them in ``absent``).
- ``told_fitness`` (n,): what CMA-ES was told: ``peak_fitness`` or ``fitness`` as
  ``evo.fitness_signal`` chooses (default ``peak``), times c^alpha under evo by demo (Eq. 9).

Morphological metrics per design: ``effective_limb_count``, ``mass_bias`` (the paper's voxel
units), ``mass_bias_m`` [m] and ``mass_bias_fraction`` (of the body's largest bounding-box edge),
the last two comparable across grids; population means of each in the history record.

The history record also holds ``best_fitness`` and ``mean_fitness`` (max and mean of ``fitness``
over the valid designs) and ``mean_peak_fitness`` (mean of ``peak_fitness`` over the valid
designs, the quantity of the paper's fitness curves; also in TensorBoard as
``evo/mean_peak_fitness``); null when no design is valid.

A generation is complete once its checkpoint is written; the order of writes is arrays, rollout,
history line (appended and fsynced), checkpoint (atomic, fsynced), so a run killed at any moment,
or cut off by a power failure, resumes from the last checkpoint and drops any history line
written after it; a history line is on disk before the checkpoint that counts it. A counted
generation whose line is lost or damaged (cut off, edited into a wrong type) gets its record back
on resume from the copy in ``generations/gen_G.npz`` (``RunDirectory.rebuild_record``): a record
is never skipped. Each history line and run.json carry a digest of their content (``digest``: the
first 16 hex digits of a SHA-256, ``eco.files.with_digest``), so that every reader tells a damaged
line or status file that is still JSON (a digit or a letter of a key flipped) from an intact one;
lines and files without a digest (written by an older eco) are read without the check.

One writer per run: ``Run.start`` and ``Run.resume`` hold an OS lock on ``.lock`` (released
when the process ends, however it ends); a second writer is refused with the holder's pid and
host. A new run directory is built as a hidden sibling ``.NAME.creating-XXXX`` and renamed into
place once its config and status are written, so a kill never leaves a half-made directory.
The records and array files themselves are read and written by ``eco.rundata`` (the typed
``GenerationRecord``, ``parse_history_line``, ``write_generation_arrays`` / ``read_generation_arrays``).
What every run folder shares (paths, lock, status, the repair of history.jsonl on resume, atomic
creation) is ``eco.rundir``'s, below ``eco.genome`` so that the VAE trainer's folders are the same;
this module adds what an evolution run keeps beside it: the generation and rollout array files,
and the rebuilding of a lost record from the copy in its generation's file. numpy only: the
viewer imports this module.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from eco import rundir
from eco.rundata import (  # noqa: F401
    LIST_FIELDS,
    NUMBER_FIELDS,
    GenerationRecord,
    HistoryLineError,
    LineRecord,
    generation_name,
    history_line,
    parse_history_line,
    read_generation_arrays,
    record_from_arrays,
    stored_record,
    well_typed,
    write_generation_arrays,
)
from eco.rundir import CONFIG_FILE, HISTORY_FILE, LOCK_FILE, REMOVED_FILE, STATUS_FILE, RunDirectoryError, RunLock  # noqa: F401

CHECKPOINT_FILE = "checkpoints/last.pt"
SUBDIRS = ("generations", "rollouts", "checkpoints")


class RunDirectory(rundir.RunDirectory):
    """Paths and readers/writers of one run directory of ``eco run`` (and ``eco pretrain``): an
    ``eco.rundir.RunDirectory`` with its checkpoint in ``checkpoints/last.pt`` and the generation and
    rollout array files."""

    CHECKPOINT_FILE = CHECKPOINT_FILE
    SUBDIRS = SUBDIRS
    WRITER = "python -m eco.run"
    PARTIAL_REBUILD = ("rebuilt from the arrays of generations/gen_G.npz (written by an older eco: fitness, validity, "
                       "routing and metrics; no PPO statistics, sigma or wall times)")
    RECORDS_KEPT_IN = "generations/gen_G.npz"

    def generation_path(self, generation: int) -> Path:
        return self.path / "generations" / generation_name(generation)

    def rollout_path(self, generation: int) -> Path:
        return self.path / "rollouts" / generation_name(generation)

    def rebuild_record(self, generation: int) -> tuple[dict[str, Any] | None, str]:
        """The history record of ``generation`` from ``generations/gen_G.npz``: ``(record, "exact")``
        from the copy of its record the loop stores there (``record``, one JSON line), else
        ``(record, "partial")`` from its arrays (a file of an older eco: no ``ppo``, ``seconds`` or
        ``sigma``; ``rebuilt`` says so), else ``(None, why)``."""
        path = self.generation_path(generation)
        if not path.is_file():
            return None, f"{path} is missing"
        try:
            arrays = self.load_generation(generation)
        except Exception as err:  # noqa: BLE001 (a damaged npz: zip, header or value errors of any kind)
            return None, f"{path} cannot be read ({type(err).__name__})"
        record = stored_record(arrays, generation)
        if record is not None:
            return record, "exact"
        try:
            return record_from_arrays(generation, arrays), "partial"
        except (KeyError, ValueError, TypeError, IndexError) as err:
            return None, f"{path} lacks what a record needs ({type(err).__name__}: {str(err)[:120]})"

    # ---- per-generation arrays -----------------------------------------------------------------
    def save_generation(self, generation: int, **arrays: np.ndarray) -> None:
        """``generations/gen_G.npz`` (``eco.rundata.write_generation_arrays``)."""
        write_generation_arrays(self.generation_path(generation), **arrays)

    def load_generation(self, generation: int, **options: Any) -> dict[str, np.ndarray]:
        """The arrays of ``generations/gen_G.npz`` (``eco.rundata.read_generation_arrays``: ``keys``, ``skip``)."""
        return read_generation_arrays(self.generation_path(generation), **options)

    def save_rollout(self, generation: int, **arrays: np.ndarray) -> None:
        write_generation_arrays(self.rollout_path(generation), **arrays)

    def load_rollout(self, generation: int) -> dict[str, np.ndarray]:
        return read_generation_arrays(self.rollout_path(generation))

    def generations_on_disk(self) -> list[int]:
        """Generation numbers whose array file exists, sorted."""
        folder = self.path / "generations"
        if not folder.is_dir():
            return []
        out = []
        for f in folder.glob("gen_*.npz"):
            try:
                out.append(int(f.stem.split("_")[1]))
            except (IndexError, ValueError):
                continue
        return sorted(out)
