"""Pretraining an expert on a demo body for evo by demo (the paper's Appx. B): ``python -m eco.run.pretrain``.

``config`` holds the ``PretrainConfig`` tree (reward weights and thresholds, PPO, validation; the
shaped reward of Eq. 10 and the uprightness test are the demo task's, ``eco.tasks.demo``),
``gait`` the open-loop warm start, ``trainer`` the run directory and the loop (``Pretraining``),
``walk`` the walking test of a pretrained expert. The saved
``expert.pt`` plugs into an evolution run as ``demo.pretrained_expert`` (frozen expert 0).
"""

from eco.run.pretrain.config import PretrainConfig, ValidationConfig, load_pretrain_config, validation_seeds

__all__ = ["PretrainConfig", "ValidationConfig", "load_pretrain_config", "validation_seeds"]
