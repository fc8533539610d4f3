"""Building the observation batch from flat, world-frame population tensors (the simulator's layout)."""

from __future__ import annotations

import torch

from eco.policy import GraphBatch, RobotObservation, joint_edge_features
from eco.policy.observe import graph_batch_from_population, nearest_bones, sample_voxels


def _population(seed=0):
    g = torch.Generator().manual_seed(seed)
    bones, joints, voxels = [3, 2], [2, 1], [7, 5]
    B, J, V = sum(bones), sum(joints), sum(voxels)
    rob = lambda counts: torch.repeat_interleave(torch.arange(2), torch.tensor(counts))
    voxel_bone = torch.tensor([0, -1, 1, -1, 2, -1, -1, 3, -1, 4, -1, -1])
    return dict(
        latent=torch.randn(2, 4, generator=g),
        robot_com=torch.randn(2, 3, generator=g),
        bone_robot=rob(bones),
        bone_com=torch.randn(B, 3, generator=g),
        bone_orientation=torch.randn(B, 4, generator=g),
        bone_linear_velocity=torch.randn(B, 3, generator=g),
        bone_angular_velocity=torch.randn(B, 3, generator=g),
        bone_mass=torch.rand(B, generator=g),
        joint_robot=rob(joints),
        joint_parent=torch.tensor([0, 0, 3]),
        joint_child=torch.tensor([1, 2, 4]),
        joint_anchor=torch.randn(J, 3, generator=g),
        joint_axis=torch.randn(J, 3, generator=g),
        joint_lower=torch.full((J,), -1.5),
        joint_upper=torch.full((J,), 1.5),
        joint_angle=torch.randn(J, generator=g),
        voxel_robot=rob(voxels),
        voxel_bone=voxel_bone,
        voxel_position=torch.randn(V, 3, generator=g),
        voxel_velocity=torch.randn(V, 3, generator=g),
        voxel_strain=torch.rand(V, generator=g),
    )


def test_nearest_bones_matches_brute_force_within_each_robot():
    p = _population()
    assigned = nearest_bones(p["voxel_robot"], p["voxel_position"], p["voxel_bone"], p["bone_robot"], p["bone_com"])
    for v in range(len(assigned)):
        if p["voxel_bone"][v] >= 0:
            assert assigned[v] == p["voxel_bone"][v]
            continue
        own = torch.nonzero(p["bone_robot"] == p["voxel_robot"][v]).flatten()
        distance = (p["bone_com"][own] - p["voxel_position"][v]).pow(2).sum(dim=1)
        assert assigned[v] == own[distance.argmin()]


def test_population_batch_equals_per_robot_construction():
    p = _population()
    batch = graph_batch_from_population(**p)
    batch.validate()
    voxel_bone = nearest_bones(p["voxel_robot"], p["voxel_position"], p["voxel_bone"], p["bone_robot"], p["bone_com"])
    robots, bone0, joint0, voxel0 = [], 0, 0, 0
    for r, (b, j, v) in enumerate(((3, 2, 7), (2, 1, 5))):
        bs, js, vs = slice(bone0, bone0 + b), slice(joint0, joint0 + j), slice(voxel0, voxel0 + v)
        com = p["bone_com"][bs] - p["robot_com"][r]
        features = torch.cat([com, p["bone_orientation"][bs], p["bone_linear_velocity"][bs],
                              p["bone_angular_velocity"][bs], p["bone_mass"][bs, None]], dim=1)
        parent, child = p["joint_parent"][js] - bone0, p["joint_child"][js] - bone0
        edges = joint_edge_features(p["joint_anchor"][js] - p["robot_com"][r], p["joint_axis"][js], p["joint_lower"][js],
                                    p["joint_upper"][js], p["joint_angle"][js], com, parent, child)
        robots.append(RobotObservation(features, parent, child, edges, voxel_bone[vs] - bone0,
                                       p["voxel_position"][vs] - p["robot_com"][r], p["voxel_velocity"][vs],
                                       p["voxel_strain"][vs], p["latent"][r]))
        bone0, joint0, voxel0 = bone0 + b, joint0 + j, voxel0 + v
    expected = GraphBatch.from_robots(robots)
    for name in expected.__dataclass_fields__:
        assert torch.allclose(getattr(batch, name).float(), getattr(expected, name).float(), atol=1e-6), name


def test_voxel_sample_is_fixed_bounded_and_per_robot():
    counts = torch.tensor([7, 3, 12])
    a = sample_voxels(counts, 5, torch.Generator().manual_seed(0))
    b = sample_voxels(counts, 5, torch.Generator().manual_seed(0))
    assert torch.equal(a, b)
    robot = torch.repeat_interleave(torch.arange(3), counts)[a]
    assert torch.bincount(robot).tolist() == [5, 3, 5]
    assert torch.equal(robot, robot.sort().values) and len(set(a.tolist())) == len(a)
    p = _population()
    keep = sample_voxels(torch.tensor([7, 5]), 4, torch.Generator().manual_seed(1))
    batch = graph_batch_from_population(**p, voxel_sample=keep)
    batch.validate()
    assert batch.voxel_count.tolist() == [4, 4]
    assert torch.allclose(batch.voxel_velocity, p["voxel_velocity"][keep])


def test_policy_and_rl_do_not_import_physics_or_the_loop():
    import json
    import subprocess
    import sys
    from pathlib import Path

    code = "import json, sys; import eco.policy, eco.rl, eco.rl.toy, eco.policy.observe; print(json.dumps(sorted(sys.modules)))"
    root = Path(__file__).resolve().parents[1]
    loaded = set(json.loads(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=root).stdout))
    for name in ("eco.sim", "eco.evo", "eco.run", "eco.morph", "eco.genome", "warp", "newton"):
        assert not any(m == name or m.startswith(name + ".") for m in loaded), name
