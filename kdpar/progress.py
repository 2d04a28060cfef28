"""The one progress helper: a bar with ETA on a terminal, silent otherwise."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class ProgressBar:
    """``update(samples_done, samples_total, tasks_done, tasks_total)`` redraws one line on
    ``stream`` when it is a terminal (at most every 0.1 s); otherwise it draws nothing."""

    def __init__(self, stream: TextIO | None = None, enabled: bool | None = None):
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.t0 = time.perf_counter()
        self._last = 0.0

    def update(self, done: int, total: int, tasks_done: int, tasks: int) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self._last < 0.1 and tasks_done < tasks:
            return
        self._last = now
        frac = done / total if total else 1.0
        elapsed = now - self.t0
        eta = elapsed * (1 - frac) / frac if frac > 0 else float("nan")
        width = 30
        bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
        self.stream.write(f"\r[{bar}] {frac:6.1%}  {done}/{total} samples  "
                          f"{tasks_done}/{tasks} tasks  ETA {eta:5.1f}s ")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()
