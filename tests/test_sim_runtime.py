"""Runtime properties of eco.sim: determinism, fault isolation, zero-copy views, graph replay (CPU)."""

from __future__ import annotations

import math

import pytest
import torch
import warp as wp

from eco.sim import SimConfig, build_simulation
from eco.sim.examples import chain_robot, synthetic_robots

ACTION_CHOICES = torch.tensor([-1.4, -0.7, 0.0, 0.7, 1.4])


def _specs():
    return [chain_robot(), chain_robot(bone_count=3, axes=("z", "y"))] + synthetic_robots(3, 16, seed=5)


def _state(sim) -> dict[str, torch.Tensor]:
    obs = sim.obs
    return {name: getattr(obs, name).clone() for name in (
        "voxel_position", "voxel_velocity", "voxel_strain", "bone_pose", "bone_twist", "joint_angle",
        "robot_com", "robot_low_fraction", "robot_frozen")}


def _rollout(sim, actions: list[torch.Tensor]) -> list[dict[str, torch.Tensor]]:
    states = []
    for a in actions:
        sim.step(a)
        states.append(_state(sim))
    return states


def _actions(joint_count: int, periods: int, seed: int) -> list[torch.Tensor]:
    generator = torch.Generator().manual_seed(seed)
    return [ACTION_CHOICES[torch.randint(0, 5, (joint_count,), generator=generator)] for _ in range(periods)]


def test_two_runs_with_the_same_inputs_are_bit_identical():
    specs = _specs()
    first = build_simulation(specs, SimConfig(), device="cpu")
    second = build_simulation(specs, SimConfig(), device="cpu")
    actions = _actions(first.model.joint_count, 4, seed=7)
    run_a, run_b = _rollout(first, actions), _rollout(second, actions)
    for period, (a, b) in enumerate(zip(run_a, run_b)):
        for name in a:
            assert torch.equal(a[name], b[name]), (period, name)
    # and a reset replays the same trajectory
    first.reset()
    run_c = _rollout(first, actions)
    for a, c in zip(run_a, run_c):
        for name in a:
            assert torch.equal(a[name], c[name]), name
    assert not torch.equal(run_a[0]["voxel_position"], run_a[-1]["voxel_position"]), "nothing moved"


@pytest.mark.parametrize("interval", [None, 3])
def test_graph_replay_matches_direct_launches(interval):
    """The captured block of lcm(2, mass-matrix interval) substeps, replayed substeps / block
    times, then the captured end of the period: the direct launches, bit for bit."""
    specs = _specs()[:2]
    config = SimConfig(mass_matrix_interval=interval)
    captured = build_simulation(specs, config, device="cpu", capture=True)
    direct = build_simulation(specs, config, device="cpu", capture=False)
    assert captured.graph is not None and direct.graph is None
    assert captured.model.capture_substeps == (2 if interval is None else 6)
    assert captured.model.substeps % captured.model.capture_substeps == 0
    actions = _actions(captured.model.joint_count, 2, seed=3)
    for a, b in zip(_rollout(captured, actions), _rollout(direct, actions)):
        for name in a:
            assert torch.equal(a[name], b[name]), name


def test_non_finite_input_freezes_only_that_robot():
    specs = _specs()
    reference = build_simulation(specs, SimConfig(), device="cpu")
    faulty = build_simulation(specs, SimConfig(), device="cpu")
    actions = _actions(reference.model.joint_count, 4, seed=9)
    poisoned = [a.clone() for a in actions]
    bad_robot = 2
    j0, j1 = (int(x) for x in faulty.layout.joint_offset[bad_robot : bad_robot + 2])
    poisoned[1][j0] = math.nan
    expected = _rollout(reference, actions)
    got = _rollout(faulty, poisoned)
    lay = faulty.layout
    healthy = torch.ones(faulty.model.robot_count, dtype=torch.bool)
    healthy[bad_robot] = False
    voxel_healthy = healthy[lay.voxel_robot]
    bone_healthy = healthy[lay.bone_robot]
    for period, (e, g) in enumerate(zip(expected, got)):
        assert torch.equal(g["voxel_position"][voxel_healthy], e["voxel_position"][voxel_healthy]), period
        assert torch.equal(g["bone_pose"][bone_healthy], e["bone_pose"][bone_healthy]), period
        assert torch.equal(g["robot_com"][healthy], e["robot_com"][healthy]), period
        # the faulty robot is flagged within the period that received the NaN, and stays flagged
        assert g["robot_frozen"].tolist() == [int(period >= 1 and r == bad_robot) for r in range(faulty.model.robot_count)]
        for name, value in g.items():
            assert torch.isfinite(value.float()).all(), (period, name)
    # frozen: the bad robot no longer moves, and its state is the last healthy one (end of period 0)
    bad_voxels = ~voxel_healthy
    assert torch.equal(got[3]["voxel_position"][bad_voxels], got[1]["voxel_position"][bad_voxels])
    assert torch.equal(got[1]["voxel_position"][bad_voxels], expected[0]["voxel_position"][bad_voxels])
    assert torch.all(got[3]["voxel_velocity"][bad_voxels] == 0)


