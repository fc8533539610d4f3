"""The ``generic`` stacks of ``eco bench sim``: the robots as a Newton user would build them.

What a user of Newton 1.8 would pick instead of our simulator when asked to simulate these soft
robots with Newton's generic building blocks:

- every voxel is a Newton particle (``add_particles``: voxel centre, voxel mass, contact radius
  half a voxel), the same 26-neighbour pairs as ours are Newton springs (``add_spring``'s arrays,
  appended in bulk) with our rest lengths, stiffnesses and dampings;
- the bones and hinges are the same Newton bodies and joints as ours and VBD's
  (``eco.sim.articulation.add_robot_articulation``: free root joint, revolute hinges with their
  limits), driven by Newton's joint PD (``joint_target_ke/kd``);
- ground contact through Newton's collision pipeline (particle-plane soft contacts, contact
  stiffness and damping ratio as ours, friction 0.8);
- stack ``generic``: stepped by ``SolverSemiImplicit`` (symplectic Euler of particles, springs,
  bodies, penalty joints and contacts in one ``step``), the solver Newton's docs name for
  particles + springs + rigid bodies;
- stack ``generic_xpbd``: the same model stepped by ``SolverXPBD`` (joints, springs and contacts
  as position constraints, ``--generic-xpbd-iterations`` per substep, Newton's default 2;
  particle-particle contact off through ``particle_max_radius = 0``, as ``particle_grid = None``
  turns it off for the others: it ignores worlds). Its hinge gains are ours uncapped (XPBD's joint
  targets are implicit) and its joint limits are hard constraints.

Newton 1.8 offers no particle-body coupling for these solvers: ``add_attachment_particle_body``
is honoured by ``SolverVBD`` (and the ADMM coupling solver) only; ``SolverSemiImplicit`` and
``SolverXPBD`` never read ``model.attachment_particle_body_*`` (checked in the installed
``newton/_src/solvers``). So the user writes the minimal coupling: ``attachment_forces`` below,
one Warp kernel per substep before ``solver.step``, applies each bone voxel's attachment as a
spring-damper between its particle and its bone's body point, the force on the particle into
``State.particle_f`` and the equal and opposite force, with its torque, into ``State.body_f``.
Newton's ``body_f`` is a world-frame spatial wrench ``(force, torque)`` with the torque about
the body's centre of mass (``State.body_f``'s docstring; ``integrate_rigid_body`` in
``newton/_src/solvers/solver.py`` applies ``f / m`` to the COM velocity and the torque through
the world inertia), and ``body_qd`` is ``(COM velocity, angular velocity)`` in world axes.

Parameters a user has to choose, and what is chosen here (all fixed in SI units, none derived
from the substep, so that only ``dt`` changes between the probe's trials):

- attachment stiffness ``k_a = 6 k1 + 12 k2 + 8 k3`` [N/m], the sum of the 26 lattice links of a
  full node (the attachment is as stiff as the tissue around a node), damping
  ``2 sqrt(k_a m)`` (critical for the bone voxel's mass m);
- (SemiImplicit) Newton's joint attachment penalty: ``joint_attach_ke`` = Newton's default 1e4
  (N/m for the anchors' gap, N m/rad for the hinge axes' swing), ``joint_attach_kd`` = 1
  (Newton's default 100 puts ``kd dt / m`` over 2 for a 3 g bone at any dt above 6e-5 s);
- (SemiImplicit) the hinge PD and limit gains are ours (10 N m/rad, 0.1 N m s/rad; limits 2000,
  0.05), capped per hinge with our law (``SimModel._stable_gains``: omega dt <= 0.3, kd dt / I <= 0.25, limit
  omega dt <= 1) at the generic dt with I the hinge's effective inertia; SolverSemiImplicit has
  no motor armature and no torque limit, so I is the bare bones' (ours adds 1e-4 kg m^2);
- ground contact: the soft-contact and ground-shape materials both get stiffness
  ``SimConfig.contact_stiffness()``, damping ``2 * 0.5 * sqrt(k m_soft)`` and friction slope
  ``kf`` the same value [N s/m] (Newton's Coulomb law is ``min(kf |v_t|, mu f_n)``); the
  contacts are collided every ``collide_interval`` substeps (about 1 ms: the plane's contact
  normal does not change, Newton's default detection gap of 1 cm covers 10 m/s over 1 ms).

Like VBD's model (``eco.bench.sim``), the bone voxels' particles carry their voxel mass on top of
their bone's mass (the attachment doubles the bones' mass; ours keeps bone nodes kinematic).

The substep: symplectic Euler is stable only below ``2 / omega_max``, and the stiffest mode of the
SemiImplicit stack is a hinge's swing penalty (``joint_attach_ke`` over the smallest bone's
inertia), not the lattice; XPBD's is the explicit attachment coupling. ``probe_dt`` halves a dt
series until the stack keeps every robot finite, within 50 m of the origin and under 50 m/s (and
every body pose finite) over the benchmark (``eco.bench.sim``'s divergence test); the defaults
``--generic-dt`` and ``--generic-xpbd-dt`` are what it found on the CPU (``DEFAULT_DT``,
``DEFAULT_XPBD_DT``); ``--generic-probe`` finds them for the robots at hand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from eco.bench.measure import capture_period, particle_health, period_substeps, throughput, timed_periods, worker_setup
from eco.sim.config import control_steps

#: ``--generic-dt`` default [s]: the largest dt of ``DT_SERIES`` at which the generic stack kept
#: 2 synthetic 16^3 robots (seed 0) stable over 0.2 simulated s under random targets (1.5625e-5
#: and every larger one diverged; ``--generic-probe``, CPU, 2026-12-17). Smaller bones need less:
#: the CLI's default 8 robots diverged at 7.8125e-6 and 3.90625e-6 and held at 1.953125e-6 (over
#: 0.02 s; ``--generic-probe`` finds it for the robots at hand). Bigger bones allow more:
#: the stiffest mode is a hinge's swing penalty, omega = sqrt(1e4 / I) over the smallest bone
#: inertia I (1.4e-7 kg m^2 here, 5e-8 among 8 such robots, 3.8e-5 among 16 robots at 64^3)
DEFAULT_DT = 7.8125e-6
#: ``--generic-xpbd-dt`` default [s]: the same probe's result for SolverXPBD (2 iterations): 1e-3
#: and 5e-4 diverged, 2.5e-4 kept 2 and 8 synthetic 16^3 robots stable over 0.2 s (CPU, 2026-12-17)
DEFAULT_XPBD_DT = 2.5e-4
#: the probe's dt series [s]: 1e-3 halved 10 times
DT_SERIES = tuple(1e-3 / 2**k for k in range(11))
#: Newton's joint attachment penalty as chosen here (see the module docstring)
JOINT_ATTACH_KE = 1.0e4
JOINT_ATTACH_KD = 1.0
#: a period lasts 0.1 s; contacts are collided every this long at most [s]
COLLIDE_SECONDS = 1.0e-3


@wp.kernel
def attachment_forces(
    particle_q: wp.array(dtype=wp.vec3),
    particle_qd: wp.array(dtype=wp.vec3),
    body_q: wp.array(dtype=wp.transform),
    body_qd: wp.array(dtype=wp.spatial_vector),
    body_com: wp.array(dtype=wp.vec3),
    attach_particle: wp.array(dtype=wp.int32),
    attach_body: wp.array(dtype=wp.int32),
    attach_point: wp.array(dtype=wp.vec3),
    ke: float,
    kd: float,
    particle_f: wp.array(dtype=wp.vec3),
    body_f: wp.array(dtype=wp.spatial_vector),
):
    """Spring-damper between particle ``attach_particle[i]`` and the point ``attach_point[i]``
    (body frame [m]) of body ``attach_body[i]``: f = ke (anchor - x) + kd (v_anchor - v) [N] on
    the particle, -f at the anchor on the body, i.e. the wrench (-f, r x -f) about the body's
    COM, r = anchor - COM (world). ``ke`` [N/m], ``kd`` [N s/m]. Accumulates (atomics) into
    ``particle_f`` (P,) and ``body_f`` (B,) world-frame (force, torque)."""
    i = wp.tid()
    p = attach_particle[i]
    b = attach_body[i]
    X = body_q[b]
    anchor = wp.transform_point(X, attach_point[i])
    r = anchor - wp.transform_point(X, body_com[b])
    twist = body_qd[b]
    v_anchor = wp.spatial_top(twist) + wp.cross(wp.spatial_bottom(twist), r)
    f = ke * (anchor - particle_q[p]) + kd * (v_anchor - particle_qd[p])
    wp.atomic_add(particle_f, p, f)
    wp.atomic_add(body_f, b, wp.spatial_vector(-f, wp.cross(r, -f)))


def add_robot_particles(builder, lay, lat: dict, r: int, radius: float) -> int:
    """Robot ``r``'s voxels of layout ``lay`` as particles of ``builder`` (voxel centres [m], voxel
    masses [kg], contact radius ``radius`` [m], at rest) and its lattice springs as Newton springs
    (rest length, stiffness, damping of ``lat`` = ``SimConfig.lattice_constants()`` by link kind),
    appended to ``add_spring``'s arrays in bulk (``add_spring`` costs ~5 us each). Returns the
    particle index of the robot's first voxel."""
    v0, v1 = int(lay.voxel_offset[r]), int(lay.voxel_offset[r + 1])
    base = builder.particle_count
    count = v1 - v0
    builder.add_particles(pos=[wp.vec3(*p) for p in lay.voxel_position[v0:v1]], vel=[wp.vec3(0.0)] * count,
                          mass=lay.voxel_mass[v0:v1].tolist(), radius=[radius] * count)
    in_robot = (lay.spring_a >= v0) & (lay.spring_a < v1)
    a = lay.spring_a[in_robot].astype(np.int64) - v0 + base
    b = lay.spring_b[in_robot].astype(np.int64) - v0 + base
    kind = lay.spring_kind[in_robot]
    builder.spring_indices.extend(np.stack([a, b], axis=1).reshape(-1).tolist())
    builder.spring_stiffness.extend(np.asarray(lat["stiffness"])[kind].tolist())
    builder.spring_damping.extend(np.asarray(lat["damping"])[kind].tolist())
    builder.spring_control.extend([0.0] * a.shape[0])
    builder.spring_rest_length.extend(np.asarray(lat["rest"])[kind].tolist())
    return base


