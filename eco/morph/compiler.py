"""The compiler: a voxel label grid -> a simulatable ``RobotSpec``, or ``InvalidDesign(reason)``.

Steps (the reference compiler's, without its bugs; thresholds in ``CompilerThresholds``):

1. Keep the largest 6-connected occupied component.
2. Soft shell: bone voxels within ``shell_distance`` of the outside (empty space, *including*
   beyond the grid edge) become soft.
3. Reject when (bone + 1) / (occupied + 1) < ``min_rigid_ratio``.
4. A bone is a 6-connected region of one bone label. Regions under ``min_bone_voxels`` merge into
   the touching bone they share most faces with, or become soft when they touch none.
5. Thin regions (volume / faces shared with other bones < ``min_thickness``) merge into the
   neighbour they share most faces with.
6. While the contact graph (pairs sharing >= ``min_contact_faces`` faces) has a cycle, merge the
   cycle's bones into one.
7. Joints: two bones get a hinge when each has more than ``min_joint_voxels`` voxels within
   ``joint_distance`` of the other; anchor = mean of those contact voxels, axis = their first
   principal component. Joints closer than ``min_joint_spacing`` to a joint with more contact are
   pruned (strongest first, so the result does not depend on iteration order); cycles are broken
   by dropping the least-contact joints (a maximum spanning tree by contact).
8. Valid only if the joints connect every bone into one skeleton with >= ``min_joints`` joints.

The reference's thresholds are in voxels at 64^3; ``CompilerThresholds.for_grid`` scales them
(volumes by s^3, areas by s^2, lengths by s, s = G / 64) with floors that keep them meaningful
on coarse grids.
"""

from __future__ import annotations

import dataclasses
import functools
from collections import deque

import numpy as np
from scipy import ndimage

from eco.morph.spec import (
    BONE_DENSITY,
    EMPTY,
    FIRST_BONE,
    JOINT_LIMIT,
    MAX_BONE_LABELS,
    SOFT,
    SOFT_DENSITY,
    InvalidDesign,
    InvalidReason,
    RobotSpec,
    compute_bone_inertials,
)

_FACE_STRUCTURE = ndimage.generate_binary_structure(3, 1)
_CUBE_STRUCTURE = np.ones((3, 3, 3), dtype=bool)
REFERENCE_GRID = 64


@dataclasses.dataclass(frozen=True)
class CompilerThresholds:
    """Validity thresholds, in voxels of the grid being compiled."""

    shell_distance: float = 2.0
    """Bone voxels with Euclidean distance <= this to the outside become soft [voxels]."""
    min_rigid_ratio: float = 0.2
    """Minimum (bone + 1) / (occupied + 1) after the soft shell."""
    min_bone_voxels: float = 100.0
    """Bone regions with fewer voxels merge into a neighbour or become soft."""
    min_thickness: float = 2.0
    """Bone regions with volume / (faces shared with other bones) under this merge [voxels]."""
    min_contact_faces: float = 5.0
    """Two bones are in contact (for cycle merging) when they share at least this many faces."""
    joint_distance: float = 2.0
    """Contact voxels of a joint lie within this distance of the other bone [voxels]."""
    min_joint_voxels: float = 10.0
    """A hinge needs more than this many contact voxels on each side."""
    min_joint_spacing: float = 4.0
    """Joints closer than this to a stronger joint are pruned [voxels]."""
    min_joints: int = 2
    """A valid skeleton has at least this many joints."""

    @classmethod
    def for_grid(cls, grid: int) -> "CompilerThresholds":
        """The reference thresholds (64^3) scaled to a grid of ``grid`` voxels per side."""
        s = grid / REFERENCE_GRID
        ref = cls()
        return cls(
            # no floor: the reference's shell is 2 cm of tissue (2 voxels of 1 cm); at 16^3 (4 cm
            # voxels) that is half a voxel, which no voxel centre lies within, so bone may touch
            # the ground there (bone contacts hold friction like soft ones: kernels/contact.py).
            # A one-voxel floor would be 4 cm, twice the reference, and cut the generator's valid
            # 16^3 designs from 0.52 to 0.34 (rigid ratio; docs/benchmarks.md): decided against.
            shell_distance=ref.shell_distance * s,
            min_rigid_ratio=ref.min_rigid_ratio,
            min_bone_voxels=max(2.0, ref.min_bone_voxels * s**3),
            min_thickness=ref.min_thickness * s,
            min_contact_faces=max(1.0, ref.min_contact_faces * s**2),
            # floor of 1.5 voxels: on coarse grids thin bones touch only diagonally across soft
            # gaps; the floor keeps 16^3 and 32^3 validity rates near the 64^3 one (docs/benchmarks.md)
            joint_distance=max(1.5, ref.joint_distance * s),
            min_joint_voxels=ref.min_joint_voxels * s**2,
            min_joint_spacing=max(1.0, ref.min_joint_spacing * s),
            min_joints=ref.min_joints,
        )


