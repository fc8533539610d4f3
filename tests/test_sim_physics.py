"""Physics of eco.sim against closed forms and invariants (CPU)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from eco.sim import SimConfig, build_simulation
from eco.sim.energy import total_linear_momentum
from eco.sim.examples import chain_robot, demo_robot, synthetic_robots

GRAVITY = 9.81
ACTION_CHOICES = torch.tensor([-1.4, -0.7, 0.0, 0.7, 1.4])


def test_free_fall_follows_g_t2_over_2_before_contact():
    # robots start 1 m up: g t^2 / 2 = 0.785 m at t = 0.4 s, still 0.2 m above the ground
    specs = [chain_robot(), chain_robot(bone_count=2, axes=("z",))]
    sim = build_simulation(specs, SimConfig(start_gap=1.0), device="cpu")
    assert sim.graph is not None, "Warp's CPU graph capture should be available"
    start = sim.obs.robot_com[:, 2].clone()
    for period in range(1, 5):
        sim.step()
        t = period * sim.model.period
        drop = (start - sim.obs.robot_com[:, 2]).double()
        expected = 0.5 * GRAVITY * t * t
        assert torch.all((drop - expected).abs() < 0.01 * expected), (t, drop, expected)
    assert torch.all(sim.obs.voxel_position[:, 2] > 0.1), "contact happened before the check ended"


def test_demo_quadruped_comes_to_rest_on_flat_ground():
    spec = demo_robot("quadruped-radial-8dof", grid=32)
    config = SimConfig()
    sim = build_simulation([spec], config, device="cpu")
    for _ in range(20):  # 2 s to settle, zero targets
        sim.step()
    settled = sim.obs.robot_com[0].clone()
    lowest = []
    for _ in range(20):  # 2 s more
        sim.step()
        lowest.append(sim.obs.voxel_position[:, 2].min().item())
    # a voxel's bottom face sits a/2 under its centre: penetration = a/2 - z_centre
    penetration = config.voxel_size / 2 - min(lowest)
    assert penetration < config.voxel_size / 2, penetration
    assert penetration > 0.0, "the robot should touch the ground, not hover"
    drift = (sim.obs.robot_com[0] - settled).norm().item()
    assert drift < 1e-3, drift
    assert sim.obs.voxel_velocity.norm(dim=1).max().item() < 0.02
    assert not sim.obs.robot_frozen.any()


def test_actuation_without_gravity_contact_or_world_damping_conserves_linear_momentum():
    """Springs, the node-to-bone coupling and hinge torques are all internal forces.

    The lattice and the coupling conserve momentum exactly (pairwise equal and opposite forces);
    Featherstone's semi-implicit step in generalized coordinates does so only up to an O(dt)
    error that grows with the joint speeds (about 1% at the default dt under +-0.3 rad steps),
    so this test runs at dt = 2.5e-5 s and rebuilds the mass matrix every substep (a reused one
    adds an error that grows with its age: test_sim_contact.py). Relative error: |P| over the
    peak sum of m |v|.
    """
    specs = [chain_robot(), chain_robot(bone_count=3, axes=("z", "y")), chain_robot(bone_count=2, bone_width=3)]
    sim = build_simulation(specs, SimConfig(gravity=0.0, terrain="none", dt=2.5e-5, mass_matrix_interval=1),
                           device="cpu")
    lay = sim.model.layout
    targets = 0.3 * torch.tensor([1.0, -1.0, 1.0, 1.0, -1.0])
    peak = np.zeros(sim.model.robot_count)
    for _ in range(2):
        sim.step(targets)
        mass_speed = np.zeros(sim.model.robot_count)
        np.add.at(mass_speed, lay.voxel_robot, lay.voxel_mass * np.linalg.norm(sim.obs.voxel_velocity.numpy(), axis=1))
        peak = np.maximum(peak, mass_speed)
        relative = np.linalg.norm(total_linear_momentum(sim), axis=1) / peak
        assert np.all(relative < 1e-3), relative
    assert peak.min() > 1e-3, "the joints did not move the bodies: the test would be vacuous"
    assert sim.obs.joint_angle.abs().max() > 0.2


@pytest.fixture(scope="module")
def random_rollout():
    """16 valid synthetic 16^3 robots under random target angles for 5 simulated seconds."""
    specs = synthetic_robots(16, 16, seed=11)
    sim = build_simulation(specs, SimConfig(), device="cpu")
    generator = torch.Generator().manual_seed(1)
    angles, finite, frozen = [], [], []
    for _ in range(50):
        sim.step(ACTION_CHOICES[torch.randint(0, 5, (sim.model.joint_count,), generator=generator)])
        obs = sim.obs
        finite.append(bool(torch.isfinite(obs.voxel_position).all() and torch.isfinite(obs.voxel_velocity).all()
                           and torch.isfinite(obs.bone_pose).all() and torch.isfinite(obs.bone_twist).all()))
        angles.append(obs.joint_angle.clone())
        frozen.append(obs.robot_frozen.clone())
    return sim, torch.stack(angles), finite, torch.stack(frozen)


@pytest.mark.slow  # with the next test, 5 s of 16 random robots
def test_random_synthetic_robots_stay_finite_for_5_seconds(random_rollout):
    sim, angles, finite, frozen = random_rollout
    assert all(finite)
    assert not frozen.any(), f"robots flagged as exploded: {frozen[-1].nonzero().flatten().tolist()}"
    assert sim.sim_time == pytest.approx(5.0)
    # they did move: random targets swing the hinges by a good fraction of a radian
    assert (angles.max(dim=0).values - angles.min(dim=0).values).max() > 0.5


@pytest.mark.slow  # the same 5 s rollout (module fixture)
def test_joint_angles_stay_within_limits(random_rollout):
    sim, angles, _, _ = random_rollout
    lower, upper = sim.obs.joint_lower, sim.obs.joint_upper
    tolerance = 0.05  # the limit is a stiff penalty spring, not a hard constraint
    assert torch.all(angles >= lower - tolerance), (angles.min(dim=0).values - lower).min()
    assert torch.all(angles <= upper + tolerance), (angles.max(dim=0).values - upper).max()


def test_targets_beyond_the_limits_are_held_at_the_limits():
    sim = build_simulation([chain_robot(bone_width=3)], SimConfig(terrain="none", gravity=0.0), device="cpu")
    for sign in (1.0, -1.0):
        for _ in range(5):
            sim.step(torch.full((sim.model.joint_count,), 10.0 * sign))
            assert torch.all(sim.obs.joint_angle.abs() <= 1.5 + 0.05), sim.obs.joint_angle
        assert torch.all(sim.obs.joint_angle * sign > 1.2), "the hinges should be pushed to their limits"


def test_potholes_terrain_keeps_the_robot_out_of_the_ground():
    spec = demo_robot("quadruped-bilateral-4dof", grid=16)
    config = SimConfig(terrain="potholes", torque_limit=10.0)  # the Potholes task's motors (eco.tasks.potholes)
    sim = build_simulation([spec], config, device="cpu")
    generator = torch.Generator().manual_seed(2)
    for _ in range(10):
        sim.step(ACTION_CHOICES[torch.randint(0, 5, (sim.model.joint_count,), generator=generator)])
        z = sim.obs.voxel_position[:, 2]
        assert torch.isfinite(sim.obs.voxel_position).all()
        # pit floors are at -0.1 m: nothing sinks through them
        assert z.min().item() > -config.pothole_depth
    assert not sim.obs.robot_frozen.any()


def test_material_constants_scale_with_voxel_size():
    coarse, fine = SimConfig(voxel_size=0.02), SimConfig(voxel_size=0.01)
    # k = c E a and m = rho a^3: the wave speed a sqrt(k / m) is independent of a
    for kc, kf in zip(coarse.lattice_constants()["stiffness"], fine.lattice_constants()["stiffness"]):
        assert kc / kf == pytest.approx(2.0)
    assert coarse.stable_dt() / fine.stable_dt() == pytest.approx(2.0)
    # a 1 cm lattice needs substeps of a few 1e-4 s
    assert 1e-4 < fine.substep_dt() < 1e-3


def test_pothole_terrain_distance_matches_the_checkerboard_geometry():
    from eco.sim.terrain import terrain_distance

    config = SimConfig(terrain="potholes")
    points = np.array([
        [0.05, 0.05, 0.03],    # over raised cell (0, 0): 3 cm above its top
        [0.15, 0.05, 0.03],    # over pit cell (1, 0): nearest is the top edge of the raised cell at x = 0.1
        [0.15, 0.05, -0.05],   # inside pit (1, 0), 5 cm from both walls along x, 5 cm above the floor
        [0.11, 0.05, -0.05],   # inside pit (1, 0), 1 cm from the wall at x = 0.1, 5 cm above the floor
        [0.05, 0.05, -0.002],  # 2 mm inside raised cell (0, 0), near its top face
        [0.099, 0.05, -0.05],  # inside raised cell (0, 0), 1 mm from its side wall at x = 0.1
        [6.0, 6.0, 0.02],      # outside the 10 m field: flat at 0
    ])
    dist, normal = terrain_distance(points, config)
    expected = [0.03, np.hypot(0.05, 0.03), 0.05, 0.01, -0.002, -0.001, 0.02]
    assert np.allclose(dist, expected, atol=1e-6), dist
    assert np.allclose(normal[0], [0, 0, 1]) and np.allclose(normal[4], [0, 0, 1])
    assert np.allclose(normal[3], [1, 0, 0]), normal[3]  # pushed out of the wall into the pit
    assert np.allclose(normal[5], [1, 0, 0]), normal[5]  # nearest face of the raised cell: its side
    flat, up = terrain_distance(points, SimConfig(terrain="flat"))
    assert np.allclose(flat, points[:, 2]) and np.allclose(up, [[0, 0, 1]] * len(points))


def test_sim_config_loads_strictly_from_a_mapping():
    from eco.config import ConfigError, from_dict

    config = from_dict(SimConfig, {"terrain": "potholes", "dt": 2e-4, "torque_limit": None})
    assert config.terrain == "potholes" and config.effective_torque_limit() == 6.0  # None: DEFAULT_TORQUE_LIMIT
    assert config.substeps_per_period() % config.effective_mass_matrix_interval() == 0 and config.substep_dt() <= 2e-4
    with pytest.raises(ConfigError, match="youngs_modlus"):
        from_dict(SimConfig, {"youngs_modlus": 1.0})
    with pytest.raises(ConfigError):
        from_dict(SimConfig, {"terrain": "mountain"})


def test_the_grouped_bone_wrench_reduction_is_the_serial_sum():
    """A 64^3 robot whose bones carry their tissue owns up to about a thousand wrench chunks per
    bone; the reduction adds them in groups of ``SimConfig.wrench_group`` first. The layout's
    chunks and groups cover every bone's nodes without straddling bones, and one period with the
    default tiling (chunks of 64 nodes, groups of 32) lands where one group per bone (the serial
    sum per bone) does, and where chunks of 16 in groups of 8 do, up to float32 rounding."""
    from eco.sim import layout

    spec = synthetic_robots(1, 64, seed=0)[0]
    config = SimConfig()
    lay = layout.build_layout([spec], config)
    groups = np.diff(lay.body_group_start)
    chunks = np.diff(lay.body_chunk_start)
    assert chunks.max() > config.wrench_group, "the test needs a bone of more than one group"
    np.testing.assert_array_equal(groups, -(-chunks // config.wrench_group))  # ceil(chunks / group)
    starts = lay.group_start
    assert starts[0] == 0 and starts[-1] == lay.body_chunk_start[-1] and np.all(np.diff(starts) <= config.wrench_group)
    assert set(lay.body_chunk_start.tolist()) <= set(starts.tolist())  # no group straddles two bones
    nodes_per_bone = np.bincount(lay.voxel_attached[lay.wrench_node], minlength=len(chunks))
    np.testing.assert_array_equal(chunks, -(-nodes_per_bone // config.wrench_chunk))

    targets = torch.from_numpy(np.random.default_rng(3).uniform(-1.4, 1.4, spec.joint_count).astype(np.float32))

    def one_period(tiling: SimConfig):
        sim = build_simulation([spec], tiling, device="cpu")
        sim.reset()
        sim.step(targets)
        return sim.obs.voxel_position.clone(), sim.obs.bone_pose.clone()

    grouped = one_period(config)
    for tiling in (SimConfig(wrench_group=10**9), SimConfig(wrench_chunk=16, wrench_group=8)):  # serial per bone; finer
        other = one_period(tiling)
        torch.testing.assert_close(grouped[0], other[0], rtol=0, atol=2e-6)
        torch.testing.assert_close(grouped[1], other[1], rtol=0, atol=2e-6)


def test_the_block_wrench_reduction_is_the_thread_reduction_on_the_cpu():
    """``SimConfig.wrench_threads`` > 1 launches ``bone_wrench_partial_block`` (a block of threads
    per chunk, a tree over the lanes' sums on a GPU); on the CPU a block is one thread, so two
    periods of a 32^3 robot and two chains match the one-thread-per-chunk reduction bit for bit
    (the two kernels share ``add_wrench_node``), and the block path really ran."""
    from eco.bench.profile import launch_counts

    specs = synthetic_robots(1, 32, seed=1) + [chain_robot(), chain_robot(bone_count=3, axes=("z", "y"))]
    targets = [torch.from_numpy(np.random.default_rng(k).uniform(-1.4, 1.4, sum(s.joint_count for s in specs))
                                .astype(np.float32)) for k in range(2)]

    def two_periods(config: SimConfig):
        sim = build_simulation(specs, config, device="cpu", capture=False)
        sim.reset()
        counts = launch_counts(lambda: [sim.step(t) for t in targets])
        return sim.obs.voxel_position.clone(), sim.obs.bone_pose.clone(), counts

    thread = two_periods(SimConfig())
    block = two_periods(SimConfig(wrench_threads=64))
    assert torch.equal(thread[0], block[0]) and torch.equal(thread[1], block[1])
    assert any("bone_wrench_partial_block" in name for name in block[2])
    assert not any("bone_wrench_partial_block" in name for name in thread[2])