@dataclass
class GenericModel:
    """A built generic stack: Newton ``model``, the ``layout`` it came from, the attachments
    (A,) as Warp arrays on the model's device (particle, body, body-frame point [m]) with their
    stiffness ``attach_ke`` [N/m] and damping ``attach_kd`` [N s/m], and the hinges' revolute dofs."""

    model: object
    layout: object
    attach_particle: wp.array
    attach_body: wp.array
    attach_point: wp.array
    attach_ke: float
    attach_kd: float
    hinge_dof: np.ndarray
    config: object = None

    def set_hinge_gains(self, dt: float | None) -> None:
        """Cap the hinges' PD and limit gains for substep ``dt`` [s] (our law,
        ``eco.sim.articulation.capped_hinge_gains``, with the bare bones' effective inertia: no
        armature here) in the model's per-dof arrays; ``dt`` None: the config's gains uncapped
        (XPBD's joint targets are implicit)."""
        from eco.sim.articulation import capped_hinge_gains

        cfg, inertia = self.config, self.layout.joint_inertia
        if dt is None:
            ones = np.ones_like(inertia)
            gains = {"target_ke": cfg.joint_target_ke * ones, "target_kd": cfg.joint_target_kd * ones,
                     "limit_ke": cfg.joint_limit_ke * ones, "limit_kd": cfg.joint_limit_kd * ones}
        else:
            gains = capped_hinge_gains(cfg, inertia, dt)
        for name, value in gains.items():
            array = getattr(self.model, f"joint_{name}")
            values = array.numpy()
            values[self.hinge_dof] = value
            array.assign(values)

    def apply_attachments(self, state) -> None:
        """Add every attachment's force to ``state.particle_f`` and its wrench to ``state.body_f``
        (call after ``state.clear_forces()``, before ``solver.step``)."""
        m = self.model
        wp.launch(attachment_forces, dim=self.attach_particle.shape[0],
                  inputs=[state.particle_q, state.particle_qd, state.body_q, state.body_qd, m.body_com,
                          self.attach_particle, self.attach_body, self.attach_point, self.attach_ke, self.attach_kd],
                  outputs=[state.particle_f, state.body_f], device=m.device)


