"""Steps 4-7 of a substep in one launch with the fused solver (``kernels/substep.py: rigid_substep_fused``)
against the same steps launched one by one (``SimSolver._one_rigid_launch = False``: the PD kernel,
``FusedFeatherstone.step``, the hinge stops, Newton's masked ``eval_fk``, the momentum correction),
and the fused step's forward kinematics (``articulation_fk``) against Newton's ``eval_fk``.

Both paths run the same ``@wp.func`` in the same order; on the CPU (no fused multiply-add
contraction across them) every array agrees bit for bit at every substep. On CUDA the compiler
may contract differently inside one kernel than across four, so there the paths agree to float32
rounding after the first substep only: the hinge stops and the stick-slip contact are discontinuous
(a stop fires or not, an anchor slips or not), so a rounding difference that flips one event
grows past rounding within a period. On the H200 (2026-12-25) two periods under bang-bang targets
left differences of 0.2-2.8% of each array's scale, while every run stayed finite with its stops
firing. The CUDA twins therefore bound the first substep tightly and check the whole run's events.
"""

from __future__ import annotations

import newton
import numpy as np
import pytest
import torch
import warp as wp

from eco.bench.profile import substep_launches
from eco.kernels.featherstone_fused import articulation_fk
from eco.sim import SimConfig, build_simulation
from eco.sim.examples import chain_robot, synthetic_robots

CHOICES = np.array([-3.0, -1.5, 0.0, 1.5, 3.0], np.float32)
"""Bang-bang hinge targets [rad]; the designs' limits are +-1.5 rad, so +-3 (clamped onto them)
drives hinges into their limits and the hard stops fire in most substeps."""
STATE_ARRAYS = ("joint_q", "joint_qd", "body_q", "body_qd", "body_f")
SOLVER_ARRAYS = ("angular_before_stop", "robot_stopped", "momentum_predicted")


def _specs():
    return synthetic_robots(3, 16, seed=5) + [chain_robot(bone_count=4, axes=("y", "z"))]


def _pair(config: SimConfig, device: str):
    """(one launch, separate launches): two simulations of ``_specs()``, launched directly."""
    one = build_simulation(_specs(), config, device=device, capture=False)
    separate = build_simulation(_specs(), config, device=device, capture=False)
    separate.solver._one_rigid_launch = False
    assert one.solver._one_rigid_launch
    return one, separate


def _arrays(sim) -> dict[str, np.ndarray]:
    """Every array a substep writes: both states' bones, nodes and history, the solver's buffers."""
    out = {}
    for s, state in enumerate(sim.states):
        for name in STATE_ARRAYS:
            out[f"{name}{s}"] = getattr(state.body, name).numpy().copy()
        out[f"x{s}"], out[f"v{s}"] = state.x.numpy().copy(), state.v.numpy().copy()
    health = sim.states[0].health
    out["fault"], out["frozen"] = health.fault.numpy().copy(), health.frozen.numpy().copy()
    out["joint_f"] = sim.solver.featherstone_control.joint_f.numpy().copy()
    out["L"] = sim.solver.featherstone.L.numpy().copy()
    for name in SOLVER_ARRAYS:
        out[name] = getattr(sim.solver, name).numpy().copy()
    return out


def _lockstep(one, separate, periods: int, targets):
    """``periods`` control periods of both simulations substep by substep with the targets
    ``targets(period, rng)`` (J,). Returns the worst absolute difference per array over all
    substeps, the mask of the robots a hinge stop moved, per substep (substeps, R), the frozen
    flags at the end, and the absolute difference per array after the first substep."""
    worst: dict[str, float] = {}
    first: dict[str, float] = {}
    stopped = []
    rng = np.random.default_rng(1)
    for period in range(periods):
        target = targets(period, rng)
        for sim in (one, separate):
            sim.control.target.assign(target)
        for k in range(one.model.substeps):
            one.substep(k)
            separate.substep(k)
            a, b = _arrays(one), _arrays(separate)
            for name in a:
                assert np.isfinite(b[name]).all(), name
                d = float(np.abs(a[name].astype(np.float64) - b[name].astype(np.float64)).max(initial=0.0))
                worst[name] = max(worst.get(name, 0.0), d)
                if period == 0 and k == 0:
                    first[name] = d
            stopped.append(b["robot_stopped"])
        one.end_period()
        separate.end_period()
    return worst, np.array(stopped), separate.states[0].health.frozen.numpy(), first


