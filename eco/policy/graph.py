"""Graph-transformer trunk: transformer convolution with edge features, implemented with segment ops.

``TransformerConv`` follows PyG's ``TransformerConv(in, out, heads=1, edge_dim=9)`` (Shi et al. 2021):
for an edge j -> i with features e_ji,

    q_i = W_q x_i + b_q,   k_j = W_k x_j + b_k + W_e e_ji,   v_j = W_v x_j + b_v + W_e e_ji
    alpha_ij = softmax over j in N(i) of (q_i . k_j / sqrt(d))
    x_i' = sum_j alpha_ij v_j + W_s x_i + b_s

so a node without incoming edges keeps only its skip term.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from eco.policy.batch import BONE_FEATURE_DIM, EDGE_FEATURE_DIM, GraphBatch
from eco.policy.config import GraphEncoderConfig
from eco.policy.segment import segment_max, segment_softmax, segment_sum
from eco.policy.voxel import VoxelBranch


class TransformerConv(nn.Module):
    """One single-head transformer-convolution layer with edge features (see the module docstring)."""

    def __init__(self, in_width: int, out_width: int, edge_width: int = EDGE_FEATURE_DIM):
        super().__init__()
        self.query = nn.Linear(in_width, out_width)
        self.key = nn.Linear(in_width, out_width)
        self.value = nn.Linear(in_width, out_width)
        self.edge = nn.Linear(edge_width, out_width, bias=False)
        self.skip = nn.Linear(in_width, out_width)
        self.scale = 1.0 / math.sqrt(out_width)

    def forward(self, x: torch.Tensor, source: torch.Tensor, target: torch.Tensor, edge_features: torch.Tensor) -> torch.Tensor:
        """Node features x (N, in) -> (N, out) over directed edges ``source -> target`` (E,), features (E, edge)."""
        edge = self.edge(edge_features)
        query = self.query(x)[target]
        key = self.key(x)[source] + edge
        value = self.value(x)[source] + edge
        alpha = segment_softmax((query * key).sum(dim=1) * self.scale, target, x.shape[0])
        return segment_sum(alpha.unsqueeze(1) * value, target, x.shape[0]) + self.skip(x)


class GraphEncoder(nn.Module):
    """Voxel branch + bone features -> transformer-convolution layers -> per-robot max-pool.

    ``forward`` returns the per-layer bone features (list of (B, width_l), after ReLU) and the pooled
    robot feature (R, width_last).
    """

    def __init__(self, config: GraphEncoderConfig):
        super().__init__()
        if not config.graph_widths:
            raise ValueError("graph_widths needs at least one layer")
        self.voxel = VoxelBranch(config)
        widths = [self.voxel.output_width + BONE_FEATURE_DIM, *config.graph_widths]
        self.layers = nn.ModuleList(TransformerConv(widths[i], widths[i + 1]) for i in range(len(widths) - 1))
        self.first_width = config.graph_widths[0]
        self.pooled_width = config.graph_widths[-1]

    def forward(self, batch: GraphBatch) -> tuple[list[torch.Tensor], torch.Tensor]:
        x = torch.cat([self.voxel(batch), batch.bone_features], dim=1)
        source, target = batch.edge_source, batch.edge_target
        features = []
        for layer in self.layers:
            x = torch.relu(layer(x, source, target, batch.edge_features))
            features.append(x)
        pooled = segment_max(x, batch.bone_robot, batch.robot_count)
        return features, pooled
