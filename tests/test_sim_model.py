"""The simulator's parts (model, state, control, solver, period end): the voxel size comes from the
specs, ``SimSolver.step`` is the substep ``Simulation`` runs, the contact struct carries the
config's constants, and the VBD benchmark's bones and hinges are ours (one articulation builder)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import warp as wp

from eco.sim import SimConfig, build_simulation
from eco.sim.examples import chain_robot, column_robot
from eco.sim.layout import spec_voxel_size
from eco.sim.model import SimModel, resolve_config
from eco.sim.period import PeriodEnd
from eco.sim.solver import SimSolver
from eco.sim.state import SimControl, SimState
from eco.sim.terrain import contact_params

wp.config.quiet = True


def test_voxel_size_comes_from_the_specs():
    specs = [chain_robot(voxel_size=0.04), column_robot(voxel_size=0.04)]
    assert spec_voxel_size(specs) == 0.04
    sim = build_simulation(specs, SimConfig(voxel_size=None), device="cpu", capture=False)
    assert sim.model.config.voxel_size == 0.04 and sim.model.voxel_size == 0.04
    at = SimConfig(voxel_size=0.04)
    assert sim.model.dt == at.substep_dt() and sim.model.substeps == at.substeps_per_period()
    # a 4 cm soft node weighs rho a^3
    soft = sim.model.layout.voxel_bone < 0
    assert np.allclose(sim.model.layout.voxel_mass[soft], at.soft_density * 0.04**3)
    assert sim.model.contact.radius == pytest.approx(0.02)


def test_voxel_size_mismatches_are_refused_with_a_message():
    with pytest.raises(ValueError, match="robot 1 has voxel_size 0.02 m but robot 0 has 0.01 m"):
        spec_voxel_size([chain_robot(), chain_robot(voxel_size=0.02)])
    with pytest.raises(ValueError, match="the robots have voxel_size 0.01 m but the SimConfig says 0.04 m"):
        build_simulation([chain_robot()], SimConfig(voxel_size=0.04), device="cpu", capture=False)
    with pytest.raises(ValueError, match="SimConfig.voxel_size is None"):
        SimConfig(voxel_size=None).stable_dt()


def test_contact_struct_carries_the_config_constants():
    config = resolve_config([chain_robot(voxel_size=0.02)], SimConfig(voxel_size=None, terrain="potholes",
                                                                       pothole_cell=0.2, pothole_field=4.0))
    params = contact_params(config)
    assert params.terrain.kind == 2 and params.terrain.half_cells == 10
    assert params.terrain.cell == pytest.approx(0.2) and params.terrain.depth == pytest.approx(0.1)
    assert params.radius == pytest.approx(0.01)
    assert params.stiffness == pytest.approx(2.0 * 3.0e4 * 0.02)
    assert (params.static_friction, params.dynamic_friction) == pytest.approx((1.0, 0.8))


def test_one_solver_substep_of_a_free_falling_robot_is_one_symplectic_euler_step():
    """From rest, no terrain: every soft node gets v = g dt, x = x0 + g dt^2, for the dt passed
    (to the float32 rounding of the rest lengths, whose spring forces are ~1e-4 of gravity)."""
    config = SimConfig(terrain="none")
    model = SimModel([chain_robot()], config, "cpu")
    solver = SimSolver(model)
    a, b, control = SimState(model), SimState(model), SimControl(model)
    dt = 1.0e-4
    solver.step(a, b, control, dt)
    soft = model.layout.voxel_bone < 0
    v, x, x0 = b.v.numpy()[soft], b.x.numpy()[soft], model.layout.voxel_position[soft]
    g = config.gravity
    assert np.allclose(v[:, 2], g * dt, rtol=5e-4) and np.allclose(v[:, :2], 0.0, atol=5e-4 * abs(g) * dt)
    assert np.allclose(x[:, 2] - x0[:, 2], g * dt * dt, rtol=5e-3, atol=1e-11)
    # the bones fell the same: Featherstone's step gives their COM velocity g dt
    assert np.allclose(b.body.body_qd.numpy()[:, 2], g * dt, rtol=1e-4)


def test_solver_steps_by_hand_replay_the_simulation_bit_for_bit():
    """The parts driven by hand replay ``Simulation.step`` bit for bit, with two states that each
    own their contact history and health (the solver carries them from ``state_in`` to
    ``state_out``) where the simulation's share one."""
    specs = [chain_robot(), chain_robot(bone_count=3, axes=("z", "y"))]
    config = SimConfig()
    sim = build_simulation(specs, config, device="cpu", capture=False)
    assert sim.states[1].contact is sim.states[0].contact and sim.states[1].health is sim.states[0].health
    model = SimModel(specs, config, "cpu")
    solver = SimSolver(model)
    states, control = [SimState(model), SimState(model)], SimControl(model)
    assert states[1].contact is not states[0].contact
    end = PeriodEnd(model)
    # the simulation ran one block and one period end before its reset (kernel loading): so do we,
    # so that Featherstone's mass-matrix rebuild counter is in the same phase
    for k in range(model.capture_substeps):
        solver.step(states[k % 2], states[1 - k % 2], control, model.dt)
    end.launch(states[0])
    for s in states:
        s.reset(model)
    solver.reset()
    end.launch(states[0])
    rng = np.random.default_rng(0)
    for _ in range(3):
        target = rng.uniform(-1.0, 1.0, model.joint_count).astype(np.float32)
        sim.step(torch.as_tensor(target))
        control.target.assign(target)
        for k in range(model.substeps):
            solver.step(states[k % 2], states[1 - k % 2], control, model.dt)
        end.launch(states[0])
        assert np.array_equal(sim.states[0].x.numpy(), states[0].x.numpy())
        assert np.array_equal(sim.states[0].body.body_q.numpy(), states[0].body.body_q.numpy())
        assert np.array_equal(sim.states[0].contact.anchor.numpy(), states[0].contact.anchor.numpy())
        assert np.array_equal(sim.period_end.joint_angle.numpy(), end.joint_angle.numpy())
    assert not np.array_equal(states[0].x.numpy(), model.x_initial.numpy()), "nothing moved"


def test_vbd_benchmark_builds_our_bones_and_hinges():
    from eco.bench.sim import _build_vbd

    specs = [chain_robot(), chain_robot(bone_count=3, axes=("z", "y"))]
    sim = build_simulation(specs, SimConfig(), device="cpu", capture=False)
    vbd, _ = _build_vbd(specs, "cpu")
    ours = sim.model.newton
    for name in ("body_mass", "body_inertia", "body_q", "joint_type", "joint_parent", "joint_child", "joint_X_p",
                 "joint_X_c", "joint_axis", "joint_limit_lower", "joint_limit_upper", "joint_q_start",
                 "articulation_start"):
        assert np.array_equal(getattr(ours, name).numpy(), getattr(vbd, name).numpy()), name
    assert list(ours.body_label) == list(vbd.body_label)
    # the gains differ by design: ours applies its PD as joint_f, VBD through Newton's targets
    dofs = sim.model.joint_dof.numpy()
    assert np.all(ours.joint_target_ke.numpy()[dofs] == 0.0)
    assert np.allclose(vbd.joint_target_ke.numpy()[dofs], SimConfig().joint_target_ke)
