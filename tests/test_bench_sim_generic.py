"""The ``generic`` stack of ``eco.bench sim`` (``eco.bench.generic``): same robots as ours, stable
at its default dt, and an attachment kernel whose force and wrench match a hand computation and
Newton's body-wrench convention (CPU)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import warp as wp

from eco.bench import generic
from eco.sim import SimConfig
from eco.sim.examples import synthetic_robots
from eco.sim.model import SimModel

wp.config.quiet = True


@pytest.fixture(scope="module")
def specs():
    return synthetic_robots(2, 16, seed=0)  # the benchmark's robots at --robots 2 --grid 16


def test_generic_stack_builds_ours_particles_springs_bodies_and_attachments(specs):
    ours = SimModel(specs, SimConfig(), device="cpu")
    gen = generic.build_generic(specs, "cpu", generic.DEFAULT_DT)
    lay = ours.layout
    assert gen.model.particle_count == ours.layout.voxel_position.shape[0]
    assert gen.model.spring_count == ours.spring_count
    assert gen.model.body_count == ours.body_count
    assert gen.hinge_dof.shape[0] == ours.joint_count
    # one attachment per bone voxel, to its own bone's body (global bone order = Newton body order)
    bone_voxels = np.flatnonzero(lay.voxel_bone >= 0)
    assert gen.attach_particle.numpy().tolist() == bone_voxels.tolist()
    assert gen.attach_body.numpy().tolist() == lay.voxel_bone[bone_voxels].tolist()
    # the springs are ours: same pairs, rest lengths and stiffnesses by link kind
    lat = ours.config.lattice_constants()
    pairs = gen.model.spring_indices.numpy().reshape(-1, 2)
    assert np.array_equal(pairs, np.stack([lay.spring_a, lay.spring_b], axis=1))
    np.testing.assert_allclose(gen.model.spring_rest_length.numpy(), np.asarray(lat["rest"])[lay.spring_kind], rtol=1e-6)
    np.testing.assert_allclose(gen.model.spring_stiffness.numpy(), np.asarray(lat["stiffness"])[lay.spring_kind], rtol=1e-6)
    # hinge PD gains: ours, capped by our law at this dt for the bare bones' inertia
    ke = gen.model.joint_target_ke.numpy()[gen.hinge_dof]
    expected = np.minimum(10.0, 0.09 * lay.joint_inertia / generic.DEFAULT_DT**2)
    np.testing.assert_allclose(ke, expected, rtol=1e-6)


def test_generic_stack_stays_stable_at_its_default_dt_and_diverges_at_a_larger_one(specs):
    # 2 control periods of 0.01 s (random targets each) at the default dt, 1 at 6.4x it
    trials = generic.probe_dt(specs, "cpu", seconds=0.02, seed=0, series=(6.4 * generic.DEFAULT_DT, generic.DEFAULT_DT),
                              control_hz=100.0)
    assert [t["diverged"] for t in trials] == [True, False], trials
    assert trials[1]["dt"] == pytest.approx(generic.DEFAULT_DT)
    assert trials[1]["periods"] == 2 and trials[1]["max_speed"] < 10.0


def _one_pair(body_com):
    """A body at p = (0.1, -0.2, 0.3), rotated 0.7 rad about (1, 2, 2)/3, twist (v, w); its attachment
    point in the body frame; a particle nearby with its own velocity."""
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    angle = 0.7
    quat = np.array([*(axis * math.sin(angle / 2)), math.cos(angle / 2)])
    p = np.array([0.1, -0.2, 0.3])
    v, w = np.array([0.5, -1.0, 0.25]), np.array([2.0, -3.0, 1.0])
    point = np.array([0.02, 0.01, -0.03])
    x, xd = np.array([0.13, -0.17, 0.26]), np.array([-0.4, 0.2, 0.9])
    return quat, p, v, w, point, x, xd


def _rotate(q, v):
    return generic._quat_rotate(q[None], v[None])[0]


@pytest.mark.parametrize("body_com", [(0.0, 0.0, 0.0), (0.004, -0.006, 0.01)])
def test_attachment_kernel_force_and_wrench_match_a_hand_computation(body_com):
    quat, p, v, w, point, x, xd = _one_pair(body_com)
    com = np.array(body_com)
    ke, kd = 2000.0, 3.0
    arr = lambda a, t: wp.array(np.asarray(a, np.float32), dtype=t, device="cpu")  # noqa: E731
    particle_f = arr([[0.1, 0.2, 0.3]], wp.vec3)  # forces already there are kept (accumulation)
    body_f = arr([[0.0] * 6], wp.spatial_vector)
    wp.launch(generic.attachment_forces, dim=1, device="cpu",
              inputs=[arr([x], wp.vec3), arr([xd], wp.vec3), arr([[*p, *quat]], wp.transform),
                      arr([[*v, *w]], wp.spatial_vector), arr([com], wp.vec3), arr([0], wp.int32), arr([0], wp.int32),
                      arr([point], wp.vec3), ke, kd],
              outputs=[particle_f, body_f])
    # by hand: anchor = p + R point, arm from the COM r = R (point - com), anchor velocity v + w x r
    anchor = p + _rotate(quat, point)
    r = _rotate(quat, point - com)
    f = ke * (anchor - x) + kd * (v + np.cross(w, r) - xd)
    np.testing.assert_allclose(particle_f.numpy()[0], f + [0.1, 0.2, 0.3], rtol=1e-5, atol=1e-6)
    wrench = body_f.numpy()[0]
    np.testing.assert_allclose(wrench[:3], -f, rtol=1e-5, atol=1e-6)  # equal and opposite
    np.testing.assert_allclose(wrench[3:], np.cross(r, -f), rtol=1e-5, atol=1e-7)  # about the COM
    assert np.linalg.norm(np.cross(r, f)) > 1e-3  # the torque is not trivially zero


def test_attachment_wrench_moves_a_newton_body_as_the_force_at_the_anchor():
    """Newton's convention: SolverSemiImplicit turns the kernel's body_f into the COM velocity
    change -f dt / m and the angular velocity change I^-1 (r x -f) dt (no gravity, at rest)."""
    import newton

    quat, p, _, _, point, x, _ = _one_pair(None)
    com = np.array([0.004, -0.006, 0.01])
    inertia = np.diag([2e-4, 3e-4, 4e-4])
    mass, dt = 0.5, 1e-3
    builder = newton.ModelBuilder(up_axis=newton.Axis.Z, gravity=(0.0, 0.0, 0.0))
    body = builder.add_body(xform=wp.transform(wp.vec3(*p), wp.quat(*quat)), com=wp.vec3(*com),
                            inertia=wp.mat33(*inertia.reshape(-1)), mass=mass)
    builder.add_particle(pos=wp.vec3(*x), vel=wp.vec3(0.0), mass=1e-3, radius=0.005)
    model = builder.finalize(device="cpu")
    ke = 2000.0
    gen = generic.GenericModel(model=model, layout=None,
                               attach_particle=wp.array([0], dtype=wp.int32, device="cpu"),
                               attach_body=wp.array([body], dtype=wp.int32, device="cpu"),
                               attach_point=wp.array([point], dtype=wp.vec3, device="cpu"),
                               attach_ke=ke, attach_kd=0.0, hinge_dof=np.zeros(0, np.int64))
    state0, state1 = model.state(), model.state()
    state0.clear_forces()
    gen.apply_attachments(state0)
    newton.solvers.SolverSemiImplicit(model, angular_damping=0.0).step(state0, state1, None, None, dt)
    anchor = p + _rotate(quat, point)
    r = _rotate(quat, point - com)
    f_body = -ke * (anchor - x)
    twist = state1.body_qd.numpy()[0]
    np.testing.assert_allclose(twist[:3], f_body / mass * dt, rtol=1e-4)
    R = np.array([_rotate(quat, e) for e in np.eye(3)]).T
    world_inv_inertia = R @ np.linalg.inv(inertia) @ R.T
    np.testing.assert_allclose(twist[3:], world_inv_inertia @ np.cross(r, f_body) * dt, rtol=1e-3)
    # and the particle the opposite force over its own mass
    np.testing.assert_allclose(state1.particle_qd.numpy()[0], -f_body / 1e-3 * dt, rtol=1e-4)


def test_generic_xpbd_stack_stays_stable_at_its_default_dt_and_diverges_at_4x_it(specs):
    stack = generic.GenericStack(specs, "cpu", generic.DEFAULT_XPBD_DT, control_hz=100.0, solver="xpbd")
    # XPBD's hinge targets are implicit: our gains, uncapped
    assert np.all(stack.gen.model.joint_target_ke.numpy()[stack.gen.hinge_dof] == 10.0)
    trials = generic.probe_dt(stack, "cpu", seconds=0.02, seed=0, series=(4 * generic.DEFAULT_XPBD_DT, generic.DEFAULT_XPBD_DT),
                              control_hz=100.0)
    assert [t["diverged"] for t in trials] == [True, False], trials
    assert trials[1]["periods"] == 2 and trials[1]["max_speed"] < 10.0


@pytest.mark.slow
def test_sim_benchmark_probes_the_generic_xpbd_dt_and_records_the_probe(capsys):
    import json

    from eco.bench import sim as bench

    code = bench.main(["--device", "cpu", "--robots", "2", "--grid", "16", "--seconds", "0.1",
                       "--stacks", "generic_xpbd", "--generic-probe"])
    out = capsys.readouterr().out.strip().splitlines()
    assert code == 0, out
    record = json.loads(out[-1])["stacks"]["generic_xpbd"]
    assert record["solver"] == "SolverXPBD" and record["dt_source"] == "probe"
    # the halving series from 1e-3 down to the first stable dt, which the timed run then uses
    assert [t["dt"] for t in record["dt_probe"]] == pytest.approx([1e-3, 5e-4, 2.5e-4])
    assert [t["diverged"] for t in record["dt_probe"]] == [True, True, False]
    assert record["dt"] == pytest.approx(generic.DEFAULT_XPBD_DT)
    assert record["substeps_per_period"] == 400 and record["graph"] is True
    assert record["nodes"] == 889 and record["springs"] > 0 and record["attachments"] > 0
    assert record["diverged"] is False and record["sim_s_per_s"] > 0


def test_sim_benchmark_rejects_an_unknown_stack_and_a_bad_dt(capsys):
    from eco.bench import sim as bench

    with pytest.raises(SystemExit):
        bench.main(["--stacks", "ours,genric"])
    assert "unknown stack(s) ['genric']" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        bench.main(["--stacks", "generic", "--generic-dt", "0"])
    assert "--generic-dt 0.0: the substep must be > 0 s" in capsys.readouterr().err


def test_swing_dt_bound_is_symplectic_eulers_limit_for_the_smallest_bone(specs):
    from eco.sim.layout import build_layout
    from eco.sim.model import resolve_config

    lay = build_layout(specs, resolve_config(specs, SimConfig()))
    smallest = min(np.linalg.eigvalsh(lay.bone_inertia[b]).min() for b in range(lay.bone_inertia.shape[0]))
    assert generic.swing_dt_bound(lay) == pytest.approx(2.0 / math.sqrt(generic.JOINT_ATTACH_KE / smallest))
    # the CPU default lies within a factor 2 of it (the probe found it stable, twice it not)
    assert 0.5 < generic.DEFAULT_DT / generic.swing_dt_bound(lay) < 2.0


def test_sim_summary_compares_ours_with_each_generic_stack_and_warns_on_an_unprobed_dt(monkeypatch, capsys):
    import json

    from eco.bench import sim as bench

    def fake(stack, argv):
        base = {"stack": stack, "nodes": 10, "dt": 1e-3, "sim_s_per_s": 2.0, "diverged": False, "peak_memory_kind": "rss"}
        if stack == "generic":  # 8x under its robots' swing bound, not probed
            return {**base, "solver": "SolverSemiImplicit", "dt": 1e-5, "sim_s_per_s": 0.5, "dt_source": "--generic-dt",
                    "swing_dt_bound": 8e-5}
        if stack == "generic_xpbd":
            return {**base, "solver": "SolverXPBD", "dt": 2.5e-4, "sim_s_per_s": 0.25, "dt_source": "probe"}
        return base

    monkeypatch.setattr(bench, "_spawn", fake)
    assert bench.main(["--stacks", "ours,generic,generic_xpbd"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    summary = json.loads(out[-1])
    assert summary["speedup_vs_generic_sim_s_per_s"] == pytest.approx(4.0)
    assert summary["speedup_vs_generic_xpbd_sim_s_per_s"] == pytest.approx(8.0)
    warnings = [line for line in out if "warning" in line]
    assert len(warnings) == 1 and warnings[0].startswith("generic: warning: dt 1e-05 s is 0.12x")
