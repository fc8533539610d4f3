"""Design reuse and cube-symmetry augmentation: feed a fast model step from slow data workers.

At 32³ with valid designs only, one data worker makes roughly 90 designs/s on the device machine's
cores while the H100 model step takes thousands per second: with a handful of workers the GPU
would wait most of the time. With ``train.reuse`` R each step's batch is ``batch_size / R`` fresh
designs (stream item t: ``batch_stream`` of that batch size, so the run stays a function of (seed,
step)) plus ``batch_size - batch_size / R`` designs drawn uniformly from a ring buffer of the last
``pool_size`` fresh designs, which lives on the training device. Every design of the batch then
gets an independent random symmetry of the cube (``train.augment``; 48 axis permutations and
flips), so a reused design is, most often, presented in another orientation. All draws come from
a generator seeded by (seed, step): a resumed run whose pool is rebuilt is bit-identical.
"""

from __future__ import annotations

import itertools

import numpy as np
import torch

from eco.genome.data import step_seed

#: The 48 symmetries of the cube: (axis permutation, flips) of the three spatial axes.
SYMMETRIES = [(perm, flips) for perm in itertools.permutations(range(3)) for flips in itertools.product((False, True), repeat=3)]


def symmetry_maps(grid: int) -> torch.Tensor:
    """(48, G³) int64: entry [s, v] is the source voxel (flat index) of voxel v under symmetry s.

    ``labels.flatten(1).gather(1, maps[s])`` applies symmetry s to designs (B, G, G, G); s = 0 is the
    identity. Each map is a permutation of the voxels.
    """
    index = torch.arange(grid**3).view(grid, grid, grid)
    maps = []
    for perm, flips in SYMMETRIES:
        t = index.permute(*perm)
        dims = [d for d, f in enumerate(flips) if f]
        maps.append((t.flip(dims) if dims else t).reshape(-1))
    return torch.stack(maps)


class ReusePool:
    """Ring buffer of the last ``capacity`` fresh designs (uint8, on ``device``) and the batch mixer.

    ``batch(fresh, step)``: adds ``fresh`` (n, G, G, G) to the ring, then returns the step's training
    batch (batch_size, G, G, G): the fresh designs followed by batch_size - n designs drawn
    uniformly from the ring (the fresh ones included), each augmented when ``augment``.
    """

    def __init__(self, grid: int, batch_size: int, capacity: int, seed: int, augment: bool, device: torch.device | str = "cpu"):
        if capacity < 1:
            raise ValueError(f"the reuse pool needs a capacity >= 1 design, got {capacity}")
        self.grid, self.batch_size, self.capacity, self.seed, self.augment = grid, batch_size, capacity, seed, augment
        self.device = torch.device(device)
        self.ring = torch.zeros((capacity, grid, grid, grid), dtype=torch.uint8, device=self.device)
        self.added = 0  # fresh designs added so far (the ring holds the last min(added, capacity))
        self.maps = symmetry_maps(grid).to(self.device) if augment else None
        self.generator = torch.Generator(device=self.device)

    @property
    def filled(self) -> int:
        return min(self.added, self.capacity)

    def add(self, fresh: torch.Tensor) -> None:
        """Append designs (n, G, G, G) to the ring, overwriting the oldest."""
        fresh = fresh.to(self.device)
        n = len(fresh)
        if n > self.capacity:
            fresh, self.added, n = fresh[-self.capacity :], self.added + n - self.capacity, self.capacity
        slots = (self.added + torch.arange(n, device=self.device)) % self.capacity
        self.ring[slots] = fresh
        self.added += n

    def batch(self, fresh: torch.Tensor, step: int) -> torch.Tensor:
        """The training batch of ``step`` (batch_size, G, G, G), uint8 on the pool's device (see the class)."""
        self.add(fresh)
        self.generator.manual_seed(step_seed(self.seed + 2, step))
        extra = self.batch_size - len(fresh)
        drawn = torch.randint(self.filled, (extra,), generator=self.generator, device=self.device)
        labels = torch.cat([fresh.to(self.device), self.ring[drawn]]) if extra > 0 else fresh.to(self.device)
        if self.augment:
            which = torch.randint(len(SYMMETRIES), (len(labels),), generator=self.generator, device=self.device)
            labels = labels.flatten(1).gather(1, self.maps[which]).view_as(labels)
        return labels


def pool_capacity(pool_size: int, batch_size: int, reuse: int) -> int:
    """Designs in the ring: ``pool_size``, or 256 fresh batches' worth (256 * batch_size / reuse) when 0."""
    return pool_size if pool_size > 0 else 256 * (batch_size // reuse)


def fresh_per_step(batch_size: int, reuse: int) -> int:
    """Fresh designs per step at reuse R: batch_size / R."""
    return batch_size // reuse


def numpy_symmetry(labels: np.ndarray, s: int) -> np.ndarray:
    """Apply symmetry ``s`` (an index into SYMMETRIES) to one design (G, G, G) with numpy (tests, checks)."""
    perm, flips = SYMMETRIES[s]
    out = np.transpose(labels, perm)
    for axis, flip in enumerate(flips):
        if flip:
            out = np.flip(out, axis)
    return np.ascontiguousarray(out)
