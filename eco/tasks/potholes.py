"""Potholes: Flat Ground's reward and fitness over a checkerboard of 0.1 m cells alternating 0 and
-0.1 m (``SimConfig.terrain = "potholes"``), with 10 N m motors (the reference's)."""

from __future__ import annotations

from eco.tasks.base import register
from eco.tasks.flat import Flat


class Potholes(Flat):
    """Potholes (see the module docstring)."""

    name = "potholes"
    title = "Potholes"
    terrain = "potholes"
    torque_limit = 10.0


POTHOLES = register(Potholes())
