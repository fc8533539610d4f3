"""Hand-made demo body plans (evo by demo) at any grid size, and bone re-indexing.

Scale. Every demo is laid out on a 16-voxel reference cube and scaled by G / 16. The run config
gives a G^3 design the voxel size 0.64 m / G, so one layout voxel is 4 cm at every grid and a
demo has the same physical size at 16^3, 32^3 and 64^3 (the paper: 64^3 voxels of 1 cm). The
paper sets the pretraining height threshold h_min = 0.15 m at "roughly 0.75 of the starting Z
height of the torso CoM of all three predesigned demos": the quadrupeds' torsos start at 0.20 m
(the bilateral ones at 0.22 m at 16^3, see below); they weigh 9-12 kg at 32^3 and 64^3, and
each stands at zero action on its 6 N m motors (tests/test_demo_stance.py).

Resolution. Bones are at least one layout voxel (4 cm) thick, so that they exist at 16^3. Bone
faces lie on the 4 cm lines or half way between them; a face half way (a voxel centre at 16^3,
a voxel face at 32^3 and 64^3) is moved by ``NUDGE`` to say which way it snaps at 16^3, so that
no voxel centre lies on a face at any of the three grids. At 32^3 and 64^3 every bone is wrapped
in ``SKIN`` (2 cm of soft tissue, which the compiler's soft-shell rule leaves alone: at 64^3 it
turns bone within 2 voxels of the outside soft), and the two grids hold the same body. At 16^3 a
skin voxel is 4 cm: ``COARSE_SKIN`` puts one on the faces that lie on the 4 cm lines only (a
full shell would fail the compiler's rigid ratio), so the 16^3 quadrupeds weigh more (15-18 kg);
without it the shipped 16^3 VAE does not reconstruct them (IoU of the decoded demo prior 0.2
instead of 0.53-0.67, tests/test_genome_shipped.py).

Hinges. The compiler sets a hinge's axis along the first principal axis of the two bones'
contact voxels. Every hinge therefore joins a bar (4 by 8 cm at 32^3 / 64^3, 4 by 12 cm at 16^3)
lying along the intended axis, and the limbs between bars are 4 cm square shafts. Feet stand on
soft tissue (2 cm at 32^3 / 64^3, one 4 cm voxel at 16^3); at 16^3 a foot ends in a bar so that
its pad is more than one node wide (a single pad node under a one-voxel foot is squeezed out
sideways and the bone reaches the ground).

Demos (joint counts): ``quadruped-radial-8dof`` (8; Demo 1 of the paper: a spherical torso and
four identical two-segment legs placed radially, along +-x and +-y, the root above the bone COM
by a mass bias of 2.2 voxels at 64^3 against the paper's 2.22), ``quadruped-bilateral-4dof``
(4; Demo 2), ``quadruped-bilateral-8dof`` (8; Demo 3), ``biped`` (4), ``hexapod`` (6). The
bilateral bodies have an H-shaped torso frame (a spine along x, one cross bar over each pair of
legs) and legs that swing fore and aft (hinges along y).

Nine bones need more than the 8 bone labels of the label convention: bone labels are reused by
bones that do not touch (a bone is a connected region of one label, see the compiler).
"""

from __future__ import annotations

import numpy as np

from eco.morph.raster import Box, Primitive, Sphere, rasterize
from eco.morph.spec import FIRST_BONE, MAX_BONE_LABELS

