"""The batched simulator: one Newton ``Model`` (one world per robot) plus our soft lattice.

Per substep (all launches recorded once into a graph per control period):

1. bone nodes follow their bones (``bone_node_kinematics``),
2. every node gathers its springs', gravity, tissue-damping and terrain-contact forces (stick-slip
   friction anchors, ``kernels/contact.py``) and soft nodes integrate (double-buffered positions
   and velocities); springs are evaluated once into a buffer
   (``lattice_link_forces`` + ``lattice_step``, CPU default) or at both ends inside the node
   kernel (``lattice_step_gather``, CUDA default), see ``SimConfig.spring_evaluation``,
3. forces on bone nodes, and the reactions of the tissue damping on the soft nodes attached to a
   bone, are reduced into that bone's ``body_f`` (``bone_wrench_*``),
4. PD torques toward the target angles, clamped to the torque limit, go into ``joint_f``,
5. Newton's ``SolverFeatherstone`` advances the articulations; its O(dt^2)-per-step error in the
   bones' linear momentum is projected out (``kernels/momentum.py``, ``SimConfig.momentum_projection``),
6. frozen robots are held in place.

At the end of a period the observation buffers are refreshed, robots with non-finite or exploded
states are flagged and frozen (restored to the last healthy state of the previous period).
"""

from __future__ import annotations

import dataclasses
import math
import time

import newton
import numpy as np
import torch
import warp as wp

from eco.kernels import contact as contact_kernels
from eco.kernels import articulation, coupling, joints, lattice, momentum, robots
from eco.morph.spec import RobotSpec

from .config import SimConfig
from .layout import PopulationLayout, build_layout
from .terrain import TERRAIN_KIND

try:  # Newton's dense batched GEMM of the Featherstone mass matrix (see Simulation._solver_step)
    from newton._src.solvers.featherstone.kernels import eval_dense_gemm_batched as _DENSE_GEMM
