"""The observation contract: a flat graph batch of robots of different sizes (no padding).

A population of ``robot_count`` (R) robots is stored as one graph whose nodes are the bones of all
robots (B in total), whose edges are their joints (J in total, each used in both directions, so 2J
directed edges) and whose voxel samples (V in total) hang off the bones. Every row carries the index
of its robot, so per-robot reductions are segment operations (``eco.policy.segment``). Rows are
stored robot by robot (robot 0's bones, then robot 1's, ...); ``bone_count``, ``joint_count`` and
``voxel_count`` say how many rows each robot owns, which is what ``select`` and ``split`` use.

Feature layouts (all lengths in metres in the robot's frame, relative to its whole-body COM):

- bone (node) features, shape (B, 14): COM (3) [m], orientation quaternion (4, scalar first:
  w x y z; Newton's ``body_q`` stores x y z w and ``eco.env.observe.observation_batch`` reorders
  it), linear velocity (3) [m/s], angular velocity (3) [rad/s], mass (1) [kg];
- directed edge features, shape (2J, 9): row e < J is joint e from its parent bone to its child
  bone, row J + e the same joint from child to parent. Columns: joint anchor minus the *source*
  bone's COM (3) [m], hinge axis (3, negated on the reverse edge), lower limit, upper limit and
  current angle (3) [rad];
- voxels: position relative to the robot COM (V, 3) [m], velocity (V, 3) [m/s], mean strain (V, 1)
  [-], and ``voxel_bone`` (V,) the global index of the bone the voxel pools onto (its own bone, or
  the nearest bone for soft voxels);
- ``latent`` (R, d): the robot's genotype z, read by the mixture's gate only.
"""

from __future__ import annotations

import dataclasses
import weakref
from typing import Sequence

import numpy as np
import torch

from eco.policy.segment import gather_segments, segment_offsets

#: Width of the bone (node) feature vector.
BONE_FEATURE_DIM = 14
#: Width of the directed joint (edge) feature vector.
EDGE_FEATURE_DIM = 9
#: Column slice of the bone COM (relative to the robot COM) in the bone features.
BONE_COM = slice(0, 3)
#: Column slice of the bone orientation quaternion (w, x, y, z) in the bone features.
BONE_ORIENTATION = slice(3, 7)


def _tensor(value, dtype: torch.dtype) -> torch.Tensor:
    if isinstance(value, torch.Tensor):
        return value.to(dtype)
    return torch.as_tensor(np.asarray(value), dtype=dtype)


def joint_edge_features(
    anchor: torch.Tensor,
    axis: torch.Tensor,
    lower: torch.Tensor,
    upper: torch.Tensor,
    angle: torch.Tensor,
    bone_com: torch.Tensor,
    joint_parent: torch.Tensor,
    joint_child: torch.Tensor,
) -> torch.Tensor:
    """Directed edge features (2J, 9) of J hinges, parent->child rows first, then child->parent.

    ``anchor`` (J, 3) [m] and ``bone_com`` (B, 3) [m] in the same frame; ``axis`` (J, 3) unit hinge
    axes; ``lower``, ``upper``, ``angle`` (J,) [rad]; ``joint_parent``, ``joint_child`` (J,) bone
    indices into ``bone_com``.
    """
    limits = torch.stack([lower, upper, angle], dim=1)
    forward = torch.cat([anchor - bone_com[joint_parent], axis, limits], dim=1)
    reverse = torch.cat([anchor - bone_com[joint_child], -axis, limits], dim=1)
    return torch.cat([forward, reverse], dim=0)


@dataclasses.dataclass(frozen=True)
class RobotObservation:
    """One robot's observation with *local* indices (bones numbered 0..b-1); arrays or tensors.

    Shapes: ``bone_features`` (b, 14); ``joint_parent``, ``joint_child`` (j,) local bone indices;
    ``edge_features`` (2j, 9) (see ``joint_edge_features``); ``voxel_bone`` (v,) local bone
    indices; ``voxel_position``, ``voxel_velocity`` (v, 3); ``voxel_strain`` (v,) or (v, 1);
    ``latent`` (d,).
    """

    bone_features: object
    joint_parent: object
    joint_child: object
    edge_features: object
    voxel_bone: object
    voxel_position: object
    voxel_velocity: object
    voxel_strain: object
    latent: object


