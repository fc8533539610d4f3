"""What every physics stack of ``eco bench sim`` measures the same way (``eco.bench.sim``'s own
stack, Newton's VBD, and the generic stacks of ``eco.bench.generic``): the robots and device of a
worker, substeps per control period, a captured period, timed periods under random hinge targets,
throughput and peak memory, and divergence of a Newton state's particles.
"""

from __future__ import annotations

import resource
import sys
import time

import numpy as np

#: hinge target angles [rad] drawn at random every control period, for every stack
TARGET_ANGLES = np.array([-1.4, -0.7, 0.0, 0.7, 1.4], np.float32)


def peak_memory_bytes(device) -> tuple[str, int]:
    import warp as wp

    if device.is_cuda:
        try:
            return "device", int(wp.get_mempool_used_mem_high(device))
        except Exception:  # no mempool: fall back to what the driver reports in use
            return "device (total - free)", int(device.total_memory - device.free_memory)
    return "rss", int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024


def worker_setup(args):
    """Quiet Warp, one torch thread; the benchmark's robots and the Warp device."""
    import torch
    import warp as wp

    from eco.sim.examples import synthetic_robots

    wp.config.quiet = True
    torch.set_num_threads(1)
    return synthetic_robots(args.robots, args.grid, seed=args.seed), wp.get_device(args.device)


def throughput(nodes: int, substeps: int, periods: int, control_hz: float, wall: float, cpu: float, device) -> dict:
    """The timed figures both stacks report: ``periods`` control periods of ``substeps`` substeps
    over ``nodes`` lattice nodes took ``wall`` s and ``cpu`` s of process CPU time."""
    kind, peak = peak_memory_bytes(device)
    simulated = periods / control_hz
    work = nodes * substeps * periods
    return {
        "simulated_s": simulated,
        "wall_s": wall,
        "sim_s_per_s": simulated / wall,
        "node_substeps_per_s": work / wall,
        "process_cpu_s": cpu,
        "node_substeps_per_cpu_s": work / cpu if device.is_cpu else None,
        "peak_memory_kind": kind,
        "peak_memory_mb": peak / 2**20,
    }


def period_substeps(dt: float, control_hz: float) -> tuple[int, float]:
    """Substeps per control period (even: the double-buffered states return home) for a
    requested substep ``dt`` [s], and the substep that fits them exactly."""
    substeps = max(2, round(1.0 / control_hz / dt))
    substeps += substeps % 2
    return substeps, 1.0 / control_hz / substeps


def capture_period(period, device, no_capture: bool, stack: str):
    """Run ``period`` once (loads kernels, allocates solver buffers), then capture it as a graph
    unless ``no_capture``; None when capture is off or failed (the caller launches directly)."""
    import warp as wp

    period()
    if no_capture:
        return None
    try:
        with wp.ScopedCapture(device=device) as cap:
            period()
        return cap.graph
    except Exception as err:  # a Newton solver or the collision pipeline may not capture everywhere
        print(f"{stack}: graph capture failed, launching directly ({err!r})", file=sys.stderr)
        return None


def revolute_dofs(model) -> np.ndarray:
    """The dof of every revolute joint of a Newton ``model`` (its ``joint_target_q`` index too:
    one coordinate per hinge)."""
    import newton

    return model.joint_qd_start.numpy()[:-1][model.joint_type.numpy() == int(newton.JointType.REVOLUTE)]


def timed_periods(model, control, period, graph, periods: int, rng, device) -> tuple[float, float]:
    """``periods`` control periods with random hinge targets (``TARGET_ANGLES``, drawn per period
    from the numpy Generator ``rng``; host -> device once per period, like ours), graph replay
    when ``graph``. Returns (wall s, process CPU s)."""
    import warp as wp

    dof_index = revolute_dofs(model)
    target_q = np.zeros(model.joint_dof_count, np.float32)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(periods):
        target_q[dof_index] = TARGET_ANGLES[rng.integers(0, len(TARGET_ANGLES), dof_index.shape[0])]
        control.joint_target_q.assign(target_q)
        if graph is not None:
            wp.capture_launch(graph)
        else:
            period()
    wp.synchronize_device(device)
    return time.perf_counter() - t0, time.process_time() - c0


def particle_health(lay, state, bound: float = 50.0) -> dict:
    """Divergence figures of a Newton ``state`` whose particles are ``lay``'s voxels: a robot
    diverged when a particle is non-finite, further than ``bound`` [m] from the origin or faster
    than ``bound`` [m/s], or a body pose is non-finite."""
    x = state.particle_q.numpy()
    v = state.particle_qd.numpy()
    ok = np.isfinite(x).all(axis=1) & np.isfinite(v).all(axis=1)
    with np.errstate(invalid="ignore", over="ignore"):
        ok &= (np.linalg.norm(x, axis=1) < bound) & (np.linalg.norm(v, axis=1) < bound)
    bad = set(np.unique(lay.voxel_robot[~ok]).tolist())
    if state.body_count:
        body_ok = np.isfinite(state.body_q.numpy()).all(axis=1) & np.isfinite(state.body_qd.numpy()).all(axis=1)
        bad |= set(np.searchsorted(lay.bone_offset, np.flatnonzero(~body_ok), side="right") - 1)
    speed = np.linalg.norm(v, axis=1)
    return {
        "diverged": bool(bad),
        "diverged_robots": len(bad),
        "max_speed": float(np.nanmax(speed)) if np.isfinite(speed).any() else float("nan"),
        "non_finite_nodes": int((~np.isfinite(x).all(axis=1)).sum()),
    }
