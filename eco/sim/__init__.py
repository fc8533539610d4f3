"""Physics: a population of endoskeletal soft robots in one Newton model with our Warp lattice kernels.

Usage::

    from eco.sim import SimConfig, build_simulation
    sim = build_simulation(specs, SimConfig(terrain="flat"), device="cuda")
    for _ in range(100):                 # 10 s at 10 Hz
        sim.actions.copy_(targets)       # (J,) hinge target angles [rad], or sim.step(targets)
        sim.step()                       # one control period, one graph launch
        obs = sim.obs                    # torch views of the Warp buffers (zero copy)

Parts, split the way Newton splits its solvers (``Simulation`` is their driver: it owns them, the
captured graphs and the torch views, each under one name): ``sim.model`` (``SimModel``,
``model.py``: fixed data from the specs, the voxel size theirs; Newton's model at
``sim.model.newton``), ``sim.states`` (two ``SimState``, ``state.py``: nodes, bones, and the
contact history and robot health they share), ``sim.control`` (``SimControl``: the hinge
targets), ``sim.solver`` (``SimSolver.step(state_in, state_out, control, dt)``, ``solver.py``:
one substep) and ``sim.period_end`` (``PeriodEnd``, ``period.py``: fault checks and observations
at a period's end). ``sim.substep(k)`` and ``sim.end_period()`` launch the parts of a period one
at a time (what the graphs replay).

Layout (flat over the population, no padding; ``sim.layout``, int64 index vectors):
R robots, V voxels, B bones, J hinges. Robot r owns voxels ``voxel_offset[r]:voxel_offset[r+1]``
(in its spec's voxel order), bones ``bone_offset[r]:bone_offset[r+1]`` (root first, then the child
of each joint in joint order; ``bone_spec_index`` maps to the spec's bone index) and hinges
``joint_offset[r]:joint_offset[r+1]`` (spec joint order). ``voxel_robot`` (V,), ``voxel_bone``
(V,; -1 soft), ``voxel_coords`` (V, 3), ``bone_robot`` (B,), ``joint_robot`` (J,), ``joint_parent``
/ ``joint_child`` (J,; global bone indices: the skeleton graph's edges), ``root_bone`` (R,).

Observations (``sim.obs``, float32 unless noted, world frame, SI units):
``voxel_position`` / ``voxel_velocity`` (V, 3), ``voxel_strain`` (V,); ``bone_pose`` (B, 7) =
``bone_com`` (B, 3) + ``bone_orientation`` (B, 4, xyzw), ``bone_twist`` (B, 6) =
``bone_linear_velocity`` + ``bone_angular_velocity`` (B, 3 each), ``bone_mass`` (B,);
``joint_angle`` (J,), ``joint_anchor`` / ``joint_axis`` (J, 3), ``joint_lower`` / ``joint_upper``
(J,); ``robot_com`` (R, 3), ``robot_low_fraction`` (R,), ``robot_frozen`` (R, int32).
"""


import importlib

from eco.sim.config import SimConfig, control_steps

_LAZY = {"Layout": "eco.sim.simulation", "Observations": "eco.sim.simulation", "Simulation": "eco.sim.simulation",
         "build_simulation": "eco.sim.simulation", "terrain_distance": "eco.sim.terrain", "SimModel": "eco.sim.model",
         "SimSolver": "eco.sim.solver", "SimControl": "eco.sim.state", "SimState": "eco.sim.state"}
"""Names imported on first use (PEP 562): reading a config (``SimConfig``) does not import Warp and
Newton, so a command that only checks or shows a config, or refuses one, starts in a fraction of the time."""

__all__ = ["Layout", "Observations", "SimConfig", "SimControl", "SimModel", "SimSolver", "SimState", "Simulation",
           "build_simulation", "control_steps", "terrain_distance"]


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'eco.sim' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