#: The reference cube the demos are laid out on [layout voxels]; one layout voxel is 4 cm at
#: the run config's voxel size (0.64 m / G).
LAYOUT_GRID = 16.0
#: Soft tissue around every bone [layout voxels]: 1.8 cm, two voxels at 64^3, one at 32^3.
SKIN = 0.45
#: Soft tissue around every bone on coarse grids (under 32) [layout voxels]: one voxel (4 cm) on
#: faces that lie on the 4 cm lines, none on faces half way between them (see ``NUDGE``).
COARSE_SKIN = 0.55
#: Moves a face that lies half way between 4 cm lines off the 16^3 voxel centres [layout voxels].
NUDGE = 0.05
#: Height of the foot bones' lower face [layout voxels]: 2 cm (at 16^3: 4 cm, one voxel of pad).
FOOT = 0.5 + NUDGE
#: The bodies' centre line in x and y [layout voxels]: a voxel centre at 16^3, so that a bar three
#: voxels wide is centred on it.
CENTRE = 8.5
#: Half width of a hinge bar and of a shaft [layout voxels]: bars 12 cm at 16^3, 8 cm at 32^3 and
#: 64^3; shafts 4 cm at every grid.
BAR_HALF = 1.0 + NUDGE
SHAFT_HALF = 0.5

#: Expected joint count of each demo.
DEMO_JOINTS = {
    "quadruped-radial-8dof": 8,
    "quadruped-bilateral-4dof": 4,
    "quadruped-bilateral-8dof": 8,
    "biped": 4,
    "hexapod": 6,
}
#: The paper's three quadruped demos (effective limb count 4).
QUADRUPED_DEMOS = ("quadruped-radial-8dof", "quadruped-bilateral-4dof", "quadruped-bilateral-8dof")

_IDENTITY = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


