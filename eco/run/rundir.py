"""The run directory: what ``python -m eco.run`` writes and the viewer and resume read.

Layout (``G`` generation number, five digits)::

    RUN/
      config.yaml            the resolved config (every field, defaults included)
      run.json               status: "running" | "finished", eco version, start time, command
      history.jsonl          one JSON object per completed generation
      generations/gen_G.npz  latents, label grids, fitness, validity, reasons, routing, metrics
      rollouts/gen_G.npz     recorded rollout of the generation's best design (viewer playback)
      checkpoints/last.pt    policy, optimisers, CMA-ES state, RNG states, generation (atomic)
      tensorboard/           TensorBoard scalars

Fitness fields, per design (n = samples + elites, E = ``ppo.learning_epochs``), in
``generations/gen_G.npz`` (float64 arrays, NaN where missing) and in the ``history.jsonl`` record
(lists, null where missing):

- ``fitness`` (n,): task fitness (``eco.evo.episode_fitness``) of the deterministic evaluation
  rollout after the generation's learning; NaN where invalid (did not compile, or diverged in the
  evaluation rollout).
- ``rollout_fitness`` (n, E + 1): task fitness of every rollout of the generation, the E learning
  rollouts then the evaluation rollout (the last column equals ``fitness``); NaN where the design
  did not compile or froze in that rollout.
- ``peak_fitness`` (n,): the maximum over the design's finite rollout fitnesses, the paper's
  "peak fitness achieved by each design"; NaN where invalid. A design that froze only in learning
  rollouts is valid and its peak is over the rollouts it survived.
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
history line, checkpoint, so a run killed at any moment resumes from the last checkpoint and
truncates any history line written after it. numpy only: the viewer imports this module.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from eco.files import atomic_savez, atomic_write_json, atomic_write_text, to_json_line

CONFIG_FILE = "config.yaml"
STATUS_FILE = "run.json"
HISTORY_FILE = "history.jsonl"
CHECKPOINT_FILE = "checkpoints/last.pt"


class RunDirectoryError(ValueError):
    """A path is not a usable run directory; the message says why and what to do."""


def generation_name(generation: int) -> str:
    return f"gen_{generation:05d}.npz"


class RunDirectory:
    """Paths and readers/writers of one run directory."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    # ---- paths ---------------------------------------------------------------------------
    @property
    def config_path(self) -> Path:
        return self.path / CONFIG_FILE

    @property
    def status_path(self) -> Path:
        return self.path / STATUS_FILE

    @property
    def history_path(self) -> Path:
        return self.path / HISTORY_FILE

    @property
    def checkpoint_path(self) -> Path:
        return self.path / CHECKPOINT_FILE

    @property
    def tensorboard_path(self) -> Path:
        return self.path / "tensorboard"

    def generation_path(self, generation: int) -> Path:
        return self.path / "generations" / generation_name(generation)

    def rollout_path(self, generation: int) -> Path:
        return self.path / "rollouts" / generation_name(generation)

    # ---- creation / validation -------------------------------------------------------------
    @classmethod
    def check_new(cls, path: str | Path) -> None:
        """Refuse a path that holds something already (resume it instead)."""
        path = Path(path)
        if path.exists() and (not path.is_dir() or any(path.iterdir())):
            raise RunDirectoryError(
                f"run directory {path} already exists; pass --resume {path} to continue it, or choose another --out"
            )

    @classmethod
    def create(cls, path: str | Path) -> "RunDirectory":
        """A new run directory; refuses a non-empty existing one (resume it instead)."""
        cls.check_new(path)
        run = cls(path)
        for sub in ("generations", "rollouts", "checkpoints"):
            (run.path / sub).mkdir(parents=True, exist_ok=True)
        return run

    @classmethod
    def open(cls, path: str | Path) -> "RunDirectory":
        """An existing run directory (it must hold a config)."""
        run = cls(path)
        if not run.path.is_dir():
            raise RunDirectoryError(f"{run.path} is not a directory; expected a run directory written by python -m eco.run")
        if not run.config_path.is_file():
            raise RunDirectoryError(
                f"{run.path} is not a run directory: it has no {CONFIG_FILE} (written by python -m eco.run)"
            )
        return run

    # ---- status ------------------------------------------------------------------------------
    def write_status(self, **fields: Any) -> None:
        status = self.read_status()
        status.update(fields)
        atomic_write_json(self.status_path, status)

    def read_status(self) -> dict[str, Any]:
        try:
            return json.loads(self.status_path.read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            return {}

    # ---- history -----------------------------------------------------------------------------
    def read_history(self) -> list[dict[str, Any]]:
        """Complete history records; a partially written last line (a run being written) is skipped."""
        if not self.history_path.is_file():
            return []
        records = []
        for line in self.history_path.read_text().splitlines():
            if not line.strip():
                continue
            try:
                records.append(json.loads(line))
            except json.JSONDecodeError:
                break
        return records

    def append_history(self, record: dict[str, Any]) -> None:
        with open(self.history_path, "a", encoding="utf-8") as f:
            f.write(to_json_line(record) + "\n")
            f.flush()

    def truncate_history(self, generations: int) -> None:
        """Keep the records of generations < ``generations`` (after a resume)."""
        kept = [r for r in self.read_history() if int(r["generation"]) < generations]
        atomic_write_text(self.history_path, "".join(to_json_line(r) + "\n" for r in kept))

    # ---- per-generation arrays -----------------------------------------------------------------
    def save_generation(self, generation: int, **arrays: np.ndarray) -> None:
        atomic_savez(self.generation_path(generation), **arrays)

    def load_generation(self, generation: int) -> dict[str, np.ndarray]:
        with np.load(self.generation_path(generation), allow_pickle=False) as data:
            return {k: data[k] for k in data.files}

    def save_rollout(self, generation: int, **arrays: np.ndarray) -> None:
        atomic_savez(self.rollout_path(generation), **arrays)

    def load_rollout(self, generation: int) -> dict[str, np.ndarray]:
        with np.load(self.rollout_path(generation), allow_pickle=False) as data:
            return {k: data[k] for k in data.files}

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
