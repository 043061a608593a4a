"""The machinery of ``stljax monitor``: standard input as lines that arrive, the columns of its
CSV header, one `stljax.Monitor` per stream, and the verdict lines printed as they are final.

Rows that have already arrived together go to each stream's monitor in one call, and their
verdicts are printed in the order in which a row-by-row run would print them: a verdict at step
``s`` becomes final with the stream's sample ``s + horizon``, and is printed when the line of
that sample is read. Light at import: NumPy and stljax are imported when a session starts.
"""

from __future__ import annotations

import argparse
import codecs
import csv
import io
import math
from collections import deque
from dataclasses import dataclass
from decimal import Decimal
from typing import TextIO

from stljax.cli.arguments import UsageError
from stljax.cli.arguments import looks_like_path

PROG = "stljax monitor"
ID_COLUMNS = ("id", "trajectory")  # as stljax.verification.trajectory_files.ID_COLUMNS
TIME_COLUMNS = ("time", "t")  # as stljax.verification.trajectory_files.TIME_COLUMNS
_READ = 1 << 16  # bytes asked of standard input at a time (it returns what has arrived)
_BATCH = 4096  # rows at most per call of the monitors
_STREAMS_LISTED = 20  # per-stream summary lines at most


# ---------------------------------------------------------------------------------------------
# Input


class LineSource:
    """The lines of a stream, each as soon as it has arrived; `ready` says whether the next one
    has arrived too. Binary streams (standard input's buffer) are decoded as UTF-8, with or
    without a byte-order mark, one line at a time (a bad byte is an error at its line)."""

    def __init__(self, stream) -> None:
        self.stream = stream
        self.binary = hasattr(stream, "read1")
        # a StringIO holds everything at once; another text stream is read line by line
        self.chunked = self.binary or isinstance(stream, io.StringIO)
        self.decoder = codecs.getincrementaldecoder("utf-8-sig")() if self.binary else None
        self.lines: deque = deque()
        self.tail = b"" if self.binary else ""
        self.eof = False

    @property
    def ready(self) -> bool:
        return bool(self.lines)

    def readline(self) -> str:
        """The next line with its end, ``""`` at the end of the stream."""
        while not self.lines and not self.eof:
            self._fill()
        if not self.lines:
            return ""
        line = self.lines.popleft()
        return self.decoder.decode(line, final=self.eof and not self.lines) if self.binary \
            else line

    def _fill(self) -> None:
        if not self.chunked:
            line = self.stream.readline()
            if line:
                self.lines.append(line)
            else:
                self.eof = True
            return
        data = self.stream.read1(_READ) if self.binary else self.stream.read(_READ)
        if not data:
            self.eof = True
            if self.tail:
                self.lines.append(self.tail)
                self.tail = self.tail[:0]
            return
        newline = b"\n" if self.binary else "\n"
        parts = (self.tail + data).split(newline)
        self.tail = parts.pop()
        self.lines.extend(part + newline for part in parts)


def read_row(reader) -> list[str] | None:
    """The next row of ``reader``, None at the end; bad bytes or CSV are `UsageError`."""
    try:
        return next(reader, None)
    except UnicodeDecodeError as exc:
        raise UsageError(f"line {reader.line_num + 1}: not UTF-8 text ({exc.reason})") from None
    except csv.Error as exc:
        raise UsageError(f"line {reader.line_num}: malformed CSV ({exc})") from None


def data_rows(reader):
    """The data rows of ``reader``, blank lines skipped (as ``stljax verify`` does)."""
    while (fields := read_row(reader)) is not None:
        if fields and any(f.strip() for f in fields):
            yield fields


# ---------------------------------------------------------------------------------------------
# The specification


