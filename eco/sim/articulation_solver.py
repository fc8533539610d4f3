"""eco's own Featherstone step of the skeletons: Newton's ``SolverFeatherstone`` physics in one launch.

``FusedFeatherstone(model, update_mass_matrix_interval=k).step(state_in, state_out, control,
None, dt)`` computes what ``newton.solvers.SolverFeatherstone(model, angular_damping=0.0,
update_mass_matrix_interval=k).step`` computes for the articulations eco builds
(``articulation.py``), one thread per articulation in one kernel
(``kernels/featherstone_fused.py: featherstone_step``) instead of Newton's ~15 launches per
substep, each a serial chain of a few dozen threads (``SimConfig.rigid_solver = "fused"``).
``SimSolver`` runs the same step (``featherstone_articulation``) inside its one launch of
steps 4-7 of a substep (``kernels/substep.py: rigid_substep_fused``), with ``begin_step`` and
``model_inputs``; ``step`` is the step alone.

It writes what Newton's step writes and eco reads: ``state_in.body_q`` (the forward kinematics of
``state_in.joint_q``), ``state_out.joint_q``, ``joint_qd`` (Newton's public convention: a free
root's linear velocity is its COM's, world frame), ``body_q`` and ``body_qd`` (COM twists, world
frame). The joint-space mass matrix is rebuilt (and factored) at every ``update_mass_matrix_interval``-th
call, counted from the first as Newton counts them, and reused in between: a captured graph
replays the choice made at capture time, as Newton's does. The factor lives in ``L``
(articulations, ``MAX_DOFS``, ``MAX_DOFS``).

Only the structure eco's articulations have is supported, and anything else is refused at
construction with a ``ConfigError`` naming what differs (never a silent fallback): every
articulation a FREE root joint on the world followed by REVOLUTE joints in topological order, one
body per joint, at most ``MAX_BODIES`` bodies; body COMs at the body origins; no Newton PD
targets (``joint_target_ke`` / ``kd`` 0: eco's PD arrives as ``joint_f``), no joint stiffness,
no kinematic bodies, no mimic joints, no particles. Joint damping, limits (Newton's limit
spring ke / kd), armature, gravity, ``body_f`` and ``joint_f`` (the root's as a COM wrench) are
applied as Newton applies them.
"""

from __future__ import annotations

import newton
import numpy as np
import warp as wp

from eco.config import ConfigError
from eco.kernels import featherstone_fused
from eco.kernels.featherstone_fused import MAX_BODIES, MAX_DOFS


def check_fused_articulations(model: newton.Model) -> None:
    """Refuse (``ConfigError``, one line) a Newton model whose articulations the fused step does
    not compute as Newton does (module docstring)."""
    if model.particle_count:
        raise ConfigError("rigid_solver 'fused' steps articulations only; this Newton model has particles")
    if model.joint_count == 0 or model.articulation_count == 0:
        raise ConfigError("rigid_solver 'fused' needs at least one articulation")
    jtype = model.joint_type.numpy()
    parent = model.joint_parent.numpy()
    child = model.joint_child.numpy()
    ancestor = model.joint_ancestor.numpy()
    q_start = model.joint_q_start.numpy()
    qd_start = model.joint_qd_start.numpy()
    start = model.articulation_start.numpy()[: model.articulation_count]
    end = model.articulation_end.numpy()
    if start[0] != 0 or end[-1] != model.joint_count or np.any(start[1:] != end[:-1]):
        raise ConfigError("rigid_solver 'fused': every joint must belong to one articulation, in order")
    free, revolute = int(newton.JointType.FREE), int(newton.JointType.REVOLUTE)
    for a, (j0, j1) in enumerate(zip(start, end)):
        bodies = int(j1 - j0)
        if bodies > MAX_BODIES:
            raise ConfigError(f"rigid_solver 'fused' holds at most {MAX_BODIES} bodies per articulation "
                              f"(MAX_BODIES, kernels/featherstone_fused.py); articulation {a} has {bodies}")
        if jtype[j0] != free or parent[j0] != -1:
            raise ConfigError(f"rigid_solver 'fused': articulation {a} must start with a FREE joint on the world")
        for j in range(j0 + 1, j1):
            if jtype[j] != revolute or not (j0 <= ancestor[j] < j) or child[ancestor[j]] != parent[j]:
                raise ConfigError(f"rigid_solver 'fused': joint {j} of articulation {a} must be a REVOLUTE joint "
                                  "whose parent body is an earlier joint's child")
            if q_start[j + 1] - q_start[j] != 1 or qd_start[j + 1] - qd_start[j] != 1:
                raise ConfigError(f"rigid_solver 'fused': joint {j} must have one coordinate and one dof")
        if qd_start[j0 + 1] - qd_start[j0] != 6 or q_start[j0 + 1] - q_start[j0] != 7:
            raise ConfigError(f"rigid_solver 'fused': the root joint of articulation {a} must have 7 coordinates, 6 dofs")
    if len(np.unique(child)) != len(child):
        raise ConfigError("rigid_solver 'fused': every body must be the child of exactly one joint")
    if np.any(model.body_world.numpy() < 0):
        raise ConfigError("rigid_solver 'fused' needs every body in a world (its gravity is the world's)")
    if np.any(model.body_com.numpy() != 0.0):
        raise ConfigError("rigid_solver 'fused' needs every body's COM at its origin (body_com 0)")
    for name in ("joint_target_ke", "joint_target_kd", "joint_stiffness"):
        if np.any(getattr(model, name).numpy() != 0.0):
            raise ConfigError(f"rigid_solver 'fused' needs Newton's {name} 0 (eco applies its PD as joint_f)")
    if np.any(model.body_flags.numpy() & int(newton.BodyFlags.KINEMATIC)):
        raise ConfigError("rigid_solver 'fused' does not support kinematic bodies")
    mimic = getattr(model, "joint_mimic_joint", None)
    if mimic is not None and np.any(mimic.numpy() >= 0):
        raise ConfigError("rigid_solver 'fused' does not support mimic joints")


