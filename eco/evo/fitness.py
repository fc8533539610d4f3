"""Fitness as evolution reads it: each design's peak over its rollouts, and evo by demo's augmentation.

A rollout's fitness is its task's episode fitness (``eco.tasks``: ``Task.episode_fitness``, e.g.
the final horizontal distance from the start on Flat Ground), NaN where the robot's simulation
diverged. Over a generation's rollouts a design's peak fitness is its best (``peak_fitness``, the
quantity the paper's fitness curves average over the population); under evo by demo CMA-ES is
told F * c^alpha (``augmented_fitness``, Eq. 9).
"""

from __future__ import annotations

import numpy as np


def peak_fitness(rollout_fitness: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """Each design's peak fitness: the maximum over its finite rollout fitnesses.

    ``rollout_fitness`` shape (n, rollouts), NaN (or inf) where the design was not simulated or
    diverged in that rollout; ``valid`` (n,) bool, optional: designs that are not valid get NaN
    whatever their rollouts. Returns (n,) float64, NaN for a design with no finite rollout.
    """
    values = np.asarray(rollout_fitness, dtype=np.float64)
    if values.ndim != 2:
        raise ValueError(f"rollout_fitness must have shape (n, rollouts), got {values.shape}")
    finite = np.isfinite(values)
    peak = np.where(finite, values, -np.inf).max(axis=1, initial=-np.inf)
    keep = finite.any(axis=1)
    if valid is not None:
        keep &= np.asarray(valid, dtype=bool)
    return np.where(keep, peak, np.nan)


def augmented_fitness(fitness: np.ndarray, compatibility: np.ndarray, alpha: float = 2.0) -> np.ndarray:
    """Evo-by-demo fitness F * c^alpha (Eq. 9), c the pretrained expert's gate weight in [0, 1]."""
    return np.asarray(fitness, dtype=np.float64) * np.asarray(compatibility, dtype=np.float64) ** alpha
