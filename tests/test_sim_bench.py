"""Smoke test of ``python -m eco.bench sim`` (tiny budget, CPU): both stacks run, last line is JSON."""

from __future__ import annotations

import json

import pytest

from eco.bench import sim as bench


@pytest.mark.slow
def test_sim_benchmark_runs_both_stacks_and_ends_with_json(capsys):
    code = bench.main(["--device", "cpu", "--robots", "2", "--grid", "16", "--seconds", "0.1",
                       "--vbd-seconds", "0.1", "--vbd-dt", "2.5e-3"])
    out = capsys.readouterr().out.strip().splitlines()
    assert code == 0, out
    summary = json.loads(out[-1])
    for stack in ("ours", "vbd"):
        figures = summary["stacks"][stack]
        assert "error" not in figures, figures
        assert figures["nodes"] > 0 and figures["robots"] == 2
        for key in ("build_s", "sim_s_per_s", "node_substeps_per_s", "peak_memory_mb"):
            assert figures[key] > 0, (stack, key)
        assert figures["diverged"] is False
    # our build is timed apart from the kernels' compilation and loading (a one-robot build first)
    assert summary["stacks"]["ours"]["kernel_load_s"] > 0
    assert summary["stacks"]["ours"]["nodes"] == summary["stacks"]["vbd"]["nodes"]
    assert summary["stacks"]["ours"]["graph"] is True
    assert summary["speedup_sim_s_per_s"] > 0


@pytest.mark.slow
def test_sim_benchmark_profile_counts_every_kernel_of_a_period(capsys):
    code = bench.main(["--device", "cpu", "--robots", "2", "--grid", "16", "--seconds", "0.1", "--stacks", "ours", "--profile"])
    out = capsys.readouterr().out.strip().splitlines()
    assert code == 0, out
    ours = json.loads(out[-1])["stacks"]["ours"]
    rows = {r["kernel"]: r for r in ours["profile"]}
    substeps = ours["substeps_per_period"]
    # once per substep: the CPU lattice path and the PD torques; once per period: the observation summary
    for kernel in ("lattice_link_forces", "lattice_step", "pd_torques_and_predicted_momentum"):
        assert rows[kernel]["launches_per_substep"] == 1.0, kernel
    assert rows["robot_summary"]["launches_per_substep"] * substeps == 1.0
    assert sum(r["share"] for r in rows.values()) == pytest.approx(1.0)
    assert all(r["us_per_substep"] >= 0.0 for r in rows.values())
    inside = sum(r["us_per_substep"] for r in rows.values())
    assert 0.0 < inside <= ours["profile_wall_us_per_substep"]


def test_substep_launches_counts_every_kernel_of_a_substep_once_per_launch():
    """One captured block of substeps launched directly: each of our kernels once per substep
    (the CPU's once-per-spring lattice path, tissue damping and momentum projection on), Newton's
    Featherstone launches counted too (its mass matrix rebuilt every other substep), and
    ``wp.launch`` itself left as it was."""
    import warp as wp

    from eco.bench.profile import substep_launches
    from eco.sim import SimConfig, build_simulation
    from eco.sim.examples import chain_robot

    sim = build_simulation([chain_robot(), chain_robot(axes=("z", "y"))],
                           SimConfig(spring_evaluation="once", mass_matrix_interval=2), device="cpu", capture=False)
    launch = wp.launch
    counts = substep_launches(sim)
    assert wp.launch is launch
    ours = ("bone_node_kinematics", "lattice_link_forces", "lattice_step", "bone_wrench_partial", "bone_wrench_group",
            "bone_wrench_sum", "tissue_damping_apply", "pd_torques_and_predicted_momentum", "hinge_stops",
            "correct_momenta_and_hold_frozen")
    for kernel in ours:
        assert counts[kernel] == 1.0, kernel
    assert counts["integrate_generalized_joints"] == 1.0
    assert counts["eval_rigid_mass"] == 0.5
    assert sum(counts.values()) > len(ours)
