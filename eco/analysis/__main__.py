"""``eco analysis SWEEP_DIR... [--out REPORT_DIR]`` (``python -m eco.analysis``): the paper's figures and
report.md from sweep trials; ``eco analysis claims|compact|pretrain ...`` are its tools (``TOOLS``).
"""

from __future__ import annotations

import sys
from pathlib import Path

from eco.analysis.stats import BootstrapSettings

#: ``eco analysis <tool>`` -> (module with ``main(argv)``, what it does); any other first argument is a sweep directory
TOOLS = {
    "claims": ("eco.analysis.claims", "the paper's claims, one planned test each (the table of docs/reproduction.md)"),
    "compact": ("eco.analysis.compact", "a compact copy of a sweep to commit (what the analysis reads, no checkpoints)"),
    "pretrain": ("eco.analysis.pretrain", "the values a pretraining sweep (program: pretrain) selects"),
}


def main(argv: list[str] | None = None) -> int:
    from eco import cli

    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in TOOLS:  # a sweep directory of that name: give it as ./NAME
        return cli.dispatch("eco analysis", TOOLS, argv)
    width = max(len(name) for name in TOOLS)
    parser = cli.parser(
        "analysis",
        "Turn sweep trials (DIR/<condition>/seed-<k>/ run directories) into the paper's figures "
                    "(PNG and SVG; a GIF of the best rollout) and report.md with the statistics.",
        "tools (eco analysis <tool> --help for its options; a sweep directory of one of these names: ./NAME):\n"
        + "\n".join(f"  {name:<{width}}  {what}" for name, (_, what) in TOOLS.items()),
    )
    parser.add_argument("sweeps", nargs="+", metavar="SWEEP_DIR", help="sweep directories (or single run directories)")
    parser.add_argument("--out", metavar="REPORT_DIR", default=None,
                        help="where to write the figures and report.md (None: SWEEP_DIR/report of the first sweep)")
    parser.add_argument("--baseline", default=None,
                        help="compare every condition against this one (None: the sweep.yaml's baseline, else every pair)")
    parser.add_argument("--ci-method", default="BCa", choices=["BCa", "percentile", "basic"],
                        help="scipy.stats.bootstrap method")
    parser.add_argument("--resamples", type=int, default=9999, help="bootstrap and permutation resamples")
    parser.add_argument("--seed", type=int, default=0, help="seed of the resampling")
    parser.add_argument("--no-gif", action="store_true", help="skip the rollout GIFs")
    args = parser.parse_args(argv)
    if args.resamples < 100:
        parser.error("--resamples must be at least 100")
    out = Path(args.out) if args.out else Path(args.sweeps[0]) / "report"
    from eco.analysis.report import write_report

    settings = BootstrapSettings(method=args.ci_method, n_resamples=args.resamples, seed=args.seed)
    missing = [s for s in args.sweeps if not Path(s).is_dir()]
    if missing:
        return cli.fail("analysis", f"{missing[0]} is not a directory; give sweep directories (or run directories)")
    reports: list = []
    status = cli.guarded("analysis", lambda: reports.append(
        write_report(args.sweeps, out, settings=settings, baseline=args.baseline, gif=not args.no_gif)))
    if status:
        return status
    report = reports[0]
    print(f"wrote {report.markdown} and {sum(len(f.files) for f in report.figures)} figure files "
          f"in {report.seconds:.1f} s")
    for line in report.skipped:
        print(f"skipped: {line}")
    for line in report.warnings:
        print(f"warning: {line}", file=sys.stderr)
    if report.notes:
        print(f"{len(report.notes)} note(s) on unreadable or incomplete files: see report.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
