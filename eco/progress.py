"""Progress display: a tqdm bar on a terminal, plain log lines otherwise (CI, files, pipes).

One class for every loop that counts items toward a total: ``eco run``'s generations, ``eco
pretrain``'s iterations (``generation_done`` after each: a line each), the VAE trainer's steps
(``advance`` after each, ``status`` at its log rows: off a terminal a line at most every
``line_every_s`` seconds)."""

from __future__ import annotations

import sys
import time


class Progress:
    """Shows the generation (or iteration, step: ``unit``/``label``), its phase and an ETA. ``total``
    items, ``start`` of them done; ``line_every_s`` [s]: off a terminal, ``status`` prints at most one
    line per this many seconds (0: every call)."""

    def __init__(self, total: int, start: int = 0, stream=None, unit: str = "gen", label: str = "generation",
                 first: int = 0, line_every_s: float = 0.0):
        self.stream = stream or sys.stderr
        self.line_every_s, self._last_line = line_every_s, -float("inf")
        # ``first``: the number the first item is shown with (generations from 0, iterations from 1)
        self.unit, self.label, self.first = unit, label, first
        self.total = total
        self.generation = start
        self.started = time.perf_counter()
        self.done_at_start = start
        self.interactive = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._bar = None
        if self.interactive:
            from tqdm import tqdm

            self._bar = tqdm(total=total, initial=start, unit=unit, file=self.stream, dynamic_ncols=True)

    def _eta(self) -> str:
        done = self.generation - self.done_at_start
        if done <= 0:
            return "?"
        per = (time.perf_counter() - self.started) / done
        left = per * (self.total - self.generation)
        return f"{left / 60:.1f} min" if left >= 60 else f"{left:.0f} s"

    def phase(self, name: str) -> None:
        if self._bar is not None:
            self._bar.set_description(f"{self.unit} {self.generation} {name}")
        else:
            print(f"[eco] {self.label} {self.generation}/{self.total}: {name} (eta {self._eta()})", file=self.stream, flush=True)

    def generation_done(self, summary: str) -> None:
        self.generation += 1
        if self._bar is not None:
            self._bar.update(1)
            self._bar.set_postfix_str(summary)
        else:
            print(f"[eco] {self.label} {self.generation - 1 + self.first} done: {summary} (eta {self._eta()})",
                  file=self.stream, flush=True)

    def advance(self, count: int = 1) -> None:
        """``count`` more items done, no line (a loop of many short items: ``status`` reports)."""
        self.generation += count
        if self._bar is not None:
            self._bar.update(count)

    def status(self, summary: str) -> None:
        """The latest numbers: the bar's postfix on a terminal, else a line "[eco] LABEL N/TOTAL:
        SUMMARY (eta ...)" unless one was printed less than ``line_every_s`` ago."""
        if self._bar is not None:
            self._bar.set_postfix_str(summary)
        elif time.perf_counter() - self._last_line >= self.line_every_s:
            self._last_line = time.perf_counter()
            print(f"[eco] {self.label} {self.generation}/{self.total}: {summary} (eta {self._eta()})", file=self.stream,
                  flush=True)

    def set_total(self, total: int) -> None:
        """A new total (the VAE's ``--fit-steps`` chooses its step count after the warm-up)."""
        self.total = total
        if self._bar is not None:
            self._bar.total = total
            self._bar.refresh()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()

