"""CUDA graphs of the learner's acting step: one control step's forward of the mixture, the action
draw and the critic, replayed instead of launched operation by operation.

Why: the controller's forward is some 2,700 small torch operations per control step (four graph-
transformer experts with their voxel branches, the gate, the critic), so on a GPU an acting step is
bound by the host launching them, not by the device running them (a paper generation's 28
robots on an H200: 17 ms per control step eager, 6 ms replayed, observation included). A
population's observation structure is fixed for a whole generation (the same bones, joints and
voxel sample every step), so the step is captured once per structure and replayed.

The PPO update is not captured: its minibatches hold different robots, so one graph needs them
padded to one shape (the largest samples' bones together, three times a typical minibatch's in a
paper generation), and the update's device time grows with the bones (each bone's U-Net cube is
convolved forward and backward; unlike the acting step, the update is not mostly launch cost): a
captured, padded update took 266.7 s of a paper generation on an H200 against 17.9 s eager
(2026-12-25, docs/benchmarks.md), a ratio the padding alone does not explain; not investigated
further.

A replay is the same computation as the eager step, bit for bit: the same kernels on the same
inputs (copied into the graph's input buffers), and the same random numbers, since the learner's
generator is registered with the graph (its Philox offset advances by the same amount per replay
as per eager step, so its state after n replays equals its state after n eager steps, and a
checkpoint's generator continues either way).

What a replay assumes, and how it holds:
- every tensor the step reads is a batch field (copied in each step) or a network parameter or
  buffer, updated in place by the optimisers and ``load_state_dict`` (same storage); graphs are
  dropped by ``clear`` when the networks may have moved (``PPO.load_state_dict``);
- the step depends on the batch only through its fields' values and shapes, with no host read of
  a device value (the rollouts run under ``torch.cuda.set_sync_debug_mode("error")`` in the CUDA
  tests), so equal shapes mean the same launches;
- the graph's input batch is a fresh ``GraphBatch`` whose derived tensors (``GraphBatch._derived``)
  are built inside the capture, and its index fields are inference tensors, which the segment
  sort cache never keeps (``eco.policy.segment._sorted``): nothing the graph reads is computed
  outside it.
"""

from __future__ import annotations

import collections
import dataclasses
import warnings
from typing import Callable

import torch

from eco.policy.batch import GraphBatch

#: Graphs kept per learner (least recently used dropped first): a generation's learning rollouts
#: (sampled actions with values) and its evaluation rollout (modes, no critic) use one each.
MAX_GRAPHS = 4


def _fields(batch: GraphBatch) -> dict[str, torch.Tensor]:
    return {f.name: getattr(batch, f.name) for f in dataclasses.fields(GraphBatch)}


def batch_signature(batch: GraphBatch) -> tuple:
    """What a captured step depends on besides the fields' values: each field's shape and dtype."""
    return tuple((name, tuple(t.shape), t.dtype) for name, t in _fields(batch).items())


class _ActGraph:
    """One captured acting step: its input batch, its graph and its outputs (in the graph's pool)."""

    def __init__(self, act: Callable, batch: GraphBatch, deterministic: bool, values: bool,
                 generator: torch.Generator):
        device = batch.device
        # inference tensors: the segment sort cache skips them, so the sorts are captured too
        with torch.inference_mode():
            self.inputs = GraphBatch(**{name: t.clone() for name, t in _fields(batch).items()})
        self.graph = torch.cuda.CUDAGraph()
        self.graph.register_generator_state(generator)
        stream = torch.cuda.Stream(device=device)
        state = generator.get_state()
        stream.wait_stream(torch.cuda.current_stream(device))
        try:
            with torch.cuda.stream(stream):
                # warm-up (lazy library handles, workspaces) on a copy of the inputs, not on them:
                # their derived-tensor cache must stay empty until the capture fills it
                act(dataclasses.replace(self.inputs), deterministic, values)
            generator.set_state(state)  # the warm-up's draws do not count
            with torch.cuda.graph(self.graph, stream=stream):
                self.outputs = act(self.inputs, deterministic, values)
        finally:
            generator.set_state(state)  # nor do the capture's: the first replay makes the first draw
            torch.cuda.current_stream(device).wait_stream(stream)

    def replay(self, batch: GraphBatch):
        for name, t in _fields(batch).items():
            getattr(self.inputs, name).copy_(t)
        self.graph.replay()
        return self.outputs


class ActGraphs:
    """Captured acting steps of one learner, keyed by (deterministic, values, batch shapes).

    ``act(batch, deterministic, values)`` returns what ``step(batch, deterministic, values)``
    returns (an ``ActStep`` whose tensors are fresh copies, so a later replay does not overwrite
    what the caller keeps). If a capture fails (an operation CUDA graphs cannot record), the
    learner warns once and acts eagerly from then on.
    """

    def __init__(self, step: Callable, generator: torch.Generator, max_graphs: int = MAX_GRAPHS):
        self.step = step
        self.generator = generator
        self.max_graphs = max_graphs
        self.graphs: collections.OrderedDict[tuple, _ActGraph] = collections.OrderedDict()
        self.failed: str | None = None
        """Why a capture failed (then every step runs eagerly); None while graphs work."""
        self.captures = 0
        """Graphs captured so far (a new population structure or rollout kind costs one)."""

    def clear(self) -> None:
        """Drop every graph (and its memory pool)."""
        self.graphs.clear()

    def act(self, batch: GraphBatch, deterministic: bool, values: bool):
        if self.failed is not None:
            return self.step(batch, deterministic, values)
        key = (deterministic, values, batch_signature(batch))
        graph = self.graphs.get(key)
        if graph is None:
            try:
                graph = _ActGraph(self.step, batch, deterministic, values, self.generator)
            except RuntimeError as error:  # an uncapturable operation: act eagerly from now on
                self.failed = f"{type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''}"
                warnings.warn(f"the acting step could not be captured in a CUDA graph ({self.failed}); "
                              "acting eagerly from now on", RuntimeWarning, stacklevel=3)
                return self.step(batch, deterministic, values)
            self.captures += 1
            self.graphs[key] = graph
            while len(self.graphs) > self.max_graphs:
                self.graphs.popitem(last=False)
        else:
            self.graphs.move_to_end(key)
        out = graph.replay(batch)
        return dataclasses.replace(out, **{f.name: (None if getattr(out, f.name) is None else getattr(out, f.name).clone())
                                           for f in dataclasses.fields(out)})

