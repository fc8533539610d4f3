"""CUDA graphs of the learner: its acting step (``ActGraphs``: one control step's forward of the
mixture, the action draw and the critic) and its minibatch step (``UpdateGraphs``: forward,
backward, gradient clipping and both optimisers' steps), replayed instead of launched operation by
operation.

Why: the controller's forward is some 2,700 small torch operations per control step (four graph-
transformer experts with their voxel branches, the gate, the critic), so on a GPU an acting step is
bound by the host launching them (about 20 ms at the paper's sizes), not by the device running
them. A population's observation structure is fixed for a whole generation (the same bones,
joints and voxel sample every step), so the step is captured once per structure and replayed.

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
import contextlib
import dataclasses
import warnings
from typing import Callable

import torch

from eco.policy.batch import GraphBatch
from eco.rl.storage import RolloutSamples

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


# --------------------------------------------------------------------------------- the update


def _sample_tensors(samples: RolloutSamples) -> dict[str, torch.Tensor]:
    """Every tensor of a minibatch, its observations' fields included, by a flat name."""
    out = {f"observations.{name}": t for name, t in _fields(samples.observations).items()}
    out.update({f.name: getattr(samples, f.name) for f in dataclasses.fields(RolloutSamples) if f.name != "observations"})
    return out


def _clone_samples(samples: RolloutSamples) -> RolloutSamples:
    """A copy of ``samples`` in new tensors, with a new ``GraphBatch`` (empty derived-tensor cache)."""
    observations = GraphBatch(**{name: t.clone() for name, t in _fields(samples.observations).items()})
    return RolloutSamples(observations=observations, **{f.name: getattr(samples, f.name).clone()
                                                        for f in dataclasses.fields(RolloutSamples) if f.name != "observations"})


class UpdateGraphs:
    """The learner's minibatch step captured once per minibatch shape and replayed.

    Minibatches of one rollout hold different robots, so their bone and joint counts differ; each
    is padded to one shape with a filler robot (``GraphBatch.padded``: as many bones, joints and
    voxels as the ``size`` largest samples of the pool together, plus one bone), which no real
    robot's rows read and whose rows the losses leave out. The padded step computes the same
    update as the minibatch alone up to float rounding (matrix products over more rows may sum in
    another order), and one shape serves every minibatch of a generation's updates.

    ``step(minibatch, rows)`` is the learner's whole minibatch step on a padded minibatch whose
    first ``rows`` robots count, returning its logs (tensors); ``optimizers`` are made with
    ``capturable=True`` (their step counts on the device). The first minibatch of a new shape
    runs eagerly on the capture stream (the warm-up: lazy state, library workspaces), the next
    ones replay. ``trainable`` is called for the parameters that learn: a change of that set (an
    expert frozen) means another capture, since a graph steps every parameter it was captured with.
    """

    def __init__(self, step: Callable, optimizers: Callable, trainable: Callable, device: torch.device):
        self.step = step
        self.optimizers = optimizers
        self.trainable = trainable
        self.device = torch.device(device)
        self.stream = torch.cuda.Stream(device=self.device)
        self.graph: torch.cuda.CUDAGraph | None = None
        self.inputs: RolloutSamples | None = None
        self.outputs: dict[str, torch.Tensor] = {}
        self.key: tuple | None = None
        self.failed: str | None = None
        """Why a capture failed (then every minibatch runs eagerly); None while graphs work."""
        self.captures = 0

    @staticmethod
    def padding(samples: RolloutSamples, pool: torch.Tensor, size: int) -> tuple[int, int, int]:
        """(bones, joints, voxels) of every padded minibatch of ``size`` samples drawn from ``pool``:
        the row counts of the ``size`` largest samples of the pool added up (one more bone for
        the filler). One host read per update."""
        obs = samples.observations
        counts = torch.stack([obs.bone_count[pool], obs.joint_count[pool], obs.voxel_count[pool]])
        top = counts.topk(size, dim=1).values.sum(dim=1).tolist()
        return int(top[0]) + 1, int(top[1]), int(top[2])

    def _key(self, padded: RolloutSamples, rows: int) -> tuple:
        shapes = tuple((name, tuple(t.shape), t.dtype) for name, t in _sample_tensors(padded).items())
        return shapes, rows, tuple(id(p) for p in self.trainable())

    def clear(self) -> None:
        """Drop the graph (and its memory pool)."""
        self.graph, self.inputs, self.outputs, self.key = None, None, {}, None

    def ready(self, padded: RolloutSamples, rows: int) -> bool:
        """Whether a replay can take this padded minibatch."""
        return self.failed is None and self.graph is not None and self.key == self._key(padded, rows)

    @contextlib.contextmanager
    def warmup(self):
        """Run the enclosed eager step on the capture stream (the warm-up before a capture)."""
        current = torch.cuda.current_stream(self.device)
        self.stream.wait_stream(current)
        with torch.cuda.stream(self.stream):
            yield
        current.wait_stream(self.stream)

    def capture(self, padded: RolloutSamples, rows: int) -> None:
        """Capture the step on ``padded`` (recorded, not run: the optimisers do not move); on an
        uncapturable operation, warn once and leave every later minibatch eager."""
        if self.failed is not None:
            return
        self.clear()
        key = self._key(padded, rows)
        inputs = _clone_samples(padded)
        for optimizer in self.optimizers():
            optimizer.zero_grad(set_to_none=True)  # the captured backward allocates the gradients
        graph = torch.cuda.CUDAGraph()
        try:
            with torch.cuda.graph(graph, stream=self.stream):
                outputs = self.step(inputs, rows)
        except RuntimeError as error:
            self.failed = f"{type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''}"
            warnings.warn(f"the PPO minibatch step could not be captured in a CUDA graph ({self.failed}); "
                          "updating eagerly from now on", RuntimeWarning, stacklevel=3)
            for optimizer in self.optimizers():
                optimizer.zero_grad(set_to_none=True)
            return
        torch.cuda.current_stream(self.device).wait_stream(self.stream)
        self.graph, self.inputs, self.outputs, self.key = graph, inputs, outputs, key
        self.captures += 1

    def replay(self, padded: RolloutSamples) -> dict[str, torch.Tensor]:
        """One minibatch step on ``padded`` (same shapes as the captured one); its logs, copied."""
        inputs = _sample_tensors(self.inputs)
        for name, t in _sample_tensors(padded).items():
            inputs[name].copy_(t)
        self.graph.replay()
        return {name: value.clone() for name, value in self.outputs.items()}
