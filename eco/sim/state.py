"""What changes while the simulation runs (Newton's ``State`` and ``Control``).

- ``SimState``: one time level of the population, double buffered by the simulation (the solver
  reads one and writes the other): lattice node positions and velocities and Newton's state of
  the bones (poses, twists, wrenches, generalized coordinates and velocities).
- ``ContactState``: the node-terrain contact history every substep updates in place (each node
  its own entry): friction anchors and the mass each bone's touching nodes carry.
- ``RobotHealth``: per-robot fault flags, the frozen latch and the last healthy state that a
  frozen robot is held at.
- ``SimControl``: the hinge target angles, the only input of a period.

Shapes: R robots, V nodes, B bones, J hinges; coords / dofs Newton's generalized coordinates
(7 per root + 1 per hinge) and velocities (6 + 1). float32, SI units.
"""

from __future__ import annotations

import warp as wp

from .model import SimModel


class SimState:
    """One time level: ``x`` (V,) vec3 node positions [m], ``v`` (V,) vec3 node velocities
    [m/s], and ``body``, Newton's ``State`` of the bones: ``body_q`` (B,) transforms (COM
    position [m], quaternion xyzw), ``body_qd`` (B,) spatial vectors (COM linear [m/s], angular
    [rad/s]), ``body_f`` (B,) wrenches on the bones [N, N m] (filled by the solver),
    ``joint_q`` (coords,), ``joint_qd`` (dofs,). Bone nodes' ``x`` / ``v`` follow their bones."""

    def __init__(self, model: SimModel):
        dev = model.device
        self.x = wp.clone(model.x_initial)
        self.v = wp.zeros(model.node_count, wp.vec3, device=dev)
        self.body = model.newton.state()

    def reset(self, model: SimModel) -> None:
        """The initial pose at rest, no forces."""
        wp.copy(self.body.joint_q, model.joint_q_initial)
        self.body.joint_qd.zero_()
        wp.copy(self.body.body_q, model.body_q_initial)
        self.body.body_qd.zero_()
        self.body.body_f.zero_()
        wp.copy(self.x, model.x_initial)
        self.v.zero_()


class ContactState:
    """Contact history, updated in place every substep: ``anchor`` (V,) vec4 (friction anchor
    xyz [m], w 0 no contact, 1 sticking, 2 sliding; ``kernels/contact.py``) and
    ``carried_mass`` (B,) [kg], each bone's mass shared among its nodes that touched the terrain
    in the last substep (the bone's mass when none did)."""

    def __init__(self, model: SimModel):
        self.anchor = wp.zeros(model.node_count, wp.vec4, device=model.device)
        self.carried_mass = wp.clone(model.newton.body_mass)

    def reset(self, model: SimModel) -> None:
        """No contact anywhere."""
        self.anchor.zero_()
        wp.copy(self.carried_mass, model.newton.body_mass)


class RobotHealth:
    """``fault`` (R,) int32 set when a robot's state or input is non-finite or exploded;
    ``frozen`` (R,) int32 the latch of ``fault`` at a period's end (a frozen robot no longer
    moves); the last healthy state of each robot, to hold a frozen one at: ``x_saved`` (V,),
    ``joint_q_saved`` (coords,), ``body_q_saved`` (B,)."""

    def __init__(self, model: SimModel):
        dev = model.device
        self.fault = wp.zeros(model.robot_count, wp.int32, device=dev)
        self.frozen = wp.zeros(model.robot_count, wp.int32, device=dev)
        self.x_saved = wp.clone(model.x_initial)
        self.joint_q_saved = wp.clone(model.joint_q_initial)
        self.body_q_saved = wp.clone(model.body_q_initial)

    def reset(self, model: SimModel) -> None:
        """Every robot healthy, saved at its initial state."""
        wp.copy(self.x_saved, model.x_initial)
        wp.copy(self.joint_q_saved, model.joint_q_initial)
        wp.copy(self.body_q_saved, model.body_q_initial)
        self.fault.zero_()
        self.frozen.zero_()


class SimControl:
    """``target`` (J,) float32 hinge target angles [rad], read by every substep of a period
    (clamped to the hinge limits by the PD kernel; a non-finite target faults its robot)."""

    def __init__(self, model: SimModel):
        self.target = wp.zeros(model.joint_count, wp.float32, device=model.device)

    def reset(self) -> None:
        """Targets zero (the compiled pose)."""
        self.target.zero_()
