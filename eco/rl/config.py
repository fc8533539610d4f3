"""PPO config (frozen dataclass; defaults are the ECo-MoE paper's appendix Table 4 where it gives one)."""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """Hyperparameters of the PPO learner of the universal controller."""

    clip_ratio: float = 0.2
    """epsilon of the clipped surrogate: the ratio pi/pi_old is clipped to [1 - eps, 1 + eps]."""
    actor_lr: float = 6e-5
    """AdamW learning rate of the mixture (gate + trainable experts)."""
    critic_lr: float = 6e-5
    """AdamW learning rate of the critic."""
    weight_decay: float = 0.01
    """AdamW decoupled weight decay of both optimisers (torch's default; the paper does not say)."""
    gamma: float = 0.9
    """Discount factor per control step."""
    gae_lambda: float | None = None
    """GAE lambda; None (the paper: "GAE: not used") = discounted return minus the value baseline."""
    entropy_weight: float = 0.01
    """Weight of the entropy bonus: the actor loss subtracts weight * entropy, so entropy is raised."""
    value_weight: float = 1.0
    """Weight of the squared-error value loss (the critic has its own optimiser, so it only scales it)."""
    diversity_weight: float = 0.01
    """Weight of the routing diversity loss (Eq. 5) in the actor loss; 0 = the ablation. The paper
    gives no value."""
    normalize_advantages: bool = True
    """Standardise advantages over the rollout (zero mean, unit std) before the updates."""
    max_grad_norm: float = 4.0
    """Clip each network's gradient to this global L2 norm (actor and critic separately)."""
    learning_epochs: int = 5
    """Rollout-and-update rounds per generation (the loop's n policy updates per latent update)."""
    batch_size: int = 128
    """Robot-steps (one robot at one control step, all its joints) per PPO minibatch."""
    steps_per_epoch: int = 40
    """Gradient steps per update (minibatches drawn without replacement, reshuffled when used up)."""
    micro_batch_size: int | None = None
    """Robot-steps per forward/backward pass; gradients are accumulated over the minibatch (the
    same update up to rounding, with less memory: the dense 64^3 U-Net needs it). None = whole
    minibatch at once."""
    seed: int = 0
    """Seed of the learner's generator (action sampling and minibatch order)."""

    def __post_init__(self) -> None:
        if not 0.0 < self.clip_ratio < 1.0:
            raise ValueError(f"clip_ratio must be in (0, 1), got {self.clip_ratio}")
        if not 0.0 <= self.gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {self.gamma}")
        if self.gae_lambda is not None and not 0.0 <= self.gae_lambda <= 1.0:
            raise ValueError(f"gae_lambda must be in [0, 1] or None, got {self.gae_lambda}")
        if self.micro_batch_size is not None and self.micro_batch_size < 1:
            raise ValueError(f"micro_batch_size must be >= 1 or None, got {self.micro_batch_size}")
        for name in ("learning_epochs", "batch_size", "steps_per_epoch"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
