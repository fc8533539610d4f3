"""Trials: what to do with each trial directory, and running one as a ``python -m eco.run`` subprocess.

``run_trial_process`` is all an executor runs (a thread of the local pool, or a Ray task on any
node): it appends the trial's output to its log and returns the exit status, so a trial that
crashes, is killed or runs out of memory takes nothing else down. It imports nothing heavy.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

STATES = ("pending", "running", "resumed", "finished", "failed")
"""What the table shows: waiting, running from scratch, running from a checkpoint, done, failed."""


@dataclasses.dataclass
class Trial:
    """One (condition, seed) of a sweep, as the driver tracks it."""

    condition: str
    seed: int
    path: Path
    """The trial's run directory ``DIR/<condition>/seed-<k>``."""
    log: Path
    attempt: Path
    """JSON file of the latest attempt (pid, host, times, exit status), written by ``run_trial_process``."""
    generations: int
    """Generations the trial runs (its config's ``generations``; a pretraining trial's ``iterations``)."""
    program: str = "run"
    """``run`` or ``pretrain`` (the sweep's ``program``)."""
    state: str = "pending"
    action: str = "start"
    """start (fresh ``--out``), restart (a directory without a checkpoint: removed, then start),
    resume (``--resume`` from its checkpoint), skip (finished already), none (refused)."""
    generation: int = 0
    """Generations completed (history records)."""
    best_fitness: float | None = None
    """The best fitness over all completed generations [m]."""
    note: str = ""
    pid: int | None = None
    host: str | None = None
    returncode: int | None = None
    started: float | None = None
    ended: float | None = None

    @property
    def name(self) -> str:
        return f"{self.condition}/seed-{self.seed}"

    def row(self) -> dict[str, Any]:
        """The trial's entry in DIR/status.json."""
        return {
            "condition": self.condition, "seed": self.seed, "dir": str(self.path), "state": self.state,
            "action": self.action, "generation": self.generation, "generations": self.generations,
            "best_fitness": self.best_fitness, "log": str(self.log), "pid": self.pid, "host": self.host,
            "returncode": self.returncode, "note": self.note,
            "seconds": None if self.started is None else round((self.ended or time.time()) - self.started, 1),
        }


# ---- reading a trial directory ----------------------------------------------------------------------
def read_progress(path: Path) -> tuple[int, float | None]:
    """(generations completed, best fitness over them) from a trial's history.jsonl."""
    from eco.run.rundir import LineRecord, RunDirectory

    history = RunDirectory(path).read_records(LineRecord)  # a run's or a pretraining's
    best = [r.best_fitness for r in history if r.best_fitness is not None]
    return len(history), (max(best) if best else None)


def plan(trial: Trial, expected: dict[str, Any]) -> None:
    """Set ``trial.action`` (and its progress) from what its directory holds.

    ``expected`` is the trial's resolved config (``sweepdir.normal`` form: no device); a directory
    whose config.yaml is another config is left alone and the trial refused.
    """
    import yaml

    from eco.run.rundir import LineRecord, RunDirectory
    from eco.sweep.spec import first_difference
    from eco.sweep.sweepdir import normal

    trial.generation, trial.best_fitness = 0, None
    if not trial.path.exists() or (trial.path.is_dir() and not any(trial.path.iterdir())):
        trial.action = "start"
        return
    run = RunDirectory(trial.path)
    if not run.config_path.is_file():
        trial.action, trial.note = "restart", "restart: no config.yaml (killed while starting)"
        return
    try:
        key = first_difference(normal(yaml.safe_load(run.config_path.read_text()), trial.program), expected)
    except Exception as err:  # noqa: BLE001 (any unreadable config)
        key = f"(unreadable: {str(err).splitlines()[0]})"
    if key is not None:
        trial.action, trial.state = "none", "failed"
        trial.note = f"{run.config_path} is not this trial's config (differs at {key}); move {trial.path} away and rerun"
        return
    trial.generation, trial.best_fitness = read_progress(trial.path)
    if not run.checkpoint_path.is_file():
        trial.action, trial.note = "restart", "restart: no completed generation"
        trial.generation, trial.best_fitness = 0, None
        return
    done = [r.generation for r in run.read_records(LineRecord)]
    if run.read_status().get("status") == "finished" and done == list(range(trial.generations)):
        trial.action, trial.state, trial.note = "skip", "finished", "finished before: skipped"
        return
    trial.action = "resume"


def finished_elsewhere(trial: Trial, expected: dict[str, Any], roots: list[Path]) -> Path | None:
    """The first ``ROOT/<condition>/seed-<k>`` under ``roots`` that holds this trial finished: its
    config.yaml is the trial's config, its run.json says finished, and its history (``history.jsonl``
    or a compact copy's ``history.jsonl.gz``) holds every generation. None if no root does.

    This is how a sweep run across sessions or machines skips the trials whose results were already
    compacted and committed (``eco analysis compact``) where the run directories are gone.
    """
    import gzip

    import yaml

    from eco.rundata import parse_history_line
    from eco.sweep.spec import first_difference
    from eco.sweep.sweepdir import normal

    for root in roots:
        path = root / trial.condition / f"seed-{trial.seed}"
        try:
            config = normal(yaml.safe_load((path / "config.yaml").read_text()), trial.program)
            status = json.loads((path / "run.json").read_text())
            plain, packed = path / "history.jsonl", path / "history.jsonl.gz"
            text = plain.read_text() if plain.is_file() else gzip.decompress(packed.read_bytes()).decode()
            done = [parse_history_line(line)["generation"] for line in text.splitlines() if line.strip()]
        except (OSError, ValueError, KeyError, TypeError, EOFError, yaml.YAMLError):
            continue
        if (first_difference(config, expected) is None and status.get("status") == "finished"
                and done == list(range(trial.generations))):
            return path
    return None


