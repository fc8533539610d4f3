"""Host-side access to the terrain and contact constants used by the contact kernels.

``terrain_params`` and ``contact_params`` are the one place where a ``SimConfig`` becomes the
kernels' ``TerrainParams`` / ``ContactParams`` structs (the simulator, the energy audit and the
terrain queries all use them).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from eco.kernels import contact as contact_kernels
from eco.kernels import terrain as terrain_kernels

from .config import SimConfig

TERRAIN_KIND = {"none": 0, "flat": 1, "potholes": 2}


def terrain_params(config: SimConfig, treat_none_as_flat: bool = False) -> terrain_kernels.TerrainParams:
    """The ``TerrainParams`` struct of ``config.terrain`` (kind, pothole cell [m], depth [m],
    cells from the field's centre to its edge); ``treat_none_as_flat`` for distance queries."""
    params = terrain_kernels.TerrainParams()
    kind = TERRAIN_KIND[config.terrain]
    params.kind = max(kind, TERRAIN_KIND["flat"]) if treat_none_as_flat else kind
    params.cell = config.pothole_cell
    params.depth = config.pothole_depth
    params.half_cells = int(round(config.pothole_field / 2 / config.pothole_cell))
    return params


def contact_radius(voxel_size: float) -> float:
    """Contact radius of a lattice node [m]: half the voxel edge ``voxel_size`` [m]."""
    return 0.5 * voxel_size


def contact_params(config: SimConfig) -> contact_kernels.ContactParams:
    """The ``ContactParams`` struct of ``config`` (its ``voxel_size`` the specs', as in
    ``SimModel.config``): terrain, node radius [m], penalty stiffness [N/m], damping ratio and
    friction coefficients [-]."""
    params = contact_kernels.ContactParams()
    params.terrain = terrain_params(config)
    params.radius = contact_radius(config.voxel_size)
    params.stiffness = config.contact_stiffness()
    params.damping_ratio = config.contact_damping_ratio
    params.static_friction = config.static_friction
    params.dynamic_friction = config.dynamic_friction
    return params


def terrain_distance(points: np.ndarray, config: SimConfig, device: str = "cpu") -> tuple[np.ndarray, np.ndarray]:
    """Signed distance [m] (positive above ground) and unit contact normal of ``config.terrain``
    at ``points`` (shape (N, 3), world frame of a robot) -> shapes (N,), (N, 3).

    ``none`` is treated as flat here (it has no contact at all in the simulator).
    """
    pts = wp.array(np.asarray(points, dtype=np.float32).reshape(-1, 3), dtype=wp.vec3, device=device)
    dist = wp.zeros(pts.shape[0], dtype=float, device=device)
    normal = wp.zeros(pts.shape[0], dtype=wp.vec3, device=device)
    wp.launch(terrain_kernels.terrain_query, dim=pts.shape[0], device=device,
              inputs=[pts, terrain_params(config, treat_none_as_flat=True)], outputs=[dist, normal])
    return dist.numpy(), normal.numpy()
