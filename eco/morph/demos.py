"""Hand-made demo body plans (evo by demo) at any grid size, and bone re-indexing.

Every demo is drawn from primitives laid out on a 16-voxel reference cube and scaled by G / 16,
so the same body comes out at 16^3, 32^3, 64^3 or any other grid. Bones are at least two voxels
thick at 16^3 and wrapped in soft tissue; hinges form where bones touch, and each leg's contact
patch is longer along the intended hinge axis than across it, so that the compiler's principal
axis rule gives the intended hinge. Symmetric demos are symmetric about the grid's centre lines,
which voxel centres respect exactly, so their legs have identical voxel counts.

Demos (joint counts): ``quadruped-radial-8dof`` (8: spherical torso, four two-segment legs
placed radially; Demo 1 of the paper), ``quadruped-bilateral-4dof`` (4; Demo 2),
``quadruped-bilateral-8dof`` (8; Demo 3), ``biped`` (4), ``hexapod`` (6).

Nine bones need more than the 8 bone labels of the label convention: bone labels are reused by
bones that do not touch (a bone is a connected region of one label, see the compiler).
"""

from __future__ import annotations

import numpy as np

from eco.morph.raster import Box, Primitive, Sphere, rasterize
from eco.morph.spec import FIRST_BONE, MAX_BONE_LABELS

#: The reference cube the demos are laid out on [voxels].
LAYOUT_GRID = 16.0
#: Soft tissue around every bone [layout voxels].
SOFT_MARGIN = 1.0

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


def _box(center, half, label, axes=_IDENTITY) -> Box:
    return Box(tuple(map(float, center)), axes, tuple(map(float, half)), SOFT_MARGIN, label)


def _radial_quadruped() -> list[Primitive]:
    """Demo 1: spherical torso, four identical two-segment legs at 45, 135, 225, 315 degrees."""
    c = np.array([8.0, 8.0, 7.5])
    prims: list[Primitive] = [Sphere(tuple(c), 2.6, 2.6 + SOFT_MARGIN, FIRST_BONE)]
    # labels: torso 2, upper legs 3..6, lower legs 7, 8 and then reuse the upper-leg labels of
    # the opposite leg (3, 4), which is on the far side of the torso
    lower_labels = (7, 8, 3, 4)
    for k in range(4):
        theta = np.pi / 4 + k * np.pi / 2
        e = np.array([np.cos(theta), np.sin(theta), 0.0])  # radial
        t = np.array([-np.sin(theta), np.cos(theta), 0.0])  # tangential: the hinge axis
        z = np.array([0.0, 0.0, 1.0])
        axes = (tuple(e), tuple(t), tuple(z))
        # upper leg: radial slab from inside the torso sphere out to r = 5.6, 2 voxels thick
        upper_center = c + 4.0 * e + np.array([0.0, 0.0, -0.5])
        prims.append(_box(upper_center, (1.6, 2.0, 1.0), FIRST_BONE + 1 + k, axes))
        # lower leg: a vertical column hanging from the outer end of the upper leg to the ground
        lower_center = np.array([c[0], c[1], 0.0]) + 6.5 * e + np.array([0.0, 0.0, 3.55])
        prims.append(_box(lower_center, (0.9, 2.0, 2.45), lower_labels[k], axes))
    return prims


def _slab_walker(torso_half, torso_z, legs, segments, leg_half_xy, leg_bottom) -> list[Primitive]:
    """A box torso with legs hanging below it, each of ``segments`` stacked boxes.

    ``legs``: (x, y) leg centres in layout voxels. Hinges run along y (the legs swing fore-aft):
    each leg's footprint is longer in y than in x.
    """
    torso_bottom = torso_z - torso_half[2]
    prims: list[Primitive] = [_box((8.0, 8.0, torso_z), torso_half, FIRST_BONE)]
    height = (torso_bottom - leg_bottom) / segments
    next_label = FIRST_BONE + 1
    for x, y in legs:
        for s in range(segments):
            top = torso_bottom - s * height
            center = (x, y, top - height / 2)
            label = next_label
            next_label += 1
            if next_label > FIRST_BONE + MAX_BONE_LABELS - 1:
                next_label = FIRST_BONE + 1
            prims.append(_box(center, (leg_half_xy[0], leg_half_xy[1], height / 2), label))
    return prims


def _bilateral_quadruped(segments: int) -> list[Primitive]:
    legs = [(8.0 + sx * 3.7, 8.0 + sy * 2.6) for sx in (-1, 1) for sy in (-1, 1)]
    if segments == 1:
        return _slab_walker((5.0, 4.6, 1.5), 9.0, legs, 1, (0.9, 2.0), 1.0)
    # two segments: nine bones; lower legs reuse labels of the diagonally opposite upper legs
    prims = _slab_walker((5.0, 4.6, 1.5), 10.0, legs, 2, (0.9, 2.0), 1.0)
    relabel = {}
    upper = [p for i, p in enumerate(prims[1:]) if i % 2 == 0]
    lower = [p for i, p in enumerate(prims[1:]) if i % 2 == 1]
    for k, p in enumerate(upper):
        relabel[id(p)] = FIRST_BONE + 1 + k
    for k, p in enumerate(lower):
        relabel[id(p)] = (FIRST_BONE + 5 + k) if k < 3 else FIRST_BONE + 1  # 7, 8, 9, then 3
    out = [prims[0]]
    for p in prims[1:]:
        out.append(Box(p.center, p.axes, p.half_extents, p.soft_margin, relabel[id(p)]))
    return out


def _biped() -> list[Primitive]:
    return _slab_walker((3.4, 5.0, 2.4), 10.6, [(8.0, 5.4), (8.0, 10.6)], 2, (1.4, 2.0), 1.0)


def _hexapod() -> list[Primitive]:
    legs = [(8.0 + sx * 4.7, 8.0 + sy * 2.6) for sx in (-1, 0, 1) for sy in (-1, 1)]
    return _slab_walker((6.2, 4.6, 1.5), 8.5, legs, 1, (0.9, 2.0), 1.0)


_BUILDERS = {
    "quadruped-radial-8dof": _radial_quadruped,
    "quadruped-bilateral-4dof": lambda: _bilateral_quadruped(1),
    "quadruped-bilateral-8dof": lambda: _bilateral_quadruped(2),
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
    """The label grid (grid, grid, grid), uint8, of a hand-made demo body plan."""
    if name not in _BUILDERS:
        raise ValueError(f"unknown demo {name!r}; choose one of {', '.join(_BUILDERS)}")
    if grid < LAYOUT_GRID:
        raise ValueError(f"demos need a grid of at least {int(LAYOUT_GRID)} voxels a side, got {grid}")
    s = grid / LAYOUT_GRID
    return rasterize([_scale(p, s) for p in _BUILDERS[name]()], grid)


def revoxelize(labels: np.ndarray, seed: int, max_bone_labels: int = MAX_BONE_LABELS) -> np.ndarray:
    """The same body with its bone ids randomly re-indexed (a permutation of 2..K+1).

    Used to encode a demo into a latent prior: the VAE sees many equivalent labelings.
    """
    labels = np.asarray(labels)
    rng = np.random.default_rng(seed)
    lut = np.arange(FIRST_BONE + max_bone_labels, dtype=np.uint8)
    lut[FIRST_BONE:] = FIRST_BONE + rng.permutation(max_bone_labels)
    return lut[labels]
