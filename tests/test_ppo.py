"""PPO: the clipped loss by hand, the entropy bonus's sign, frozen experts, determinism, save/load,
and learning a toy task whose right action depends on z only."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from eco.config import ConfigError, from_dict
from eco.policy import Critic, GraphTransformerExpert, MixturePolicy, PolicyConfig
from eco.policy.synthetic import random_batch
from eco.rl import PPO, PPOConfig, RolloutStorage, approx_kl, clip_fraction, clipped_surrogate_loss, explained_variance
from eco.rl.toy import toy_configs, train_toy

torch.set_num_threads(1)


def test_clipped_surrogate_by_hand():
    ratio = torch.tensor([1.5, 0.5, 1.1, 0.7])
    advantages = torch.tensor([1.0, 1.0, -1.0, -1.0])
    old = torch.zeros(4)
    new = torch.log(ratio).requires_grad_(True)
    loss = clipped_surrogate_loss(new, old, advantages, 0.2)
    # min(1.5, 1.2) = 1.2; min(0.5, 0.8) = 0.5; min(-1.1, -1.1) = -1.1; min(-0.7, -0.8) = -0.8
    assert float(loss.detach()) == pytest.approx(-(1.2 + 0.5 - 1.1 - 0.8) / 4)
    loss.backward()
    # Clipped samples (1.5 with A > 0, 0.7 with A < 0) give no gradient; the others d(-rho A / 4)/dlog rho.
    assert new.grad.tolist() == pytest.approx([0.0, -0.5 / 4, 1.1 / 4, 0.0])
    assert float(clip_fraction(new.detach(), old, 0.2)) == pytest.approx(0.75)
    assert float(approx_kl(new.detach(), old)) == pytest.approx(sum(r - 1 - math.log(r) for r in ratio.tolist()) / 4)


def test_explained_variance_by_hand():
    target = torch.tensor([1.0, 2.0, 3.0, 4.0])
    assert explained_variance(target, target) == pytest.approx(1.0)
    assert explained_variance(torch.full((4,), 2.5), target) == pytest.approx(0.0)
    # Residual (0.5, -0.5, 0.5, -0.5): variance 0.25 over 1.25.
    assert explained_variance(target - torch.tensor([0.5, -0.5, 0.5, -0.5]), target) == pytest.approx(0.8)


def test_config_is_strict_and_checked():
    assert from_dict(PPOConfig, {"gae_lambda": 0.95, "batch_size": 64}).gae_lambda == 0.95
    with pytest.raises(ConfigError, match="unknown config key entropy_coef"):
        from_dict(PPOConfig, {"entropy_coef": 0.01})
    with pytest.raises(ValueError, match="clip_ratio"):
        PPOConfig(clip_ratio=1.5)
    paper = PPOConfig()
    assert (paper.clip_ratio, paper.actor_lr, paper.critic_lr, paper.gamma, paper.gae_lambda) == (0.2, 6e-5, 6e-5, 0.9, None)
    assert (paper.learning_epochs, paper.batch_size, paper.steps_per_epoch, paper.max_grad_norm) == (5, 128, 40, 4.0)


def _learner(expert_count=3, seed=0, **ppo):
    torch.manual_seed(seed)
    config = PolicyConfig.tiny(expert_count=expert_count, latent_dim=4, width=8)
    return PPO(MixturePolicy(config), Critic(config.critic), PPOConfig(**{"batch_size": 8, "steps_per_epoch": 4, **ppo}))


def _rollout(learner, steps=2, robots=6, seed=0, zero_advantages=False):
    g = torch.Generator().manual_seed(seed)
    storage = RolloutStorage()
    for t in range(steps):
        batch = random_batch(g, robots, 4)
        step = learner.act(batch)
        rewards = torch.rand(robots, generator=g)
        storage.add(batch, step.actions, step.log_probs, step.values, rewards, torch.full((robots,), float(t == steps - 1)))
    samples = storage.finish(None, learner.config.gamma, learner.config.gae_lambda)
    if zero_advantages:
        samples = dataclasses.replace(samples, advantages=torch.zeros_like(samples.advantages))
    return samples


def _entropy(learner, samples):
    with torch.no_grad():
        return float(learner.policy(samples.observations).entropy().mean())


def test_entropy_bonus_raises_entropy():
    """With no advantage signal, the only actor gradient is the entropy bonus: entropy must go up."""
    learner = _learner(entropy_weight=0.1, diversity_weight=0.0, normalize_advantages=False, actor_lr=1e-2)
    samples = _rollout(learner, zero_advantages=True)
    before = _entropy(learner, samples)
    learner.update(samples)
    assert _entropy(learner, samples) > before + 1e-3


def test_diversity_loss_enters_the_actor_update():
    kwargs = dict(entropy_weight=0.0, normalize_advantages=False, weight_decay=0.0, actor_lr=1e-2)
    for weight in (0.0, 1.0):
        learner = _learner(diversity_weight=weight, **kwargs)
        samples = _rollout(learner, zero_advantages=True)
        gate_before = learner.policy.gate.weight.detach().clone()
        with torch.no_grad():
            before = float(learner.policy.diversity_loss(samples.latent))
        logs = learner.update(samples)
        with torch.no_grad():
            after = float(learner.policy.diversity_loss(samples.latent))
        if weight == 0.0:
            assert torch.equal(learner.policy.gate.weight, gate_before)
        else:
            assert after < before - 1e-3
            assert logs["diversity_loss"] < 0


def test_update_logs_every_diagnostic():
    learner = _learner(gae_lambda=0.9)
    logs = learner.update(_rollout(learner))
    for key in ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction", "explained_variance",
                "gate_entropy", "diversity_loss", "actor_grad_norm", "critic_grad_norm"):
        assert math.isfinite(logs[key]), key
    assert len(logs["expert_usage"]) == 3 and sum(logs["expert_usage"]) == pytest.approx(1.0)
    assert 0.0 <= logs["gate_entropy"] <= math.log(3) + 1e-6


def test_micro_batches_give_the_same_update():
    samples = _rollout(_learner())  # (acting advances a learner's generator: keep both fresh)
    whole, split = _learner(), _learner(micro_batch_size=3)
    logs_whole, logs_split = whole.update(samples), split.update(samples)
    # float32 gradients summed in another order (per micro-batch): on an AVX-512 CPU the parameters
    # after the update differ by up to 3e-6 (of ~0.2, measured 2026-12-17): the bound is 3x that
    for a, b in zip(_parameters(whole), _parameters(split)):
        assert torch.allclose(a, b, atol=1e-5)
    for key in ("policy_loss", "value_loss", "entropy", "approx_kl"):
        assert logs_split[key] == pytest.approx(logs_whole[key], rel=1e-5, abs=1e-7), key


def test_frozen_expert_does_not_change_but_the_rest_learns():
    learner = _learner(weight_decay=0.1, actor_lr=1e-2)
    torch.manual_seed(5)
    learner.policy.load_expert(0, GraphTransformerExpert(learner.policy.config.expert))
    # Frozen after the learner (and its optimiser) was built: the optimiser still lists these
    # parameters, so this checks that no gradient and no weight decay reaches them.
    frozen = [p.detach().clone() for p in learner.policy.experts[0].parameters()]
    trainable = [p.detach().clone() for p in learner.policy.experts[1].parameters()]
    for seed in range(3):
        learner.update(_rollout(learner, seed=seed))
    assert all(torch.equal(a, b) for a, b in zip(frozen, learner.policy.experts[0].parameters()))
    assert not all(torch.equal(a, b) for a, b in zip(trainable, learner.policy.experts[1].parameters()))


def _parameters(learner):
    return [p.detach().clone() for p in list(learner.policy.parameters()) + list(learner.critic.parameters())]


def test_same_seed_gives_identical_training():
    policy_config, ppo_config = toy_configs(expert_count=2)
    ppo_config = dataclasses.replace(ppo_config, steps_per_epoch=3)
    runs = [train_toy(policy_config, ppo_config, updates=3, robot_count=8, seed=11) for _ in range(2)]
    (first, a), (second, b) = runs
    assert all(torch.equal(x, y) for x, y in zip(_parameters(a), _parameters(b)))
    assert first.logs == second.logs
    (_, other) = train_toy(policy_config, ppo_config, updates=3, robot_count=8, seed=12)
    assert not all(torch.equal(x, y) for x, y in zip(_parameters(a), _parameters(other)))


def test_state_dict_round_trip_through_a_state_file(tmp_path):
    """The learner's state as the run and pretraining checkpoints store it (an ``eco.statefile``,
    no pickle: PPO has no file format of its own)."""
    from eco import statefile

    learner = _learner()
    samples = _rollout(learner)
    learner.update(samples)
    path = tmp_path / "ppo.pt"
    statefile.write(path, learner.state_dict(), "test.ppo")
    learner.update(samples)
    expected = _parameters(learner)
    expected_actions = learner.act(samples.observations).actions

    restored = _learner(seed=99)  # different initial parameters
    restored.load_state_dict(statefile.read(path, "test.ppo"))
    restored.update(samples)
    assert restored.update_count == 2
    assert all(torch.equal(x, y) for x, y in zip(expected, _parameters(restored)))
    assert torch.equal(restored.act(samples.observations).actions, expected_actions)
    with pytest.raises(ValueError, match="PPO config"):
        _learner(batch_size=16).load_state_dict(statefile.read(path, "test.ppo"))


@pytest.mark.slow
def test_ppo_learns_a_task_that_depends_on_z_and_routes_clusters_apart():
    policy_config, ppo_config = toy_configs(expert_count=4, diversity_weight=0.05)
    result, _ = train_toy(policy_config, ppo_config, updates=40, robot_count=32, seed=0)
    assert result.initial_success < 0.35  # chance is 1 / 5
    assert result.final_success > 0.9
    weights = result.cluster_gate_weights  # (2 clusters, 4 experts)
    assert int(weights[0].argmax()) != int(weights[1].argmax())
    overlap = float(torch.minimum(weights[0], weights[1]).sum())  # 1 = same routing, 0 = disjoint
    assert overlap < 0.2, weights


def test_toy_task_cannot_be_solved_without_the_gate():
    """The premise of the toy task: the observation carries no hint of the cluster, so a single
    expert (whose gate is constant) stays near 50% (it can at best pick one cluster's action)."""
    policy_config, ppo_config = toy_configs(expert_count=1, diversity_weight=0.0)
    result, _ = train_toy(policy_config, ppo_config, updates=20, robot_count=32, seed=0)
    assert result.final_success < 0.65


@pytest.mark.parametrize("deterministic", [False, True])
def test_acting_without_the_critic_draws_the_same_actions(deterministic):
    """A rollout that stores nothing skips the critic (``values=False``): the same actions,
    log-probabilities and gate weights, and the sampling generator where it would be."""
    with_critic, without = _learner(seed=4), _learner(seed=4)
    g = torch.Generator().manual_seed(2)
    for _ in range(3):
        batch = random_batch(g, 5, 4)
        a = with_critic.act(batch, deterministic=deterministic)
        b = without.act(batch, deterministic=deterministic, values=False)
        assert b.values is None and a.values.shape == (5,)
        assert torch.equal(a.actions, b.actions) and torch.equal(a.log_probs, b.log_probs)
        assert torch.equal(a.gate_weights, b.gate_weights)
    assert torch.equal(with_critic.generator.get_state(), without.generator.get_state())