def _bang_bang(period, rng):
    return CHOICES[rng.integers(0, 5, _bang_bang.joints)]


def _check(worst: dict[str, float], bound: float, scale: dict[str, float] | None = None) -> None:
    """Every worst difference at most ``bound``, times the array's largest magnitude (at least 1)
    where ``scale`` gives it."""
    bad = {k: v for k, v in worst.items() if v > bound * (max(1.0, scale[k]) if scale else 1.0)}
    assert not bad, bad


def test_one_launch_equals_separate_launches_under_bang_bang_targets():
    """Three control periods of three 16^3 designs and a chain under random bang-bang targets:
    every array of both states and the solver's buffers equal bit for bit after every substep;
    the hinge stops fired (targets past the limits drive hinges into them)."""
    one, separate = _pair(SimConfig(rigid_solver="fused"), "cpu")
    _bang_bang.joints = one.model.joint_count
    worst, stopped, frozen, _ = _lockstep(one, separate, 3, _bang_bang)
    _check(worst, 0.0)
    assert stopped.any() and not frozen.any()
    assert (stopped.any(axis=1) & ~stopped.all(axis=1)).any()  # substeps where some robots stopped, not all


def _into_limits(model):
    """Targets driving the even robots' hinges into alternate limits (+-3 rad, clamped onto the
    +-1.5 rad limits: the PD overshoots them and the hard stops fire) and holding the odd robots'
    at 0 rad (well inside: never stopped)."""
    start = model.joint_start.numpy()
    t = np.zeros(model.joint_count, np.float32)
    for r in range(0, model.robot_count, 2):
        t[start[r]:start[r + 1]] = np.where(np.arange(start[r], start[r + 1]) % 2 == 0, 3.0, -3.0)
    return lambda period, rng: t


def test_one_launch_equals_separate_launches_when_hinges_hit_their_limits():
    """The even robots' hinges driven into their limits, the odd robots' held inside them (the
    stops, and the forward kinematics after them, fire for the first, never for the others), the
    mass matrix kept 3 substeps, no momentum projection: bit for bit equal after every substep.
    (Leaving out the forward kinematics after the stops fails this test and the others.)"""
    config = SimConfig(rigid_solver="fused", mass_matrix_interval=3, momentum_projection=False)
    one, separate = _pair(config, "cpu")
    worst, stopped, frozen, _ = _lockstep(one, separate, 2, _into_limits(one.model))
    _check(worst, 0.0)
    assert stopped[:, 0::2].any(axis=0).all() and not stopped[:, 1::2].any()
    assert not frozen.any()


def test_one_launch_holds_a_frozen_robot_as_the_separate_launches_do():
    """A non-finite target for robot 1's hinges in the first period: the PD sets its fault, the
    period's end freezes it, and both paths hold it at its last healthy state for two more
    periods, bit for bit equal to each other after every substep."""
    one, separate = _pair(SimConfig(rigid_solver="fused"), "cpu")
    _bang_bang.joints = one.model.joint_count
    hinges = slice(*one.model.joint_start.numpy()[1:3])

    def targets(period, rng):
        t = _bang_bang(period, rng)
        if period == 0:
            t[hinges] = np.nan
        return t

    worst, _, frozen, _ = _lockstep(one, separate, 3, targets)
    _check(worst, 0.0)
    assert frozen.tolist() == [0, 1, 0, 0]
    bones = slice(*one.model.bone_start.numpy()[1:3])
    held = one.states[0].body.body_q.numpy()[bones]
    np.testing.assert_array_equal(held, one.states[0].health.body_q_saved.numpy()[bones])
    assert not one.states[0].body.body_qd.numpy()[bones].any()


