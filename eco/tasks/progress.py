"""The locomotion tasks' per-step rewards in torch, on the simulation's device (the formulas:
``eco.tasks.locomotion``, ``eco.tasks.upright``). Equal to the bit to their numpy references
(``tests/reference_rewards.py``): float64 in numpy's order, norms through ``eco.tasks.exact``."""

from __future__ import annotations

import torch

from eco.tasks.base import StepView
from eco.tasks.config import FitnessConfig
from eco.tasks.exact import horizontal_distance, norm_rows

STILL_MEASURES = ("displacement", "progress")


class ProgressReward:
    """max(floor, (d_{t+1} - d_t) / voxel_size), the still penalty where the COM moved less than
    the threshold (``eco.tasks.locomotion``; settings from ``config``). Returns (R,) float64."""

    def __init__(self, config: FitnessConfig):
        if config.still_measure not in STILL_MEASURES:
            raise ValueError(f"still_measure must be displacement or progress, got {config.still_measure!r}")
        self.config = config

    def __call__(self, view: StepView) -> torch.Tensor:
        c = self.config
        step_progress = horizontal_distance(view.com_after, view.com_start) - horizontal_distance(view.com_before, view.com_start)
        progress = torch.clamp_min(step_progress / c.voxel_size, c.reward_floor)  # np.maximum, NaN kept
        if c.still_measure == "progress":
            moved = step_progress.abs()
        else:
            moved = norm_rows(view.com_after - view.com_before)
        return torch.where(moved < c.still_threshold, c.still_penalty, progress)


class UprightReward(ProgressReward):
    """The progress reward minus the step's low-voxel fraction f_t. Returns (R,) float64."""

    def __call__(self, view: StepView) -> torch.Tensor:
        return super().__call__(view) - view.low_fraction