except ImportError:  # pragma: no cover - another Newton layout: its launches run unchanged
    _DENSE_GEMM = None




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
    """

    def __init__(self, specs: list[RobotSpec], config: SimConfig, device: str | None = None, capture: bool = True):
        t0 = time.perf_counter()
        self.config = config
        self.device = wp.get_device(device)
        self.layout_np: PopulationLayout = build_layout(specs, config)
        self.robot_count = len(specs)
        self.substeps = config.substeps_per_period()
        self.dt = config.substep_dt()
        self.period = 1.0 / config.control_hz
        self.torque_limit = config.effective_torque_limit()
        self._stable_gains()
        self._build_newton()
        self._allocate()
        self.sim_time = 0.0
        # A period is ``substeps / capture_substeps`` repeats of the same block of substeps (the
        # double buffers and Featherstone's mass-matrix rebuilds both return to their phase after
        # lcm(2, interval) substeps; ``substeps_per_period`` is a multiple of it), then the
        # end-of-period kernels. Capturing one block and the end once, instead of the whole
        # period, records the same launches in the same order (bit-identical replay) at a
        # fraction of the capture cost, which is paid at every build (once per generation).
        self.capture_substeps = math.lcm(2, config.effective_mass_matrix_interval())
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

    # ---- construction ---------------------------------------------------------------------
    def _stable_gains(self) -> None:
        """Per-hinge PD and limit gains, capped so that the explicit substep stays stable.

        With I the hinge's effective inertia (a lower bound from the two bones, plus the motor
        armature), semi-implicit Euler needs kd dt / I < 2 and sqrt(ke / I) dt < 2. We keep the
        PD well inside (omega dt <= 0.3, kd dt / I <= 0.25) and the limit spring at omega dt <= 1.
        With the default armature the caps do not bite at 1 cm voxels.
        """
        cfg, dt = self.config, self.dt
        inertia = self.layout_np.joint_inertia + cfg.joint_armature
        self.joint_ke_np = np.minimum(cfg.joint_target_ke, 0.09 * inertia / dt**2)
        self.joint_kd_np = np.minimum(cfg.joint_target_kd, 0.25 * inertia / dt)
        self.limit_ke = np.minimum(cfg.joint_limit_ke, inertia / dt**2)
        self.limit_kd = np.minimum(cfg.joint_limit_kd, 0.25 * inertia / dt)

    def _build_newton(self) -> None:
        lay, cfg = self.layout_np, self.config
        builder = newton.ModelBuilder(up_axis=newton.Axis.Z, gravity=(0.0, 0.0, cfg.gravity))
        self.revolute_joint_ids = []
        self.root_joint_ids = []
        for r in range(self.robot_count):
            builder.begin_world(label=f"robot_{r}")
            b0, b1 = int(lay.bone_offset[r]), int(lay.bone_offset[r + 1])
            body_ids = []
            for b in range(b0, b1):
                body_ids.append(
                    builder.add_link(
                        xform=wp.transform(wp.vec3(*lay.bone_com[b]), wp.quat_identity()),
                        com=wp.vec3(0.0, 0.0, 0.0),
                        inertia=wp.mat33(*lay.bone_inertia[b].reshape(-1)),
                        mass=float(lay.bone_mass[b]),
                        label=f"robot_{r}/bone_{int(lay.bone_spec_index[b])}",
                    )
                )
            if body_ids != list(range(b0, b1)):
                raise RuntimeError("Newton body indices do not follow the layout's bone order")
            # body k of the robot is the child of its k-th joint (free root joint first)
            joint_ids = [builder.add_joint_free(int(lay.root_bone[r]), label=f"robot_{r}/root")]
            self.root_joint_ids.append(joint_ids[0])
            for j in range(int(lay.joint_offset[r]), int(lay.joint_offset[r + 1])):
                p, c = int(lay.joint_parent[j]), int(lay.joint_child[j])
                anchor = lay.joint_anchor[j]
                jid = builder.add_joint_revolute(
                    p,
                    c,
                    parent_xform=wp.transform(wp.vec3(*(anchor - lay.bone_com[p])), wp.quat_identity()),
                    child_xform=wp.transform(wp.vec3(*(anchor - lay.bone_com[c])), wp.quat_identity()),
                    axis=wp.vec3(*lay.joint_axis[j]),
                    limit_lower=float(lay.joint_lower[j]),
                    limit_upper=float(lay.joint_upper[j]),
                    limit_ke=float(self.limit_ke[j]),
                    limit_kd=float(self.limit_kd[j]),
                    target_ke=0.0,
                    target_kd=0.0,
                    armature=cfg.joint_armature,
                    label=f"robot_{r}/hinge_{j - int(lay.joint_offset[r])}",
                )
                joint_ids.append(jid)
                self.revolute_joint_ids.append(jid)
            builder.add_articulation(joint_ids, label=f"robot_{r}")
            builder.end_world()
        self.model = builder.finalize(device=self.device)
        self.model.particle_grid = None  # no particle-particle contact across worlds
        self.solver = newton.solvers.SolverFeatherstone(
            self.model, angular_damping=0.0, update_mass_matrix_interval=cfg.effective_mass_matrix_interval()
        )
        self.states = [self.model.state(), self.model.state()]
        self.control = self.model.control()
        newton.eval_fk(self.model, self.model.joint_q, self.model.joint_qd, self.states[0])

    def _allocate(self) -> None:
        lay, cfg, dev = self.layout_np, self.config, self.device
        arr = lambda x, dtype: wp.array(np.ascontiguousarray(x), dtype=dtype, device=dev)  # noqa: E731
        model = self.model
        q_start = model.joint_q_start.numpy()
        qd_start = model.joint_qd_start.numpy()
        rev = np.asarray(self.revolute_joint_ids)
        self.joint_coord = arr(q_start[rev], wp.int32)
        self.joint_dof = arr(qd_start[rev], wp.int32)
        self.root_dof = arr(qd_start[np.asarray(self.root_joint_ids)], wp.int32)
        self.bone_start = arr(lay.bone_offset, wp.int32)
        self.momentum_predicted = wp.zeros(self.robot_count, wp.vec3, device=dev)
        # robot of every generalized coordinate / dof (articulation = world = robot)
        joint_world = model.joint_world.numpy()
        coord_robot = np.zeros(model.joint_coord_count, np.int32)
        dof_robot = np.zeros(model.joint_dof_count, np.int32)
        for jn in range(model.joint_count):
            coord_robot[q_start[jn] : q_start[jn + 1]] = joint_world[jn]
            dof_robot[qd_start[jn] : qd_start[jn + 1]] = joint_world[jn]
        self.coord_robot = arr(coord_robot, wp.int32)
        self.dof_robot = arr(dof_robot, wp.int32)

        # static lattice model
        self.node_count = int(lay.voxel_robot.shape[0])
        self.node_mass = arr(lay.voxel_mass, wp.float32)
        self.node_robot = arr(lay.voxel_robot, wp.int32)
        self.node_body = arr(lay.voxel_bone, wp.int32)
        self.node_attached = arr(lay.voxel_attached, wp.int32)
        self.wrench_node = arr(lay.wrench_node, wp.int32)
        self.node_local = arr(lay.node_local, wp.vec3)
        self.link_start = arr(lay.link_start, wp.int32)
        self.link_packed = arr(lay.link_packed, wp.int32)
        mode = cfg.spring_evaluation
        self.spring_evaluation = ("both_ends" if dev.is_cuda else "once") if mode == "auto" else mode
        self.spring_count = int(lay.spring_a.shape[0])
        # the once-per-spring path needs the spring list, its incidences and a force buffer
        keep = self.spring_evaluation == "once"
        empty = np.zeros(0, np.int32)
        self.spring_a = arr(lay.spring_a if keep else empty, wp.int32)
        self.spring_b = arr(lay.spring_b if keep else empty, wp.int32)
        self.spring_kind = arr(lay.spring_kind if keep else empty, wp.int32)
        self.node_link = arr(lay.node_link if keep else empty, wp.int32)
        self.spring_force = wp.zeros(self.spring_count if keep else 0, wp.vec3, device=dev)
        self.bone_node = arr(lay.bone_node, wp.int32)
        self.chunk_body = arr(lay.chunk_body, wp.int32)
        self.chunk_start = arr(lay.chunk_start, wp.int32)
        self.body_chunk_start = arr(lay.body_chunk_start, wp.int32)
        self.body_robot = arr(lay.bone_robot, wp.int32)
        self.joint_robot = arr(lay.joint_robot, wp.int32)
        self.joint_ke = arr(self.joint_ke_np, wp.float32)
        self.joint_kd = arr(self.joint_kd_np, wp.float32)
        self.joint_lower = arr(lay.joint_lower, wp.float32)
        self.joint_upper = arr(lay.joint_upper, wp.float32)
        self.joint_parent_body = arr(lay.joint_parent, wp.int32)
        self.joint_anchor_local = arr(lay.joint_anchor - lay.bone_com[lay.joint_parent], wp.vec3)
        self.joint_axis_local = arr(lay.joint_axis, wp.vec3)
        self.voxel_start = arr(lay.voxel_offset, wp.int32)
        self.node_chunk_start = arr(lay.node_chunk_start, wp.int32)
        self.robot_chunk_start = arr(lay.robot_chunk_start, wp.int32)
        chunk_count = len(lay.node_chunk_start) - 1
        self.summary_weighted = wp.zeros(chunk_count, wp.vec4, device=dev)
        self.summary_low = wp.zeros(chunk_count, wp.int32, device=dev)
        lat = cfg.lattice_constants()
        self.link_rest = wp.vec3(*lat["rest"])
        self.link_stiffness = wp.vec3(*lat["stiffness"])
        self.link_damping = wp.vec3(*lat["damping"])
        params = contact_kernels.ContactParams()
        params.terrain_kind = TERRAIN_KIND[cfg.terrain]
        params.terrain_cell = cfg.pothole_cell
        params.terrain_depth = cfg.pothole_depth
        params.terrain_half_cells = int(round(cfg.pothole_field / 2 / cfg.pothole_cell))
        params.radius = 0.5 * cfg.voxel_size
        params.stiffness = cfg.contact_stiffness()
        params.damping_ratio = cfg.contact_damping_ratio
        params.static_friction = cfg.static_friction
        params.dynamic_friction = cfg.dynamic_friction
        self.contact_params = params
        # per-node contact state (anchor xyz, mode) and the mass each bone's touching nodes carry
        self.contact_anchor = wp.zeros(self.node_count, wp.vec4, device=dev)
        self.partial_contacts = wp.zeros(len(lay.chunk_body), wp.int32, device=dev)
        self.body_contact_mass = wp.clone(self.model.body_mass)

        # lattice state (double buffered) and per-period buffers
        self.x = [arr(lay.voxel_position, wp.vec3), arr(lay.voxel_position, wp.vec3)]
        self.v = [wp.zeros(self.node_count, wp.vec3, device=dev), wp.zeros(self.node_count, wp.vec3, device=dev)]
        self.node_force = wp.zeros(self.node_count, wp.vec3, device=dev)
        self.wrench_partial = wp.zeros(len(lay.chunk_body), wp.spatial_vector, device=dev)
        self.x_saved = wp.clone(self.x[0])
        self.joint_q_saved = wp.clone(self.states[0].joint_q)
        self.body_q_saved = wp.clone(self.states[0].body_q)
        self.x_initial = wp.clone(self.x[0])
        self.joint_q_initial = wp.clone(self.model.joint_q)
        self.body_q_initial = wp.clone(self.states[0].body_q)
        J = len(self.revolute_joint_ids)
        self.joint_count = J
        self.target = wp.zeros(J, wp.float32, device=dev)
        self.robot_fault = wp.zeros(self.robot_count, wp.int32, device=dev)
        self.robot_frozen = wp.zeros(self.robot_count, wp.int32, device=dev)
        self.voxel_strain = wp.zeros(self.node_count, wp.float32, device=dev)
        self.joint_angle = wp.zeros(J, wp.float32, device=dev)
        self.joint_anchor = wp.zeros(J, wp.vec3, device=dev)
        self.joint_axis = wp.zeros(J, wp.vec3, device=dev)
        self.robot_com = wp.zeros(self.robot_count, wp.vec3, device=dev)
        self.robot_low_fraction = wp.zeros(self.robot_count, wp.float32, device=dev)

        self._make_torch_views()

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
        dev, cfg = self.device, self.config
        s_in, s_out = self.states[cur], self.states[1 - cur]
        x, v = self.x[cur], self.v[cur]
        wp.launch(coupling.bone_node_kinematics, dim=self.bone_node.shape[0], device=dev,
                  inputs=[self.bone_node, self.node_body, self.node_local, s_in.body_q, s_in.body_qd],
                  outputs=[x, v])
        contact = [self.dt, self.contact_params, self.contact_anchor]
        gravity = wp.vec3(0.0, 0.0, cfg.gravity)
        node_inputs = [x, v, self.node_mass, self.node_body, self.node_attached, self.node_robot, self.robot_frozen,
                       s_in.body_q, s_in.body_qd, self.body_contact_mass, cfg.tissue_damping]
        if self.spring_evaluation == "once":
            wp.launch(lattice.lattice_link_forces, dim=self.spring_count, device=dev,
                      inputs=[x, v, self.spring_a, self.spring_b, self.spring_kind, self.link_rest,
                              self.link_stiffness, self.link_damping],
                      outputs=[self.spring_force])
            wp.launch(lattice.lattice_step, dim=self.node_count, device=dev,
                      inputs=[*node_inputs, self.link_start, self.node_link, self.spring_force, gravity, *contact],
                      outputs=[self.x[1 - cur], self.v[1 - cur], self.node_force])
        else:
            wp.launch(lattice.lattice_step_gather, dim=self.node_count, device=dev,
                      inputs=[*node_inputs, self.link_start, self.link_packed, self.link_rest, self.link_stiffness,
                              self.link_damping, gravity, *contact],
                      outputs=[self.x[1 - cur], self.v[1 - cur], self.node_force])
        wp.launch(coupling.bone_wrench_partial, dim=self.chunk_body.shape[0], device=dev,
                  inputs=[self.chunk_body, self.chunk_start, self.wrench_node, self.node_body, x, self.node_force,
                          self.contact_anchor, s_in.body_q],
                  outputs=[self.wrench_partial, self.partial_contacts])
        wp.launch(coupling.bone_wrench_sum, dim=self.model.body_count, device=dev,
                  inputs=[self.body_chunk_start, self.wrench_partial, self.partial_contacts, self.model.body_mass],
                  outputs=[s_in.body_f, self.body_contact_mass])
        wp.launch(joints.joint_pd_torque, dim=self.joint_count, device=dev,
                  inputs=[self.target, self.joint_coord, self.joint_dof, self.joint_lower, self.joint_upper,
                          self.joint_robot, self.robot_frozen, s_in.joint_q, s_in.joint_qd,
                          self.joint_ke, self.joint_kd, self.torque_limit],
                  outputs=[self.robot_fault, self.control.joint_f])
        if cfg.momentum_projection:
            wp.launch(momentum.predict_bone_momentum, dim=self.robot_count, device=dev,
                      inputs=[self.bone_start, self.model.body_mass, s_in.body_qd, s_in.body_f, gravity, self.dt],
                      outputs=[self.momentum_predicted])
        self._solver_step(s_in, s_out)
        if cfg.momentum_projection:
            wp.launch(momentum.project_bone_momentum, dim=self.robot_count, device=dev,
                      inputs=[self.bone_start, self.root_dof, self.model.body_mass, self.momentum_predicted],
                      outputs=[s_out.body_qd, s_out.joint_qd])
        # frozen robots stay where they were
        wp.launch(robots.hold_frozen_coords, dim=self.model.joint_coord_count, device=dev,
                  inputs=[self.coord_robot, self.robot_frozen, self.joint_q_saved], outputs=[s_out.joint_q])
        wp.launch(robots.hold_frozen_dofs, dim=self.model.joint_dof_count, device=dev,
                  inputs=[self.dof_robot, self.robot_frozen], outputs=[s_out.joint_qd])
        wp.launch(robots.snapshot_or_restore_bodies, dim=self.model.body_count, device=dev,
                  inputs=[self.body_robot, self.robot_frozen, s_out.body_q, s_out.body_qd, self.body_q_saved, 1])

    def _solver_step(self, s_in, s_out) -> None:
        """Newton's Featherstone step, with its dense P = M J launch replaced by the
        block-diagonal product (``kernels/articulation.py``: same P, 36 B n instead of 36 B^2 n
        multiply-adds per articulation). Only that launch, recognised by its kernel, flags and
        the solver's own M, is redirected; any other (or a Newton that forms H differently) runs
        as Newton launches it. ``SimConfig.block_mass_product`` False leaves the solver alone."""
        solver = self.solver
        if not self.config.block_mass_product or not hasattr(solver, "M"):
            solver.step(s_in, s_out, self.control, None, self.dt)
            return
        launch = wp.launch

        def redirected(kernel, dim=None, inputs=(), *args, **kwargs):
            if (kernel is _DENSE_GEMM and len(inputs) == 10 and inputs[3] is False and inputs[4] is False
                    and inputs[8] is solver.M and inputs[9] is solver.J):
                m_rows, j_cols, _, _, _, m_start, j_start, p_start = inputs[:8]
                if p_start is j_start:
                    return launch(articulation.block_diagonal_mass_product, dim=dim,
                                  inputs=[m_rows, j_cols, m_start, j_start, solver.M, solver.J],
                                  outputs=[kwargs.get("outputs", [None])[0]], device=kwargs.get("device"))
            return launch(kernel, dim, inputs, *args, **kwargs)

        wp.launch = redirected
        try:
            solver.step(s_in, s_out, self.control, None, self.dt)
        finally:
            wp.launch = launch

    def _end_of_period(self) -> None:
        dev, cfg = self.device, self.config
        s = self.states[0]
        x, v = self.x[0], self.v[0]
        wp.launch(coupling.bone_node_kinematics, dim=self.bone_node.shape[0], device=dev,
                  inputs=[self.bone_node, self.node_body, self.node_local, s.body_q, s.body_qd], outputs=[x, v])
        # faults: flag, latch into frozen, then save the healthy / restore the frozen
        wp.launch(robots.detect_node_faults, dim=self.node_count, device=dev,
                  inputs=[x, v, self.node_robot, cfg.fault_max_distance, cfg.fault_max_speed],
                  outputs=[self.robot_fault])
        wp.launch(robots.detect_body_faults, dim=self.model.body_count, device=dev,
                  inputs=[s.body_q, s.body_qd, self.body_robot, cfg.fault_max_distance, cfg.fault_max_speed],
                  outputs=[self.robot_fault])
        wp.launch(robots.latch_faults, dim=self.robot_count, device=dev, inputs=[self.robot_fault, self.robot_frozen])
        wp.launch(robots.snapshot_or_restore_nodes, dim=self.node_count, device=dev,
                  inputs=[self.node_robot, self.robot_frozen, x, v, self.x_saved])
        wp.launch(robots.snapshot_or_restore_coords, dim=self.model.joint_coord_count, device=dev,
                  inputs=[self.coord_robot, self.robot_frozen, s.joint_q, self.joint_q_saved])
        wp.launch(robots.hold_frozen_dofs, dim=self.model.joint_dof_count, device=dev,
                  inputs=[self.dof_robot, self.robot_frozen], outputs=[s.joint_qd])
        wp.launch(robots.snapshot_or_restore_bodies, dim=self.model.body_count, device=dev,
                  inputs=[self.body_robot, self.robot_frozen, s.body_q, s.body_qd, self.body_q_saved, 0])
        # observations
        wp.launch(lattice.lattice_strain, dim=self.node_count, device=dev,
                  inputs=[x, self.link_start, self.link_packed, self.link_rest], outputs=[self.voxel_strain])
        wp.launch(joints.joint_observe, dim=self.joint_count, device=dev,
                  inputs=[self.joint_coord, self.joint_parent_body, self.joint_anchor_local, self.joint_axis_local,
                          s.joint_q, s.body_q],
                  outputs=[self.joint_angle, self.joint_anchor, self.joint_axis])
        wp.launch(robots.robot_summary_partial, dim=self.summary_low.shape[0], device=dev,
                  inputs=[self.node_chunk_start, x, self.node_mass, cfg.low_height],
                  outputs=[self.summary_weighted, self.summary_low])
        wp.launch(robots.robot_summary, dim=self.robot_count, device=dev,
                  inputs=[self.robot_chunk_start, self.voxel_start, self.summary_weighted, self.summary_low],
                  outputs=[self.robot_com, self.robot_low_fraction])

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
        s = self.states
        for st in s:
            wp.copy(st.joint_q, self.joint_q_initial)
            st.joint_qd.zero_()
            wp.copy(st.body_q, self.body_q_initial)
            st.body_qd.zero_()
            st.body_f.zero_()
        for buf in self.x:
            wp.copy(buf, self.x_initial)
        for buf in self.v:
            buf.zero_()
        self.contact_anchor.zero_()
        wp.copy(self.body_contact_mass, self.model.body_mass)
        wp.copy(self.x_saved, self.x_initial)
        wp.copy(self.joint_q_saved, self.joint_q_initial)
        wp.copy(self.body_q_saved, self.body_q_initial)
        self.control.joint_f.zero_()
        self.target.zero_()
        self.robot_fault.zero_()
        self.robot_frozen.zero_()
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
