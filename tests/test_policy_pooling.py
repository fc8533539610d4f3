"""The fused voxel pooling (Linear -> ReLU -> segment max) and the scatter max's own backward
against torch's autograd of the unfused ops: same outputs and gradients, bit for bit."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from eco.policy import pooling
from eco.policy.config import GraphEncoderConfig
from eco.policy.pooling import linear_relu_segment_max
from eco.policy.segment import segment_max
from eco.policy.synthetic import random_batch
from eco.policy.voxel import VoxelBranch

torch.set_num_threads(1)


def torch_max(values: torch.Tensor, index: torch.Tensor, segment_count: int) -> torch.Tensor:
    """The reference: torch's scatter_reduce amax, differentiated by torch."""
    out = values.new_zeros((segment_count, values.shape[1]))
    return out.scatter_reduce(0, index.view(-1, 1).expand_as(values), values, reduce="amax", include_self=False)


def tied_rows() -> tuple[torch.Tensor, torch.Tensor, int]:
    """Pre-ReLU features (13, 2) over 7 segments (segment 3 empty) with ties at a positive maximum,
    at 0 and below 0, from integer-valued inputs (so every product and sum is exact)."""
    index = torch.tensor([0, 0, 0, 1, 1, 2, 2, 2, 4, 4, 5, 6, 6])
    pre = torch.tensor([[1.0, 0.0], [1.0, 0.0], [0.0, 0.0], [-1.0, -2.0], [-1.0, -3.0], [0.0, 2.0], [0.0, 2.0],
                        [-1.0, 2.0], [3.0, 0.0], [2.0, 0.0], [-5.0, -5.0], [0.0, 0.0], [0.0, 0.0]])
    return pre, index, 7


def test_scatter_max_gradient_is_torchs_split_among_ties():
    pre, index, segments = tied_rows()
    grad = torch.arange(1.0, 15.0).view(7, 2)
    values = pre.clone().requires_grad_()
    segment_max(values, index, segments).backward(grad)
    # hand values of torch's rule: a maximum shared by n rows gives each 1/n of the gradient, and
    # 1/(n + 1) when the maximum is 0 (torch also counts the zero it scatters into)
    assert values.grad[:3, 0].tolist() == [0.5, 0.5, 0.0]  # segment 0, channel 0: max 1 twice, grad 1
    assert values.grad[:3, 1].tolist() == [0.5, 0.5, 0.5]  # max 0 three times: 2 / 4
    assert values.grad[3:5].tolist() == [[1.5, 4.0], [1.5, 0.0]]  # segment 1: -1 twice (3 / 2), -2 once
    reference = pre.clone().requires_grad_()
    torch_max(reference, index, segments).backward(grad)
    assert torch.equal(values.grad, reference.grad)


def test_scatter_max_matches_torch_on_random_inputs_with_ties():
    g = torch.Generator().manual_seed(3)
    index = torch.randint(0, 40, (500,), generator=g)
    values = torch.relu(torch.randint(-3, 4, (500, 6), generator=g).float())  # many ties, many zeros
    grad = torch.randn(45, 6, generator=g)
    ours, theirs = values.clone().requires_grad_(), values.clone().requires_grad_()
    out = segment_max(ours, index, 45)
    assert torch.equal(out, torch_max(theirs, index, 45))
    out.backward(grad)
    torch_max(theirs, index, 45).backward(grad)
    assert torch.equal(ours.grad, theirs.grad)


def unfused(x, linear, index, segments):
    return torch_max(torch.relu(linear(x)), index, segments)


def gradients(fn, x, linear, grad):
    linear.zero_grad()
    x = x.clone().requires_grad_()
    out = fn(x)
    out.backward(grad)
    return out.detach(), x.grad, linear.weight.grad.clone(), linear.bias.grad.clone()


