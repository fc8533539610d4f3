"""``python -m eco.bench sim``: our batched soft-robot physics vs Newton's VBD and generic stacks, same robots.

Each stack runs in its own subprocess (clean peak-memory figures, no shared caches beyond Warp's
kernel cache) on the same synthetic robots (``generate_body_plans`` + ``compile_robot``, the first
N valid designs). Printed per stack: build time, simulated seconds per wall second for the whole
population, node-substeps per second (lattice nodes x substeps / wall second), peak memory (RSS
on CPU, Warp's device memory high-water mark on CUDA) and whether any robot diverged; for ours
also the kernel launches per substep (``eco.bench.profile.substep_launches``: what the captured
graph replays per substep). The last line is one JSON object with every figure.

``--profile`` (ours): after the timed run, one more period is launched kernel by kernel and each
kernel's time is printed per substep (``eco.bench.profile``: device-side times on CUDA; on the
CPU host-side times that include Warp's per-launch Python overhead of 30-45 us, which the
captured graph of the timed run does not pay).

The VBD stack: every voxel is a Newton particle (bone voxels attached to their bone with
``add_attachment_particle_body``), the same 26-neighbour pairs are Newton springs with the same
stiffness and damping, bones and hinges are the same Newton bodies and joints (PD through
``joint_target_ke/kd``; VBD has no torque limit), ground contact through Newton's collision
pipeline with friction 0.8. Particles are colored by the parity of their grid index (a proper
coloring of the 26-neighbour spring graph; ``ModelBuilder.color`` ignores springs). It steps at
``--vbd-dt`` with ``--vbd-iterations``.

The generic stacks (``generic``: SolverSemiImplicit, ``generic_xpbd``: SolverXPBD) are the same
particles, springs, bones and hinges with a user-written particle-body attachment kernel, since
neither solver honours ``add_attachment_particle_body``: see ``eco.bench.generic``. They step at
``--generic-dt`` / ``--generic-xpbd-dt`` or, with ``--generic-probe``, at the largest stable dt of
a halving series found on these robots first (the record keeps the probe).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

from eco import cli
from eco.bench.measure import (
    TARGET_ANGLES,
    capture_period,
    particle_health,
    period_substeps,
    throughput,
    timed_periods,
    worker_setup,
)
from eco.sim.config import control_steps

#: the stacks ``--stacks`` can name
STACKS = ("ours", "vbd", "generic", "generic_xpbd")

def _parser() -> argparse.ArgumentParser:
    p = cli.parser("bench sim", __doc__.split("\n\n")[0])
    p.add_argument("--device", default="cpu", type=cli.device, metavar="cpu|cuda|cuda:N", help="warp device")
    p.add_argument("--robots", type=int, default=8, help="robots in the population (default 8)")
    p.add_argument("--grid", type=int, default=16, help="design grid G, designs are G^3 (default 16)")
    p.add_argument("--seconds", type=float, default=1.0, help="simulated seconds timed per stack (default 1)")
    p.add_argument("--seed", type=int, default=0, help="body-plan seed (default 0)")
    p.add_argument("--stacks", default="ours,vbd",
                   help="comma-separated stacks to run: ours, vbd, generic (Newton particles + springs + bones + a "
                        "user-written attachment kernel, SolverSemiImplicit; eco.bench.generic), generic_xpbd (the "
                        "same model stepped by SolverXPBD); the generic stacks are not in the default (slow builds "
                        "and graph captures on CPU)")
    p.add_argument("--vbd-dt", type=float, default=1e-3,
                   help="VBD substep [s] (default 1e-3: the largest of 5e-3, 2.5e-3, 1e-3 at which VBD "
                        "kept 8 synthetic 16^3 robots stable under random targets)")
    p.add_argument("--vbd-iterations", type=int, default=10, help="VBD iterations per substep (default 10)")
    p.add_argument("--vbd-seconds", type=float, default=None, help="simulated seconds for VBD (default --seconds)")
    p.add_argument("--generic-dt", type=float, default=None,
                   help="generic substep [s] (default eco.bench.generic.DEFAULT_DT = 7.8125e-6: the largest of 1e-3 "
                        "halved 10 times at which SolverSemiImplicit kept 2 synthetic 16^3 robots stable on CPU; "
                        "the default 8 robots need 1.953125e-6, bigger bones allow more: see --generic-probe)")
    p.add_argument("--generic-probe", action="store_true",
                   help="generic stacks: first find the largest stable dt of that halving series over --seconds on "
                        "these robots (one run per dt on the same model, checked every period), then time the "
                        "stack at it (equal stability on any robots; costs one run per dt tried)")
    p.add_argument("--generic-xpbd-dt", type=float, default=None,
                   help="generic_xpbd substep [s] (default eco.bench.generic.DEFAULT_XPBD_DT = 2.5e-4, found as --generic-dt's)")
    p.add_argument("--generic-xpbd-iterations", type=int, default=2,
                   help="generic_xpbd: XPBD iterations per substep (default 2, Newton's)")
    p.add_argument("--spring-evaluation", default="auto", choices=["auto", "once", "both_ends"],
                   help="our lattice path (SimConfig.spring_evaluation; auto: once on CPU, both_ends on CUDA)")
    p.add_argument("--wrench-chunk", type=int, default=None,
                   help="nodes per chunk of the bone-wrench reduction (SimConfig.wrench_chunk; default the config's)")
    p.add_argument("--wrench-group", type=int, default=None,
                   help="chunks per group of the bone-wrench reduction (SimConfig.wrench_group; default the config's)")
    p.add_argument("--wrench-threads", type=int, default=None,
                   help="threads per chunk of the bone-wrench reduction (SimConfig.wrench_threads; default the config's)")
    p.add_argument("--rigid-solver", default="newton", choices=["newton", "fused"],
                   help="ours: who steps the skeletons (SimConfig.rigid_solver; newton: Newton's SolverFeatherstone, "
                        "fused: eco's one-launch Featherstone step; default newton)")
    p.add_argument("--no-capture", action="store_true", help="launch kernels directly instead of graph replay")
    p.add_argument("--profile", action="store_true",
                   help="ours: after the timed run, one more period launched kernel by kernel, timed per kernel")
    p.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    return p


def _run_ours(args) -> dict:
    import warp as wp

    from eco.bench.profile import substep_launches
    from eco.sim import SimConfig, build_simulation

    specs, device = worker_setup(args)
    tiling = {name: value for name, value in (("wrench_chunk", args.wrench_chunk), ("wrench_group", args.wrench_group),
                                              ("wrench_threads", args.wrench_threads)) if value is not None}
    config = SimConfig(spring_evaluation=args.spring_evaluation, rigid_solver=args.rigid_solver, **tiling)
    # a one-robot build and period first: every kernel compiled (or read from Warp's cache) and
    # loaded, so that build_s is the population's own build, not kernel compilation
    t0 = time.perf_counter()
    warm = build_simulation(specs[:1], config, device=str(device), capture=not args.no_capture)
    warm.step(wp.zeros(warm.model.joint_count, dtype=wp.float32, device=device))
    wp.synchronize_device(device)
    kernel_load_s = time.perf_counter() - t0
    del warm
    t0 = time.perf_counter()
    sim = build_simulation(specs, config, device=str(device), capture=not args.no_capture)
    wp.synchronize_device(device)
    build_s = time.perf_counter() - t0
    m = sim.model
    periods = control_steps(args.seconds, m.config.control_hz)
    rng = np.random.default_rng(args.seed)
    # the action sequence lives on the device up front: one device-to-device copy per period
    actions = [wp.array(TARGET_ANGLES[rng.integers(0, len(TARGET_ANGLES), m.joint_count)], dtype=wp.float32, device=device)
               for _ in range(periods + 1)]
    sim.step(actions[-1])  # warm-up period, not timed
    wp.synchronize_device(device)
    t0, c0 = time.perf_counter(), time.process_time()
    for a in actions[:periods]:
        sim.step(a)
    wp.synchronize_device(device)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    profile = _profile(sim, actions[0], device) if args.profile else None
    frozen = sim.states[0].health.frozen.numpy()
    finite = bool(np.isfinite(sim.states[0].x.numpy()).all())
    launches = sum(substep_launches(sim).values())  # after the readings: these substeps run for real
    return {
        "stack": "ours",
        "robots": m.robot_count,
        "nodes": m.node_count,
        "bones": m.body_count,
        "hinges": m.joint_count,
        "springs": m.spring_count,
        "dt": m.dt,
        "substeps_per_period": m.substeps,
        "graph": sim.graph is not None,
        "spring_evaluation": m.spring_evaluation,
        "wrench_chunk": config.wrench_chunk,
        "wrench_group": config.wrench_group,
        "wrench_threads": config.wrench_threads,
        "rigid_solver": config.rigid_solver,
        "launches_per_substep": launches,
        "kernel_load_s": kernel_load_s,
        "build_s": build_s,
        **throughput(m.node_count, m.substeps, periods, m.config.control_hz, wall, cpu, device),
        "torch_views": sim.obs is not None,
        "diverged": bool(frozen.any()) or not finite,
        "diverged_robots": int(frozen.sum()),
        **(profile or {}),
    }


def _profile(sim, actions, device) -> dict:
    """One period launched kernel by kernel (no graph), with each kernel's time (eco.bench.profile)."""
    import warp as wp

    from eco.bench.profile import kernel_times, profile_rows

    wp.copy(sim.control.target, actions)
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    totals = kernel_times(sim.launch_period, device)
    wp.synchronize_device(device)
    return {"profile": profile_rows(totals, sim.model.substeps),
            "profile_wall_us_per_substep": 1e6 * (time.perf_counter() - t0) / sim.model.substeps}


