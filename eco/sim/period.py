"""The end of a control period: fault checks and the observation buffers.

``PeriodEnd.launch(state)`` (on the period's final ``SimState``): bone nodes are placed on their
bones, robots with a non-finite or exploded node or bone are flagged, the flags latch into
``state.health.frozen``, healthy robots are saved (``state.health``) and frozen ones restored,
and the observation buffers are refreshed (strain, hinge angles / anchors / axes in the world, per-robot centre of
mass and low-voxel fraction).

Buffers (float32, SI units; R robots, V nodes, J hinges, K node chunks): ``voxel_strain`` (V,)
mean |engineering strain| of a node's links [-]; ``joint_angle`` (J,) [rad]; ``joint_anchor``
(J,) vec3 [m]; ``joint_axis`` (J,) unit vec3; ``robot_com`` (R,) vec3 [m];
``robot_low_fraction`` (R,) [-]; ``summary_weighted`` (K,) vec4 and ``summary_low`` (K,) int32
the chunked partial sums behind the last two.
"""

from __future__ import annotations

import warp as wp

from eco.kernels import coupling, joints, lattice, robots

from .model import SimModel
from .state import SimState


class PeriodEnd:
    """The end-of-period kernels of a model and their output buffers (module docstring)."""

    def __init__(self, model: SimModel):
        self.model = model
        dev, R, J, V = model.device, model.robot_count, model.joint_count, model.node_count
        self.voxel_strain = wp.zeros(V, wp.float32, device=dev)
        self.joint_angle = wp.zeros(J, wp.float32, device=dev)
        self.joint_anchor = wp.zeros(J, wp.vec3, device=dev)
        self.joint_axis = wp.zeros(J, wp.vec3, device=dev)
        self.robot_com = wp.zeros(R, wp.vec3, device=dev)
        self.robot_low_fraction = wp.zeros(R, wp.float32, device=dev)
        self.summary_weighted = wp.zeros(model.chunk_count, wp.vec4, device=dev)
        self.summary_low = wp.zeros(model.chunk_count, wp.int32, device=dev)

    def launch(self, state: SimState) -> None:
        """Fault checks, freeze / restore (``state.health``), observations of ``state`` (see the
        module docstring)."""
        m, health, dev, cfg = self.model, state.health, self.model.device, self.model.config
        s, x, v = state.body, state.x, state.v
        newton_model = m.newton
        wp.launch(coupling.bone_node_kinematics, dim=m.bone_node.shape[0], device=dev,
                  inputs=[m.bone_node, m.node_body, m.node_local, s.body_q, s.body_qd], outputs=[x, v])
        # faults: flag, latch into frozen, then save the healthy / restore the frozen
        wp.launch(robots.detect_node_faults, dim=m.node_count, device=dev,
                  inputs=[x, v, m.node_robot, cfg.fault_max_distance, cfg.fault_max_speed],
                  outputs=[health.fault])
        wp.launch(robots.detect_body_faults, dim=m.body_count, device=dev,
                  inputs=[s.body_q, s.body_qd, m.body_robot, cfg.fault_max_distance, cfg.fault_max_speed],
                  outputs=[health.fault])
        wp.launch(robots.latch_faults, dim=m.robot_count, device=dev, inputs=[health.fault, health.frozen])
        wp.launch(robots.snapshot_or_restore_nodes, dim=m.node_count, device=dev,
                  inputs=[m.node_robot, health.frozen, x, v, health.x_saved])
        wp.launch(robots.snapshot_or_restore_coords, dim=newton_model.joint_coord_count, device=dev,
                  inputs=[m.coord_robot, health.frozen, s.joint_q, health.joint_q_saved])
        wp.launch(robots.hold_frozen_dofs, dim=newton_model.joint_dof_count, device=dev,
                  inputs=[m.dof_robot, health.frozen], outputs=[s.joint_qd])
        wp.launch(robots.snapshot_or_restore_bodies, dim=m.body_count, device=dev,
                  inputs=[m.body_robot, health.frozen, s.body_q, s.body_qd, health.body_q_saved])
        # observations
        wp.launch(lattice.lattice_strain, dim=m.node_count, device=dev,
                  inputs=[x, m.link_start, m.link_packed, m.link_rest], outputs=[self.voxel_strain])
        wp.launch(joints.joint_observe, dim=m.joint_count, device=dev,
                  inputs=[m.joint_coord, m.joint_parent_body, m.joint_anchor_local, m.joint_axis_local,
                          s.joint_q, s.body_q],
                  outputs=[self.joint_angle, self.joint_anchor, self.joint_axis])
        wp.launch(robots.robot_summary_partial, dim=self.summary_low.shape[0], device=dev,
                  inputs=[m.node_chunk_start, x, m.node_mass, cfg.low_height],
                  outputs=[self.summary_weighted, self.summary_low])
        wp.launch(robots.robot_summary, dim=m.robot_count, device=dev,
                  inputs=[m.robot_chunk_start, m.voxel_start, self.summary_weighted, self.summary_low],
                  outputs=[self.robot_com, self.robot_low_fraction])
