"""The sparse voxel branch's Linear -> ReLU -> segment max as one autograd function.

``linear_relu_segment_max(x, weight, bias, index, S)`` is ``segment_max(relu(linear(x)), index, S)``
(``eco.policy.segment``, the scatter form), with the same output and the same gradients bit for
bit, for less work on the CPU. The voxel branch applies it to every sampled voxel of a batch (a
PPO minibatch of 64 robot-steps holds ~22k voxels, times 4 experts and the critic), where it was
most of a PPO step; every pass over the (voxels, width) features counts:

- ReLU is monotone, so max_i relu(a_i) = relu(max_i a_i): the ReLU runs on the (S, C) maxima
  instead of the (N, C) features, in the forward and in the backward;
- the backward builds the (N, C) gradient of the features from the rows that hold their segment's
  maximum only (a ``nonzero`` over the rows equal to the maximum, then one scatter), instead of
  torch's element-wise ``gather``/``scatter_add``/``scatter`` over a broadcast index followed by
  the ReLU's ``threshold_backward``.

Torch's gradient rule is kept exactly: a segment's gradient is split evenly among its rows equal
to the maximum, and rows whose ReLU output is 0 get none. The features' gradient then reaches the
weights through the same ``mm`` and ``sum`` that ``addmm``'s backward uses, so the weight and
bias gradients are torch's bit for bit (``tests/test_policy_pooling.py``). The one difference:
the rows that get no gradient hold +0 where torch may hold -0 (0 times a negative share), which
changes no sum. When the incoming gradient is not finite (or off the CPU) the backward takes the
dense form, which also matches torch where the gradient is NaN or infinite.
"""

from __future__ import annotations

import torch
from torch.nn import functional

from eco.policy.segment import _scatter_max


def linear_relu_segment_max(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None, index: torch.Tensor,
                            segment_count: int) -> torch.Tensor:
    """``segment_max(relu(x @ weight.T + bias), index, segment_count)``: ``x`` (N, in), ``weight``
    (C, in), ``bias`` (C,) or None, ``index`` (N,) int64 segment of each row -> (segment_count, C)
    (empty segments 0). The scatter form of the segment max; see the module docstring."""
    if torch.is_grad_enabled() and (x.requires_grad or weight.requires_grad or (bias is not None and bias.requires_grad)):
        return _LinearReluMax.apply(x, weight, bias, index, segment_count)
    return torch.relu(_scatter_max(functional.linear(x, weight, bias), index, segment_count))


class _LinearReluMax(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, weight, bias, index, segment_count):
        pre = functional.linear(x, weight, bias)  # (N, C) the features before the ReLU
        peak = _scatter_max(pre, index, segment_count)  # (S, C) their segment maxima
        ctx.save_for_backward(x, weight, index, pre, peak)
        ctx.has_bias = bias is not None
        return torch.relu(peak)

    @staticmethod
    def backward(ctx, grad):
        x, weight, index, pre, peak = ctx.saved_tensors
        if grad.device.type == "cpu" and bool(torch.isfinite(grad).all()):
            grad_pre = _sparse_feature_grad(grad, index, pre, peak)
        else:
            grad_pre = _dense_feature_grad(grad, index, pre, peak)
        # what addmm's backward computes for linear's input, weight (mat2 = weight.T) and bias
        grad_x = grad_pre.mm(weight) if ctx.needs_input_grad[0] else None
        grad_weight = grad_pre.t().mm(x) if ctx.needs_input_grad[1] else None
        grad_bias = grad_pre.sum(0) if ctx.has_bias and ctx.needs_input_grad[2] else None
        return grad_x, grad_weight, grad_bias, None, None


def _sparse_feature_grad(grad: torch.Tensor, index: torch.Tensor, pre: torch.Tensor, peak: torch.Tensor) -> torch.Tensor:
    """(N, C) gradient of the pre-ReLU features for a finite ``grad`` (S, C): each row equal to a
    positive maximum of its segment gets grad / (rows at that maximum); every other row 0."""
    rows, cols = torch.nonzero(pre == peak.index_select(0, index), as_tuple=True)
    flat = index[rows] * pre.shape[1] + cols  # (segment, channel) of each row at its maximum
    count = torch.bincount(flat, minlength=peak.numel()).view_as(peak).to(grad.dtype)
    # a maximum at or below 0 is cut by the ReLU: its rows get 0
    share = torch.where(peak > 0, grad / count, 0.0)
    out = torch.zeros_like(pre)
    out[rows, cols] = share.view(-1)[flat]
    return out


def _dense_feature_grad(grad: torch.Tensor, index: torch.Tensor, pre: torch.Tensor, peak: torch.Tensor) -> torch.Tensor:
    """The same as ``_sparse_feature_grad`` element-wise over (N, C), as torch's scatter max and ReLU
    backward compute it (a non-finite gradient reaches every row of its segment and channel
    whose ReLU output is positive, as 0 * inf or 0 * NaN does there)."""
    hit = (pre == peak.index_select(0, index)).to(grad.dtype)
    count = torch.zeros_like(peak).index_add_(0, index, hit)
    return (hit * (grad / count).index_select(0, index)).masked_fill_(pre <= 0, 0.0)
