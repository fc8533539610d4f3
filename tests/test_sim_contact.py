"""Terrain contact and mass-matrix reuse of eco.sim against closed forms (CPU).

- Static friction must hold a bone contact against the load its bone carries: a passive A-frame
  standing on bare bone feet is a statics problem with a closed-form friction threshold.
- The contact damper under a bone must damp the bone's own mass: a rigid bar dropped onto the
  ground from contact is a damped oscillator whose overshoot has a closed form.
- A free robot's centre of mass must stay put under internal (motor) forces.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from eco.sim import SimConfig, build_simulation
from eco.sim.energy import total_linear_momentum
from eco.sim.examples import a_frame_robot, chain_robot, column_robot, synthetic_robots

GRAVITY = 9.81


def required_friction(spec) -> float:
    """Friction coefficient a passive A-frame needs at its feet (statics, from the voxels).

    For one leg (mass m, COM x_c, foot contact x_f, hinge apex (x_a, z_a), foot height z_f),
    symmetry gives each foot the normal force N = m g; moments about the apex give the horizontal
    force H = m g (x_f - x_c) / (z_a - z_f), so the feet hold iff mu >= H / N.
    """
    pos = (spec.voxel_coords + 0.5) * spec.voxel_size
    bone = spec.voxel_bone
    apex = spec.joint_anchor[0]
    mus = []
    for b in range(2):
        own = pos[bone == b]
        feet = own[own[:, 2] <= own[:, 2].min() + 1e-9]
        x_c = own[:, 0].mean()
        x_f, z_f = feet[:, 0].mean(), feet[:, 2].mean()
        mus.append(abs(x_f - x_c) / (apex[2] - z_f))
    return float(np.mean(mus))


def a_frame_splay(mu: float, dt: float | None = None, seconds: float = 3.0) -> tuple[float, float]:
    """(feet splay [m], |hinge angle| [rad]) of a passive A-frame on bare bone feet after ``seconds``."""
    spec = a_frame_robot()
    config = SimConfig(joint_target_ke=0.0, joint_target_kd=0.0, static_friction=mu, dynamic_friction=0.8 * mu, dt=dt)
    sim = build_simulation([spec], config, device="cpu")
    x0 = sim.obs.voxel_position.clone()
    feet = x0[:, 2] < x0[:, 2].min() + 1e-6
    left = x0[:, 0] < x0[feet, 0].mean()

    def span():
        x = sim.obs.voxel_position
        return float(x[feet & ~left, 0].mean() - x[feet & left, 0].mean())

    start = span()
    for _ in range(int(round(seconds * config.control_hz))):
        sim.step()
    assert not sim.obs.robot_frozen.any()
    return span() - start, abs(float(sim.obs.joint_angle[0]))


def test_a_frame_needs_the_closed_form_friction_at_its_feet():
    spec = a_frame_robot()
    assert np.all(spec.voxel_bone >= 0), "the A-frame must stand on bare bone"
    mu_needed = required_friction(spec)
    assert 0.2 < mu_needed < 0.3  # tan(atan(1/2)) / 2 = 0.25 for ideal bars
    # 10% above the threshold the frame stands (the landing's transient may slip a few mm)
    splay, angle = a_frame_splay(1.1 * mu_needed)
    assert splay < 0.01 and angle < 0.1, (splay, angle)
    # at twice the threshold the feet hold: only the elastic anchor gives (H / (n k) < 0.5 mm)
    splay, angle = a_frame_splay(2.0 * mu_needed)
    assert abs(splay) < 5e-4 and angle < 0.005, (splay, angle)
    # 10% below it they slide and the frame collapses onto the hinge limit
    splay, angle = a_frame_splay(0.9 * mu_needed)
    assert splay > 0.05 and angle > 1.0, (splay, angle)


def test_bone_friction_converges_as_the_substep_shrinks():
    """The paper's friction (1.0) at the default substep and at a quarter of it: the same stance."""
    default, _ = a_frame_splay(1.0)
    fine, _ = a_frame_splay(1.0, dt=SimConfig().stable_dt() / 4)
    assert abs(default) < 1e-3 and abs(default - fine) < 2e-4, (default, fine)


@pytest.mark.parametrize("zeta", [0.5, 0.2])
def test_contact_under_a_bone_damps_the_bone_mass_at_the_stated_ratio(zeta):
    """A rigid 8 x 4 x 4 bone bar (two bones, one stiff hinge) released touching the ground.

    Its n = 32 bottom nodes are springs k in parallel under mass M: static sink M g / (n k), and
    the first maximum overshoots it by exp(-pi zeta / sqrt(1 - zeta^2)) when each damper is
    2 zeta sqrt(k M / n). With the soft-node mass in the damper zeta would be 0.37 x smaller.
    """
    spec = chain_robot(bone_count=2, bone_length=4, bone_width=4, soft_shell=0)
    assert np.all(spec.voxel_bone >= 0) and len(spec.voxel_coords) == 128
    config = SimConfig(start_gap=0.0, control_hz=2000.0, contact_damping_ratio=zeta)
    sim = build_simulation([spec], config, device="cpu")
    z0 = float(sim.obs.robot_com[0, 2])
    sink = []
    for _ in range(800):  # 0.4 s at 0.5 ms: ~20 periods of the 50 Hz contact mode
        sim.step()
        sink.append(z0 - float(sim.obs.robot_com[0, 2]))
    sink = np.array(sink)
    static = float(spec.bone_mass.sum()) * GRAVITY / (32 * config.contact_stiffness())
    assert sink[-1] == pytest.approx(static, rel=0.01)
    overshoot = sink.max() / sink[-1] - 1.0
    expected = np.exp(-np.pi * zeta / np.sqrt(1 - zeta**2))
    assert overshoot == pytest.approx(expected, abs=0.03), (overshoot, expected)


