"""Segment operations over flat index vectors (the no-padding alternative to batching graphs).

A *segment* is the set of rows of ``values`` whose entry in ``index`` is the same; ``segment_count``
is the number of segments (segments may be empty). These are the building blocks of the flat graph
batch: per-robot pooling (``index = bone_robot``), pooling voxels onto bones (``index = voxel_bone``)
and the attention softmax over a node's incoming edges (``index = edge destination``).

Two forms of the sums, maxima and softmaxes, switched by ``set_deterministic`` (the run config's
``deterministic``):

- the default scatters (``index_add``, ``scatter_reduce``): one pass, but on CUDA ``index_add``
  adds floats with atomics in whatever order the threads arrive, so two runs differ in the last
  bits, and the differences grow through training;
- the deterministic form: the rows are sorted by segment once per call (a stable sort, so rows
  keep their order inside a segment) and every segment is reduced by ``torch.segment_reduce``
  over its contiguous rows, which sums in a fixed order (no atomics). Broadcasting a per-segment
  value back to its rows has its own backward (a sorted segment sum), so gradients are fixed too.
  Same values as the scatters up to float rounding (the summation order differs); on the CPU the
  scatters are already reproducible at one torch thread, so the option is for CUDA.
"""

from __future__ import annotations

import contextlib
import weakref
from typing import Iterator

import torch

_DETERMINISTIC = False


def set_deterministic(flag: bool) -> None:
    """Use the deterministic sorted-segment form (True) or the scatters (False) from now on, in
    this process. True also asks cuDNN for deterministic convolution algorithms (the dense
    U-Net's ``Conv3d``; ``torch.backends.cudnn.deterministic``, no autotuning)."""
    global _DETERMINISTIC
    if not isinstance(flag, bool):
        raise TypeError(f"set_deterministic takes True or False, got {flag!r}")
    _DETERMINISTIC = flag
    torch.backends.cudnn.deterministic = flag
    if flag:
        torch.backends.cudnn.benchmark = False


def is_deterministic() -> bool:
    """Whether the segment ops use the deterministic sorted-segment form."""
    return _DETERMINISTIC


@contextlib.contextmanager
def deterministic_segments(flag: bool = True) -> Iterator[None]:
    """``set_deterministic(flag)`` inside the block, the previous settings restored after it."""
    previous = (_DETERMINISTIC, torch.backends.cudnn.deterministic, torch.backends.cudnn.benchmark)
    set_deterministic(flag)
    try:
        yield
    finally:
        set_deterministic(previous[0])
        torch.backends.cudnn.deterministic, torch.backends.cudnn.benchmark = previous[1], previous[2]


_SORT_CACHE: dict[tuple[int, int], tuple[weakref.ref, int, torch.Tensor, torch.Tensor]] = {}
_SORT_CACHE_SIZE = 32


def _sorted(index: torch.Tensor, segment_count: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Stable order of the rows by segment (N,) and the rows per segment (segment_count,), both
    computed on the index's device without a host synchronisation (``index`` must lie in
    [0, segment_count): checked on the CPU, by an asynchronous device assert on CUDA).

    The graph transformer reduces over the same index tensor in every layer and again in the
    backward: the result is kept for the last ``_SORT_CACHE_SIZE`` index tensors, keyed by the
    tensor object itself (a weak reference) and its in-place version counter, so a modified or
    freed index is sorted afresh."""
    if index.is_inference():  # no version counter to trust
        return _sort(index, segment_count)
    key = (id(index), segment_count)
    hit = _SORT_CACHE.get(key)
    if hit is not None and hit[0]() is index and hit[1] == index._version:
        return hit[2], hit[3]
    order, counts = _sort(index, segment_count)
    if len(_SORT_CACHE) >= _SORT_CACHE_SIZE:
        _SORT_CACHE.pop(next(iter(_SORT_CACHE)))
    # the entry goes when its index is freed (before the id can be reused)
    ref = weakref.ref(index, lambda _, key=key: _SORT_CACHE.pop(key, None))
    _SORT_CACHE[key] = (ref, index._version, order, counts)
    return order, counts


def _sort(index: torch.Tensor, segment_count: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``_sorted`` without the cache."""
    if index.numel():
        inside = (index.min() >= 0) & (index.max() < segment_count)
        if index.device.type == "cpu":
            if not bool(inside):
                raise IndexError(f"segment index out of range [0, {segment_count}): min {int(index.min())}, "
                                 f"max {int(index.max())}; pass segment_count > every index")
        else:
            torch._assert_async(inside, f"segment index out of range [0, {segment_count})")
    keys, order = torch.sort(index, stable=True)
    bounds = torch.searchsorted(keys, torch.arange(segment_count + 1, device=index.device, dtype=keys.dtype))
    return order, bounds[1:] - bounds[:-1]


