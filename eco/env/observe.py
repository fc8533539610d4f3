"""Glue between the physics and the controller: simulator views -> a flat ``GraphBatch``.

The simulator (``eco.sim``) and the controller (``eco.policy``) do not know each other; the
environment (``PopulationEnv``) owns the translation, built on ``eco.policy.observe``. The voxel sample and the bone each soft
voxel pools onto (the nearest bone at the start pose) are fixed once per generation.
"""

from __future__ import annotations

import dataclasses

import torch

from eco.policy.batch import GraphBatch
from eco.policy.observe import PopulationGraph, nearest_bones, population_features, sample_voxels


@dataclasses.dataclass(frozen=True)
class VoxelSample:
    """``index`` (V_s,) sampled voxel rows of the simulation; ``bone`` (V,) the global bone every
    voxel pools onto (its own, or the nearest at the start pose for soft tissue)."""

    index: torch.Tensor
    bone: torch.Tensor


def fixed_voxel_sample(sim, max_per_robot: int, generator: torch.Generator) -> VoxelSample:
    """Draw the generation's voxel sample (call right after ``sim.reset()``)."""
    obs, lay = sim.obs, sim.layout
    counts = (lay.voxel_offset[1:] - lay.voxel_offset[:-1]).cpu()
    index = sample_voxels(counts, max_per_robot, generator).to(lay.voxel_robot.device)
    bone = nearest_bones(lay.voxel_robot, obs.voxel_position, lay.voxel_bone, lay.bone_robot, obs.bone_com)
    return VoxelSample(index=index, bone=bone)


def observation_batch(sim, sample: VoxelSample, latent: torch.Tensor) -> GraphBatch:
    """The controller's view of the population now (a copy: the simulator's views change in place).

    Quaternions go from Newton's xyzw to the batch's wxyz. A rollout builds the structure once
    instead (``ObservationBuilder``); this builds it for one call.
    """
    return ObservationBuilder(sim, sample, latent)()


class ObservationBuilder:
    """The controller's view of a population with the graph structure built once: ``builder()``
    is the batch of the population now, bit for bit what ``eco.policy.observe.
    graph_batch_from_population`` builds from the same views (``tests/test_run_observe.py``).

    The index vectors (sampled voxels' robots and bones, bones' and joints' robots) and the rows
    per robot do not change during a generation; building them once leaves gathers and
    arithmetic per step, with no host synchronisation on CUDA (``graph_batch_from_population``
    checks for unassigned voxels and counts rows with ``bincount``, each a device-to-host wait).
    """

    def __init__(self, sim, sample: VoxelSample, latent: torch.Tensor):
        lay, i64 = sim.layout, torch.int64
        self.sim, self.sample, self.latent = sim, sample, latent
        robot_count = latent.shape[0]
        voxel_robot = lay.voxel_robot[sample.index].to(i64)
        voxel_bone = sample.bone[sample.index].to(i64)
        if (voxel_bone < 0).any():
            raise ValueError("the voxel sample assigns no bone to some voxels; build it with fixed_voxel_sample")
        bone_robot, joint_robot = lay.bone_robot.to(i64), lay.joint_robot.to(i64)
        self.structure = PopulationGraph(
            robot_count=robot_count, bone_robot=bone_robot, joint_robot=joint_robot,
            joint_parent=lay.joint_parent.to(i64), joint_child=lay.joint_child.to(i64),
            voxel_robot=voxel_robot, voxel_bone=voxel_bone,
            bone_count=torch.bincount(bone_robot, minlength=robot_count),
            joint_count=torch.bincount(joint_robot, minlength=robot_count),
            voxel_count=torch.bincount(voxel_robot, minlength=robot_count),
        )

    def __call__(self) -> GraphBatch:
        obs, index = self.sim.obs, self.sample.index
        q = obs.bone_orientation
        return population_features(
            self.structure,
            latent=self.latent,
            robot_com=obs.robot_com,
            bone_com=obs.bone_com,
            bone_orientation=torch.cat([q[:, 3:4], q[:, 0:3]], dim=1),
            bone_linear_velocity=obs.bone_linear_velocity,
            bone_angular_velocity=obs.bone_angular_velocity,
            bone_mass=obs.bone_mass,
            joint_anchor=obs.joint_anchor,
            joint_axis=obs.joint_axis,
            joint_lower=obs.joint_lower,
            joint_upper=obs.joint_upper,
            joint_angle=obs.joint_angle,
            voxel_position=obs.voxel_position[index],
            voxel_velocity=obs.voxel_velocity[index],
            voxel_strain=obs.voxel_strain[index],
        )
