"""The batched simulator: a thin driver over the model, states, control and solver (``model.py``,
``state.py``, ``solver.py``, ``period.py``), split the way Newton splits its solvers.

- ``SimModel``: fixed data built from the specs (layout, masses, springs, gains, contact
  constants, the Newton model of the bones; the voxel size from the specs),
- ``SimState`` x 2: the double-buffered time levels (node positions and velocities, bone states)
  and the history they share, updated in place: the contact history (``ContactState``) and the
  robots' health (``RobotHealth``: faults, frozen robots, last healthy states),
- ``SimControl``: the hinge target angles,
- ``SimSolver.step(state_in, state_out, control, dt)``: one substep (lattice kernels, bone
  coupling, PD, Featherstone, momentum projection, frozen robots held); it reads only its
  arguments and the model,
- ``PeriodEnd``: the end-of-period fault checks and observation buffers.

``Simulation`` owns those (``model``, ``states``, ``control``, ``solver``, ``period_end``), the
captured graphs (``graph``: a block of substeps, ``end_graph``: the end of a period) and the
torch views (``obs``, ``actions``, ``layout``); ``step`` advances one control period,
``substep`` / ``end_period`` launch the parts of one directly (the energy audit's and tests'
hook). At the end of a period the observation buffers are refreshed, robots with non-finite or
exploded states are flagged and frozen (restored to the last healthy state of the previous
period).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import torch
import warp as wp

from eco.morph.spec import RobotSpec

from .config import SimConfig
from .model import SimModel
from .period import PeriodEnd
from .solver import SimSolver
from .state import SimControl, SimState


@dataclasses.dataclass(frozen=True)
class Layout:
    """Index vectors of the flat population (torch, int64, on the simulation device).

    R robots, V voxels, B bones, J hinges. ``*_offset`` have shape (R+1,): robot r owns rows
    ``offset[r]:offset[r+1]`` of the matching per-voxel/bone/joint tensors.
    """

    robot_count: int
    voxel_offset: torch.Tensor
    """(R+1,) first voxel of each robot."""
    bone_offset: torch.Tensor
    """(R+1,) first bone of each robot."""
    joint_offset: torch.Tensor
    """(R+1,) first hinge of each robot."""
    voxel_robot: torch.Tensor
    """(V,) robot of each voxel."""
    voxel_bone: torch.Tensor
    """(V,) global bone index of each voxel, -1 for soft tissue."""
    voxel_coords: torch.Tensor
    """(V, 3) integer grid index of each voxel in its robot's grid."""
    bone_robot: torch.Tensor
    """(B,) robot of each bone."""
    bone_spec_index: torch.Tensor
    """(B,) index of each bone in its robot's ``RobotSpec`` (the layout puts the root first, then
    the child of each joint in joint order: Featherstone's body order)."""
    joint_robot: torch.Tensor
    """(J,) robot of each hinge."""
    joint_parent: torch.Tensor
    """(J,) global parent bone of each hinge (graph edge source)."""
    joint_child: torch.Tensor
    """(J,) global child bone of each hinge (graph edge target)."""
    root_bone: torch.Tensor
    """(R,) global index of each robot's root bone."""