def _build_vbd(specs, device):
    import newton
    import warp as wp

    from eco.bench.generic import add_robot_particles
    from eco.sim import SimConfig
    from eco.sim.articulation import HingeGains, add_robot_articulation
    from eco.sim.layout import build_layout
    from eco.sim.model import resolve_config
    from eco.sim.terrain import contact_radius

    cfg = resolve_config(specs, SimConfig())  # the specs' voxel size
    lay = build_layout(specs, cfg)
    lat = cfg.lattice_constants()
    builder = newton.ModelBuilder(up_axis=newton.Axis.Z, gravity=(0.0, 0.0, cfg.gravity))
    builder.default_shape_cfg.mu = cfg.dynamic_friction
    radius = contact_radius(cfg.voxel_size)
    # the same bones and hinges as ours (one builder), PD through Newton's joint targets, Newton's
    # default limit gains and armature
    gains = HingeGains(target_ke=cfg.joint_target_ke, target_kd=cfg.joint_target_kd)
    for r in range(len(specs)):
        builder.begin_world(label=f"robot_{r}")
        b0 = int(lay.bone_offset[r])
        body_ids, _, _ = add_robot_articulation(builder, lay, r, gains)
        particle_base = add_robot_particles(builder, lay, lat, r, radius)
        v0, v1 = int(lay.voxel_offset[r]), int(lay.voxel_offset[r + 1])
        for i in range(v0, v1):
            b_i = int(lay.voxel_bone[i])
            if b_i >= 0:
                builder.add_attachment_particle_body(
                    particle_base + i - v0, body_ids[b_i - b0],
                    body_point=wp.vec3(*(lay.voxel_position[i] - lay.bone_com[b_i])), stiffness=float("inf"))
        builder.end_world()
    builder.add_ground_plane()
    builder.color()  # body colors; its particle graph ignores springs, so particles are colored below
    # springs join 26-neighbours only, so the parity of the grid index is a proper 8-coloring
    parity = (lay.voxel_coords % 2) @ np.array([1, 2, 4])
    builder.set_coloring([np.flatnonzero(parity == c) for c in range(8) if np.any(parity == c)])
    model = builder.finalize(device=device)
    model.particle_grid = None
    return model, lay


