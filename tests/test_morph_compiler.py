"""The compiler on hand-built grids whose answer is known, and its input checks."""

import numpy as np
import pytest

from eco.morph import InvalidDesign, InvalidReason, RobotSpec, compile_robot
from eco.morph.compiler import CompilerThresholds
from eco.morph.spec import BONE_DENSITY, FIRST_BONE, SOFT, compute_bone_inertials

G = 32


def wrapped(labels: np.ndarray, margin: int = 2) -> np.ndarray:
    """Surround every bone voxel by soft tissue out to ``margin`` voxels (a box hull)."""
    out = labels.copy()
    bone = np.argwhere(labels >= FIRST_BONE)
    lo = np.maximum(bone.min(0) - margin, 0)
    hi = np.minimum(bone.max(0) + margin + 1, labels.shape[0])
    box = out[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
    box[box == 0] = SOFT
    return out


def three_bone_chain() -> np.ndarray:
    """Three 6x6x6 bone blocks in a row along x, touching face to face, wrapped in soft."""
    g = np.zeros((G, G, G), np.uint8)
    for n, x0 in enumerate((6, 12, 18)):
        g[x0 : x0 + 6, 13:19, 13:19] = FIRST_BONE + n
    return wrapped(g, margin=2)


def test_chain_gives_hinges_at_the_faces_with_the_right_anchor():
    th = CompilerThresholds.for_grid(G)
    spec = compile_robot(three_bone_chain(), voxel_size=0.01)
    assert isinstance(spec, RobotSpec), spec
    assert spec.bone_count == 3 and spec.joint_count == 2
    # the middle block is nearest the centre of mass: it is the root, both joints leave it
    middle = spec.voxel_bone[np.flatnonzero((spec.voxel_coords[:, 0] == 14) & (spec.voxel_bone >= 0))[0]]
    assert spec.root_bone == middle
    assert set(spec.joint_parent.tolist()) == {spec.root_bone}
    # the contact voxels lie symmetrically about the shared face (x = 12 or x = 18 in grid
    # units) and about the blocks' centre line (y = z = 16): the anchor is there, exactly
    anchors = sorted(spec.joint_anchor.tolist())
    assert np.allclose(anchors[0], [0.12, 0.16, 0.16], atol=1e-12)
    assert np.allclose(anchors[1], [0.18, 0.16, 0.16], atol=1e-12)
    # the contact slab is a square in y-z: its longest principal direction lies in that plane
    # (a unit vector perpendicular to x)
    assert np.allclose(np.linalg.norm(spec.joint_axis, axis=1), 1.0)
    assert np.all(np.abs(spec.joint_axis[:, 0]) < 1e-9)
    assert np.all(spec.joint_lower == -1.5) and np.all(spec.joint_upper == 1.5)
    assert th.min_joints == 2


def test_hinge_axis_follows_the_long_side_of_the_contact():
    """A contact face 12 voxels long in z and 4 wide in y: the hinge axis is z."""
    g = np.zeros((G, G, G), np.uint8)
    for n, x0 in enumerate((4, 12, 20)):
        g[x0 : x0 + 8, 14:18, 10:22] = FIRST_BONE + n
    spec = compile_robot(wrapped(g))
    assert isinstance(spec, RobotSpec), spec
    assert spec.joint_count == 2
    assert np.allclose(np.abs(spec.joint_axis), [[0, 0, 1], [0, 0, 1]], atol=1e-9)


def test_bone_ring_is_merged_into_one_bone():
    """Four bones in a closed square ring touching pairwise: the contact cycle is merged."""
    g = np.zeros((G, G, G), np.uint8)
    z = slice(12, 18)
    g[8:14, 8:14, z] = 2
    g[14:20, 8:14, z] = 3
    g[14:20, 14:20, z] = 4
    g[8:14, 14:20, z] = 5
    # and two legs so that a valid skeleton can remain: attached below the ring's corners
    g[8:14, 8:14, 6:12] = 6
    g[14:20, 14:20, 6:12] = 7
    spec = compile_robot(wrapped(g))
    assert isinstance(spec, RobotSpec), spec
    assert spec.bone_count == 3, "the ring of four should become one bone, plus two legs"
    ring = spec.voxel_bone[(spec.voxel_coords[:, 2] >= 12) & (spec.voxel_bone >= 0)]
    assert len(np.unique(ring)) == 1
    assert spec.joint_count == 2


def test_soft_blob_is_rejected_by_the_rigid_ratio():
    g = np.zeros((G, G, G), np.uint8)
    g[4:28, 4:28, 4:28] = SOFT
    g[14:18, 14:18, 14:18] = 2
    result = compile_robot(g)
    assert isinstance(result, InvalidDesign)
    assert not result
    assert result.reason is InvalidReason.RIGID_RATIO
    assert "0.2" in result.detail


def test_disconnected_voxel_is_removed():
    base = three_bone_chain()
    reference = compile_robot(base)
    stray = base.copy()
    stray[0, 0, 0] = SOFT
    stray[31, 31, 31] = 3
    spec = compile_robot(stray)
    assert isinstance(spec, RobotSpec)
    assert spec.voxel_count == reference.voxel_count
    assert not np.any(np.all(spec.voxel_coords == 0, axis=1))
    assert not np.any(np.all(spec.voxel_coords == 31, axis=1))
    assert np.array_equal(spec.voxel_coords, reference.voxel_coords)


def test_soft_shell_wraps_bones_including_at_the_grid_edge():
    """A bone touching the grid boundary becomes soft within 2 voxels of the edge (reference bug fixed)."""
    g64 = np.zeros((64, 64, 64), np.uint8)
    for n, x0 in enumerate((0, 20, 40)):
        g64[x0 : x0 + 20, 22:42, 22:42] = FIRST_BONE + n
    g64[:, 18:46, 18:46][g64[:, 18:46, 18:46] == 0] = SOFT
    spec = compile_robot(g64)
    assert isinstance(spec, RobotSpec), spec
    grid = spec.label_grid()
    # x = 0 and x = 1 touch the grid's face: they must be soft now, x = 2 keeps bone
    assert np.all(grid[0:2][grid[0:2] > 0] == SOFT)
    assert np.any(grid[2] >= FIRST_BONE)


def test_single_bone_block_inertia_matches_the_solid_cube():
    n, a = 6, 0.01
    coords = np.argwhere(np.ones((n, n, n), bool)).astype(np.int32)
    bone = np.zeros(len(coords), np.int32)
    mass, com, inertia = compute_bone_inertials(coords, bone, 1, a, BONE_DENSITY)
    side = n * a
    m = BONE_DENSITY * side**3
    assert mass[0] == pytest.approx(m, rel=1e-12)
    assert np.allclose(com[0], [side / 2] * 3, atol=1e-15)
    # solid cube about its centre: I = m s^2 / 6 on the diagonal, zero off it
    assert np.allclose(inertia[0], np.eye(3) * m * side**2 / 6.0, rtol=1e-12, atol=1e-15)


def test_compiled_bone_masses_and_inertia_from_voxels():
    spec = compile_robot(three_bone_chain(), voxel_size=0.02)
    assert isinstance(spec, RobotSpec)
    counts = np.bincount(spec.voxel_bone[spec.voxel_bone >= 0], minlength=spec.bone_count)
    assert np.allclose(spec.bone_mass, counts * BONE_DENSITY * 0.02**3)
    for b in range(spec.bone_count):
        inertia = spec.bone_inertia[b]
        assert np.allclose(inertia, inertia.T)
        assert np.all(np.linalg.eigvalsh(inertia) > 0)
    assert spec.total_mass == pytest.approx(
        counts.sum() * BONE_DENSITY * 0.02**3 + np.count_nonzero(spec.voxel_bone < 0) * 800 * 0.02**3
    )


def test_joint_tree_is_oriented_from_the_root():
    from eco.morph import demo_design

    spec = compile_robot(demo_design("quadruped-bilateral-8dof", 32))
    assert isinstance(spec, RobotSpec)
    seen = {spec.root_bone}
    for parent, child in zip(spec.joint_parent, spec.joint_child):
        assert parent in seen, "joints are breadth-first: a parent is reached before its child"
        assert child not in seen
        seen.add(int(child))
    assert seen == set(range(spec.bone_count))


def test_single_bone_pair_has_too_few_joints():
    g = np.zeros((G, G, G), np.uint8)
    g[8:16, 12:20, 12:20] = 2
    g[16:24, 12:20, 12:20] = 3
    result = compile_robot(wrapped(g))
    assert isinstance(result, InvalidDesign)
    assert result.reason is InvalidReason.TOO_FEW_JOINTS


def test_floating_bone_makes_the_skeleton_disconnected():
    g = three_bone_chain()
    g[6:12, 4:10, 4:10] = 0  # make room; then a separate bone inside a soft bridge
    g[6:12, 3:11, 3:11] = SOFT
    g[7:11, 4:8, 4:8] = 5
    g[6:12, 3:14, 11:14] = SOFT  # connects the soft bridge to the body
    result = compile_robot(g)
    assert isinstance(result, InvalidDesign)
    assert result.reason is InvalidReason.DISCONNECTED_SKELETON


def test_empty_grid_is_invalid():
    result = compile_robot(np.zeros((16, 16, 16), np.uint8))
    assert isinstance(result, InvalidDesign) and result.reason is InvalidReason.EMPTY


@pytest.mark.parametrize(
    "bad, message",
    [
        (np.zeros((16, 16), np.uint8), "shape"),
        (np.zeros((16, 16, 8), np.uint8), "shape"),
        (np.zeros((16, 16, 16), np.float32), "dtype"),
        (np.zeros((16, 16, 16), bool), "dtype"),
        (np.full((16, 16, 16), 10, np.uint8), "0..9"),
        (np.full((16, 16, 16), -1, np.int16), "0..9"),
    ],
)
def test_non_label_grids_raise_value_errors(bad, message):
    with pytest.raises(ValueError, match=message):
        compile_robot(bad)


def test_compile_is_deterministic_and_does_not_modify_its_input():
    g = three_bone_chain()
    before = g.copy()
    a, b = compile_robot(g), compile_robot(g)
    assert np.array_equal(g, before)
    for name, value in a.to_arrays().items():
        assert np.array_equal(value, b.to_arrays()[name]), name


def test_spec_save_load_round_trip(tmp_path):
    spec = compile_robot(three_bone_chain())
    spec.save(tmp_path / "spec.npz")
    loaded = RobotSpec.load(tmp_path / "spec.npz")
    for name, value in spec.to_arrays().items():
        other = loaded.to_arrays()[name]
        assert other.dtype == value.dtype and np.array_equal(other, value), name
    assert np.array_equal(loaded.label_grid(), spec.label_grid())


def test_thresholds_scale_with_the_grid():
    t64, t32, t16 = (CompilerThresholds.for_grid(g) for g in (64, 32, 16))
    assert t64 == CompilerThresholds()
    assert t32.min_bone_voxels == pytest.approx(100 / 8)
    assert t32.min_contact_faces == pytest.approx(5 / 4)
    assert t32.min_joint_spacing == pytest.approx(2.0)
    assert t16.shell_distance == pytest.approx(0.5)
    assert t16.min_rigid_ratio == t64.min_rigid_ratio
