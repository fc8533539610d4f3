"""The solver: one substep of the coupled soft lattice and bones, ``step(state_in, state_out, control, dt)``.

A substep (``SimSolver.step``), every launch on the model's device:

1. bone nodes follow their bones (``bone_node_kinematics``; writes ``state_in``'s bone nodes),
2. every node gathers its springs', gravity and terrain-contact forces (stick-slip friction
   anchors, ``kernels/contact.py``) and soft nodes integrate into ``state_out``; springs are
   evaluated once into a buffer (``lattice_link_forces`` + ``lattice_step``, CPU default) or at
   both ends inside the node kernel (``lattice_step_cells``, CUDA default: each node finds its
   neighbours in its robot's box of cells),
3. forces on bone nodes are reduced into that bone's ``body_f`` (``bone_wrench_*``, chunked, no
   atomics), with the reaction of the tissue damping of the soft nodes attached to it: the
   damping is implicit (backward Euler of the bone and its soft nodes with the bone's own mass
   and inertia, ``kernels/coupling.py``, stable for every mass ratio), and
   ``tissue_damping_apply`` then damps the soft nodes of ``state_out`` toward their bone's
   implicit motion,
4. one thread per robot (``pd_torques_and_predicted_momentum``, ``kernels/substep.py``): PD
   torques toward ``control.target``, clamped to the torque limit, go into ``joint_f``, and the
   bones' linear momentum after the step is predicted from their forces (``kernels/momentum.py``,
   ``SimConfig.momentum_projection``),
5. Newton's Featherstone solver advances the articulations from ``state_in`` to ``state_out``
   (``StructuredFeatherstone``, ``mass_matrix.py``: Newton's step with its two dense
   mass-matrix products formed from their nonzero terms; ``SolverFeatherstone`` itself when
   ``SimConfig.block_mass_product`` is False); with ``SimConfig.rigid_solver = "fused"`` eco's
   ``FusedFeatherstone`` (``articulation_solver.py``) computes the same step in one launch
   (one thread per robot) instead of Newton's ~15,
6. one thread per robot (``hinge_stops``): the skeleton's angular momentum is recorded, then a hinge
   past its limit is put back on it with its outward rate zeroed (a hard stop behind
   Featherstone's limit spring, which the explicit bound k <= I / dt^2 keeps too soft to hold the
   tissue a bone carries); the bones' poses and twists follow from the joints (Newton's
   ``eval_fk``),
7. one thread per robot (``correct_momenta_and_hold_frozen``): after a stop the skeleton gets
   back its angular momentum from before it (a common rotation rate: the stop is internal), then
   Featherstone's O(dt^2)-per-step error in the bones' linear momentum is projected out (onto the
   prediction of 4); a frozen robot instead is held at its last healthy state.

With ``rigid_solver = "fused"`` steps 4 to 7 are one launch (``rigid_substep_fused``, one thread
per robot: articulation = robot): the same ``@wp.func`` as the separate kernels, in the same
order, writing the same buffers, and the fused step's own forward kinematics
(``articulation_fk``, Newton's ``eval_fk`` operation for operation) for the robots a stop moved;
on the CPU it equals the separate launches bit for bit (``tests/test_fused_substep.py``).

A substep reads only its arguments and the model: ``state_in`` (nodes, bones, and the contact
history and robot health it carries, ``state.py``) and ``control.target``; it writes
``state_out`` and, in place, the history (``state_out.contact``, the faults of
``state_out.health``), the bone nodes and ``body_f`` of ``state_in``. The solver owns only what
a substep computes and then forgets: the Featherstone solver (with its mass matrix, which it
reuses for ``SimConfig.mass_matrix_interval`` substeps), its ``Control``
(``featherstone_control.joint_f`` (dofs,) [N m], the PD torques of 4) and scratch buffers.
"""

from __future__ import annotations

import newton
import warp as wp

from eco.kernels import coupling, lattice, substep

from .articulation_solver import FusedFeatherstone
from .mass_matrix import StructuredFeatherstone
from .model import SimModel
from .state import SimControl, SimState

#: Warp types of the bone-wrench reduction's five sums, in the kernels' argument order.
WRENCH_SUM_TYPES = (wp.spatial_vector, wp.int32, wp.vec4, wp.mat33, wp.spatial_vector)


def _wrench_sums(count: int, device) -> list:
    """Zeroed arrays (count,) of the bone-wrench reduction's five sums (``WRENCH_SUM_TYPES``)."""
    return [wp.zeros(count, dtype, device=device) for dtype in WRENCH_SUM_TYPES]


