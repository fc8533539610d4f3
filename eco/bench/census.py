"""``eco bench census``: the diverged fraction of random decoded designs under random targets.

For one grid: latents z ~ N(0, I) in genome coordinates (CMA-ES's first generation) are decoded by
the shipped VAE (or ``--vae``) and compiled at the grid's voxel size (0.64 m / grid); the first
``--designs`` valid ones are simulated in batches of ``--batch`` robots for ``--seconds`` with a
random target from the action set [-1.4, -0.7, 0, 0.7, 1.4] rad per hinge and control period, at
the default ``SimConfig`` (flat ground). A robot diverged when the simulator froze it (a node or
bone faster than ``fault_max_speed``, further than ``fault_max_distance`` or not finite) or its
final state is not finite. Prints one line per batch and, last, one JSON object with the figures.

    eco bench census --grid 16 --designs 500 --device cpu
    eco bench census --grid 32 --designs 500 --device cuda
"""

from __future__ import annotations

import json
import time

from eco import cli
from eco.morph.spec import design_voxel_size

ACTION_CHOICES = (-1.4, -0.7, 0.0, 0.7, 1.4)


def valid_decoded_specs(grid: int, count: int, seed: int, vae_path=None, device: str = "cpu", batch: int = 64):
    """The first ``count`` designs decoded from z ~ N(0, I) (seeded) that compile, with how many
    latents were drawn: (specs, drawn)."""
    import numpy as np

    from eco.genome import shipped_checkpoint
    from eco.genome.checkpoint import load_vae
    from eco.morph import compile_robot

    vae = load_vae(vae_path or shipped_checkpoint(grid), expect_grid=grid, device=device)
    rng = np.random.default_rng(seed)
    specs, drawn = [], 0
    voxel = design_voxel_size(grid)
    while len(specs) < count:
        z = rng.standard_normal((batch, vae.config.latent_size)).astype(np.float32)
        drawn += batch
        for labels in vae.decode(z):
            spec = compile_robot(labels, voxel_size=voxel)
            if spec:
                specs.append(spec)
                if len(specs) == count:
                    break
        if drawn > 50 * count + 1000:
            raise RuntimeError(f"only {len(specs)} of {drawn} decoded {grid}^3 designs compiled")
    return specs, drawn


def simulate_census(specs, seconds: float, seed: int, device: str = "cpu", batch: int = 50, log=print):
    """Simulate ``specs`` in batches under random targets for ``seconds``; returns per robot
    (diverged: bool, peak node speed [m/s]) as two lists, in the order of ``specs``."""
    import numpy as np

    from eco.sim import SimConfig
    from eco.sim.simulation import build_simulation

    rng = np.random.default_rng(seed)
    diverged, peak = [], []
    for start in range(0, len(specs), batch):
        t0 = time.perf_counter()
        part = specs[start : start + batch]
        sim = build_simulation(part, SimConfig(voxel_size=None), device=device)
        top = np.zeros(len(part))
        robot = sim.model.layout.voxel_robot
        for _ in range(int(round(seconds / sim.model.period))):
            sim.step(rng.choice(ACTION_CHOICES, size=sim.model.joint_count).astype(np.float32))
            speed = np.linalg.norm(sim.states[0].v.numpy(), axis=1)
            np.maximum.at(top, robot, np.nan_to_num(speed, nan=np.inf))
        frozen = sim.states[0].health.frozen.numpy() != 0
        x, v = sim.states[0].x.numpy(), sim.states[0].v.numpy()
        bad = ~np.isfinite(x).all(axis=1) | ~np.isfinite(v).all(axis=1)
        finite = np.ones(len(part), bool)
        np.logical_and.at(finite, robot, ~bad)
        gone = frozen | ~finite | ~np.isfinite(sim.states[0].body.body_q.numpy()).all()
        diverged.extend(bool(g) for g in gone)
        peak.extend(float(p) for p in top)
        log(f"designs {start:4d}-{start + len(part) - 1:4d}: {int(gone.sum())} diverged, peak node speed "
            f"{top.max():.2f} m/s ({time.perf_counter() - t0:.0f} s)")
    return diverged, peak


def main(argv: list[str] | None = None) -> int:
    parser = cli.parser("bench census", __doc__.splitlines()[0])
    parser.add_argument("--grid", type=int, default=16, help="grid size (a shipped VAE's; default 16)")
    parser.add_argument("--designs", type=int, default=500, help="valid designs to simulate (default 500)")
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per design (default 10)")
    parser.add_argument("--batch", type=int, default=50, help="robots per simulation (default 50)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="cpu", type=cli.device, metavar="cpu|cuda|cuda:N",
                        help="simulation and decoding device (default cpu)")
    parser.add_argument("--vae", default=None, help="VAE checkpoint (default: the shipped one of the grid)")
    args = parser.parse_args(argv)

    import platform

    start = time.perf_counter()
    specs, drawn = valid_decoded_specs(args.grid, args.designs, args.seed, args.vae, args.device)
    print(f"{args.grid}^3: {len(specs)} valid of {drawn} decoded designs ({time.perf_counter() - start:.0f} s)")
    diverged, peak = simulate_census(specs, args.seconds, args.seed + 1, args.device, args.batch)
    figures = {
        "grid": args.grid,
        "voxel_size": design_voxel_size(args.grid),
        "device": args.device,
        "machine": platform.machine(),
        "designs": len(specs),
        "decoded": drawn,
        "seconds": args.seconds,
        "diverged": int(sum(diverged)),
        "diverged_fraction": sum(diverged) / max(len(specs), 1),
        "diverged_designs": [i for i, d in enumerate(diverged) if d],
        "peak_node_speed_max": max(peak) if peak else 0.0,
        "peak_node_speed_median": sorted(peak)[len(peak) // 2] if peak else 0.0,
        "fastest_designs": [[i, round(peak[i], 2)] for i in sorted(range(len(peak)), key=lambda i: -peak[i])[:5]],
        "wall_seconds": time.perf_counter() - start,
    }
    print(json.dumps(figures))
    return 0
