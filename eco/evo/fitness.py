"""Per-step rewards (learning) and episode fitness (evolution) of the three tasks.

Inputs are trajectories of one robot or a population, sampled at the control rate:
``com`` the whole-body voxel COM, shape (..., T + 1, 3) [m], index 0 at the start;
``low_fraction`` the fraction of voxels below the height threshold, shape (..., T).

- reward_t = max(-0.1, (d_{t+1} - d_t) / voxel_size), where d_t is the horizontal distance of the
  COM from its start (progress along the direction away from the start); -10 instead when the
  COM moved less than 1 mm in that step (a robot that stands still is punished). Upright
  Locomotion subtracts the step's low-voxel fraction.
  What "moved" measures is ``still_measure``. "displacement" (default): the length of the COM's
  3D step, |c_{t+1} - c_t|, which is what the reference's code tests (the norm of the COM's
  step, z included): a robot bouncing in place moves, so it earns its (zero) progress rather
  than the penalty. "progress": the step's horizontal progress |d_{t+1} - d_t|, the reward's own
  quantity: bouncing in place, or circling at a constant distance from the start, is still. The
  magnitude, not the signed progress: the reference's floor of -0.1 is there for steps back
  towards the start, and under a signed test every such step would be "still" (-10) and the
  floor would never apply.
- fitness = d_T, the horizontal distance from the start at the end of the episode.
  Upright, ``continuous`` (default): F = d_T * c / (f + c), f the mean low-voxel fraction and
  c = ``upright_scale`` (0.25): continuous in f, bounded by d_T, and rewarding lower fractions
  everywhere. Upright, ``reference``: F = d_T / f when f < 0.25 else d_T (discontinuous at 0.25
  and unbounded as f -> 0; kept for comparison with the reference only).
- peak fitness: a design's best fitness over the rollouts of its generation (``peak_fitness``), the
  quantity the paper's fitness curves average over the population.

Rollouts compute the per-step reward step by step in torch on the simulation's device
(``eco.env.TaskReward``, equal to the bit to ``step_rewards``); ``step_rewards`` here is its numpy
reference. The episode fitness stays here, computed once per rollout from the trajectory.
"""

from __future__ import annotations

import numpy as np

from eco.tasks import FitnessConfig


def horizontal_distance(com: np.ndarray) -> np.ndarray:
    """Horizontal distance of the COM from its start, shape (..., T + 1) [m]."""
    com = np.asarray(com, dtype=np.float64)
    return np.linalg.norm(com[..., :, :2] - com[..., :1, :2], axis=-1)


def step_rewards(com: np.ndarray, config: FitnessConfig, low_fraction: np.ndarray | None = None) -> np.ndarray:
    """Per-step rewards, shape (..., T)."""
    com = np.asarray(com, dtype=np.float64)
    distance = horizontal_distance(com)
    step_progress = np.diff(distance, axis=-1)  # d_{t+1} - d_t [m]
    progress = np.maximum(config.reward_floor, step_progress / config.voxel_size)
    if config.still_measure == "progress":
        moved = np.abs(step_progress)
    elif config.still_measure == "displacement":
        moved = np.linalg.norm(np.diff(com, axis=-2), axis=-1)
    else:
        raise ValueError(f"still_measure must be displacement or progress, got {config.still_measure!r}")
    reward = np.where(moved < config.still_threshold, config.still_penalty, progress)
    if config.task == "upright":
        if low_fraction is None:
            raise ValueError("the upright task needs the per-step low-voxel fraction")
        reward = reward - np.asarray(low_fraction, dtype=np.float64)
    return reward


def episode_fitness(com: np.ndarray, config: FitnessConfig, low_fraction: np.ndarray | None = None) -> np.ndarray:
    """Episode fitness, shape (...) (higher is better)."""
    distance = horizontal_distance(com)[..., -1]
    if config.task != "upright":
        return distance
    if low_fraction is None:
        raise ValueError("the upright task needs the per-step low-voxel fraction")
    mean_low = np.asarray(low_fraction, dtype=np.float64).mean(axis=-1)
    if config.upright_fitness == "reference":
        with np.errstate(divide="ignore"):
            return np.where(mean_low < 0.25, distance / mean_low, distance)
    c = config.upright_scale
    return distance * c / (mean_low + c)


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