class FusedFeatherstone:
    """Newton's Featherstone step of ``model`` (a ``newton.Model``) in one launch (module docstring).

    ``update_mass_matrix_interval``: the mass matrix is rebuilt at every this-many-th ``step``
    (the first included) and reused in between [-].
    """

    def __init__(self, model: newton.Model, *, update_mass_matrix_interval: int = 1):
        check_fused_articulations(model)
        self.model = model
        self.update_mass_matrix_interval = max(1, int(update_mass_matrix_interval))
        self._step = 0
        self.L = wp.zeros((model.articulation_count, MAX_DOFS, MAX_DOFS), dtype=float, device=model.device)
        """(A, MAX_DOFS, MAX_DOFS) Cholesky factor of each articulation's H + armature (lower
        triangle of its first n rows and columns, n its dofs), from the last rebuild."""
        self.model_inputs = [
            model.articulation_start, model.articulation_end, model.joint_q_start, model.joint_qd_start,
            model.joint_ancestor, model.joint_child, model.joint_X_p, model.joint_X_c, model.joint_axis,
            model.body_mass, model.body_inertia, model.body_world, model.gravity, model.joint_limit_lower,
            model.joint_limit_upper, model.joint_limit_ke, model.joint_limit_kd, model.joint_damping,
            model.joint_armature]
        """The model's arrays ``featherstone_articulation`` reads, in its argument order (from
        ``articulation_start`` to ``joint_armature``)."""

    def begin_step(self) -> int:
        """Count one step and return its ``refresh`` argument: 1 when the mass
        matrix is rebuilt in it. For a caller that runs ``featherstone_articulation`` inside its own
        kernel (``kernels/substep.py: rigid_substep_fused``) with ``model_inputs`` and ``L``."""
        refresh = int(self._step % self.update_mass_matrix_interval == 0)
        self._step += 1
        return refresh

    def step(self, state_in: newton.State, state_out: newton.State, control: newton.Control, contacts, dt: float) -> None:
        """Advance ``state_in`` by ``dt`` [s] into ``state_out`` with ``control.joint_f`` (dofs,)
        generalized forces [N, N m] and ``state_in.body_f`` (bodies,) COM wrenches [N, N m];
        ``contacts`` must be None. Writes ``state_in.body_q`` too (its joints' kinematics)."""
        if contacts is not None:
            raise ValueError("FusedFeatherstone takes no contacts")
        if state_in is state_out:
            raise ValueError("FusedFeatherstone steps from one state into another")
        m = self.model
        refresh = self.begin_step()
        wp.launch(featherstone_fused.featherstone_step, dim=m.articulation_count, device=m.device,
                  inputs=[*self.model_inputs, control.joint_f, state_in.joint_q, state_in.joint_qd, state_in.body_f, dt,
                          refresh],
                  outputs=[state_in.body_q, self.L, state_out.joint_q, state_out.joint_qd, state_out.body_q,
                           state_out.body_qd])
