"""Invalid (diverged) samples take no part in PPO: an update on a rollout holding them is the update
on the rollout without them, bit for bit; the advantage standardisation and every logged statistic
ignore them; the loop stores a frozen robot's whole episode as invalid."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from eco.policy import Critic, MixturePolicy, PolicyConfig
from eco.policy.synthetic import random_batch
from eco.rl import PPO, PPOConfig, RolloutStorage, learning_advantages

torch.set_num_threads(1)

ROBOTS, STEPS = 6, 3
INVALID_ROBOTS = (1, 4)


def _learner(seed=0, **ppo):
    torch.manual_seed(seed)
    config = PolicyConfig.tiny(expert_count=2, latent_dim=4, width=8)
    settings = {"batch_size": 5, "steps_per_epoch": 6, "actor_lr": 1e-2, "critic_lr": 1e-2, **ppo}
    return PPO(MixturePolicy(config), Critic(config.critic), PPOConfig(**settings))


def _rollout(poison=True):
    """A rollout of ROBOTS x STEPS whose robots INVALID_ROBOTS are invalid at every step; with
    ``poison`` their rewards are NaN (a diverged simulation), so any leak makes the update NaN."""
    learner = _learner(seed=1)  # acting advances a learner's generator: keep the learners under test fresh
    g = torch.Generator().manual_seed(0)
    storage = RolloutStorage()
    valid = torch.ones(ROBOTS, dtype=torch.bool)
    valid[list(INVALID_ROBOTS)] = False
    for t in range(STEPS):
        batch = random_batch(g, ROBOTS, 4)
        step = learner.act(batch)
        rewards = torch.rand(ROBOTS, generator=g)
        if poison:
            rewards[~valid] = float("nan")
        storage.add(batch, step.actions, step.log_probs, step.values, rewards, torch.full((ROBOTS,), float(t == STEPS - 1)), valid)
    return storage.finish(None, 0.9, None)


def _parameters(learner):
    return [p.detach().clone() for p in list(learner.policy.parameters()) + list(learner.critic.parameters())]


def _per_sample_logs(logs):
    return {k: v for k, v in logs.items() if k != "valid_fraction"}


def test_storage_flattens_the_valid_flags_step_major():
    samples = _rollout()
    assert samples.sample_count == ROBOTS * STEPS
    expected = [r not in INVALID_ROBOTS for _ in range(STEPS) for r in range(ROBOTS)]  # n = t * R + r
    assert samples.valid.tolist() == expected
    assert samples.valid_index.tolist() == [n for n, ok in enumerate(expected) if ok]
    assert samples.select(torch.tensor([1, 0])).valid.tolist() == [False, True]
    # the poisoned returns are where the flags say, and only there
    assert torch.isnan(samples.returns[~samples.valid]).all() and torch.isfinite(samples.returns[samples.valid]).all()


@pytest.mark.parametrize("ppo", [{}, {"micro_batch_size": 2}, {"normalize_advantages": False}, {"batch_size": 64, "gae_lambda": 0.9}])
def test_update_with_invalid_samples_equals_the_update_without_them(ppo):
    samples = _rollout()
    removed = samples.select(samples.valid_index)  # the same rollout without the invalid samples
    assert removed.valid.all() and removed.sample_count == (ROBOTS - len(INVALID_ROBOTS)) * STEPS
    masked_learner, removed_learner = _learner(**ppo), _learner(**ppo)
    before = _parameters(masked_learner)
    masked_logs = masked_learner.update(samples)
    removed_logs = removed_learner.update(removed)
    after = _parameters(masked_learner)
    assert all(torch.isfinite(p).all() for p in after)
    assert not all(torch.equal(a, b) for a, b in zip(before, after))  # it did learn
    assert all(torch.equal(a, b) for a, b in zip(after, _parameters(removed_learner)))
    assert torch.equal(masked_learner.generator.get_state(), removed_learner.generator.get_state())
    assert _per_sample_logs(masked_logs) == _per_sample_logs(removed_logs)
    assert masked_logs["valid_fraction"] == pytest.approx(4 / 6) and removed_logs["valid_fraction"] == 1.0


def test_advantage_standardisation_uses_the_valid_samples_only():
    samples = _rollout(poison=False)
    advantages = torch.tensor([1.0, 2.0, 3.0, 100.0, 5.0, -7.0])
    valid = torch.tensor([True, True, True, False, True, False])
    part = dataclasses.replace(samples.select(torch.arange(6)), advantages=advantages, valid=valid)
    # by hand over (1, 2, 3, 5): mean 2.75, population variance (1.75^2 + 0.75^2 + 0.25^2 + 2.25^2) / 4
    mean, std = 2.75, math.sqrt((1.75**2 + 0.75**2 + 0.25**2 + 2.25**2) / 4)
    expected = [(a - mean) / (std + 1e-8) if ok else 0.0 for a, ok in zip(advantages.tolist(), valid.tolist())]
    assert learning_advantages(part, standardize=True).tolist() == pytest.approx(expected, abs=1e-6)
    assert learning_advantages(part, standardize=False).tolist() == [1.0, 2.0, 3.0, 0.0, 5.0, 0.0]
    logs = _learner(steps_per_epoch=1).update(part)
    assert logs["advantage_mean"] == pytest.approx(mean) and logs["advantage_std"] == pytest.approx(std)


def test_logged_diagnostics_ignore_invalid_samples():
    """Valid samples: stored values equal to the returns (explained variance 1) and stored
    log-probs those of the unchanged policy (KL 0, nothing clipped); invalid samples: garbage."""
    samples = _rollout(poison=False)
    learner = _learner(actor_lr=0.0, critic_lr=0.0, weight_decay=0.0, steps_per_epoch=3)
    with torch.no_grad():
        log_probs = learner.policy(samples.observations).log_prob(samples.actions)
    invalid = ~samples.valid
    samples = dataclasses.replace(
        samples,
        values=torch.where(invalid, torch.tensor(1e3), samples.returns),
        log_probs=torch.where(invalid, torch.tensor(-50.0), log_probs),
    )
    logs = learner.update(samples)
    assert logs["explained_variance"] == pytest.approx(1.0)
    assert abs(logs["approx_kl"]) < 1e-6
    assert logs["clip_fraction"] == 0.0


def test_an_update_with_no_valid_sample_changes_nothing():
    samples = _rollout()
    samples = dataclasses.replace(samples, valid=torch.zeros_like(samples.valid))
    learner = _learner()
    before, state = _parameters(learner), learner.generator.get_state()
    logs = learner.update(samples)
    assert all(torch.equal(a, b) for a, b in zip(before, _parameters(learner)))
    assert torch.equal(state, learner.generator.get_state())
    assert logs["valid_fraction"] == 0.0 and math.isnan(logs["policy_loss"]) and math.isnan(logs["explained_variance"])


def test_the_loop_stores_a_frozen_robots_whole_episode_as_invalid():
    from eco.run.generation import store_rollout

    learner = _learner(seed=1)
    g = torch.Generator().manual_seed(3)
    steps_data = []
    for _ in range(STEPS):
        batch = random_batch(g, 3, 4)
        steps_data.append((batch, learner.act(batch)))
    rewards = np.array([[1.0, 2.0, 3.0], [np.nan, np.inf, 4.0], [0.5, 0.5, 0.5]])  # robot 1 diverged mid-episode
    frozen = np.array([False, True, False])
    storage = RolloutStorage()
    store_rollout(storage, steps_data, rewards, frozen)
    assert np.isnan(rewards[1, 0])  # the caller's array is not modified in place
    samples = storage.finish(None, 0.5, None)
    assert samples.valid.tolist() == [True, False, True] * STEPS
    # robot 0's returns by hand (gamma 0.5): 1 + 0.5 (2 + 0.5 * 3) = 2.75, 2 + 1.5 = 3.5, 3
    assert samples.returns[0::3].tolist() == pytest.approx([2.75, 3.5, 3.0])
    assert samples.returns[1::3].tolist() == [0.0, 0.0, 0.0]  # zeroed, finite
