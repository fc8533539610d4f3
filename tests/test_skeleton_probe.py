"""The compiler's peeled body (steps 1-2) and scripts/vae_skeleton_probe.py's counts, on hand-built grids."""

import importlib.util
from pathlib import Path

import numpy as np

from eco.morph.compiler import CompilerThresholds, peeled_body
from eco.morph.spec import FIRST_BONE, SOFT
from test_morph_compiler import G, three_bone_chain, wrapped

_PATH = Path(__file__).resolve().parents[1] / "scripts" / "vae_skeleton_probe.py"
_SPEC = importlib.util.spec_from_file_location("vae_skeleton_probe", _PATH)
probe = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(probe)


def test_peeled_body_crops_to_the_largest_component_and_peels_the_shell():
    g = three_bone_chain()
    g[0, 0, 0] = SOFT  # a stray voxel, not in the largest component
    occupied, work, origin = peeled_body(g, g != 0, CompilerThresholds.for_grid(G))
    # the chain's box: bones x 6..23, y and z 13..18, soft 2 voxels around
    assert origin.tolist() == [4, 11, 11] and occupied.shape == (22, 10, 10) and occupied.all()
    # the bones lie 2 voxels inside the soft hull, beyond the 1-voxel shell at 32^3: none is peeled
    assert np.count_nonzero(work >= FIRST_BONE) == 3 * 6**3
    # a bone reaching the hull loses the voxels within one voxel of the outside
    bare = np.zeros((G, G, G), np.uint8)
    bare[10:16, 10:16, 10:16] = FIRST_BONE
    _, work, _ = peeled_body(bare, bare != 0, CompilerThresholds.for_grid(G))
    assert np.count_nonzero(work >= FIRST_BONE) == 4**3 and np.count_nonzero(work == SOFT) == 6**3 - 4**3


def test_a_chain_keeps_its_three_bones_and_two_contacts():
    assert probe.skeleton_counts(three_bone_chain()) == {
        "labels": 3, "regions": 3, "after_small_thin": 3, "contact_edges": 2, "faces_per_edge": 36.0, "after_cycles": 3}


def test_three_bones_touching_each_other_merge_into_one():
    g = np.zeros((G, G, G), np.uint8)
    g[6:12, 10:16, 13:19] = FIRST_BONE
    g[12:18, 10:16, 13:19] = FIRST_BONE + 1
    g[6:18, 16:22, 13:19] = FIRST_BONE + 2  # along both: a contact cycle of three
    assert probe.skeleton_counts(wrapped(g)) == {
        "labels": 3, "regions": 3, "after_small_thin": 3, "contact_edges": 3, "faces_per_edge": 36.0, "after_cycles": 1}


def test_a_label_in_two_places_is_two_regions():
    g = three_bone_chain()
    g[6:12, 13:19, 13:19] = FIRST_BONE + 2  # the first block takes the third's label: one label, two regions
    counts = probe.skeleton_counts(g)
    assert counts["labels"] == 2 and counts["regions"] == 3 and counts["after_cycles"] == 3


def test_merge_fragments_gives_a_stray_region_its_neighbours_label():
    g = three_bone_chain()
    g[12:18, 13:16, 13:19] = FIRST_BONE + 2  # half the middle block takes the third's label
    g[18:24, 13:19, 13:19] = FIRST_BONE + 3  # and the third block a fourth label
    g[8:10, 20:22, 13:15] = FIRST_BONE + 2  # a stray piece of that label in the first block's soft
    merged = probe.merge_fragments(g)
    # label 4's two regions: the middle half (largest) keeps it; the stray piece touches no bone, keeps it too
    assert np.count_nonzero(merged == FIRST_BONE + 2) == np.count_nonzero(g == FIRST_BONE + 2)
    g[8:10, 16:19, 13:15] = FIRST_BONE + 2  # now a piece inside the first block (label 2)
    merged = probe.merge_fragments(g)
    assert np.all(merged[8:10, 16:19, 13:15] == FIRST_BONE) and np.all(merged[12:18, 13:16, 13:19] == FIRST_BONE + 2)