@dataclass(frozen=True)
class Spec:
    """The parsed specification and what every stream's monitor is made with."""

    formula: object
    signals: tuple[str, ...]
    labels: tuple[str, ...]  # text of each critical predicate
    horizon: int
    dt: float | None
    options: dict

    @classmethod
    def build(cls, text: str, args: argparse.Namespace, signals, regions,
              from_file: bool) -> Spec:
        from stljax.errors import FormulaError
        from stljax.errors import ParseError
        from stljax.errors import RegionError
        from stljax.language.parser import parse
        from stljax.monitoring import Monitor

        signals = tuple(signals)
        try:
            formula = parse(text, signals=signals, regions=regions, dt=args.dt)
        except ParseError as exc:
            if not from_file and looks_like_path(args.spec):
                raise UsageError(f"no such spec file: {args.spec}") from None
            raise UsageError(f"cannot parse the specification: {exc}") from None
        except (FormulaError, RegionError, ValueError, TypeError) as exc:
            raise UsageError(f"bad specification: {exc}") from None
        options = dict(dt=args.dt, until=args.until, dtype=args.dtype,
                       explain=not args.no_diagnostics)
        try:
            monitor = Monitor(formula, **options)
        except (FormulaError, ValueError) as exc:  # an unbounded future operator
            raise UsageError(f"cannot monitor the specification: {exc}") from None
        labels = tuple(monitor.label(k, signals) for k in range(len(monitor.critical_predicates)))
        return cls(formula, signals, labels, monitor.horizon, args.dt, options)

    def monitor(self):
        from stljax.monitoring import Monitor

        return Monitor(self.formula, **self.options)

    def describe(self) -> str:
        steps = f"horizon {self.horizon} step{'' if self.horizon == 1 else 's'}"
        if self.dt is None:
            return f"{steps}: a verdict is final {self.horizon} samples after its own"
        seconds = _show_float(float(f"{self.horizon * self.dt:.12g}"))
        return f"{steps} = {seconds} s: a verdict is final {seconds} s after its sample"


# ---------------------------------------------------------------------------------------------
# Columns


@dataclass(frozen=True)
class Columns:
    """Where the channels, the time stamps and the stream id are in the CSV header."""

    header: list[str]
    stream: int | None  # index in the header, or None (one stream)
    time: int | None  # or None (no time stamps)
    channels: list[int]

    @property
    def signals(self) -> tuple[str, ...]:
        return tuple(self.header[c] for c in self.channels)

    @classmethod
    def find(cls, header: list[str], args: argparse.Namespace) -> Columns:
        """The columns by name, as ``stljax verify`` finds them in a CSV file."""
        if all(_is_number(h) for h in header if h):
            raise UsageError("line 1: the first line must be a header naming the columns (e.g. "
                             "time,x,y), got numbers")
        for k, name in enumerate(header):
            if not name:
                raise UsageError(f"line 1: column {k + 1} of the header has no name")
        twice = sorted({n for n in header if header.count(n) > 1})
        if twice:
            raise UsageError(f"line 1: columns named more than once: {', '.join(twice)}")
        wanted = set(args.signals or ())
        listed = ", ".join(header)

        def find(given: str | None, known: tuple[str, ...], what: str) -> int | None:
            if given is not None:
                if given not in header:
                    raise UsageError(f"line 1: no {what} column {given!r} (columns: {listed})")
                return header.index(given)
            found = [k for k, h in enumerate(header) if h.lower() in known and h not in wanted]
            if len(found) > 1:
                both = " and ".join(repr(header[k]) for k in found)
                raise UsageError(f"line 1: columns {both} could both be the {what} column; "
                                 f"name the one to use (--{what}-column)")
            return found[0] if found else None

        stream = find(args.stream_column, ID_COLUMNS, "stream")
        time = find(args.time_column, TIME_COLUMNS, "time")
        if stream is not None and stream == time:
            raise UsageError(f"line 1: the stream and time columns are the same column "
                             f"{header[stream]!r}")
        special = {stream, time} - {None}
        others = [k for k in range(len(header)) if k not in special]
        if args.signals is None:
            if not others:
                raise UsageError(f"line 1: no channel column: the header names only the stream "
                                 f"and time columns ({listed})")
            return cls(header, stream, time, others)
        channels = []
        for name in args.signals:
            if name in header and header.index(name) in special:
                what = "stream" if header.index(name) == stream else "time"
                raise UsageError(f"line 1: column {name!r} of --signals is the {what} column "
                                 f"(--{what}-column)")
            if name not in header:
                have = ", ".join(header[k] for k in others) or "none"
                raise UsageError(f"line 1: no column {name!r} for --signals (channel columns: "
                                 f"{have})")
            channels.append(header.index(name))
        return cls(header, stream, time, channels)

    def describe(self) -> str:
        parts = [f"channels {', '.join(self.signals)}"]
        if self.time is not None:
            parts.append(f"time column {self.header[self.time]!r}")
        if self.stream is not None:
            parts.append(f"stream column {self.header[self.stream]!r}")
        return "; ".join(parts)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


