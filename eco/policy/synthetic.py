"""Random but well-formed robot observations, for tests, benchmarks and smoke runs (no physics)."""

from __future__ import annotations

import torch

from eco.policy.batch import BONE_FEATURE_DIM, GraphBatch, RobotObservation, joint_edge_features


def random_robot(
    generator: torch.Generator,
    bone_count: int,
    voxel_count: int,
    latent_dim: int,
    latent: torch.Tensor | None = None,
    extent: float = 0.15,
) -> RobotObservation:
    """A robot with a random bone tree (``bone_count - 1`` hinges) and ``voxel_count`` voxel samples.

    Positions are uniform in a cube of half-side ``extent`` [m] around the COM; ``latent`` (d,)
    defaults to a standard normal draw.
    """
    if bone_count < 2:
        raise ValueError("a robot needs at least 2 bones (one joint)")
    g = generator
    bone_features = torch.randn(bone_count, BONE_FEATURE_DIM, generator=g) * 0.1
    bone_com = (torch.rand(bone_count, 3, generator=g) * 2 - 1) * extent
    bone_features[:, 0:3] = bone_com
    quaternion = torch.randn(bone_count, 4, generator=g)
    bone_features[:, 3:7] = quaternion / quaternion.norm(dim=1, keepdim=True)
    bone_features[:, 13] = torch.rand(bone_count, generator=g) * 0.5 + 0.05  # mass [kg]
    # A random tree: bone i > 0 hangs off an earlier bone.
    child = torch.arange(1, bone_count)
    parent = torch.tensor([int(torch.randint(0, i, (1,), generator=g)) for i in range(1, bone_count)], dtype=torch.int64)
    anchor = 0.5 * (bone_com[parent] + bone_com[child])
    axis = torch.randn(bone_count - 1, 3, generator=g)
    axis = axis / axis.norm(dim=1, keepdim=True)
    joint_count = bone_count - 1
    lower = torch.full((joint_count,), -1.5)
    upper = torch.full((joint_count,), 1.5)
    angle = (torch.rand(joint_count, generator=g) * 2 - 1) * 1.5
    edges = joint_edge_features(anchor, axis, lower, upper, angle, bone_com, parent, child)
    voxel_position = (torch.rand(voxel_count, 3, generator=g) * 2 - 1) * extent
    voxel_bone = torch.cdist(voxel_position, bone_com).argmin(dim=1)  # nearest bone
    return RobotObservation(
        bone_features=bone_features,
        joint_parent=parent,
        joint_child=child,
        edge_features=edges,
        voxel_bone=voxel_bone,
        voxel_position=voxel_position,
        voxel_velocity=torch.randn(voxel_count, 3, generator=g) * 0.1,
        voxel_strain=torch.randn(voxel_count, generator=g) * 0.01,
        latent=torch.randn(latent_dim, generator=g) if latent is None else latent,
    )


def random_batch(
    generator: torch.Generator,
    robot_count: int,
    latent_dim: int,
    bone_range: tuple[int, int] = (3, 8),
    voxel_range: tuple[int, int] = (20, 60),
) -> GraphBatch:
    """``robot_count`` random robots of random sizes (bones and voxels uniform in the inclusive ranges)."""
    robots = []
    for _ in range(robot_count):
        bones = int(torch.randint(bone_range[0], bone_range[1] + 1, (1,), generator=generator))
        voxels = int(torch.randint(voxel_range[0], voxel_range[1] + 1, (1,), generator=generator))
        robots.append(random_robot(generator, bones, voxels, latent_dim))
    return GraphBatch.from_robots(robots)
