"""Issue 43: every body the compiler admits simulates stably at the default settings, and hinges
hold their limits (CPU; the same bodies on CUDA in the ``cuda``-marked tests).

- A free-standing soft column whose only bones are two 2-voxel bones in its top layer exploded
  within 7 substeps of the default config (explicit tissue damping against a tiny bone); it must
  stand and sag by the elastic closed form of a column under its own weight.
- Adversarial bodies (small bones under much tissue, long thin bones, single-voxel-row bones, a
  body at the compiler's rigid-ratio bound) stay finite for 10 s of random targets.
- Hinges stay within 0.05 rad of their limits under saturated motors and bang-bang targets at 10
  and 50 Hz at the 16^3, 32^3 and 64^3 voxel sizes, measured on the bones' poses every substep.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from eco.sim import SimConfig
from eco.sim.examples import _one_hinge_robot, chain_robot, demo_robot, soft_column_robot
from eco.sim.simulation import build_simulation

ACTIONS = np.array([-1.4, -0.7, 0.0, 0.7, 1.4], np.float32)
DEFAULT = SimConfig(voxel_size=None)  # the default settings at the specs' voxel size


def column_sag_closed_form(config: SimConfig, voxel: float, height: int) -> float:
    """Shortening [m] of a free column of ``height`` nodes, spacing a, under its own weight:
    link k from the top carries the weight of the k nodes above it, rho a^3 g k, over the
    area a^2, so it shortens by rho g a^2 k / E; summed over k = 1 .. n-1: rho g a^2 n (n-1) / 2E."""
    return config.soft_density * abs(config.gravity) * voxel**2 * height * (height - 1) / (2 * config.youngs_modulus)


def settled_sag(sim, periods: int = 30, settled_from: int = 20) -> float:
    """Mean over periods ``settled_from..periods`` of how much the column's top layer came down
    relative to its bottom layer [m] (the bottom's contact penetration taken out)."""
    z0 = sim.obs.voxel_position[:, 2].cpu().numpy().copy()
    top, bottom = z0 > z0.max() - 1e-6, z0 < z0.min() + 1e-6
    sags = []
    for _ in range(periods):
        sim.step()
        assert not sim.obs.robot_frozen.any(), "the column exploded"
        z = sim.obs.voxel_position[:, 2].cpu().numpy()
        sags.append((z0[top].mean() - z0[bottom].mean()) - (z[top].mean() - z[bottom].mean()))
    return float(np.mean(sags[settled_from:]))


@pytest.mark.parametrize("width, height, voxel", [(6, 10, 0.02), (10, 20, 0.01)])
def test_soft_column_on_two_small_bones_sags_by_the_elastic_closed_form(width, height, voxel):
    spec = soft_column_robot(width, height, voxel)
    assert spec.bone_count == 2 and (spec.voxel_bone >= 0).sum() == 4
    sim = build_simulation([spec], DEFAULT, device="cpu")
    sag = settled_sag(sim)
    expected = column_sag_closed_form(sim.model.config, voxel, height)  # 4.7 mm at 2 cm, 5.0 mm at 1 cm
    assert sag == pytest.approx(expected, rel=0.2), (sag, expected)


def soft_blob_robot(size: int = 8, voxel_size: float = 0.02):
    """A ``size``^3 cube of soft tissue around two single-voxel bones at its centre, joined by a
    hinge about y: a small skeleton (two voxels) under a large soft mass (size^3 - 2 voxels)."""
    coords = np.argwhere(np.ones((size,) * 3, bool)).astype(np.int32)
    bone = np.full(len(coords), -1, np.int32)
    c = size // 2
    for b, x in enumerate((c - 1, c)):
        bone[np.flatnonzero((coords == (x, c, c)).all(axis=1))[0]] = b
    return _one_hinge_robot(coords, bone, np.array([c, c + 0.5, c + 0.5]) * voxel_size, 1, voxel_size)


def rigid_ratio(spec) -> float:
    """The compiler's rigid ratio (bone voxels + 1) / (voxels + 1) (rejected below 0.2)."""
    return ((spec.voxel_bone >= 0).sum() + 1) / (len(spec.voxel_bone) + 1)


def adversarial_bodies(voxel: float = 0.02) -> dict:
    return {
        "two-voxel bones under a 6x6x10 soft column": soft_column_robot(6, 10, voxel),
        "single-voxel bones in an 8^3 soft cube": soft_blob_robot(8, voxel),
        "long thin bones (12 x 2 x 2) in tissue": chain_robot(3, bone_length=12, bone_width=2, soft_shell=1, voxel_size=voxel),
        "bones of one voxel row (8 x 1 x 1)": chain_robot(3, bone_length=8, bone_width=1, soft_shell=1,
                                                          axes=("z", "y"), voxel_size=voxel),
        "at the rigid-ratio bound": chain_robot(3, bone_length=4, bone_width=2, soft_shell=1, voxel_size=voxel),
    }


def run_random_targets(specs, device: str, seconds: float = 10.0, seed: int = 0):
    """Simulate ``specs`` under a random target per hinge and period; returns the simulation, the
    robots frozen at the end, and each robot's peak node speed [m/s]."""
    sim = build_simulation(specs, DEFAULT, device=device)
    rng = np.random.default_rng(seed)
    robot = sim.model.layout.voxel_robot
    peak = np.zeros(len(specs))
    for _ in range(int(round(seconds / sim.model.period))):
        sim.step(rng.choice(ACTIONS, size=sim.model.joint_count))
        speed = np.linalg.norm(sim.states[0].v.numpy(), axis=1)
        np.maximum.at(peak, robot, np.nan_to_num(speed, nan=np.inf))
    return sim, sim.states[0].health.frozen.numpy() != 0, peak


def check_adversarial(device: str) -> None:
    bodies = adversarial_bodies()
    assert 0.2 <= rigid_ratio(bodies["at the rigid-ratio bound"]) < 0.22
    sim, frozen, peak = run_random_targets(list(bodies.values()), device)
    names = list(bodies)
    assert not frozen.any(), [names[i] for i in np.flatnonzero(frozen)]
    assert np.isfinite(sim.states[0].x.numpy()).all() and np.isfinite(sim.states[0].body.body_qd.numpy()).all()
    # a limb swinging at a few rad/s moves its tissue at ~1 m/s; the fault threshold is 50 m/s
    assert peak.max() < 10.0, dict(zip(names, peak))
    assert sim.sim_time == pytest.approx(10.0)


@pytest.mark.slow
def test_adversarial_bodies_stay_finite_for_10_seconds_of_random_targets():
    check_adversarial("cpu")


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_adversarial_bodies_stay_finite_on_cuda():
    check_adversarial("cuda")


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
@pytest.mark.parametrize("width, height, voxel", [(6, 10, 0.02), (10, 20, 0.01)])
def test_soft_column_sags_by_the_closed_form_on_cuda(width, height, voxel):
    sim = build_simulation([soft_column_robot(width, height, voxel)], DEFAULT, device="cuda")
    sag = settled_sag(sim)
    assert sag == pytest.approx(column_sag_closed_form(sim.model.config, voxel, height), rel=0.2)


def hinge_angles_from_poses(sim, state) -> np.ndarray:
    """(J,) hinge angles [rad] measured on the bones' poses (not the joint coordinates): the
    rotation of the child relative to the parent about the hinge axis (rest pose: 0)."""
    lay = sim.model.layout
    q = state.body_q.numpy()[:, 3:7].astype(np.float64)  # (x, y, z, w)
    parent, child = lay.joint_parent, lay.joint_child
    qp, qc = q[parent], q[child]
    # q_rel = conj(qp) * qc
    pv, pw, cv, cw = -qp[:, :3], qp[:, 3], qc[:, :3], qc[:, 3]
    w = pw * cw - (pv * cv).sum(axis=1)
    v = pw[:, None] * cv + cw[:, None] * pv + np.cross(pv, cv)
    axis = sim.model.joint_axis_local.numpy().astype(np.float64)
    return 2.0 * np.arctan2((v * axis).sum(axis=1), w)


def worst_limit_excess(grid: int, hz: float, seconds: float, device: str = "cpu") -> tuple[float, float]:
    """Two radial quadrupeds at the grid's voxel size (0.64 m / grid): one under random
    bang-bang targets (+-1.4 rad, a new sign per hinge every period), one under saturated motors
    (+-10 rad: full torque toward a limit); returns the largest excess of any hinge angle over its
    limit [rad] over every substep, measured on the bones' poses, and the largest |angle| reached."""
    voxel = 0.64 / grid
    spec = demo_robot("quadruped-radial-8dof", grid=grid, voxel_size=voxel)
    sim = build_simulation([spec, spec], SimConfig(voxel_size=voxel, control_hz=hz), device=device, capture=False)
    amplitude = np.repeat([1.4, 10.0], spec.joint_count)
    upper = sim.model.joint_upper.numpy()
    rng = np.random.default_rng(grid)
    worst, reached = -np.inf, 0.0
    for _ in range(int(round(seconds * hz))):
        sim.control.target.assign((rng.choice([-1.0, 1.0], size=sim.model.joint_count) * amplitude).astype(np.float32))
        for k in range(sim.model.substeps):
            sim.substep(k)
            angle = hinge_angles_from_poses(sim, sim.states[1 - k % 2].body)
            worst = max(worst, float((np.abs(angle) - upper).max()))
            reached = max(reached, float(np.abs(angle).max()))
        sim.end_period()
    assert not sim.states[0].health.frozen.numpy().any()
    return worst, reached


@pytest.mark.parametrize("grid, seconds", [(16, 2.0), (32, 1.0), pytest.param(64, 0.6, marks=pytest.mark.slow)])
@pytest.mark.parametrize("hz", [10.0, 50.0])
def test_hinges_hold_their_limits_under_bang_bang_and_saturated_motors(grid, hz, seconds):
    worst, reached = worst_limit_excess(grid, hz, seconds)
    assert reached > 1.3, "the hinges should swing to their limits: the test would be vacuous"
    assert worst <= 0.05, worst


def skeleton_and_tissue_angular_momentum(sim) -> tuple[float, float]:
    """|total angular momentum| of robot 0 about the origin (soft nodes + bones) [kg m^2/s], and
    the scale sum m |r - mean| |v| of its soft nodes."""
    lay = sim.model.layout
    soft = lay.voxel_bone < 0
    m = lay.voxel_mass[soft, None]
    x, v = sim.states[0].x.numpy().astype(np.float64)[soft], sim.states[0].v.numpy().astype(np.float64)[soft]
    total = (m * np.cross(x, v)).sum(axis=0)
    q, qd = sim.states[0].body.body_q.numpy().astype(np.float64), sim.states[0].body.body_qd.numpy().astype(np.float64)
    mass, inertia = sim.model.newton.body_mass.numpy(), sim.model.newton.body_inertia.numpy().astype(np.float64)
    for b in range(len(mass)):
        qx, qy, qz, qw = q[b, 3:7]
        R = np.array([[1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
                      [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
                      [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)]])
        total += mass[b] * np.cross(q[b, :3], qd[b, :3]) + R @ inertia[b] @ R.T @ qd[b, 3:]
    scale = float((m[:, 0] * np.linalg.norm(x - x.mean(axis=0), axis=1) * np.linalg.norm(v, axis=1)).sum())
    return float(np.linalg.norm(total)), scale


def test_hinge_stops_keep_a_free_robots_angular_momentum():
    """A stop is internal: a 3-bone chain in free space (no gravity, no terrain) slammed into its
    limits by saturated targets keeps its angular momentum at the integrator's level (about 6% of
    sum m |r| |v|, as without stops); zeroing a hinge rate alone, with the root's velocity left
    as it was, spun it up to 1.2 times that scale."""
    spec = chain_robot(bone_count=3, bone_width=2, soft_shell=1, axes=("y", "z"), voxel_size=0.02)
    sim = build_simulation([spec], SimConfig(voxel_size=None, gravity=0.0, terrain="none"), device="cpu")
    rng = np.random.default_rng(0)
    worst, scale, reached = 0.0, 0.0, 0.0
    for _ in range(30):
        sim.step(rng.choice([-10.0, 10.0], size=sim.model.joint_count).astype(np.float32))
        momentum, s = skeleton_and_tissue_angular_momentum(sim)
        worst, scale = max(worst, momentum), max(scale, s)
        reached = max(reached, float(sim.obs.joint_angle.abs().max()))
    assert reached > 1.4, "the hinges should reach their limits"
    assert worst < 0.1 * scale, (worst, scale)
