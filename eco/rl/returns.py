"""Returns and advantages over a rollout of a population, shape (steps, robots).

``dones[t, r] = 1`` when robot r's episode ended at step t: nothing after t is credited to t (no
bootstrap across the boundary). ``last_values`` (R,) is V(s_T) for the state after the last stored
step, used only where the episode did not end there.
"""

from __future__ import annotations

import torch


def discounted_returns(rewards: torch.Tensor, dones: torch.Tensor, last_values: torch.Tensor, gamma: float) -> torch.Tensor:
    """G_t = r_t + gamma (1 - done_t) G_{t+1}, with G_T = last_values; (T, R) -> (T, R)."""
    returns = torch.empty_like(rewards)
    running = last_values.to(rewards.dtype)
    for t in range(rewards.shape[0] - 1, -1, -1):
        running = rewards[t] + gamma * (1.0 - dones[t].to(rewards.dtype)) * running
        returns[t] = running
    return returns


def generalized_advantages(
    rewards: torch.Tensor, values: torch.Tensor, dones: torch.Tensor, last_values: torch.Tensor, gamma: float, lam: float
) -> torch.Tensor:
    """GAE(lambda): delta_t = r_t + gamma (1 - d_t) V_{t+1} - V_t, A_t = delta_t + gamma lambda (1 - d_t) A_{t+1}."""
    advantages = torch.empty_like(rewards)
    next_value = last_values.to(rewards.dtype)
    running = torch.zeros_like(last_values, dtype=rewards.dtype)
    for t in range(rewards.shape[0] - 1, -1, -1):
        live = 1.0 - dones[t].to(rewards.dtype)
        delta = rewards[t] + gamma * live * next_value - values[t]
        running = delta + gamma * lam * live * running
        advantages[t] = running
        next_value = values[t]
    return advantages


def advantages_and_returns(
    rewards: torch.Tensor,
    values: torch.Tensor,
    dones: torch.Tensor,
    last_values: torch.Tensor,
    gamma: float,
    gae_lambda: float | None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(advantages, value targets), both (T, R).

    ``gae_lambda`` None: A = G - V with G the discounted return (the critic is the baseline), target
    G. Otherwise A = GAE(lambda) and target A + V (the lambda-return).
    """
    if gae_lambda is None:
        returns = discounted_returns(rewards, dones, last_values, gamma)
        return returns - values, returns
    advantages = generalized_advantages(rewards, values, dones, last_values, gamma, gae_lambda)
    return advantages, advantages + values
