"""Discounted returns, GAE and the rollout storage against hand-computed values."""

from __future__ import annotations

import pytest
import torch

from eco.policy.synthetic import random_batch
from eco.rl import RolloutStorage, advantages_and_returns, discounted_returns, generalized_advantages

REWARDS = torch.tensor([[1.0], [2.0], [3.0]])
VALUES = torch.tensor([[0.5], [1.0], [2.0]])
LAST = torch.tensor([10.0])


def _column(x):
    return x[:, 0].tolist()


def test_discounted_returns_by_hand():
    done_at_end = torch.tensor([[0.0], [0.0], [1.0]])
    # G2 = 3, G1 = 2 + 0.9 * 3, G0 = 1 + 0.9 * 4.7; the last value is not used after a done.
    assert _column(discounted_returns(REWARDS, done_at_end, LAST, 0.9)) == pytest.approx([5.23, 4.7, 3.0])
    # Not done: bootstrap from V(s_T) = 10.
    assert _column(discounted_returns(REWARDS, torch.zeros(3, 1), LAST, 0.9)) == pytest.approx([12.52, 12.8, 12.0])
    # An episode boundary after step 1 cuts the credit: G1 = 2, G0 = 1 + 0.9 * 2, G2 = 3 + 0.9 * 10.
    boundary = torch.tensor([[0.0], [1.0], [0.0]])
    assert _column(discounted_returns(REWARDS, boundary, LAST, 0.9)) == pytest.approx([2.8, 2.0, 12.0])


def test_gae_by_hand():
    dones = torch.tensor([[0.0], [0.0], [1.0]])
    # delta2 = 3 - 2 = 1; delta1 = 2 + 0.9 * 2 - 1 = 2.8; delta0 = 1 + 0.9 * 1 - 0.5 = 1.4
    # A2 = 1; A1 = 2.8 + 0.9 * 0.8 * 1 = 3.52; A0 = 1.4 + 0.72 * 3.52 = 3.9344
    advantages = generalized_advantages(REWARDS, VALUES, dones, LAST, 0.9, 0.8)
    assert _column(advantages) == pytest.approx([3.9344, 3.52, 1.0])
    adv, target = advantages_and_returns(REWARDS, VALUES, dones, LAST, 0.9, 0.8)
    assert torch.allclose(target, adv + VALUES)


def test_lambda_one_is_return_minus_value_and_lambda_zero_is_td():
    torch.manual_seed(0)
    rewards, values = torch.randn(6, 4), torch.randn(6, 4)
    dones = (torch.rand(6, 4) < 0.3).float()
    last = torch.randn(4)
    returns = discounted_returns(rewards, dones, last, 0.95)
    assert torch.allclose(generalized_advantages(rewards, values, dones, last, 0.95, 1.0), returns - values, atol=1e-5)
    next_values = torch.cat([values[1:], last[None]])
    td = rewards + 0.95 * (1 - dones) * next_values - values
    assert torch.allclose(generalized_advantages(rewards, values, dones, last, 0.95, 0.0), td, atol=1e-6)


def test_no_gae_means_discounted_return_minus_the_critic():
    """Not the raw reward (the reference's bug): the critic's value is the baseline."""
    dones = torch.tensor([[0.0], [0.0], [1.0]])
    advantages, target = advantages_and_returns(REWARDS, VALUES, dones, LAST, 0.9, None)
    assert _column(target) == pytest.approx([5.23, 4.7, 3.0])
    assert _column(advantages) == pytest.approx([5.23 - 0.5, 4.7 - 1.0, 3.0 - 2.0])


def test_storage_flattens_step_major_and_slices_per_joint_actions():
    g = torch.Generator().manual_seed(0)
    storage = RolloutStorage()
    batches = [random_batch(g, 3, 4) for _ in range(2)]
    for t, batch in enumerate(batches):
        actions = torch.arange(batch.total_joint_count) + 100 * t
        storage.add(batch, actions, torch.zeros(3), torch.tensor([0.0, 1.0, 2.0]), torch.tensor([1.0, 2.0, 3.0]) * 10**t,
                    torch.full((3,), float(t == 1)))
    samples = storage.finish(None, 0.5, None)
    assert samples.sample_count == 6
    # Sample n = t * R + r: robot 1 at step 0 has return 2 + 0.5 * 20 = 12 and advantage 12 - 1 = 11.
    assert samples.returns.tolist() == pytest.approx([6.0, 12.0, 18.0, 10.0, 20.0, 30.0])
    assert samples.advantages[1] == pytest.approx(11.0)
    picked = samples.select(torch.tensor([4, 1]))
    assert torch.equal(picked.actions[: batches[1].joint_count[1]], batches[1].joint_rows(torch.tensor([1])) + 100)
    assert torch.equal(picked.observations.robot(1).bone_features, batches[0].robot(1).bone_features)
    assert torch.equal(samples.latent, batches[0].latent)
    with pytest.raises(ValueError, match="actions must be"):
        storage.add(batches[0], torch.zeros(1, dtype=torch.long), torch.zeros(3), torch.zeros(3), torch.zeros(3), torch.zeros(3))