def test_free_robots_keep_their_centre_of_mass_under_random_actions():
    """No gravity, no terrain: every force is internal, so each robot's COM must stay where it
    is. Featherstone's semi-implicit step leaks momentum by O(dt) and more while a mass matrix is
    reused; the default reuse (at most ``mass_matrix_max_age``) keeps 2 s of random +-1.4 rad
    targets on 0.64 m robots (2 cm voxels) under 15 mm of drift. Reusing it for 8 substeps
    (~7 ms, the old default) drifted 26-86 mm.
    """
    a = 0.02
    specs = synthetic_robots(4, 32, seed=5, voxel_size=a)
    joints = sum(s.joint_count for s in specs)
    targets = np.random.default_rng(1).choice([-1.4, -0.7, 0.0, 0.7, 1.4], size=(20, joints)).astype(np.float32)
    config = SimConfig(voxel_size=a, gravity=0.0, terrain="none")
    assert config.effective_mass_matrix_interval() * config.substep_dt() <= config.mass_matrix_max_age
    sim = build_simulation(specs, config, device="cpu")
    start = sim.obs.robot_com.double().clone()
    for t in range(20):
        sim.step(targets[t])
    drift = (sim.obs.robot_com.double() - start).norm(dim=1)
    assert not sim.obs.robot_frozen.any()
    assert torch.all(drift < 0.015), drift


@pytest.mark.parametrize("voxel_size, interval", [(0.01, 2), (0.02, 1), (0.04, 1)])
def test_mass_matrix_interval_follows_from_its_age_bound(voxel_size, interval):
    config = SimConfig(voxel_size=voxel_size)
    assert config.effective_mass_matrix_interval() == interval
    # a reuse (interval > 1) never spans longer than the bound; one more substep would
    assert interval == 1 or interval * config.substep_dt() <= config.mass_matrix_max_age
    assert (interval + 1) * config.stable_dt() > config.mass_matrix_max_age
    assert config.substeps_per_period() % math.lcm(2, interval) == 0
    assert SimConfig(voxel_size=voxel_size, mass_matrix_interval=8).effective_mass_matrix_interval() == 8


def column_ringing_rate(tissue_damping: float) -> float:
    """Decay rate [1/s] of the tip oscillation of a soft column (20 layers, 8 x 8) released
    unstrained on its bone base: log of the half-amplitude ratio of two windows 0.4 s apart."""
    config = SimConfig(tissue_damping=tissue_damping, control_hz=200.0)
    sim = build_simulation([column_robot(height=20, width=8)], config, device="cpu")
    tip = sim.obs.voxel_position[:, 2] > sim.obs.voxel_position[:, 2].max() - 1e-6
    z = []
    for _ in range(180):  # 0.9 s
        sim.step()
        z.append(float(sim.obs.voxel_position[tip, 2].mean()))
    z = np.array(z)
    half_amplitude = lambda a, b: (z[a:b].max() - z[a:b].min()) / 2  # noqa: E731
    return float(np.log(half_amplitude(40, 100) / half_amplitude(120, 180)) / 0.4)


def test_tissue_damping_damps_the_slow_modes_at_half_its_rate():
    """Mass-proportional damping c relative to the skeleton takes every mode's amplitude down
    as exp(-c t / 2) (on top of what the link dampers do, which is little for the slow modes)."""
    links_only = column_ringing_rate(0.0)
    assert links_only < 1.0, "the link dampers alone should leave the axial mode ringing"
    for c in (SimConfig().tissue_damping, 20.0):
        extra = column_ringing_rate(c) - links_only
        assert extra == pytest.approx(c / 2, rel=0.15), (c, extra)


def test_tissue_damping_conserves_momentum_in_free_space():
    """Its forces come in pairs (soft node, attached bone, same point): no gravity or terrain,
    random targets, and the total momentum stays at the integrator's level with or without it."""
    specs = [column_robot(height=6, width=4), chain_robot(bone_count=3, axes=("z", "y"))]
    targets = np.random.default_rng(0).choice([-0.7, 0.7], size=(3, sum(s.joint_count for s in specs)))
    momentum, scale = [], []
    for c in (0.0, 200.0):
        config = SimConfig(gravity=0.0, terrain="none", dt=2.5e-5, mass_matrix_interval=1, tissue_damping=c)
        sim = build_simulation(specs, config, device="cpu")
        lay = sim.model.layout
        peak = 0.0
        for t in range(3):
            sim.step(targets[t].astype(np.float32))
            speed = np.linalg.norm(sim.obs.voxel_velocity.numpy(), axis=1)
            peak = max(peak, float((lay.voxel_mass * speed).sum()))
        momentum.append(np.linalg.norm(total_linear_momentum(sim), axis=1).max())
        scale.append(peak)
    assert scale[0] > 1e-2, "nothing moved: the test would be vacuous"
    # with the momentum projection (kernels/momentum.py) both stay at float32 rounding (~3e-8 and
    # 5e-8 kg m/s against a sum of m |v| of 0.03): the damping adds nothing (a missing reaction on
    # the bones leaked 0.018 kg m/s, which the projection cannot hide: it only sees the bones'
    # forces, so the soft nodes' unpaired momentum would stay)
    assert momentum[0] < 1e-5 * scale[0], (momentum, scale)
    assert momentum[1] < 1e-5 * scale[0], (momentum, scale)
