"""``python -m eco.run``: evolve robots (CMA-ES over VAE latents) while PPO trains the ECo-MoE controller.

Examples::

    python -m eco.run --device cpu                         # the embedded default (configs/default.yaml)
    python -m eco.run --config configs/paper/upright-moe.yaml --device cuda --out runs/upright
    python -m eco.run --resume runs/upright                 # continue a killed run
    python -m eco.run evo.population_size=8 generations=3   # key=value overrides
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m eco.run", description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n", 2)[2])
    parser.add_argument("--config", help="YAML config file (default: the embedded configs/default.yaml)")
    parser.add_argument("--device", help="cpu or cuda (default: the config's, cpu)")
    parser.add_argument("--out", help="run directory to create (default: runs/<time>)")
    parser.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its last completed generation")
    parser.add_argument("--seed", type=int, help="random seed (default: the config's, 0)")
    parser.add_argument("overrides", nargs="*", metavar="key=value", help="config overrides, e.g. evo.population_size=8")
    return parser


def summary(history: list[dict], run_dir: Path) -> str:
    # best and mean of the evaluation rollout's fitness; peak: the population mean of each design's
    # peak fitness over the generation's rollouts (the paper's curves)
    lines = [f"{'gen':>4} {'best [m]':>9} {'mean [m]':>9} {'peak [m]':>9} {'valid':>6} {'sigma':>6}"]
    for r in history:
        best = "-" if r["best_fitness"] is None else f"{r['best_fitness']:.4f}"
        mean = "-" if r["mean_fitness"] is None else f"{r['mean_fitness']:.4f}"
        peak = "-" if r.get("mean_peak_fitness") is None else f"{r['mean_peak_fitness']:.4f}"
        lines.append(f"{r['generation']:4d} {best:>9} {mean:>9} {peak:>9} {r['valid_fraction']:6.2f} {r['sigma']:6.3f}")
    if len(history) >= 2 and history[0]["best_fitness"] is not None and history[-1]["best_fitness"] is not None:
        b0, b1 = history[0]["best_fitness"], max(r["best_fitness"] or float("-inf") for r in history)
        m0, m1 = history[0]["mean_fitness"], history[-1]["mean_fitness"]
        lines.append(
            f"best fitness {'improved' if b1 > b0 else 'did not improve'} over generation 0 ({b0:.4f} -> {b1:.4f} m); "
            f"mean fitness {'improved' if m1 > m0 else 'did not improve'} ({m0:.4f} -> {m1:.4f} m)"
        )
    lines.append(f"run directory: {run_dir}")
    lines.append(f"view it:       python -m eco.view {run_dir}")
    last = history[-1]["generation"] if history else 0
    lines.append(f"export a design: python -m eco.export {run_dir} --generation {last} --rank 0 --out best.usd")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from eco.config import ConfigError, parse_overrides
    from eco.files import DiskFullError
    from eco.run.rundir import RunDirectoryError

    from eco.run.progress import quiet_warp

    quiet_warp()
    try:
        from eco.run.config import load_run_config
        from eco.run.loop import Run

        if args.resume:
            if args.config or args.overrides or args.seed is not None:
                raise ConfigError("--resume continues a run with its own saved config; drop --config, --seed and overrides")
            run = Run.resume(args.resume, device=args.device)
        else:
            overrides = parse_overrides(args.overrides)
            if args.seed is not None:
                overrides["seed"] = args.seed
            if args.device is not None:
                overrides["device"] = args.device
            config = load_run_config(args.config, overrides)
            out = Path(args.out) if args.out else Path("runs") / time.strftime("%Y%m%d-%H%M%S")
            run = Run.start(config, out)
    except (ConfigError, RunDirectoryError, ValueError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except DiskFullError as err:  # "disk full at <path>" while creating or resuming
        print(f"error: {err}; free some space and run the same command again", file=sys.stderr)
        return 3
    print(f"eco: {run.config.task} task, grid {run.config.grid}^3, population {run.config.evo.population_size} "
          f"+ {run.config.evo.elite_count} elites, {run.policy_config.expert_count} expert(s), "
          f"{run.config.generations} generations on {run.config.device}; run directory {run.dir.path}", flush=True)
    try:
        history = run.run()
    except DiskFullError as err:  # run.json says "stopped"; what was written stays
        print(f"error: {err}; the run is stopped: free some space, then python -m eco.run --resume {run.dir.path}",
              file=sys.stderr)
        return 3
    print(summary(history, run.dir.path))
    return 0


if __name__ == "__main__":
    sys.exit(main())
