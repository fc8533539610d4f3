"""What changes while the simulation runs (Newton's ``State`` and ``Control``).

- ``SimState``: one time level of the population, double buffered by the simulation (the solver
  reads one and writes the other): lattice node positions and velocities, Newton's state of the
  bones (poses, twists, wrenches, generalized coordinates and velocities), and two records of
  history that every substep reads and updates in place: ``contact`` and ``health``.
- ``ContactState``: the node-terrain contact history (each node its own entry): friction anchors
  and the mass each bone's touching nodes carry.
- ``RobotHealth``: per-robot fault flags, the frozen latch and the last healthy state that a
  frozen robot is held at.
- ``SimControl``: the hinge target angles, the only input of a period.

The two time levels of a double buffer share one ``contact`` and one ``health``
(``SimState(model, share_history_with=other)``): the kernels update them in place, so carrying
them from ``state_in`` to ``state_out`` costs nothing and a captured graph replays the same
buffers. A state with its own (``SimState(model)``) gets a copy of ``state_in``'s at the start of
``SimSolver.step`` (``SimState.carry_history``).

Shapes: R robots, V nodes, B bones, J hinges; coords / dofs Newton's generalized coordinates
(7 per root + 1 per hinge) and velocities (6 + 1). float32, SI units.
"""

from __future__ import annotations

import warp as wp

from .model import SimModel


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

    def assign(self, other: ContactState) -> None:
        """Copy ``other``'s history into this one (device copies, no reallocation)."""
        wp.copy(self.anchor, other.anchor)
        wp.copy(self.carried_mass, other.carried_mass)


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

    def assign(self, other: RobotHealth) -> None:
        """Copy ``other``'s flags and saved states into this one (device copies, no reallocation)."""
        for name in ("fault", "frozen", "x_saved", "joint_q_saved", "body_q_saved"):
            wp.copy(getattr(self, name), getattr(other, name))


class SimState:
    """One time level: ``x`` (V,) vec3 node positions [m], ``v`` (V,) vec3 node velocities
    [m/s], and ``body``, Newton's ``State`` of the bones: ``body_q`` (B,) transforms (COM
    position [m], quaternion xyzw), ``body_qd`` (B,) spatial vectors (COM linear [m/s], angular
    [rad/s]), ``body_f`` (B,) wrenches on the bones [N, N m] (filled by the solver),
    ``joint_q`` (coords,), ``joint_qd`` (dofs,). Bone nodes' ``x`` / ``v`` follow their bones.

    ``contact`` (``ContactState``) and ``health`` (``RobotHealth``): the history every substep
    reads and updates in place; ``share_history_with`` another state makes this one refer to that
    state's (the double buffer of a simulation), otherwise the state allocates its own.
    """

    def __init__(self, model: SimModel, share_history_with: SimState | None = None):
        dev = model.device
        self.x = wp.clone(model.x_initial)
        self.v = wp.zeros(model.node_count, wp.vec3, device=dev)
        self.body = model.newton.state()
        shared = share_history_with
        self.contact: ContactState = shared.contact if shared is not None else ContactState(model)
        """The node-terrain contact history (shared with ``share_history_with``)."""
        self.health: RobotHealth = shared.health if shared is not None else RobotHealth(model)
        """Faults, the frozen latch and the last healthy state (shared with ``share_history_with``)."""

    def reset(self, model: SimModel) -> None:
        """The initial pose at rest, no forces, no contact, every robot healthy."""
        wp.copy(self.body.joint_q, model.joint_q_initial)
        self.body.joint_qd.zero_()
        wp.copy(self.body.body_q, model.body_q_initial)
        self.body.body_qd.zero_()
        self.body.body_f.zero_()
        wp.copy(self.x, model.x_initial)
        self.v.zero_()
        self.contact.reset(model)
        self.health.reset(model)

    def carry_history(self, state_in: SimState) -> None:
        """Make this state's contact history and health ``state_in``'s: nothing when they are
        shared, device copies otherwise."""
        if self.contact is not state_in.contact:
            self.contact.assign(state_in.contact)
        if self.health is not state_in.health:
            self.health.assign(state_in.health)


class SimControl:
    """``target`` (J,) float32 hinge target angles [rad], read by every substep of a period
    (clamped to the hinge limits by the PD kernel; a non-finite target faults its robot)."""

    def __init__(self, model: SimModel):
        self.target = wp.zeros(model.joint_count, wp.float32, device=model.device)

    def reset(self) -> None:
        """Targets zero (the compiled pose)."""
        self.target.zero_()