def _run_vbd(args) -> dict:
    import newton
    import warp as wp

    specs, device = worker_setup(args)
    t0 = time.perf_counter()
    model, lay = _build_vbd(specs, str(device))
    solver = newton.solvers.SolverVBD(model, iterations=args.vbd_iterations)
    pipeline = newton.CollisionPipeline(model)
    contacts = pipeline.contacts()
    states = [model.state(), model.state()]
    control = model.control()
    newton.eval_fk(model, model.joint_q, model.joint_qd, states[0])
    control_hz = 10.0
    substeps, dt = period_substeps(args.vbd_dt, control_hz)

    def period():
        for k in range(substeps):
            s_in, s_out = states[k % 2], states[1 - k % 2]
            s_in.clear_forces()
            pipeline.collide(s_in, contacts)
            solver.step(s_in, s_out, control, contacts, dt)

    graph = capture_period(period, device, args.no_capture, "vbd")
    wp.synchronize_device(device)
    build_s = time.perf_counter() - t0
    seconds = args.vbd_seconds if args.vbd_seconds is not None else args.seconds
    periods = control_steps(seconds, control_hz)
    wall, cpu = timed_periods(model, control, period, graph, periods, np.random.default_rng(args.seed), device)
    return {
        "stack": "vbd",
        "robots": len(specs),
        "nodes": model.particle_count,
        "bones": model.body_count,
        "hinges": int(lay.joint_robot.shape[0]),
        "springs": model.spring_count,
        "dt": dt,
        "iterations": args.vbd_iterations,
        "substeps_per_period": substeps,
        "graph": graph is not None,
        "build_s": build_s,
        **throughput(model.particle_count, substeps, periods, control_hz, wall, cpu, device),
        **particle_health(lay, states[0]),
    }


