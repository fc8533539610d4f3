"""The simulator's model: everything fixed once the specs and the config are known (Newton's ``Model``).

``SimModel`` holds, on the simulation device, the flat population layout (``layout.py``), the
node masses and lattice springs, the per-hinge PD and limit gains (capped for the explicit
substep), the contact constants (one ``ContactParams`` struct), the Newton model of the bones and
hinges (``articulation.py``, one world per robot) and the initial pose. Nothing in it changes
while the simulation runs; the changing quantities are in ``state.py``.

Shapes: R robots, V voxels (lattice nodes), B bones, J hinges, S springs, W wrench nodes, C
wrench chunks, K node chunks; Newton's generalized coordinates (7 per free root + 1 per hinge)
and dofs (6 + 1). Units SI.

The voxel size comes from the specs (``spec_voxel_size``): every spec must have the same
``voxel_size``, and a ``SimConfig.voxel_size`` that is set must agree with it. ``SimModel.config``
is the given config with the specs' voxel size filled in: the lattice constants, the contact
stiffness and radius, the stable substep and the node masses are all derived from it.
"""

from __future__ import annotations

import dataclasses
import math

import newton
import numpy as np
import warp as wp

from eco.morph.spec import RobotSpec

from .articulation import HingeGains, add_robot_articulation, capped_hinge_gains
from .config import SimConfig
from .layout import NEIGHBOUR_KIND, PopulationLayout, build_layout, spec_voxel_size
from .terrain import contact_params


def _robot_start(row_robot: np.ndarray, robot_count: int, what: str) -> np.ndarray:
    """(R+1,) first row of each robot, from the robot of each row (rows grouped by robot, in order)."""
    if np.any(np.diff(row_robot) < 0):
        raise RuntimeError(f"Newton's {what}s are not grouped by robot")
    return np.searchsorted(row_robot, np.arange(robot_count + 1)).astype(np.int32)


def resolve_config(specs: list[RobotSpec], config: SimConfig) -> SimConfig:
    """``config`` with ``voxel_size`` set to the specs' (``spec_voxel_size``)."""
    return dataclasses.replace(config, voxel_size=spec_voxel_size(specs, config))


