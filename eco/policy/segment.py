"""Segment operations over flat index vectors (the no-padding alternative to batching graphs).

A *segment* is the set of rows of ``values`` whose entry in ``index`` is the same; ``segment_count``
is the number of segments (segments may be empty). These are the building blocks of the flat graph
batch: per-robot pooling (``index = bone_robot``), pooling voxels onto bones (``index = voxel_bone``)
and the attention softmax over a node's incoming edges (``index = edge destination``).
"""

from __future__ import annotations

import torch


def _expand(index: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """``index`` (N,) broadcast to the shape of ``values`` (N, ...), for ``scatter_*`` calls."""
    return index.view(-1, *([1] * (values.dim() - 1))).expand_as(values)


def segment_sum(values: torch.Tensor, index: torch.Tensor, segment_count: int) -> torch.Tensor:
    """Sum of ``values`` (N, ...) per segment; shape (segment_count, ...); empty segments are 0."""
    out = values.new_zeros((segment_count, *values.shape[1:]))
    return out.index_add(0, index, values)


def segment_max(values: torch.Tensor, index: torch.Tensor, segment_count: int) -> torch.Tensor:
    """Maximum of ``values`` (N, ...) per segment; shape (segment_count, ...); empty segments are 0.

    Gradients flow to the maximal rows (split evenly among ties).
    """
    out = values.new_zeros((segment_count, *values.shape[1:]))
    return out.scatter_reduce(0, _expand(index, values), values, reduce="amax", include_self=False)


def segment_mean(values: torch.Tensor, index: torch.Tensor, segment_count: int) -> torch.Tensor:
    """Mean of ``values`` (N, ...) per segment; shape (segment_count, ...); empty segments are 0."""
    total = segment_sum(values, index, segment_count)
    count = torch.bincount(index, minlength=segment_count).clamp(min=1).to(values.dtype)
    return total / count.view(-1, *([1] * (values.dim() - 1)))


def segment_softmax(scores: torch.Tensor, index: torch.Tensor, segment_count: int) -> torch.Tensor:
    """Softmax of ``scores`` (N,) or (N, H) within each segment; same shape as ``scores``.

    ``softmax_i = exp(s_i - max_seg) / sum_{j in seg} exp(s_j - max_seg)``: the segment maximum is
    subtracted for numerical safety (it cancels, so it is detached).
    """
    peak = segment_max(scores.detach(), index, segment_count)
    weights = torch.exp(scores - peak[index])
    total = segment_sum(weights, index, segment_count)
    return weights / total[index]


def segment_offsets(counts: torch.Tensor) -> torch.Tensor:
    """Start row of each segment for segments stored contiguously: (S,) counts -> (S,) offsets."""
    return torch.cumsum(counts, 0) - counts


def gather_segments(counts: torch.Tensor, selected: torch.Tensor) -> torch.Tensor:
    """Row indices of the selected contiguous segments, in the order of ``selected``.

    ``counts`` (S,) rows per segment (segments stored one after the other); ``selected`` (M,)
    segment ids. Returns (sum(counts[selected]),) indices into the rows.
    """
    offsets = segment_offsets(counts)
    chosen = counts[selected]
    starts = torch.repeat_interleave(offsets[selected], chosen)
    # Position of each row within its chosen segment: 0, 1, ..., count - 1 per segment.
    local = torch.arange(int(chosen.sum()), device=counts.device) - torch.repeat_interleave(
        segment_offsets(chosen), chosen
    )
    return starts + local
