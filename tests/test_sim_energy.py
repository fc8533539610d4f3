"""Energy balance of eco.sim (eco/sim/energy.py): the motors are the only source of energy.

E(t) - E(0) <= W_motor(t) (+ the bookkeeping's small O(dx^3) error); the hinge effective inertia
that caps the PD and limit gains is a lower bound of the simulated one (CPU).
"""

from __future__ import annotations

import numpy as np
import pytest

from eco.sim import SimConfig, build_simulation
from eco.sim.energy import run_audit, total_linear_momentum
from eco.sim.examples import a_frame_robot, chain_robot, column_robot
from eco.sim.hinge_inertia import skeleton_hinge_inertia
from eco.sim.layout import build_layout

A = 0.04  # the repro-16 sweep's voxels (16^3 designs at 4 cm)
ANGLES = np.array([-1.4, -0.7, 0.0, 0.7, 1.4])
# every damper and friction off, no gravity or terrain: only springs, hinge limits and motors
FREE_CONSERVATIVE = dict(damping_ratio=0.0, tissue_damping=0.0, contact_damping_ratio=0.0, static_friction=0.0,
                         dynamic_friction=0.0, joint_limit_kd=0.0, gravity=0.0, terrain="none")


def bare_pair():
    """Two bare 4 x 2 x 2-voxel bones along x joined by a y hinge (no soft tissue)."""
    return chain_robot(bone_count=2, bone_length=4, bone_width=2, soft_shell=0, axes=("y",), voxel_size=A)


def test_hinge_inertia_of_a_free_pair_is_half_a_bone_inertia_about_its_com():
    # closed form: a torque on the hinge of two identical free bones spins each about its own COM
    # at half the hinge rate (momentum zero, mirror symmetry), so I_eff = I_com / 2 with the solid
    # box I_com = M (L^2 + w^2) / 12; the old bound (half the inertia about the hinge line,
    # I_com + M (L/2)^2) was 3.4x too large
    lay = build_layout([bare_pair()], SimConfig(voxel_size=A))
    mass = 16 * 1500.0 * A**3
    closed = mass * ((4 * A) ** 2 + (2 * A) ** 2) / 24.0
    exact = skeleton_hinge_inertia(lay.bone_offset, lay.joint_offset, lay.root_bone, lay.bone_mass, lay.bone_com,
                                   lay.bone_inertia, lay.joint_parent, lay.joint_child, lay.joint_anchor, lay.joint_axis)
    assert exact[0] == pytest.approx(closed, rel=1e-9)
    assert lay.joint_inertia[0] == pytest.approx(closed, rel=1e-9)


def test_hinge_inertia_bounds_the_simulated_response_to_a_torque():
    # from rest with no other force, one substep gives qd = tau dt / I_sim exactly
    specs = [bare_pair(), chain_robot(3, 4, 2, 0, ("y", "z"), voxel_size=A), a_frame_robot(voxel_size=A)]
    sim = build_simulation(specs, SimConfig(voxel_size=A, **FREE_CONSERVATIVE), device="cpu", capture=False)
    sim.reset()
    sim.control.target.assign(np.full(sim.model.joint_count, 1.4, np.float32))
    sim.substep(0)
    tau = sim.solver.featherstone_control.joint_f.numpy()[sim.model.joint_dof.numpy()]
    qd = sim.states[1].body.joint_qd.numpy()[sim.model.joint_dof.numpy()]
    single = [int(sim.model.layout.joint_offset[0]), int(sim.model.layout.joint_offset[2])]  # one-hinge robots
    simulated = tau[single] * sim.model.dt / qd[single]
    bound = sim.model.layout.joint_inertia[single] + sim.model.config.joint_armature
    assert np.all(bound <= simulated * (1 + 1e-4)), (bound, simulated)
    assert bound[0] == pytest.approx(simulated[0], rel=1e-3)  # the pair: exact


def test_energy_balance_is_tight_for_a_hinge_inside_its_limits():
    # no damper but the motor's own kd (part of W): E(t) - E(0) = W(t) up to the O(dx^3) error
    sim = build_simulation([bare_pair()], SimConfig(voxel_size=A, **FREE_CONSERVATIVE), device="cpu", capture=False)
    res = run_audit(sim, np.array([0.3]), periods=3)
    scale = np.abs(res.work).max()
    assert scale > 0.1
    assert np.abs(res.excess).max() < 0.005 * scale, (np.abs(res.excess).max(), scale)


