"""eco's fused Featherstone step (``eco/sim/articulation_solver.py``, ``kernels/featherstone_fused.py``)
against Newton's ``SolverFeatherstone`` as ``SimSolver`` configures it, against closed forms, and
inside a full ``Simulation`` (``SimConfig.rigid_solver = "fused"``).

Tolerances. Both solvers run the same algorithm in float32 (eps 6e-8 relative rounding); they
associate some sums differently: the bodies' spatial inertias (a closed form here, Newton's
T^T I T there), H (composite inertias here, J^T M J there). Their H agree to about 1e-7 of H's
scale, and the Cholesky solve amplifies that by up to H's condition number (armature 1e-4 kg m^2
against robots of a few hundred grams: measured 2e3 to 1.5e4), so one step's qdd may differ by
kappa eps ~ 1e-3 of itself, and qd by that times dt qdd. Measured after one step: at most 2.4e-6
of each array's largest entry, so the bound 1e-5 (the margin 4) still catches any wrong term (gravity
flipped moves qd by 2 g dt, 1e-2 of the arrays' scale; ``test_fused_step_fails_when_a_term_is_wrong``).
Over 200 steps the differences grow through the hinge-limit thresholds and the configuration
dependence of H: measured at most 1e-5, the bound 1e-4.
"""

from __future__ import annotations

import newton
import numpy as np
import pytest
import torch
import warp as wp
from newton.solvers import SolverFeatherstone

from eco.bench.profile import launch_counts
from eco.config import ConfigError, from_dict
from eco.sim import SimConfig, build_simulation
from eco.sim.articulation_solver import FusedFeatherstone
from eco.sim.examples import a_frame_robot, chain_robot, column_robot, synthetic_robots
from eco.sim.model import SimModel

OUTPUTS = ("joint_q", "joint_qd", "body_q", "body_qd")


def _start(model: SimModel, rng, hinge_offset: float, rate: float, at_limits: bool = False):
    """Initial (joint_q, joint_qd): the compiled pose with the hinges moved by up to
    ``hinge_offset`` [rad] (or, ``at_limits``, ``hinge_offset`` past alternate limits, moving
    outward at ``rate``), random rates of scale ``rate`` [rad/s, m/s]."""
    nm = model.newton
    q = model.joint_q_initial.numpy().copy()
    qd = (rng.normal(size=nm.joint_dof_count) * rate).astype(np.float32)
    coord, dof = model.joint_coord.numpy(), model.joint_dof.numpy()
    lower, upper = model.joint_lower.numpy(), model.joint_upper.numpy()
    if at_limits:
        high = np.arange(len(coord)) % 2 == 0
        q[coord] = np.where(high, upper + hinge_offset, lower - hinge_offset)
        qd[dof] = np.where(high, rate, -rate)
    else:
        q[coord] += rng.uniform(-hinge_offset, hinge_offset, len(coord)).astype(np.float32)
    return q, qd


def _loads(model: SimModel, rng, steps: int, accel: float, joint_torque: float):
    """(steps, B, 6) body wrenches and (steps, dofs) generalized forces: each bone pushed by
    ``accel`` [m/s^2] times its mass (and a torque of accel x 0.01 m x its mass), varying
    smoothly in time; hinge torques up to ``joint_torque`` [N m], the root's dofs a COM wrench."""
    nm = model.newton
    mass = nm.body_mass.numpy()[:, None]
    t = np.arange(steps)[:, None, None] * 0.05
    phase = rng.uniform(0, 2 * np.pi, (1, nm.body_count, 6))
    scale = np.array([1, 1, 1, 0.01, 0.01, 0.01]) * accel * mass
    body_f = (scale * np.sin(t + phase)).astype(np.float32)
    joint_f = (rng.uniform(-1, 1, (1, nm.joint_dof_count)) * joint_torque * np.cos(t[:, 0] * 0.7)).astype(np.float32)
    return body_f, joint_f


