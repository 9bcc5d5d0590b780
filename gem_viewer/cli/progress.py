"""A progress display on stderr for the engine's events: one updating line on a terminal,
plain lines in a log."""

from __future__ import annotations

import sys
import time
from typing import TextIO

from ..engine.gem import IterationState, StageEvent


class ProgressBar:
    def __init__(self, stream: TextIO | None = None, width: int = 24):
        self.stream = stream or sys.stderr
        self.width = width
        self.interactive = self.stream.isatty()
        self.first_iteration_at: float | None = None
        self._line_open = False

    def __call__(self, event: StageEvent | IterationState, extra: str = "") -> None:
        if isinstance(event, StageEvent):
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
        line = (f"[{event.elapsed:6.1f}s] iteration {done}/{total} [{bar}] "
                f"landmarks {event.n_landmarks}{extra} ETA {eta:4.0f}s")
        self._write(line, final=done == total or not self.interactive)

    def _write(self, text: str, final: bool) -> None:
        if self.interactive:
            self.stream.write("\r\x1b[2K" + text + ("\n" if final else ""))
        elif final:
            self.stream.write(text + "\n")
        self.stream.flush()
