"""``eco pretrain`` (``python -m eco.run.pretrain``): pretrain an expert on a demo body (evo by demo, Appx. B) in a run directory.

Examples::

    eco pretrain --config configs/pretrain/demo1-16.yaml --out runs/pretrain-demo1
    eco pretrain --resume runs/pretrain-demo1           # continue a killed run
    eco pretrain --out runs/p iterations=3 robots=2      # the defaults, key=value overrides
    eco pretrain --show-config                           # every config key: type, default, docstring
    eco pretrain walk runs/pretrain-demo1/expert.pt --demo quadruped-radial-8dof   # does it walk?

The kept expert (best validation return) is RUN/expert.pt, with RUN/expert.json beside it; use it
in an evolution run as demo.pretrained_expert=RUN/expert.pt. ``eco pretrain walk``
rolls an expert out against zero-action and random policies.
"""

from __future__ import annotations

import argparse
import sys

#: ``eco pretrain <tool>`` -> (module with ``main(argv)``, what it does)
TOOLS = {"walk": ("eco.run.pretrain.walk", "does a pretrained expert walk? 10 s against zero-action and random policies")}


def build_parser() -> argparse.ArgumentParser:
    from eco import cli

    parser = cli.parser("pretrain", __doc__.splitlines()[0].split(": ", 1)[1], epilog=__doc__.split("\n", 2)[2])
    parser.add_argument("--config", help="pretraining YAML config (eco.run.pretrain.config.PretrainConfig; None: its defaults)")
    parser.add_argument("--out", help="run directory to create")
    parser.add_argument("--resume", metavar="DIR", help="continue the pretraining run in DIR from its last checkpoint")
    parser.add_argument("--seed", type=int, help="random seed (None: the config's, 0)")
    cli.add_device(parser, default=None, what="cpu, cuda or cuda:N")
    cli.add_threads(parser)
    cli.add_show_config(parser)
    cli.add_overrides(parser, example="reward.stand=0.01 iterations=50")
    return parser


def main(argv: list[str] | None = None) -> int:
    raw = list(sys.argv[1:] if argv is None else argv)
    from eco import cli

    if raw[:1] and raw[0] in TOOLS:
        return cli.dispatch("eco pretrain", TOOLS, raw)
    args = build_parser().parse_args(raw)
    from eco.config import ConfigError, parse_overrides
    from eco.run.progress import quiet_warp
    from eco.files import DiskFullError
    from eco.run.rundir import RunDirectoryError

    quiet_warp()
    from eco.run.pretrain.config import load_pretrain_config
    from eco.run.pretrain.trainer import Pretraining

    try:
        if args.resume:
            if (args.out or args.config or cli.overrides(args) or args.seed is not None or args.threads is not None
                    or args.show_config):
                raise ConfigError("--resume takes the run directory's own config; drop --out, --config, --seed, --threads, "
                                  "--show-config and overrides")
            run = Pretraining.resume(args.resume, device=args.device)
        else:
            if not args.out and not args.show_config:
                raise ConfigError("give --out DIR (the run directory to create) or --resume DIR")
            overrides = parse_overrides(cli.overrides(args))
            if args.seed is not None:
                overrides["seed"] = args.seed
            if args.threads is not None:
                overrides["torch_threads"] = args.threads
            if args.device:
                overrides["device"] = args.device
            config = load_pretrain_config(args.config, overrides)
            if args.show_config:
                from eco.run.__main__ import show_config

                print(show_config(config))
                return 0
            run = Pretraining.start(config, args.out, command=" ".join(["eco pretrain", *raw]))
    except (ConfigError, RunDirectoryError, ValueError) as err:
        return cli.fail("pretrain", err)
    except DiskFullError as err:  # "disk full at <path>" while creating or resuming
        print(f"eco pretrain: error: {err}; free some space and run the same command again", file=sys.stderr)
        return 3
    c = run.config
    print(f"pretraining an expert on {c.demo} ({run.spec.joint_count} joints, grid {c.grid}^3, {c.policy_preset} expert 0): "
          f"{c.robots} copies x {c.control_steps} steps x {c.iterations} iterations on {c.device}, from iteration "
          f"{run.iteration}; run directory {run.dir.path}", flush=True)
    try:
        history = run.run()
    except DiskFullError as err:  # run.json says "stopped"; what was written stays
        print(f"error: {err}; the pretraining is stopped: free some space, then eco pretrain --resume "
              f"{run.dir.path}", file=sys.stderr)
        return 3
    last = history[-1] if history else {}
    print(f"done: best validation return {last.get('best_validation_return')} at iteration {last.get('best_iteration')}; "
          f"{last.get('cpu_seconds', 0.0) / 60:.1f} CPU-minutes. Use demo.pretrained_expert={run.dir.path / 'expert.pt'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