def _worker(args) -> int:
    if args.worker in ("generic", "generic_xpbd"):
        from eco.bench.generic import run_generic

        result = run_generic(args, "semi_implicit" if args.worker == "generic" else "xpbd")
    else:
        result = _run_ours(args) if args.worker == "ours" else _run_vbd(args)
    print(json.dumps(result))
    return 0


def _spawn(stack: str, argv: list[str]) -> dict:
    cmd = [sys.executable, "-m", "eco.bench", "sim", *argv, "--worker", stack]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=os.environ.copy())
    lines = [line for line in proc.stdout.splitlines() if line.startswith("{")]
    if proc.returncode != 0 or not lines:
        tail = (proc.stderr or proc.stdout)[-2000:]
        return {"stack": stack, "error": f"exit {proc.returncode}: {tail.strip()}"}
    return json.loads(lines[-1])


def _print_profile(stack: str, result: dict) -> None:
    rows = result["profile"]
    total = sum(r["us_per_substep"] for r in rows)
    print(f"{stack}: one period launched kernel by kernel: {result['profile_wall_us_per_substep']:.1f} us wall per "
          f"substep, of which {total:.1f} us inside kernels")
    print(f"  {'kernel':48s}{'launches/substep':>18s}{'us/substep':>12s}{'share':>8s}")
    for r in rows:
        print(f"  {r['kernel'][:48]:48s}{r['launches_per_substep']:18.3f}{r['us_per_substep']:12.2f}{r['share']:8.1%}")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    args = parser.parse_args(argv)
    stacks = [s.strip() for s in args.stacks.split(",") if s.strip()]
    unknown = sorted(set(stacks) - set(STACKS))
    if unknown or not stacks:
        parser.error(f"--stacks {args.stacks!r}: unknown stack(s) {unknown}; choose from {', '.join(STACKS)}")
    for name in ("generic_dt", "generic_xpbd_dt"):
        value = getattr(args, name)
        if value is not None and not value > 0.0:
            parser.error(f"--{name.replace('_', '-')} {value}: the substep must be > 0 s (e.g. 7.8125e-6)")
    if args.generic_xpbd_iterations < 1:
        parser.error(f"--generic-xpbd-iterations {args.generic_xpbd_iterations}: needs at least 1 iteration")
    if args.worker:
        return _worker(args)
    line = (f"eco.bench sim: {args.robots} synthetic robots at {args.grid}^3 on {args.device}, "
            f"{args.seconds} simulated s per stack (VBD: dt {args.vbd_dt} s, {args.vbd_iterations} iterations")
    if {"generic", "generic_xpbd"} & set(stacks):
        from eco.bench.generic import DEFAULT_DT, DEFAULT_XPBD_DT

        line += ("; generic stacks: dt probed" if args.generic_probe else
                 f"; generic: dt {args.generic_dt or DEFAULT_DT:g} s, generic_xpbd: dt {args.generic_xpbd_dt or DEFAULT_XPBD_DT:g} s")
    print(line + ")")
    results = {s: _spawn(s, argv) for s in stacks}
    rows = [
        ("nodes (voxels)", "nodes", "{:.0f}"),
        ("springs", "springs", "{:.0f}"),
        ("substep dt [s]", "dt", "{:.3g}"),
        ("substeps / control period", "substeps_per_period", "{:.0f}"),
        ("graph replay", "graph", "{}"),
        ("kernel launches / substep", "launches_per_substep", "{:.1f}"),
        ("kernel compile/load [s]", "kernel_load_s", "{:.2f}"),
        ("build [s]", "build_s", "{:.2f}"),
        ("simulated s / wall s", "sim_s_per_s", "{:.4g}"),
        ("node-substeps / s", "node_substeps_per_s", "{:.3e}"),
        ("node-substeps / CPU s", "node_substeps_per_cpu_s", "{:.3e}"),
        ("peak memory [MiB]", "peak_memory_mb", "{:.0f}"),
        ("diverged robots", "diverged_robots", "{}"),
    ]
    print(f"{'':28s}" + "".join(f"{s:>16s}" for s in stacks))
    for label, key, fmt in rows:
        cells = []
        for s in stacks:
            value = results[s].get(key)
            cells.append(f"{fmt.format(value) if value is not None else '-':>16s}")
        print(f"{label:28s}" + "".join(cells))
    for s in stacks:
        bound = results[s].get("swing_dt_bound")
        if bound and results[s].get("dt_source") != "probe":
            dt = results[s]["dt"]
            if dt > 1.25 * bound or dt < bound / 4:
                print(f"{s}: warning: dt {dt:.3g} s is {dt / bound:.2g}x these robots' hinge-swing bound {bound:.3g} s "
                      f"({'expect divergence' if dt > bound else 'far below it: slower than it needs to be'}); "
                      "--generic-probe finds the largest stable dt for equal stability")
    for s in stacks:
        if "error" in results[s]:
            print(f"{s}: failed: {results[s]['error']}")
    for s in stacks:
        if "profile" in results[s]:
            _print_profile(s, results[s])
    kinds = {r.get("peak_memory_kind") for r in results.values() if "peak_memory_kind" in r}
    if kinds:
        print("peak memory: " + ", ".join(sorted(kinds)).replace("rss", "process peak RSS").replace(
            "device", "Warp device-memory high-water mark"))
    summary = {"device": args.device, "robots": args.robots, "grid": args.grid, "seconds": args.seconds,
               "stacks": results}
    if "ours" in results and "vbd" in results and "sim_s_per_s" in results["ours"] and "sim_s_per_s" in results["vbd"]:
        summary["speedup_sim_s_per_s"] = results["ours"]["sim_s_per_s"] / results["vbd"]["sim_s_per_s"]
        print(f"ours / vbd simulated-seconds-per-second: {summary['speedup_sim_s_per_s']:.2f}x")
    for name in ("generic", "generic_xpbd"):
        if "ours" in results and name in results and "sim_s_per_s" in results["ours"] and "sim_s_per_s" in results[name]:
            summary[f"speedup_vs_{name}_sim_s_per_s"] = results["ours"]["sim_s_per_s"] / results[name]["sim_s_per_s"]
            print(f"ours / {name} simulated-seconds-per-second: {summary[f'speedup_vs_{name}_sim_s_per_s']:.2f}x "
                  f"({results[name]['solver']}, dt {results[name]['dt']:.3g} s from {results[name]['dt_source']}"
                  f"{', DIVERGED' if results[name]['diverged'] else ''})")
    print(json.dumps(summary))
    return 0 if all("error" not in r for r in results.values()) else 1
