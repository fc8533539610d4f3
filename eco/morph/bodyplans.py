"""Synthetic body plans: the random-tree generator of the reference (the VAE's training data).

A random tree of 3..8 nodes, each node one bone. Per node: attach length U(0.1, 0.3) m, bone
radius U(0.02, 0.05) m, soft radius = bone radius + U(0.02, 0.05) m, room for 2, 3 or 4 children
(equally likely), a blend weight U(0, 0.5) and a random unit direction. Nodes attach
breadth-first to the shallowest node with room; a child's direction blends its own random
direction with the opposite of its already placed siblings' mean direction (weight = its blend
weight), and attach lengths shrink by 0.9 per tree level. Each parent-child edge is drawn as two
capsules meeting at the edge's midpoint (the joint point): the parent's half with the parent's
radii and bone id, the child's half with the child's. Bone only in the cylinders; the end spheres
are soft only. The whole tree is then scaled to fit the grid and recentred.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from eco.morph.raster import Capsule, rasterize
from eco.morph.spec import FIRST_BONE, MAX_BONE_LABELS

MIN_NODES = 3
MAX_NODES = 8
LENGTH_RANGE = (0.1, 0.3)
BONE_RADIUS_RANGE = (0.02, 0.05)
SOFT_EXTRA_RANGE = (0.02, 0.05)
CHILDREN_CHOICES = (2, 3, 4)
BLEND_RANGE = (0.0, 0.5)
LEVEL_SHRINK = 0.9
#: Empty voxels kept between the body and each face of the grid.
FIT_MARGIN_VOXELS = 1.0


@dataclasses.dataclass(frozen=True)
class BodyTree:
    """One random tree in metres: node positions (n, 3), parents (n,) (-1 for the root), radii (n,)."""

    positions: np.ndarray
    parents: np.ndarray
    bone_radius: np.ndarray
    soft_radius: np.ndarray


def random_tree(rng: np.random.Generator) -> BodyTree:
    """Draw one random body tree (metres, root at the origin)."""
    node_count = int(rng.integers(MIN_NODES, MAX_NODES + 1))
    length = rng.uniform(*LENGTH_RANGE, size=node_count)
    bone_radius = rng.uniform(*BONE_RADIUS_RANGE, size=node_count)
    soft_radius = bone_radius + rng.uniform(*SOFT_EXTRA_RANGE, size=node_count)
    max_children = rng.choice(CHILDREN_CHOICES, size=node_count)
    blend = rng.uniform(*BLEND_RANGE, size=node_count)
    direction = rng.normal(size=(node_count, 3))
    direction /= np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-12)

    positions = np.zeros((node_count, 3))
    parents = np.full(node_count, -1, dtype=np.int64)
    depth = np.zeros(node_count, dtype=np.int64)
    children: list[list[int]] = [[] for _ in range(node_count)]
    for node in range(1, node_count):
        # breadth-first: the shallowest existing node with room (ties: the earliest)
        open_nodes = [p for p in range(node) if len(children[p]) < max_children[p]]
        parent = min(open_nodes, key=lambda p: (depth[p], p))
        own = direction[node]
        if children[parent]:
            away = -np.mean([direction[s] for s in children[parent]], axis=0)
            mixed = (1.0 - blend[node]) * own + blend[node] * away
            norm = np.linalg.norm(mixed)
            if norm > 1e-9:
                own = mixed / norm
        direction[node] = own
        children[parent].append(node)
        parents[node] = parent
        depth[node] = depth[parent] + 1
        positions[node] = positions[parent] + length[node] * LEVEL_SHRINK ** depth[parent] * own
    return BodyTree(positions, parents, bone_radius, soft_radius)


def tree_capsules(tree: BodyTree) -> list[Capsule]:
    """Two capsules per edge (metres), meeting at the edge midpoint; bone label = FIRST_BONE + node."""
    capsules = []
    for child in range(1, len(tree.parents)):
        parent = int(tree.parents[child])
        p, c = tree.positions[parent], tree.positions[child]
        mid = 0.5 * (p + c)
        for node, a, b in ((parent, p, mid), (child, mid, c)):
            capsules.append(
                Capsule(tuple(a), tuple(b), float(tree.bone_radius[node]), float(tree.soft_radius[node]), FIRST_BONE + node)
            )
    return capsules


def fit_to_grid(capsules: list[Capsule], grid: int, margin: float = FIT_MARGIN_VOXELS) -> list[Capsule]:
    """Scale capsules uniformly so their soft extent fits the grid (minus ``margin`` voxels a side) and centre them."""
    lo = np.min([np.minimum(c.a, c.b) - c.soft_radius for c in capsules], axis=0)
    hi = np.max([np.maximum(c.a, c.b) + c.soft_radius for c in capsules], axis=0)
    scale = (grid - 2.0 * margin) / float(np.max(hi - lo))
    offset = grid / 2.0 - scale * (lo + hi) / 2.0
    return [
        Capsule(
            tuple(scale * np.asarray(c.a) + offset),
            tuple(scale * np.asarray(c.b) + offset),
            c.bone_radius * scale,
            c.soft_radius * scale,
            c.bone_label,
        )
        for c in capsules
    ]


def generate_body_plan(grid: int, rng: np.random.Generator) -> np.ndarray:
    """One synthetic label grid, shape (grid, grid, grid), uint8."""
    return rasterize(fit_to_grid(tree_capsules(random_tree(rng)), grid), grid)


def generate_body_plans(count: int, grid: int, seed: int) -> np.ndarray:
    """``count`` synthetic body plans as label grids.

    Returns shape (count, grid, grid, grid), uint8: 0 empty, 1 soft, 2..9 bone id (K = 8).
    Design ``i`` depends only on ``(seed, i)``, so a larger count extends a smaller one.
    """
    if count < 0:
        raise ValueError(f"count must be >= 0, got {count}")
    if grid < 8:
        raise ValueError(f"grid must be at least 8 voxels, got {grid}")
    out = np.empty((count, grid, grid, grid), dtype=np.uint8)
    for i in range(count):
        out[i] = generate_body_plan(grid, np.random.default_rng((seed, i)))
    assert MAX_NODES <= MAX_BONE_LABELS
    return out
