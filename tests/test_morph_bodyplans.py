"""Synthetic body plans: shapes, label ranges, determinism, and the tree rules."""

import numpy as np
import pytest

from eco.morph import generate_body_plans
from eco.morph.bodyplans import LEVEL_SHRINK, MAX_NODES, MIN_NODES, random_tree
from eco.morph.spec import FIRST_BONE, MAX_BONE_LABELS


@pytest.mark.parametrize("grid", [16, 32, 64])
def test_shapes_and_label_ranges(grid):
    count = 6 if grid < 64 else 2
    plans = generate_body_plans(count, grid, seed=3)
    assert plans.shape == (count, grid, grid, grid) and plans.dtype == np.uint8
    assert plans.max() <= FIRST_BONE + MAX_BONE_LABELS - 1
    for plan in plans:
        labels = set(np.unique(plan).tolist())
        assert {0, 1} <= labels, "every plan has empty space and soft tissue"
        bones = [l for l in labels if l >= FIRST_BONE]
        assert len(bones) >= 2
        occupied = np.argwhere(plan > 0)
        # fitted to the grid with one empty voxel of margin on the longest side
        extent = occupied.max(0) - occupied.min(0) + 1
        assert extent.max() >= grid - 4
        assert occupied.min() >= 0 and occupied.max() <= grid - 1


def test_same_seed_same_plans_and_prefix_consistency():
    a = generate_body_plans(5, 16, seed=11)
    b = generate_body_plans(5, 16, seed=11)
    c = generate_body_plans(8, 16, seed=11)
    d = generate_body_plans(5, 16, seed=12)
    assert np.array_equal(a, b)
    assert np.array_equal(a, c[:5])
    assert not np.array_equal(a, d)


def test_tree_rules():
    for seed in range(200):
        tree = random_tree(np.random.default_rng(seed))
        n = len(tree.parents)
        assert MIN_NODES <= n <= MAX_NODES
        assert tree.parents[0] == -1 and np.all(tree.parents[1:] < np.arange(1, n))
        assert np.all(tree.soft_radius - tree.bone_radius >= 0.02 - 1e-12)
        assert np.all(tree.soft_radius - tree.bone_radius <= 0.05 + 1e-12)
        assert np.all((tree.bone_radius >= 0.02) & (tree.bone_radius <= 0.05))
        depth = np.zeros(n, int)
        for node in range(1, n):
            depth[node] = depth[tree.parents[node]] + 1
            length = np.linalg.norm(tree.positions[node] - tree.positions[tree.parents[node]])
            shrink = LEVEL_SHRINK ** depth[tree.parents[node]]
            assert 0.1 * shrink - 1e-9 <= length <= 0.3 * shrink + 1e-9
        # breadth first: no node is deeper than a shallower node that still had room... at
        # least, depths never decrease with the node index
        assert np.all(np.diff(depth) >= 0)


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="grid"):
        generate_body_plans(1, 4, 0)
    with pytest.raises(ValueError, match="count"):
        generate_body_plans(-1, 16, 0)
