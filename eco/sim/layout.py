"""Host-side assembly of the population: flat node, link, bone and hinge arrays (numpy only).

Everything is flat over the population with per-robot offsets (no padding): robot r owns voxels
``voxel_offset[r]:voxel_offset[r+1]`` (in its spec's voxel order), bones
``bone_offset[r]:bone_offset[r+1]`` (root first, then the child of each joint in spec joint order;
``bone_spec_index`` maps back to the spec's bone index) and hinges ``joint_offset[r]:joint_offset[r+1]``
(spec joint order).
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
from scipy import ndimage

from eco.morph.spec import RobotSpec

from .config import SimConfig
from .hinge_inertia import skeleton_hinge_inertia

#: The 26 neighbour offsets, each spring stored once per endpoint; kind = (nonzero count) - 1.
NEIGHBOUR_OFFSETS = np.array(
    [o for o in itertools.product((-1, 0, 1), repeat=3) if o != (0, 0, 0)], dtype=np.int64
)
NEIGHBOUR_KIND = (np.abs(NEIGHBOUR_OFFSETS).sum(axis=1) - 1).astype(np.int32)

#: Nodes per chunk of the deterministic per-robot sums (``node_chunk_start``); the bone-wrench
#: reduction's tiling is ``SimConfig.wrench_chunk`` and ``SimConfig.wrench_group``.
NODE_CHUNK = 64


@dataclasses.dataclass
class RobotPlacement:
    """Where a spec's grid frame lands in its world: world = grid + shift [m]."""

    shift: np.ndarray


@dataclasses.dataclass
class PopulationLayout:
    """Flat arrays of the whole population (numpy). V voxels, L links, B bones, J hinges, R robots."""

    robot_count: int
    voxel_offset: np.ndarray  # (R+1,)
    bone_offset: np.ndarray  # (R+1,)
    joint_offset: np.ndarray  # (R+1,)
    voxel_robot: np.ndarray  # (V,) int32
    voxel_bone: np.ndarray  # (V,) int32 global bone index, -1 soft
    voxel_coords: np.ndarray  # (V, 3) int32 grid index within its robot
    voxel_position: np.ndarray  # (V, 3) initial world position [m]
    voxel_mass: np.ndarray  # (V,) [kg]
    link_start: np.ndarray  # (V+1,) int32
    link_packed: np.ndarray  # (L,) int32 neighbour * 4 + kind
    cell_node: np.ndarray  # (cells,) int32 each robot's box of cells: node * 2 + (1 if bone), -1 empty (``cell_grid``)
    node_cell: np.ndarray  # (V,) int32 the cell of each node in cell_node
    robot_neighbour_offset: np.ndarray  # (R, 26) int32 cell offset of each NEIGHBOUR_OFFSETS entry in the robot's box
    spring_a: np.ndarray  # (S,) int32 first node of each spring (S = L / 2, a < b)
    spring_b: np.ndarray  # (S,) int32 second node
    spring_kind: np.ndarray  # (S,) int32 0 face, 1 edge, 2 corner
    spring_start: np.ndarray  # (V+1,) int32 springs sorted by (a, b): node a's are spring_start[a]:spring_start[a+1]
    node_link: np.ndarray  # (L,) int32 incident springs in link_start CSR order: spring * 2 + side
    bone_robot: np.ndarray  # (B,) int32
    bone_spec_index: np.ndarray  # (B,) int32 the bone's index in its RobotSpec
    bone_mass: np.ndarray  # (B,) [kg]
    bone_com: np.ndarray  # (B, 3) initial world COM [m]
    bone_inertia: np.ndarray  # (B, 3, 3) [kg m^2]
    bone_node: np.ndarray  # (bone voxels,) int32, voxel indices sorted by bone
    voxel_attached: np.ndarray  # (V,) int32 global bone of the nearest bone voxel (own bone for bone voxels)
    wrench_node: np.ndarray  # (W,) int32 nodes whose forces reach a bone, sorted by attached bone
    node_local: np.ndarray  # (V, 3) bone voxel position in its bone frame [m] (0 for soft)
    chunk_body: np.ndarray  # (C,) int32
    chunk_start: np.ndarray  # (C+1,) int32 into wrench_node
    body_chunk_start: np.ndarray  # (B+1,) int32 into chunks
    group_start: np.ndarray  # (G+1,) int32 into chunks: groups of at most wrench_group chunks, never straddling two bones
    body_group_start: np.ndarray  # (B+1,) int32 into groups
    node_chunk_start: np.ndarray  # (K+1,) int32 node chunks, never straddling two robots
    robot_chunk_start: np.ndarray  # (R+1,) int32 first node chunk of each robot
    joint_robot: np.ndarray  # (J,) int32
    joint_parent: np.ndarray  # (J,) int32 global bone
    joint_child: np.ndarray  # (J,) int32 global bone
    joint_anchor: np.ndarray  # (J, 3) initial world anchor [m]
    joint_axis: np.ndarray  # (J, 3) unit axis
    joint_lower: np.ndarray  # (J,) [rad]
    joint_upper: np.ndarray  # (J,) [rad]
    joint_inertia: np.ndarray  # (J,) lower bound of the hinge's effective inertia [kg m^2]
    root_bone: np.ndarray  # (R,) int32 global bone
    placements: list[RobotPlacement]