def build_generic(specs, device, dt: float) -> GenericModel:
    """The generic stack's Newton model of ``specs`` (one world per robot) for substep ``dt`` [s]
    (the hinge gains are capped for it: ``GenericModel.set_hinge_gains``); see the module docstring."""
    import newton

    from eco.sim import SimConfig
    from eco.sim.articulation import HingeGains, add_robot_articulation
    from eco.sim.layout import build_layout
    from eco.sim.model import resolve_config
    from eco.sim.terrain import contact_radius

    if not (dt > 0.0 and math.isfinite(dt)):
        raise ValueError(f"generic dt must be a positive number of seconds, got {dt}; pass e.g. --generic-dt {DEFAULT_DT}")
    cfg = resolve_config(specs, SimConfig())
    lay = build_layout(specs, cfg)
    lat = cfg.lattice_constants()
    k1, k2, k3 = lat["stiffness"]
    soft_mass = cfg.soft_density * cfg.voxel_size**3
    contact_ke = cfg.contact_stiffness()
    contact_kd = 2.0 * cfg.contact_damping_ratio * math.sqrt(contact_ke * soft_mass)
    builder = newton.ModelBuilder(up_axis=newton.Axis.Z, gravity=(0.0, 0.0, cfg.gravity))
    builder.default_shape_cfg.ke = contact_ke
    builder.default_shape_cfg.kd = contact_kd
    builder.default_shape_cfg.kf = contact_kd
    builder.default_shape_cfg.mu = cfg.dynamic_friction
    hinge = HingeGains(target_ke=cfg.joint_target_ke, target_kd=cfg.joint_target_kd)  # capped below
    radius = contact_radius(cfg.voxel_size)
    att_particle, att_body, att_point, hinge_joints = [], [], [], []
    for r in range(len(specs)):
        builder.begin_world(label=f"robot_{r}")
        b0 = int(lay.bone_offset[r])
        body_ids, _, hinges = add_robot_articulation(builder, lay, r, hinge)
        hinge_joints.extend(hinges)
        base = add_robot_particles(builder, lay, lat, r, radius)
        v0, v1 = int(lay.voxel_offset[r]), int(lay.voxel_offset[r + 1])
        bone = lay.voxel_bone[v0:v1]
        for i in np.flatnonzero(bone >= 0):
            att_particle.append(base + i)
            att_body.append(body_ids[int(bone[i]) - b0])
            att_point.append(lay.voxel_position[v0 + i] - lay.bone_com[bone[i]])
        builder.end_world()
    builder.add_ground_plane()
    model = builder.finalize(device=device)
    model.particle_grid = None  # particle-particle contact ignores worlds
    model.soft_contact_ke = contact_ke
    model.soft_contact_kd = contact_kd
    model.soft_contact_kf = contact_kd
    model.soft_contact_mu = cfg.dynamic_friction
    hinge_dof = model.joint_qd_start.numpy()[np.asarray(hinge_joints, np.int64)]
    bone_mass = cfg.bone_density * cfg.voxel_size**3
    attach_ke = 6.0 * k1 + 12.0 * k2 + 8.0 * k3
    gen = GenericModel(
        model=model,
        layout=lay,
        attach_particle=wp.array(np.asarray(att_particle, np.int32), dtype=wp.int32, device=device),
        attach_body=wp.array(np.asarray(att_body, np.int32), dtype=wp.int32, device=device),
        attach_point=wp.array(np.asarray(att_point, np.float32).reshape(-1, 3), dtype=wp.vec3, device=device),
        attach_ke=attach_ke,
        attach_kd=2.0 * math.sqrt(attach_ke * bone_mass),
        hinge_dof=hinge_dof,
        config=cfg,
    )
    gen.set_hinge_gains(dt)
    return gen


