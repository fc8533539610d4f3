"""Synthetic training data: fresh body plans every step, drawn deterministically from (seed, step).

No data set is stored. Batch ``t`` of a run with seed ``s`` is
``generate_body_plans(batch_size, grid, seed=step_seed(s, t))``, so a resumed run sees exactly the
designs it would have seen without stopping, and worker processes may generate batches ahead.
With ``valid_only`` a batch holds the first ``batch_size`` designs of that seed's stream that
compile to robots (``valid_body_plans``): about 46% of the generator's designs fail the
compiler (mostly its rigid-ratio check), and a VAE trained on them places much of its prior on
designs that evolution can only discard.
"""

from __future__ import annotations

import collections
import concurrent.futures
from collections.abc import Iterator

import numpy as np
import torch

from eco.genome.config import GenomeConfig
from eco.morph import FIRST_BONE, MAX_BONE_LABELS, compile_robot, generate_body_plans

#: Designs generated per draw of ``valid_body_plans`` (fixed, so that a larger count extends a smaller one).
VALID_CHUNK = 32


def step_seed(seed: int, step: int) -> int:
    """The generator seed of training step ``step`` (a 63-bit hash of (seed, step))."""
    state = np.random.SeedSequence([int(seed), int(step), 0x5EED]).generate_state(2, dtype=np.uint32)
    return int(state[0]) << 31 | int(state[1]) >> 1


def _valid_chunk(grid: int, seed: int, draw: int, chunk: int) -> np.ndarray:
    """The designs of draw ``draw`` of ``seed``'s stream (``chunk`` generated) that compile, (k, G, G, G) uint8."""
    kept = [d for d in generate_body_plans(chunk, grid, step_seed(seed, draw)) if compile_robot(d)]
    return np.stack(kept) if kept else np.zeros((0, grid, grid, grid), np.uint8)


def valid_design_chunks(grid: int, seed: int, max_draws: int, chunk: int = VALID_CHUNK, workers: int = 0) -> Iterator[np.ndarray]:
    """The valid designs of draws 0, 1, ... ``max_draws - 1`` of ``seed``'s stream, one array (k, G, G, G) per draw, in order.

    ``workers`` > 0 generates and compiles draws in that many processes, a few draws ahead of the
    consumer; the arrays are the same either way (each draw depends on (grid, seed, draw, chunk) only).
    Stop iterating early to stop the work.
    """
    if workers <= 0:
        for draw in range(max_draws):
            yield _valid_chunk(grid, seed, draw, chunk)
        return
    ahead = 4 * workers  # draws in flight: enough to keep every process busy, few enough to waste little at the end
    with concurrent.futures.ProcessPoolExecutor(max_workers=workers) as pool:
        pending: collections.deque = collections.deque()
        try:
            for draw in range(max_draws):
                pending.append(pool.submit(_valid_chunk, grid, seed, draw, chunk))
                if len(pending) >= ahead:
                    yield pending.popleft().result()
            while pending:
                yield pending.popleft().result()
        finally:
            for future in pending:
                future.cancel()


def valid_body_plans(count: int, grid: int, seed: int, max_draws: int | None = None, chunk: int = VALID_CHUNK,
                     workers: int = 0) -> np.ndarray:
    """The first ``count`` designs (count, G, G, G), uint8, of the stream of ``seed`` that ``compile_robot`` accepts.

    The stream is chunks of ``chunk`` designs (default ``VALID_CHUNK``), chunk ``r`` drawn with seed
    ``step_seed(seed, r)``; the result depends on (count, grid, seed, chunk) only, and a larger count
    extends a smaller one. Every design of a chunk is generated and compiled, so a count much smaller
    than the chunk wastes most of that work: the training stream passes chunk = min(VALID_CHUNK, count).
    ``workers`` > 0: generate in that many processes (``valid_design_chunks``), the same designs.
    Raises ``RuntimeError`` after ``max_draws`` chunks (default: enough for a valid rate down to
    about 2.5%; the generator's is 0.54 at 16³-64³ and 0.07 at 8³).
    """
    if max_draws is None:
        max_draws = 100 + 40 * -(-count // chunk)
    kept: list[np.ndarray] = []
    have = 0
    if count > 0:
        for designs in valid_design_chunks(grid, seed, max_draws, chunk, workers):
            kept.append(designs)
            have += len(designs)
            if have >= count:
                break
    if have < count:
        raise RuntimeError(f"only {have} of {max_draws * chunk} generated {grid}^3 designs compile; {count} were asked for")
    return np.concatenate(kept)[:count] if count else np.zeros((0, grid, grid, grid), np.uint8)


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

    def __init__(self, grid: int, batch_size: int, seed: int, permute_bones: bool = False, valid_only: bool = False):
        self.grid, self.batch_size, self.seed, self.permute_bones = grid, batch_size, seed, permute_bones
        self.valid_only = valid_only

    def __len__(self) -> int:  # steps are unbounded; the sampler picks the range
        return 2**62

    def __getitem__(self, step: int) -> torch.Tensor:
        seed = step_seed(self.seed, step)
        if self.valid_only:
            # small batches (train.reuse) draw smaller chunks: the stream's items need not extend each other
            labels = valid_body_plans(self.batch_size, self.grid, seed, chunk=max(1, min(VALID_CHUNK, self.batch_size)))
        else:
            labels = generate_body_plans(self.batch_size, self.grid, seed)
        if self.permute_bones:
            labels = permute_bone_ids(labels, np.random.default_rng(seed))
        return torch.from_numpy(labels)


def batch_stream(
    grid: int, batch_size: int, seed: int, start: int, stop: int, workers: int = 0, permute_bones: bool = False, valid_only: bool = False
):
    """Iterate the batches of steps ``start .. stop-1`` in order; ``workers`` > 0 prefetches in processes."""
    data = SyntheticBatches(grid, batch_size, seed, permute_bones, valid_only)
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


def heldout_designs(grid: int, count: int, seed: int, valid_only: bool = False, workers: int = 0) -> np.ndarray:
    """The held-out synthetic designs (count, G, G, G), uint8; a larger count extends a smaller one.

    ``valid_only``: only designs that compile (``valid_body_plans``, generated in ``workers`` processes).
    """
    return valid_body_plans(count, grid, seed, workers=workers) if valid_only else generate_body_plans(count, grid, seed)


def latent_stats_designs(config: GenomeConfig, workers: int = 0) -> np.ndarray:
    """The designs the latent stats of a model trained with ``config`` are measured on (N, G, G, G):
    ``train.stats_count`` held-out designs of seed ``train.heldout_seed + 1``, valid ones only
    when ``train.valid_only`` (generated in ``workers`` processes)."""
    t = config.train
    return heldout_designs(config.model.grid, t.stats_count, t.heldout_seed + 1, valid_only=t.valid_only, workers=workers)