# ---------------------------------------------------------------------------------------------
# Streams


class _Stream:
    """One stream's monitor and counts."""

    def __init__(self, key: str | None, monitor, order: int) -> None:
        self.key = key
        self.monitor = monitor
        self.order = order  # of first sight
        self.samples = 0
        self.counts = [0, 0, 0, 0]  # per Status value
        self.last_stamp: float | None = None
        self.decimals: int | None = None  # of the printed times, fixed at the first sample

    def clock(self) -> int:
        """Decimals of the printed times: enough for dt and the start time (at most 12)."""
        if self.decimals is None:
            monitor = self.monitor
            self.decimals = max(_decimals(monitor.dt or 0.0),
                                _decimals(monitor.start_time or 0.0))
        return self.decimals


@dataclass(frozen=True)
class _Final:
    """Verdicts that one call of a stream's monitor made final, ready to print."""

    stream: _Stream
    steps: list[int]
    robustness: object  # (m,) array, + 0.0
    status: object  # (m,) Status values
    critical_steps: object  # (m,) or None
    critical_predicates: object


class Session:
    """The streams of one run: takes rows, feeds them to the monitors, prints the verdicts and
    counts them."""

    def __init__(self, spec: Spec, columns: Columns, out: Output,
                 args: argparse.Namespace) -> None:
        import numpy as np

        self.np = np
        self.spec = spec
        self.columns = columns
        self.out = out
        self.violations_only = args.violations
        self.fail_fast = args.fail_fast
        self.dtype = np.dtype(args.dtype)
        self.streams: dict[str | None, _Stream] = {}
        self.pending: list[tuple[_Stream, list[float], float | None, int]] = []
        self.failed = False

    # -- rows in ---------------------------------------------------------------------------

    def take(self, fields: list[str], line: int) -> None:
        """Parse one data row (input line ``line``) and keep it for `flush`."""
        columns = self.columns
        header = columns.header
        if len(fields) != len(header):
            raise UsageError(f"line {line}: expected {len(header)} fields like the header, got "
                             f"{len(fields)}")
        key = None
        if columns.stream is not None:
            key = fields[columns.stream].strip()
            if not key:
                raise UsageError(f"line {line}, column {header[columns.stream]!r}: empty "
                                 "stream id")
        stamp = None
        if columns.time is not None:
            stamp = _cell(fields, columns.time, header, line, missing_ok=False)
        sample = [_cell(fields, c, header, line, missing_ok=True) for c in columns.channels]
        stream = self.streams.get(key)
        if stream is None:
            stream = self.streams[key] = _Stream(key, self.spec.monitor(), len(self.streams))
        self.pending.append((stream, sample, stamp, line))

    @property
    def full(self) -> bool:
        return len(self.pending) >= _BATCH

    def flush(self) -> bool:
        """Feed the kept rows to their monitors and print what became final, as a row-by-row
        run would; True when --fail-fast stops. A refused time stamp is `UsageError` after the
        verdicts final before its line."""
        pending, self.pending = self.pending, []
        if not pending:
            return False
        groups: dict[int, list] = {}
        for row in pending:
            groups.setdefault(row[0].order, []).append(row)
        events = []  # (line that makes it final, stream order, step, _Final, index)
        bad_line, bad_message = math.inf, None
        for rows in groups.values():
            calls, refused = self._feed(rows)
            for final, lines, first in calls:
                for j, step in enumerate(final.steps):
                    k = min(max(step + self.spec.horizon - first, 0), len(lines) - 1)
                    events.append((lines[k], final.stream.order, step, final, j))
            if refused is not None and refused[0] < bad_line:
                bad_line, bad_message = refused
        events.sort(key=lambda e: e[:3])
        stop_line = None
        for line, _, _, final, j in events:
            if line >= bad_line:
                break
            if self._print(final, j):
                stop_line = line
                break
        self.out.flush()
        last = stop_line if stop_line is not None else bad_line
        for stream, _, stamp, line in pending:  # the rows a row-by-row run would have taken
            if line < last or line == stop_line:
                stream.samples += 1
                stream.last_stamp = stamp
        if stop_line is not None:
            return True
        if bad_message is not None:
            raise UsageError(bad_message)
        return False

    def _feed(self, rows: list) -> tuple[list, tuple[int, str] | None]:
        """One stream's rows to its monitor in one call (row by row up to a refused time
        stamp); the calls' `_Final`, lines and first sample, and (line, message) of a refusal."""
        from stljax.errors import SignalError

        stream = rows[0][0]
        monitor = stream.monitor
        first = monitor.samples_seen
        chunk = self.np.array([r[1] for r in rows], dtype=self.dtype)
        stamps = None if rows[0][2] is None else [r[2] for r in rows]
        lines = [r[3] for r in rows]
        try:
            return [(self._final(stream, monitor.update(chunk, times=stamps)), lines, first)], None
        except SignalError:  # a time stamp off the grid: the monitor took none of the chunk
            pass
        calls = []
        for k in range(len(rows)):
            try:
                done = monitor.update(chunk[k], times=[stamps[k]])
            except SignalError:
                previous = stamps[k - 1] if k else stream.last_stamp
                message = self._bad_stamp(stream, stamps[k], lines[k], first + k, previous)
                return calls, (lines[k], message)
            calls.append((self._final(stream, done), lines[k:k + 1], first + k))
        raise AssertionError("the chunk was refused but every sample of it was taken")

    def finish(self) -> bool:
        """End of input: every stream's remaining verdicts; True when --fail-fast stopped."""
        if self.flush():
            return True
        for stream in self.streams.values():
            final = self._final(stream, stream.monitor.finish())
            for j in range(len(final.steps)):
                if self._print(final, j):
                    self.out.flush()
                    return True
            self.out.flush()
        return False

    # -- verdicts out ------------------------------------------------------------------------

    def _final(self, stream: _Stream, done) -> _Final:
        np = self.np
        rho = np.asarray(done.robustness) + 0.0  # + 0.0: -0.0 (a negated 0) is printed as 0
        status = np.where(np.isnan(rho), 3, np.where(rho > 0, 0, np.where(rho < 0, 2, 1)))
        return _Final(stream, done.steps.tolist(), rho, status, done.critical_steps,
                      done.critical_predicates)

    def _print(self, final: _Final, j: int) -> bool:
        """Count verdict ``j`` of ``final`` and print it (with --violations: only a failed
        one); True when --fail-fast stops here."""
        stream = final.stream
        code = int(final.status[j])
        stream.counts[code] += 1
        if code == 0 and self.violations_only:
            return False
        critical = "", ""
        steps = final.critical_steps
        if steps is not None and steps[j] >= 0:
            critical = (self._time(stream, int(steps[j])),
                        self.spec.labels[int(final.critical_predicates[j])])
        rho = final.robustness
        self.out.verdict(stream.key, self._time(stream, final.steps[j]),
                         _show_robustness(float(rho[j]), rho.dtype == self.np.float32), code,
                         *critical)
        if code == 0:
            return False
        self.failed = True
        return self.fail_fast

    def _bad_stamp(self, stream: _Stream, stamp: float, line: int, index: int,
                   previous: float | None) -> str:
        """What is wrong with a time stamp the monitor refused, in the printed time format."""
        where = f"line {line}" + ("" if stream.key is None else f", stream {stream.key!r}")
        where += f", column {self.columns.header[self.columns.time]!r}"
        what = f"sample {index}: time stamp {_show_float(stamp)} s"
        if previous is not None and not stamp > previous:
            return f"{where}: {what} is not after the previous one ({_show_float(previous)} s)"
        expected = self._time(stream, index)
        return f"{where}: {what}, expected {expected} s (dt = {_show_float(self.spec.dt)} s)"

    @staticmethod
    def _time(stream: _Stream, step: int) -> str:
        monitor = stream.monitor
        if monitor.dt is None:
            return str(step)
        seconds = (monitor.start_time or 0.0) + step * monitor.dt
        return _show_float(float(f"{seconds:.{stream.clock()}f}"))

    def summary(self, stderr: TextIO, note: str | None = None) -> None:
        """The counts on stderr: in all, and per stream when there are several."""
        streams = list(self.streams.values())
        total = _Stream(None, None, -1)
        for s in streams:
            total.samples += s.samples
            total.counts = [a + b for a, b in zip(total.counts, s.counts, strict=True)]
        head = f"{len(streams)} streams, " if len(streams) > 1 else ""
        print(f"{PROG}: {head}{_counts(total)}" + (f" ({note})" if note else ""), file=stderr)
        if len(streams) <= 1:
            return
        listed = streams
        if len(streams) > _STREAMS_LISTED:  # many: those with a failed verdict
            listed = [s for s in streams if s.counts[0] < sum(s.counts)]
        for s in listed[:_STREAMS_LISTED]:
            print(f"  {s.key}: {_counts(s)}", file=stderr)
        if len(listed) > _STREAMS_LISTED:
            print(f"  ... and {len(listed) - _STREAMS_LISTED} more streams with a verdict that "
                  "is not satisfied", file=stderr)