def check_label_grid(labels: np.ndarray, max_bone_labels: int = MAX_BONE_LABELS) -> np.ndarray:
    """Validate a label grid and return it as uint8; raise ValueError saying what is wrong."""
    arr = np.asarray(labels)
    if arr.ndim != 3 or len(set(arr.shape)) != 1:
        raise ValueError(
            f"a label grid must be a cubic 3-D array of shape (G, G, G), got shape {arr.shape}; "
            "pass one design at a time, e.g. plans[i]"
        )
    if arr.shape[0] < 4:
        raise ValueError(f"a label grid must be at least 4 voxels a side, got {arr.shape[0]}")
    if arr.dtype == np.bool_ or not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(
            f"a label grid must hold integer labels (uint8: 0 empty, 1 soft, 2..{FIRST_BONE + max_bone_labels - 1} bone), "
            f"got dtype {arr.dtype}; decode one-hot or logits with argmax first"
        )
    lo, hi = int(arr.min()), int(arr.max())
    top = FIRST_BONE + max_bone_labels - 1
    if lo < 0 or hi > top:
        raise ValueError(f"labels must lie in 0..{top} (0 empty, 1 soft, 2..{top} bone ids), found values in {lo}..{hi}")
    return arr.astype(np.uint8, copy=False)


@functools.lru_cache(maxsize=16)
def _ball(radius: float) -> np.ndarray:
    """Structuring element of the integer offsets within Euclidean ``radius`` (bool, odd cube)."""
    r = int(np.floor(radius))
    offsets = np.arange(-r, r + 1)
    x, y, z = np.meshgrid(offsets, offsets, offsets, indexing="ij")
    return (x * x + y * y + z * z) <= radius * radius + 1e-9


@functools.lru_cache(maxsize=16)
def _ball_rows(radius: float) -> tuple[int, tuple[tuple[int, int, int], ...]]:
    """The ball of ``radius`` as rows along axis 0: (reach, ((dy, dz, half-width), ...))."""
    ball = _ball(radius)
    reach = ball.shape[0] // 2
    rows = []
    for j in range(ball.shape[1]):
        for k in range(ball.shape[2]):
            row = np.flatnonzero(ball[:, j, k])
            if len(row):
                rows.append((j - reach, k - reach, int(row[-1]) - reach))
    return reach, tuple(rows)


def _ball_morphology(mask: np.ndarray, radius: float, erode: bool) -> np.ndarray:
    """Binary erosion (or dilation) of a 3-D bool mask by the ball ``_ball(radius)``; outside the grid is False.

    The same cells as ``ndimage.binary_erosion`` / ``binary_dilation`` with that structure (border
    value 0), about 5x faster at 64^3: the ball is a union of rows along axis 0, so the result is the
    AND (OR) over its rows of shifted copies of one 1-D erosion (dilation) per row half-width, each
    a few whole-array boolean operations instead of a per-cell loop over the ball.
    """
    reach, rows = _ball_rows(radius)
    n0, n1, n2 = mask.shape
    padded = np.zeros((n0 + 2 * reach, n1 + 2 * reach, n2 + 2 * reach), bool)  # np.pad's result, without its overhead
    padded[reach : reach + n0, reach : reach + n1, reach : reach + n2] = mask
    combine = np.logical_and if erode else np.logical_or
    along_axis0 = {}
    for half in sorted({h for _, _, h in rows}):
        line = padded[reach : reach + n0].copy()
        for dx in range(1, half + 1):
            combine(line, padded[reach + dx : reach + dx + n0], out=line)
            combine(line, padded[reach - dx : reach - dx + n0], out=line)
        along_axis0[half] = line
    out = None
    for dy, dz, half in rows:
        shifted = along_axis0[half][:, reach + dy : reach + dy + n1, reach + dz : reach + dz + n2]
        out = shifted.copy() if out is None else combine(out, shifted, out=out)
    return out


