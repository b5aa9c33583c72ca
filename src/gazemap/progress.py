"""Progress reporting: callbacks for the library, a terminal bar for the CLI."""

from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["ProgressBar"]


class ProgressBar:
    """A one-line bar on a stream: done/total, rate and time left.

    Use it as the ``progress(done, total)`` callback that long library functions take.
    """

    def __init__(self, label: str, unit: str = "frames", stream: TextIO | None = None,
                 min_interval: float = 0.25):
        self.label, self.unit = label, unit
        self.stream = stream if stream is not None else sys.stderr
        self.min_interval = min_interval
        self._start = time.perf_counter()
        self._last = 0.0

    def __call__(self, done: int, total: int) -> None:
        """Report that ``done`` of ``total`` are done: a bar with the rate and the time left,
        redrawn at most every ``min_interval`` seconds and always at the end."""
        now = time.perf_counter()
        if done < total and now - self._last < self.min_interval:
            return
        self._last = now
        elapsed = max(now - self._start, 1e-9)
        rate = done / elapsed
        left = (total - done) / rate if rate > 0 else float("inf")
        width = 24
        filled = int(width * done / total) if total else width
        bar = "#" * filled + "-" * (width - filled)
        eta = f"{left:5.0f} s left" if left != float("inf") else "  ? s left"
        self.stream.write(f"\r{self.label} [{bar}] {done}/{total} {self.unit} "
                          f"{rate:6.1f} {self.unit}/s {eta}")
        if done >= total:
            self.stream.write("\n")
        self.stream.flush()
