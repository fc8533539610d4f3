"""The ECo-MoE mixture: gate, Eq. 4 by hand, the diversity loss of Eq. 5, frozen experts and loading."""

from __future__ import annotations

import math

import pytest
import torch

from eco.config import replace
from eco.policy import GraphTransformerExpert, MixturePolicy, PolicyConfig, action_angles, routing_diversity_loss
from eco.policy.config import ExpertConfig
from eco.policy.synthetic import random_batch

torch.set_num_threads(1)


def _policy(expert_count=2, latent_dim=4, seed=0):
    torch.manual_seed(seed)
    return MixturePolicy(PolicyConfig.tiny(expert_count=expert_count, latent_dim=latent_dim))


def _batch(robot_count=3, latent_dim=4, seed=0):
    return random_batch(torch.Generator().manual_seed(seed), robot_count, latent_dim)


@pytest.mark.parametrize("expert_count", [1, 2, 4])
def test_gate_weights_are_a_softmax_that_sums_to_one(expert_count):
    policy = _policy(expert_count)
    z = torch.randn(16, 4) * 3
    w = policy.gate_weights(z)
    assert w.shape == (16, expert_count)
    assert torch.allclose(w.sum(dim=1), torch.ones(16), atol=1e-6)
    assert (w >= 0).all()
    expected = torch.softmax(z @ policy.gate.weight.t() + policy.gate.bias, dim=1)
    assert torch.allclose(w, expected, atol=1e-6)


def test_mixture_equals_hand_computation_for_two_experts():
    policy = _policy(2)
    batch = _batch()
    logits = [[0.0, 1.0, 2.0, 0.0, -1.0], [3.0, 0.0, 0.0, 0.0, 0.0]]
    with torch.no_grad():
        # Gate: w = (0.25, 0.75) for every z; expert k: constant logits (zero last-layer weights).
        policy.gate.weight.zero_()
        policy.gate.bias.copy_(torch.tensor([math.log(0.25), math.log(0.75)]))
        for expert, row in zip(policy.experts, logits):
            expert.head[-1].weight.zero_()
            expert.head[-1].bias.copy_(torch.tensor(row))
        dist = policy(batch)
    p0 = [math.exp(v) / sum(math.exp(u) for u in logits[0]) for v in logits[0]]
    p1 = [math.exp(v) / sum(math.exp(u) for u in logits[1]) for v in logits[1]]
    mixture = [0.25 * a + 0.75 * b for a, b in zip(p0, p1)]
    for row in dist.joint_probs:
        assert row.tolist() == pytest.approx(mixture, abs=1e-6)
    # Log-probability and entropy are summed over each robot's joints.
    actions = torch.arange(batch.total_joint_count) % 5
    joints = batch.joint_count.tolist()
    expected_log_prob, start = [], 0
    for count in joints:
        expected_log_prob.append(sum(math.log(mixture[int(a)]) for a in actions[start : start + count]))
        start += count
    assert dist.log_prob(actions).tolist() == pytest.approx(expected_log_prob, abs=1e-5)
    joint_entropy = -sum(p * math.log(p) for p in mixture)
    assert dist.entropy().tolist() == pytest.approx([c * joint_entropy for c in joints], abs=1e-5)


def test_action_angles_are_the_five_targets():
    assert action_angles(torch.arange(5)).tolist() == pytest.approx([-1.4, -0.7, 0.0, 0.7, 1.4])


def test_diversity_loss_equals_hand_computation_on_three_latents():
    z = torch.tensor([[0.0, 0.0], [3.0, 4.0], [0.0, 1.0]])
    w = torch.tensor([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]])
    # Pairs (0,1): 5 * sqrt(2); (0,2): 1 * sqrt(0.5); (1,2): sqrt(18) * sqrt(0.5) = 3.
    expected = -(5 * math.sqrt(2) + math.sqrt(0.5) + 3.0) / 3
    assert float(routing_diversity_loss(z, w)) == pytest.approx(expected, rel=1e-6)
    assert float(routing_diversity_loss(z[:1], w[:1])) == 0.0


