"""Small hand-made robots for tests and smoke runs (numpy; no compiler needed)."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from eco.morph.spec import BONE_DENSITY, FIRST_BONE, JOINT_LIMIT, SOFT, RobotSpec, compute_bone_inertials


def chain_robot(
    bone_count: int = 3,
    bone_length: int = 4,
    bone_width: int = 2,
    soft_shell: int = 1,
    axes: tuple[str, ...] = ("y",),
    voxel_size: float = 0.01,
) -> RobotSpec:
    """A row of ``bone_count`` bone blocks along x (each ``bone_length`` x ``bone_width`` x
    ``bone_width`` voxels, touching), wrapped in ``soft_shell`` voxels of soft tissue (26-dilation).

    The root is the middle bone; hinge j joins blocks j and j+1 at the centre of their shared
    face, about ``axes[j % len(axes)]`` ("x", "y" or "z"). Joints are listed breadth-first.
    """
    s = soft_shell
    size = np.array([bone_count * bone_length, bone_width, bone_width]) + 2 * s
    grid = int(size.max())
    bone = np.full((grid, grid, grid), -1, np.int32)
    for b in range(bone_count):
        bone[s + b * bone_length : s + (b + 1) * bone_length, s : s + bone_width, s : s + bone_width] = b
    occupied = bone >= 0
    if s > 0:  # (scipy's iterations=0 would dilate until nothing changes: fill the grid)
        occupied = ndimage.binary_dilation(occupied, structure=np.ones((3, 3, 3), bool), iterations=s)
    coords = np.argwhere(occupied).astype(np.int32)
    voxel_bone = bone[tuple(coords.T)]
    labels = np.where(voxel_bone >= 0, voxel_bone + FIRST_BONE, SOFT).astype(np.uint8)
    mass, com, inertia = compute_bone_inertials(coords, voxel_bone, bone_count, voxel_size, BONE_DENSITY)
    root = bone_count // 2
    # breadth-first from the root: alternate outwards
    pairs = []
    for d in range(1, bone_count):
        for child in (root - d, root + d):
            if 0 <= child < bone_count:
                parent = child + 1 if child < root else child - 1
                pairs.append((parent, child))
    unit = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
    anchors, axis_list = [], []
    for k, (p, c) in enumerate(pairs):
        face = s + max(p, c) * bone_length
        anchors.append(np.array([face, s + bone_width / 2, s + bone_width / 2]) * voxel_size)
        axis_list.append(unit[axes[k % len(axes)]])
    J = len(pairs)
    return RobotSpec(
        grid_size=grid,
        voxel_size=voxel_size,
        voxel_coords=coords,
        voxel_labels=labels,
        voxel_bone=voxel_bone.astype(np.int32),
        bone_mass=mass,
        bone_com=com,
        bone_inertia=inertia,
        joint_parent=np.array([p for p, _ in pairs], np.int32),
        joint_child=np.array([c for _, c in pairs], np.int32),
        joint_anchor=np.array(anchors, np.float64).reshape(J, 3),
        joint_axis=np.array(axis_list, np.float64).reshape(J, 3),
        joint_lower=np.full(J, -JOINT_LIMIT),
        joint_upper=np.full(J, JOINT_LIMIT),
        joint_contact=np.full(J, bone_width * bone_width, np.int32),
        root_bone=root,
    )


def synthetic_robots(count: int, grid: int, seed: int, voxel_size: float = 0.01, max_tries: int = 50) -> list[RobotSpec]:
    """The first ``count`` valid robots compiled from ``eco.morph`` synthetic body plans.

    Plans are drawn in batches (seeds ``seed``, ``seed + 1``, ...) until ``count`` compile.
    """
    from eco.morph.bodyplans import generate_body_plans
    from eco.morph.compiler import compile_robot

    specs: list[RobotSpec] = []
    for attempt in range(max_tries):
        for labels in generate_body_plans(max(2 * count, 8), grid, seed + attempt):
            spec = compile_robot(labels, voxel_size=voxel_size)
            if spec:
                specs.append(spec)
                if len(specs) == count:
                    return specs
    raise RuntimeError(f"only {len(specs)} of {count} synthetic {grid}^3 designs compiled in {max_tries} batches")


def demo_robot(name: str = "quadruped-radial-8dof", grid: int = 32, voxel_size: float = 0.01) -> RobotSpec:
    """A compiled ``eco.morph`` demo design."""
    from eco.morph.compiler import compile_robot
    from eco.morph.demos import demo_design

    spec = compile_robot(demo_design(name, grid), voxel_size=voxel_size)
    if not spec:
        raise RuntimeError(f"demo design {name} at {grid}^3 does not compile: {spec}")
    return spec


def a_frame_robot(
    leg_length: int = 12,
    leg_width: int = 2,
    half_angle: float = float(np.arctan(0.5)),
    soft_feet: int = 0,
    voxel_size: float = 0.01,
) -> RobotSpec:
    """Two straight bone legs joined by a hinge (about y) at their top, standing as an A.

    Each leg is a bar of ``leg_width`` x ``leg_width`` voxels in cross-section and ``leg_length``
    voxels long, tilted by ``half_angle`` [rad] from the vertical in the x-z plane. Without motor
    gains it is a statics problem with a closed form: each foot carries half the weight and needs
    a friction coefficient of ``tan(half_angle) / 2`` to keep from splaying (0.25 at the default
    angle, tan = 1/2). ``soft_feet`` > 0 wraps the lowest ``soft_feet`` layers of the legs in one
    voxel of soft tissue; 0 leaves bare bone on the ground.
    """
    a = voxel_size
    c, s = np.cos(half_angle), np.sin(half_angle)
    span = leg_length * s + leg_width * c
    height = leg_length * c + leg_width * s
    grid = int(np.ceil(2 * span + 4)), int(np.ceil(leg_width + 2)) + 2, int(np.ceil(height + 3))
    apex = np.array([grid[0] / 2.0, grid[1] / 2.0, height + 1.0])  # [voxels]
    idx = np.stack(np.meshgrid(*[np.arange(n) for n in grid], indexing="ij"), axis=-1).reshape(-1, 3)
    centre = idx + 0.5 - apex
    bone = np.full(len(idx), -1, np.int32)
    for b, sign in enumerate((-1.0, 1.0)):
        down = np.array([sign * s, 0.0, -c])  # along the leg, from the apex to the foot
        across = np.array([c, 0.0, sign * s])
        along = centre @ down
        inside = (along >= 0.0) & (along < leg_length) & (np.abs(centre @ across) <= leg_width / 2)
        inside &= np.abs(centre[:, 1]) <= leg_width / 2
        bone[inside & (bone < 0)] = b
    occupied = bone >= 0
    if soft_feet > 0:
        feet = np.zeros(grid, bool)
        dense = np.full(grid, -1, np.int32)
        dense[tuple(idx.T)] = bone
        z_min = idx[occupied, 2].min()
        feet[..., : z_min + soft_feet] = dense[..., : z_min + soft_feet] >= 0
        shell = ndimage.binary_dilation(feet, structure=np.ones((3, 3, 3), bool)) & (dense < 0)
        occupied = occupied | shell.reshape(-1)
    return _one_hinge_robot(idx[occupied].astype(np.int32), bone[occupied], apex * a, leg_width * leg_width, voxel_size)


def column_robot(height: int = 20, width: int = 4, voxel_size: float = 0.01) -> RobotSpec:
    """A soft column of ``width`` x ``width`` x ``height`` voxels standing on a bone base.

    The base is a 2 x width-wide slab, two voxels thick, of two bones joined by a hinge about y
    (``eco.sim`` needs one), so that the column is held at its foot as a cantilever: released
    unstrained under gravity it sags and rings in its slow axial mode (period 4 L / sqrt(E / rho)
    for a bar with one free end).
    """
    bone = np.full((2 * width, 2 * width, height + 2), -1, np.int32)
    bone[:width, :, :2] = 0
    bone[width:, :, :2] = 1
    soft = np.zeros(bone.shape, bool)
    lo = width // 2
    soft[lo : lo + width, lo : lo + width, 2:] = True
    coords = np.argwhere((bone >= 0) | soft).astype(np.int32)
    anchor = np.array([width, width, 1.0]) * voxel_size
    return _one_hinge_robot(coords, bone[tuple(coords.T)], anchor, 2 * width, voxel_size)


def soft_column_robot(width: int = 6, height: int = 10, voxel_size: float = 0.02) -> RobotSpec:
    """A free-standing soft column of ``width`` x ``width`` x ``height`` voxels whose only bones
    are two of two voxels each, side by side in the middle of its top layer, joined by a hinge
    about y: a small skeleton under a large soft mass. Standing on the ground it sags
    under its own weight by the elastic closed form rho g a^2 n (n - 1) / (2 E) (n = height).
    """
    coords = np.argwhere(np.ones((width, width, height), bool)).astype(np.int32)
    bone = np.full(len(coords), -1, np.int32)
    lo, top = width // 2 - 1, height - 1
    at = lambda i, j: np.flatnonzero((coords[:, 0] == i) & (coords[:, 1] == j) & (coords[:, 2] == top))[0]  # noqa: E731
    for b in (0, 1):
        bone[[at(lo + b, lo), at(lo + b, lo + 1)]] = b
    anchor = np.array([lo + 1.0, lo + 1.0, top + 0.5]) * voxel_size
    return _one_hinge_robot(coords, bone, anchor, 2, voxel_size)


def _one_hinge_robot(coords: np.ndarray, voxel_bone: np.ndarray, anchor: np.ndarray, contact: int,
                     voxel_size: float) -> RobotSpec:
    """Two bones (0 the root, 1) joined by one hinge about y at ``anchor`` [m]; ``coords`` (N, 3)
    grid indices, ``voxel_bone`` (N,) 0, 1 or -1 (soft)."""
    labels = np.where(voxel_bone >= 0, voxel_bone + FIRST_BONE, SOFT).astype(np.uint8)
    mass, com, inertia = compute_bone_inertials(coords, voxel_bone, 2, voxel_size, BONE_DENSITY)
    return RobotSpec(
        grid_size=int(coords.max() + 1),
        voxel_size=voxel_size,
        voxel_coords=coords,
        voxel_labels=labels,
        voxel_bone=voxel_bone.astype(np.int32),
        bone_mass=mass,
        bone_com=com,
        bone_inertia=inertia,
        joint_parent=np.array([0], np.int32),
        joint_child=np.array([1], np.int32),
        joint_anchor=np.asarray(anchor, np.float64).reshape(1, 3),
        joint_axis=np.array([[0.0, 1.0, 0.0]]),
        joint_lower=np.full(1, -JOINT_LIMIT),
        joint_upper=np.full(1, JOINT_LIMIT),
        joint_contact=np.full(1, contact, np.int32),
        root_bone=0,
    )
