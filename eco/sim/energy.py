"""Energy audit of a ``Simulation``: mechanical energy per robot and the actuators' work (and the
population's linear momentum, ``total_linear_momentum``).

The substep is one symplectic-Euler step of every degree of freedom (soft nodes and
Featherstone's joint coordinates) with all forces evaluated at the start of the substep, so with
the motors as the only sources the energy balance is

    E(t) - E(0) = W_motor(t) - D(t) + (integrator error, bounded and O(dt) for smooth forces)

with D >= 0 the work of every damper, the friction slip and the contact switching. The audit
checks the inequality ``E(t) - E(0) <= W_motor(t) + tolerance``: energy injection by the
physics shows up as a growing violation.

E (per robot, [J]):

- kinetic: soft nodes 1/2 m |v|^2; bones 1/2 M |v_com|^2 + 1/2 w . (R I R^T) w (world frame);
  hinge motor armature 1/2 I_a qd^2,
- gravity: m g z of soft nodes, M g z_com of bones (``SimConfig.gravity`` along z),
- elastic: 1/2 k (|x_a - x_b| - L)^2 of every lattice spring (bone nodes placed on their bones),
- contact: 1/2 k_n depth^2 of every node inside the terrain plus 1/2 k_n |d_t|^2 of every
  friction anchor (``kernels/contact.py``: d_t the tangential part of node - anchor),
- limit: 1/2 k_lim (q - bound)^2 of every hinge beyond its limit (Newton's limit spring).

W_motor (per robot, [J]): the sum over substeps and hinges of the trapezoid
1/2 (tau_n + tau_{n+1}) (q_{n+1} - q_n), tau_n the PD torque of ``hinge_pd_torque``
(``kernels/joints.py``) computed from state n (``sim.solver.featherstone_control.joint_f``); see
``EnergyAudit`` for why the trapezoid and the kinetic energy
1/2 m v_n . v_{n+1} together make the balance exact for linear forces.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import warp as wp

from eco.kernels import coupling

from .terrain import contact_radius, terrain_distance


@dataclasses.dataclass
class EnergyParts:
    """Mechanical energy of every robot [J], each of shape (R,) float64."""

    kinetic: np.ndarray
    gravity: np.ndarray
    elastic: np.ndarray
    contact: np.ndarray
    limit: np.ndarray

    @property
    def total(self) -> np.ndarray:
        """(R,) sum of the parts [J]."""
        return self.kinetic + self.gravity + self.elastic + self.contact + self.limit


def _per_robot(values: np.ndarray, robot: np.ndarray, count: int) -> np.ndarray:
    return np.bincount(robot, weights=values, minlength=count)


class EnergyAudit:
    """Step ``sim`` substep by substep (no graph) and keep E and W_motor per robot.

    Leapfrog-consistent bookkeeping: the substep is v_{n+1} = v_n + dt F(x_n) / m,
    x_{n+1} = x_n + dt v_{n+1}, so the stored velocity v_n is the mid-step velocity between
    x_{n-1} and x_n. The kinetic energy at x_n is taken as 1/2 m v_n . v_{n+1} and the work of a
    force over the step x_n -> x_{n+1} by the trapezoid 1/2 (F_n + F_{n+1}) . (x_{n+1} - x_n); then
    K_{n+1} - K_n equals that work exactly (algebra of the update), and for a quadratic potential
    U(x_{n+1}) - U(x_n) equals minus it exactly: a linear elastic system's E_n is conserved to
    rounding, and what remains is O(|dx|^3) for the non-quadratic terms (contact switching, the
    spring geometry, the rigid bodies' configuration-dependent inertia). Every quantity of state
    n is therefore known one substep later (``energy`` lags ``substep`` by one).

    ``sim`` must be freshly reset; the audit steps it with ``Simulation.substep`` and
    ``Simulation.end_period`` and reads the Warp buffers on the host after every substep, so it
    is a tool for tests and audits (CPU, a few robots), not for training.
    """

    def __init__(self, sim):
        self.sim = sim
        m = sim.model
        lay, model, cfg = m.layout, m.newton, m.config
        self.R = m.robot_count
        self.soft = lay.voxel_bone < 0
        self.mass = lay.voxel_mass.astype(np.float64)
        self.voxel_robot = lay.voxel_robot.astype(np.int64)
        self.bone_robot = lay.bone_robot.astype(np.int64)
        self.bone_mass = model.body_mass.numpy().astype(np.float64)
        self.bone_inertia = model.body_inertia.numpy().astype(np.float64).reshape(-1, 3, 3)
        self.spring_a, self.spring_b = lay.spring_a.astype(np.int64), lay.spring_b.astype(np.int64)
        lat = cfg.lattice_constants()
        kind = lay.spring_kind.astype(np.int64)
        self.spring_rest = np.asarray(lat["rest"])[kind]
        self.spring_k = np.asarray(lat["stiffness"])[kind]
        self.spring_robot = self.voxel_robot[self.spring_a]
        self.joint_coord = m.joint_coord.numpy().astype(np.int64)
        self.joint_dof = m.joint_dof.numpy().astype(np.int64)
        self.joint_robot = lay.joint_robot.astype(np.int64)
        self.armature = model.joint_armature.numpy().astype(np.float64)
        self.dof_robot = m.dof_robot.numpy().astype(np.int64)
        self.limit_ke = np.asarray(m.limit_ke, np.float64)
        self.lower = lay.joint_lower.astype(np.float64)
        self.upper = lay.joint_upper.astype(np.float64)
        self.g = float(cfg.gravity)
        self.k_contact = float(cfg.contact_stiffness())
        self.radius = contact_radius(cfg.voxel_size)
        self.has_terrain = cfg.terrain != "none"
        self.cur = 0
        self.steps = 0
        self.work = np.zeros(self.R)
        """W_motor up to the last state whose energy is known [J], (R,)."""
        self._prev = self._snapshot()
        self._prev_tau = None

    def _snapshot(self) -> dict:
        """Host copy (float64) of the current state, bone nodes placed on their bones."""
        m, state = self.sim.model, self.sim.states[self.cur]
        s = state.body
        wp.launch(coupling.bone_node_kinematics, dim=m.bone_node.shape[0], device=m.device,
                  inputs=[m.bone_node, m.node_body, m.node_local, s.body_q, s.body_qd],
                  outputs=[state.x, state.v])
        get = lambda a: a.numpy().astype(np.float64)  # noqa: E731
        return {"x": get(state.x), "v": get(state.v), "body_q": get(s.body_q), "body_qd": get(s.body_qd),
                "joint_q": get(s.joint_q), "joint_qd": get(s.joint_qd), "anchor": get(state.contact.anchor)}

    def _kinetic(self, a: dict, b: dict) -> np.ndarray:
        """(R,) 1/2 m v_a . v_b over soft nodes, bones (translation and rotation, inertia at a's
        pose) and hinge armatures [J]."""
        R = self.R
        ke_soft = 0.5 * self.mass * (a["v"] * b["v"]).sum(axis=1) * self.soft
        rot = _rotations(a["body_q"][:, 3:7])
        inertia_world = rot @ self.bone_inertia @ np.transpose(rot, (0, 2, 1))
        ke_bone = 0.5 * self.bone_mass * (a["body_qd"][:, 0:3] * b["body_qd"][:, 0:3]).sum(axis=1) + 0.5 * np.einsum(
            "bi,bij,bj->b", a["body_qd"][:, 3:6], inertia_world, b["body_qd"][:, 3:6])
        ke_arm = 0.5 * self.armature * a["joint_qd"] * b["joint_qd"]
        return (_per_robot(ke_soft, self.voxel_robot, R) + _per_robot(ke_bone, self.bone_robot, R)
                + _per_robot(ke_arm, self.dof_robot, R))

    def _potential(self, a: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(gravity, elastic, contact, limit), each (R,) [J], of state a."""
        R, x = self.R, a["x"]
        gravity = (_per_robot(-self.g * self.mass * x[:, 2] * self.soft, self.voxel_robot, R)
                   + _per_robot(-self.g * self.bone_mass * a["body_q"][:, 2], self.bone_robot, R))
        d = x[self.spring_a] - x[self.spring_b]
        stretch = np.sqrt((d * d).sum(axis=1)) - self.spring_rest
        elastic = _per_robot(0.5 * self.spring_k * stretch**2, self.spring_robot, R)
        contact = np.zeros(R)
        if self.has_terrain:
            dist, normal = terrain_distance(x, self.sim.model.config)
            depth = np.maximum(self.radius - dist.astype(np.float64), 0.0)
            anchor = a["anchor"]
            touching = (anchor[:, 3] > 0.5) & (depth > 0.0)
            dv = x - anchor[:, 0:3]
            n = normal.astype(np.float64)
            d_t = dv - (dv * n).sum(axis=1, keepdims=True) * n
            e_t = 0.5 * self.k_contact * (d_t * d_t).sum(axis=1) * touching
            contact = _per_robot(0.5 * self.k_contact * depth**2 + e_t, self.voxel_robot, R)
        qj = a["joint_q"][self.joint_coord]
        over = np.maximum(qj - self.upper, 0.0) + np.maximum(self.lower - qj, 0.0)
        limit = _per_robot(0.5 * self.limit_ke * over**2, self.joint_robot, R)
        return gravity, elastic, contact, limit

    def substep(self) -> EnergyParts | None:
        """One substep of the simulation. Returns the energy of the state before the last one
        (the lag of the leapfrog bookkeeping; None after the first substep) and brings
        ``work`` up to that state."""
        sim = self.sim
        sim.substep(self.cur)
        # the PD torques the substep applied, from the previous state
        tau = sim.solver.featherstone_control.joint_f.numpy()[self.joint_dof].astype(np.float64)
        self.cur = 1 - self.cur
        self.steps += 1
        new = self._snapshot()
        prev, result = self._prev, None
        if self._prev_tau is not None:
            # work over the step (prev_prev -> prev): trapezoid of the torques of both ends
            dq = prev["joint_q"][self.joint_coord] - self._prev_prev["joint_q"][self.joint_coord]
            self.work = self.work + _per_robot(0.5 * (self._prev_tau + tau) * dq, self.joint_robot, self.R)
        result = EnergyParts(self._kinetic(prev, new), *self._potential(prev))
        self._prev_prev, self._prev, self._prev_tau = prev, new, tau
        return result

    def end_period(self) -> None:
        """The simulation's end-of-period work (faults, observations); the substep count of a
        period is even, so the double buffers are back at 0 as ``Simulation.step`` leaves them."""
        if self.cur != 0:
            raise RuntimeError("end_period needs an even number of substeps since the last period")
        self.sim.end_period()

    def frozen(self) -> np.ndarray:
        """(R,) bool: robots the simulation froze (their audit is meaningless after the freeze)."""
        return self.sim.states[0].health.frozen.numpy().astype(bool)


def _rotations(quat_xyzw: np.ndarray) -> np.ndarray:
    """(B, 3, 3) rotation matrices of unit quaternions (B, 4) in xyzw order."""
    x, y, z, w = (quat_xyzw[:, i] for i in range(4))
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=1),
    ], axis=1)