def _run(solver, nm, q0, qd0, body_f, joint_f, dt: float) -> list[dict[str, np.ndarray]]:
    """``len(body_f)`` steps of ``solver`` from (q0, qd0), state_in's poses from Newton's FK; per
    step the output state's arrays (and ``body_q_in``, the input's poses the step wrote)."""
    s_in, s_out = nm.state(), nm.state()
    s_in.joint_q.assign(q0)
    s_in.joint_qd.assign(qd0)
    newton.eval_fk(nm, s_in.joint_q, s_in.joint_qd, s_in)
    control = nm.control()
    out = []
    for k in range(len(body_f)):
        s_in.body_f.assign(body_f[k])
        control.joint_f.assign(joint_f[k])
        solver.step(s_in, s_out, control, None, dt)
        row = {name: getattr(s_out, name).numpy().copy() for name in OUTPUTS}
        row["body_q_in"] = s_in.body_q.numpy().copy()
        out.append(row)
        s_in, s_out = s_out, s_in
    return out


def _relative(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| over the largest |a| (at least 1e-3) [-]."""
    return float(np.abs(a - b).max() / max(float(np.abs(a).max()), 1e-3))


def _compare(model: SimModel, q0, qd0, body_f, joint_f, interval: int) -> list[dict[str, float]]:
    """Newton's and the fused step over the same loads: the relative error per array, per step."""
    nm = model.newton
    newton_solver = SolverFeatherstone(nm, angular_damping=0.0, update_mass_matrix_interval=interval)
    fused = FusedFeatherstone(nm, update_mass_matrix_interval=interval)
    ref = _run(newton_solver, nm, q0, qd0, body_f, joint_f, model.dt)
    got = []
    launches = launch_counts(lambda: got.extend(_run(fused, nm, q0, qd0, body_f, joint_f, model.dt)))
    assert launches.pop("featherstone_step") == len(body_f)  # one launch per step
    assert max(launches.values(), default=0) <= 1  # besides it only the initial forward kinematics
    for r in ref:
        assert all(np.isfinite(v).all() for v in r.values())
    return [{name: _relative(r[name], g[name]) for name in r} for r, g in zip(ref, got)]


POPULATIONS = {
    # different trees: synthetic 16^3 designs, a chain of 4 bones about two axes, an A-frame, a column
    "trees": (lambda: synthetic_robots(3, 16, seed=5) + [chain_robot(bone_count=4, axes=("y", "z")), a_frame_robot(),
                                                          column_robot()],
              dict(hinge_offset=0.4, rate=0.3, at_limits=False, accel=5.0, joint_torque=0.02, interval=2)),
    # hinges started past their limits and moving outward: the limit spring and damper
    "at_limits": (lambda: synthetic_robots(2, 16, seed=3),
                  dict(hinge_offset=0.01, rate=0.3, at_limits=True, accel=2.0, joint_torque=0.0, interval=1)),
    # large external wrenches on every bone (30 g), mass matrix kept 3 substeps
    "large_body_f": (lambda: synthetic_robots(2, 16, seed=7) + [chain_robot()],
                     dict(hinge_offset=0.2, rate=0.5, at_limits=False, accel=300.0, joint_torque=0.05, interval=3)),
}


def _population_errors(name: str, steps: int, device: str = "cpu"):
    make, p = POPULATIONS[name]
    model = SimModel(make(), SimConfig(), device=device)
    rng = np.random.default_rng(11)
    q0, qd0 = _start(model, rng, p["hinge_offset"], p["rate"], p["at_limits"])
    body_f, joint_f = _loads(model, rng, steps, p["accel"], p["joint_torque"])
    return model, q0, _compare(model, q0, qd0, body_f, joint_f, p["interval"])


@pytest.mark.parametrize("name", list(POPULATIONS))
def test_fused_step_matches_newtons_featherstone(name):
    """200 steps of both solvers from the same state under the same body_f / joint_f sequence:
    the first step agrees to 1e-5 of each array's scale, every later one to 1e-4 (module docstring)."""
    model, q0, errors = _population_errors(name, 200)
    first, worst = errors[0], {k: max(e[k] for e in errors) for k in errors[0]}
    assert max(first.values()) < 1e-5, first
    assert max(worst.values()) < 1e-4, worst
    if name == "at_limits":  # the state really was past the limits
        coord = model.joint_coord.numpy()
        outside = (q0[coord] > model.joint_upper.numpy()) | (q0[coord] < model.joint_lower.numpy())
        assert outside.all()


def test_fused_step_fails_when_a_term_is_wrong():
    """The comparison can fail: the same population with gravity flipped in the fused solver's
    model only differs from Newton's after one step by far more than the tolerance."""
    make, p = POPULATIONS["trees"]
    model = SimModel(make(), SimConfig(), device="cpu")
    flipped = SimModel(make(), SimConfig(gravity=9.81), device="cpu")
    rng = np.random.default_rng(11)
    q0, qd0 = _start(model, rng, p["hinge_offset"], p["rate"])
    body_f, joint_f = _loads(model, rng, 1, p["accel"], p["joint_torque"])
    ref = _run(SolverFeatherstone(model.newton, angular_damping=0.0), model.newton, q0, qd0, body_f, joint_f, model.dt)
    got = _run(FusedFeatherstone(flipped.newton), flipped.newton, q0, qd0, body_f, joint_f, model.dt)
    assert _relative(ref[0]["joint_qd"], got[0]["joint_qd"]) > 1e-4


def _free_body_model(mass: float, inertia, height: float, gravity: float) -> newton.Model:
    builder = newton.ModelBuilder(up_axis=newton.Axis.Z, gravity=(0.0, 0.0, gravity))
    builder.begin_world()  # the bodies in world 0, as eco builds them
    body = builder.add_link(xform=wp.transform(wp.vec3(0.0, 0.0, height), wp.quat_identity()), com=wp.vec3(),
                            inertia=wp.mat33(*np.diag(inertia).reshape(-1)), mass=mass)
    builder.add_articulation([builder.add_joint_free(body)])
    builder.end_world()
    return builder.finalize(device="cpu")


def _angular_momentum(body_q: np.ndarray, body_qd: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """(B, 3) R I R^T omega of each body about its COM [kg m^2/s]."""
    out = []
    for pose, twist, I in zip(body_q, body_qd, inertia):
        x, y, z, w = pose[3:7].astype(np.float64)
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        out.append(R @ I.astype(np.float64) @ R.T @ twist[3:6].astype(np.float64))
    return np.array(out)


def test_free_body_falls_with_g_t2_over_2_and_keeps_its_angular_momentum():
    """One free body, asymmetric inertia, tumbling about a non-principal axis while it falls:
    its COM follows semi-implicit Euler's z_n = z0 + v0 t_n + g dt^2 n (n+1) / 2 (g t^2 / 2 up to
    g dt t / 2), and its angular momentum stays (no torque) within the integrator's O(dt) drift."""
    g, dt, steps = -9.81, 1e-3, 1000
    inertia = np.array([0.01, 0.02, 0.03])
    nm = _free_body_model(1.0, inertia, 10.0, g)
    qd0 = np.array([0.3, -0.2, 2.0, 2.0, 1.0, 3.0], np.float32)
    zeros_f = np.zeros((steps, 1, 6), np.float32)
    traj = _run(FusedFeatherstone(nm), nm, nm.joint_q.numpy(), qd0, zeros_f, np.zeros((steps, 6), np.float32), dt)
    n = np.arange(1, steps + 1)
    com = np.array([r["body_q"][0, :3] for r in traj], np.float64)
    expected_z = 10.0 + qd0[2] * n * dt + g * dt**2 * n * (n + 1) / 2
    np.testing.assert_allclose(com[:, 2], expected_z, atol=1e-4)
    np.testing.assert_allclose(com[:, 0], 0.3 * n * dt, atol=2e-5)
    np.testing.assert_allclose(com[:, 1], -0.2 * n * dt, atol=2e-5)
    assert abs(com[-1, 2] - (10.0 + 2.0 - 9.81 / 2)) < 9.81 * dt  # g t^2 / 2 to O(dt)
    I_body = np.diag(inertia)[None]
    L0 = _angular_momentum(nm.body_q.numpy(), qd0[None], I_body)[0]
    L = np.array([_angular_momentum(r["body_q"], r["body_qd"], I_body)[0] for r in traj])
    drift = np.abs(L - L0).max() / np.linalg.norm(L0)
    assert drift < 0.01, drift


def _double_pendulum() -> newton.Model:
    """A heavy free base (50 kg) held against gravity by ``body_f``, two 1 kg links of 0.2 m
    hinged in a row about y, horizontal at rest; no limits, damping or armature."""
    builder = newton.ModelBuilder(up_axis=newton.Axis.Z, gravity=(0.0, 0.0, -9.81))
    builder.begin_world()
    rod = np.diag([1e-4, 0.04 / 12, 0.04 / 12])
    base = builder.add_link(xform=wp.transform(wp.vec3(0.0, 0.0, 1.0), wp.quat_identity()), com=wp.vec3(),
                            inertia=wp.mat33(*np.diag([5.0, 5.0, 5.0]).reshape(-1)), mass=50.0)
    links = [builder.add_link(xform=wp.transform(wp.vec3(0.1 + 0.2 * i, 0.0, 1.0), wp.quat_identity()), com=wp.vec3(),
                              inertia=wp.mat33(*rod.reshape(-1)), mass=1.0) for i in range(2)]
    joints = [builder.add_joint_free(base)]
    parents = [base, links[0]]
    anchors_in_parent = [wp.vec3(0.0, 0.0, 0.0), wp.vec3(0.1, 0.0, 0.0)]
    for parent, child, anchor in zip(parents, links, anchors_in_parent):
        joints.append(builder.add_joint_revolute(
            parent, child, parent_xform=wp.transform(anchor, wp.quat_identity()),
            child_xform=wp.transform(wp.vec3(-0.1, 0.0, 0.0), wp.quat_identity()), axis=wp.vec3(0.0, 1.0, 0.0),
            limit_lower=-1e6, limit_upper=1e6, limit_ke=0.0, limit_kd=0.0, armature=0.0))
    builder.add_articulation(joints)
    builder.end_world()
    return builder.finalize(device="cpu")


def _pendulum_energy(nm: newton.Model, body_q: np.ndarray, body_qd: np.ndarray) -> float:
    """Kinetic energy of every body plus the links' potential energy (the base's gravity is
    cancelled by its support force, whose work cancels its potential energy) [J]."""
    mass = nm.body_mass.numpy().astype(np.float64)
    inertia = nm.body_inertia.numpy()
    L = _angular_momentum(body_q, body_qd, inertia)
    v = body_qd[:, :3].astype(np.float64)
    w = body_qd[:, 3:6].astype(np.float64)
    kinetic = 0.5 * (mass * (v * v).sum(1)).sum() + 0.5 * (w * L).sum()
    return float(kinetic + (mass[1:] * 9.81 * body_q[1:, 2].astype(np.float64)).sum())


def _pendulum_energy_error(dt: float, seconds: float = 1.0) -> float:
    nm = _double_pendulum()
    steps = round(seconds / dt)
    support = np.zeros((steps, 3, 6), np.float32)
    support[:, 0, 2] = 50.0 * 9.81
    traj = _run(FusedFeatherstone(nm), nm, nm.joint_q.numpy(), np.zeros(nm.joint_dof_count, np.float32), support,
                np.zeros((steps, nm.joint_dof_count), np.float32), dt)
    E0 = _pendulum_energy(nm, nm.body_q.numpy(), np.zeros((3, 6), np.float32))
    E = np.array([_pendulum_energy(nm, r["body_q"], r["body_qd"]) for r in traj])
    swing = max(abs(r["joint_q"][7]) for r in traj)
    assert swing > 1.0  # it swung down
    return float(np.abs(E - E0).max())


def test_double_pendulum_conserves_energy_to_order_dt():
    """No damping: over one second the energy (scale m g L ~ 6 J) stays within O(dt) of its
    start, and halving dt roughly halves the worst error."""
    coarse, fine = _pendulum_energy_error(4e-4), _pendulum_energy_error(2e-4)
    assert fine < 0.05, fine
    assert fine < 0.75 * coarse, (coarse, fine)


def _rollout(config: SimConfig, periods: int):
    specs = synthetic_robots(2, 16, seed=5) + [chain_robot()]
    sim = build_simulation(specs, config, device="cpu")
    rng = np.random.default_rng(1)
    out = []
    for _ in range(periods):
        sim.step(torch.as_tensor(rng.choice([-1.4, -0.7, 0.0, 0.7, 1.4], sim.model.joint_count).astype(np.float32)))
        out.append((sim.obs.bone_pose.clone().numpy(), sim.obs.voxel_position.clone().numpy(),
                    sim.obs.robot_frozen.clone().numpy()))
    return sim, out


def test_simulation_with_the_fused_solver_stays_finite_and_near_newtons():
    """Three control periods of a small population, graphs replayed: the fused solver's run stays
    finite, nothing freezes, and bones and voxels stay within 1e-4 m of the Newton run's (the
    runs differ by rounding only; contact transitions amplify it later, as they do between the
    two lattice paths)."""
    newton_sim, ref = _rollout(SimConfig(), 3)
    fused_sim, got = _rollout(SimConfig(rigid_solver="fused"), 3)
    assert isinstance(fused_sim.solver.featherstone, FusedFeatherstone)
    assert not isinstance(newton_sim.solver.featherstone, FusedFeatherstone)
    assert fused_sim.graph is not None
    for (pose_r, x_r, _), (pose, x, frozen) in zip(ref, got):
        assert np.isfinite(pose).all() and np.isfinite(x).all() and not frozen.any()
        assert np.abs(pose - pose_r).max() < 1e-4 and np.abs(x - x_r).max() < 1e-4
    assert np.abs(got[-1][1] - got[0][1]).max() > 1e-3  # the robots moved


def test_rigid_solver_is_a_checked_config_key():
    assert SimConfig().rigid_solver == "newton"
    with pytest.raises(ConfigError, match="rigid_solver"):
        SimConfig(rigid_solver="mujoco")
    with pytest.raises(ConfigError, match="rigid_solver"):
        from_dict(SimConfig, {"rigid_solver": "mujoco"}, "sim")


def test_fused_solver_refuses_articulations_over_its_limit():
    """A 17-bone chain exceeds MAX_BODIES = 16: one ConfigError line naming the limit."""
    with pytest.raises(ConfigError, match="MAX_BODIES") as err:
        build_simulation([chain_robot(bone_count=17, bone_length=2)], SimConfig(rigid_solver="fused"), device="cpu")
    assert "\n" not in str(err.value)


@pytest.mark.cuda
@pytest.mark.parametrize("name", list(POPULATIONS))
def test_fused_step_matches_newtons_featherstone_on_cuda(name):
    """The comparison of ``test_fused_step_matches_newtons_featherstone`` on the GPU."""
    model, q0, errors = _population_errors(name, 200, device="cuda")
    assert max(errors[0].values()) < 1e-5, errors[0]
    assert max(max(e.values()) for e in errors) < 1e-4