def test_corrupted_state_is_detected_and_frozen():
    sim = build_simulation(_specs()[:3], SimConfig(), device="cpu")
    sim.step()
    v0, v1 = (int(x) for x in sim.layout.voxel_offset[1:3])
    sim.obs.voxel_velocity[v0 + 3] = torch.tensor([1.0e4, 0.0, 0.0])  # exploded node, through the view
    sim.step()
    assert sim.obs.robot_frozen.tolist() == [0, 1, 0]
    assert torch.isfinite(sim.obs.voxel_position).all()
    assert sim.obs.voxel_velocity[v0:v1].abs().max() == 0
    sim.reset()
    assert sim.obs.robot_frozen.tolist() == [0, 0, 0]


def test_torch_views_alias_the_warp_arrays():
    sim = build_simulation(_specs()[:2], SimConfig(), device="cpu")
    s0 = sim.states[0].body
    pairs = {
        "voxel_position": sim.states[0].x,
        "voxel_velocity": sim.states[0].v,
        "voxel_strain": sim.period_end.voxel_strain,
        "bone_pose": s0.body_q,
        "bone_twist": s0.body_qd,
        "bone_mass": sim.model.newton.body_mass,
        "joint_angle": sim.period_end.joint_angle,
        "joint_anchor": sim.period_end.joint_anchor,
        "joint_axis": sim.period_end.joint_axis,
        "robot_com": sim.period_end.robot_com,
        "robot_low_fraction": sim.period_end.robot_low_fraction,
        "robot_frozen": sim.states[0].health.frozen,
    }
    for name, array in pairs.items():
        view = getattr(sim.obs, name)
        assert view.data_ptr() == array.ptr, name
        assert view.shape[0] == array.shape[0], name
    assert sim.obs.bone_com.data_ptr() == s0.body_q.ptr
    assert sim.actions.data_ptr() == sim.control.target.ptr
    # writes through the torch view are what the kernels read
    sim.actions.fill_(0.7)
    assert (sim.control.target.numpy() == 0.7).all()
    before = sim.obs.voxel_position.clone()
    sim.step()
    assert not torch.equal(before, sim.obs.voxel_position)
    assert sim.obs.voxel_position.data_ptr() == sim.states[0].x.ptr, "buffers must not be reallocated by stepping"
    assert wp.to_torch(sim.states[0].x).data_ptr() == sim.obs.voxel_position.data_ptr()


