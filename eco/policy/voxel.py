"""Voxel branch: per-voxel features pooled onto bones, densely (3D U-Net) or sparsely (segments).

Both variants turn the voxel samples of a ``GraphBatch`` into one feature vector per bone, shape
(B, feature_width), which the graph trunk concatenates with the 14 bone features.
"""

from __future__ import annotations

import torch
from torch import nn

from eco.policy.batch import BONE_COM, GraphBatch
from eco.policy.config import GraphEncoderConfig
from eco.policy.pooling import linear_relu_segment_max
from eco.policy.segment import is_deterministic, segment_max


def mlp(widths: list[int] | tuple[int, ...], final_activation: bool) -> nn.Sequential:
    """Linear layers ``widths[0] -> widths[1] -> ...`` with ReLU between (and after, if asked)."""
    layers: list[nn.Module] = []
    for i in range(len(widths) - 1):
        layers.append(nn.Linear(widths[i], widths[i + 1]))
        if i < len(widths) - 2 or final_activation:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class UNet3d(nn.Module):
    """Two-level 3D U-Net: conv -> (pool -> conv -> up) -> conv on [skip, up]; same resolution out.

    Input (N, in_channels, G, G, G) with G even; output (N, channels[0], G, G, G).
    """

    def __init__(self, in_channels: int, channels: tuple[int, int]):
        super().__init__()
        fine, coarse = channels
        self.encode_fine = nn.Conv3d(in_channels, fine, 3, padding=1)
        self.encode_coarse = nn.Conv3d(fine, coarse, 3, padding=1)
        self.up = nn.ConvTranspose3d(coarse, fine, 2, stride=2)
        self.decode = nn.Conv3d(2 * fine, fine, 3, padding=1)

    def forward(self, grid: torch.Tensor) -> torch.Tensor:
        skip = torch.relu(self.encode_fine(grid))
        coarse = torch.relu(self.encode_coarse(nn.functional.max_pool3d(skip, 2)))
        up = torch.relu(self.up(coarse))
        return torch.relu(self.decode(torch.cat([skip, up], dim=1)))


class VoxelBranch(nn.Module):
    """Per-voxel MLP on (velocity, strain), pooled onto bones; ``output_width`` features per bone."""

    def __init__(self, config: GraphEncoderConfig):
        super().__init__()
        self.config = config
        self.pooling = config.voxel_pooling
        sparse_position = self.pooling == "sparse" and config.sparse_position_input
        in_width = 4 + (3 if sparse_position else 0)
        self.voxel_mlp = mlp([in_width, *config.voxel_mlp_widths], final_activation=True)
        voxel_width = config.voxel_mlp_widths[-1]
        if self.pooling == "unet":
            if config.grid_cells % 2:
                raise ValueError(f"grid_cells must be even for the 2-level U-Net, got {config.grid_cells}")
            self.unet = UNet3d(voxel_width, config.unet_channels)
            self.output_width = config.unet_channels[0]
        elif self.pooling == "sparse":
            self.output_width = voxel_width
        else:
            raise ValueError(f"voxel_pooling must be 'unet' or 'sparse', not {self.pooling!r}")

    def forward(self, batch: GraphBatch) -> torch.Tensor:
        """Bone features from voxels, (B, output_width)."""
        if self.pooling == "sparse":
            inputs = batch.voxel_inputs(position=self.config.sparse_position_input)
            if len(self.voxel_mlp) == 2 and not is_deterministic():
                # one Linear + ReLU (every preset): fused with the pooling, the same values and
                # gradients for less work (eco.policy.pooling)
                linear = self.voxel_mlp[0]
                return linear_relu_segment_max(inputs, linear.weight, linear.bias, batch.voxel_bone, batch.total_bone_count)
            return segment_max(self.voxel_mlp(inputs), batch.voxel_bone, batch.total_bone_count)
        return self._dense(batch, self.voxel_mlp(batch.voxel_inputs(position=False)))

    def _cell(self, position: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Integer cell (N, 3) of positions [m] relative to the robot COM, and whether it is inside."""
        cells = self.config.grid_cells
        cell_size = 2.0 * self.config.grid_half_width / cells
        ijk = torch.floor((position + self.config.grid_half_width) / cell_size).long()
        inside = ((ijk >= 0) & (ijk < cells)).all(dim=1)
        return ijk, inside

    def _dense(self, batch: GraphBatch, features: torch.Tensor) -> torch.Tensor:
        cells = self.config.grid_cells
        robots, width = batch.robot_count, features.shape[1]
        ijk, inside = self._cell(batch.voxel_position)
        # Flat cell id: robot-major, then x, y, z. Voxels outside the grid are dropped.
        flat = ((batch.voxel_robot * cells + ijk[:, 0]) * cells + ijk[:, 1]) * cells + ijk[:, 2]
        grid = segment_max(features[inside], flat[inside], robots * cells**3)  # empty cells stay 0
        grid = grid.view(robots, cells, cells, cells, width).permute(0, 4, 1, 2, 3)
        out = self.unet(grid).permute(0, 2, 3, 4, 1).reshape(robots * cells**3, -1)
        # Each bone reads the cell containing its COM (clamped into the grid).
        bone_ijk, _ = self._cell(batch.bone_features[:, BONE_COM])
        bone_ijk = bone_ijk.clamp(0, cells - 1)
        bone_flat = ((batch.bone_robot * cells + bone_ijk[:, 0]) * cells + bone_ijk[:, 1]) * cells + bone_ijk[:, 2]
        return out[bone_flat]