def test_one_launch_under_graph_replay_equals_direct_separate_launches():
    """Graph replay of the one-launch substeps (``Simulation.step``) against the separate launches
    run directly: the observations equal bit for bit over three periods."""
    def rollout(sim):
        rng = np.random.default_rng(3)
        out = []
        for _ in range(3):
            sim.step(torch.as_tensor(CHOICES[rng.integers(0, 5, sim.model.joint_count)]))
            out.append(np.concatenate([sim.obs.bone_pose.numpy().ravel(), sim.obs.voxel_position.numpy().ravel(),
                                       sim.obs.bone_twist.numpy().ravel()]))
        return np.stack(out)

    config = SimConfig(rigid_solver="fused")
    replayed = build_simulation(_specs(), config, device="cpu")
    assert replayed.graph is not None
    separate = build_simulation(_specs(), config, device="cpu", capture=False)
    separate.solver._one_rigid_launch = False
    np.testing.assert_array_equal(rollout(replayed), rollout(separate))


def test_fused_substep_launches():
    """With the fused solver steps 4-7 are one launch per substep; with Newton's they stay apart."""
    fused = substep_launches(build_simulation(_specs(), SimConfig(rigid_solver="fused"), device="cpu", capture=False))
    assert fused.get("rigid_substep_fused") == 1.0
    for name in ("pd_torques_and_predicted_momentum", "featherstone_step", "hinge_stops",
                 "correct_momenta_and_hold_frozen", "eval_articulation_fk"):
        assert name not in fused, name
    newton_path = substep_launches(build_simulation(_specs(), SimConfig(), device="cpu", capture=False))
    assert "rigid_substep_fused" not in newton_path
    assert newton_path["hinge_stops"] == 1.0 and newton_path["eval_articulation_fk"] == 1.0
    assert sum(newton_path.values()) - sum(fused.values()) > 4


@wp.kernel
def _masked_fk(mask: wp.array(dtype=wp.bool), articulation_start: wp.array(dtype=int),
               articulation_end: wp.array(dtype=int), joint_q_start: wp.array(dtype=int),
               joint_qd_start: wp.array(dtype=int), joint_ancestor: wp.array(dtype=int),
               joint_child: wp.array(dtype=int), joint_X_p: wp.array(dtype=wp.transform),
               joint_X_c: wp.array(dtype=wp.transform), joint_axis: wp.array(dtype=wp.vec3),
               joint_q: wp.array(dtype=float), joint_qd: wp.array(dtype=float),
               body_q: wp.array(dtype=wp.transform), body_qd: wp.array(dtype=wp.spatial_vector)):
    a = wp.tid()
    if mask[a]:
        articulation_fk(a, articulation_start, articulation_end, joint_q_start, joint_qd_start, joint_ancestor,
                        joint_child, joint_X_p, joint_X_c, joint_axis, joint_q, joint_qd, body_q, body_qd)


