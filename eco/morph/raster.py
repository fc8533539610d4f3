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


def _depth(prim: Primitive, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(bone depth, soft inside), each (len(x), len(y), len(z)), at the voxel centres x, y, z (1-D, float32).

    Bone depth is a normalised distance, < 1 inside the bone part (inf where outside it); soft
    inside is a bool mask of the soft part. Each coordinate's difference to the primitive depends
    on one axis only, so it is formed on that axis (1-D) and broadcast: the arithmetic per voxel
    is that of the points' coordinate triples, in the same order and precision (float32), without
    building them.
    """
    if isinstance(prim, Sphere):
        c = np.asarray(prim.center, np.float32)
        dist = _norm(*_rel((x, y, z), c))
        bone = np.where(dist <= prim.bone_radius, dist / max(prim.bone_radius, 1e-9), np.inf)
        return bone, dist <= prim.soft_radius
    if isinstance(prim, Capsule):
        a, b = np.asarray(prim.a, np.float32), np.asarray(prim.b, np.float32)
        ab = b - a
        length2 = float(ab @ ab)
        rel = _rel((x, y, z), a)
        if length2 > 0:
            t = _dot(rel, ab) / length2
        else:
            t = np.zeros((len(x), len(y), len(z)), np.float32)
        clipped = np.minimum(np.maximum(t, 0.0), 1.0)  # np.clip's values, without its per-call checks
        dist = _norm(*(r - clipped * ab[i] for i, r in enumerate(rel)))
        soft = dist <= prim.soft_radius
        in_cylinder = (t >= 0.0) & (t <= 1.0)
        bone = np.where(in_cylinder & (dist <= prim.bone_radius), dist / max(prim.bone_radius, 1e-9), np.inf)
        return bone, soft
    rel = _rel((x, y, z), np.asarray(prim.center, np.float32))
    axes = np.asarray(prim.axes, np.float32)
    half = np.asarray(prim.half_extents, np.float32)
    # float32 arrays, as the coordinate-triple form had them (a numpy scalar plus a Python float
    # would be float64 under numpy 1.x's casting)
    scale, limit = np.maximum(half, 1e-9), half + prim.soft_margin
    local = [np.abs(_dot(rel, axes[k])) for k in range(3)]
    ratio = np.maximum(np.maximum(local[0] / scale[0], local[1] / scale[1]), local[2] / scale[2])
    soft = (local[0] <= limit[0]) & (local[1] <= limit[1]) & (local[2] <= limit[2])
    bone = np.where(ratio <= 1.0, ratio, np.inf)
    return bone, soft


def _rel(axes: tuple[np.ndarray, np.ndarray, np.ndarray], origin: np.ndarray) -> list[np.ndarray]:
    """The three coordinate differences to ``origin``, shaped (n, 1, 1), (1, n, 1), (1, 1, n) to broadcast."""
    return [(axis - origin[i]).reshape([-1 if j == i else 1 for j in range(3)]) for i, axis in enumerate(axes)]


def _dot(rel: list[np.ndarray], v: np.ndarray) -> np.ndarray:
    """rel . v, summed in coordinate order (as a matrix product of the coordinate triples sums it)."""
    return rel[0] * v[0] + rel[1] * v[1] + rel[2] * v[2]


def _norm(d0: np.ndarray, d1: np.ndarray, d2: np.ndarray) -> np.ndarray:
    """Euclidean length of (d0, d1, d2), summed in coordinate order (as ``np.linalg.norm`` over the last axis)."""
    return np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


def rasterize(primitives: list[Primitive], grid: int) -> np.ndarray:
    """Label grid of shape (grid, grid, grid), uint8, of the union of the primitives.

    Bone beats soft; overlapping bones go to the primitive the voxel is deepest in.
    """
    labels = np.zeros((grid, grid, grid), dtype=np.uint8)
    best_depth = np.full((grid, grid, grid), np.inf, dtype=np.float32)
    for prim in primitives:
        lo, hi = _extent(prim)
        lo_idx = np.minimum(np.maximum(np.floor(lo).astype(int), 0), grid)
        hi_idx = np.minimum(np.maximum(np.ceil(hi).astype(int) + 1, 0), grid)
        if np.any(hi_idx <= lo_idx):
            continue
        sl = tuple(slice(l, h) for l, h in zip(lo_idx, hi_idx))
        centres = [np.arange(l, h, dtype=np.float32) + 0.5 for l, h in zip(lo_idx, hi_idx)]
        bone_depth, soft = _depth(prim, *centres)
        block = labels[sl]
        block_depth = best_depth[sl]
        # soft fills only empty cells; bone cells keep their label
        block[soft & (block == EMPTY)] = SOFT
        if prim.bone_label:
            wins = bone_depth < block_depth
            block[wins] = prim.bone_label
            block_depth[wins] = bone_depth[wins]
    return labels