def test_diversity_gradient_pushes_far_apart_latents_apart():
    policy = _policy(4, latent_dim=2)
    z = torch.tensor([[0.0, 0.0], [0.1, 0.0], [4.0, 4.0]])  # two near, one far
    @torch.no_grad()
    def distance(i, j):
        w = policy.gate_weights(z)
        return float(torch.linalg.vector_norm(w[i] - w[j]))
    before_far, before_near = distance(0, 2), distance(0, 1)
    optimizer = torch.optim.SGD(policy.gate.parameters(), lr=0.05)
    for _ in range(20):
        optimizer.zero_grad()
        policy.diversity_loss(z).backward()
        optimizer.step()
    assert distance(0, 2) > before_far + 0.05
    # The far pair's routing moves apart much more than the near pair's (weighted by ||z_i - z_j||).
    assert distance(0, 2) - before_far > 5 * (distance(0, 1) - before_near)


def test_loaded_expert_is_frozen_and_exposes_compatibility(tmp_path):
    policy = _policy(3)
    torch.manual_seed(7)
    pretrained = GraphTransformerExpert(policy.config.expert)
    path = tmp_path / "expert.pt"
    pretrained.save(path)
    policy.load_expert(0, path)
    reloaded = GraphTransformerExpert.load(path)  # the checkpoint rebuilds its own architecture
    assert reloaded.config == pretrained.config
    assert all(torch.equal(a, b) for a, b in zip(reloaded.parameters(), pretrained.parameters()))
    for (name, mine), theirs in zip(policy.experts[0].named_parameters(), pretrained.parameters()):
        assert torch.equal(mine, theirs), name
        assert not mine.requires_grad
    assert policy.frozen.tolist() == [True, False, False]
    trainable = {id(p) for p in policy.trainable_parameters()}
    assert not any(id(p) in trainable for p in policy.experts[0].parameters())
    assert all(id(p) in trainable for p in policy.gate.parameters())
    z = torch.randn(5, 4)
    assert torch.allclose(policy.compatibility(z), policy.gate_weights(z)[:, 0])
    # The frozen flag survives a state-dict round trip into a fresh mixture.
    fresh = _policy(3, seed=1)
    fresh.load_state_dict(policy.state_dict())
    assert fresh.frozen.tolist() == [True, False, False]
    assert not any(p.requires_grad for p in fresh.experts[0].parameters())
    assert torch.equal(fresh(_batch()).joint_log_probs, policy(_batch()).joint_log_probs)
    with pytest.raises(ValueError, match="no expert is frozen"):
        _policy(2).compatibility(z)


def test_loading_a_mismatched_expert_names_the_parameter():
    policy = _policy(2)
    config = policy.config.expert
    wider = ExpertConfig(encoder=replace(config.encoder, graph_widths=(16, 40)), head_widths=config.head_widths)
    with pytest.raises(ValueError, match=r"expert 1: parameter 'encoder\.layers\.1\.query\.weight' has shape \(40, 16\)"):
        policy.load_expert(1, GraphTransformerExpert(wider))
    deeper = ExpertConfig(encoder=replace(config.encoder, graph_widths=(16, 32, 32)), head_widths=config.head_widths)
    with pytest.raises(ValueError, match=r"encoder\.layers\.2\.\w+\.weight"):
        policy.load_expert(0, GraphTransformerExpert(deeper).state_dict())
    # Same parameters, different non-parameter setting: the setting is named.
    other_grid = ExpertConfig(encoder=replace(config.encoder, grid_half_width=0.5), head_widths=config.head_widths)
    with pytest.raises(ValueError, match=r"setting 'encoder\.grid_half_width'"):
        policy.load_expert(0, GraphTransformerExpert(other_grid))
    assert not policy.frozen.any()  # a failed load leaves the mixture untouched


def test_policy_configs_round_trip_strictly():
    from eco.config import ConfigError, from_dict, to_dict
    from eco.policy import PolicyConfig

    for expert_count in (1, 2, 4, 8):
        config = PolicyConfig.paper(expert_count)
        assert from_dict(PolicyConfig, to_dict(config)) == config
    with pytest.raises(ConfigError, match="unknown config key expert.encoder.graph_width;"):
        from_dict(PolicyConfig, {"expert": {"encoder": {"graph_width": [8]}}})
    with pytest.raises(ValueError, match="unet_channels"):
        from_dict(PolicyConfig, {"expert": {"encoder": {"unet_channels": [8, 16, 32]}}})