@dataclasses.dataclass(frozen=True)
class GraphBatch:
    """Observations of R robots as one flat graph (see the module docstring for the layouts).

    Index tensors are int64, features float32. Shapes: ``latent`` (R, d); ``bone_robot`` (B,);
    ``bone_features`` (B, 14); ``joint_parent``, ``joint_child``, ``joint_robot`` (J,) with global
    bone indices; ``edge_features`` (2J, 9); ``voxel_robot``, ``voxel_bone`` (V,);
    ``voxel_position``, ``voxel_velocity`` (V, 3); ``voxel_strain`` (V, 1); ``bone_count``,
    ``joint_count``, ``voxel_count`` (R,) rows per robot.
    """

    latent: torch.Tensor
    bone_robot: torch.Tensor
    bone_features: torch.Tensor
    joint_parent: torch.Tensor
    joint_child: torch.Tensor
    joint_robot: torch.Tensor
    edge_features: torch.Tensor
    voxel_robot: torch.Tensor
    voxel_bone: torch.Tensor
    voxel_position: torch.Tensor
    voxel_velocity: torch.Tensor
    voxel_strain: torch.Tensor
    bone_count: torch.Tensor
    joint_count: torch.Tensor
    voxel_count: torch.Tensor

    # ----------------------------------------------------------------------------- sizes
    @property
    def robot_count(self) -> int:
        return int(self.latent.shape[0])

    @property
    def total_bone_count(self) -> int:
        return int(self.bone_features.shape[0])

    @property
    def total_joint_count(self) -> int:
        return int(self.joint_parent.shape[0])

    @property
    def edge_source(self) -> torch.Tensor:
        """Source bone of each directed edge, (2J,) (built once per batch)."""
        return self._derived("edge_source", lambda: torch.cat([self.joint_parent, self.joint_child]))

    @property
    def edge_target(self) -> torch.Tensor:
        """Destination bone of each directed edge, (2J,) (built once per batch)."""
        return self._derived("edge_target", lambda: torch.cat([self.joint_child, self.joint_parent]))

    def voxel_inputs(self, position: bool) -> torch.Tensor:
        """The per-voxel input of the voxel branch, (V, 4) velocity and strain, or with
        ``position`` (V, 7) also the voxel's position relative to its bone's COM [m].

        Every encoder of a controller (each expert's and the critic's) reads the same one, so it
        is built once per batch (not kept when a feature requires grad: the cached tensor would
        carry one backward graph into another)."""
        def build() -> torch.Tensor:
            inputs = [self.voxel_velocity, self.voxel_strain]
            if position:
                inputs.append(self.voxel_position - self.bone_features[:, BONE_COM][self.voxel_bone])
            return torch.cat(inputs, dim=1)

        if torch.is_grad_enabled() and any(
                t.requires_grad for t in (self.voxel_velocity, self.voxel_strain, self.voxel_position, self.bone_features)):
            return build()
        return self._derived(f"voxel_inputs_{position}", build)

    def _derived(self, name: str, build) -> torch.Tensor:
        """A tensor computed from the batch's fields, kept for the batch's lifetime after the
        first call (a batch's tensors are not modified once built: every step builds a new
        batch). One built under ``torch.inference_mode`` is kept apart: outside it, autograd
        cannot save it. Kept outside the instance, so that ``batch.__dict__`` stays its fields."""
        entry = _DERIVED.get(id(self))
        if entry is None or entry[0]() is not self:
            key = id(self)
            entry = _DERIVED[key] = (weakref.ref(self, lambda _: _DERIVED.pop(key, None)), {})
        cache = entry[1]
        name = f"{name}_inference" if torch.is_inference_mode_enabled() else name
        if name not in cache:
            cache[name] = build()
        return cache[name]

    @property
    def device(self) -> torch.device:
        return self.bone_features.device

    # ----------------------------------------------------------------------------- building
    @staticmethod
    def from_robots(robots: Sequence[RobotObservation]) -> "GraphBatch":
        """Concatenate per-robot observations (local indices) into one batch (global indices)."""
        if not robots:
            raise ValueError("a GraphBatch needs at least one robot")
        f32, i64 = torch.float32, torch.int64
        parts: dict[str, list[torch.Tensor]] = {name: [] for name in _ROW_FIELDS}
        latents, bone_counts, joint_counts, voxel_counts = [], [], [], []
        forward_edges, reverse_edges = [], []
        bone_offset = 0
        for r, robot in enumerate(robots):
            bones = _tensor(robot.bone_features, f32)
            parent = _tensor(robot.joint_parent, i64)
            child = _tensor(robot.joint_child, i64)
            edges = _tensor(robot.edge_features, f32)
            voxel_bone = _tensor(robot.voxel_bone, i64)
            b, j, v = bones.shape[0], parent.shape[0], voxel_bone.shape[0]
            if bones.shape != (b, BONE_FEATURE_DIM):
                raise ValueError(f"robot {r}: bone_features must be (bones, {BONE_FEATURE_DIM}), got {tuple(bones.shape)}")
            if edges.shape != (2 * j, EDGE_FEATURE_DIM):
                raise ValueError(f"robot {r}: edge_features must be (2 * joints, {EDGE_FEATURE_DIM}) = ({2 * j}, 9), got {tuple(edges.shape)}")
            for name, idx in (("joint_parent", parent), ("joint_child", child), ("voxel_bone", voxel_bone)):
                if idx.numel() and (idx.min() < 0 or idx.max() >= b):
                    raise ValueError(f"robot {r}: {name} must index its {b} bones")
            parts["bone_robot"].append(torch.full((b,), r, dtype=i64))
            parts["bone_features"].append(bones)
            parts["joint_parent"].append(parent + bone_offset)
            parts["joint_child"].append(child + bone_offset)
            parts["joint_robot"].append(torch.full((j,), r, dtype=i64))
            forward_edges.append(edges[:j])
            reverse_edges.append(edges[j:])
            parts["voxel_robot"].append(torch.full((v,), r, dtype=i64))
            parts["voxel_bone"].append(voxel_bone + bone_offset)
            parts["voxel_position"].append(_tensor(robot.voxel_position, f32).reshape(v, 3))
            parts["voxel_velocity"].append(_tensor(robot.voxel_velocity, f32).reshape(v, 3))
            parts["voxel_strain"].append(_tensor(robot.voxel_strain, f32).reshape(v, 1))
            latents.append(_tensor(robot.latent, f32).reshape(-1))
            bone_counts.append(b)
            joint_counts.append(j)
            voxel_counts.append(v)
            bone_offset += b
        fields = {name: torch.cat(values) for name, values in parts.items() if name != "edge_features"}
        return GraphBatch(
            latent=torch.stack(latents),
            edge_features=torch.cat(forward_edges + reverse_edges),
            bone_count=torch.tensor(bone_counts, dtype=i64),
            joint_count=torch.tensor(joint_counts, dtype=i64),
            voxel_count=torch.tensor(voxel_counts, dtype=i64),
            **fields,
        )

    @staticmethod
    def concat(batches: Sequence["GraphBatch"]) -> "GraphBatch":
        """One batch holding the robots of ``batches`` in order (indices renumbered)."""
        if not batches:
            raise ValueError("nothing to concatenate")
        if len(batches) == 1:
            return batches[0]
        robot_offset = bone_offset = 0
        parts: dict[str, list[torch.Tensor]] = {name: [] for name in _ROW_FIELDS}
        forward_edges, reverse_edges = [], []
        for batch in batches:
            j = batch.total_joint_count
            for name in _ROW_FIELDS:
                value = getattr(batch, name)
                if name in _ROBOT_INDEX_FIELDS:
                    value = value + robot_offset
                elif name in _BONE_INDEX_FIELDS:
                    value = value + bone_offset
                parts[name].append(value)
            forward_edges.append(batch.edge_features[:j])
            reverse_edges.append(batch.edge_features[j:])
            robot_offset += batch.robot_count
            bone_offset += batch.total_bone_count
        fields = {name: torch.cat(values) for name, values in parts.items()}
        return GraphBatch(
            latent=torch.cat([b.latent for b in batches]),
            edge_features=torch.cat(forward_edges + reverse_edges),
            bone_count=torch.cat([b.bone_count for b in batches]),
            joint_count=torch.cat([b.joint_count for b in batches]),
            voxel_count=torch.cat([b.voxel_count for b in batches]),
            **fields,
        )

    # ----------------------------------------------------------------------------- slicing
    def joint_rows(self, robots: torch.Tensor) -> torch.Tensor:
        """Indices of the joints of ``robots`` (M,), robot by robot: use it to slice per-joint data."""
        return gather_segments(self.joint_count, robots)

    def select(self, robots: torch.Tensor | Sequence[int]) -> "GraphBatch":
        """A batch of the robots ``robots`` (M,) in that order (repeats allowed), renumbered."""
        robots = torch.as_tensor(robots, dtype=torch.int64, device=self.device)
        bone_rows = gather_segments(self.bone_count, robots)
        joint_rows = gather_segments(self.joint_count, robots)
        voxel_rows = gather_segments(self.voxel_count, robots)
        # Old global bone index -> new one: the k-th selected bone row becomes bone k. A robot
        # selected twice gets two copies, so map through each copy's own rows.
        new_bone_counts = self.bone_count[robots]
        old_offsets = segment_offsets(self.bone_count)[robots]
        new_offsets = segment_offsets(new_bone_counts)
        shift = new_offsets - old_offsets  # per selected robot
        joint_copy = torch.repeat_interleave(torch.arange(len(robots), device=self.device), self.joint_count[robots])
        voxel_copy = torch.repeat_interleave(torch.arange(len(robots), device=self.device), self.voxel_count[robots])
        bone_copy = torch.repeat_interleave(torch.arange(len(robots), device=self.device), new_bone_counts)
        j = self.total_joint_count
        return GraphBatch(
            latent=self.latent[robots],
            bone_robot=bone_copy,
            bone_features=self.bone_features[bone_rows],
            joint_parent=self.joint_parent[joint_rows] + shift[joint_copy],
            joint_child=self.joint_child[joint_rows] + shift[joint_copy],
            joint_robot=joint_copy,
            edge_features=torch.cat([self.edge_features[joint_rows], self.edge_features[j + joint_rows]]),
            voxel_robot=voxel_copy,
            voxel_bone=self.voxel_bone[voxel_rows] + shift[voxel_copy],
            voxel_position=self.voxel_position[voxel_rows],
            voxel_velocity=self.voxel_velocity[voxel_rows],
            voxel_strain=self.voxel_strain[voxel_rows],
            bone_count=new_bone_counts,
            joint_count=self.joint_count[robots],
            voxel_count=self.voxel_count[robots],
        )

    def robot(self, index: int) -> "GraphBatch":
        """The batch of robot ``index`` alone."""
        return self.select([index])

    def to(self, device: torch.device | str) -> "GraphBatch":
        return GraphBatch(**{f.name: getattr(self, f.name).to(device) for f in dataclasses.fields(self)})

    def validate(self) -> None:
        """Raise ValueError if shapes, counts or indices are inconsistent (a debugging aid)."""
        r, b, j, v = self.robot_count, self.total_bone_count, self.total_joint_count, self.voxel_robot.shape[0]
        expect = {
            "bone_features": (b, BONE_FEATURE_DIM), "bone_robot": (b,), "joint_child": (j,), "joint_robot": (j,),
            "edge_features": (2 * j, EDGE_FEATURE_DIM), "voxel_bone": (v,), "voxel_position": (v, 3),
            "voxel_velocity": (v, 3), "voxel_strain": (v, 1), "bone_count": (r,), "joint_count": (r,),
            "voxel_count": (r,),
        }
        for name, shape in expect.items():
            if tuple(getattr(self, name).shape) != shape:
                raise ValueError(f"{name} has shape {tuple(getattr(self, name).shape)}, expected {shape}")
        for name, counts in (("bone_robot", self.bone_count), ("joint_robot", self.joint_count), ("voxel_robot", self.voxel_count)):
            expected = torch.repeat_interleave(torch.arange(r, device=self.device), counts)
            if not torch.equal(getattr(self, name), expected):
                raise ValueError(f"{name} is not sorted robot by robot or disagrees with its counts")
        for name in ("joint_parent", "joint_child", "voxel_bone"):
            idx = getattr(self, name)
            owner = self.joint_robot if name.startswith("joint") else self.voxel_robot
            if idx.numel() and not torch.equal(self.bone_robot[idx], owner):
                raise ValueError(f"{name} points at a bone of another robot")


#: Tensors derived from a batch (``GraphBatch._derived``), by the batch's id: (weak reference, {name: tensor}).
_DERIVED: dict[int, tuple[weakref.ref, dict[str, torch.Tensor]]] = {}

#: Per-row fields concatenated by ``from_robots`` / ``concat`` (edge features are handled apart
#: because their parent->child and child->parent halves are stored in two blocks).
_ROW_FIELDS = (
    "bone_robot", "bone_features", "joint_parent", "joint_child", "joint_robot", "voxel_robot",
    "voxel_bone", "voxel_position", "voxel_velocity", "voxel_strain",
)
_ROBOT_INDEX_FIELDS = ("bone_robot", "joint_robot", "voxel_robot")
_BONE_INDEX_FIELDS = ("joint_parent", "joint_child", "voxel_bone")