class SimSolver:
    """Advances a ``SimState`` by one substep (see the module docstring)."""

    def __init__(self, model: SimModel):
        self.model = model
        if model.config.rigid_solver == "fused":
            self.featherstone = FusedFeatherstone(model.newton, update_mass_matrix_interval=model.mass_matrix_interval)
        else:
            structured = model.config.block_mass_product and StructuredFeatherstone.supported()
            featherstone = StructuredFeatherstone if structured else newton.solvers.SolverFeatherstone
            self.featherstone = featherstone(
                model.newton, angular_damping=0.0, update_mass_matrix_interval=model.mass_matrix_interval)
        """The Featherstone solver of the bones, ``step(state_in, state_out, control, None, dt)``:
        Newton's (its mass matrix ``M`` and Jacobian ``J``; a ``StructuredFeatherstone`` when
        ``SimConfig.block_mass_product`` and Newton allows it), or eco's ``FusedFeatherstone``
        when ``SimConfig.rigid_solver`` is ``fused``."""
        self.featherstone_control = model.newton.control()
        """Newton's control of ``featherstone``: ``joint_f`` (dofs,) generalized forces [N m],
        the PD torques of the last substep."""
        dev, lay = model.device, model.layout
        keep = model.spring_evaluation == "once"
        self.spring_force = wp.zeros(model.spring_count if keep else 0, wp.vec3, device=dev)
        """(S,) force of each spring on its first node [N] (the ``once`` path only)."""
        self.node_force = wp.zeros(model.node_count, wp.vec3, device=dev)
        """(V,) force each node passes to a bone [N]."""
        self.chunk_sums = _wrench_sums(len(lay.chunk_body), dev)
        """The bone-wrench reduction's five sums per chunk (C,) (``bone_wrench_partial``): the bone
        nodes' wrench (sum f, sum r x f) [N, N m], their touching nodes, and the soft nodes'
        (sum m r, sum m) [kg m, kg], sum m (|r|^2 I - r r^T) [kg m^2] and (sum m v, sum m r x v)
        before the tissue damping."""
        self.wrench_partial, self.partial_contacts = self.chunk_sums[:2]
        self.group_sums = _wrench_sums(len(lay.group_start) - 1, dev)
        """The same five added up per group of chunks (G,) (``bone_wrench_group``, ``SimConfig.wrench_group``)."""
        self.angular_before_stop = wp.zeros(model.robot_count, wp.vec3, device=dev)
        """(R,) each skeleton's angular momentum before the hinge stops [kg m^2/s]."""
        self.robot_stopped = wp.zeros(model.robot_count, wp.bool, device=dev)
        """(R,) True when a hinge of the robot was stopped in this substep (``hinge_stops``): the mask of
        the forward kinematics after the stops."""
        self.damped_twist = wp.zeros(model.body_count, wp.spatial_vector, device=dev)
        """(B,) each bone's implicit twist of the tissue damping (``bone_wrench_sum``) [m/s, rad/s]."""
        self.momentum_predicted = wp.zeros(model.robot_count, wp.vec3, device=dev)
        """(R,) the bones' linear momentum after the step that the forces predict [kg m/s]."""
        self._one_rigid_launch = isinstance(self.featherstone, FusedFeatherstone)
        """Steps 4-7 in one launch (``rigid_substep_fused``), with the fused solver; False (tests
        only) launches them one by one around ``featherstone.step``, as with Newton's solver."""

    def reset(self) -> None:
        """No generalized forces."""
        self.featherstone_control.joint_f.zero_()

    def step(self, state_in: SimState, state_out: SimState, control: SimControl, dt: float) -> None:
        """Advance ``state_in`` by one substep of ``dt`` [s] into ``state_out`` (the model's gains
        are capped for ``model.dt``). ``state_out`` carries ``state_in``'s contact history and
        health on (shared, or copied first: ``SimState.carry_history``) and the substep updates
        them in place (anchors, carried masses, faults); it also writes the bone nodes and the
        bones' ``body_f`` of ``state_in``."""
        state_out.carry_history(state_in)
        m, dev = self.model, self.model.device
        health, contact, joint_f = state_out.health, state_out.contact, self.featherstone_control.joint_f
        s_in, s_out = state_in.body, state_out.body
        x, v = state_in.x, state_in.v
        wp.launch(coupling.bone_node_kinematics, dim=m.bone_node.shape[0], device=dev,
                  inputs=[m.bone_node, m.node_body, m.node_local, s_in.body_q, s_in.body_qd],
                  outputs=[x, v])
        contact_inputs = [dt, m.contact, contact.anchor]
        node_inputs = [x, v, m.node_mass, m.node_body, m.node_robot, health.frozen, contact.carried_mass]
        if m.spring_evaluation == "once":
            wp.launch(lattice.lattice_link_forces, dim=m.node_count, device=dev,
                      inputs=[x, v, m.spring_start, m.spring_packed, m.link_rest, m.link_stiffness, m.link_damping],
                      outputs=[self.spring_force])
            wp.launch(lattice.lattice_step, dim=m.node_count, device=dev,
                      inputs=[*node_inputs, m.link_start, m.node_link, self.spring_force, m.gravity, *contact_inputs],
                      outputs=[state_out.x, state_out.v, self.node_force])
        else:
            wp.launch(lattice.lattice_step_cells, dim=m.node_count, device=dev,
                      inputs=[*node_inputs, m.node_cell, m.cell_node, m.robot_neighbour_offset, m.neighbour_kind,
                              m.link_rest, m.link_stiffness, m.link_damping, m.gravity, *contact_inputs],
                      outputs=[state_out.x, state_out.v, self.node_force])
        partial_inputs = [m.chunk_body, m.chunk_start, m.wrench_node, m.node_body, m.node_mass, x, state_out.v,
                          self.node_force, contact.anchor, s_in.body_q]
        threads = m.config.wrench_threads
        if threads > 1:
            wp.launch_tiled(coupling.bone_wrench_partial_block, dim=[m.chunk_body.shape[0]], block_dim=threads,
                            device=dev, inputs=partial_inputs, outputs=self.chunk_sums)
        else:
            wp.launch(coupling.bone_wrench_partial, dim=m.chunk_body.shape[0], device=dev, inputs=partial_inputs,
                      outputs=self.chunk_sums)
        wp.launch(coupling.bone_wrench_group, dim=m.group_start.shape[0] - 1, device=dev,
                  inputs=[m.group_start, *self.chunk_sums], outputs=self.group_sums)
        wp.launch(coupling.bone_wrench_sum, dim=m.body_count, device=dev,
                  inputs=[m.body_group_start, *self.group_sums, m.newton.body_mass,
                          m.newton.body_inertia, s_in.body_q, s_in.body_qd, m.tissue_damping, m.gravity, dt],
                  outputs=[s_in.body_f, contact.carried_mass, self.damped_twist])
        if m.tissue_damping > 0.0:
            wp.launch(coupling.tissue_damping_apply, dim=m.node_count, device=dev,
                      inputs=[m.node_body, m.node_attached, m.node_robot, health.frozen, x, s_in.body_q,
                              self.damped_twist, m.tissue_damping, dt],
                      outputs=[state_out.x, state_out.v])
        project = int(m.config.momentum_projection)
        body_mass, body_inertia = m.newton.body_mass, m.newton.body_inertia
        if self._one_rigid_launch:
            fused = self.featherstone
            refresh = fused.begin_step()
            wp.launch(substep.rigid_substep_fused, dim=m.robot_count, device=dev,
                      inputs=[m.bone_start, m.joint_start, m.coord_start, m.dof_start, m.root_bone, m.root_dof,
                              m.joint_coord, m.joint_dof, m.joint_lower, m.joint_upper, m.joint_ke, m.joint_kd,
                              m.torque_limit, project, m.gravity, control.target, health.frozen, health.joint_q_saved,
                              health.body_q_saved, *fused.model_inputs, s_in.joint_q, s_in.joint_qd, s_in.body_qd,
                              s_in.body_f, dt, refresh],
                      outputs=[health.fault, joint_f, self.momentum_predicted, s_in.body_q, fused.L,
                               self.angular_before_stop, self.robot_stopped, s_out.joint_q, s_out.joint_qd,
                               s_out.body_q, s_out.body_qd])
            return
        wp.launch(substep.pd_torques_and_predicted_momentum, dim=m.robot_count, device=dev,
                  inputs=[m.joint_start, control.target, m.joint_coord, m.joint_dof, m.joint_lower, m.joint_upper,
                          health.frozen, s_in.joint_q, s_in.joint_qd, m.joint_ke, m.joint_kd, m.torque_limit,
                          project, m.bone_start, body_mass, s_in.body_qd, s_in.body_f, m.gravity, dt],
                  outputs=[health.fault, joint_f, self.momentum_predicted])
        self.featherstone.step(s_in, s_out, self.featherstone_control, None, dt)
        # hinge stops: angles back on their limits, outward rates zeroed, the bones' poses and
        # twists from the joints, and the skeleton's angular momentum as it was (an internal stop)
        wp.launch(substep.hinge_stops, dim=m.robot_count, device=dev,
                  inputs=[m.bone_start, m.joint_start, body_mass, body_inertia, s_out.body_q, s_out.body_qd,
                          m.joint_coord, m.joint_dof, m.joint_lower, m.joint_upper, health.frozen],
                  outputs=[self.angular_before_stop, s_out.joint_q, s_out.joint_qd, self.robot_stopped])
        # only the robots a stop moved: the others' poses and twists are the step's own kinematics
        newton.eval_fk(m.newton, s_out.joint_q, s_out.joint_qd, s_out, mask=self.robot_stopped)
        # then the momentum corrections, and frozen robots stay where they were
        wp.launch(substep.correct_momenta_and_hold_frozen, dim=m.robot_count, device=dev,
                  inputs=[m.bone_start, m.coord_start, m.dof_start, m.root_bone, m.root_dof, body_mass, body_inertia,
                          self.angular_before_stop, self.robot_stopped, project, self.momentum_predicted,
                          health.frozen, health.joint_q_saved, health.body_q_saved],
                  outputs=[s_out.body_q, s_out.body_qd, s_out.joint_q, s_out.joint_qd])