def _fk_pair(device: str):
    """Newton's masked ``eval_fk`` and ``articulation_fk`` of the same random coordinates (root
    moved and turned, hinges anywhere in +-1 rad, random rates) into copies of the same state."""
    sim = build_simulation(_specs(), SimConfig(rigid_solver="fused"), device=device, capture=False)
    nm = sim.model.newton
    rng = np.random.default_rng(4)
    q = nm.joint_q.numpy().copy()
    qd = rng.normal(size=nm.joint_dof_count).astype(np.float32)
    q[sim.model.joint_coord.numpy()] += rng.uniform(-1, 1, sim.model.joint_count).astype(np.float32)
    for c in nm.joint_q_start.numpy()[nm.articulation_start.numpy()[: nm.articulation_count]]:
        quat = rng.normal(size=4)
        q[c:c + 3] += rng.normal(size=3).astype(np.float32)
        q[c + 3:c + 7] = (quat / np.linalg.norm(quat)).astype(np.float32)
    mask_np = np.arange(nm.articulation_count) % 2 == 0
    mask = wp.array(mask_np, dtype=wp.bool, device=device)
    joint_q, joint_qd = wp.array(q, device=device), wp.array(qd, device=device)
    ref, got = nm.state(), nm.state()
    newton.eval_fk(nm, joint_q, joint_qd, ref, mask=mask)
    wp.launch(_masked_fk, dim=nm.articulation_count, device=device,
              inputs=[mask, nm.articulation_start, nm.articulation_end, nm.joint_q_start, nm.joint_qd_start,
                      nm.joint_ancestor, nm.joint_child, nm.joint_X_p, nm.joint_X_c, nm.joint_axis, joint_q, joint_qd],
              outputs=[got.body_q, got.body_qd])
    untouched = ~np.repeat(mask_np, np.diff(sim.model.bone_start.numpy()))
    np.testing.assert_array_equal(got.body_q.numpy()[untouched], nm.body_q.numpy()[untouched])
    assert not np.array_equal(got.body_q.numpy(), nm.body_q.numpy())
    return ref, got


def test_articulation_fk_is_newtons_eval_fk():
    """On the CPU ``articulation_fk`` writes Newton's masked ``eval_fk`` poses and twists bit for
    bit (the same operations), and leaves the unmasked articulations alone."""
    ref, got = _fk_pair("cpu")
    np.testing.assert_array_equal(got.body_q.numpy(), ref.body_q.numpy())
    np.testing.assert_array_equal(got.body_qd.numpy(), ref.body_qd.numpy())


@pytest.mark.cuda
def test_articulation_fk_is_newtons_eval_fk_on_cuda():
    """``articulation_fk`` against Newton's masked ``eval_fk`` (its tile kernel on CUDA) to float32 rounding."""
    ref, got = _fk_pair("cuda")
    np.testing.assert_allclose(got.body_q.numpy(), ref.body_q.numpy(), rtol=0, atol=2e-6)
    np.testing.assert_allclose(got.body_qd.numpy(), ref.body_qd.numpy(), rtol=0, atol=2e-5)


@pytest.mark.cuda
@pytest.mark.parametrize("case", ["bang_bang", "into_limits", "frozen"])
def test_one_launch_equals_separate_launches_on_cuda(case):
    """The lockstep comparisons on the GPU (module docstring): after the first substep every array
    within 1e-5 of its largest magnitude (at least 1, SI units); over two periods both runs finite,
    the stops fired in both, and a frozen robot held in both."""
    limits = case == "into_limits"
    config = SimConfig(rigid_solver="fused", mass_matrix_interval=3 if limits else 1, momentum_projection=not limits)
    one, separate = _pair(config, "cuda")
    _bang_bang.joints = one.model.joint_count
    hinges = slice(*one.model.joint_start.numpy()[1:3])
    into = _into_limits(one.model)

    def targets(period, rng):
        t = into(period, rng) if limits else _bang_bang(period, rng)
        if case == "frozen" and period == 0:
            t = t.copy()
            t[hinges] = np.nan
        return t

    scale = {k: float(np.abs(v.astype(np.float64)).max(initial=0.0)) for k, v in _arrays(separate).items()}
    _, stopped, frozen, first = _lockstep(one, separate, 2, targets)  # asserts both runs finite at every substep
    first.pop("L", None)  # the factor is compared through what it solves for
    _check(first, 1e-5, scale)
    assert stopped.any()
    expected = [0, 1, 0, 0] if case == "frozen" else [0, 0, 0, 0]
    assert frozen.tolist() == expected and one.states[0].health.frozen.numpy().tolist() == expected
