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
5. Newton's ``SolverFeatherstone`` advances the articulations from ``state_in`` to ``state_out``
   (its dense mass-matrix products replaced by structure-aware ones, ``_featherstone_step``),
6. one thread per robot (``hinge_stops``): the skeleton's angular momentum is recorded, then a hinge
   past its limit is put back on it with its outward rate zeroed (a hard stop behind
   Featherstone's limit spring, which the explicit bound k <= I / dt^2 keeps too soft to hold the
   tissue a bone carries); the bones' poses and twists follow from the joints (Newton's
   ``eval_fk``),
7. one thread per robot (``correct_momenta_and_hold_frozen``): after a stop the skeleton gets
   back its angular momentum from before it (a common rotation rate: the stop is internal), then
   Featherstone's O(dt^2)-per-step error in the bones' linear momentum is projected out (onto the
   prediction of 4); a frozen robot instead is held at its last healthy state.

The solver owns what only a substep needs: the contact history (``ContactState``, updated in
place), Newton's Featherstone solver and its ``Control`` (``joint_f`` (dofs,) [N m], the PD torques
of 4), and scratch buffers. It reads the robots' health (``RobotHealth``) and writes
their faults.
"""

from __future__ import annotations

import newton
import warp as wp

from eco.kernels import articulation, coupling, lattice, substep

from .mass_matrix import MassMatrixStructure
from .model import SimModel
from .state import ContactState, RobotHealth, SimControl, SimState

try:  # Newton's dense batched GEMM of the Featherstone mass matrix (see SimSolver._featherstone_step)
    from newton._src.solvers.featherstone.kernels import eval_dense_gemm_batched as _DENSE_GEMM
except ImportError:  # pragma: no cover - another Newton layout: its launches run unchanged
    _DENSE_GEMM = None


#: Warp types of the bone-wrench reduction's five sums, in the kernels' argument order.
WRENCH_SUM_TYPES = (wp.spatial_vector, wp.int32, wp.vec4, wp.mat33, wp.spatial_vector)


def _wrench_sums(count: int, device) -> list:
    """Zeroed arrays (count,) of the bone-wrench reduction's five sums (``WRENCH_SUM_TYPES``)."""
    return [wp.zeros(count, dtype, device=device) for dtype in WRENCH_SUM_TYPES]


class SimSolver:
    """Advances a ``SimState`` by one substep (see the module docstring)."""

    def __init__(self, model: SimModel, health: RobotHealth):
        self.model = model
        self.health = health
        self.featherstone = newton.solvers.SolverFeatherstone(
            model.newton, angular_damping=0.0, update_mass_matrix_interval=model.mass_matrix_interval)
        """Newton's Featherstone solver of the bones (its mass matrix ``M`` and Jacobian ``J``)."""
        self.control = model.newton.control()
        """Newton's control: ``joint_f`` (dofs,) generalized forces [N m], the PD torques."""
        self.contact = ContactState(model)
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
        fs = self.featherstone
        structured = model.config.block_mass_product and _DENSE_GEMM is not None and hasattr(fs, "M")
        self.mass_structure = MassMatrixStructure(model.newton, fs) if structured else None
        """Index arrays of the structure-aware P = M J and H = J^T P (None: Newton's dense products)."""

    def reset(self) -> None:
        """No contact history, no generalized forces."""
        self.contact.reset(self.model)
        self.control.joint_f.zero_()

    def step(self, state_in: SimState, state_out: SimState, control: SimControl, dt: float) -> None:
        """Advance ``state_in`` by one substep of ``dt`` [s] into ``state_out`` (the model's gains
        are capped for ``model.dt``); also writes the bone nodes of ``state_in``, the bones'
        ``body_f``, the contact history and the robots' faults."""
        m, dev, health, contact = self.model, self.model.device, self.health, self.contact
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
        wp.launch(substep.pd_torques_and_predicted_momentum, dim=m.robot_count, device=dev,
                  inputs=[m.joint_start, control.target, m.joint_coord, m.joint_dof, m.joint_lower, m.joint_upper,
                          health.frozen, s_in.joint_q, s_in.joint_qd, m.joint_ke, m.joint_kd, m.torque_limit,
                          project, m.bone_start, body_mass, s_in.body_qd, s_in.body_f, m.gravity, dt],
                  outputs=[health.fault, self.control.joint_f, self.momentum_predicted])
        self._featherstone_step(s_in, s_out, dt)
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

    def _featherstone_step(self, s_in, s_out, dt: float) -> None:
        """Newton's Featherstone step, with its two dense mass-matrix products, P = M J and
        H = J^T P, replaced by the structure-aware ones (``kernels/articulation.py``, one thread
        per entry, only the nonzero terms of the dense sums, in their order: the same P and H
        bit for bit). Only those two launches, recognised by their kernel, flags and the
        solver's own M, J, P, H and offsets, are redirected; any other (or a Newton that forms
        H differently) runs as Newton launches it. ``SimConfig.block_mass_product`` False leaves
        the solver alone."""
        solver, structure = self.featherstone, self.mass_structure
        if structure is None:
            solver.step(s_in, s_out, self.control, None, dt)
            return
        launch = wp.launch

        def redirected(kernel, dim=None, inputs=(), *args, **kwargs):
            outputs = kwargs.get("outputs") or [None]
            if kernel is _DENSE_GEMM and len(inputs) == 10 and inputs[4] is False and not args:
                starts = inputs[5:8]
                if (inputs[3] is False and inputs[8] is solver.M and inputs[9] is solver.J
                        and outputs[0] is solver.P and starts[0] is solver.articulation_M_start
                        and starts[1] is solver.articulation_J_start and starts[2] is starts[1]):
                    return launch(articulation.sparse_mass_product, dim=solver.P.shape[0],
                                  inputs=[structure.p_terms, solver.M, solver.J], outputs=[solver.P],
                                  device=kwargs.get("device"))
                if (inputs[3] is True and inputs[8] is solver.J and inputs[9] is solver.P
                        and outputs[0] is solver.H and starts[0] is solver.articulation_J_start
                        and starts[1] is starts[0] and starts[2] is solver.articulation_H_start):
                    return launch(articulation.sparse_mass_matrix, dim=solver.H.shape[0],
                                  inputs=[structure.h_terms, structure.h_body_start, structure.h_body_row,
                                          solver.J, solver.P], outputs=[solver.H], device=kwargs.get("device"))
            return launch(kernel, dim, inputs, *args, **kwargs)

        wp.launch = redirected
        try:
            solver.step(s_in, s_out, self.control, None, dt)
        finally:
            wp.launch = launch
