"""Learning: rollout storage for a population and PPO for the ECo-MoE controller.

Imports torch, numpy, eco.config and eco.policy only (never the physics or the loop).
"""

from eco.rl.config import PPOConfig
from eco.rl.losses import approx_kl, clip_fraction, clipped_surrogate_loss, explained_variance, normalize
from eco.rl.ppo import PPO, ActStep, gate_statistics, learning_advantages
from eco.rl.returns import advantages_and_returns, discounted_returns, generalized_advantages
from eco.rl.storage import RolloutSamples, RolloutStorage

__all__ = [
    "PPO", "ActStep", "PPOConfig", "RolloutSamples", "RolloutStorage", "advantages_and_returns", "approx_kl",
    "clip_fraction", "clipped_surrogate_loss", "discounted_returns", "explained_variance", "gate_statistics",
    "generalized_advantages", "learning_advantages", "normalize",
]
