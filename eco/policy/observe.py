"""Build a ``GraphBatch`` straight from flat population tensors (the simulator's layout), no loops.

The simulator reports world-frame quantities for R robots stored robot by robot: per bone COM,
orientation, velocities and mass; per hinge anchor, axis, limits and angle; per voxel position,
velocity, strain and the bone it belongs to (-1 for soft tissue). This module turns them into the
policy's observation: positions relative to each robot's COM, directed edge features, soft voxels
assigned to their nearest bone, and a fixed random sample of at most ``max_per_robot`` voxels.
Only torch is used; the caller (the loop) passes the tensors, so ``eco.policy`` never imports the
physics.
"""

from __future__ import annotations

import dataclasses

import torch

from eco.policy.batch import GraphBatch, joint_edge_features
from eco.policy.segment import segment_offsets


def sample_voxels(voxel_count: torch.Tensor, max_per_robot: int, generator: torch.Generator) -> torch.Tensor:
    """Indices (V',) of a random sample of at most ``max_per_robot`` voxels per robot, robot by robot.

    ``voxel_count`` (R,) voxels per robot (stored contiguously). Within a robot the kept voxels stay
    in storage order, so the sample is a fixed subset to reuse for a whole episode.
    """
    offsets = segment_offsets(voxel_count)
    picks = []
    for robot, count in enumerate(voxel_count.tolist()):
        if count <= max_per_robot:
            picks.append(torch.arange(count) + int(offsets[robot]))
        else:
            chosen = torch.randperm(count, generator=generator)[:max_per_robot].sort().values
            picks.append(chosen + int(offsets[robot]))
    return torch.cat(picks).to(voxel_count.device) if picks else torch.zeros(0, dtype=torch.int64)


def nearest_bones(
    voxel_robot: torch.Tensor, voxel_position: torch.Tensor, voxel_bone: torch.Tensor,
    bone_robot: torch.Tensor, bone_com: torch.Tensor,
) -> torch.Tensor:
    """``voxel_bone`` (V,) with every -1 (soft voxel) replaced by the bone of the same robot whose
    COM is nearest (ties: the lower index). Bone voxels keep their bone.

    Work is one distance per (voxel, bone of its robot) pair: sum over robots of V_r * B_r.
    """
    soft = torch.nonzero(voxel_bone < 0).flatten()
    if len(soft) == 0:
        return voxel_bone.clone()
    robot_count = int(max(voxel_robot.max(), bone_robot.max())) + 1
    bone_count = torch.bincount(bone_robot, minlength=robot_count)
    bone_start = segment_offsets(bone_count)
    per_voxel = bone_count[voxel_robot[soft]]  # candidate bones of each soft voxel
    pair_voxel = torch.repeat_interleave(torch.arange(len(soft), device=soft.device), per_voxel)
    local = torch.arange(int(per_voxel.sum()), device=soft.device) - torch.repeat_interleave(segment_offsets(per_voxel), per_voxel)
    pair_bone = bone_start[voxel_robot[soft]][pair_voxel] + local
    distance = (voxel_position[soft][pair_voxel] - bone_com[pair_bone]).pow(2).sum(dim=1)
    best = torch.full((len(soft),), float("inf"), device=soft.device).scatter_reduce(0, pair_voxel, distance, "amin")
    # Among the pairs at the minimum distance, the lowest bone index wins.
    at_best = distance == best[pair_voxel]
    big = torch.iinfo(torch.int64).max
    winner = torch.full((len(soft),), big, dtype=torch.int64, device=soft.device).scatter_reduce(
        0, pair_voxel[at_best], pair_bone[at_best], "amin"
    )
    out = voxel_bone.clone()
    out[soft] = winner
    return out


