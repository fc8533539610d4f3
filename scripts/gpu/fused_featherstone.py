"""Time and compare the skeletons' Featherstone step alone: Newton's (as ``SimSolver`` builds it) and
eco's fused one (``SimConfig.rigid_solver = "fused"``), on the same robots and device.

    python scripts/gpu/fused_featherstone.py --device cuda --robots 64 --grid 64

Builds the population's ``SimModel`` (synthetic designs), starts every robot at its compiled pose
with random joint rates and constant random bone wrenches, and for each solver captures a block of
``--steps`` steps as a graph (on CUDA; launched directly on the CPU), replays it ``--repeats``
times and prints the time per step. Then both run ``--steps`` steps from the same state and the
largest relative difference of joint_q, joint_qd, body_q, body_qd after the first and the last
step is printed (as in ``tests/test_fused_featherstone.py``). The last line is a JSON record.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default="cuda")
    p.add_argument("--robots", type=int, default=64)
    p.add_argument("--grid", type=int, default=64)
    p.add_argument("--steps", type=int, default=100, help="steps per captured block (a multiple of the interval)")
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()

    import newton
    import warp as wp

    from eco.sim import SimConfig
    from eco.sim.articulation_solver import FusedFeatherstone
    from eco.sim.examples import synthetic_robots
    from eco.sim.mass_matrix import StructuredFeatherstone
    from eco.sim.model import SimModel

    wp.config.quiet = True
    device = wp.get_device(args.device)
    model = SimModel(synthetic_robots(args.robots, args.grid, seed=args.seed), SimConfig(), device=device)
    nm, interval = model.newton, model.mass_matrix_interval
    steps = interval * max(1, args.steps // interval)
    rng = np.random.default_rng(args.seed)
    qd0 = (rng.normal(size=nm.joint_dof_count) * 0.3).astype(np.float32)
    mass = nm.body_mass.numpy()[:, None]
    body_f = (rng.normal(size=(nm.body_count, 6)) * mass * np.array([3, 3, 3, 0.03, 0.03, 0.03])).astype(np.float32)
    solvers = {
        "newton": lambda: StructuredFeatherstone(nm, angular_damping=0.0, update_mass_matrix_interval=interval),
        "fused": lambda: FusedFeatherstone(nm, update_mass_matrix_interval=interval),
    }

    def fresh():
        s = [nm.state(), nm.state()]
        s[0].joint_q.assign(model.joint_q_initial.numpy())
        s[0].joint_qd.assign(qd0)
        newton.eval_fk(nm, s[0].joint_q, s[0].joint_qd, s[0])
        for x in s:
            x.body_f.assign(body_f)
        return s

    record = {"device": str(device), "robots": model.robot_count, "bones": nm.body_count, "dofs": nm.joint_dof_count,
              "mass_matrix_interval": interval, "steps": steps}
    traj = {}
    for name, make in solvers.items():
        solver, states, control = make(), fresh(), nm.control()

        def block(solver=solver, states=states, control=control):
            for k in range(steps):
                solver.step(states[k % 2], states[1 - k % 2], control, None, model.dt)

        block()  # compile, load, allocate
        graph = None
        if device.is_cuda:
            with wp.ScopedCapture(device=device) as cap:
                block()
            graph = cap.graph
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        for _ in range(args.repeats):
            wp.capture_launch(graph) if graph is not None else block()
        wp.synchronize_device(device)
        record[f"{name}_us_per_step"] = 1e6 * (time.perf_counter() - t0) / (args.repeats * steps)
        # agreement run: the same start, step by step
        solver, states = make(), fresh()
        rows = []
        for k in range(steps):
            solver.step(states[k % 2], states[1 - k % 2], control, None, model.dt)
            out = states[1 - k % 2]
            if k in (0, steps - 1):
                rows.append({a: getattr(out, a).numpy().copy() for a in ("joint_q", "joint_qd", "body_q", "body_qd")})
        traj[name] = rows
    for i, label in enumerate(("first", "last")):
        for a in traj["newton"][i]:
            x, y = traj["newton"][i][a], traj["fused"][i][a]
            record[f"{label}_{a}_rel"] = float(np.abs(x - y).max() / max(float(np.abs(x).max()), 1e-3))
    for key, value in record.items():
        print(f"{key:32s} {value}")
    print(json.dumps(record))


if __name__ == "__main__":
    main()
