"""Host-side access to the terrain used by the contact kernels."""

from __future__ import annotations

import numpy as np
import warp as wp

from eco.kernels import terrain as terrain_kernels

from .config import SimConfig

TERRAIN_KIND = {"none": 0, "flat": 1, "potholes": 2}


def terrain_distance(points: np.ndarray, config: SimConfig, device: str = "cpu") -> tuple[np.ndarray, np.ndarray]:
    """Signed distance [m] (positive above ground) and unit contact normal of ``config.terrain``
    at ``points`` (shape (N, 3), world frame of a robot) -> shapes (N,), (N, 3).

    ``none`` is treated as flat here (it has no contact at all in the simulator).
    """
    pts = wp.array(np.asarray(points, dtype=np.float32).reshape(-1, 3), dtype=wp.vec3, device=device)
    dist = wp.zeros(pts.shape[0], dtype=float, device=device)
    normal = wp.zeros(pts.shape[0], dtype=wp.vec3, device=device)
    kind = max(TERRAIN_KIND[config.terrain], TERRAIN_KIND["flat"])
    half_cells = int(round(config.pothole_field / 2 / config.pothole_cell))
    wp.launch(terrain_kernels.terrain_query, dim=pts.shape[0], device=device,
              inputs=[pts, kind, config.pothole_cell, config.pothole_depth, half_cells], outputs=[dist, normal])
    return dist.numpy(), normal.numpy()
