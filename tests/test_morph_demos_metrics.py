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


def compiled_demo(name: str, grid: int) -> RobotSpec:
    """A demo compiled at the run config's voxel size for its grid (0.64 m / grid)."""
    spec = compile_robot(demo_design(name, grid), voxel_size=0.64 / grid)
    assert isinstance(spec, RobotSpec), f"{name} at {grid}^3: {spec}"
    return spec


def torso_start_height(spec: RobotSpec) -> float:
    """Height [m] of the root bone's COM above the lowest voxel's bottom face (the resting start)."""
    lowest = spec.voxel_positions[:, 2].min() - spec.voxel_size / 2
    return float(spec.bone_com[spec.root_bone, 2] - lowest)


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


@pytest.mark.parametrize("grid", [16, 32, 64])
@pytest.mark.parametrize("name", demo_names())
def test_hinges_lie_along_the_intended_axes(name, grid):
    # radial legs swing in their vertical radial plane (hinges horizontal and tangential), the
    # bilateral bodies' legs fore and aft (hinges along y); the compiler's principal-axis rule
    # gets them within a few degrees (8 at 16^3, 5 at 32^3, where contacts are a handful of voxels)
    spec = compiled_demo(name, grid)
    centre = spec.bone_com[spec.root_bone]
    for anchor, axis in zip(spec.joint_anchor, spec.joint_axis):
        if name == "quadruped-radial-8dof":
            radial = (anchor - centre) * [1.0, 1.0, 0.0]
            radial /= np.linalg.norm(radial)
            intended = np.cross([0.0, 0.0, 1.0], radial)
        else:
            intended = np.array([0.0, 1.0, 0.0])
        angle = np.degrees(np.arccos(min(1.0, abs(float(axis @ intended)))))
        assert angle < {16: 10.0, 32: 6.0, 64: 2.0}[grid], (anchor, axis)


@pytest.mark.parametrize("grid", [16, 32, 64])
@pytest.mark.parametrize("name", QUADRUPED_DEMOS)
def test_quadruped_demos_have_the_papers_scale(name, grid):
    # the paper: h_min = 0.15 m is "roughly 0.75 of the starting Z height of the torso CoM"
    # of its demos, i.e. they start at about 0.20 m. Ours do at 32^3 and 64^3; at 16^3 the
    # bilateral torsos snap up by half a 4 cm voxel (0.22 m)
    spec = compiled_demo(name, grid)
    height = torso_start_height(spec)
    expected = 0.22 if (grid == 16 and name != "quadruped-radial-8dof") else 0.20
    assert height == pytest.approx(expected, abs=0.002)
    # a few kilograms, not the 70-116 kg of the first demos: a leg joint holds a share of the
    # weight times a lever of a few cm against a 6 N m motor (tests/test_demo_stance.py)
    assert 5.0 < spec.total_mass < 20.0, spec.total_mass
    assert spec.bone_count == DEMO_JOINTS[name] + 1


def test_bilateral_demo_bone_voxels_by_hand():
    # quadruped-bilateral-4dof, layout voxels of 4 cm (one voxel at 16^3, four at 64^3):
    # torso = spine 7 x 1 plus two cross bars 1 x 7 (sharing 1 x 1 with the spine), 1 thick at
    # 16^3: 7 + 2 * (7 - 1) = 19 voxels; a leg = hip bar 3 + shaft 3 + foot bar 3 (sharing 1 with
    # the shaft) = 8. At 64^3 (faces snapped to 1 cm): spine 28 x 4 x 4 = 448, a cross bar
    # 4 x 24 x 4 = 384 (64 shared), a leg = hip bar 4 x 8 x 4 + shaft 4 x 4 x 12 + foot bar
    # 4 x 8 x 2 (sharing 4 x 4 x 2 with the shaft) = 128 + 192 + 32 = 352
    coarse, fine = compiled_demo("quadruped-bilateral-4dof", 16), compiled_demo("quadruped-bilateral-4dof", 64)
    counts_16 = np.bincount(coarse.voxel_bone[coarse.voxel_bone >= 0])
    counts_64 = np.bincount(fine.voxel_bone[fine.voxel_bone >= 0])
    assert counts_16[coarse.root_bone] == 19 and sorted(np.delete(counts_16, coarse.root_bone)) == [8] * 4
    assert counts_64[fine.root_bone] == 448 + 2 * (384 - 64) and sorted(np.delete(counts_64, fine.root_bone)) == [352] * 4
    # bone masses at 1500 kg/m^3: a voxel weighs 1500 a^3
    assert coarse.bone_mass.sum() == pytest.approx(51 * 1500 * 0.04**3)
    assert fine.bone_mass.sum() == pytest.approx((1088 + 4 * 352) * 1500 * 0.01**3)