#: the generic stack's solvers (``--generic-solver``)
SOLVERS = ("semi_implicit", "xpbd")


def swing_dt_bound(layout) -> float:
    """Symplectic Euler's limit 2 / omega [s] of the stiffest hinge-swing penalty of ``layout``'s
    bones: omega = sqrt(``JOINT_ATTACH_KE`` / I), I the smallest principal inertia of a bone
    [kg m^2]. Every dt the probe found stable lay below 1.25x it, every one above 1.6x it
    diverged (2 robots at 16^3: bound 7.4e-6 s, 7.8e-6 stable, 1.6e-5 not; 8 robots: bound
    4.5e-6 s, 7.8e-6 not; 1 robot at 64^3: bound 1.6e-4 s, 1.25e-4 stable, 2.5e-4 not)."""
    smallest = float(np.linalg.eigvalsh(layout.bone_inertia).min())
    return 2.0 * math.sqrt(smallest / JOINT_ATTACH_KE)


def make_solver(gen: GenericModel, solver: str = "semi_implicit", iterations: int = 2):
    """``SolverSemiImplicit`` with the joint attachment penalty chosen here, or ``SolverXPBD``
    with ``iterations`` constraint iterations per substep (Newton's default 2)."""
    import newton

    if solver == "semi_implicit":
        return newton.solvers.SolverSemiImplicit(gen.model, joint_attach_ke=JOINT_ATTACH_KE, joint_attach_kd=JOINT_ATTACH_KD)
    if solver == "xpbd":
        # XPBD runs particle-particle contact whenever particle_max_radius > 0 (and asserts a
        # particle grid); like particle_grid = None for the other solvers, 0 turns it off: it
        # ignores worlds and would push touching lattice neighbours apart
        gen.model.particle_max_radius = 0.0
        return newton.solvers.SolverXPBD(gen.model, iterations=iterations)
    raise ValueError(f"generic solver {solver!r}: choose one of {', '.join(SOLVERS)}")