def test_a_hinge_limit_impact_returns_no_more_energy_than_it_took():
    # the bare pair slams into its +1.5 rad limit at ~31 rad/s with undamped limit springs. With the
    # old inertia bound the limit ran at omega dt 1.8 and the pair left the limit with +1.03 J that
    # no motor supplied (restitution 1.19). Since issue 43 a hinge past its limit is put back on it
    # with its outward rate zeroed after every substep (kernels/joints.py, hinge_limit_stop): a
    # perfectly inelastic stop, which takes the impact's energy and leaves no limit spring stretched
    sim = build_simulation([bare_pair()], SimConfig(voxel_size=A, **FREE_CONSERVATIVE), device="cpu", capture=False)
    res = run_audit(sim, np.array([1.4]), periods=3)
    assert max(p.limit[0] for p in res.parts) == 0.0
    assert res.excess.min() < -0.1, "the pair should have hit its limit (and the stop taken energy)"
    assert res.excess.max() < 0.25, res.excess.max()


def designs():
    """A-frame, soft column on a bone base, 3-bone chain in tissue (4 cm voxels)."""
    return [a_frame_robot(voxel_size=A), column_robot(height=6, width=3, voxel_size=A),
            chain_robot(3, 3, 2, 1, ("y", "z"), voxel_size=A)]


def random_targets(joints: int, periods: int, seed: int) -> np.ndarray:
    return ANGLES[np.random.default_rng(seed).integers(0, 5, (periods, joints))]


@pytest.mark.parametrize("terrain", ["flat", "potholes"])
def test_default_physics_creates_no_energy_and_flipped_damping_is_caught(terrain):
    # default physics, random targets at the control rate for 1.5 s: every substep satisfies
    # E(t) - E(0) <= W_motor(t) + tol. The same check must fail when a damper pumps energy in
    # (fault injection: the lattice link dampers with a negative ratio; the robots may blow up and
    # freeze, the excess before that is what counts)
    tol = 0.05  # [J]; the default physics sits at <= 0 (it dissipates most of the motor work)
    for ratio, should_pass in ((0.1, True), (-0.1, False)):
        # 10 N m motors on potholes, as the Potholes task has them (eco.tasks.potholes)
        config = SimConfig(voxel_size=A, terrain=terrain, damping_ratio=ratio, torque_limit=10.0 if terrain == "potholes" else None)
        sim = build_simulation(designs(), config, device="cpu", capture=False)
        seq = random_targets(sim.model.joint_count, 15, seed=3)
        res = run_audit(sim, lambda p, seq=seq: seq[p], periods=15, record_every=2)
        worst = np.nanmax(res.excess)  # a blown-up robot turns non-finite before it freezes
        if should_pass:
            assert worst <= tol, worst
            assert not res.frozen.any()
            assert res.work[-1].max() > 10.0  # the motors did work (the A-frame has little to move)
        else:
            assert worst > 10 * tol, worst


def test_a_passive_drop_loses_energy():
    # zero targets, released 2 cm above the ground: E(t) <= E(0) + tol at every substep (the
    # motors only hold the pose: their work is counted and is small)
    config = SimConfig(voxel_size=A, start_gap=0.02)
    sim = build_simulation(designs(), config, device="cpu", capture=False)
    res = run_audit(sim, np.zeros(sim.model.joint_count), periods=8, record_every=2)
    assert np.all(res.energy - res.energy[0] <= np.maximum(res.work, 0.0) + 0.02)
    assert np.all(res.energy[-1] < res.energy[0] - 0.1)  # the landing dissipated energy


def square_wave(joints: int, periods: int) -> np.ndarray:
    """+-1.4 rad, period 0.4 s at 10 Hz, hinges alternating in phase: (periods, joints)."""
    phase = np.arange(joints) % 2
    return np.array([np.where(((p // 2) + phase) % 2 == 0, 1.4, -1.4) for p in range(periods)], np.float32)


@pytest.mark.parametrize("projection, bound", [(True, 0.010), (False, None)])
def test_free_robots_do_not_swim_under_a_square_wave(projection, bound):
    # no gravity, no terrain: only internal forces, the COM must stay put. Featherstone's step leaks
    # linear momentum at O(dt); a periodic gait adds it up: without the projection a bare 3-bone
    # chain at 4 cm voxels swam 0.27 m in 4 s (the check must see it: projection False), with it
    # 4 mm (the positions' own O(dt) error; momentum stays at 1e-5 kg m/s)
    specs = [chain_robot(3, 4, 2, 0, ("y", "z"), voxel_size=A), chain_robot(3, 4, 2, 1, ("y", "z"), voxel_size=A)]
    config = SimConfig(voxel_size=A, gravity=0.0, terrain="none", momentum_projection=projection)
    sim = build_simulation(specs, config, device="cpu")
    start = sim.obs.robot_com.double().numpy().copy()
    for targets in square_wave(sim.model.joint_count, 40):
        sim.step(targets)
    drift = np.linalg.norm(sim.obs.robot_com.double().numpy() - start, axis=1)
    assert not sim.obs.robot_frozen.any()
    if bound is not None:
        assert np.all(drift < bound), drift
        assert np.abs(total_linear_momentum(sim)).max() < 1e-3
    else:
        assert drift.max() > 0.1, drift