class SimModel:
    """Fixed data of a population (see the module docstring for shapes and the voxel size).

    Host (numpy) fields end in ``_np`` or live in ``layout``; every other array is a Warp array on
    ``device``.
    """

    def __init__(self, specs: list[RobotSpec], config: SimConfig, device=None):
        self.config: SimConfig = resolve_config(specs, config)
        """The config with the specs' voxel size."""
        cfg = self.config
        self.device = wp.get_device(device)
        self.voxel_size: float = cfg.voxel_size
        """Voxel edge [m], from the specs."""
        self.layout: PopulationLayout = build_layout(specs, cfg)
        self.robot_count = len(specs)
        self.substeps: int = cfg.substeps_per_period()
        """Substeps per control period."""
        self.dt: float = cfg.substep_dt()
        """Substep [s]."""
        self.period: float = cfg.control_period
        """Control period [s]."""
        self.mass_matrix_interval: int = cfg.effective_mass_matrix_interval()
        """Substeps between Featherstone's mass-matrix rebuilds."""
        self.torque_limit: float = cfg.effective_torque_limit()
        """Motor torque limit [N m]."""
        self.gravity = wp.vec3(0.0, 0.0, cfg.gravity)
        """Gravity [m/s^2]."""
        self.tissue_damping: float = cfg.tissue_damping
        """Soft-tissue damping rate relative to the nearest bone [1/s]."""
        self._stable_gains()
        self._build_newton()
        self._allocate()

    # ---- construction ---------------------------------------------------------------------
    def _stable_gains(self) -> None:
        """Per-hinge PD and limit gains (J,), capped so that the explicit substep stays stable
        (``capped_hinge_gains``), I the hinge's effective inertia: a lower bound from the two
        bones, plus the motor armature. With the default armature the caps do not bite at 1 cm voxels.
        """
        gains = capped_hinge_gains(self.config, self.layout.joint_inertia + self.config.joint_armature, self.dt)
        self.joint_ke_np = gains["target_ke"]
        """(J,) PD stiffness [N m / rad]."""
        self.joint_kd_np = gains["target_kd"]
        """(J,) PD damping [N m s / rad]."""
        self.limit_ke = gains["limit_ke"]
        """(J,) limit stiffness [N m / rad]."""
        self.limit_kd = gains["limit_kd"]
        """(J,) limit damping [N m s / rad]."""

    def _build_newton(self) -> None:
        """The Newton model: one world and one articulation per robot (``articulation.py``)."""
        lay, cfg = self.layout, self.config
        builder = newton.ModelBuilder(up_axis=newton.Axis.Z, gravity=(0.0, 0.0, cfg.gravity))
        gains = HingeGains(limit_ke=self.limit_ke, limit_kd=self.limit_kd, target_ke=0.0, target_kd=0.0,
                           armature=cfg.joint_armature)
        self.revolute_joint_ids: list[int] = []
        self.root_joint_ids: list[int] = []
        for r in range(self.robot_count):
            builder.begin_world(label=f"robot_{r}")
            body_ids, root, hinges = add_robot_articulation(builder, lay, r, gains)
            if body_ids != list(range(int(lay.bone_offset[r]), int(lay.bone_offset[r + 1]))):
                raise RuntimeError("Newton body indices do not follow the layout's bone order")
            self.root_joint_ids.append(root)
            self.revolute_joint_ids.extend(hinges)
            builder.end_world()
        self.newton: newton.Model = builder.finalize(device=self.device)
        """Newton's model of the bones and hinges (body_mass (B,) [kg], joint_q (coords,), ...)."""
        self.newton.particle_grid = None  # no particle-particle contact across worlds

    def _allocate(self) -> None:
        lay, cfg, dev = self.layout, self.config, self.device
        arr = lambda x, dtype: wp.array(np.ascontiguousarray(x), dtype=dtype, device=dev)  # noqa: E731
        model = self.newton
        q_start = model.joint_q_start.numpy()
        qd_start = model.joint_qd_start.numpy()
        rev = np.asarray(self.revolute_joint_ids)
        self.joint_count = len(self.revolute_joint_ids)
        self.joint_coord = arr(q_start[rev], wp.int32)
        """(J,) generalized coordinate of each hinge."""
        self.joint_dof = arr(qd_start[rev], wp.int32)
        """(J,) dof of each hinge."""
        self.root_dof = arr(qd_start[np.asarray(self.root_joint_ids)], wp.int32)
        """(R,) first dof of each robot's free root joint."""
        self.bone_start = arr(lay.bone_offset, wp.int32)
        """(R+1,) first bone of each robot."""
        self.root_bone = arr(lay.root_bone, wp.int32)
        """(R,) root bone of each robot (global index)."""
        # robot of every generalized coordinate / dof (articulation = world = robot)
        joint_world = model.joint_world.numpy()
        coord_robot = np.zeros(model.joint_coord_count, np.int32)
        dof_robot = np.zeros(model.joint_dof_count, np.int32)
        for jn in range(model.joint_count):
            coord_robot[q_start[jn] : q_start[jn + 1]] = joint_world[jn]
            dof_robot[qd_start[jn] : qd_start[jn + 1]] = joint_world[jn]
        self.coord_robot = arr(coord_robot, wp.int32)
        """(coords,) robot of each generalized coordinate."""
        self.dof_robot = arr(dof_robot, wp.int32)
        """(dofs,) robot of each dof."""
        self.coord_start = arr(_robot_start(coord_robot, self.robot_count, "coordinate"), wp.int32)
        """(R+1,) first generalized coordinate of each robot."""
        self.dof_start = arr(_robot_start(dof_robot, self.robot_count, "dof"), wp.int32)
        """(R+1,) first dof of each robot."""
        self.joint_start = arr(lay.joint_offset, wp.int32)
        """(R+1,) first hinge of each robot."""

        # lattice
        self.node_count = int(lay.voxel_robot.shape[0])
        self.node_mass = arr(lay.voxel_mass, wp.float32)
        """(V,) node mass [kg]."""
        self.node_robot = arr(lay.voxel_robot, wp.int32)
        """(V,) robot of each node."""
        self.node_body = arr(lay.voxel_bone, wp.int32)
        """(V,) bone of each node, -1 soft."""
        self.node_attached = arr(lay.voxel_attached, wp.int32)
        """(V,) nearest bone of each node (its own for bone nodes)."""
        self.wrench_node = arr(lay.wrench_node, wp.int32)
        """(W,) nodes whose forces reach a bone, sorted by that bone."""
        self.node_local = arr(lay.node_local, wp.vec3)
        """(V,) bone node position in its bone's frame [m] (0 for soft nodes)."""
        self.link_start = arr(lay.link_start, wp.int32)
        """(V+1,) CSR start of each node's links."""
        self.link_packed = arr(lay.link_packed, wp.int32)
        """(2S,) neighbour * 4 + kind of each link."""
        mode = cfg.spring_evaluation
        self.spring_evaluation: str = ("both_ends" if dev.is_cuda else "once") if mode == "auto" else mode
        """``once`` (springs into a buffer, then gathered) or ``both_ends`` (every node its own)."""
        empty = np.zeros(0, np.int32)  # the arrays of the path not taken
        cells = self.spring_evaluation == "both_ends"
        self.node_cell = arr(lay.node_cell if cells else empty, wp.int32)
        """(V,) each node's cell in ``cell_node`` (the ``both_ends`` path only)."""
        self.cell_node = arr(lay.cell_node if cells else empty, wp.int32)
        """(cells,) each robot's box of cells: node * 2 + (1 if bone), -1 empty (the ``both_ends`` path only)."""
        self.robot_neighbour_offset = arr(lay.robot_neighbour_offset.reshape(-1) if cells else empty, wp.int32)
        """(R * 26,) cell offset of each of a robot's 26 neighbour directions (the ``both_ends`` path only)."""
        self.neighbour_kind = arr(NEIGHBOUR_KIND, wp.int32)
        """(26,) spring kind of each neighbour direction (0 face, 1 edge, 2 corner)."""
        self.spring_count = int(lay.spring_a.shape[0])
        # the once-per-spring path needs the spring list and its incidences
        keep = self.spring_evaluation == "once"
        self.spring_start = arr(lay.spring_start if keep else empty, wp.int32)
        """(V+1,) CSR of the springs by first node: node a's are ``spring_start[a]:spring_start[a+1]``
        (empty on the both_ends path)."""
        self.spring_packed = arr(lay.spring_b * 4 + lay.spring_kind if keep else empty, wp.int32)
        """(S,) second node * 4 + kind (0 face, 1 edge, 2 corner) of each spring."""
        self.node_link = arr(lay.node_link if keep else empty, wp.int32)
        """(2S,) incident springs of each node in CSR order: spring * 2 + side."""
        lat = cfg.lattice_constants()
        self.link_rest = wp.vec3(*lat["rest"])
        """Rest length per spring kind [m]."""
        self.link_stiffness = wp.vec3(*lat["stiffness"])
        """Stiffness per spring kind [N/m]."""
        self.link_damping = wp.vec3(*lat["damping"])
        """Damping per spring kind [N s/m]."""
        self.contact = contact_params(cfg)
        """Terrain and contact constants (one ``ContactParams`` struct)."""

        # bone-lattice coupling and reductions
        self.bone_node = arr(lay.bone_node, wp.int32)
        """(bone nodes,) node indices sorted by bone."""
        self.chunk_body = arr(lay.chunk_body, wp.int32)
        """(C,) bone of each wrench chunk."""
        self.chunk_start = arr(lay.chunk_start, wp.int32)
        """(C+1,) first wrench node of each chunk."""
        self.body_chunk_start = arr(lay.body_chunk_start, wp.int32)
        """(B+1,) first chunk of each bone."""
        self.group_start = arr(lay.group_start, wp.int32)
        """(G+1,) first chunk of each group of the bone-wrench reduction."""
        self.body_group_start = arr(lay.body_group_start, wp.int32)
        """(B+1,) first group of each bone."""
        self.body_robot = arr(lay.bone_robot, wp.int32)
        """(B,) robot of each bone."""
        self.voxel_start = arr(lay.voxel_offset, wp.int32)
        """(R+1,) first node of each robot."""
        self.node_chunk_start = arr(lay.node_chunk_start, wp.int32)
        """(K+1,) node chunks of the per-robot sums."""
        self.robot_chunk_start = arr(lay.robot_chunk_start, wp.int32)
        """(R+1,) first node chunk of each robot."""

        # hinges
        self.joint_robot = arr(lay.joint_robot, wp.int32)
        """(J,) robot of each hinge."""
        self.joint_ke = arr(self.joint_ke_np, wp.float32)
        """(J,) PD stiffness [N m / rad]."""
        self.joint_kd = arr(self.joint_kd_np, wp.float32)
        """(J,) PD damping [N m s / rad]."""
        self.joint_lower = arr(lay.joint_lower, wp.float32)
        """(J,) lower limit [rad]."""
        self.joint_upper = arr(lay.joint_upper, wp.float32)
        """(J,) upper limit [rad]."""
        self.joint_parent_body = arr(lay.joint_parent, wp.int32)
        """(J,) parent bone of each hinge."""
        self.joint_anchor_local = arr(lay.joint_anchor - lay.bone_com[lay.joint_parent], wp.vec3)
        """(J,) hinge anchor in the parent bone's frame [m]."""
        self.joint_axis_local = arr(lay.joint_axis, wp.vec3)
        """(J,) unit hinge axis in the parent bone's frame."""

        # the initial state: the compiled pose at rest
        start = model.state()
        newton.eval_fk(model, model.joint_q, model.joint_qd, start)
        self.x_initial = arr(lay.voxel_position, wp.vec3)
        """(V,) initial node positions [m]."""
        self.joint_q_initial = wp.clone(model.joint_q)
        """(coords,) initial generalized coordinates."""
        self.body_q_initial = wp.clone(start.body_q)
        """(B,) initial bone poses (transform: COM position [m], quaternion xyzw)."""

    @property
    def body_count(self) -> int:
        """B, bones of the population."""
        return int(self.newton.body_count)

    @property
    def chunk_count(self) -> int:
        """K, node chunks of the per-robot sums."""
        return len(self.layout.node_chunk_start) - 1

    @property
    def capture_substeps(self) -> int:
        """Substeps after which the double buffers and the mass-matrix rebuilds are back in phase:
        lcm(2, mass-matrix interval) (``substeps`` is a multiple of it)."""
        return math.lcm(2, self.mass_matrix_interval)
