"""The compiler's peeled body (steps 1-2: the largest component, cropped, its soft shell peeled), on hand-built grids."""

import numpy as np

from eco.morph.compiler import CompilerThresholds, peeled_body
from eco.morph.spec import FIRST_BONE, SOFT
from test_morph_compiler import G, three_bone_chain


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