def _reduce_sorted(rows: torch.Tensor, counts: torch.Tensor, reduce: str) -> torch.Tensor:
    """``torch.segment_reduce`` of rows sorted by segment (N, ...) -> (S, ...); empty segments 0."""
    out = torch.segment_reduce(rows, reduce, lengths=counts, axis=0, unsafe=True)
    if reduce == "max":
        empty = (counts == 0).view(-1, *([1] * (rows.dim() - 1)))
        out = torch.where(empty, torch.zeros((), dtype=out.dtype, device=out.device), out)
    return out


class _SortedSum(torch.autograd.Function):
    """Segment sum of ``values`` (N, ...) over ``index``: forward and backward without atomics
    (gradient of a row: the gradient of its segment, a gather)."""

    @staticmethod
    def forward(ctx, values, index, segment_count):
        order, counts = _sorted(index, segment_count)
        ctx.save_for_backward(index)
        return _reduce_sorted(values[order], counts, "sum")

    @staticmethod
    def backward(ctx, grad):
        (index,) = ctx.saved_tensors
        return _Broadcast.apply(grad, index), None, None


class _Broadcast(torch.autograd.Function):
    """``per_segment[index]`` (S, ...) -> (N, ...), whose backward is a sorted segment sum (the
    plain gather's backward is an ``index_put_`` accumulation)."""

    @staticmethod
    def forward(ctx, per_segment, index):
        ctx.save_for_backward(index)
        ctx.segment_count = per_segment.shape[0]
        return per_segment[index]

    @staticmethod
    def backward(ctx, grad):
        (index,) = ctx.saved_tensors
        return _SortedSum.apply(grad, index, ctx.segment_count), None


def _sorted_max(values: torch.Tensor, index: torch.Tensor, segment_count: int) -> torch.Tensor:
    order, counts = _sorted(index, segment_count)
    # the gather by a permutation has an exact backward (every row receives one gradient)
    return _reduce_sorted(values[order], counts, "max")


def broadcast(per_segment: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """Each row's segment value: ``per_segment[index]``, (S, ...) -> (N, ...) (deterministic
    gradient in the deterministic form)."""
    if _DETERMINISTIC and per_segment.requires_grad:
        return _Broadcast.apply(per_segment, index)
    return per_segment[index]


def _expand(index: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """``index`` (N,) broadcast to the shape of ``values`` (N, ...), for ``scatter_*`` calls."""
    return index.view(-1, *([1] * (values.dim() - 1))).expand_as(values)


def segment_sum(values: torch.Tensor, index: torch.Tensor, segment_count: int) -> torch.Tensor:
    """Sum of ``values`` (N, ...) per segment; shape (segment_count, ...); empty segments are 0."""
    if _DETERMINISTIC:
        return _SortedSum.apply(values, index, segment_count)
    out = values.new_zeros((segment_count, *values.shape[1:]))
    return out.index_add(0, index, values)


def segment_max(values: torch.Tensor, index: torch.Tensor, segment_count: int) -> torch.Tensor:
    """Maximum of ``values`` (N, ...) per segment; shape (segment_count, ...); empty segments are 0.

    Gradients flow to the maximal rows (split evenly among ties).
    """
    if _DETERMINISTIC:
        return _sorted_max(values, index, segment_count)
    if values.requires_grad and torch.is_grad_enabled():
        return _ScatterMax.apply(values, index, segment_count)
    return _scatter_max(values, index, segment_count)


def _scatter_max(values: torch.Tensor, index: torch.Tensor, segment_count: int) -> torch.Tensor:
    """The scatter form of ``segment_max`` (no autograd of its own)."""
    out = values.new_zeros((segment_count, *values.shape[1:]))
    return out.scatter_reduce(0, _expand(index, values), values, reduce="amax", include_self=False)


class _ScatterMax(torch.autograd.Function):
    """``segment_max`` by ``scatter_reduce`` with the gradient of torch's own ``scatter_reduce``
    backward, bit for bit, computed with row gathers (``index_select``) and one ``index_add``
    instead of element-wise ``gather``/``scatter_add`` over the broadcast index and the
    ``scatter`` that masks the unused ``self`` gradient: on the CPU it is a few times cheaper,
    and the voxel pooling's backward was the largest single cost of a PPO step.

    Torch's rule, kept exactly (``tests/test_policy_segment.py`` compares both): a segment's
    gradient is split evenly among its rows equal to the maximum, and the count also includes the
    (zero) ``self`` of ``new_zeros`` when the maximum is 0, so that a zero maximum shared by n
    rows gives each row 1/(n + 1) of it (the segment ops only meet it after a ReLU, whose
    backward drops those rows' gradients anyway)."""

    @staticmethod
    def forward(ctx, values, index, segment_count):
        out = _scatter_max(values, index, segment_count)
        ctx.save_for_backward(values, index, out)
        return out

    @staticmethod
    def backward(ctx, grad):
        values, index, out = ctx.saved_tensors
        hit = values == out.index_select(0, index)
        count = (out == 0).to(grad.dtype).index_add_(0, index, hit.to(grad.dtype))
        return hit * (grad / count).index_select(0, index), None, None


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
    return weights / broadcast(total, index)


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
