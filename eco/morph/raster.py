"""Rasterising solid primitives (capsules, boxes, spheres) into a voxel label grid.

Primitives live in *grid units*: a point p lies in voxel floor(p), voxel (i, j, k) has its centre
at (i + 0.5, j + 0.5, k + 0.5). Each primitive has a bone part (voxels get its bone label) and a
soft part around it (voxels get the soft label unless some primitive already made them bone).
Where bone parts of two primitives overlap, the voxel goes to the one it lies deeper in
(smallest distance / radius), so the result does not depend on the drawing order.

Work is done on each primitive's bounding box only, so the cost scales with the body's
volume, not with the grid.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from eco.morph.spec import EMPTY, SOFT


@dataclasses.dataclass(frozen=True)
class Capsule:
    """A capsule from ``a`` to ``b`` (grid units).

    Voxels within ``bone_radius`` of the *segment's interior* (the cylinder, no end caps) are bone
    ``bone_label``; voxels within ``soft_radius`` of the segment including its end spheres are
    soft. ``bone_label`` 0 means soft only.
    """

    a: tuple[float, float, float]
    b: tuple[float, float, float]
    bone_radius: float
    soft_radius: float
    bone_label: int


@dataclasses.dataclass(frozen=True)
class Box:
    """An oriented box: ``center``, orthonormal ``axes`` (3 rows), ``half_extents`` (grid units).

    The inner box with ``half_extents`` is bone ``bone_label``; the box grown by ``soft_margin``
    on every side is soft.
    """

    center: tuple[float, float, float]
    axes: tuple[tuple[float, float, float], ...]
    half_extents: tuple[float, float, float]
    soft_margin: float
    bone_label: int


@dataclasses.dataclass(frozen=True)
class Sphere:
    """A ball: bone within ``bone_radius`` of ``center``, soft within ``soft_radius``."""

    center: tuple[float, float, float]
    bone_radius: float
    soft_radius: float
    bone_label: int


Primitive = Capsule | Box | Sphere


def _extent(prim: Primitive) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounding box (lo, hi) of the soft part, grid units."""
    if isinstance(prim, Capsule):
        a, b = np.asarray(prim.a, float), np.asarray(prim.b, float)
        r = prim.soft_radius
        return np.minimum(a, b) - r, np.maximum(a, b) + r
    if isinstance(prim, Sphere):
        c = np.asarray(prim.center, float)
        return c - prim.soft_radius, c + prim.soft_radius
    axes = np.asarray(prim.axes, float)
    half = np.asarray(prim.half_extents, float) + prim.soft_margin
    reach = np.abs(axes.T) @ half
    c = np.asarray(prim.center, float)
    return c - reach, c + reach


def _depth(prim: Primitive, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(bone depth, soft inside) for points (..., 3).

    Bone depth is a normalised distance, < 1 inside the bone part (inf where outside it); soft
    inside is a bool mask of the soft part.
    """
    if isinstance(prim, Capsule):
        a, b = np.asarray(prim.a, np.float32), np.asarray(prim.b, np.float32)
        ab = b - a
        length2 = float(ab @ ab)
        rel = points - a
        t = (rel @ ab) / length2 if length2 > 0 else np.zeros(points.shape[:-1], np.float32)
        closest = np.clip(t, 0.0, 1.0)[..., None] * ab
        dist = np.linalg.norm(rel - closest, axis=-1)
        soft = dist <= prim.soft_radius
        in_cylinder = (t >= 0.0) & (t <= 1.0)
        bone = np.where(in_cylinder & (dist <= prim.bone_radius), dist / max(prim.bone_radius, 1e-9), np.inf)
        return bone, soft
    if isinstance(prim, Sphere):
        dist = np.linalg.norm(points - np.asarray(prim.center, np.float32), axis=-1)
        bone = np.where(dist <= prim.bone_radius, dist / max(prim.bone_radius, 1e-9), np.inf)
        return bone, dist <= prim.soft_radius
    local = (points - np.asarray(prim.center, np.float32)) @ np.asarray(prim.axes, np.float32).T
    half = np.asarray(prim.half_extents, np.float32)
    ratio = np.max(np.abs(local) / np.maximum(half, 1e-9), axis=-1)
    soft = np.all(np.abs(local) <= half + prim.soft_margin, axis=-1)
    bone = np.where(ratio <= 1.0, ratio, np.inf)
    return bone, soft


def rasterize(primitives: list[Primitive], grid: int) -> np.ndarray:
    """Label grid of shape (grid, grid, grid), uint8, of the union of the primitives.

    Bone beats soft; overlapping bones go to the primitive the voxel is deepest in.
    """
    labels = np.zeros((grid, grid, grid), dtype=np.uint8)
    best_depth = np.full((grid, grid, grid), np.inf, dtype=np.float32)
    for prim in primitives:
        lo, hi = _extent(prim)
        lo_idx = np.clip(np.floor(lo).astype(int), 0, grid)
        hi_idx = np.clip(np.ceil(hi).astype(int) + 1, 0, grid)
        if np.any(hi_idx <= lo_idx):
            continue
        sl = tuple(slice(l, h) for l, h in zip(lo_idx, hi_idx))
        axes = [np.arange(l, h, dtype=np.float32) + 0.5 for l, h in zip(lo_idx, hi_idx)]
        points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
        bone_depth, soft = _depth(prim, points)
        block = labels[sl]
        block_depth = best_depth[sl]
        # soft fills only empty cells; bone cells keep their label
        block[soft & (block == EMPTY)] = SOFT
        if prim.bone_label:
            wins = bone_depth < block_depth
            block[wins] = prim.bone_label
            block_depth[wins] = bone_depth[wins]
    return labels