def graph_batch_from_population(
    *,
    latent: torch.Tensor,
    robot_com: torch.Tensor,
    bone_robot: torch.Tensor,
    bone_com: torch.Tensor,
    bone_orientation: torch.Tensor,
    bone_linear_velocity: torch.Tensor,
    bone_angular_velocity: torch.Tensor,
    bone_mass: torch.Tensor,
    joint_robot: torch.Tensor,
    joint_parent: torch.Tensor,
    joint_child: torch.Tensor,
    joint_anchor: torch.Tensor,
    joint_axis: torch.Tensor,
    joint_lower: torch.Tensor,
    joint_upper: torch.Tensor,
    joint_angle: torch.Tensor,
    voxel_robot: torch.Tensor,
    voxel_bone: torch.Tensor,
    voxel_position: torch.Tensor,
    voxel_velocity: torch.Tensor,
    voxel_strain: torch.Tensor,
    voxel_sample: torch.Tensor | None = None,
) -> GraphBatch:
    """The policy's observation of a population from world-frame flat tensors (rows robot by robot).

    Shapes: ``latent`` (R, d); ``robot_com`` (R, 3) [m]; bones (B,) / (B, 3) / (B, 4) quaternion
    w x y z (the batch's order, scalar first: reorder Newton's x y z w before calling) /
    ``bone_mass`` (B,) [kg]; hinges (J,) with global bone indices, anchor and
    axis (J, 3), limits and angle (J,) [rad]; voxels (V,) / (V, 3), ``voxel_strain`` (V,),
    ``voxel_bone`` (V,) global bone or -1 for soft (those are assigned their nearest bone; pass
    the result of ``nearest_bones`` computed once to skip that). ``voxel_sample`` (V',) optional
    voxel rows to keep (see ``sample_voxels``).
    """
    i64 = torch.int64
    robot_count = latent.shape[0]
    if voxel_sample is not None:
        voxel_robot, voxel_bone = voxel_robot[voxel_sample], voxel_bone[voxel_sample]
        voxel_position, voxel_velocity, voxel_strain = voxel_position[voxel_sample], voxel_velocity[voxel_sample], voxel_strain[voxel_sample]
    voxel_robot, bone_robot, joint_robot = voxel_robot.to(i64), bone_robot.to(i64), joint_robot.to(i64)
    voxel_bone = voxel_bone.to(i64)
    if (voxel_bone < 0).any():
        voxel_bone = nearest_bones(voxel_robot, voxel_position, voxel_bone, bone_robot, bone_com)
    structure = PopulationGraph(
        robot_count=robot_count, bone_robot=bone_robot, joint_robot=joint_robot,
        joint_parent=joint_parent.to(i64), joint_child=joint_child.to(i64),
        voxel_robot=voxel_robot, voxel_bone=voxel_bone,
        bone_count=torch.bincount(bone_robot, minlength=robot_count),
        joint_count=torch.bincount(joint_robot, minlength=robot_count),
        voxel_count=torch.bincount(voxel_robot, minlength=robot_count),
    )
    return population_features(
        structure, latent=latent, robot_com=robot_com, bone_com=bone_com, bone_orientation=bone_orientation,
        bone_linear_velocity=bone_linear_velocity, bone_angular_velocity=bone_angular_velocity, bone_mass=bone_mass,
        joint_anchor=joint_anchor, joint_axis=joint_axis, joint_lower=joint_lower, joint_upper=joint_upper,
        joint_angle=joint_angle, voxel_position=voxel_position, voxel_velocity=voxel_velocity, voxel_strain=voxel_strain,
    )


@dataclasses.dataclass(frozen=True)
class PopulationGraph:
    """The fixed part of a population's ``GraphBatch``: index vectors (int64, global bone
    indices; voxels already sampled and every voxel assigned a bone) and rows per robot (R,).
    Built once per generation; ``population_features`` adds the per-step features."""

    robot_count: int
    bone_robot: torch.Tensor
    joint_robot: torch.Tensor
    joint_parent: torch.Tensor
    joint_child: torch.Tensor
    voxel_robot: torch.Tensor
    voxel_bone: torch.Tensor
    bone_count: torch.Tensor
    joint_count: torch.Tensor
    voxel_count: torch.Tensor


def population_features(
    structure: PopulationGraph,
    *,
    latent: torch.Tensor,
    robot_com: torch.Tensor,
    bone_com: torch.Tensor,
    bone_orientation: torch.Tensor,
    bone_linear_velocity: torch.Tensor,
    bone_angular_velocity: torch.Tensor,
    bone_mass: torch.Tensor,
    joint_anchor: torch.Tensor,
    joint_axis: torch.Tensor,
    joint_lower: torch.Tensor,
    joint_upper: torch.Tensor,
    joint_angle: torch.Tensor,
    voxel_position: torch.Tensor,
    voxel_velocity: torch.Tensor,
    voxel_strain: torch.Tensor,
) -> GraphBatch:
    """The ``GraphBatch`` of ``structure`` with the given world-frame features (shapes as in
    ``graph_batch_from_population``; voxel rows already those of the sample). Gathers and
    arithmetic only: no host synchronisation on CUDA."""
    s = structure
    relative_com = bone_com - robot_com[s.bone_robot]  # COM relative to the whole-body COM
    bone_features = torch.cat(
        [relative_com, bone_orientation, bone_linear_velocity, bone_angular_velocity, bone_mass.reshape(-1, 1)], dim=1
    ).float()
    edges = joint_edge_features(
        joint_anchor - robot_com[s.joint_robot], joint_axis, joint_lower, joint_upper, joint_angle,
        relative_com, s.joint_parent, s.joint_child,
    ).float()
    return GraphBatch(
        latent=latent.float(),
        bone_robot=s.bone_robot,
        bone_features=bone_features,
        joint_parent=s.joint_parent,
        joint_child=s.joint_child,
        joint_robot=s.joint_robot,
        edge_features=edges,
        voxel_robot=s.voxel_robot,
        voxel_bone=s.voxel_bone,
        voxel_position=(voxel_position - robot_com[s.voxel_robot]).float(),
        voxel_velocity=voxel_velocity.float(),
        voxel_strain=voxel_strain.reshape(-1, 1).float(),
        bone_count=s.bone_count,
        joint_count=s.joint_count,
        voxel_count=s.voxel_count,
    )
