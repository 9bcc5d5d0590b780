"""A progress display on stderr for the engine's events: one updating line on a terminal,
plain lines in a log."""

from __future__ import annotations

import sys
import time
from typing import TextIO

from ..engine.gem import IterationState, Stage


LOG_STEPS = 10  # in a log (not a terminal), a line every tenth of the rounds and iterations


class ProgressBar:
    """`warm_up`: how many of the run's first states are rounds of the 2-hop step alone (named
    apart from the iterations that follow)."""

    def __init__(self, stream: TextIO | None = None, width: int = 24, warm_up: int = 0):
        self.stream = stream or sys.stderr
        self.width = width
        self.warm_up = warm_up
        self.interactive = self.stream.isatty()
        self.first_iteration_at: float | None = None
        self._line_open = False

    def __call__(self, event: Stage | IterationState, extra: str = "") -> None:
        if isinstance(event, Stage):
            self._write(f"[{event.elapsed:6.1f}s] {event.detail}", final=True)
            return
        now = time.perf_counter()
        if event.iteration == 0:
            self.first_iteration_at = now
            self._write(f"[{event.elapsed:6.1f}s] initial map{extra}", final=True)
            return
        done, total = event.iteration, event.n_iterations
        filled = int(self.width * done / max(total, 1))
        bar = "#" * filled + "-" * (self.width - filled)
        per_iteration = (now - self.first_iteration_at) / done if self.first_iteration_at else 0.0
        eta = per_iteration * (total - done)
        warm_up = min(self.warm_up, total)
        if event.after_iterations:
            step = event.after_iterations
        elif done <= warm_up:
            step = f"warm-up round {done}/{warm_up}"
        else:
            step = f"iteration {done - warm_up}/{total - warm_up}"
        line = f"[{event.elapsed:6.1f}s] {step} [{bar}] landmarks {event.n_landmarks}{extra} ETA {eta:4.0f}s"
        # In a log: the last state, and the first to reach each tenth of the run.
        logged = done == total or LOG_STEPS * done // total > LOG_STEPS * (done - 1) // total
        self._write(line, final=done == total or (not self.interactive and logged), shown=self.interactive or logged)

    def _write(self, text: str, final: bool, shown: bool = True) -> None:
        if not shown:
            return
        if self.interactive:
            self.stream.write("\r\x1b[2K" + text + ("\n" if final else ""))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()
