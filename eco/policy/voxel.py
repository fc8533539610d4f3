"""Voxel branch: per-voxel features pooled onto bones, densely (3D U-Net) or sparsely (segments).

Both variants turn the voxel samples of a ``GraphBatch`` into one feature vector per bone, shape
(B, feature_width), which the graph trunk concatenates with the 14 bone features.
"""

from __future__ import annotations

import dataclasses

import torch
from torch import nn

from eco.policy.batch import BONE_COM, GraphBatch
from eco.policy.config import GraphEncoderConfig
from eco.policy.pooling import linear_relu_segment_max
from eco.policy.segment import broadcast, is_deterministic, segment_max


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

    def forward_patches(self, patches: torch.Tensor, origin: torch.Tensor, grid_cells: int) -> torch.Tensor:
        """``forward`` of a (G, G, G) grid evaluated only on ``PATCH_CELLS``-wide cubes of it.

        ``patches`` (P, in_channels, 10, 10, 10): the input grid's cells ``origin + 0..9`` per
        axis (zeros where that lies outside the grid); ``origin`` (P, 3) int64, odd, so that
        the pooling windows of the patch are those of the grid. Returns (P, channels[0], 2, 2, 2):
        ``forward(grid)`` at the cells ``origin + 4`` and ``origin + 5`` per axis, the same function
        up to float rounding.

        Why 10 cells: the output at a cell reads skip and up at +-1 (decode), up reads the coarse
        cell above it, which reads pooled cells +-1 (encode_coarse), i.e. fine cells of a 4-block
        span, which read the input at +-1 (encode_fine). Each stage is a "valid" convolution here
        (no padding); the grid's zero padding is restored by zeroing every intermediate at cells
        outside the grid (``_inside``), which is what ``padding=1`` feeds the next layer there.
        """
        return self.forward_masked(patches, *patch_masks(origin, grid_cells))

    def forward_masked(self, patches: torch.Tensor, skip_inside: torch.Tensor, up_inside: torch.Tensor) -> torch.Tensor:
        """``forward_patches`` with its two masks given (``patch_masks``: the same for every
        U-Net that reads these cubes)."""
        skip = torch.relu(nn.functional.conv3d(patches, self.encode_fine.weight, self.encode_fine.bias))  # cells origin+1..8
        skip = skip * skip_inside
        coarse = torch.relu(nn.functional.conv3d(nn.functional.max_pool3d(skip, 2), self.encode_coarse.weight,
                                                 self.encode_coarse.bias))  # coarse cells (origin+1)/2 + 1..2
        up = torch.relu(self.up(coarse)) * up_inside  # cells origin+3..6
        joined = torch.cat([skip[:, :, 2:6, 2:6, 2:6], up], dim=1)
        return torch.relu(nn.functional.conv3d(joined, self.decode.weight, self.decode.bias))  # cells origin+4..5


#: Cells per axis of the input cube ``UNet3d.forward_patches`` needs for a 2-cell output cube.
PATCH_CELLS = 10


def _inside(start: torch.Tensor, size: int, grid_cells: int) -> torch.Tensor:
    """(P, 1, size, size, size) bool: whether the cell ``start + (i, j, k)`` lies in the grid;
    ``start`` (P, 3) int64."""
    cells = start[:, :, None] + torch.arange(size, device=start.device)  # (P, 3, size)
    axis = (cells >= 0) & (cells < grid_cells)
    return (axis[:, 0, :, None, None] & axis[:, 1, None, :, None] & axis[:, 2, None, None, :]).unsqueeze(1)


