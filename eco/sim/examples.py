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
    occupied = ndimage.binary_dilation(bone >= 0, structure=np.ones((3, 3, 3), bool), iterations=s)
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
