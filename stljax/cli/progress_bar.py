"""The one-line progress bar of ``stljax verify`` on a terminal (stderr): trajectories done of
all, or tasks done of all with the trajectories so far. Light: no JAX, no NumPy."""

from __future__ import annotations

import time
from typing import TextIO


class ProgressBar:
    """A progress line redrawn at most ten times a second, and on the last update."""

    def __init__(self, stream: TextIO, prog: str, width: int = 30) -> None:
        self.stream, self.prog, self.width = stream, prog, width
        self.start = time.perf_counter()
        self.last = 0.0
        self.drawn = False

    def update(self, done: int, total: int) -> None:
        """``done`` of ``total`` trajectories."""
        self._draw(done, total, lambda fraction, rate: (
            f"{100 * fraction:5.1f}% {done}/{total} trajectories ({rate(done):,.0f}/s)"))

    def tasks(self, trajectories: int, done: int, total: int) -> None:
        """``done`` of ``total`` tasks, ``trajectories`` verified so far."""
        self._draw(done, total, lambda fraction, rate: (
            f"{done}/{total} tasks, {trajectories:,} trajectories ({rate(trajectories):,.0f}/s)"))

    def _draw(self, done: int, total: int, text) -> None:
        now = time.perf_counter()
        if done < total and now - self.last < 0.1:
            return
        self.last = now
        fraction = done / total if total else 1.0
        filled = int(round(fraction * self.width))
        elapsed = max(now - self.start, 1e-9)
        self.stream.write(f"\r{self.prog} [{'#' * filled}{'.' * (self.width - filled)}] "
                          + text(fraction, lambda count: count / elapsed))
        self.stream.flush()
        self.drawn = True

    def close(self) -> None:
        if self.drawn:
            self.stream.write("\n")
            self.stream.flush()
            self.drawn = False