@dataclasses.dataclass(frozen=True)
class Observations:
    """Torch views (zero copy) of the simulator's Warp buffers, refreshed after every control
    period. World frame, SI units; every robot's world has its origin at its start position.
    Treat them as read-only (``robot_frozen`` excepted: clear it only through ``reset``).
    """

    voxel_position: torch.Tensor
    """(V, 3) float32 voxel centre [m]."""
    voxel_velocity: torch.Tensor
    """(V, 3) float32 voxel velocity [m/s]."""
    voxel_strain: torch.Tensor
    """(V,) float32 mean |engineering strain| of the voxel's lattice links [-]."""
    bone_pose: torch.Tensor
    """(B, 7) float32 Newton ``body_q``: COM position [m] (0:3) and orientation quaternion xyzw (3:7)."""
    bone_com: torch.Tensor
    """(B, 3) view of ``bone_pose[:, 0:3]`` [m]."""
    bone_orientation: torch.Tensor
    """(B, 4) view of ``bone_pose[:, 3:7]``, quaternion xyzw."""
    bone_twist: torch.Tensor
    """(B, 6) float32 Newton ``body_qd``: COM linear velocity [m/s] (0:3), angular velocity [rad/s] (3:6)."""
    bone_linear_velocity: torch.Tensor
    """(B, 3) view of ``bone_twist[:, 0:3]`` [m/s]."""
    bone_angular_velocity: torch.Tensor
    """(B, 3) view of ``bone_twist[:, 3:6]`` [rad/s]."""
    bone_mass: torch.Tensor
    """(B,) float32 [kg]."""
    joint_angle: torch.Tensor
    """(J,) float32 hinge angle [rad] (0 at the compiled pose)."""
    joint_anchor: torch.Tensor
    """(J, 3) float32 hinge anchor in the world [m]."""
    joint_axis: torch.Tensor
    """(J, 3) float32 unit hinge axis in the world (rotating with the parent bone)."""
    joint_lower: torch.Tensor
    """(J,) float32 lower limit [rad]."""
    joint_upper: torch.Tensor
    """(J,) float32 upper limit [rad]."""
    robot_com: torch.Tensor
    """(R, 3) float32 mass-weighted centre of mass of all voxels [m]."""
    robot_low_fraction: torch.Tensor
    """(R,) float32 fraction of voxels whose centre is below ``SimConfig.low_height``."""
    robot_frozen: torch.Tensor
    """(R,) int32: 1 once the robot was found non-finite or exploded; it no longer moves."""


