"""The compiled robot: what the compiler hands to the simulator (numpy only).

A ``RobotSpec`` is a cleaned voxel body with one rigid body per bone and a tree of revolute
joints. All lengths are in metres in the *grid frame*: voxel (i, j, k) has its centre at
``(i + 0.5, j + 0.5, k + 0.5) * voxel_size``, z is up. The simulator places the robot in its
world; the spec itself never moves.
"""

from __future__ import annotations

import dataclasses
import enum
from pathlib import Path

import numpy as np

#: Label of empty voxels in a label grid.
EMPTY = 0
#: Label of soft-tissue voxels.
SOFT = 1
#: First bone label; bone ids are ``FIRST_BONE .. FIRST_BONE + max_bone_labels - 1``.
FIRST_BONE = 2
#: The reference's number of bone labels K (one-hot channels K + 2 = 10).
MAX_BONE_LABELS = 8

#: Densities [kg/m^3] of the reference material.
SOFT_DENSITY = 800.0
BONE_DENSITY = 1500.0
#: Hinge limits [rad].
JOINT_LIMIT = 1.5
#: Edge of the design cube [m] when a config leaves the voxel size unset: a G^3 design then has
#: voxels of ``DESIGN_EXTENT / G`` (1 cm at 64^3, 4 cm at 16^3), so a body has the same size at
#: every grid.
DESIGN_EXTENT = 0.64


def design_voxel_size(grid: int) -> float:
    """The voxel edge [m] of a ``grid``^3 design whose config leaves it unset: ``DESIGN_EXTENT / grid``.
    The one place this rule is written; run and pretraining configs resolve their ``voxel_size``
    with it, and readers of run directories that lack the value fall back to it."""
    return DESIGN_EXTENT / grid


class InvalidReason(str, enum.Enum):
    """Which validity rule of the compiler rejected a design (machine readable)."""

    EMPTY = "empty"
    """The grid holds no occupied voxel."""
    RIGID_RATIO = "rigid_ratio"
    """(bone voxels + 1) / (occupied voxels + 1) is under the minimum (0.2) after the soft shell."""
    NO_BONES = "no_bones"
    """No bone region survives small/thin bone merging."""
    TOO_FEW_JOINTS = "too_few_joints"
    """The skeleton has fewer joints than required (2)."""
    DISCONNECTED_SKELETON = "disconnected_skeleton"
    """The joints do not connect all bones into one skeleton."""


@dataclasses.dataclass(frozen=True)
class InvalidDesign:
    """A design the compiler rejected.

    ``reason`` is the rule that failed; ``detail`` a sentence with the numbers behind it.
    ``bool(InvalidDesign(...))`` is False so that ``if spec:`` reads naturally.
    """

    reason: InvalidReason
    detail: str = ""

    def __bool__(self) -> bool:
        return False


