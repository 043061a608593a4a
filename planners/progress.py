"""Progress lines and Ctrl-C handling for the ``planners`` commands.

A command runs its work inside `monitoring`, which makes a `Monitor` current for the
duration. The library reports to the current monitor, if any, through calls that do
nothing without one (library use stays silent and untouched):

- `phase` names what runs now ("building the MILP", ...), `steps` how far a loop of steps
  is ("MPC step 12/1000");
- `watch_highs` wraps one HiGHS solve: HiGHS's MIP callbacks give the incumbent, the dual
  bound, the gap and the node count, and its interrupt callbacks stop the solve once the user
  pressed Ctrl-C (HiGHS then returns ``kInterrupt`` with its incumbent);
- `stop_requested` tells a loop (the MPC's steps, ``compare --all``'s scenarios) to stop.

On a terminal the monitor redraws one status line on stderr (phase, incumbent, bound, gap,
elapsed seconds); otherwise it writes a plain line at each new phase, at the first incumbent
and every `PLAIN_INTERVAL` seconds. Nothing is written in the first `GRACE` seconds, and
nothing goes to stdout, where the results are printed.

The first Ctrl-C (SIGINT) only sets a flag: the command stops at the next check and prints
what it has, with status "interrupted" (exit code 130). A second Ctrl-C raises
`KeyboardInterrupt` as usual (unless HiGHS is running, which the first one already stops).
The signal is also read by a helper thread through `signal.set_wakeup_fd`, so the flag is set
at once even while the main thread is inside HiGHS or a JAX compilation.
"""

from __future__ import annotations

import contextlib
import math
import os
import select
import shutil
import signal
import sys
import threading
import time
from collections.abc import Callable
from collections.abc import Iterator
from typing import TextIO

#: Seconds between two plain progress lines when stderr is not a terminal.
PLAIN_INTERVAL = 5.0
#: Seconds before the first progress output: a quick command (or one that stops at once on bad
#: input, with its one-line message) prints no progress at all.
GRACE = 1.0
#: Seconds between two redraws of the status line on a terminal.
TTY_INTERVAL = 0.25
#: Seconds at least between two redraws prompted by HiGHS's callbacks.
TTY_MIN_REDRAW = 0.1
#: Exit code of a command stopped by Ctrl-C (128 + SIGINT, as shells report it).
EXIT_INTERRUPTED = 130

_CURRENT: list[Monitor] = []


def _fmt(value: float | None) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    return f"{value:.6g}"