class GenericStack:
    """The generic stack ready to step: model, solver, collision pipeline, double-buffered states,
    control, and ``period()``, one control period of ``substeps`` substeps of ``dt`` [s]. Built
    once; ``set_dt`` and ``reset`` let a probe try several substeps on the same model."""

    def __init__(self, specs, device, dt: float, control_hz: float = 10.0, solver: str = "semi_implicit",
                 iterations: int = 2):
        import newton

        self.control_hz = control_hz
        self.solver_name = solver
        self.gen = build_generic(specs, device, dt)
        model = self.gen.model
        self.solver = make_solver(self.gen, solver, iterations)
        self.pipeline = newton.CollisionPipeline(model)
        self.contacts = self.pipeline.contacts()
        self.states = [model.state(), model.state()]
        self.control = model.control()
        self.set_dt(dt)
        self.reset()

    def set_dt(self, dt: float) -> None:
        """Substep ``dt`` [s] (rounded so that an even number of substeps fills a period), the
        hinge gains capped for it, contacts collided about every ``COLLIDE_SECONDS``."""
        self.substeps, self.dt = period_substeps(dt, self.control_hz)
        self.gen.set_hinge_gains(self.dt if self.solver_name == "semi_implicit" else None)
        self.collide_interval = max(1, int(round(COLLIDE_SECONDS / self.dt)))

    def reset(self) -> None:
        """Every robot back to its compiled pose at rest (``states[0]``), targets zero."""
        import newton

        model, s = self.gen.model, self.states[0]
        s.particle_q.assign(model.particle_q)
        s.particle_qd.zero_()
        newton.eval_fk(model, model.joint_q, model.joint_qd, s)
        self.control.joint_target_q.zero_()

    def period(self) -> None:
        """One control period; the states return to ``states[0]`` (even substep count)."""
        states, solver, contacts = self.states, self.solver, self.contacts
        for k in range(self.substeps):
            s_in, s_out = states[k % 2], states[1 - k % 2]
            s_in.clear_forces()
            if k % self.collide_interval == 0:
                self.pipeline.collide(s_in, contacts)
            self.gen.apply_attachments(s_in)
            solver.step(s_in, s_out, self.control, contacts, self.dt)

    def attachment_stretch(self) -> float:
        """Largest distance [m] between an attached particle and its body point (states[0])."""
        s = self.states[0]
        x = s.particle_q.numpy()[self.gen.attach_particle.numpy()]
        q = s.body_q.numpy()[self.gen.attach_body.numpy()]
        anchor = q[:, :3] + _quat_rotate(q[:, 3:], self.gen.attach_point.numpy())
        return float(np.nanmax(np.linalg.norm(anchor - x, axis=1)))