def _bounds(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounding box (lower, upper exclusive) of the True cells of a non-empty 3-D mask, int arrays (3,).

    From the mask's three projections, which is cheaper than listing its cells.
    """
    lower, upper = np.empty(3, np.int64), np.empty(3, np.int64)
    for axis in range(3):
        cells = np.flatnonzero(np.any(mask, axis=tuple(a for a in range(3) if a != axis)))
        lower[axis], upper[axis] = cells[0], cells[-1] + 1
    return lower, upper


def _largest_component(occupied: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The largest face-connected component of a non-empty mask (the first of equal ones in scan
    order), and its bounding box (lower, upper exclusive; int arrays (3,), as ``_bounds`` gives)."""
    # labelled on the mask's bounding box only: the scan order, and so the numbering, is the same
    lower, upper = _bounds(occupied)
    box = tuple(slice(l, h) for l, h in zip(lower, upper))
    components, count = ndimage.label(occupied[box], structure=_FACE_STRUCTURE)
    if count <= 1:
        return occupied, lower, upper
    sizes = np.bincount(components.ravel())
    sizes[0] = 0
    keep = int(np.argmax(sizes))
    largest = np.zeros_like(occupied)
    largest[box] = components == keep
    # the component's own box, from the labelling (no second pass over the mask)
    own = ndimage.find_objects(components, max_label=keep)[keep - 1]
    return largest, lower + [s.start for s in own], lower + [s.stop for s in own]


def _face_contacts(regions: np.ndarray) -> dict[tuple[int, int], int]:
    """Number of shared faces between every pair of different positive region ids (a < b)."""
    counts: dict[tuple[int, int], int] = {}
    for axis in range(3):
        # the cells before and after every face normal to ``axis`` (views: no copy of the grid)
        left = regions[tuple(slice(None, -1) if a == axis else slice(None) for a in range(3))]
        right = regions[tuple(slice(1, None) if a == axis else slice(None) for a in range(3))]
        touching = (left > 0) & (right > 0) & (left != right)
        if not np.any(touching):
            continue
        lo = np.minimum(left[touching], right[touching]).astype(np.int64)
        hi = np.maximum(left[touching], right[touching]).astype(np.int64)
        keys, n = np.unique(lo * 65536 + hi, return_counts=True)
        for key, c in zip(keys.tolist(), n.tolist()):
            pair = (key // 65536, key % 65536)
            counts[pair] = counts.get(pair, 0) + c
    return counts


class _Regions:
    """Bone regions as an int grid (0 = not bone, 1.. = region) with merge bookkeeping.

    ``grid`` has the labels' shape; ``core`` is its view on the bounding box of all bone cells
    (merges and drops only shrink the regions, so every region stays inside it). ``size`` (region:
    cells) and ``contacts`` (``_face_contacts`` of the grid) are counted once and then kept up to
    date by each merge and drop, which change them in closed form: merging s into t adds s's cells
    and faces to t's and removes the faces between them; dropping r removes its faces.
    """

    def __init__(self, labels: np.ndarray):
        self.grid = np.zeros(labels.shape, dtype=np.int32)
        self.label_of: dict[int, int] = {}
        next_id = 1
        # each bone label's components, labelled on that label's bounding box (same scan order)
        boxes = [(label, box) for label, box in enumerate(ndimage.find_objects(labels), start=1) if label >= FIRST_BONE and box]
        if boxes:
            self.core = self.grid[
                tuple(slice(min(b[a].start for _, b in boxes), max(b[a].stop for _, b in boxes)) for a in range(3))
            ]
        else:
            self.core = self.grid[0:0, 0:0, 0:0]
        for bone_label, box in boxes:
            comp, count = ndimage.label(labels[box] == bone_label, structure=_CUBE_STRUCTURE)
            mask = comp > 0
            self.grid[box][mask] = comp[mask] + (next_id - 1)
            for r in range(next_id, next_id + count):
                self.label_of[r] = int(bone_label)
            next_id += count
        counts = np.bincount(self.core.ravel(), minlength=next_id)
        self.size: dict[int, int] = {r: int(counts[r]) for r in self.label_of}
        self.contacts = _face_contacts(self.core)

    def merge(self, source: int, target: int) -> None:
        self.core[self.core == source] = target
        self.label_of.pop(source, None)
        self.size[target] += self.size.pop(source)
        contacts: dict[tuple[int, int], int] = {}
        for (a, b), faces in self.contacts.items():
            if source in (a, b):
                other = b if a == source else a
                if other == target:
                    continue  # the faces between source and target are inside one region now
                a, b = min(other, target), max(other, target)
            contacts[a, b] = contacts.get((a, b), 0) + faces
        self.contacts = contacts

    def drop(self, region: int) -> None:
        self.core[self.core == region] = 0
        self.label_of.pop(region, None)
        self.size.pop(region)
        self.contacts = {pair: faces for pair, faces in self.contacts.items() if region not in pair}


def _neighbour_with_most_faces(region: int, contacts: dict[tuple[int, int], int]) -> int | None:
    best, best_faces = None, 0
    for (a, b), faces in sorted(contacts.items()):
        if region in (a, b):
            other = b if a == region else a
            if faces > best_faces:
                best, best_faces = other, faces
    return best


def _merge_small_and_thin(regions: _Regions, th: CompilerThresholds) -> None:
    # small regions, smallest first; each merge changes sizes and contacts (the regions update them)
    while True:
        sizes = regions.size
        small = sorted((n, r) for r, n in sizes.items() if n < th.min_bone_voxels)
        if not small:
            break
        _, region = small[0]
        target = _neighbour_with_most_faces(region, regions.contacts)
        if target is None:
            regions.drop(region)
        else:
            regions.merge(region, target)
    # thin regions: volume / (faces shared with other bones) < min_thickness
    while True:
        sizes = regions.size
        contacts = regions.contacts
        shared = {r: 0 for r in sizes}
        for (a, b), faces in contacts.items():
            shared[a] += faces
            shared[b] += faces
        thin = sorted(
            (sizes[r] / shared[r], r) for r in sizes if shared[r] > 0 and sizes[r] / shared[r] < th.min_thickness
        )
        if not thin or len(sizes) < 2:
            break
        _, region = thin[0]
        regions.merge(region, _neighbour_with_most_faces(region, contacts))


def _find_cycle(nodes: list[int], edges: list[tuple[int, int]]) -> list[int] | None:
    """Nodes of one cycle in an undirected simple graph, or None (deterministic DFS)."""
    adjacency: dict[int, list[int]] = {n: [] for n in nodes}
    for a, b in edges:
        adjacency[a].append(b)
        adjacency[b].append(a)
    for n in adjacency:
        adjacency[n].sort()
    parent: dict[int, int | None] = {}
    for start in sorted(adjacency):
        if start in parent:
            continue
        parent[start] = None
        stack = [(start, iter(adjacency[start]))]
        while stack:
            node, it = stack[-1]
            advanced = False
            for nxt in it:
                if nxt == parent[node]:
                    continue
                if nxt in parent:
                    # back edge node -> nxt closes a cycle: walk up from node to nxt
                    cycle, cur = [node], node
                    while cur != nxt and parent[cur] is not None:
                        cur = parent[cur]
                        cycle.append(cur)
                    if cur == nxt:
                        return cycle
                    continue
                parent[nxt] = node
                stack.append((nxt, iter(adjacency[nxt])))
                advanced = True
                break
            if not advanced:
                stack.pop()
    return None


def _merge_contact_cycles(regions: _Regions, th: CompilerThresholds) -> None:
    while True:
        contacts = regions.contacts
        edges = [pair for pair, faces in contacts.items() if faces >= th.min_contact_faces]
        cycle = _find_cycle(sorted(regions.size), edges)
        if cycle is None:
            return
        target = min(cycle)
        for region in cycle:
            if region != target:
                regions.merge(region, target)


@dataclasses.dataclass
class _Joint:
    a: int
    b: int
    contact: int
    anchor: np.ndarray  # grid units
    axis: np.ndarray


def _principal_axis(points: np.ndarray) -> np.ndarray:
    """First principal component of points (n, 3), sign fixed so its largest |component| is positive."""
    centred = points - points.mean(axis=0)
    cov = centred.T @ centred
    _, vecs = np.linalg.eigh(cov)
    axis = vecs[:, -1]
    if axis[np.argmax(np.abs(axis))] < 0:
        axis = -axis
    return axis / np.linalg.norm(axis)


def _find_joints(bone_index: np.ndarray, bone_count: int, th: CompilerThresholds) -> list[_Joint]:
    """Candidate hinges between every pair of bones close enough to each other."""
    reach = int(np.ceil(th.joint_distance))
    shape = np.array(bone_index.shape)
    near: list[dict[int, np.ndarray]] = []  # near[b][a] = coords of a's voxels within reach of b
    boxes = ndimage.find_objects(bone_index + 1)  # boxes[b]: bone b's bounding box
    for b in range(bone_count):
        lo = np.maximum([s.start - reach for s in boxes[b]], 0)
        hi = np.minimum([s.stop + reach for s in boxes[b]], shape)
        sl = tuple(slice(l, h) for l, h in zip(lo, hi))
        block = bone_index[sl]
        within = _ball_morphology(block == b, th.joint_distance, erode=False)
        close = within & (block >= 0) & (block != b)
        found = {}
        if np.any(close):
            pts = np.argwhere(close)
            owners = block[close]
            for a in np.unique(owners).tolist():
                found[a] = pts[owners == a] + lo
        near.append(found)
    joints = []
    for a in range(bone_count):
        for b in range(a + 1, bone_count):
            pa, pb = near[b].get(a), near[a].get(b)  # a's voxels near b, b's voxels near a
            if pa is None or pb is None or len(pa) <= th.min_joint_voxels or len(pb) <= th.min_joint_voxels:
                continue
            points = np.concatenate([pa, pb]).astype(np.float64) + 0.5
            joints.append(_Joint(a, b, len(pa) + len(pb), points.mean(axis=0), _principal_axis(points)))
    return joints


def _prune_joints(joints: list[_Joint], bone_count: int, th: CompilerThresholds) -> list[_Joint]:
    """Spacing pruning (strongest first), then a maximum spanning forest by contact."""
    order = sorted(joints, key=lambda j: (-j.contact, j.a, j.b))
    kept: list[_Joint] = []
    for joint in order:
        if all(np.linalg.norm(joint.anchor - k.anchor) >= th.min_joint_spacing for k in kept):
            kept.append(joint)
    root = list(range(bone_count))

    def find(x: int) -> int:
        while root[x] != x:
            root[x] = root[root[x]]
            x = root[x]
        return x

    tree = []
    for joint in kept:  # already strongest first: Kruskal drops the weakest joint of each cycle
        ra, rb = find(joint.a), find(joint.b)
        if ra != rb:
            root[ra] = rb
            tree.append(joint)
    return tree


def peeled_body(grid: np.ndarray, occupied: np.ndarray, th: CompilerThresholds) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steps 1-2 on a label grid whose occupied cells ``occupied`` (``grid != EMPTY``, not all False)
    are given: (occupied, work, origin) on the body's bounding box.

    The returned ``occupied`` (bool) is the largest 6-connected component, ``work`` (uint8) its
    labels with the soft shell peeled (bone within ``shell_distance`` of the outside made soft),
    ``origin`` (3,) the box's lowest corner in ``grid``'s voxels.
    """
    # work on the body's bounding box only (the result is placed back at ``origin``)
    occupied, origin, upper = _largest_component(occupied)
    box = tuple(slice(l, h) for l, h in zip(origin, upper))
    occupied = occupied[box]
    work = np.where(occupied, grid[box], EMPTY).astype(np.uint8)
    # 2. soft shell: a voxel is within d of the outside when the ball of radius d around it
    # holds an empty cell. Pad so that beyond the grid edge counts as outside (the reference's
    # bug skipped bones near the edge).
    if th.shell_distance >= 1.0:
        inner = _ball_morphology(occupied, th.shell_distance, erode=True)
        work[(work >= FIRST_BONE) & ~inner] = SOFT
    return occupied, work, origin


def compile_robot(
    labels: np.ndarray,
    voxel_size: float = 0.01,
    thresholds: CompilerThresholds | None = None,
    soft_density: float = SOFT_DENSITY,
    bone_density: float = BONE_DENSITY,
) -> RobotSpec | InvalidDesign:
    """Compile a label grid (G, G, G) into a ``RobotSpec``, or return ``InvalidDesign``.

    ``labels``: integer grid, 0 empty, 1 soft, 2..9 bone id. ``voxel_size`` [m].
    ``thresholds`` default to ``CompilerThresholds.for_grid(G)``.
    Raises ValueError when the input is not a label grid.
    """
    grid = check_label_grid(labels)
    if voxel_size <= 0:
        raise ValueError(f"voxel_size must be positive [m], got {voxel_size}")
    size = grid.shape[0]
    th = thresholds or CompilerThresholds.for_grid(size)

    occupied = grid != EMPTY
    if not np.any(occupied):
        return InvalidDesign(InvalidReason.EMPTY, "the grid holds no occupied voxel")
    occupied, work, origin = peeled_body(grid, occupied, th)

    # 3. rigid ratio
    bone_voxels = int(np.count_nonzero(work >= FIRST_BONE))
    occupied_voxels = int(np.count_nonzero(occupied))
    ratio = (bone_voxels + 1) / (occupied_voxels + 1)
    if ratio < th.min_rigid_ratio:
        return InvalidDesign(
            InvalidReason.RIGID_RATIO,
            f"(bone + 1) / (occupied + 1) = ({bone_voxels} + 1) / ({occupied_voxels} + 1) = {ratio:.3f} "
            f"< {th.min_rigid_ratio}",
        )

    # 4-6. bone regions: small and thin merges, contact cycles
    regions = _Regions(work)
    _merge_small_and_thin(regions, th)
    _merge_contact_cycles(regions, th)
    region_ids = sorted(regions.size)
    if not region_ids:
        return InvalidDesign(InvalidReason.NO_BONES, "no bone region survived the small/thin bone merging")
    # dropped regions become soft tissue
    work[(work >= FIRST_BONE) & (regions.grid == 0)] = SOFT
    bone_index = np.full(work.shape, -1, dtype=np.int32)
    for index, region in enumerate(region_ids):
        mask = regions.grid == region
        bone_index[mask] = index
        work[mask] = regions.label_of[region]
    bone_count = len(region_ids)

    # 7. joints
    joints = _prune_joints(_find_joints(bone_index, bone_count, th), bone_count, th)
    if len(joints) < th.min_joints:
        return InvalidDesign(
            InvalidReason.TOO_FEW_JOINTS, f"{len(joints)} joint(s) between {bone_count} bone(s); at least {th.min_joints} needed"
        )
    if len(joints) != bone_count - 1:
        return InvalidDesign(
            InvalidReason.DISCONNECTED_SKELETON,
            f"{len(joints)} joints connect {bone_count} bones into {bone_count - len(joints)} skeletons, not one",
        )

    local = np.argwhere(work != EMPTY)
    voxel_labels = work[tuple(local.T)]
    voxel_bone = bone_index[tuple(local.T)]
    coords = (local + origin).astype(np.int32)
    mass, com, inertia = compute_bone_inertials(coords, voxel_bone, bone_count, voxel_size, bone_density)
    root = int(np.argmin(np.linalg.norm(com - (mass[:, None] * com).sum(0) / mass.sum(), axis=1)))

    # 8. orient joints along a breadth-first spanning tree from the root
    adjacency: dict[int, list[_Joint]] = {b: [] for b in range(bone_count)}
    for joint in joints:
        adjacency[joint.a].append(joint)
        adjacency[joint.b].append(joint)
    seen, queue, ordered = {root}, deque([root]), []
    while queue:
        bone = queue.popleft()
        for joint in sorted(adjacency[bone], key=lambda j: (-j.contact, j.a, j.b)):
            other = joint.b if joint.a == bone else joint.a
            if other not in seen:
                seen.add(other)
                queue.append(other)
                ordered.append((bone, other, joint))

    joint_count = len(ordered)
    return RobotSpec(
        grid_size=size,
        voxel_size=float(voxel_size),
        voxel_coords=coords,
        voxel_labels=voxel_labels.astype(np.uint8),
        voxel_bone=voxel_bone.astype(np.int32),
        bone_mass=mass,
        bone_com=com,
        bone_inertia=inertia,
        joint_parent=np.array([p for p, _, _ in ordered], dtype=np.int32),
        joint_child=np.array([c for _, c, _ in ordered], dtype=np.int32),
        joint_anchor=np.array([(j.anchor + origin) * voxel_size for _, _, j in ordered]).reshape(joint_count, 3),
        joint_axis=np.array([j.axis for _, _, j in ordered]).reshape(joint_count, 3),
        joint_lower=np.full(joint_count, -JOINT_LIMIT),
        joint_upper=np.full(joint_count, JOINT_LIMIT),
        joint_contact=np.array([j.contact for _, _, j in ordered], dtype=np.int32),
        root_bone=root,
        soft_density=float(soft_density),
        bone_density=float(bone_density),
    )
