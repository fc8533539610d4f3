"""Progress display: a tqdm bar on a terminal, plain log lines otherwise (CI, files, pipes)."""

from __future__ import annotations

import sys
import time


class Progress:
    """Shows the generation (or iteration: ``unit``/``label``), its phase and an ETA."""

    def __init__(self, total: int, start: int = 0, stream=None, unit: str = "gen", label: str = "generation",
                 first: int = 0):
        self.stream = stream or sys.stderr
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
            print(f"[eco] {self.label} {self.generation - 1 + self.first} done: {summary} (eta {self._eta()})", file=self.stream, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def quiet_warp() -> None:
    """Keep Warp to warnings: it logs a line per kernel module it loads, which drowns the progress."""
    import warp

    warp.config.quiet = True
    warp.config.log_level = warp.LOG_WARNING
