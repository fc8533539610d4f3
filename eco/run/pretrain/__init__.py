"""Pretraining an expert on a demo body for evo by demo (the paper's Appx. B): ``python -m eco.run.pretrain``.

``config`` holds the ``PretrainConfig`` tree (reward weights and thresholds, PPO, validation),
``reward`` the shaped reward of Eq. 10 and the uprightness test, ``trainer`` the run directory and
the loop (``Pretraining``), ``walk`` the walking test of a pretrained expert. The saved
``expert.pt`` plugs into an evolution run as ``demo.pretrained_expert`` (frozen expert 0).
"""

from eco.run.pretrain.config import DemoReward, PretrainConfig, ValidationConfig, load_pretrain_config, validation_seeds
from eco.run.pretrain.reward import TERMS, demo_rewards, reward_components, rotate_up, upright, weighted_terms

__all__ = [
    "TERMS", "DemoReward", "PretrainConfig", "ValidationConfig", "demo_rewards", "load_pretrain_config",
    "reward_components", "rotate_up", "upright", "validation_seeds", "weighted_terms",
]