def nearest_bone(spec: RobotSpec) -> np.ndarray:
    """Spec bone index of the nearest bone voxel (Euclidean, centre to centre) of every voxel,
    shape (N,) int64; a bone voxel's own bone. Ties go to the lowest grid index (scipy's EDT)."""
    coords = spec.voxel_coords.astype(np.int64)
    shape = tuple(coords.max(axis=0) + 1)
    bone_grid = np.full(shape, -1, np.int64)
    bone_grid[tuple(coords.T)] = spec.voxel_bone
    _, index = ndimage.distance_transform_edt(bone_grid < 0, return_indices=True)
    nearest = bone_grid[tuple(index[:, coords[:, 0], coords[:, 1], coords[:, 2]])]
    return np.where(spec.voxel_bone >= 0, spec.voxel_bone, nearest)


def _links(cells: np.ndarray, node_cell: np.ndarray, neighbour_offset: np.ndarray) -> tuple[np.ndarray, ...]:
    """CSR links of one robot from its box of cells (``cell_grid``; local
    indices): every 26-neighbour pair except bone-bone pairs, each node's in ``NEIGHBOUR_OFFSETS``
    order. Returns (start (n+1,), neighbour (L,), kind (L,))."""
    packed = cells[node_cell[:, None] + neighbour_offset[None, :]]  # (n, 26): node * 2 + bone, -1 empty
    is_bone = (cells[node_cell] & 1).astype(bool)
    keep = (packed >= 0) & ~(is_bone[:, None] & ((packed & 1) == 1))
    start = np.concatenate([[0], np.cumsum(keep.sum(axis=1))]).astype(np.int64)
    kind = np.broadcast_to(NEIGHBOUR_KIND[None, :], packed.shape)
    return start, packed[keep] >> 1, kind[keep]