class Monitor:
    """What a command is doing, drawn on ``stream`` (see the module docstring).

    Args:
        prog: the command's name, the prefix of every line (``"planners plan"``).
        stream: where to write (default ``sys.stderr``).
        tty: redraw one line with ``\\r`` (True) or write plain lines (False); default: whether
            ``stream`` is a terminal.
        clock: seconds, monotonic (a fake one in tests).
        interval: seconds between two plain lines.
        grace: seconds before anything is written (`GRACE`).
        track_solver: report HiGHS's incumbents and stop its solves on Ctrl-C; False for the
            MPC, whose thousands of short solves are stopped between steps instead.
    """

    def __init__(self, prog: str, *, stream: TextIO | None = None, tty: bool | None = None,
                 clock: Callable[[], float] = time.monotonic, interval: float = PLAIN_INTERVAL,
                 grace: float = GRACE, track_solver: bool = True) -> None:
        self.prog = prog
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)()) if tty is None else tty
        self.clock = clock
        self.interval = float(interval)
        self.grace = float(grace)
        self.track_solver = track_solver
        self.start = clock()
        self.interrupted = threading.Event()
        self.in_solver = False
        self._lock = threading.RLock()
        self._phase = "starting"
        self._bar: tuple[int, int] | None = None
        self._label = ""
        self._mip: dict[str, float] = {}
        self._last_plain: float | None = None
        self._last_draw = -math.inf
        self._width = 0
        self._noticed = False
        self._closed = False

    # -- what the library reports ----------------------------------------------------------

    def phase(self, text: str) -> None:
        """A new phase: clears the solver figures; a plain line at once."""
        with self._lock:
            self._phase = text
            self._bar = None
            self._mip = {}
            self._draw(force=True)

    def steps(self, step: int, total: int, *, dt: float | None = None,
              label: str = "step") -> None:
        """Progress of a loop of ``total`` steps (the MPC): a bar on a terminal."""
        with self._lock:
            first = self._bar is None or label != self._label
            self._label = label
            self._phase = f"{label} {step}/{total}" + (
                "" if dt is None else f" ({step * dt:.1f} s simulated)")
            self._bar = (step, total)
            self._mip = {}
            self._draw(force=first)

    def mip(self, *, incumbent: float | None, bound: float | None, gap: float | None,
            nodes: int | None) -> None:
        """HiGHS's figures (objective sense already the plan's); a plain line at the first
        incumbent."""
        with self._lock:
            first = incumbent is not None and math.isfinite(incumbent) and not math.isfinite(
                self._mip.get("incumbent", math.inf))
            self._mip = {"incumbent": math.inf if incumbent is None else incumbent,
                         "bound": math.nan if bound is None else bound,
                         "gap": math.nan if gap is None else gap,
                         "nodes": -1 if nodes is None else nodes}
            self._draw(force=first)

    # -- drawing ---------------------------------------------------------------------------

    def status_line(self) -> str:
        """The current status: phase, solver figures, elapsed seconds."""
        parts = [self._phase]
        if self._bar is not None and self.tty:
            step, total = self._bar
            width = 24
            done = int(width * step / max(total, 1))
            parts[0] = f"[{'#' * done}{'.' * (width - done)}] " + self._phase
        m = self._mip
        if m:
            parts.append(f"incumbent {_fmt(m['incumbent'])}")
            parts.append(f"bound {_fmt(m['bound'])}")
            gap = m["gap"]
            parts.append("gap -" if not math.isfinite(gap) else f"gap {100 * gap:.3g} %")
            if m["nodes"] >= 0:
                parts.append(f"{int(m['nodes'])} nodes")
        parts.append(f"{self.clock() - self.start:.1f} s")
        if self.interrupted.is_set():
            parts.append("interrupted: stopping (Ctrl-C again to abort)")
        return f"{self.prog}: " + " | ".join(parts)

    def columns(self) -> int:
        """The terminal's width in characters (80 when unknown)."""
        return shutil.get_terminal_size((80, 24)).columns

    def tick(self) -> None:
        """Redraw on a terminal; a plain line when `interval` has passed since the last."""
        with self._lock:
            if self.interrupted.is_set() and not self._noticed:
                self._noticed = True
                self._draw(force=True)
            else:
                self._draw(force=self.tty)

    def _draw(self, *, force: bool = False) -> None:
        if self._closed:
            return
        now = self.clock()
        if now - self.start < self.grace:
            return
        if self.tty:
            if not force and now - self._last_draw < TTY_MIN_REDRAW:
                return
            self._last_draw = now
            # one terminal row: a longer line would wrap, and "\r" redraws only its last row
            line = self.status_line()[: max(self.columns() - 1, 20)]
            pad = max(self._width - len(line), 0)
            self.stream.write("\r" + line + " " * pad)
            self._width = len(line)
        else:
            if not force and self._last_plain is not None and (
                    now - self._last_plain < self.interval):
                return
            self.stream.write(self.status_line() + "\n")
            self._last_plain = now
        self.stream.flush()

    def close(self) -> None:
        """End the status line (kept on a terminal, so the last state stays readable)."""
        with self._lock:
            if self._closed:
                return
            if self.tty and self._width:  # something was drawn
                self._draw(force=True)
                self.stream.write("\n")
                self.stream.flush()
            self._closed = True


def current() -> Monitor | None:
    """The monitor of the running command, or None (library use)."""
    return _CURRENT[-1] if _CURRENT else None


def phase(text: str) -> None:
    """Tell the current monitor, if any, what runs now."""
    monitor = current()
    if monitor is not None:
        monitor.phase(text)


