"""The batched simulator: a thin object over the model, state, control and solver (``model.py``,
``state.py``, ``solver.py``, ``period.py``), split the way Newton splits its solvers.

- ``SimModel``: fixed data built from the specs (layout, masses, springs, gains, contact
  constants, the Newton model of the bones; the voxel size from the specs),
- ``SimState`` x 2: the double-buffered time levels (node positions and velocities, bone states),
  plus the in-place ``ContactState`` (the solver's) and ``RobotHealth`` (faults, frozen robots),
- ``SimControl``: the hinge target angles,
- ``SimSolver.step(state_in, state_out, control, dt)``: one substep (lattice kernels, bone
  coupling, PD, Featherstone, momentum projection, frozen robots held),
- ``PeriodEnd``: the end-of-period fault checks and observation buffers.

``Simulation`` owns those, the captured graphs (a block of substeps and the end of a period) and
the torch views of the observation and action buffers; its public API (``build_simulation``,
``step``, ``reset``, ``obs``, ``actions``, ``layout``, ``launch_period``, ...) is what the rest of
eco uses. At the end of a period the observation buffers are refreshed, robots with non-finite
or exploded states are flagged and frozen (restored to the last healthy state of the previous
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
from .layout import PopulationLayout
from .model import SimModel
from .period import PeriodEnd
from .solver import SimSolver
from .state import RobotHealth, SimControl, SimState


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
    """A population of endoskeletal soft robots on one device. Build with ``build_simulation``.

    ``actions`` is a (J,) float32 torch view of the hinge target angles [rad]: write into it in
    place (or pass ``step(actions)``); each ``step()`` advances one control period with them.

    Parts (see the module docstring): ``sim_model`` (``SimModel``), ``buffers`` (two
    ``SimState``), ``sim_control`` (``SimControl``), ``health`` (``RobotHealth``), ``sim_solver``
    (``SimSolver``), ``period_end`` (``PeriodEnd``). The older flat names stay as aliases of the
    same arrays: ``model`` (Newton's model), ``solver`` (Newton's Featherstone solver),
    ``states`` / ``x`` / ``v`` (the two buffers' bone states, node positions, velocities),
    ``control`` (Newton's control, ``joint_f``), ``target``, ``robot_frozen``, ...
    """

    def __init__(self, specs: list[RobotSpec], config: SimConfig, device: str | None = None, capture: bool = True):
        t0 = time.perf_counter()
        self.sim_model = m = SimModel(specs, config, device)
        self.config: SimConfig = m.config
        """The config with the specs' voxel size (``SimModel.config``)."""
        self.device = m.device
        self.layout_np: PopulationLayout = m.layout
        self.robot_count = m.robot_count
        self.substeps = m.substeps
        self.dt = m.dt
        self.period = m.period
        self.torque_limit = m.torque_limit
        self.health = RobotHealth(m)
        self.sim_solver = SimSolver(m, self.health)
        self.buffers = [SimState(m), SimState(m)]
        self.sim_control = SimControl(m)
        self.period_end = PeriodEnd(m, self.health)
        self._aliases()
        self._make_torch_views()
        self.sim_time = 0.0
        # A period is ``substeps / capture_substeps`` repeats of the same block of substeps (the
        # double buffers and Featherstone's mass-matrix rebuilds both return to their phase after
        # lcm(2, interval) substeps; ``substeps_per_period`` is a multiple of it), then the
        # end-of-period kernels. Capturing one block and the end once, instead of the whole
        # period, records the same launches in the same order (bit-identical replay) at a
        # fraction of the capture cost, which is paid at every build (once per generation).
        self.capture_substeps = m.capture_substeps
        if self.substeps % self.capture_substeps:
            raise RuntimeError(f"{self.substeps} substeps per period is not a multiple of {self.capture_substeps}")
        self.graph = None
        """The captured block of ``capture_substeps`` substeps (None: launched directly)."""
        self.end_graph = None
        """The captured end-of-period kernels (fault checks, observations)."""
        self.capture_error: str | None = None
        """Why graph capture failed (None when it worked or was not requested)."""
        # one block and the end of a period uncaptured: loads every kernel and lets the solver
        # allocate its buffers
        self._launch_block()
        self._end_of_period()
        self.reset()
        if capture:
            try:
                with wp.ScopedCapture(device=self.device) as cap:
                    self._launch_block()
                with wp.ScopedCapture(device=self.device) as end:
                    self._end_of_period()
                self.graph, self.end_graph = cap.graph, end.graph
            except Exception as err:  # pragma: no cover - depends on the Warp build
                self.graph = self.end_graph = None
                self.capture_error = repr(err)
            self.reset()
        wp.synchronize_device(self.device)
        self.build_seconds = time.perf_counter() - t0

    def _aliases(self) -> None:
        """The flat attribute names of the single-class simulator, as aliases of the parts' arrays
        (tools, tests and the energy audit read them)."""
        m, solver, health, end = self.sim_model, self.sim_solver, self.health, self.period_end
        self.model = m.newton
        self.solver = solver.featherstone
        self.control = solver.control
        self.states = [b.body for b in self.buffers]
        self.x = [b.x for b in self.buffers]
        self.v = [b.v for b in self.buffers]
        self.target = self.sim_control.target
        for name in ("robot_fault", "robot_frozen"):
            setattr(self, name, getattr(health, name.removeprefix("robot_")))
        for name in ("x_saved", "joint_q_saved", "body_q_saved"):
            setattr(self, name, getattr(health, name))
        self.contact_anchor = solver.contact.anchor
        self.body_contact_mass = solver.contact.carried_mass
        self.contact_params = m.contact
        for name in ("node_force", "spring_force", "wrench_partial", "partial_contacts", "momentum_predicted"):
            setattr(self, name, getattr(solver, name))
        for name in ("voxel_strain", "joint_angle", "joint_anchor", "joint_axis", "robot_com", "robot_low_fraction",
                     "summary_weighted", "summary_low"):
            setattr(self, name, getattr(end, name))
        for name in ("joint_ke_np", "joint_kd_np", "limit_ke", "limit_kd", "revolute_joint_ids", "root_joint_ids",
                     "joint_coord", "joint_dof", "root_dof", "bone_start", "coord_robot", "dof_robot", "node_count",
                     "node_mass", "node_robot", "node_body", "node_attached", "wrench_node", "node_local", "link_start",
                     "link_packed", "spring_evaluation", "spring_count", "spring_start", "spring_packed",
                     "node_link", "bone_node", "chunk_body", "chunk_start", "body_chunk_start", "body_robot",
                     "joint_robot", "joint_ke", "joint_kd", "joint_lower", "joint_upper", "joint_parent_body",
                     "joint_anchor_local", "joint_axis_local", "voxel_start", "node_chunk_start", "robot_chunk_start",
                     "link_rest", "link_stiffness", "link_damping", "x_initial", "joint_q_initial", "body_q_initial",
                     "joint_count", "voxel_size"):
            setattr(self, name, getattr(m, name))

    def _make_torch_views(self) -> None:
        """Torch views (zero copy) of the observation buffers and the action buffer.

        Without a torch build that sees the device (CPU-only torch on a GPU machine) ``obs`` and
        ``actions`` are None and ``layout`` lives on the CPU; ``step`` then takes numpy or Warp
        actions and the Warp buffers (``x``, ``states``, ...) are the outputs.
        """
        lay = self.layout_np
        if self.device.is_cuda and not torch.cuda.is_available():
            self.obs = None
            self.actions = None
            tdev = torch.device("cpu")
        else:
            self._make_observations()
            tdev = self.actions.device
        i64 = lambda x: torch.as_tensor(np.asarray(x, dtype=np.int64), device=tdev)  # noqa: E731
        self.layout = Layout(
            robot_count=self.robot_count,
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

    def _make_observations(self) -> None:
        t = wp.to_torch
        s0 = self.states[0]
        pose, twist = t(s0.body_q), t(s0.body_qd)
        self.obs = Observations(
            voxel_position=t(self.x[0]),
            voxel_velocity=t(self.v[0]),
            voxel_strain=t(self.voxel_strain),
            bone_pose=pose,
            bone_com=pose[:, 0:3],
            bone_orientation=pose[:, 3:7],
            bone_twist=twist,
            bone_linear_velocity=twist[:, 0:3],
            bone_angular_velocity=twist[:, 3:6],
            bone_mass=t(self.model.body_mass),
            joint_angle=t(self.joint_angle),
            joint_anchor=t(self.joint_anchor),
            joint_axis=t(self.joint_axis),
            joint_lower=t(self.joint_lower),
            joint_upper=t(self.joint_upper),
            robot_com=t(self.robot_com),
            robot_low_fraction=t(self.robot_low_fraction),
            robot_frozen=t(self.robot_frozen),
        )
        self.actions = t(self.target)

    # ---- stepping -----------------------------------------------------------------------
    def _substep(self, cur: int) -> None:
        """One substep from buffer ``cur`` into buffer ``1 - cur`` (``SimSolver.step``)."""
        self.sim_solver.step(self.buffers[cur], self.buffers[1 - cur], self.sim_control, self.dt)

    def _end_of_period(self) -> None:
        """Fault checks and observations of buffer 0 (``PeriodEnd.launch``)."""
        self.period_end.launch(self.buffers[0])

    def _launch_block(self) -> None:
        """Launch ``capture_substeps`` substeps directly (the block the graph holds)."""
        for k in range(self.capture_substeps):
            self._substep(k % 2)

    def launch_period(self) -> None:
        """Launch one control period's kernels directly: what the captured graphs replay (``step``
        uses the graphs when there are some; profiling launches the kernels one by one)."""
        for k in range(self.substeps):
            self._substep(k % 2)
        self._end_of_period()

    def _replay_period(self) -> None:
        """One control period from the captured graphs: the substep block, then the end."""
        for _ in range(self.substeps // self.capture_substeps):
            wp.capture_launch(self.graph)
        wp.capture_launch(self.end_graph)

    def step(self, actions: torch.Tensor | np.ndarray | wp.array | None = None) -> None:
        """Advance one control period (``substeps`` substeps of ``dt``) with the current actions.

        ``actions``: optional (J,) hinge target angles [rad] (torch, numpy or Warp), copied into
        the action buffer (``self.actions``) first.
        Targets are clamped to the hinge limits; a non-finite target freezes its robot.
        No host synchronisation happens here (the period is one graph launch).
        """
        if actions is not None:
            if isinstance(actions, wp.array):
                wp.copy(self.target, actions)
            elif self.actions is None:
                self.target.assign(np.asarray(actions, dtype=np.float32).reshape(-1))
            else:
                self.actions.copy_(torch.as_tensor(actions).reshape(-1))
        torch_stream = self._torch_stream()
        if torch_stream is not None:
            # order Warp's stream after torch's (actions written there) and torch's after Warp's
            # (observations read there): device-side waits, no host synchronisation
            wp.get_stream(self.device).wait_stream(torch_stream)
        if self.graph is not None:
            self._replay_period()
        else:
            self.launch_period()
        if torch_stream is not None:
            torch_stream.wait_stream(wp.get_stream(self.device))
        self.sim_time += self.period

    def _torch_stream(self):
        """Torch's current CUDA stream as a Warp stream (None on the CPU or without torch views).

        Warp's own streams are blocking, so they already order against torch's legacy default
        stream; the explicit waits keep the order when torch runs on another stream too.
        """
        if self.device.is_cuda and self.actions is not None:
            return wp.stream_from_torch(torch.cuda.current_stream(self.actions.device))
        return None

    def reset(self) -> None:
        """Every robot back at its start pose, at rest, not frozen; actions zero."""
        m = self.sim_model
        for buffer in self.buffers:
            buffer.reset(m)
        self.sim_solver.reset()
        self.health.reset(m)
        self.sim_control.reset()
        self._end_of_period()
        torch_stream = self._torch_stream()
        if torch_stream is not None:  # observations are read on torch's stream right after a reset
            torch_stream.wait_stream(wp.get_stream(self.device))
        self.sim_time = 0.0

    # ---- conveniences ---------------------------------------------------------------------
    @property
    def node_substeps_per_period(self) -> int:
        """Lattice nodes x substeps in one control period."""
        return self.node_count * self.substeps

    def total_linear_momentum(self) -> np.ndarray:
        """Sum of soft-node m v plus bone M v_com over the population [kg m/s], shape (R, 3) (host copy)."""
        lay = self.layout_np
        soft = lay.voxel_bone < 0
        mv = (lay.voxel_mass[:, None] * self.v[0].numpy().astype(np.float64)) * soft[:, None]
        p = np.zeros((self.robot_count, 3))
        np.add.at(p, lay.voxel_robot, mv)
        bone = self.model.body_mass.numpy()[:, None] * self.states[0].body_qd.numpy()[:, :3].astype(np.float64)
        np.add.at(p, lay.bone_robot, bone)
        return p


def build_simulation(specs: list[RobotSpec], config: SimConfig | None = None, device: str | None = None,
                     capture: bool = True) -> Simulation:
    """Build one simulation over ``specs`` (one Newton world per robot) on ``device`` ("cpu", "cuda").

    ``capture``: record a control period once as a graph (CUDA graph / Warp CPU capture) and
    replay it; if capture is unavailable the same launches run directly.
    """
    return Simulation(list(specs), config or SimConfig(), device=device, capture=capture)