@dataclasses.dataclass(frozen=True, eq=False)
class RobotSpec:
    """A valid robot: cleaned voxels, bones as rigid bodies, a tree of revolute joints.

    Shapes: N voxels, B bones, J = joints (J = B - 1, a tree rooted at ``root_bone``).
    """

    grid_size: int
    """G: the label grid was (G, G, G)."""
    voxel_size: float
    """Edge length of one voxel [m]."""
    voxel_coords: np.ndarray
    """Integer grid index of each kept voxel, shape (N, 3), int32, in lexicographic order."""
    voxel_labels: np.ndarray
    """Label of each kept voxel after cleaning, shape (N,), uint8: 1 soft, >= 2 bone label."""
    voxel_bone: np.ndarray
    """Bone index of each voxel, shape (N,), int32: -1 for soft tissue, else 0..B-1."""
    bone_mass: np.ndarray
    """Mass of each bone's voxels [kg], shape (B,)."""
    bone_com: np.ndarray
    """Centre of mass of each bone [m], grid frame, shape (B, 3)."""
    bone_inertia: np.ndarray
    """Inertia tensor of each bone about its COM [kg m^2], grid axes, shape (B, 3, 3)."""
    joint_parent: np.ndarray
    """Parent bone of each joint (closer to the root), shape (J,), int32."""
    joint_child: np.ndarray
    """Child bone of each joint, shape (J,), int32. Joints are ordered breadth-first from the root."""
    joint_anchor: np.ndarray
    """Hinge anchor [m], grid frame, shape (J, 3): the mean of the two bones' contact voxels."""
    joint_axis: np.ndarray
    """Unit hinge axis, shape (J, 3): first principal component of the contact voxels."""
    joint_lower: np.ndarray
    """Lower angle limit [rad], shape (J,)."""
    joint_upper: np.ndarray
    """Upper angle limit [rad], shape (J,)."""
    joint_contact: np.ndarray
    """Number of contact voxels that defined each joint, shape (J,), int32."""
    root_bone: int
    """The bone nearest the skeleton's centre of mass; the root of the joint tree."""
    soft_density: float = SOFT_DENSITY
    """Density of soft tissue [kg/m^3]."""
    bone_density: float = BONE_DENSITY
    """Density of bone [kg/m^3]."""

    # ---- derived quantities -------------------------------------------------------------
    @property
    def voxel_count(self) -> int:
        return int(self.voxel_coords.shape[0])

    @property
    def bone_count(self) -> int:
        return int(self.bone_mass.shape[0])

    @property
    def joint_count(self) -> int:
        return int(self.joint_parent.shape[0])

    @property
    def voxel_positions(self) -> np.ndarray:
        """Voxel centres [m], grid frame, shape (N, 3), float64."""
        return (self.voxel_coords.astype(np.float64) + 0.5) * self.voxel_size

    @property
    def voxel_mass(self) -> np.ndarray:
        """Mass of each voxel [kg], shape (N,)."""
        volume = self.voxel_size**3
        return np.where(self.voxel_bone >= 0, self.bone_density, self.soft_density) * volume

    @property
    def total_mass(self) -> float:
        """Mass of the whole body, soft and bone [kg]."""
        return float(self.voxel_mass.sum())

    def label_grid(self) -> np.ndarray:
        """The cleaned label grid, shape (G, G, G), uint8."""
        grid = np.zeros((self.grid_size,) * 3, dtype=np.uint8)
        i, j, k = self.voxel_coords.T
        grid[i, j, k] = self.voxel_labels
        return grid

    def bone_grid(self) -> np.ndarray:
        """Bone index per grid cell, shape (G, G, G), int32: -1 where not bone."""
        grid = np.full((self.grid_size,) * 3, -1, dtype=np.int32)
        i, j, k = self.voxel_coords.T
        grid[i, j, k] = self.voxel_bone
        return grid

    # ---- persistence --------------------------------------------------------------------
    def to_arrays(self) -> dict[str, np.ndarray]:
        """All fields as numpy arrays (scalars as 0-d arrays), for ``np.savez``."""
        return {f.name: np.asarray(getattr(self, f.name)) for f in dataclasses.fields(self)}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> "RobotSpec":
        """Inverse of ``to_arrays``."""
        names = [f.name for f in dataclasses.fields(cls)]
        missing = [n for n in names if n not in arrays]
        if missing:
            raise ValueError(f"robot spec arrays lack the fields {missing}; was this file written by RobotSpec.save?")
        kwargs = {}
        for f in dataclasses.fields(cls):
            value = np.asarray(arrays[f.name])
            if f.name in ("grid_size", "root_bone"):
                kwargs[f.name] = int(value)
            elif f.name in ("voxel_size", "soft_density", "bone_density"):
                kwargs[f.name] = float(value)
            else:
                kwargs[f.name] = value.copy()
        return cls(**kwargs)

    def save(self, path: str | Path) -> None:
        """Write the spec to a compressed ``.npz`` file."""
        np.savez_compressed(path, **self.to_arrays())

    @classmethod
    def load(cls, path: str | Path) -> "RobotSpec":
        """Read a spec written by ``save``."""
        with np.load(path, allow_pickle=False) as data:  # numeric arrays only: nothing unpickled
            return cls.from_arrays({k: data[k] for k in data.files})


def compute_bone_inertials(
    voxel_coords: np.ndarray, voxel_bone: np.ndarray, bone_count: int, voxel_size: float, density: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mass [kg], COM [m] and inertia about the COM [kg m^2] of each bone from its voxels.

    Each voxel is a solid cube of edge ``a = voxel_size``: its own inertia ``m a^2 / 6 * I`` is
    added to the point-mass term ``m (|r|^2 I - r r^T)`` (parallel axis theorem), so a bone made of
    an n x n x n block has exactly the solid cube inertia ``M (n a)^2 / 6``.

    Returns arrays of shape (B,), (B, 3), (B, 3, 3).
    """
    a = float(voxel_size)
    voxel_mass = density * a**3
    is_bone = voxel_bone >= 0
    bone = voxel_bone[is_bone]
    pos = (voxel_coords[is_bone].astype(np.float64) + 0.5) * a
    counts = np.bincount(bone, minlength=bone_count).astype(np.float64)
    if np.any(counts == 0):
        raise ValueError(f"bones {np.flatnonzero(counts == 0).tolist()} own no voxels")
    mass = counts * voxel_mass
    com = np.stack([np.bincount(bone, weights=pos[:, d], minlength=bone_count) for d in range(3)], axis=1)
    com /= counts[:, None]
    r = pos - com[bone]
    inertia = np.zeros((bone_count, 3, 3))
    r2 = (r * r).sum(axis=1)
    for p in range(3):
        for q in range(3):
            term = -r[:, p] * r[:, q]
            if p == q:
                term = term + r2
            inertia[:, p, q] = np.bincount(bone, weights=term * voxel_mass, minlength=bone_count)
    inertia += (mass * a * a / 6.0)[:, None, None] * np.eye(3)[None]
    return mass, com, inertia
