"""The flat graph batch, segment ops, transformer convolution, and no padding leakage between robots."""

from __future__ import annotations

import math

import pytest
import torch

from eco.policy import Critic, GraphBatch, GraphTransformerExpert, MixturePolicy, PolicyConfig, joint_edge_features
from eco.policy.graph import TransformerConv
from eco.policy.segment import gather_segments, segment_max, segment_mean, segment_softmax, segment_sum
from eco.policy.synthetic import random_batch, random_robot

torch.set_num_threads(1)


def test_segment_ops_match_hand_values():
    values = torch.tensor([1.0, 2.0, 3.0, -4.0])
    index = torch.tensor([0, 0, 2, 2])
    assert segment_sum(values, index, 3).tolist() == [3.0, 0.0, -1.0]
    assert segment_max(values, index, 3).tolist() == [2.0, 0.0, 3.0]
    assert segment_mean(values, index, 3).tolist() == [1.5, 0.0, -0.5]
    soft = segment_softmax(values, index, 3)
    e1, e2 = math.exp(1.0), math.exp(2.0)
    assert soft[:2].tolist() == pytest.approx([e1 / (e1 + e2), e2 / (e1 + e2)])
    assert soft[2:].tolist() == pytest.approx([1 / (1 + math.exp(-7.0)), math.exp(-7.0) / (1 + math.exp(-7.0))])
    assert gather_segments(torch.tensor([2, 0, 3]), torch.tensor([2, 0])).tolist() == [2, 3, 4, 0, 1]


