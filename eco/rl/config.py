"""PPO config (frozen dataclass; defaults are the ECo-MoE paper's appendix Table 4 where it gives one)."""

from __future__ import annotations

import dataclasses

from eco.config import AT_LEAST_1, FRACTION, NON_NEGATIVE, POSITIVE, between, check_fields, checked, invariant


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """Hyperparameters of the PPO learner of the universal controller."""

    clip_ratio: float = invariant(0.2, between(0, 1, open_low=True, open_high=True))
    """epsilon of the clipped surrogate: the ratio pi/pi_old is clipped to [1 - eps, 1 + eps]."""
    actor_lr: float = checked(6e-5, POSITIVE)
    """AdamW learning rate of the mixture (gate + trainable experts)."""
    critic_lr: float = checked(6e-5, POSITIVE)
    """AdamW learning rate of the critic."""
    weight_decay: float = checked(0.01, NON_NEGATIVE)
    """AdamW decoupled weight decay of both optimisers (torch's default; the paper does not say)."""
    gamma: float = invariant(0.9, FRACTION)
    """Discount factor per control step."""
    gae_lambda: float | None = invariant(None, FRACTION)
    """GAE lambda; None (the paper: "GAE: not used") = discounted return minus the value baseline."""
    entropy_weight: float = 0.01
    """Weight of the entropy bonus: the actor loss subtracts weight * entropy, so entropy is raised."""
    value_weight: float = checked(1.0, NON_NEGATIVE)
    """Weight of the squared-error value loss (the critic has its own optimiser, so it only scales it)."""
    diversity_weight: float = checked(0.01, NON_NEGATIVE)
    """Weight of the routing diversity loss (Eq. 5) in the actor loss; 0 = the ablation. The paper
    gives no value."""
    normalize_advantages: bool = True
    """Standardise advantages over the rollout (zero mean, unit std) before the updates."""
    max_grad_norm: float = checked(4.0, POSITIVE)
    """Clip each network's gradient to this global L2 norm (actor and critic separately)."""
    learning_epochs: int = invariant(5, AT_LEAST_1)
    """Rollout-and-update rounds per generation (the loop's n policy updates per latent update)."""
    batch_size: int = invariant(128, AT_LEAST_1)
    """Robot-steps (one robot at one control step, all its joints) per PPO minibatch."""
    steps_per_epoch: int = invariant(40, AT_LEAST_1)
    """Gradient steps per update (minibatches drawn without replacement, reshuffled when used up)."""
    micro_batch_size: int | None = invariant(None, AT_LEAST_1)
    """Robot-steps per forward/backward pass; gradients are accumulated over the minibatch (the
    same update up to rounding, with less memory: the dense 64^3 U-Net needs it). None = whole
    minibatch at once."""
    seed: int = 0
    """Seed of the learner's generator (action sampling and minibatch order)."""

    def __post_init__(self) -> None:
        check_fields(self, construction=True)