def cell_grid(spec: RobotSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One robot's voxels in a box of cells one cell larger than its bounding box on every side,
    so that every 26-neighbour of a voxel is a cell of the box: (cells (X*Y*Z,) int64 with
    ``voxel * 2 + (1 if a bone voxel)`` or -1 where empty, the cell of each voxel (n,) int64
    (into ``cells``), and the cell offset of each ``NEIGHBOUR_OFFSETS`` entry (26,) int64). The
    link list is read from it (``_links``), so the both-ends gather over cells and the link list
    visit each node's neighbours in one order."""
    coords = spec.voxel_coords.astype(np.int64)
    low = coords.min(axis=0)
    shape = coords.max(axis=0) - low + 3
    strides = np.array([shape[1] * shape[2], shape[2], 1], dtype=np.int64)
    node_cell = (coords - low + 1) @ strides
    cells = np.full(int(np.prod(shape)), -1, dtype=np.int64)
    cells[node_cell] = np.arange(len(coords)) * 2 + (spec.voxel_bone >= 0)
    return cells, node_cell, NEIGHBOUR_OFFSETS @ strides


VOXEL_SIZE_RTOL = 1e-6
"""Relative tolerance between the specs' voxel sizes and a set ``SimConfig.voxel_size``."""


def spec_voxel_size(specs: list[RobotSpec], config: SimConfig | None = None) -> float:
    """The voxel edge [m] of ``specs``: the first spec's, which every other spec (and
    ``config.voxel_size`` when set) must match to ``VOXEL_SIZE_RTOL``; ValueError otherwise."""
    if not specs:
        raise ValueError("no robot specs: a simulation needs at least one robot")
    a = float(specs[0].voxel_size)
    if not a > 0:
        raise ValueError(f"robot 0 has voxel_size {a} m; voxel sizes must be positive")
    for r, spec in enumerate(specs):
        if not np.isclose(spec.voxel_size, a, rtol=VOXEL_SIZE_RTOL, atol=0.0):
            raise ValueError(f"robot {r} has voxel_size {spec.voxel_size} m but robot 0 has {a} m; "
                             "one simulation takes robots of one voxel size")
    if config is not None and config.voxel_size is not None and not np.isclose(
            config.voxel_size, a, rtol=VOXEL_SIZE_RTOL, atol=0.0):
        raise ValueError(f"the robots have voxel_size {a} m but the SimConfig says {config.voxel_size} m; "
                         "set SimConfig.voxel_size to the specs' (or None to take it from them)")
    return a


def build_layout(specs: list[RobotSpec], config: SimConfig) -> PopulationLayout:
    """Place every robot at its world origin (COM over (0, 0), lowest voxel resting just above
    z = 0) and flatten the population. The voxel edge is the specs' (``spec_voxel_size``)."""
    a = spec_voxel_size(specs, config)
    voxel_offset = [0]
    bone_offset = [0]
    joint_offset = [0]
    parts: dict[str, list[np.ndarray]] = {k: [] for k in (
        "voxel_robot", "voxel_bone", "voxel_attached", "voxel_coords", "voxel_position", "voxel_mass", "link_start",
        "link_packed", "cell_node", "node_cell", "robot_neighbour_offset", "bone_robot", "bone_spec_index", "bone_mass",
        "bone_com", "bone_inertia", "joint_robot",
        "joint_parent", "joint_child", "joint_anchor", "joint_axis", "joint_lower", "joint_upper")}
    roots = []
    placements = []
    link_total = cell_total = 0
    for r, spec in enumerate(specs):
        if spec.joint_count < 1:
            raise ValueError(f"robot {r} has no joints; eco.sim needs at least one hinge")
        v0, b0 = voxel_offset[-1], bone_offset[-1]
        # Featherstone wants body k to be the child of the articulation's k-th joint: root first,
        # then the children in the (breadth-first) joint order. new_index[spec bone] = layout bone.
        order = np.concatenate([[spec.root_bone], spec.joint_child]).astype(np.int64)
        if sorted(order.tolist()) != list(range(spec.bone_count)):
            raise ValueError(f"robot {r}: the joints do not form a tree over all {spec.bone_count} bones from the root")
        new_index = np.empty(spec.bone_count, np.int64)
        new_index[order] = np.arange(spec.bone_count)
        is_bone = spec.voxel_bone >= 0
        mass = np.where(is_bone, config.bone_density, config.soft_density) * a**3
        pos = spec.voxel_positions
        com = (mass[:, None] * pos).sum(axis=0) / mass.sum()
        # lowest voxel bottom face start_gap above z = 0; centre = a/2 + gap
        shift = np.array([-com[0], -com[1], a / 2 + config.start_gap - pos[:, 2].min()])
        placements.append(RobotPlacement(shift=shift))
        cells, node_cell, neighbour_offset = cell_grid(spec)
        start, neighbour, kind = _links(cells, node_cell, neighbour_offset)
        parts["voxel_robot"].append(np.full(spec.voxel_count, r, np.int32))
        parts["voxel_bone"].append(np.where(is_bone, new_index[np.maximum(spec.voxel_bone, 0)] + b0, -1).astype(np.int32))
        parts["voxel_attached"].append((new_index[nearest_bone(spec)] + b0).astype(np.int32))
        parts["voxel_coords"].append(spec.voxel_coords.astype(np.int32))
        parts["voxel_position"].append(pos + shift)
        parts["voxel_mass"].append(mass)
        parts["link_start"].append((start[:-1] + link_total).astype(np.int64))
        parts["link_packed"].append(((neighbour + v0) * 4 + kind).astype(np.int64))
        link_total += int(start[-1])
        parts["cell_node"].append(np.where(cells >= 0, cells + 2 * v0, cells))  # global node indices
        parts["node_cell"].append(node_cell + cell_total)
        parts["robot_neighbour_offset"].append(neighbour_offset[None, :])
        cell_total += len(cells)
        scale = config.bone_density / spec.bone_density
        parts["bone_robot"].append(np.full(spec.bone_count, r, np.int32))
        parts["bone_spec_index"].append(order.astype(np.int32))
        parts["bone_mass"].append(spec.bone_mass[order] * scale)
        parts["bone_com"].append(spec.bone_com[order] + shift)
        parts["bone_inertia"].append(spec.bone_inertia[order] * scale)
        parts["joint_robot"].append(np.full(spec.joint_count, r, np.int32))
        parts["joint_parent"].append((new_index[spec.joint_parent] + b0).astype(np.int32))
        parts["joint_child"].append((new_index[spec.joint_child] + b0).astype(np.int32))
        parts["joint_anchor"].append(spec.joint_anchor + shift)
        axis = spec.joint_axis / np.linalg.norm(spec.joint_axis, axis=1, keepdims=True)
        parts["joint_axis"].append(axis)
        parts["joint_lower"].append(spec.joint_lower)
        parts["joint_upper"].append(spec.joint_upper)
        roots.append(b0)
        voxel_offset.append(v0 + spec.voxel_count)
        bone_offset.append(b0 + spec.bone_count)
        joint_offset.append(joint_offset[-1] + spec.joint_count)
    cat = {k: np.concatenate(v) for k, v in parts.items()}
    link_start = np.concatenate([cat["link_start"], [link_total]])
    if link_total * 4 >= 2**31 or voxel_offset[-1] * 4 >= 2**31 or cell_total >= 2**31:
        raise ValueError("population too large for int32 packed links")

    # every link (i, j) of the CSR once as a spring (a, b) = (min, max); node i's incident springs
    # follow its CSR row, side 0 when i is the spring's first node
    row = np.repeat(np.arange(voxel_offset[-1], dtype=np.int64), np.diff(link_start))
    neighbour = cat["link_packed"] >> 2
    kind = cat["link_packed"] & 3
    low, high = np.minimum(row, neighbour), np.maximum(row, neighbour)
    keys, first, spring_of_link = np.unique(low * voxel_offset[-1] + high, return_index=True, return_inverse=True)
    spring_a, spring_b, spring_kind = low[first], high[first], kind[first]  # sorted by (a, b): unique keys
    spring_start = np.searchsorted(spring_a, np.arange(voxel_offset[-1] + 1))
    node_link = spring_of_link.reshape(-1) * 2 + (row != low)
    if node_link.size and node_link.max() >= 2**31:
        raise ValueError("population too large for int32 spring incidences")

    # bone nodes sorted by bone (stable: voxel order inside a bone) for the kinematics; the nodes
    # whose forces reach a bone (its own nodes, plus the soft nodes attached to it when tissue
    # damping is on) sorted by that bone and cut into chunks for the wrench reduction
    bone_of = cat["voxel_bone"]
    bone_nodes = np.flatnonzero(bone_of >= 0)
    bone_nodes = bone_nodes[np.argsort(bone_of[bone_nodes], kind="stable")]
    attached = cat["voxel_attached"]
    wrench_nodes = np.arange(voxel_offset[-1]) if config.tissue_damping > 0 else np.flatnonzero(bone_of >= 0)
    wrench_nodes = wrench_nodes[np.argsort(attached[wrench_nodes], kind="stable")]
    bone_count = bone_offset[-1]
    per_bone = np.bincount(attached[wrench_nodes], minlength=bone_count)
    chunk_body, chunk_start, body_chunk_start = [], [], [0]
    cursor = 0
    for b in range(bone_count):
        for s in range(0, int(per_bone[b]), config.wrench_chunk):
            chunk_body.append(b)
            chunk_start.append(cursor + s)
        cursor += int(per_bone[b])
        body_chunk_start.append(len(chunk_body))
    chunk_start.append(cursor)
    group_start, body_group_start = [], [0]
    for b in range(bone_count):
        group_start.extend(range(body_chunk_start[b], body_chunk_start[b + 1], config.wrench_group))
        body_group_start.append(len(group_start))
    group_start.append(body_chunk_start[-1])
    # node chunks per robot for the per-robot reductions
    node_chunk_start, robot_chunk_start = [], [0]
    for r in range(len(specs)):
        node_chunk_start.extend(range(voxel_offset[r], voxel_offset[r + 1], NODE_CHUNK))
        robot_chunk_start.append(len(node_chunk_start))
    node_chunk_start.append(voxel_offset[-1])
    node_local = np.zeros_like(cat["voxel_position"])
    node_local[bone_nodes] = cat["voxel_position"][bone_nodes] - cat["bone_com"][bone_of[bone_nodes]]

    # effective inertia of each hinge: the smaller of half the smaller bone's inertia about the
    # hinge line (parallel axis: u^T I u + m |r_perp|^2) and the free-floating skeleton's exact
    # 1 / (H^-1)_jj at the compiled pose (hinge_inertia.py). The first alone is no lower bound:
    # a free 2-bone chain of 4 x 2 x 2 voxels has 0.31 of it, and its limit spring, capped at
    # I / dt^2 for omega dt <= 1, ran at omega dt 1.8 and returned more energy than it took.
    joint_inertia = np.zeros(len(cat["joint_robot"]))
    for j in range(joint_inertia.shape[0]):
        u = cat["joint_axis"][j]
        about = []
        for b in (cat["joint_parent"][j], cat["joint_child"][j]):
            r = cat["bone_com"][b] - cat["joint_anchor"][j]
            r_perp = r - np.dot(r, u) * u
            about.append(u @ cat["bone_inertia"][b] @ u + cat["bone_mass"][b] * np.dot(r_perp, r_perp))
        joint_inertia[j] = 0.5 * min(about)
    joint_inertia = np.minimum(joint_inertia, skeleton_hinge_inertia(
        np.asarray(bone_offset), np.asarray(joint_offset), np.asarray(roots), cat["bone_mass"], cat["bone_com"],
        cat["bone_inertia"], cat["joint_parent"], cat["joint_child"], cat["joint_anchor"], cat["joint_axis"]))

    i32 = lambda x: np.asarray(x, dtype=np.int32)  # noqa: E731
    return PopulationLayout(
        robot_count=len(specs),
        voxel_offset=i32(voxel_offset),
        bone_offset=i32(bone_offset),
        joint_offset=i32(joint_offset),
        voxel_robot=cat["voxel_robot"],
        voxel_bone=cat["voxel_bone"],
        voxel_coords=cat["voxel_coords"],
        voxel_position=cat["voxel_position"],
        voxel_mass=cat["voxel_mass"],
        link_start=i32(link_start),
        link_packed=i32(cat["link_packed"]),
        cell_node=i32(cat["cell_node"]),
        node_cell=i32(cat["node_cell"]),
        robot_neighbour_offset=i32(cat["robot_neighbour_offset"]),
        spring_a=i32(spring_a),
        spring_b=i32(spring_b),
        spring_kind=i32(spring_kind),
        spring_start=i32(spring_start),
        node_link=i32(node_link),
        bone_robot=cat["bone_robot"],
        bone_spec_index=cat["bone_spec_index"],
        bone_mass=cat["bone_mass"],
        bone_com=cat["bone_com"],
        bone_inertia=cat["bone_inertia"],
        bone_node=i32(bone_nodes),
        voxel_attached=i32(attached),
        wrench_node=i32(wrench_nodes),
        node_local=node_local,
        chunk_body=i32(chunk_body),
        chunk_start=i32(chunk_start),
        body_chunk_start=i32(body_chunk_start),
        group_start=i32(group_start),
        body_group_start=i32(body_group_start),
        node_chunk_start=i32(node_chunk_start),
        robot_chunk_start=i32(robot_chunk_start),
        joint_robot=cat["joint_robot"],
        joint_parent=cat["joint_parent"],
        joint_child=cat["joint_child"],
        joint_anchor=cat["joint_anchor"],
        joint_axis=cat["joint_axis"],
        joint_lower=cat["joint_lower"].astype(np.float64),
        joint_upper=cat["joint_upper"].astype(np.float64),
        joint_inertia=joint_inertia,
        root_bone=i32(roots),
        placements=placements,
    )