def test_edge_features_flip_axis_and_use_source_com():
    bone_com = torch.tensor([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    anchor = torch.tensor([[0.4, 0.1, 0.0]])
    axis = torch.tensor([[0.0, 0.0, 1.0]])
    edges = joint_edge_features(anchor, axis, torch.tensor([-1.5]), torch.tensor([1.5]), torch.tensor([0.3]),
                                bone_com, torch.tensor([0]), torch.tensor([1]))
    assert edges.shape == (2, 9)
    assert edges[0].tolist() == pytest.approx([0.4, 0.1, 0.0, 0.0, 0.0, 1.0, -1.5, 1.5, 0.3])
    assert edges[1].tolist() == pytest.approx([-0.6, 0.1, 0.0, 0.0, 0.0, -1.0, -1.5, 1.5, 0.3])


def test_from_robots_builds_global_indices_and_select_inverts_concat():
    g = torch.Generator().manual_seed(1)
    robots = [random_robot(g, bones, voxels, 4) for bones, voxels in ((3, 10), (5, 7), (2, 12))]
    batch = GraphBatch.from_robots(robots)
    batch.validate()
    assert batch.robot_count == 3 and batch.total_bone_count == 10 and batch.total_joint_count == 7
    assert batch.bone_count.tolist() == [3, 5, 2] and batch.voxel_count.tolist() == [10, 7, 12]
    # Robot 1's joints point at bones 3..7.
    rows = batch.joint_rows(torch.tensor([1]))
    assert set(batch.joint_parent[rows].tolist()) | set(batch.joint_child[rows].tolist()) <= set(range(3, 8))
    # Reverse edges sit J rows after the forward ones.
    assert torch.equal(batch.edge_features[batch.total_joint_count + rows, 3:6], -batch.edge_features[rows, 3:6])
    pieces = [batch.robot(r) for r in range(3)]
    rebuilt = GraphBatch.concat(pieces)
    for name in batch.__dataclass_fields__:
        assert torch.equal(getattr(rebuilt, name), getattr(batch, name)), name
    repeated = batch.select([2, 0, 2])
    repeated.validate()
    assert torch.equal(repeated.robot(0).bone_features, batch.robot(2).bone_features)
    assert torch.equal(repeated.robot(2).joint_parent, batch.robot(2).joint_parent)


def test_from_robots_accepts_numpy_arrays():
    g = torch.Generator().manual_seed(5)
    robot = random_robot(g, 4, 9, 3)
    as_numpy = type(robot)(**{k: v.numpy() for k, v in robot.__dict__.items()})
    a, b = GraphBatch.from_robots([robot]), GraphBatch.from_robots([as_numpy])
    for name in a.__dataclass_fields__:
        assert torch.equal(getattr(a, name), getattr(b, name)), name
        assert getattr(b, name).dtype in (torch.float32, torch.int64)
    with pytest.raises(ValueError, match="edge_features must be"):
        GraphBatch.from_robots([type(robot)(**{**robot.__dict__, "edge_features": robot.edge_features[:3]})])


def test_validate_catches_a_joint_into_another_robot():
    g = torch.Generator().manual_seed(2)
    batch = random_batch(g, 2, 4)
    bad = GraphBatch(**{**batch.__dict__, "joint_child": batch.joint_child.clone().fill_(batch.total_bone_count - 1)})
    with pytest.raises(ValueError, match="another robot"):
        bad.validate()


def test_transformer_conv_matches_hand_computation():
    torch.manual_seed(0)
    conv = TransformerConv(3, 2, edge_width=9)
    x = torch.randn(3, 3)
    source = torch.tensor([0, 1, 1, 2])  # 0->1, 1->0, 1->2, 2->1; node 1 has two incoming edges
    target = torch.tensor([1, 0, 2, 1])
    edge = torch.randn(4, 9)
    out = conv(x, source, target, edge)
    expected = torch.zeros(3, 2)
    with torch.no_grad():
        for i in range(3):
            incoming = [e for e in range(4) if target[e] == i]
            q = conv.query(x[i])
            keys = [conv.key(x[source[e]]) + conv.edge(edge[e]) for e in incoming]
            vals = [conv.value(x[source[e]]) + conv.edge(edge[e]) for e in incoming]
            scores = torch.tensor([float(q @ k) / math.sqrt(2) for k in keys])
            alpha = torch.softmax(scores, 0)
            expected[i] = sum(a * v for a, v in zip(alpha, vals)) + conv.skip(x[i])
    assert torch.allclose(out, expected, atol=1e-6)
    # A node without incoming edges keeps only its skip term.
    lonely = conv(x, source[:2], target[:2], edge[:2])
    assert torch.allclose(lonely[2], conv.skip(x[2]), atol=1e-6)


@pytest.mark.parametrize("pooling", ["sparse", "unet"])
def test_batched_outputs_equal_each_robot_alone(pooling):
    """No padding leakage: robots of different sizes give the same outputs batched or alone."""
    g = torch.Generator().manual_seed(3)
    batch = random_batch(g, 4, 6, bone_range=(2, 7), voxel_range=(5, 40))
    assert len(set(batch.bone_count.tolist())) > 1
    config = PolicyConfig.tiny(expert_count=3, latent_dim=6, voxel_pooling=pooling)
    torch.manual_seed(0)
    policy, critic = MixturePolicy(config), Critic(config.critic)
    with torch.no_grad():
        together = policy(batch)
        values = critic(batch)
        for r in range(batch.robot_count):
            alone = policy(batch.robot(r))
            rows = batch.joint_rows(torch.tensor([r]))
            assert torch.allclose(alone.joint_log_probs, together.joint_log_probs[rows], atol=1e-5)
            assert torch.allclose(alone.gate_weights, together.gate_weights[r : r + 1], atol=1e-6)
            assert torch.allclose(critic(batch.robot(r)), values[r : r + 1], atol=1e-5)
        # ...and a robot's output does change when its own voxels change (the branch is live).
        moved = GraphBatch(**{**batch.__dict__, "voxel_velocity": batch.voxel_velocity + 1.0})
        assert not torch.allclose(policy(moved).joint_log_probs, together.joint_log_probs, atol=1e-4)


def test_dense_grid_ignores_voxels_outside_the_grid():
    """Voxels beyond the grid's half-width are dropped: the robot reads the same as with no voxels."""
    config = PolicyConfig.tiny(expert_count=1, latent_dim=2, voxel_pooling="unet")
    torch.manual_seed(0)
    expert = GraphTransformerExpert(config.expert)
    g = torch.Generator().manual_seed(4)
    robot = random_robot(g, 3, 10, 2, extent=0.1)
    outside = dict(robot.__dict__, voxel_position=torch.as_tensor(robot.voxel_position) + 5.0)
    empty = dict(robot.__dict__, voxel_bone=torch.zeros(0, dtype=torch.int64), voxel_position=torch.zeros(0, 3),
                 voxel_velocity=torch.zeros(0, 3), voxel_strain=torch.zeros(0))
    with torch.no_grad():
        inside_features = expert.encoder.voxel(GraphBatch.from_robots([robot]))
        outside_features = expert.encoder.voxel(GraphBatch.from_robots([type(robot)(**outside)]))
        empty_features = expert.encoder.voxel(GraphBatch.from_robots([type(robot)(**empty)]))
    assert inside_features.shape == (3, config.expert.encoder.unet_channels[0])
    assert torch.equal(outside_features, empty_features)
    assert not torch.allclose(inside_features, empty_features)
