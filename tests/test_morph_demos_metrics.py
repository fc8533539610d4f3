"""Demo designs and the paper's morphological metrics."""

import numpy as np
import pytest

from eco.morph import (
    DEMO_JOINTS,
    QUADRUPED_DEMOS,
    RobotSpec,
    compile_robot,
    demo_design,
    demo_names,
    effective_limb_count,
    mass_bias_magnitude,
    mass_bias_vector,
    revoxelize,
    root_bone,
)
from eco.morph.spec import FIRST_BONE


def tree_spec(bone_mass, bone_com, parents, voxel_size=0.01) -> RobotSpec:
    """A RobotSpec carrying only what the metrics read: bone masses, COMs and the joint tree."""
    bone_mass = np.asarray(bone_mass, float)
    joints = [(p, c) for c, p in enumerate(parents) if p >= 0]
    j = len(joints)
    return RobotSpec(
        grid_size=16,
        voxel_size=voxel_size,
        voxel_coords=np.zeros((0, 3), np.int32),
        voxel_labels=np.zeros(0, np.uint8),
        voxel_bone=np.zeros(0, np.int32),
        bone_mass=bone_mass,
        bone_com=np.asarray(bone_com, float),
        bone_inertia=np.zeros((len(bone_mass), 3, 3)),
        joint_parent=np.array([p for p, _ in joints], np.int32),
        joint_child=np.array([c for _, c in joints], np.int32),
        joint_anchor=np.zeros((j, 3)),
        joint_axis=np.tile([1.0, 0, 0], (j, 1)),
        joint_lower=np.full(j, -1.5),
        joint_upper=np.full(j, 1.5),
        joint_contact=np.ones(j, np.int32),
        root_bone=0,
    )


def test_two_equal_branches_give_two_limbs():
    # root at the origin, one bone on each side at equal distance: N_eff = 1 / (0.5^2 + 0.5^2) = 2
    spec = tree_spec([2.0, 1.0, 1.0], [[0, 0, 0], [1, 0, 0], [-1, 0, 0]], [-1, 0, 0])
    assert root_bone(spec) == 0
    assert effective_limb_count(spec) == pytest.approx(2.0, rel=1e-6)
    assert mass_bias_magnitude(spec) == pytest.approx(0.0, abs=1e-9)


def test_one_dominant_branch_gives_about_one_limb():
    # chain 0 - 1 - 2 (mass 10 each) on one side, a light leaf 3 (mass 0.1) on the other
    spec = tree_spec(
        [5.0, 10.0, 10.0, 0.1], [[0, 0, 0], [0.01, 0, 0], [0.02, 0, 0], [-0.01, 0, 0]], [-1, 0, 1, 0]
    )
    # the whole-body COM is at x = (0 + 0.1 + 0.2 - 0.001) / 25.1 = 0.01191 m: bone 1 is the root
    assert root_bone(spec) == 1
    # branches of bone 1: {2} with mass 10 and {0, 3} with mass 5.1 -> q = (10, 5.1) / 15.1
    q = np.array([10.0, 5.1]) / 15.1
    assert effective_limb_count(spec) == pytest.approx(1.0 / np.sum(q * q), rel=1e-6)
    spec_dominant = tree_spec([1.0, 100.0, 0.01], [[0, 0, 0], [1e-4, 0, 0], [-1e-4, 0, 0]], [-1, 0, 0])
    assert root_bone(spec_dominant) == 1
    assert effective_limb_count(spec_dominant) == pytest.approx(1.0, abs=0.03)


def test_four_equal_limbs_and_mass_bias_in_voxels():
    com = [[0, 0, 0.05], [0.1, 0, 0], [-0.1, 0, 0], [0, 0.1, 0], [0, -0.1, 0]]
    spec = tree_spec([4.0, 1.0, 1.0, 1.0, 1.0], com, [-1, 0, 0, 0, 0], voxel_size=0.01)
    assert effective_limb_count(spec) == pytest.approx(4.0, rel=1e-6)
    # v = (1/M) sum m_i (x_i - x_root): only z differs, by -0.05 m for 4 kg of the 8 kg
    assert np.allclose(mass_bias_vector(spec), [0.0, 0.0, -0.025 / 0.01])
    assert mass_bias_magnitude(spec) == pytest.approx(2.5)


@pytest.mark.parametrize("grid", [16, 32, 64])
@pytest.mark.parametrize("name", demo_names())
def test_every_demo_compiles_with_its_joint_count(name, grid):
    labels = demo_design(name, grid)
    assert labels.shape == (grid,) * 3 and labels.dtype == np.uint8
    spec = compile_robot(labels)
    assert isinstance(spec, RobotSpec), f"{name} at {grid}^3: {spec}"
    assert spec.joint_count == DEMO_JOINTS[name]
    if name in QUADRUPED_DEMOS:
        assert effective_limb_count(spec) == pytest.approx(4.0, abs=0.05)
        # small: the root stands within 15% of the grid's side of the skeleton's COM
        assert mass_bias_magnitude(spec) < 0.15 * grid


def test_unknown_demo_is_refused_with_the_choices():
    with pytest.raises(ValueError, match="quadruped-radial-8dof"):
        demo_design("octopus", 32)


def test_revoxelize_permutes_bone_ids_only():
    labels = demo_design("quadruped-radial-8dof", 32)
    seen = set()
    for seed in range(5):
        out = revoxelize(labels, seed)
        assert np.array_equal(out == 0, labels == 0)
        assert np.array_equal(out == 1, labels == 1)
        # a bijection between old and new bone ids
        pairs = set(zip(labels[labels >= FIRST_BONE].tolist(), out[labels >= FIRST_BONE].tolist()))
        assert len({a for a, _ in pairs}) == len(pairs) == len({b for _, b in pairs})
        seen.add(out.tobytes())
        spec = compile_robot(out)
        assert isinstance(spec, RobotSpec) and spec.joint_count == 8
    assert len(seen) > 1
    assert np.array_equal(revoxelize(labels, 3), revoxelize(labels, 3))