def test_radial_demo_mass_bias_is_the_papers():
    # the paper's Fig. "Morphological metrics": Demo 1's root (the centre of its spherical torso)
    # stands slightly above its COM, ||v|| = 2.22, in voxels at 64^3 (1 cm: 0.0222 m); 32^3 has
    # the same bones (2 cm voxels), so the same bias in metres
    for grid in (32, 64):
        spec = compiled_demo("quadruped-radial-8dof", grid)
        v = mass_bias_vector(spec) * spec.voxel_size  # [m]
        assert np.allclose(v[:2], 0.0, atol=1e-9), v  # four identical legs: no sideways bias
        assert v[2] < 0.0, "the root stands above the bone COM"
        assert np.linalg.norm(v) == pytest.approx(0.0222, abs=0.001)
    assert mass_bias_magnitude(compiled_demo("quadruped-radial-8dof", 64)) == pytest.approx(2.22, abs=0.1)


@pytest.mark.parametrize("grid", [16, 32, 64])
@pytest.mark.parametrize("name", QUADRUPED_DEMOS)
def test_quadruped_feet_are_soft_covered(name, grid):
    # the body stands on soft tissue (bare bone feet splay on simulators whose bone contacts
    # cannot hold static friction): under every voxel of the lowest bone layer, soft tissue
    # fills the column down to the lowest occupied layer (4 cm at 16^3, 2 cm at 32^3 and 64^3)
    labels = demo_design(name, grid)
    bottom = np.flatnonzero((labels > 0).any(axis=(0, 1)))[0]
    foot = np.flatnonzero((labels >= FIRST_BONE).any(axis=(0, 1)))[0]
    assert (foot - bottom) * 0.64 / grid == pytest.approx(0.04 if grid == 16 else 0.02)
    under = labels[:, :, bottom:foot][labels[:, :, foot] >= FIRST_BONE]
    assert under.size and np.all(under == 1)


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


def test_mass_bias_in_metres_and_body_fractions_compares_across_grids():
    from eco.morph import body_size, mass_bias_fraction, mass_bias_metres

    # the same body at 32^3 (2 cm voxels) and 64^3 (1 cm): the voxel form doubles, metres agree
    coarse, fine = compiled_demo("quadruped-radial-8dof", 32), compiled_demo("quadruped-radial-8dof", 64)
    assert mass_bias_magnitude(fine) == pytest.approx(2 * mass_bias_magnitude(coarse), rel=0.01)
    assert mass_bias_metres(fine) == pytest.approx(mass_bias_metres(coarse), rel=0.01)
    assert mass_bias_metres(fine) == pytest.approx(mass_bias_magnitude(fine) * 0.01)
    # the legs (with their skin) reach 4 layout voxels (16 cm) either side of the centre line
    assert body_size(coarse) == pytest.approx(0.32) and body_size(fine) == pytest.approx(0.32)
    assert mass_bias_fraction(fine) == pytest.approx(mass_bias_metres(fine) / 0.32)