def _bone(lo, hi, label: int, coarse: bool) -> Box:
    """An axis-aligned bone box from corner ``lo`` to corner ``hi``, with its skin unless coarse."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return Box(tuple((lo + hi) / 2), _IDENTITY, tuple((hi - lo) / 2), COARSE_SKIN if coarse else SKIN, label)


def _turned(lo, hi, quarter: int) -> tuple[np.ndarray, np.ndarray]:
    """Corners of the box (lo, hi), given relative to the centre line for the leg along +x,
    turned by ``quarter`` x 90 degrees about the vertical centre line (z kept)."""
    cos, sin = ((1, 0), (0, 1), (-1, 0), (0, -1))[quarter]
    corners = np.array([[x, y] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])], float)
    turned = corners @ np.array([[cos, sin], [-sin, cos]], float)
    return np.r_[turned.min(axis=0) + CENTRE, lo[2]], np.r_[turned.max(axis=0) + CENTRE, hi[2]]


def _radial_quadruped(coarse: bool) -> list[Primitive]:
    """Demo 1: a spherical torso at 0.20 m, four two-segment legs along +-x and +-y.

    Per leg (radial r, tangential t, from the centre line; layout voxels): the upper leg is a hip
    bar (r 1.5..2.5, |t| <= 1, pressed into the torso) and a shaft out to r = 3.5, at z 5..6 (just
    above the torso's centre); the lower leg hangs from the shaft's end: a knee bar (z 4..5), a
    shaft (r 2.5..3, 2 cm thick; 4 cm at 16^3) and a foot bar (|t| <= 1). Both hinges lie
    along t. The torso's size and the upper legs' height set the mass bias (the root above the
    bone COM): 2.2 voxels at 64^3, as the paper's 2.22.
    """
    z_centre, bone_radius = 5.0, 1.8
    prims: list[Primitive] = [
        Sphere((CENTRE, CENTRE, z_centre), bone_radius, bone_radius + (COARSE_SKIN if coarse else SKIN), FIRST_BONE)
    ]
    # labels: torso 2, upper legs 3..6, lower legs 7, 8, then the upper-leg labels of the +x and
    # +y legs (3, 4) for the -x and -y lower legs, which are on the far side of the torso
    lower_labels = (7, 8, 3, 4)
    upper_z = (5.0, 6.0)
    knee_r = (2.5, 3.5)
    shaft_r = (2.5, 3.5) if coarse else (2.5, 3.0)
    foot_z = (FOOT, FOOT + 1.0) if coarse else (FOOT, 1.0)
    for k in range(4):
        upper, lower = FIRST_BONE + 1 + k, lower_labels[k]
        prims.append(_bone(*_turned((1.5, -BAR_HALF, upper_z[0]), (2.5 + NUDGE, BAR_HALF, upper_z[1]), k), upper, coarse))
        prims.append(_bone(*_turned((1.5, -SHAFT_HALF, upper_z[0]), (knee_r[1], SHAFT_HALF, upper_z[1]), k), upper, coarse))
        prims.append(_bone(*_turned((knee_r[0], -BAR_HALF, upper_z[0] - 1.0), (knee_r[1], BAR_HALF, upper_z[0]), k), lower, coarse))
        prims.append(_bone(*_turned((shaft_r[0], -SHAFT_HALF, FOOT), (shaft_r[1], SHAFT_HALF, upper_z[0]), k), lower, coarse))
        prims.append(_bone(*_turned((knee_r[0], -BAR_HALF, foot_z[0]), (knee_r[1], BAR_HALF, foot_z[1]), k), lower, coarse))
    return prims


def _label_cycle():
    """Bone labels 3, 4, ... for legs, wrapping round to 3 after the last label."""
    label = FIRST_BONE + 1
    while True:
        yield label
        label = label + 1 if label < FIRST_BONE + MAX_BONE_LABELS - 1 else FIRST_BONE + 1


def _frame_walker(leg_x, leg_y, segments: int, coarse: bool, foot_half_x: float = SHAFT_HALF,
                  spine_half: float = 0.0) -> list[Primitive]:
    """An H-shaped torso frame (spine along x, a cross bar over each row of legs) at 0.20 m with
    legs hanging below it that swing fore and aft (hinges along y).

    ``leg_x``, ``leg_y``: the legs' centre lines [layout voxels], voxel centres at 16^3. Each leg
    has a hip bar (along y) under its cross bar and a shaft; with two segments the lower leg has
    a knee bar under the upper shaft; every leg ends in a foot bar (along y). ``foot_half_x``
    widens the feet along x; ``spine_half`` (when larger than the legs' reach) sets the spine's
    half length. Layout voxels in z: torso 4.5..5.5 (0.18..0.22 m), hip bar 3.5..4.5, knee bar
    1.5..2.5, foot bar 0.5..1 (2 cm); at 16^3 every face snaps up by half a voxel (the torso at
    0.20..0.24 m, the foot bar one voxel).
    """
    torso = (4.5 + NUDGE, 5.5 + NUDGE)
    hip = (3.5 + NUDGE, 4.5 + NUDGE)
    knee = (1.5 + NUDGE, 2.5 + NUDGE)
    x_lo, x_hi = min(min(leg_x) - 0.5, CENTRE - spine_half), max(max(leg_x) + 0.5, CENTRE + spine_half)
    y_lo, y_hi = min(leg_y) - BAR_HALF, max(leg_y) + BAR_HALF
    prims: list[Primitive] = [_bone((x_lo, CENTRE - 0.5, torso[0]), (x_hi, CENTRE + 0.5, torso[1]), FIRST_BONE, coarse)]
    for x in leg_x:
        prims.append(_bone((x - 0.5, y_lo, torso[0]), (x + 0.5, y_hi, torso[1]), FIRST_BONE, coarse))
    labels = _label_cycle()
    for x in leg_x:
        for y in leg_y:
            upper = next(labels)
            prims.append(_bone((x - 0.5, y - BAR_HALF, hip[0]), (x + 0.5, y + BAR_HALF, hip[1]), upper, coarse))
            lower = upper
            if segments == 1:
                prims.append(_bone((x - 0.5, y - SHAFT_HALF, FOOT), (x + 0.5, y + SHAFT_HALF, hip[0]), upper, coarse))
            else:
                lower = next(labels)
                prims.append(_bone((x - 0.5, y - SHAFT_HALF, knee[1]), (x + 0.5, y + SHAFT_HALF, hip[0]), upper, coarse))
                prims.append(_bone((x - 0.5, y - BAR_HALF, knee[0]), (x + 0.5, y + BAR_HALF, knee[1]), lower, coarse))
                prims.append(_bone((x - 0.5, y - SHAFT_HALF, FOOT), (x + 0.5, y + SHAFT_HALF, knee[0]), lower, coarse))
            foot_x = max(0.5, foot_half_x)
            top = FOOT + 1.0 if coarse else 1.0
            prims.append(_bone((x - foot_x, y - BAR_HALF, FOOT), (x + foot_x, y + BAR_HALF, top), lower, coarse))
    return prims


def _bilateral_quadruped(segments: int, coarse: bool) -> list[Primitive]:
    """Demos 2 and 3: four legs at x = 8.5 -+ 3, y = 8.5 -+ 2 (feet 24 cm apart fore-aft, 16 cm
    across), one segment (4 hinges) or two (8)."""
    return _frame_walker((CENTRE - 3.0, CENTRE + 3.0), (CENTRE - 2.0, CENTRE + 2.0), segments, coarse)


def _biped(coarse: bool) -> list[Primitive]:
    """Two two-segment legs under a torso bar 24 cm long (28 cm at 16^3), with feet 8 cm long
    (12 cm at 16^3) so that it can stand fore and aft."""
    return _frame_walker((CENTRE,), (CENTRE - 2.0, CENTRE + 2.0), 2, coarse, foot_half_x=BAR_HALF,
                         spine_half=3.0 + NUDGE)


def _hexapod(coarse: bool) -> list[Primitive]:
    """Six one-segment legs in three rows, at x = 8.5 - 3, 8.5, 8.5 + 3."""
    return _frame_walker((CENTRE - 3.0, CENTRE, CENTRE + 3.0), (CENTRE - 2.0, CENTRE + 2.0), 1, coarse)


_BUILDERS = {
    "quadruped-radial-8dof": _radial_quadruped,
    "quadruped-bilateral-4dof": lambda coarse: _bilateral_quadruped(1, coarse),
    "quadruped-bilateral-8dof": lambda coarse: _bilateral_quadruped(2, coarse),
    "biped": _biped,
    "hexapod": _hexapod,
}


def _scale(prim: Primitive, s: float) -> Primitive:
    if isinstance(prim, Sphere):
        return Sphere(tuple(np.asarray(prim.center) * s), prim.bone_radius * s, prim.soft_radius * s, prim.bone_label)
    return Box(
        tuple(np.asarray(prim.center) * s),
        prim.axes,
        tuple(np.asarray(prim.half_extents) * s),
        prim.soft_margin * s,
        prim.bone_label,
    )


def demo_names() -> tuple[str, ...]:
    """Names accepted by ``demo_design``."""
    return tuple(_BUILDERS)


def demo_design(name: str, grid: int) -> np.ndarray:
    """The label grid (grid, grid, grid), uint8, of a hand-made demo body plan.

    Meant for the run config's voxel size 0.64 m / grid (one layout voxel = 4 cm) and for grids
    that are multiples of 16, whose voxel faces lie on the layout's 4 cm lines (other grids
    compile, with parts snapped differently). Grids under 32 are coarse (``COARSE_SKIN``, foot
    bars).
    """
    if name not in _BUILDERS:
        raise ValueError(f"unknown demo {name!r}; choose one of {', '.join(_BUILDERS)}")
    if grid < LAYOUT_GRID:
        raise ValueError(f"demos need a grid of at least {int(LAYOUT_GRID)} voxels a side, got {grid}")
    s = grid / LAYOUT_GRID
    return rasterize([_scale(p, s) for p in _BUILDERS[name](grid < 32)], grid)


def revoxelize(labels: np.ndarray, seed: int, max_bone_labels: int = MAX_BONE_LABELS) -> np.ndarray:
    """The same body with its bone ids randomly re-indexed (a permutation of 2..K+1).

    Used to encode a demo into a latent prior: the VAE sees many equivalent labelings.
    """
    labels = np.asarray(labels)
    rng = np.random.default_rng(seed)
    lut = np.arange(FIRST_BONE + max_bone_labels, dtype=np.uint8)
    lut[FIRST_BONE:] = FIRST_BONE + rng.permutation(max_bone_labels)
    return lut[labels]
