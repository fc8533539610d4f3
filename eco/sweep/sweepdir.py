"""The sweep directory: one normal run directory per trial, plus what the sweep itself keeps.

Layout::

    DIR/
      sweep.yaml                 the resolved sweep file (a valid sweep file: rerun with it)
      status.json                every trial's state, generation, best fitness, log, pid (live)
      .lock                      held while a ``python -m eco.sweep`` runs into DIR
      <condition>/condition.yaml the condition's config: base config + overrides (its trials' --config)
      <condition>/seed-<k>/      the trial: a run directory of ``python -m eco.run``
      logs/<condition>/seed-<k>.log   the trial's stdout and stderr, appended by every attempt
      logs/<condition>/seed-<k>.json  the latest attempt's pid, host, start, exit status

A rerun into DIR must bring the same sweep: the same seeds, and conditions whose configs resolve
as the ``condition.yaml`` files do (so a base config edited since is caught too). ``resources``
and descriptions may change.
"""

from __future__ import annotations

import dataclasses
import fcntl
import json
import os
from pathlib import Path
from typing import Any

import yaml

from eco.config import merge, to_dict
from eco.files import atomic_write_json, atomic_write_text
from eco.sweep.spec import PROGRAMS, Sweep, SweepError, first_difference

SWEEP_FILE = "sweep.yaml"
STATUS_FILE = "status.json"
LOCK_FILE = ".lock"
CONDITION_FILE = "condition.yaml"


def normal(config: Any, program: str = "run") -> dict[str, Any]:
    """A resolved config (``RunConfig`` / ``PretrainConfig``, or a dict as a run directory keeps it,
    read the way ``eco.run`` / ``eco.run.pretrain`` reads it back: missing fields get their
    defaults) as a dict without ``device``, which a trial may change (``--device``) without being
    another trial."""
    from eco.sweep.spec import config_loader

    data = to_dict(config if not isinstance(config, dict) else config_loader(program)(config))
    data.pop("device", None)
    return data


@dataclasses.dataclass
class SweepDirectory:
    path: Path
    _lock: Any = None

    @property
    def sweep_path(self) -> Path:
        return self.path / SWEEP_FILE

    @property
    def status_path(self) -> Path:
        return self.path / STATUS_FILE

    def condition_config(self, condition: str) -> Path:
        return self.path / condition / CONDITION_FILE

    def trial_dir(self, condition: str, seed: int) -> Path:
        return self.path / condition / f"seed-{seed}"

    def log_path(self, condition: str, seed: int) -> Path:
        return self.path / "logs" / condition / f"seed-{seed}.log"

    def attempt_path(self, condition: str, seed: int) -> Path:
        return self.path / "logs" / condition / f"seed-{seed}.json"

    # ---- identity -------------------------------------------------------------------------------
    def check(self, sweep: Sweep) -> None:
        """Refuse a DIR that holds something other than this sweep; writes nothing."""
        if not self.path.exists():
            return
        if not self.path.is_dir():
            raise SweepError(f"--out {self.path} is a file; choose a directory")
        if not self.sweep_path.is_file():
            if any(self.path.iterdir()):
                raise SweepError(f"--out {self.path} exists and holds no {SWEEP_FILE}, so it is not a sweep directory; choose another --out")
            return
        fix = (f"rerun with the sweep it was made with (python -m eco.sweep {self.sweep_path} --out {self.path}), "
               "or choose another --out")
        try:
            stored = yaml.safe_load(self.sweep_path.read_text()) or {}
        except yaml.YAMLError:
            raise SweepError(f"{self.sweep_path} cannot be read; move {self.path} away or choose another --out") from None
        if list(stored.get("seeds", [])) != list(sweep.seeds):
            raise SweepError(f"{self.path} holds another sweep (seeds {stored.get('seeds')}, not {list(sweep.seeds)}); {fix}")
        names = list(stored.get("conditions", {}))
        if names != [c.name for c in sweep.conditions]:
            raise SweepError(f"{self.path} holds another sweep (conditions {', '.join(names)}, not "
                             f"{', '.join(c.name for c in sweep.conditions)}); {fix}")
        seed = sweep.seeds[0]
        for condition in sweep.conditions:
            path = self.condition_config(condition.name)
            if not path.is_file():
                continue  # killed while the sweep directory was being written: it is rewritten
            now = normal(condition.resolve(seed), sweep.program)
            try:
                before = normal(merge(yaml.safe_load(path.read_text()) or {}, {"seed": seed}), sweep.program)
            except Exception as err:  # noqa: BLE001 (an unreadable or outdated file, any reason)
                raise SweepError(f"{path} cannot be read as a run config ({str(err).splitlines()[0]}); {fix}") from None
            key = first_difference(before, now)
            if key is not None:
                raise SweepError(
                    f"{self.path} holds another sweep: condition {condition.name}'s config differs at {key} "
                    f"(was {_get(before, key)!r}, now {_get(now, key)!r}: an edited sweep file or base config); {fix}"
                )

    def write(self, sweep: Sweep) -> None:
        """Create DIR and write the resolved sweep and the condition configs that are missing (after ``check``)."""
        self.path.mkdir(parents=True, exist_ok=True)
        header = (f"# The resolved sweep, written by python -m eco.sweep from {sweep.source}.\n"
                  "# Base paths are absolute; rerun it with: python -m eco.sweep THIS_FILE --out THIS_DIRECTORY\n")
        text = header + yaml.safe_dump(sweep.to_dict(), sort_keys=False)
        if not self.sweep_path.is_file() or self.sweep_path.read_text() != text:
            atomic_write_text(self.sweep_path, text)
        for condition in sweep.conditions:
            if self.condition_config(condition.name).is_file():
                continue  # the one its trials started with (``check``: it resolves as this sweep's does)
            text = (f"# Condition {condition.name} of the sweep in {self.path}: {condition.base} with the overrides\n"
                    f"# {json.dumps(condition.overrides)}. Its trials run python -m {PROGRAMS[sweep.program]} --config THIS_FILE --seed K.\n")
            atomic_write_text(self.condition_config(condition.name), text + yaml.safe_dump(condition.data, sort_keys=False))

    # ---- one sweep at a time -----------------------------------------------------------------------
    def lock(self) -> None:
        """Hold DIR/.lock until the process exits; refuse if another sweep holds it."""
        self.path.mkdir(parents=True, exist_ok=True)
        f = open(self.path / LOCK_FILE, "a+")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "?"
            f.close()
            raise SweepError(f"another python -m eco.sweep (pid {holder}) is running into {self.path}; wait for it or stop it") from None
        f.seek(0)
        f.truncate()
        f.write(f"{os.getpid()}\n")
        f.flush()
        self._lock = f

    def write_status(self, trials: list[dict[str, Any]]) -> None:
        atomic_write_json(self.status_path, {"trials": trials})


def _get(data: Any, dotted: str) -> Any:
    node = data
    for part in dotted.replace("[", ".[").split("."):
        if not part:
            continue
        try:
            node = node[int(part[1:-1])] if part.startswith("[") else node[part]
        except (KeyError, IndexError, TypeError):
            return None
    return node
