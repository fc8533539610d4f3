"""Synthetic training data: fresh body plans every step, drawn deterministically from (seed, step).

No data set is stored. Batch ``t`` of a run with seed ``s`` is
``generate_body_plans(batch_size, grid, seed=step_seed(s, t))``, so a resumed run sees exactly the
designs it would have seen without stopping, and worker processes may generate batches ahead.
"""

from __future__ import annotations

import numpy as np
import torch

from eco.morph import FIRST_BONE, MAX_BONE_LABELS, generate_body_plans


def step_seed(seed: int, step: int) -> int:
    """The generator seed of training step ``step`` (a 63-bit hash of (seed, step))."""
    state = np.random.SeedSequence([int(seed), int(step), 0x5EED]).generate_state(2, dtype=np.uint32)
    return int(state[0]) << 31 | int(state[1]) >> 1


def permute_bone_ids(labels: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Re-index the bone ids of each design (B, G, G, G) by an independent random permutation."""
    out = np.empty_like(labels)
    for i in range(labels.shape[0]):
        lut = np.arange(FIRST_BONE + MAX_BONE_LABELS, dtype=np.uint8)
        lut[FIRST_BONE:] = FIRST_BONE + rng.permutation(MAX_BONE_LABELS)
        out[i] = lut[labels[i]]
    return out


class SyntheticBatches(torch.utils.data.Dataset):
    """Map-style data set whose item ``t`` is the uint8 batch (batch_size, G, G, G) of step ``t``."""

    def __init__(self, grid: int, batch_size: int, seed: int, permute_bones: bool = False):
        self.grid, self.batch_size, self.seed, self.permute_bones = grid, batch_size, seed, permute_bones

    def __len__(self) -> int:  # steps are unbounded; the sampler picks the range
        return 2**62

    def __getitem__(self, step: int) -> torch.Tensor:
        seed = step_seed(self.seed, step)
        labels = generate_body_plans(self.batch_size, self.grid, seed)
        if self.permute_bones:
            labels = permute_bone_ids(labels, np.random.default_rng(seed))
        return torch.from_numpy(labels)


def batch_stream(grid: int, batch_size: int, seed: int, start: int, stop: int, workers: int = 0, permute_bones: bool = False):
    """Iterate the batches of steps ``start .. stop-1`` in order; ``workers`` > 0 prefetches in processes."""
    data = SyntheticBatches(grid, batch_size, seed, permute_bones)
    if workers <= 0:
        return (data[t] for t in range(start, stop))
    return iter(
        torch.utils.data.DataLoader(
            data,
            batch_size=None,
            sampler=range(start, stop),
            num_workers=workers,
            prefetch_factor=4,
            persistent_workers=False,
            # workers generate with numpy only; one thread each keeps them from fighting the trainer
            worker_init_fn=_one_thread,
        )
    )


def _one_thread(_: int) -> None:
    torch.set_num_threads(1)


def heldout_designs(grid: int, count: int, seed: int) -> np.ndarray:
    """The held-out synthetic designs (count, G, G, G), uint8; a larger count extends a smaller one."""
    return generate_body_plans(count, grid, seed)
