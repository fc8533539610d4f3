"""The sweep's status table: a live rich table on a terminal, event lines and plain tables otherwise."""

from __future__ import annotations

import sys
import time
from typing import TextIO

from eco.sweep.trials import Trial


def _seconds(trial: Trial) -> str:
    if trial.started is None:
        return ""
    s = (trial.ended or time.time()) - trial.started
    return f"{s / 60:.1f} min" if s >= 120 else f"{s:.0f} s"


def _best(trial: Trial) -> str:
    return "" if trial.best_fitness is None else f"{trial.best_fitness:.4f}"


COLUMNS = ("trial", "state", "gen", "best [m]", "time", "note")


def rows(trials: list[Trial]) -> list[tuple[str, ...]]:
    return [(t.name, t.state, f"{t.generation}/{t.generations}", _best(t), _seconds(t), t.note) for t in trials]


def plain_table(trials: list[Trial]) -> str:
    """The table as aligned text (the note column unpadded, last)."""
    body = rows(trials)
    widths = [max(len(c), *(len(r[i]) for r in body)) for i, c in enumerate(COLUMNS[:-1])]
    line = lambda cells: "  ".join(c.ljust(w) if i != 3 else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths)))  # noqa: E731
    return "\n".join([line(COLUMNS[:-1]) + "  " + COLUMNS[-1]] + [line(r[:-1]) + "  " + r[-1] for r in body]).rstrip()


def summary(trials: list[Trial]) -> str:
    counts = {s: sum(t.state == s for t in trials) for s in ("finished", "failed", "pending", "running", "resumed")}
    how = [f"{n} {what}" for what, n in (
        ("skipped as finished before", sum(t.action == "skip" for t in trials)),
        ("resumed", sum(t.action == "resume" and t.state == "finished" for t in trials)),
        ("restarted", sum(t.action == "restart" and t.state == "finished" for t in trials)),
    ) if n]
    parts = [f"{counts['finished']} finished" + (f" ({', '.join(how)})" if how else "")]
    if counts["failed"]:
        parts.append(f"{counts['failed']} failed")
    left = counts["pending"] + counts["running"] + counts["resumed"]
    if left:
        parts.append(f"{left} not done")
    lines = [f"{len(trials)} trials: " + ", ".join(parts)]
    for t in trials:
        if t.state == "failed":
            lines.append(f"failed: {t.name}: {t.note}")
    return "\n".join(lines)


class StatusView:
    """Shows the trials: a rich Live table when ``stream`` is a terminal (and rich is there), else lines."""

    def __init__(self, trials: list[Trial], stream: TextIO | None = None):
        self.trials = trials
        self.stream = stream or sys.stdout
        self._live = None
        if hasattr(self.stream, "isatty") and self.stream.isatty():
            try:
                from rich.console import Console
                from rich.live import Live
            except ImportError:
                pass
            else:
                self._live = Live(self._rich(), console=Console(file=self.stream), refresh_per_second=1, transient=False)
                self._live.start()
        if self._live is None:
            print(plain_table(trials), file=self.stream, flush=True)

    def _rich(self):
        from rich.table import Table

        colour = {"pending": "dim", "running": "cyan", "resumed": "cyan", "finished": "green", "failed": "red"}
        table = Table(*COLUMNS, title="eco.sweep", title_justify="left")
        for trial, row in zip(self.trials, rows(self.trials)):
            table.add_row(row[0], f"[{colour[trial.state]}]{row[1]}[/]", *row[2:])
        return table

    def event(self, trial: Trial, text: str) -> None:
        """A trial changed state; a line in plain mode (the live table shows it anyway)."""
        if self._live is None:
            print(f"[eco.sweep] {trial.name}: {text}", file=self.stream, flush=True)

    def refresh(self) -> None:
        if self._live is not None:
            self._live.update(self._rich())

    def close(self) -> None:
        if self._live is not None:
            self._live.update(self._rich())
            self._live.stop()
        else:
            print(plain_table(self.trials), file=self.stream, flush=True)
        print(summary(self.trials), file=self.stream, flush=True)