def _quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate (N, 3) vectors ``v`` by (N, 4) unit quaternions ``q`` (x, y, z, w: Warp's order)."""
    u, w = q[:, :3], q[:, 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def probe_dt(specs, device, seconds: float, seed: int, series=DT_SERIES, control_hz: float = 10.0) -> list[dict]:
    """Run the generic stack on ``specs`` (a list of specs, or a built ``GenericStack``) for ``seconds`` simulated s at each dt of ``series``
    (largest first), random targets as the timed run (one draw per control period of
    1 / ``control_hz`` s), checking divergence after every period; stop at the first dt that
    stays stable. Returns one record per dt tried: {dt, diverged, periods (run before stopping),
    max_speed}."""
    stack = specs if isinstance(specs, GenericStack) else GenericStack(specs, device, series[0], control_hz)
    trials = []
    for dt in series:
        stack.set_dt(dt)
        stack.reset()
        periods = control_steps(seconds, stack.control_hz)
        health = None
        rng = np.random.default_rng(seed)
        for k in range(periods):  # noqa: B007 (k is read after the loop)
            timed_periods(stack.gen.model, stack.control, stack.period, None, 1, rng, device)
            health = particle_health(stack.gen.layout, stack.states[0])
            if health["diverged"]:
                break
        trials.append({"dt": stack.dt, "diverged": health["diverged"], "periods": k + 1, "max_speed": health["max_speed"]})
        if not health["diverged"]:
            break
    return trials


def run_generic(args, solver: str = "semi_implicit") -> dict:
    """The ``generic`` (``solver`` semi_implicit) or ``generic_xpbd`` (xpbd) worker of
    ``eco.bench sim``: build, optional dt probe, capture, timed run."""
    import time

    import warp as wp

    specs, device = worker_setup(args)
    t0 = time.perf_counter()
    xpbd = solver == "xpbd"
    dt = args.generic_xpbd_dt if xpbd else args.generic_dt
    dt = dt if dt is not None else (DEFAULT_XPBD_DT if xpbd else DEFAULT_DT)
    iterations = args.generic_xpbd_iterations
    stack = GenericStack(specs, str(device), dt, solver=solver, iterations=iterations)
    probe, probe_s = None, 0.0
    if args.generic_probe:  # on the same model: only the substep and the gains capped for it change
        t1 = time.perf_counter()
        probe = probe_dt(stack, str(device), args.seconds, args.seed)
        probe_s = time.perf_counter() - t1
        if probe[-1]["diverged"]:
            raise RuntimeError(f"generic: no dt of {DT_SERIES[0]:g}..{DT_SERIES[-1]:g} s kept the robots stable; "
                               "pass a smaller --generic-dt")
        stack.set_dt(probe[-1]["dt"])
        stack.reset()
    graph = capture_period(stack.period, device, args.no_capture, "generic")
    wp.synchronize_device(device)
    build_s = time.perf_counter() - t0 - probe_s
    periods = control_steps(args.seconds, stack.control_hz)
    model = stack.gen.model
    wall, cpu = timed_periods(model, stack.control, stack.period, graph, periods, np.random.default_rng(args.seed), device)
    return {
        "stack": "generic_xpbd" if xpbd else "generic",
        "solver": type(stack.solver).__name__,
        "iterations": iterations if xpbd else None,
        "robots": len(specs),
        "nodes": model.particle_count,
        "bones": model.body_count,
        "hinges": int(stack.gen.hinge_dof.shape[0]),
        "springs": model.spring_count,
        "attachments": int(stack.gen.attach_particle.shape[0]),
        "dt": stack.dt,
        "dt_source": "probe" if probe else ("--generic-xpbd-dt" if xpbd else "--generic-dt"),
        "dt_probe": probe,
        "dt_probe_s": probe_s if probe else None,
        "substeps_per_period": stack.substeps,
        "collide_interval": stack.collide_interval,
        "attach_ke": stack.gen.attach_ke,
        "attach_kd": stack.gen.attach_kd,
        "swing_dt_bound": None if xpbd else swing_dt_bound(stack.gen.layout),
        "joint_attach_ke": None if xpbd else JOINT_ATTACH_KE,
        "joint_attach_kd": None if xpbd else JOINT_ATTACH_KD,
        "graph": graph is not None,
        "build_s": build_s,
        **throughput(model.particle_count, stack.substeps, periods, stack.control_hz, wall, cpu, device),
        **particle_health(stack.gen.layout, stack.states[0]),
        "max_attachment_stretch_m": stack.attachment_stretch(),
    }