def clear_for_restart(trial: Trial) -> None:
    """Remove a trial directory that holds no completed generation (so ``--out`` accepts it)."""
    if trial.path.exists():
        shutil.rmtree(trial.path)


def trial_argv(trial: Trial, condition_config: Path, device: str | None) -> list[str]:
    """Arguments after ``python``: ``-m eco.sweep.child`` (which execs ``-m eco.run``) and the run's options."""
    args = ["-m", "eco.sweep.child"]
    if trial.program != "run":
        from eco.sweep.spec import PROGRAMS

        args += ["--module", PROGRAMS[trial.program]]
    if trial.action == "resume":
        args += ["--resume", str(trial.path)]
    else:
        args += ["--config", str(condition_config), "--seed", str(trial.seed), "--out", str(trial.path)]
    if device is not None:
        args += ["--device", device]
    return args


# ---- running one trial (inside an executor) ------------------------------------------------------------
def read_attempt_file(path: Path) -> dict[str, Any] | None:
    """The latest attempt's record (``run_trial_process`` writes it): ``pid`` (an int or None), ``host``,
    ``started``...; None while it is not there or when it is not such a record (damaged, cut off, not
    an object, a pid that is no positive integer): a damaged record names no process to signal."""
    try:
        data = json.loads(Path(path).read_bytes().decode("utf-8"))
    except (OSError, ValueError, RecursionError):
        return None
    if not isinstance(data, dict):
        return None
    pid = data.get("pid")
    if pid is not None and (isinstance(pid, bool) or not isinstance(pid, int) or pid <= 0):
        return None
    return data


def _write_json(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data) + "\n")
    os.replace(tmp, path)


def run_trial_process(argv: list[str], cwd: str, log: str, attempt: str, env: dict[str, str] | None = None) -> int:
    """Run ``python ARGV`` in ``cwd`` with its output appended to ``log``; return its exit status.

    The interpreter is this process's own (on a Ray node: that node's). ``attempt`` receives the
    pid and host when the trial starts and the exit status when it ends. A negative status is
    the signal that killed the trial. ``env`` adds to (or, with None values, removes from) the
    environment.
    """
    log_path, attempt_path = Path(log), Path(attempt)
    log_path.parent.mkdir(parents=True, exist_ok=True)
    child_env = dict(os.environ)
    for key, value in (env or {}).items():
        if value is None:
            child_env.pop(key, None)
        else:
            child_env[key] = value
    child_env["ECO_SWEEP_PARENT"] = str(os.getpid())
    command = [sys.executable, *argv]
    host = socket.gethostname()
    with open(log_path, "ab") as out:
        stamp = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        visible = f" CUDA_VISIBLE_DEVICES={child_env['CUDA_VISIBLE_DEVICES']}" if "CUDA_VISIBLE_DEVICES" in child_env else ""
        out.write(f"# eco.sweep {stamp} on {host}{visible}: {' '.join(command)}\n".encode())
        out.flush()
        try:
            proc = subprocess.Popen(command, cwd=cwd, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                                    env=child_env, start_new_session=True)
        except OSError as err:
            out.write(f"# eco.sweep: could not start the trial: {err}\n".encode())
            _write_json(attempt_path, {"pid": None, "host": host, "started": time.time(), "returncode": 127, "ended": time.time()})
            return 127
        started = time.time()
        _write_json(attempt_path, {"pid": proc.pid, "host": host, "started": started, "returncode": None})
        try:
            returncode = proc.wait()
        except BaseException:  # the executor is being torn down: take the trial with it
            _kill(proc.pid)
            proc.wait()
            raise
        out.write(f"# eco.sweep: exit status {returncode}{_signal_note(returncode)}\n".encode())
    _write_json(attempt_path, {"pid": proc.pid, "host": host, "started": started, "returncode": returncode, "ended": time.time()})
    return returncode


def _kill(pid: int, sig: int = signal.SIGTERM) -> None:
    """Signal a trial's process group (it leads its own session)."""
    try:
        os.killpg(pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def _signal_note(returncode: int) -> str:
    if returncode < 0:
        try:
            return f" (killed by {signal.Signals(-returncode).name})"
        except ValueError:
            return f" (killed by signal {-returncode})"
    return ""


def failure_note(returncode: int | None, log: Path) -> str:
    """One line on why a trial failed: its exit status, the last error line of its latest attempt, the log."""
    what = f"exit status {returncode}{_signal_note(returncode)}" if returncode is not None else "did not run"
    last = ""
    if returncode is not None and returncode > 0:
        try:
            lines = log.read_text(errors="replace").splitlines()
        except OSError:
            lines = []
        starts = [i for i, ln in enumerate(lines) if ln.startswith("# eco.sweep ")]
        lines = [ln.strip() for ln in lines[starts[-1] + 1 if starts else 0:] if ln.strip() and not ln.startswith("# eco.sweep")]
        errors = [ln for ln in lines if ln.startswith("error:") or "Error" in ln.split(":")[0]]
        last = (errors or lines or [""])[-1]
    return f"{what}{': ' + last[:200] if last else ''}; log: {log}"