def steps(step: int, total: int, *, label: str = "step", dt: float | None = None) -> None:
    """Tell the current monitor, if any, how far a loop of ``total`` steps is."""
    monitor = current()
    if monitor is not None:
        monitor.steps(step, total, dt=dt, label=label)


def stop_requested() -> bool:
    """Whether the user pressed Ctrl-C during the current command (False without one)."""
    monitor = current()
    return monitor is not None and monitor.interrupted.is_set()


@contextlib.contextmanager
def watch_highs(highs, *, maximise: bool = False) -> Iterator[None]:
    """Report one HiGHS solve of ``highs`` to the current monitor and stop it on Ctrl-C.

    Args:
        highs: the `highspy.Highs` about to ``run``.
        maximise: the model minimises the negated objective (max-rho): show the plan's sense.
    """
    monitor = current()
    if monitor is None or not monitor.track_solver:
        yield
        return
    sign = -1.0 if maximise else 1.0

    def on_mip(event) -> None:
        data = event.data_out
        primal = float(data.mip_primal_bound)
        monitor.mip(incumbent=sign * primal if math.isfinite(primal) else None,
                    bound=sign * float(data.mip_dual_bound), gap=float(data.mip_gap),
                    nodes=int(data.mip_node_count))
        if monitor.interrupted.is_set():
            event.interrupt()

    def on_lp(event) -> None:
        if monitor.interrupted.is_set():
            event.interrupt()

    highs.cbMipInterrupt.subscribe(on_mip)
    highs.cbSimplexInterrupt.subscribe(on_lp)
    highs.cbIpmInterrupt.subscribe(on_lp)
    monitor.in_solver = True
    try:
        yield
    finally:
        monitor.in_solver = False
        highs.cbMipInterrupt.unsubscribe(on_mip)
        highs.cbSimplexInterrupt.unsubscribe(on_lp)
        highs.cbIpmInterrupt.unsubscribe(on_lp)


@contextlib.contextmanager
def monitoring(prog: str, *, track_solver: bool = True, stream: TextIO | None = None,
               handle_sigint: bool = True) -> Iterator[Monitor]:
    """Make a `Monitor` current for a command's work, and catch Ctrl-C (see the module
    docstring). The status line is closed on exit; SIGINT's handler is restored.

    Args:
        prog: the command's name.
        track_solver: see `Monitor`.
        stream: where to write (default stderr).
        handle_sigint: install the Ctrl-C handler (only possible in the main thread).
    """
    monitor = Monitor(prog, stream=stream, track_solver=track_solver)
    handle_sigint = handle_sigint and threading.current_thread() is threading.main_thread()
    old_handler = old_fd = None
    read_fd = write_fd = None
    if handle_sigint:
        presses = [0]

        def on_sigint(signum, frame) -> None:
            presses[0] += 1
            monitor.interrupted.set()
            if presses[0] > 1 and not monitor.in_solver:
                raise KeyboardInterrupt

        read_fd, write_fd = os.pipe()
        os.set_blocking(read_fd, False)
        os.set_blocking(write_fd, False)
        old_handler = signal.signal(signal.SIGINT, on_sigint)
        old_fd = signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)

    wake_r, wake_w = os.pipe()  # written once on exit: the ticker stops at once

    def ticker() -> None:
        period = TTY_INTERVAL if monitor.tty else 1.0
        watched = [wake_r] if read_fd is None else [wake_r, read_fd]
        while True:
            ready, _, _ = select.select(watched, [], [], period)
            if wake_r in ready:
                return
            if read_fd in ready:
                with contextlib.suppress(OSError):
                    if os.read(read_fd, 64):
                        monitor.interrupted.set()
            monitor.tick()

    thread = threading.Thread(target=ticker, name="planners-progress", daemon=True)
    _CURRENT.append(monitor)
    thread.start()
    try:
        yield monitor
    finally:
        os.write(wake_w, b"x")
        thread.join()
        os.close(wake_r)
        os.close(wake_w)
        _CURRENT.remove(monitor)
        monitor.close()
        if handle_sigint:
            signal.set_wakeup_fd(old_fd)
            signal.signal(signal.SIGINT, old_handler)
            os.close(read_fd)
            os.close(write_fd)
