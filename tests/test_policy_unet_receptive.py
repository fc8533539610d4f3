"""The U-Net evaluated only where the bones read it (``VoxelBranch.unet_evaluation = "receptive"``)
is the dense U-Net: same outputs and same gradients, including at the grid's borders, for voxels
outside the grid and for bones whose COM cell is clamped into it."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from eco.policy.config import PAPER_CRITIC, PAPER_EXPERTS, GraphEncoderConfig
from eco.policy.synthetic import random_batch
from eco.policy.voxel import PATCH_CELLS, UNet3d, VoxelBranch


def spread_batch(seed: int, robot_count: int, extent: float, voxel_range=(150, 600), dtype=torch.float64):
    """A random batch whose voxels and bone COMs are uniform in a cube of half-side ``extent`` [m]."""
    batch = random_batch(torch.Generator().manual_seed(seed), robot_count, 4, bone_range=(3, 9), voxel_range=voxel_range)
    scale = extent / 0.15  # random_robot's default extent
    bones = batch.bone_features.clone()
    bones[:, :3] *= scale
    return dataclasses.replace(
        batch, voxel_position=(batch.voxel_position * scale).to(dtype), bone_features=bones.to(dtype),
        voxel_velocity=batch.voxel_velocity.to(dtype), voxel_strain=batch.voxel_strain.to(dtype),
    )


def small_branch(voxel_width: int, channels: tuple[int, int], cells: int, half_width: float, seed: int) -> VoxelBranch:
    """A float64 dense-grid voxel branch of the given widths, initialised from ``seed``."""
    config = GraphEncoderConfig(voxel_mlp_widths=(voxel_width,), voxel_pooling="unet", unet_channels=channels,
                                grid_cells=cells, grid_half_width=half_width)
    torch.manual_seed(seed)
    return VoxelBranch(config).double()


def outputs_and_gradients(branch: VoxelBranch, batch, mode: str):
    branch.zero_grad(set_to_none=True)
    branch.unet_evaluation = mode
    velocity = batch.voxel_velocity.clone().requires_grad_(True)
    out = branch(dataclasses.replace(batch, voxel_velocity=velocity))
    weights = torch.randn(out.shape, generator=torch.Generator().manual_seed(7), dtype=out.dtype).to(out.device)
    (out * weights).sum().backward()
    return out.detach(), {name: p.grad.clone() for name, p in branch.named_parameters()}, velocity.grad.clone()


def assert_same_function(branch: VoxelBranch, batch, rtol: float, atol: float) -> None:
    dense = outputs_and_gradients(branch, batch, "dense")
    receptive = outputs_and_gradients(branch, batch, "receptive")
    assert dense[0].abs().max() > 0, "the reference output is all zero: the test would prove nothing"
    torch.testing.assert_close(receptive[0], dense[0], rtol=rtol, atol=atol)
    for name, grad in dense[1].items():
        assert grad.abs().max() > 0, name
        torch.testing.assert_close(receptive[1][name], grad, rtol=rtol, atol=atol, msg=f"gradient of {name}")
    torch.testing.assert_close(receptive[2], dense[2], rtol=rtol, atol=atol, msg="gradient of the voxel inputs")


@pytest.mark.parametrize("cells, half_width, extent", [(8, 0.2, 0.25), (12, 0.2, 0.3), (16, 0.2, 0.15)])
def test_receptive_unet_is_the_dense_unet_in_float64(cells, half_width, extent):
    """Small grids, voxels and bones spread past the grid (extent > half width), so that cubes
    cross every face of the grid and bone cells get clamped."""
    branch = small_branch(6, (5, 7), cells, half_width, seed=cells)
    assert_same_function(branch, spread_batch(cells, 4, extent), rtol=1e-10, atol=1e-12)


def test_a_bone_outside_the_grid_reads_the_clamped_border_cell():
    branch = small_branch(4, (4, 6), 8, 0.1, seed=3)
    batch = spread_batch(5, 2, 0.1)
    bones = batch.bone_features.clone()
    bones[0, :3] = torch.tensor([1.0, -1.0, 0.05], dtype=bones.dtype)  # far outside on two axes
    assert_same_function(branch, dataclasses.replace(batch, bone_features=bones), rtol=1e-10, atol=1e-12)


def test_forward_patches_of_every_odd_origin_match_the_dense_grid():
    """The cube evaluator on its own: for every cell of a 12^3 grid, its 2^3 output block read
    from the dense forward."""
    torch.manual_seed(0)
    unet = UNet3d(3, (4, 5)).double()
    grid = torch.rand(1, 3, 12, 12, 12, dtype=torch.float64)
    dense = unet(grid)[0]
    padded = torch.nn.functional.pad(grid, (6,) * 6)[0]
    for c in range(12):
        origin_1d = 2 * ((c - 1) // 2) - 3
        origin = torch.tensor([[origin_1d, origin_1d, origin_1d]])
        lo = origin_1d + 6
        patch = padded[:, lo:lo + PATCH_CELLS, lo:lo + PATCH_CELLS, lo:lo + PATCH_CELLS].unsqueeze(0)
        block = unet.forward_patches(patch, origin, 12)[0]
        k = c - origin_1d - 4
        assert k in (0, 1)
        torch.testing.assert_close(block[:, k, k, k], dense[:, c, c, c], rtol=1e-12, atol=1e-14)


def papers_widths_case(which: str, robot_count: int):
    encoder = {"expert-4": PAPER_EXPERTS[4].encoder, "expert-1": PAPER_EXPERTS[1].encoder, "critic": PAPER_CRITIC.encoder}[which]
    assert encoder.grid_cells == 64 and encoder.voxel_pooling == "unet"
    torch.manual_seed(11)
    return VoxelBranch(encoder), spread_batch(2, robot_count, 0.3, voxel_range=(1500, 2500), dtype=torch.float32)


@pytest.mark.slow
def test_receptive_unet_is_the_dense_unet_at_the_papers_widths():
    """The paper's 64^3 grid and the 4-expert preset's expert widths (voxel MLP 64, U-Net 32/56),
    float32 as trained: the same outputs and gradients within float32 rounding of the different
    summation orders (the critic's and the 1-expert widths: the CUDA test below)."""
    branch, batch = papers_widths_case("expert-4", 1)
    assert_same_function(branch, batch, rtol=2e-4, atol=2e-6)


@pytest.mark.cuda
@pytest.mark.parametrize("which", ["expert-4", "expert-1", "critic"])
def test_receptive_unet_is_the_dense_unet_at_the_papers_widths_on_cuda(which):
    branch, batch = papers_widths_case(which, 3)
    torch.backends.cudnn.allow_tf32 = False  # compare float32 with float32
    assert_same_function(branch.cuda(), batch.to("cuda"), rtol=2e-4, atol=2e-6)


@pytest.mark.cuda
def test_receptive_unet_on_cuda_matches_the_cpu():
    branch = small_branch(8, (6, 10), 16, 0.2, seed=4)
    batch = spread_batch(9, 5, 0.25)
    cpu = outputs_and_gradients(branch, batch, "receptive")
    branch.cuda()
    gpu = outputs_and_gradients(branch, batch.to("cuda"), "receptive")
    torch.testing.assert_close(gpu[0].cpu(), cpu[0], rtol=1e-10, atol=1e-12)
    for name, grad in cpu[1].items():
        torch.testing.assert_close(gpu[1][name].cpu(), grad, rtol=1e-9, atol=1e-12)


def test_receptive_unet_is_the_dense_unet_with_deterministic_segments():
    """The run config's ``deterministic`` (sorted segment reductions, no atomics) changes neither
    evaluation's function."""
    from eco.policy.segment import deterministic_segments

    branch = small_branch(6, (5, 7), 12, 0.2, seed=21)
    with deterministic_segments(True):
        assert_same_function(branch, spread_batch(21, 3, 0.3), rtol=1e-10, atol=1e-12)


def _bfloat16_against_float32(device: str) -> None:
    """The U-Net under ``unet_dtype="bfloat16"`` against the same weights in float32 (float32
    inputs and weights): outputs agree within 3% and every gradient within 10% of its largest
    entry (bfloat16 keeps 8 mantissa bits; a weight's gradient sums thousands of rounded
    products), yet are not bit-equal (autocast is really on), and the
    output and the gradients stay float32."""
    config = GraphEncoderConfig(voxel_mlp_widths=(8,), voxel_pooling="unet", unet_channels=(6, 10), grid_cells=16,
                                grid_half_width=0.2)
    torch.manual_seed(5)
    exact = VoxelBranch(config).to(device)
    rounded = VoxelBranch(dataclasses.replace(config, unet_dtype="bfloat16")).to(device)
    rounded.load_state_dict(exact.state_dict())
    batch = spread_batch(11, 4, 0.25, dtype=torch.float32).to(device)
    reference, reference_grads, _ = outputs_and_gradients(exact, batch, "receptive")
    out, grads, _ = outputs_and_gradients(rounded, batch, "receptive")
    assert out.dtype == torch.float32 and all(g.dtype == torch.float32 for g in grads.values())
    assert not torch.equal(out, reference)
    scale = reference.abs().max()
    assert scale > 0
    assert (out - reference).abs().max() <= 0.03 * scale
    for name, grad in reference_grads.items():
        assert (grads[name] - grad).abs().max() <= 0.1 * grad.abs().max() + 1e-8, name
    with pytest.raises(ValueError, match="unet_dtype"):
        dataclasses.replace(config, unet_dtype="float16")


def test_the_bfloat16_unet_is_the_float32_unet_to_bfloat16_rounding():
    _bfloat16_against_float32("cpu")


@pytest.mark.cuda
def test_the_bfloat16_unet_is_the_float32_unet_to_bfloat16_rounding_on_cuda():
    _bfloat16_against_float32("cuda")