def patch_masks(origin: torch.Tensor, grid_cells: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The masks of ``UNet3d.forward_patches`` for cubes at ``origin`` (P, 3): the skip features'
    cells (origin + 1..8) and the upsampled features' (origin + 3..6) inside the grid, bool."""
    return _inside(origin + 1, 8, grid_cells), _inside(origin + 3, 4, grid_cells)


class VoxelBranch(nn.Module):
    """Per-voxel MLP on (velocity, strain), pooled onto bones; ``output_width`` features per bone.

    The "unet" pooling's output is read at one cell per bone, so by default
    (``unet_evaluation = "receptive"``) the U-Net runs only on the 10^3 cells that cell depends
    on (``UNet3d.forward_patches``): the same function as the dense grid, for about
    bones x 512 / G^3 of its work (1/50 at 64^3 with ten bones). ``unet_evaluation = "dense"``
    builds the whole (R, C, G, G, G) grid: the reference the tests compare against.
    """

    unet_evaluation: str = "receptive"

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
        features = self.voxel_mlp(batch.voxel_inputs(position=False))
        if self.unet_evaluation == "dense":
            return self._dense(batch, features)
        return self._at_bones(batch, features)

    def _unet_precision(self, inputs: torch.Tensor):
        """Autocast to bfloat16 around the U-Net when ``unet_dtype`` asks for it (else a no-op)."""
        return torch.autocast(inputs.device.type, dtype=torch.bfloat16, enabled=self.config.unet_dtype == "bfloat16")

    def _cell(self, position: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Integer cell (N, 3) of positions [m] relative to the robot COM, and whether it is inside."""
        return grid_cells_of(position, self.config.grid_cells, self.config.grid_half_width)

    def _dense(self, batch: GraphBatch, features: torch.Tensor) -> torch.Tensor:
        cells = self.config.grid_cells
        robots, width = batch.robot_count, features.shape[1]
        ijk, inside = self._cell(batch.voxel_position)
        # Flat cell id: robot-major, then x, y, z. Voxels outside the grid are dropped.
        flat = flat_cell(batch.voxel_robot, ijk, cells)
        grid = segment_max(features[inside], flat[inside], robots * cells**3)  # empty cells stay 0
        grid = grid.view(robots, cells, cells, cells, width).permute(0, 4, 1, 2, 3)
        with self._unet_precision(grid):
            out = self.unet(grid).to(grid.dtype)
        out = out.permute(0, 2, 3, 4, 1).reshape(robots * cells**3, -1)
        # Each bone reads the cell containing its COM (clamped into the grid).
        bone_ijk, _ = self._cell(batch.bone_features[:, BONE_COM])
        bone_ijk = bone_ijk.clamp(0, cells - 1)
        bone_flat = flat_cell(batch.bone_robot, bone_ijk, cells)
        return out[bone_flat]

    def _at_bones(self, batch: GraphBatch, features: torch.Tensor) -> torch.Tensor:
        """``_dense`` evaluated only where it is read: per bone, the U-Net on the ``PATCH_CELLS``^3
        cube of cells its COM cell depends on (``BoneCubes``); (B, output_width)."""
        bones, width = batch.total_bone_count, features.shape[1]
        if bones == 0:
            return features.new_zeros((0, self.output_width))
        cubes = bone_cubes(batch, self.config.grid_cells, self.config.grid_half_width)
        if features.shape[0] == 0:
            features = features.new_zeros((1, width))  # an empty grid: zero cubes (the U-Net's biases still act)
        cell_features = segment_max(features[cubes.order], cubes.run, features.shape[0])  # (V, C): rows past the last run stay 0
        patches = broadcast(cell_features, cubes.cube_run) * cubes.found.to(features.dtype)  # (B * 1000, C)
        patches = patches.view(bones, PATCH_CELLS, PATCH_CELLS, PATCH_CELLS, width).permute(0, 4, 1, 2, 3)
        with self._unet_precision(patches):
            out = self.unet.forward_masked(patches, cubes.skip_inside, cubes.up_inside).to(patches.dtype)  # (B, F, 2, 2, 2)
        return out.flatten(2).gather(2, cubes.corner.view(-1, 1, 1).expand(-1, out.shape[1], 1)).squeeze(2)


@dataclasses.dataclass(frozen=True)
class BoneCubes:
    """Where each bone's cube of U-Net input cells (``PATCH_CELLS``^3 around its COM cell) finds
    its voxels: index tensors only, the same for every encoder of a controller with this grid, so
    built once per batch (``bone_cubes``). No grid and no host synchronisation (fixed shapes): the
    voxels are sorted by cell, each run of one cell is that grid cell (its value the run's max),
    and every cube cell finds its run by binary search (empty cells stay 0).

    ``order`` (V,) the voxels sorted by cell; ``run`` (V,) the cell run of each sorted voxel;
    ``cube_run`` (B * 1000,) the run each cube cell reads and ``found`` (B * 1000, 1) bool whether
    it holds any voxel; ``origin`` (B, 3) int64 the cube's first cell (odd: the cube's pooling
    windows are the grid's); ``corner`` (B,) which of the 2^3 output cells (origin + 4 or 5 per
    axis) is the bone's; ``skip_inside``, ``up_inside`` the U-Net's masks (``patch_masks``).
    """

    order: torch.Tensor
    run: torch.Tensor
    cube_run: torch.Tensor
    found: torch.Tensor
    origin: torch.Tensor
    corner: torch.Tensor
    skip_inside: torch.Tensor
    up_inside: torch.Tensor


def grid_cells_of(position: torch.Tensor, grid_cells: int, half_width: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Integer cell (N, 3) of positions (N, 3) [m] relative to the robot COM in the dense grid of
    ``grid_cells`` per side and half-side ``half_width`` [m], and whether it lies inside (N,)."""
    cell_size = 2.0 * half_width / grid_cells
    ijk = torch.floor((position + half_width) / cell_size).long()
    return ijk, ((ijk >= 0) & (ijk < grid_cells)).all(dim=1)


def flat_cell(robot: torch.Tensor, ijk: torch.Tensor, grid_cells: int) -> torch.Tensor:
    """Flat index of cell ``ijk`` (..., 3) of robot ``robot`` (...) in the robots' stacked grids:
    robot-major, then x, y, z (the row of ``(R * G^3, C)``)."""
    return ((robot * grid_cells + ijk[..., 0]) * grid_cells + ijk[..., 1]) * grid_cells + ijk[..., 2]


def bone_cubes(batch: GraphBatch, grid_cells: int, half_width: float) -> BoneCubes:
    """The ``BoneCubes`` of ``batch`` for this grid (kept for the batch's lifetime)."""
    return batch._derived(f"bone_cubes_{grid_cells}_{half_width!r}", lambda: _build_bone_cubes(batch, grid_cells, half_width))


def _build_bone_cubes(batch: GraphBatch, cells: int, half_width: float) -> BoneCubes:
    position, robot = batch.voxel_position, batch.voxel_robot
    if position.shape[0] == 0:  # one voxel far outside the grid stands in for none
        position, robot = position.new_full((1, 3), 1e6), batch.bone_robot[:1]
    voxel_count = position.shape[0]
    ijk, inside = grid_cells_of(position, cells, half_width)
    flat = flat_cell(robot, ijk, cells)
    outside = batch.robot_count * cells**3  # sorts after every cell and matches no query
    key, order = torch.sort(torch.where(inside, flat, torch.full_like(flat, outside)))
    starts = torch.ones_like(key, dtype=torch.bool)
    starts[1:] = key[1:] != key[:-1]
    run = torch.cumsum(starts, 0) - 1
    bone_ijk, _ = grid_cells_of(batch.bone_features[:, BONE_COM], cells, half_width)
    bone_ijk = bone_ijk.clamp(0, cells - 1)  # a bone outside the grid reads its border cell
    origin = 2 * torch.div(bone_ijk - 1, 2, rounding_mode="floor") - 3  # the bone's cell is origin + 4 or 5
    offsets = torch.arange(PATCH_CELLS, device=origin.device)
    cube = torch.stack(torch.meshgrid(offsets, offsets, offsets, indexing="ij"), dim=-1).view(1, -1, 3)
    cube_ijk = origin[:, None, :] + cube  # (B, 1000, 3)
    in_grid = ((cube_ijk >= 0) & (cube_ijk < cells)).all(dim=2)
    query = flat_cell(batch.bone_robot[:, None], cube_ijk, cells)
    query = torch.where(in_grid, query, torch.full_like(query, -1)).view(-1)
    at = torch.searchsorted(key, query).clamp(max=voxel_count - 1)
    found = ((key[at] == query) & (query >= 0)).unsqueeze(1)
    pick = bone_ijk - origin - 4  # (B, 3) in {0, 1}
    skip_inside, up_inside = patch_masks(origin, cells)
    return BoneCubes(order=order, run=run, cube_run=run[at], found=found, origin=origin,
                     corner=(pick[:, 0] * 2 + pick[:, 1]) * 2 + pick[:, 2], skip_inside=skip_inside, up_inside=up_inside)