@dataclasses.dataclass
class AuditResult:
    """Time series of one audited run, every array (T+1, R) [J] except ``time`` (T+1,) [s] and
    ``com_z`` (T+1, R) [m] (mass-weighted centre of mass height of all voxels)."""

    time: np.ndarray
    energy: np.ndarray
    work: np.ndarray
    com_z: np.ndarray
    parts: list[EnergyParts]
    frozen: np.ndarray

    @property
    def excess(self) -> np.ndarray:
        """(T+1, R) E(t) - E(0) - W_motor(t) [J]: positive means energy the motors did not supply."""
        return self.energy - self.energy[0] - self.work


def run_audit(sim, targets, periods: int, record_every: int = 1) -> AuditResult:
    """Reset ``sim`` and run ``periods`` control periods with hinge targets ``targets(period)``
    -> (J,) [rad] (or a fixed (J,) array), recording the energy every ``record_every`` substeps.
    The last recorded state is one substep before the end (the bookkeeping's lag)."""
    sim.reset()
    audit = EnergyAudit(sim)
    m = sim.model
    lay = m.layout
    robot = lay.voxel_robot.astype(np.int64)
    mass_robot = _per_robot(lay.voxel_mass.astype(np.float64), robot, m.robot_count)
    parts, times, works, coms = [], [], [], []
    for p in range(periods):
        t = targets(p) if callable(targets) else targets
        sim.control.target.assign(np.asarray(t, dtype=np.float32).reshape(-1))
        for k in range(m.substeps):
            state = audit._prev
            e = audit.substep()
            n = audit.steps - 1  # the index of the state whose energy e is
            if n % record_every == 0:
                parts.append(e)
                times.append(n * m.dt)
                works.append(audit.work.copy())
                coms.append(_per_robot(lay.voxel_mass * state["x"][:, 2], robot, m.robot_count) / mass_robot)
        audit.end_period()
    energy = np.stack([e.total for e in parts])
    return AuditResult(np.asarray(times), energy, np.stack(works), np.stack(coms), parts, audit.frozen())


def total_linear_momentum(sim) -> np.ndarray:
    """(R, 3) linear momentum of each robot of ``sim`` [kg m/s]: its soft nodes' sum of m v plus
    its bones' M v_com, from ``states[0]`` (host copy, float64)."""
    m = sim.model
    lay = m.layout
    soft = lay.voxel_bone < 0
    state = sim.states[0]
    mv = (lay.voxel_mass[:, None] * state.v.numpy().astype(np.float64)) * soft[:, None]
    p = np.zeros((m.robot_count, 3))
    np.add.at(p, lay.voxel_robot, mv)
    bone = m.newton.body_mass.numpy()[:, None] * state.body.body_qd.numpy()[:, :3].astype(np.float64)
    np.add.at(p, lay.bone_robot, bone)
    return p
