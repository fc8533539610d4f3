"""``ObservationBuilder`` (graph structure once, features per step) against
``graph_batch_from_population`` (everything per step): the same ``GraphBatch``, field by field,
bit for bit, as the robots move."""

import dataclasses

import numpy as np
import torch

from eco.env.observe import ObservationBuilder, fixed_voxel_sample
from eco.policy.observe import graph_batch_from_population
from eco.sim import SimConfig, build_simulation
from eco.sim.examples import synthetic_robots


def _per_step_batch(sim, sample, latent):
    """The batch as the loop built it before the builder: everything from the simulator's views."""
    obs, lay = sim.obs, sim.layout
    q = obs.bone_orientation
    return graph_batch_from_population(
        latent=latent, robot_com=obs.robot_com, bone_robot=lay.bone_robot, bone_com=obs.bone_com,
        bone_orientation=torch.cat([q[:, 3:4], q[:, 0:3]], dim=1), bone_linear_velocity=obs.bone_linear_velocity,
        bone_angular_velocity=obs.bone_angular_velocity, bone_mass=obs.bone_mass, joint_robot=lay.joint_robot,
        joint_parent=lay.joint_parent, joint_child=lay.joint_child, joint_anchor=obs.joint_anchor,
        joint_axis=obs.joint_axis, joint_lower=obs.joint_lower, joint_upper=obs.joint_upper,
        joint_angle=obs.joint_angle, voxel_robot=lay.voxel_robot, voxel_bone=sample.bone,
        voxel_position=obs.voxel_position, voxel_velocity=obs.voxel_velocity, voxel_strain=obs.voxel_strain,
        voxel_sample=sample.index,
    )


def test_builder_batches_equal_observation_batch_at_every_step():
    specs = synthetic_robots(3, 16, seed=1, voxel_size=0.04)
    sim = build_simulation(specs, SimConfig(voxel_size=0.04), device="cpu")
    sim.reset()
    sample = fixed_voxel_sample(sim, 40, torch.Generator().manual_seed(0))
    latent = torch.randn(3, 5, generator=torch.Generator().manual_seed(1))
    builder = ObservationBuilder(sim, sample, latent)
    rng = np.random.default_rng(2)
    moved, first = False, None
    for step in range(3):
        built, reference = builder(), _per_step_batch(sim, sample, latent)
        for field in dataclasses.fields(reference):
            a, b = getattr(built, field.name), getattr(reference, field.name)
            assert a.dtype == b.dtype and torch.equal(a, b), (step, field.name)
        if first is not None:
            moved = moved or not torch.equal(built.voxel_velocity, first.voxel_velocity)
        else:
            first = built
        sim.step(torch.as_tensor(rng.uniform(-1, 1, sim.model.joint_count), dtype=torch.float32))
    assert moved, "the features did not change: the test would not see stale ones"
    assert built.voxel_count.tolist() == [min(40, int(n)) for n in (sim.layout.voxel_offset[1:] - sim.layout.voxel_offset[:-1])]
