"""``eco run`` (``python -m eco.run``): evolve robots (CMA-ES over VAE latents) while PPO trains the ECo-MoE controller.

Examples::

    eco run --device cpu                                   # the embedded default (configs/default.yaml)
    eco run --config configs/paper/upright-moe.yaml --device cuda --out runs/upright
    eco run --resume runs/upright                          # continue a killed run
    eco run evo.population_size=8 generations=3            # key=value overrides (or --set key=value)
    eco run --show-config                                  # every config key: type, default, docstring
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from eco import cli


def build_parser():
    doc = __doc__ or ""
    parser = cli.parser("run", doc.splitlines()[0], doc.split("\n", 2)[2])
    parser.add_argument("--config", help="YAML config file (None: the embedded configs/default.yaml)")
    cli.add_device(parser, default=None, what="cpu, cuda or cuda:N")
    parser.add_argument("--out", help="run directory to create (None: runs/<time>)")
    parser.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its last completed generation")
    parser.add_argument("--seed", type=int, help="random seed (None: the config's, 0)")
    cli.add_threads(parser)
    parser.add_argument("--show-config", action="store_true",
                        help="print every config key with its type, default and docstring (with --config and overrides: "
                             "their values too) and exit")
    cli.add_overrides(parser)
    return parser


def _number(value) -> float | None:
    """``value`` if it is a finite number, else None (a record rebuilt without it, or a damaged one)."""
    import math

    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return None
    return float(value)


def _shown(value, spec: str) -> str:
    number = _number(value)
    return "-" if number is None else format(number, spec)


def summary(history: list[dict], run_dir: Path, unit: str = "m") -> str:
    # best and mean of the evaluation rollout's fitness; peak: the population mean of each design's
    # peak fitness over the generation's rollouts (the paper's curves). A field that is missing or
    # not a number (a record rebuilt from an older run's arrays has no sigma) shows as "-". ``unit``
    # the task's fitness unit (``Task.fitness_unit``).
    head = {name: f"{name} [{unit}]" if unit else name for name in ("best", "mean", "peak")}
    after = f" {unit}" if unit else ""
    lines = [f"{'gen':>4} {head['best']:>9} {head['mean']:>9} {head['peak']:>9} {'valid':>6} {'sigma':>6}"]
    for r in history:
        lines.append(f"{r['generation']:4d} {_shown(r.get('best_fitness'), '.4f'):>9} "
                     f"{_shown(r.get('mean_fitness'), '.4f'):>9} {_shown(r.get('mean_peak_fitness'), '.4f'):>9} "
                     f"{_shown(r.get('valid_fraction'), '.2f'):>6} {_shown(r.get('sigma'), '.3f'):>6}")
    bests = [b for b in (_number(r.get("best_fitness")) for r in history) if b is not None]
    b0, m0 = (_number(history[0].get(k)) for k in ("best_fitness", "mean_fitness")) if history else (None, None)
    m1 = _number(history[-1].get("mean_fitness")) if history else None
    if len(history) >= 2 and b0 is not None and _number(history[-1].get("best_fitness")) is not None:
        b1 = max(bests)
        mean = (f"mean fitness {'improved' if m1 > m0 else 'did not improve'} ({m0:.4f} -> {m1:.4f}{after})"
                if m0 is not None and m1 is not None else "mean fitness not recorded")
        lines.append(f"best fitness {'improved' if b1 > b0 else 'did not improve'} over generation 0 "
                     f"({b0:.4f} -> {b1:.4f}{after}); {mean}")
    lines.append(f"run directory: {run_dir}")
    lines.append(f"view it:       eco view {run_dir}")
    last = history[-1]["generation"] if history else 0
    lines.append(f"export a design: eco export {run_dir} --generation {last} --rank 0 --out best.usd")
    return "\n".join(lines)


def show_config(config) -> str:
    """Every key of ``config``'s class (a ``RunConfig`` or a pretraining's ``PretrainConfig``) and of
    the controller config under ``policy.``: type, the dataclass default, the value in ``config``
    where it differs, and the docstring."""
    from eco.cli import config_listing
    from eco.config import describe
    from eco.policy import PolicyConfig

    rows = [r for r in describe(type(config)) if r[0] != "policy"]
    rows += [(f"policy.{k}", t, d, doc) for k, t, d, doc in describe(PolicyConfig)]
    return config_listing(rows, config)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from eco import tasks
    from eco.files import DiskFullError

    started: list = []

    def build() -> int:
        try:
            return _build(args, started)
        except DiskFullError as err:  # "disk full at <path>" while creating or resuming
            print(f"eco run: error: {err}; free some space and run the same command again", file=sys.stderr)
            return 3

    # refused input (config, run directory, VAE or expert file) is one line and exit 2; once the
    # run is built, a failure of the run itself keeps its traceback
    status = cli.guarded("run", build)
    if status != 0 or not started:
        return status
    run = started[0]
    print(f"eco: {run.config.task} task, grid {run.config.grid}^3, population {run.config.evo.population_size} "
          f"+ {run.config.evo.elite_count} elites, {run.policy_config.expert_count} expert(s), "
          f"{run.config.generations} generations on {run.config.device}; run directory {run.dir.path}", flush=True)
    try:
        history = run.run()
    except DiskFullError as err:  # run.json says "stopped"; what was written stays
        print(f"error: {err}; the run is stopped: free some space, then python -m eco.run --resume {run.dir.path}",
              file=sys.stderr)
        return 3
    print(summary(history, run.dir.path, tasks.get(run.config.task).fitness_unit))
    return 0


def _build(args, started: list) -> int:
    """Resolve the config and start (or resume) the run into ``started``; 0, or raises a refusal."""
    from eco.config import ConfigError, parse_overrides
    from eco.run.progress import quiet_warp

    items = cli.overrides(args)
    if args.resume:
        if args.config or items or args.seed is not None or args.show_config or args.threads is not None:
            raise ConfigError("--resume continues a run with its own saved config; drop --config, --seed, --threads, "
                              "--show-config and overrides")
    else:
        overrides = parse_overrides(items)
        if args.seed is not None:
            overrides["seed"] = args.seed
        if args.device is not None:
            overrides["device"] = args.device
        if args.threads is not None:
            overrides["torch_threads"] = args.threads
        from eco.run.config import load_run_config

        config = load_run_config(args.config, overrides)
        if args.show_config:
            print(show_config(config))
            return 0
    quiet_warp()
    from eco.run.loop import Run

    if args.resume:
        try:
            started.append(Run.resume(args.resume, device=args.device))
        except (*cli.refusals(), AttributeError) as err:  # a damaged run file (run.json a JSON list: AttributeError)
            text = f"missing key {err}" if isinstance(err, KeyError) else " ".join(str(err).split())
            raise ConfigError(f"cannot resume {args.resume}: {text}") from err
    else:
        out = Path(args.out) if args.out else Path("runs") / time.strftime("%Y%m%d-%H%M%S")
        started.append(Run.start(config, out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