@pytest.mark.parametrize("dense", [False, True])
def test_fused_pooling_equals_the_unfused_ops_on_ties(monkeypatch, dense):
    if dense:  # the element-wise backward that non-finite gradients take
        monkeypatch.setattr(pooling, "_sparse_feature_grad", pooling._dense_feature_grad)
    pre, index, segments = tied_rows()
    # an identity Linear (integer weights) so that the tied pre-ReLU features are the inputs
    linear = nn.Linear(2, 2)
    with torch.no_grad():
        linear.weight.copy_(torch.eye(2))
        linear.bias.zero_()
    grad = torch.arange(1.0, 15.0).view(7, 2) * torch.tensor([1.0, -1.0])
    ours = gradients(lambda x: linear_relu_segment_max(x, linear.weight, linear.bias, index, segments), pre, linear, grad)
    theirs = gradients(lambda x: unfused(x, linear, index, segments), pre, linear, grad)
    for a, b in zip(ours, theirs):
        assert torch.equal(a, b)
    # a positive maximum shared by two rows: half each; a maximum at or below 0: nothing
    assert ours[1][:3, 0].tolist() == [0.5, 0.5, 0.0] and ours[1][:3, 1].abs().sum() == 0


@pytest.mark.parametrize("seed", [0, 1])
def test_fused_pooling_equals_the_unfused_ops_on_voxel_like_data(seed):
    g = torch.Generator().manual_seed(seed)
    rows, segments = 3000, 120
    index = torch.randint(0, segments, (rows,), generator=g)
    x = torch.randn(rows, 7, generator=g)
    torch.manual_seed(seed)
    linear = nn.Linear(7, 16)
    grad = torch.randn(segments, 16, generator=g)
    ours = gradients(lambda x: linear_relu_segment_max(x, linear.weight, linear.bias, index, segments), x, linear, grad)
    theirs = gradients(lambda x: unfused(x, linear, index, segments), x, linear, grad)
    for a, b in zip(ours, theirs):
        assert torch.equal(a, b)


def test_a_non_finite_gradient_spreads_as_in_torch():
    pre, index, segments = tied_rows()
    linear = nn.Linear(2, 2)
    with torch.no_grad():
        linear.weight.copy_(torch.eye(2))
        linear.bias.zero_()
    grad = torch.ones(7, 2)
    grad[2, 1] = float("nan")  # segment 2, channel 1: maximum 2 (rows 5, 6), row 7 also positive
    grad[4, 0] = float("inf")
    ours = gradients(lambda x: linear_relu_segment_max(x, linear.weight, linear.bias, index, segments), pre, linear, grad)
    theirs = gradients(lambda x: unfused(x, linear, index, segments), pre, linear, grad)
    for a, b in zip(ours, theirs):
        assert torch.equal(a.isnan(), b.isnan()) and torch.equal(a.nan_to_num(), b.nan_to_num())
    assert ours[1][5:8, 1].isnan().all()


def test_voxel_branch_fuses_its_pooling_with_the_unfused_result(monkeypatch):
    config = GraphEncoderConfig(voxel_mlp_widths=(8,), voxel_pooling="sparse", graph_widths=(8,))
    torch.manual_seed(0)
    branch = VoxelBranch(config)
    batch = random_batch(torch.Generator().manual_seed(5), robot_count=4, latent_dim=3)
    grad = torch.randn(batch.total_bone_count, 8)
    calls = []
    fused_fn = pooling.linear_relu_segment_max
    monkeypatch.setattr("eco.policy.voxel.linear_relu_segment_max", lambda *a: calls.append(1) or fused_fn(*a))
    fused = branch(batch)
    fused.backward(grad)
    assert calls == [1]
    fused_grads = [p.grad.clone() for p in branch.parameters()]
    branch.zero_grad()
    monkeypatch.setattr("eco.policy.voxel.is_deterministic", lambda: True)  # the unfused path: MLP, then segment max
    unfused_out = branch(batch)
    unfused_out.backward(grad)
    assert calls == [1]
    assert torch.equal(fused, unfused_out)
    for a, p in zip(fused_grads, branch.parameters()):
        assert torch.equal(a, p.grad)
