"""The rasteriser against closed-form distances; the compiler's ball morphology against scipy's and
its bone-region bookkeeping against a recount."""

import numpy as np
import pytest
from scipy import ndimage

from eco.morph.compiler import _ball, _ball_morphology, _face_contacts, _largest_component, _Regions
from eco.morph.raster import Box, Capsule, Sphere, rasterize
from eco.morph.spec import EMPTY, FIRST_BONE, SOFT

G = 24


def centres(grid: int) -> np.ndarray:
    """Voxel centres (G, G, G, 3), float64."""
    axis = np.arange(grid) + 0.5
    return np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1)


def segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(distance to the segment a-b, parameter t of the closest point before clipping), float64."""
    ab = b - a
    t = ((points - a) @ ab) / (ab @ ab)
    closest = a + np.clip(t, 0.0, 1.0)[..., None] * ab
    return np.linalg.norm(points - closest, axis=-1), t


def away_from(values: np.ndarray, edges: list[float], margin: float = 1e-3) -> np.ndarray:
    """Cells whose value is not within ``margin`` of any edge (where float32 rounding may go either way)."""
    keep = np.ones(values.shape, bool)
    for edge in edges:
        keep &= np.abs(values - edge) > margin
    return keep


def test_capsule_voxels_follow_the_distance_to_its_segment():
    a, b = np.array([4.2, 5.1, 6.3]), np.array([19.7, 14.4, 11.9])
    labels = rasterize([Capsule(tuple(a), tuple(b), 2.6, 4.1, FIRST_BONE + 3)], G)
    dist, t = segment_distance(centres(G), a, b)
    bone = (dist <= 2.6) & (t >= 0) & (t <= 1)
    soft = (dist <= 4.1) & ~bone
    keep = away_from(dist, [2.6, 4.1]) & away_from(t, [0.0, 1.0])
    assert bone.sum() > 100 and soft.sum() > 100
    assert np.all((labels == FIRST_BONE + 3)[keep] == bone[keep])
    assert np.all((labels == SOFT)[keep] == soft[keep])
    assert np.all((labels == EMPTY)[keep] == (dist > 4.1)[keep])


def test_sphere_and_rotated_box_voxels_follow_their_closed_forms():
    c = np.array([7.3, 8.8, 12.1])
    angle = 0.6
    axes = np.array([[np.cos(angle), np.sin(angle), 0.0], [-np.sin(angle), np.cos(angle), 0.0], [0.0, 0.0, 1.0]])
    half = np.array([5.2, 2.3, 3.1])
    box_centre = np.array([15.4, 14.2, 10.6])
    labels = rasterize(
        [Sphere(tuple(c), 3.3, 5.2, FIRST_BONE), Box(tuple(box_centre), tuple(map(tuple, axes)), tuple(half), 1.5, FIRST_BONE + 1)], G
    )
    points = centres(G)
    dist = np.linalg.norm(points - c, axis=-1)
    local = np.abs((points - box_centre) @ axes.T)
    ratio = np.max(local / half, axis=-1)
    soft_box = np.all(local <= half + 1.5, axis=-1)
    keep = away_from(dist, [3.3, 5.2]) & away_from(ratio, [1.0]) & np.all(away_from(local - half, [0.0, 1.5]), axis=-1)
    sphere_bone, box_bone = dist <= 3.3, ratio <= 1.0
    # the two bones overlap nowhere here, so each voxel's label is its own primitive's
    assert not np.any(sphere_bone & box_bone)
    assert sphere_bone.sum() > 50 and box_bone.sum() > 50
    assert np.all((labels == FIRST_BONE)[keep] == sphere_bone[keep])
    assert np.all((labels == FIRST_BONE + 1)[keep] == box_bone[keep])
    occupied = (dist <= 5.2) | soft_box
    assert np.all((labels != EMPTY)[keep] == occupied[keep])


def test_overlapping_bones_go_to_the_primitive_the_voxel_lies_deeper_in():
    # two crossing capsules; where both bones claim a voxel, the smaller distance / radius wins
    a = Capsule((3.0, 12.0, 12.0), (21.0, 12.0, 12.0), 3.0, 4.0, FIRST_BONE)
    b = Capsule((12.0, 3.0, 12.5), (12.0, 21.0, 12.5), 2.0, 3.0, FIRST_BONE + 1)
    for order in ([a, b], [b, a]):
        labels = rasterize(order, G)
        points = centres(G)
        da, _ = segment_distance(points, np.array(a.a), np.array(a.b))
        db, _ = segment_distance(points, np.array(b.a), np.array(b.b))
        both = (da <= 3.0) & (db <= 2.0)
        depth_a, depth_b = da / 3.0, db / 2.0
        keep = both & (np.abs(depth_a - depth_b) > 1e-3)
        assert keep.sum() > 10
        expected = np.where(depth_a < depth_b, FIRST_BONE, FIRST_BONE + 1)
        assert np.array_equal(labels[keep], expected[keep])


@pytest.mark.parametrize("radius", [0.5, 1.0, 1.5, 2.0, 2.5, 3.0])
def test_ball_morphology_is_scipy_binary_erosion_and_dilation(radius):
    rng = np.random.default_rng(int(radius * 10))
    # random blobs (smoothed noise), thin slabs and cells at the grid's faces and corners
    mask = ndimage.uniform_filter(rng.random((19, 23, 17)), 3) > 0.5
    mask[0, :, :] = True
    mask[:, -1, 3] = True
    mask[10, 10, :] = True
    for erode, reference in ((True, ndimage.binary_erosion), (False, ndimage.binary_dilation)):
        ours = _ball_morphology(mask, radius, erode)
        assert ours.shape == mask.shape and ours.dtype == bool
        assert np.array_equal(ours, reference(mask, structure=_ball(radius)))
    # erosion never grows a mask and dilation never shrinks it
    assert not np.any(_ball_morphology(mask, radius, True) & ~mask)
    assert not np.any(mask & ~_ball_morphology(mask, radius, False))


def test_largest_component_keeps_the_first_of_equal_components_in_scan_order():
    occupied = np.zeros((12, 12, 12), bool)
    occupied[6:9, 2:5, 2:5] = True  # 27 cells, later in scan order
    occupied[1:4, 7:10, 7:10] = True  # 27 cells, first in scan order
    occupied[10, 10, 10] = True
    kept, lower, upper = _largest_component(occupied)
    assert kept.sum() == 27 and kept[1, 7, 7] and not kept[6, 2, 2] and not kept[10, 10, 10]
    assert lower.tolist() == [1, 7, 7] and upper.tolist() == [4, 10, 10]
    occupied[6:9, 2:5, 5] = True  # now the later blob is larger
    kept, lower, upper = _largest_component(occupied)
    assert kept.sum() == 36 and kept[6, 2, 2]
    assert lower.tolist() == [6, 2, 2] and upper.tolist() == [9, 5, 6]
    single = np.zeros((5, 5, 5), bool)
    single[2, 1:4, 2] = True
    kept, lower, upper = _largest_component(single)
    assert np.array_equal(kept, single) and lower.tolist() == [2, 1, 2] and upper.tolist() == [3, 4, 3]


def test_bone_regions_keep_sizes_and_contacts_equal_to_a_recount_through_merges_and_drops():
    rng = np.random.default_rng(3)
    # blocky random bone labels in soft tissue: many regions, many touching pairs
    coarse = rng.integers(FIRST_BONE - 1, FIRST_BONE + 6, size=(5, 6, 4)).astype(np.uint8)
    labels = np.kron(coarse, np.ones((3, 3, 3), np.uint8))
    labels[rng.random(labels.shape) < 0.15] = SOFT
    regions = _Regions(labels)
    assert len(regions.label_of) > 10

    def check():
        counts = np.bincount(regions.grid.ravel(), minlength=max(regions.label_of, default=0) + 1)
        assert regions.size == {r: int(counts[r]) for r in regions.label_of}
        assert regions.contacts == _face_contacts(regions.grid)
        # the grid's bone cells all lie in the core view
        assert np.count_nonzero(regions.core) == np.count_nonzero(regions.grid)

    check()
    while len(regions.label_of) > 1:
        ids = sorted(regions.label_of)
        region = ids[int(rng.integers(len(ids)))]
        neighbours = sorted({b if a == region else a for a, b in regions.contacts if region in (a, b)})
        if neighbours and rng.random() < 0.8:
            regions.merge(region, neighbours[int(rng.integers(len(neighbours)))])
        else:
            regions.drop(region)
        check()
