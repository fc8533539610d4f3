"""``eco sweep SWEEP.yaml --out DIR`` (``python -m eco.sweep``): every condition x seed of a sweep file, each a normal run directory.

Examples::

    eco sweep configs/sweeps/smoke.yaml --out runs/smoke-sweep              # local pool
    eco sweep configs/sweeps/smoke.yaml --out runs/smoke-sweep --workers 2  # 2 trials at once
    eco sweep configs/sweeps/smoke.yaml --out runs/smoke-sweep --ray        # a local Ray cluster
    eco sweep SWEEP.yaml --out /shared/runs/s --ray auto                    # join a Ray cluster

Each trial is ``python -m eco.run`` in its own subprocess writing DIR/<condition>/seed-<k>/ (view,
export and resume it as any run); its output goes to DIR/logs/<condition>/seed-<k>.log. Rerunning
the same command is safe: finished trials are skipped, killed or failed ones resume from their
last completed generation, the others start. Exit status: 0 when every trial finished, 1 when any
failed (the others still run), 2 for a refused sweep file or directory (nothing is written).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any


def build_parser() -> argparse.ArgumentParser:
    from eco import cli

    doc = __doc__ or ""
    parser = cli.parser("sweep", doc.splitlines()[0], doc.split("\n", 2)[2])
    parser.add_argument("sweep", help="sweep file (YAML; configs/sweeps/README.md describes the keys)")
    parser.add_argument("--out", required=True, help="sweep directory (created; a rerun continues it)")
    parser.add_argument("--workers", type=int, help="trials at once (None: one per GPU on cuda, else cores / CPU threads per trial)")
    parser.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                        help="run the trials as Ray tasks: a local cluster, or the cluster at ADDRESS (e.g. auto, ray://head:10001)")
    from eco.cli import device

    parser.add_argument("--device", type=device, metavar="cpu|cuda|cuda:N",
                        help="device of every trial (None: each condition's config)")
    parser.add_argument("--dry-run", action="store_true", help="validate and show what each trial would do; write nothing")
    parser.add_argument("--skip-finished-in", action="append", default=[], metavar="DIR",
                        help="skip the trials that DIR (e.g. a committed compact copy, docs/reproduction/repro-16) holds "
                             "finished with the same config; repeatable")
    parser.add_argument("--order", choices=("seeds", "conditions"), default="seeds",
                        help="trial order: seeds (default: every condition's first seed, then the second, ...; a partial "
                             "sweep compares every condition) or conditions (all seeds of the first condition, then the "
                             "next: a partial sweep settles the first claims)")
    return parser


class _Interrupted(Exception):
    pass


def _on_sigterm(signum, frame):  # noqa: ARG001
    raise _Interrupted()


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from eco.sweep.spec import SweepError

    try:
        return _main(args)
    except SweepError as err:
        from eco.cli import fail

        return fail("sweep", err)


def _main(args: argparse.Namespace) -> int:
    from eco.sweep.executors import LocalExecutor, RayExecutor, default_workers, visible_gpus
    from eco.sweep.spec import SweepError, load_sweep, trial_resources
    from eco.sweep.sweepdir import SweepDirectory, normal
    from eco.sweep.table import StatusView
    from eco.sweep.trials import (
        Trial,
        clear_for_restart,
        failure_note,
        finished_elsewhere,
        plan,
        read_attempt_file,
        read_progress,
        trial_argv,
    )

    if args.workers is not None and args.workers < 1:
        raise SweepError(f"--workers must be at least 1, got {args.workers}")
    if args.device is not None and not args.device.startswith(("cpu", "cuda")):
        raise SweepError(f"--device must be cpu or cuda, got {args.device!r}")
    sweep = load_sweep(args.sweep)
    devices = {c.name: args.device or c.config.device for c in sweep.conditions}
    on_cuda = any(d.startswith("cuda") for d in devices.values())
    resources = trial_resources(sweep, "cuda" if on_cuda else "cpu")
    gpus = None
    if on_cuda and args.ray is None:
        gpus = visible_gpus()
        if not gpus:
            raise SweepError("the trials run on cuda but no GPU is visible (CUDA_VISIBLE_DEVICES, torch.cuda); pass --device cpu or use a GPU machine")
    out = SweepDirectory(Path(args.out).resolve())
    out.check(sweep)
    elsewhere_roots = [Path(d) for d in args.skip_finished_in]
    for root in elsewhere_roots:
        if not root.is_dir():
            raise SweepError(f"--skip-finished-in {root}: not a directory")

    trials: list[Trial] = []
    if args.order == "seeds":  # seed-major: every condition's first seed first, so partial sweeps compare
        pairs = [(condition, seed) for seed in sweep.seeds for condition in sweep.conditions]
    else:  # condition-major: the sweep file's conditions in order, each with all its seeds
        pairs = [(condition, seed) for condition in sweep.conditions for seed in sweep.seeds]
    for condition, seed in pairs:
        trial = Trial(condition=condition.name, seed=seed, path=out.trial_dir(condition.name, seed),
                      log=out.log_path(condition.name, seed), attempt=out.attempt_path(condition.name, seed),
                      generations=condition.config.generations, program=sweep.program)
        expected = normal(condition.resolve(seed), sweep.program)
        plan(trial, expected)
        elsewhere = finished_elsewhere(trial, expected, elsewhere_roots) if trial.action in ("start", "restart") else None
        if elsewhere is not None:
            trial.action, trial.state, trial.note = "skip", "finished", f"finished in {elsewhere}: skipped"
        trials.append(trial)
    todo = [t for t in trials if t.action in ("start", "restart", "resume")]
    counts = ", ".join(f"{sum(t.action == a for t in trials)} {a}" for a in ("start", "restart", "resume", "skip", "none")
                       if any(t.action == a for t in trials))
    head = (f"eco.sweep: {len(sweep.conditions)} condition(s) x {len(sweep.seeds)} seed(s) = {len(trials)} trials "
            f"({counts.replace('none', 'refused')}); sweep directory {out.path}")
    if args.dry_run:
        from eco.sweep.table import plain_table

        print(head)
        for t in trials:
            t.note = t.note or t.action
        print(plain_table(trials))
        return 0

    if args.ray is not None:
        executor: Any = RayExecutor(args.ray or None, resources, workers=args.workers)
        cap = args.workers
    else:
        workers = args.workers or min(default_workers(resources, gpus), max(1, len(todo)))
        executor = LocalExecutor(workers, gpus)
        cap = workers
    out.lock()
    out.write(sweep)
    print(f"{head}; {executor.describe()}", flush=True)

    cwd = os.getcwd()
    view = StatusView(trials)
    sizes: dict[str, int] = {}
    inflight: dict[Any, Trial] = {}
    queue = list(todo)
    last_status: list[dict] | None = None

    def status_rows() -> list[dict]:
        return [t.row() for t in trials]

    def save_status(force: bool = False) -> None:
        nonlocal last_status
        rows = status_rows()
        key = [{k: v for k, v in r.items() if k != "seconds"} for r in rows]
        if force or key != last_status:
            out.write_status(rows)
            last_status = key

    def update_progress(trial: Trial) -> None:
        history = trial.path / "history.jsonl"
        size = history.stat().st_size if history.is_file() else -1
        if sizes.get(trial.name) != size:
            sizes[trial.name] = size
            trial.generation, trial.best_fitness = read_progress(trial.path)

    def read_attempt(trial: Trial) -> None:
        data = read_attempt_file(trial.attempt)
        if data is None:
            return
        if trial.state == "pending" and data.get("pid") is not None:
            trial.pid, trial.host, trial.started = data["pid"], data.get("host"), data.get("started")
            trial.state = "resumed" if trial.action == "resume" else "running"
            view.event(trial, f"{trial.state} (pid {trial.pid} on {trial.host}; log {trial.log})")

    def finish(trial: Trial, returncode: int | None, error: str | None) -> None:
        from eco.run.rundir import LineRecord, RunDirectory

        trial.returncode, trial.ended = returncode, time.time()
        trial.started = trial.started or trial.ended
        sizes.pop(trial.name, None)
        update_progress(trial)
        run = RunDirectory(trial.path)
        complete = (run.read_status().get("status") == "finished"
                    and [r.generation for r in run.read_records(LineRecord)] == list(range(trial.generations)))
        if error is None and returncode == 0 and complete:
            trial.state = "finished"
            trial.note = {"resume": "resumed and finished", "restart": "restarted and finished"}.get(trial.action, "")
            if trial.program == "pretrain":  # its best_fitness is the best validation return, unitless
                best = ("no validation kept" if trial.best_fitness is None
                        else f"best validation return {trial.best_fitness:.4f}")
            else:
                best = "no valid design" if trial.best_fitness is None else f"best {trial.best_fitness:.4f} m"
            view.event(trial, f"finished: {trial.generation}/{trial.generations} generations, {best}")
        else:
            trial.state = "failed"
            if error is not None:
                trial.note = f"{error}; log: {trial.log}"
            elif returncode == 0:
                trial.note = f"exited 0 but {trial.path} is not a finished run; log: {trial.log}"
            else:
                trial.note = failure_note(returncode, trial.log)
            view.event(trial, f"failed: {trial.note}")

    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    interrupted = False
    try:
        save_status(force=True)
        while queue or inflight:
            while queue and (cap is None or len(inflight) < cap):
                trial = queue.pop(0)
                if trial.action == "restart":
                    clear_for_restart(trial)
                trial.attempt.unlink(missing_ok=True)
                device = "cuda" if devices[trial.condition].startswith("cuda") else args.device
                argv = trial_argv(trial, out.condition_config(trial.condition), device)
                inflight[executor.submit(argv, cwd, str(trial.log), str(trial.attempt))] = trial
            for handle, returncode, error in executor.wait(list(inflight), timeout=1.0):
                trial = inflight.pop(handle)
                read_attempt(trial)
                finish(trial, returncode, error)
            for trial in inflight.values():
                read_attempt(trial)
                update_progress(trial)
            save_status()
            view.refresh()
    except (KeyboardInterrupt, _Interrupted):
        interrupted = True
    finally:
        signal.signal(signal.SIGTERM, previous)
        if interrupted or inflight:
            for trial in inflight.values():
                read_attempt(trial)
                trial.state, trial.note = "failed", "interrupted: rerun the same command to resume it"
            kill = lambda: [os.killpg(t.pid, signal.SIGTERM) for t in inflight.values() if t.pid and _alive(t.pid)]  # noqa: E731
            if isinstance(executor, RayExecutor):
                executor.shutdown(handles=list(inflight))
            else:
                executor.shutdown(kill=kill)
        else:
            executor.shutdown()
        save_status(force=True)
        view.close()
    if interrupted:
        print(f"interrupted; rerun the same command to continue: eco sweep {args.sweep} --out {args.out}", file=sys.stderr)
        return 130
    failed = [t for t in trials if t.state != "finished"]
    if failed:
        print(f"{len(failed)} trial(s) failed; fix the cause (their logs) and rerun the same command: finished trials "
              "are skipped, the others resume", file=sys.stderr)
        return 1
    print(f"view a trial: eco view {trials[0].path}")
    return 0


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except (ProcessLookupError, PermissionError):
        return False
    return True


if __name__ == "__main__":
    sys.exit(main())