def _counts(stream: _Stream) -> str:
    c = stream.counts
    return (f"{stream.samples} samples, {sum(c)} verdicts: {c[0]} satisfied, {c[2]} violated, "
            f"{c[1]} on the boundary, {c[3]} invalid")


def _cell(fields: list[str], column: int, header: list[str], line: int, *,
          missing_ok: bool) -> float:
    text = fields[column].strip()
    if not text:
        if missing_ok:
            return math.nan
        raise UsageError(f"line {line}, column {header[column]!r}: empty cell")
    try:
        value = float(text)
    except ValueError:
        raise UsageError(f"line {line}, column {header[column]!r}: not a number: "
                         f"{text!r}") from None
    if not missing_ok and not math.isfinite(value):
        raise UsageError(f"line {line}, column {header[column]!r}: time must be finite, got "
                         f"{text!r}")
    return value


# ---------------------------------------------------------------------------------------------
# Output

_VERDICTS = ("satisfied", "boundary", "violated", "invalid")  # by stljax.Status value


class Output:
    """Verdict lines on stdout, in csv or text."""

    def __init__(self, stdout: TextIO, kind: str, *, stream: bool, dt: float | None) -> None:
        self.stdout = stdout
        self.kind = kind
        self.stream = stream
        self.seconds = dt is not None
        if kind == "csv":
            self.writer = csv.writer(stdout, lineterminator="\n")
            time, critical = ("time", "critical_time") if self.seconds else ("step",
                                                                             "critical_step")
            self.writer.writerow((["stream"] if stream else [])
                                 + [time, "robustness", "verdict", critical,
                                    "critical_predicate"])
            self.flush()

    def verdict(self, key: str | None, time: str, robustness: str, code: int,
                critical_time: str = "", critical_predicate: str = "") -> None:
        verdict = _VERDICTS[code]
        if self.kind == "csv":
            self.writer.writerow(([key] if self.stream else [])
                                 + [time, robustness, verdict, critical_time,
                                    critical_predicate])
            return
        unit = (lambda t: f"t={t} s") if self.seconds else (lambda t: f"step {t}")
        line = f"{unit(time)}  {verdict:<9}  robustness {robustness}"
        if critical_predicate:
            line += f"  critical {critical_predicate} at {unit(critical_time)}"
        self.stdout.write((f"{key}  " if self.stream else "") + line + "\n")

    def flush(self) -> None:
        self.stdout.flush()


def _show_robustness(value: float, single: bool) -> str:
    """The shortest decimal that reads back as ``value`` in its dtype (verify's rule)."""
    import numpy as np

    if math.isnan(value):
        return "nan"
    if single:
        return str(np.float32(value))
    return _show_float(value)


def _show_float(value: float) -> str:
    return repr(float(value)) if math.isfinite(value) else ("inf" if value > 0 else "-inf")


def _decimals(value: float) -> int:
    """Decimals after the point of the shortest repr of ``value`` (at most 12)."""
    exponent = Decimal(repr(float(value))).as_tuple().exponent
    return min(max(-int(exponent), 0), 12) if isinstance(exponent, int) else 0
