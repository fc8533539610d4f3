"""Morphological metrics of the paper ("Morphological metrics", Sect. 3.3).

Both use the bones only: ``x_i`` the COM of bone i, ``m_i`` its mass.

- root segment: ``argmin_i || x_i - sum_i m_i x_i / sum_i m_i ||``;
- effective limb count: each neighbour of the root in the (cycle-free) skeleton spans a branch
  of total mass ``M_j``; ``q_j = M_j / (M_nr + eps)`` with ``M_nr = sum_j M_j``;
  ``N_eff = 1 / (sum_j q_j^2 + eps)``;
- mass-bias-vector magnitude: ``v = (1/M) sum_i m_i (x_i - x_root)``, in voxel units (the
  paper's form: its 2.22 for Demo 1 is in voxels of its 64^3 grid of 1 cm voxels, i.e. 2.22 cm).

Voxel units do not compare across grids (a voxel is 1 cm at 64^3 and 4 cm at 16^3 when the body
keeps its size), so the bias is also given in metres (``mass_bias_metres``) and as a fraction of
the body's size, its largest bounding-box edge (``mass_bias_fraction``), which also compares
bodies of different sizes.
"""

from __future__ import annotations

import numpy as np

from eco.morph.spec import RobotSpec

#: The small constant of the paper's branch fractions and N_eff.
EPSILON = 1e-8


def root_bone(spec: RobotSpec) -> int:
    """Index of the bone whose COM is nearest the mass-weighted mean of all bone COMs."""
    mass, com = spec.bone_mass, spec.bone_com
    centre = (mass[:, None] * com).sum(axis=0) / mass.sum()
    return int(np.argmin(np.linalg.norm(com - centre, axis=1)))


def _branch_masses(spec: RobotSpec, root: int) -> np.ndarray:
    """Total bone mass of each subtree hanging off ``root``, shape (branches,)."""
    neighbours: dict[int, list[int]] = {b: [] for b in range(spec.bone_count)}
    for parent, child in zip(spec.joint_parent.tolist(), spec.joint_child.tolist()):
        neighbours[parent].append(child)
        neighbours[child].append(parent)
    masses = []
    for start in sorted(neighbours[root]):
        seen, stack, total = {root, start}, [start], 0.0
        while stack:
            bone = stack.pop()
            total += float(spec.bone_mass[bone])
            for nxt in neighbours[bone]:
                if nxt not in seen:
                    seen.add(nxt)
                    stack.append(nxt)
        masses.append(total)
    return np.asarray(masses)


def effective_limb_count(spec: RobotSpec) -> float:
    """N_eff = 1 / (sum_j q_j^2 + eps): ~1 when one branch dominates, = n for n equal branches."""
    branch = _branch_masses(spec, root_bone(spec))
    q = branch / (branch.sum() + EPSILON)
    return float(1.0 / (np.sum(q * q) + EPSILON))


def mass_bias_vector(spec: RobotSpec) -> np.ndarray:
    """v = (1/M) sum_i m_i (x_i - x_root) [voxels], shape (3,)."""
    mass, com = spec.bone_mass, spec.bone_com
    root = root_bone(spec)
    v = (mass[:, None] * (com - com[root])).sum(axis=0) / mass.sum()
    return v / spec.voxel_size


def mass_bias_magnitude(spec: RobotSpec) -> float:
    """||v||_2 of the mass-bias vector, in voxel units."""
    return float(np.linalg.norm(mass_bias_vector(spec)))


def body_size(spec: RobotSpec) -> float:
    """The body's largest bounding-box edge over its voxels (bone and soft) [m]."""
    coords = spec.voxel_coords
    return float((coords.max(axis=0) - coords.min(axis=0) + 1).max() * spec.voxel_size)


def mass_bias_metres(spec: RobotSpec) -> float:
    """||v||_2 in metres (comparable across grids): the voxel form times the voxel size."""
    return mass_bias_magnitude(spec) * float(spec.voxel_size)


def mass_bias_fraction(spec: RobotSpec) -> float:
    """||v||_2 as a fraction of ``body_size`` [-] (comparable across grids and body sizes)."""
    return mass_bias_metres(spec) / body_size(spec)