def test_layout_index_vectors_are_consistent():
    specs = _specs()
    sim = build_simulation(specs, SimConfig(), device="cpu")
    lay = sim.layout
    assert lay.voxel_offset.tolist() == [0] + torch.tensor([s.voxel_count for s in specs]).cumsum(0).tolist()
    assert lay.joint_offset[-1] == sim.model.joint_count == sim.actions.shape[0]
    for r, spec in enumerate(specs):
        v0, v1 = lay.voxel_offset[r], lay.voxel_offset[r + 1]
        assert torch.all(lay.voxel_robot[v0:v1] == r)
        assert torch.equal(lay.voxel_coords[v0:v1], torch.as_tensor(spec.voxel_coords, dtype=torch.int64))
        b0, b1 = lay.bone_offset[r], lay.bone_offset[r + 1]
        j0, j1 = lay.joint_offset[r], lay.joint_offset[r + 1]
        spec_index = lay.bone_spec_index  # layout bone -> the spec's bone index
        assert sorted(spec_index[b0:b1].tolist()) == list(range(spec.bone_count))
        assert spec_index[lay.root_bone[r]] == spec.root_bone
        assert torch.equal(spec_index[lay.joint_parent[j0:j1]], torch.as_tensor(spec.joint_parent, dtype=torch.int64))
        assert torch.equal(spec_index[lay.joint_child[j0:j1]], torch.as_tensor(spec.joint_child, dtype=torch.int64))
        # Featherstone's order: the root first, then the child of each joint
        assert torch.equal(lay.joint_child[j0:j1], torch.arange(b0 + 1, b1))
        bone_of_voxel = lay.voxel_bone[v0:v1]
        expected = torch.as_tensor(spec.voxel_bone, dtype=torch.int64)
        is_bone = expected >= 0
        assert torch.equal(bone_of_voxel < 0, ~is_bone)
        assert torch.equal(spec_index[bone_of_voxel[is_bone]], expected[is_bone])
        assert torch.allclose(sim.obs.bone_mass[b0:b1].double(),
                              torch.as_tensor(spec.bone_mass[spec_index[b0:b1].numpy()]), rtol=1e-6)
    # start pose: every robot's COM over its world origin, resting just above z = 0
    assert sim.obs.robot_com[:, :2].abs().max() < 1e-5
    z_min = torch.stack([sim.obs.voxel_position[lay.voxel_offset[r]:lay.voxel_offset[r + 1], 2].min()
                         for r in range(sim.model.robot_count)])
    assert torch.allclose(z_min, torch.full_like(z_min, 0.005 + SimConfig().start_gap), atol=1e-6)
    # initial anchors sit where the compiler put them (shifted into the world)
    assert torch.all(sim.obs.joint_axis.norm(dim=1).sub(1).abs() < 1e-5)


def test_both_spring_evaluation_paths_agree_and_are_deterministic():
    specs = _specs()[:3]
    once = build_simulation(specs, SimConfig(spring_evaluation="once"), device="cpu")
    both = build_simulation(specs, SimConfig(spring_evaluation="both_ends"), device="cpu")
    both_again = build_simulation(specs, SimConfig(spring_evaluation="both_ends"), device="cpu")
    assert (once.model.spring_evaluation, both.model.spring_evaluation) == ("once", "both_ends")
    actions = _actions(once.model.joint_count, 2, seed=4)
    run_once, run_both, run_again = _rollout(once, actions), _rollout(both, actions), _rollout(both_again, actions)
    for a, b, c in zip(run_once, run_both, run_again):
        for name in a:
            assert torch.equal(b[name], c[name]), name
        # same physics, summation order aside
        assert (a["voxel_position"] - b["voxel_position"]).abs().max() < 1e-4


def test_the_cell_lookup_finds_each_nodes_links_in_their_order():
    """The layout's link list and the both-ends kernel's lookup both read each robot's box of
    cells (``eco.sim.layout.cell_grid``). Against a search of the voxel coordinates themselves:
    node by node, the cells give every voxel at Chebyshev distance 1 in ``NEIGHBOUR_OFFSETS``
    order, bone-bone pairs skipped, with its kind (0 face, 1 edge, 2 corner), and that is exactly
    the link list."""
    import numpy as np

    from eco.sim.layout import NEIGHBOUR_OFFSETS, build_layout

    lay = build_layout(_specs(), SimConfig())
    where = {(int(r), *map(int, c)): i for i, (r, c) in enumerate(zip(lay.voxel_robot, lay.voxel_coords))}
    expected, through_cells = [], []
    for i, (r, c) in enumerate(zip(lay.voxel_robot, lay.voxel_coords)):
        for offset in NEIGHBOUR_OFFSETS:
            j = where.get((int(r), *map(int, c + offset)))
            if j is not None and not (lay.voxel_bone[i] >= 0 and lay.voxel_bone[j] >= 0):
                expected.append(j * 4 + int(np.abs(offset).sum()) - 1)
        packed = lay.cell_node[lay.node_cell[i] + lay.robot_neighbour_offset[r]]
        keep = (packed >= 0) & ~((packed & 1).astype(bool) & (lay.voxel_bone[i] >= 0))
        through_cells.extend(((packed[keep] >> 1) * 4 + np.abs(NEIGHBOUR_OFFSETS[keep]).sum(axis=1) - 1).tolist())
    assert expected and through_cells == expected
    assert lay.link_packed.tolist() == expected