class Simulation:
    """A population of endoskeletal soft robots on one device: the driver of its parts (build
    with ``build_simulation``), as a Newton example drives its model, states, control and solver.

    ``actions`` is a (J,) float32 torch view of the hinge target angles [rad] (``control.target``):
    write into it in place (or pass ``step(actions)``); each ``step()`` advances one control
    period with them. ``obs`` holds the observations (torch views), ``layout`` the index vectors.

    Parts (each under one name): ``model`` (``SimModel``: the fixed data, Newton's model at
    ``model.newton``, the numpy layout at ``model.layout``, the resolved config, dt and substeps),
    ``states`` (the two ``SimState`` of the double buffer; ``states[0]`` holds the state at every
    period's end, and both share one contact history and robot health), ``control``
    (``SimControl``), ``solver`` (``SimSolver``: one substep), ``period_end`` (``PeriodEnd``:
    fault checks and the observation buffers), ``graph`` / ``end_graph`` (the captured launches).
    """

    def __init__(self, specs: list[RobotSpec], config: SimConfig, device: str | None = None, capture: bool = True):
        t0 = time.perf_counter()
        self.model = m = SimModel(specs, config, device)
        """The fixed data of the population (``SimModel``)."""
        self.solver = SimSolver(m)
        """Advances ``states[k % 2]`` into ``states[1 - k % 2]`` by one substep (``SimSolver``)."""
        first = SimState(m)
        self.states: tuple[SimState, SimState] = (first, SimState(m, share_history_with=first))
        """The double buffer: substep k reads ``states[k % 2]`` and writes the other; a period has
        an even number of substeps, so every period starts and ends in ``states[0]``."""
        self.control = SimControl(m)
        """The hinge target angles of the current period (``SimControl``)."""
        self.period_end = PeriodEnd(m)
        """The end-of-period fault checks and observation buffers (``PeriodEnd``)."""
        self._make_torch_views()
        self.sim_time = 0.0
        """Simulated time since the last ``reset`` [s]."""
        # A period is ``substeps / capture_substeps`` repeats of the same block of substeps (the
        # double buffers and Featherstone's mass-matrix rebuilds both return to their phase after
        # lcm(2, interval) substeps; ``substeps_per_period`` is a multiple of it), then the
        # end-of-period kernels. Capturing one block and the end once, instead of the whole
        # period, records the same launches in the same order (bit-identical replay) at a
        # fraction of the capture cost, which is paid at every build (once per generation).
        if m.substeps % m.capture_substeps:
            raise RuntimeError(f"{m.substeps} substeps per period is not a multiple of {m.capture_substeps}")
        self.graph = None
        """The captured block of ``model.capture_substeps`` substeps (None: launched directly)."""
        self.end_graph = None
        """The captured end-of-period kernels (fault checks, observations)."""
        self.capture_error: str | None = None
        """Why graph capture failed (None when it worked or was not requested)."""
        # one block and the end of a period uncaptured: loads every kernel and lets the solver
        # allocate its buffers
        self._launch_block()
        self.end_period()
        self.reset()
        if capture:
            try:
                with wp.ScopedCapture(device=m.device) as cap:
                    self._launch_block()
                with wp.ScopedCapture(device=m.device) as end:
                    self.end_period()
                self.graph, self.end_graph = cap.graph, end.graph
            except Exception as err:  # pragma: no cover - depends on the Warp build
                self.graph = self.end_graph = None
                self.capture_error = repr(err)
            self.reset()
        wp.synchronize_device(m.device)
        self.build_seconds = time.perf_counter() - t0
        """Wall time of the build, graph capture included [s]."""

    def _make_torch_views(self) -> None:
        """Torch views (zero copy) of the observation buffers and the action buffer.

        Without a torch build that sees the device (CPU-only torch on a GPU machine) ``obs`` and
        ``actions`` are None and ``layout`` lives on the CPU; ``step`` then takes numpy or Warp
        actions and the Warp buffers (``states``, ``period_end``) are the outputs.
        """
        lay = self.model.layout
        if self.model.device.is_cuda and not torch.cuda.is_available():
            self.obs = None
            self.actions = None
            tdev = torch.device("cpu")
        else:
            self._make_observations()
            tdev = self.actions.device
        i64 = lambda x: torch.as_tensor(np.asarray(x, dtype=np.int64), device=tdev)  # noqa: E731
        self.layout = Layout(
            robot_count=self.model.robot_count,
            voxel_offset=i64(lay.voxel_offset),
            bone_offset=i64(lay.bone_offset),
            joint_offset=i64(lay.joint_offset),
            voxel_robot=i64(lay.voxel_robot),
            voxel_bone=i64(lay.voxel_bone),
            voxel_coords=i64(lay.voxel_coords),
            bone_robot=i64(lay.bone_robot),
            bone_spec_index=i64(lay.bone_spec_index),
            joint_robot=i64(lay.joint_robot),
            joint_parent=i64(lay.joint_parent),
            joint_child=i64(lay.joint_child),
            root_bone=i64(lay.root_bone),
        )
        """Index vectors of the flat population (torch, int64)."""

    def _make_observations(self) -> None:
        t, m, end, s0 = wp.to_torch, self.model, self.period_end, self.states[0]
        pose, twist = t(s0.body.body_q), t(s0.body.body_qd)
        self.obs = Observations(
            voxel_position=t(s0.x),
            voxel_velocity=t(s0.v),
            voxel_strain=t(end.voxel_strain),
            bone_pose=pose,
            bone_com=pose[:, 0:3],
            bone_orientation=pose[:, 3:7],
            bone_twist=twist,
            bone_linear_velocity=twist[:, 0:3],
            bone_angular_velocity=twist[:, 3:6],
            bone_mass=t(m.newton.body_mass),
            joint_angle=t(end.joint_angle),
            joint_anchor=t(end.joint_anchor),
            joint_axis=t(end.joint_axis),
            joint_lower=t(m.joint_lower),
            joint_upper=t(m.joint_upper),
            robot_com=t(end.robot_com),
            robot_low_fraction=t(end.robot_low_fraction),
            robot_frozen=t(s0.health.frozen),
        )
        """The observations (torch views of ``states[0]`` and ``period_end``'s buffers)."""
        self.actions = t(self.control.target)
        """(J,) float32 torch view of ``control.target`` [rad]."""

    # ---- stepping -----------------------------------------------------------------------
    def substep(self, k: int) -> None:
        """Substep ``k`` of a period, launched directly: ``solver.step`` from ``states[k % 2]``
        into ``states[1 - k % 2]`` with ``control``, dt ``model.dt`` [s]. The graphs replay these
        launches; the energy audit and tests step with it one substep at a time."""
        cur = k % 2
        self.solver.step(self.states[cur], self.states[1 - cur], self.control, self.model.dt)

    def end_period(self) -> None:
        """The end of a period, launched directly: fault checks, freezing and observations of
        ``states[0]`` (``PeriodEnd.launch``); call it after an even number of substeps."""
        self.period_end.launch(self.states[0])

    def _launch_block(self) -> None:
        """Launch ``model.capture_substeps`` substeps directly (the block the graph holds)."""
        for k in range(self.model.capture_substeps):
            self.substep(k)

    def launch_period(self) -> None:
        """Launch one control period's kernels directly: what the captured graphs replay (``step``
        uses the graphs when there are some; profiling launches the kernels one by one)."""
        for k in range(self.model.substeps):
            self.substep(k)
        self.end_period()

    def _replay_period(self) -> None:
        """One control period from the captured graphs: the substep block, then the end."""
        for _ in range(self.model.substeps // self.model.capture_substeps):
            wp.capture_launch(self.graph)
        wp.capture_launch(self.end_graph)

    def step(self, actions: torch.Tensor | np.ndarray | wp.array | None = None) -> None:
        """Advance one control period (``model.substeps`` substeps of ``model.dt``) with the current actions.

        ``actions``: optional (J,) hinge target angles [rad] (torch, numpy or Warp), copied into
        the action buffer (``control.target``) first.
        Targets are clamped to the hinge limits; a non-finite target freezes its robot.
        No host synchronisation happens here (the period is one graph launch).
        """
        if actions is not None:
            if isinstance(actions, wp.array):
                wp.copy(self.control.target, actions)
            elif self.actions is None:
                self.control.target.assign(np.asarray(actions, dtype=np.float32).reshape(-1))
            else:
                self.actions.copy_(torch.as_tensor(actions).reshape(-1))
        torch_stream = self._torch_stream()
        if torch_stream is not None:
            # order Warp's stream after torch's (actions written there) and torch's after Warp's
            # (observations read there): device-side waits, no host synchronisation
            wp.get_stream(self.model.device).wait_stream(torch_stream)
        if self.graph is not None:
            self._replay_period()
        else:
            self.launch_period()
        if torch_stream is not None:
            torch_stream.wait_stream(wp.get_stream(self.model.device))
        self.sim_time += self.model.period

    def _torch_stream(self):
        """Torch's current CUDA stream as a Warp stream (None on the CPU or without torch views).

        Warp's own streams are blocking, so they already order against torch's legacy default
        stream; the explicit waits keep the order when torch runs on another stream too.
        """
        if self.model.device.is_cuda and self.actions is not None:
            return wp.stream_from_torch(torch.cuda.current_stream(self.actions.device))
        return None

    def reset(self) -> None:
        """Every robot back at its start pose, at rest, not frozen, no contact; actions zero."""
        m = self.model
        for state in self.states:
            state.reset(m)
        self.solver.reset()
        self.control.reset()
        self.end_period()
        torch_stream = self._torch_stream()
        if torch_stream is not None:  # observations are read on torch's stream right after a reset
            torch_stream.wait_stream(wp.get_stream(m.device))
        self.sim_time = 0.0


def build_simulation(specs: list[RobotSpec], config: SimConfig | None = None, device: str | None = None,
                     capture: bool = True) -> Simulation:
    """Build one simulation over ``specs`` (one Newton world per robot) on ``device`` ("cpu", "cuda").

    ``capture``: record a control period once as a graph (CUDA graph / Warp CPU capture) and
    replay it; if capture is unavailable the same launches run directly.
    """
    return Simulation(list(specs), config or SimConfig(), device=device, capture=capture)
