"""Physics: a population of endoskeletal soft robots in one Newton model with our Warp lattice kernels."""

from eco.sim.config import SimConfig
from eco.sim.simulation import Layout, Observations, Simulation, build_simulation

__all__ = ["Layout", "Observations", "SimConfig", "Simulation", "build_simulation"]
