"""The critic: V(s) per robot from its own graph encoder (shared by no expert)."""

from __future__ import annotations

import torch
from torch import nn

from eco.policy.batch import GraphBatch
from eco.policy.config import CriticConfig
from eco.policy.graph import GraphEncoder
from eco.policy.voxel import mlp


class Critic(nn.Module):
    """``forward(batch)`` -> state value per robot, shape (R,) [reward units]."""

    def __init__(self, config: CriticConfig = CriticConfig()):
        super().__init__()
        self.config = config
        self.encoder = GraphEncoder(config.encoder)
        self.head = mlp([self.encoder.pooled_width, *config.head_widths, 1], final_activation=False)

    def forward(self, batch: GraphBatch) -> torch.Tensor:
        _, pooled = self.encoder(batch)
        return self.head(pooled).squeeze(1)
