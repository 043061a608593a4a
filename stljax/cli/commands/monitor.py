"""``stljax monitor``: verdicts of a CSV stream on standard input, each as soon as it is final.

    stljax monitor SPEC [--signals v,brake] [--dt 0.1] [--regions regions.toml]
                   [--stream-column NAME] [--time-column NAME] [--violations] [--fail-fast]
                   [--format csv|text] [--until inclusive|strict] [--dtype float32|float64]
                   [--no-diagnostics]

SPEC is the specification text or a file holding it; its future-time operators must be
bounded. Standard input is read line by line: a header naming the columns, then one sample per
line. Columns are found by name as ``stljax verify`` finds them in a CSV file: the channels
named by ``--signals`` (default: every other column), the time in seconds (``time`` or ``t``,
or ``--time-column``; it needs ``--dt`` and is checked against it) and the stream id (``id`` or
``trajectory``, or ``--stream-column``: one monitor per id, each with its own clock). Each
verdict is printed and flushed as soon as the samples it depends on have arrived; at the end
of the input the remaining ones are printed with every window clipped at the last sample (the
offline ``robustness_trace(..., truncate=True)``). A summary goes to stderr.

Exit codes: 0 every verdict is satisfied (robustness > 0), 1 some verdict is violated, on the
boundary or NaN (invalid), 2 bad usage or bad input (one line on stderr naming the input line),
130 interrupted, 141 standard output closed (``| head``).
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import os
import sys
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path
from typing import TextIO

from stljax.cli.arguments import UsageError
from stljax.cli.arguments import is_file
from stljax.cli.arguments import looks_like_path
from stljax.cli.arguments import names
from stljax.cli.arguments import positive_float
from stljax.cli.arguments import spec_text

NAME = "monitor"
HELP = "monitor a CSV stream on stdin against an STL specification, verdicts as they are final"

_PROG = "stljax monitor"
_ID_COLUMNS = ("id", "trajectory")  # stljax.verification.trajectory_files.ID_COLUMNS
_TIME_COLUMNS = ("time", "t")  # stljax.verification.trajectory_files.TIME_COLUMNS
_STREAMS_LISTED = 20  # per-stream summary lines at most
_BROKEN_PIPE = 141  # 128 + SIGPIPE: what a shell reports for a reader that went away

_EPILOG = """\
input: a header line naming the columns, then one sample per line (comma-separated). An empty
  cell or 'nan' in a channel is a NaN sample; blank lines are skipped. Reading stops at the
  first bad line (wrong field count, a cell that is not a number, a wrong time stamp): exit 2.

output (stdout, one line per verdict, flushed as it is printed):
  csv:  [stream,]time,robustness,verdict,critical_time,critical_predicate
        (without --dt: step and critical_step instead of time and critical_time)
  text: [STREAM  ]t=TIME s  VERDICT  robustness RHO  critical PREDICATE at t=TIME s
  time is the sample's time stamp in seconds; robustness the shortest decimal that reads back
  as the computed value; verdict satisfied (> 0), boundary (0), violated (< 0) or invalid
  (NaN); critical_predicate the predicate whose sample at critical_time decided the value.

exit codes: 0 every verdict is satisfied, 1 some verdict is violated, on the boundary or
  invalid, 2 bad usage or bad input, 130 interrupted (Ctrl-C), 141 stdout closed (| head).

example (two vehicles; never above 30 m/s, below 5 m/s within 3 s of a hard brake):
  python examples/monitor_stream.py --print | stljax monitor \\
      "v <= 30 & (brake >= 0.5 -> F[0,3] v <= 5)" --signals v,brake --dt 0.1 \\
      --stream-column vehicle --violations
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = _EPILOG
    parser.add_argument("spec", metavar="SPEC",
                        help="specification text, or a file holding it (future-time operators "
                             "bounded)")
    parser.add_argument("--signals", type=names, default=None, metavar="NAMES",
                        help="comma-separated channel columns, in channel order, e.g. v,brake "
                             "(other columns are ignored; default: every column but the stream "
                             "and time columns)")
    parser.add_argument("--dt", type=positive_float, default=None, metavar="SECONDS",
                        help="sampling period: interval bounds of SPEC are then in seconds, "
                             "times are printed in seconds and time stamps are checked "
                             "(default: steps)")
    parser.add_argument("--regions", type=Path, default=None, metavar="TOML",
                        help="regions file: [regions.NAME] tables with lower/upper or xs/ys")
    parser.add_argument("--stream-column", default=None, metavar="NAME",
                        help="the stream id column: one monitor per id (default: a column "
                             "named 'id' or 'trajectory', else one stream)")
    parser.add_argument("--time-column", default=None, metavar="NAME",
                        help="the time stamp column, seconds, checked against --dt (default: "
                             "a column named 'time' or 't')")
    parser.add_argument("--violations", action="store_true",
                        help="print only the verdicts that are not satisfied")
    parser.add_argument("--fail-fast", action="store_true",
                        help="stop at the first verdict that is not satisfied (exit 1)")
    parser.add_argument("--format", choices=("csv", "text"), default="csv",
                        help="csv: a header line, then comma-separated fields; text: one "
                             "readable line per verdict (default: csv)")
    parser.add_argument("--until", choices=("inclusive", "strict"), default="inclusive",
                        help="convention of until and since: inclusive (default) or strict "
                             "(rtamt)")
    parser.add_argument("--dtype", choices=("float32", "float64"), default="float64",
                        help="compute in this dtype (default: float64, as CSV text is read)")
    parser.add_argument("--no-diagnostics", action="store_true",
                        help="leave the critical time and predicate empty (faster)")


def run(args: argparse.Namespace) -> int:
    """Run the command on the process's standard input; returns the exit code."""
    stdin = sys.stdin
    wrapped = None
    if hasattr(stdin, "buffer"):  # decode the bytes ourselves: UTF-8 (with or without BOM)
        wrapped = stdin = io.TextIOWrapper(sys.stdin.buffer, encoding="utf-8-sig", newline="")
    try:
        return _run(args, stdin=stdin, stdout=sys.stdout, stderr=sys.stderr)
    except UsageError as exc:
        print(f"{_PROG}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        _silence_stdout()
        return _BROKEN_PIPE
    finally:
        if wrapped is not None:
            wrapped.detach()  # sys.stdin keeps its buffer


def _silence_stdout() -> None:
    """After the reader of stdout went away: send what is left in the buffer to /dev/null, so
    that Python's flush at exit does not fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, AttributeError, ValueError, io.UnsupportedOperation):
        pass


def _run(args: argparse.Namespace, *, stdin: TextIO, stdout: TextIO, stderr: TextIO) -> int:
    """The command on given streams (tests call it with strings); `UsageError` for bad usage
    or input, after the verdicts that were final before it were printed."""
    from stljax.errors import RegionsFileError
    from stljax.language.regions_file import read_regions

    from_file = is_file(Path(args.spec))
    text = spec_text(args.spec) if from_file else args.spec
    try:
        regions = read_regions(args.regions) if args.regions is not None else None
    except RegionsFileError as exc:
        raise UsageError(str(exc)) from None
    spec = None
    if args.signals is not None:  # a bad specification is said before any input is read
        spec = _Spec.build(text, args, args.signals, regions, from_file)
    if stdin.isatty():
        print(f"{_PROG}: reading CSV from the terminal: a header line, then one sample per "
              "line; Ctrl-D ends", file=stderr)
    reader = csv.reader(_lines(stdin))
    header = _read(reader)
    if header is None:
        raise UsageError("standard input is empty: expected a header line naming the columns "
                         "(e.g. time,x,y)")
    columns = _Columns.find([h.strip() for h in header], args)
    if spec is None:
        spec = _Spec.build(text, args, columns.signals, regions, from_file)
    if columns.time is not None and args.dt is None:
        raise UsageError(
            f"line 1, column {columns.header[columns.time]!r}: time stamps need --dt SECONDS, "
            "the sampling period they are checked against"
        )
    print(f"{_PROG}: {columns.describe()}; {spec.describe()}", file=stderr)
    out = _Output(stdout, args.format, stream=columns.stream is not None, dt=args.dt)
    session = _Session(spec, columns, out, args)
    try:
        for fields in _rows(reader):
            if session.take(fields, reader.line_num):
                session.summary(stderr, note="stopped at the first violation (--fail-fast)")
                return 1
        stopped = session.finish()
    except KeyboardInterrupt:
        out.flush()
        session.summary(stderr, note="interrupted")
        return 130
    session.summary(stderr, note="stopped at the first violation (--fail-fast)"
                    if stopped else None)
    return 1 if session.failed else 0


def _lines(stdin: TextIO):
    """The lines of ``stdin`` one at a time, each as soon as it has arrived (no read-ahead)."""
    return iter(stdin.readline, "")


def _read(reader) -> list[str] | None:
    """The next row of ``reader``, None at the end; bad bytes or CSV are `UsageError`."""
    try:
        return next(reader, None)
    except UnicodeDecodeError as exc:
        raise UsageError(f"line {reader.line_num + 1}: not UTF-8 text ({exc.reason})") from None
    except csv.Error as exc:
        raise UsageError(f"line {reader.line_num}: malformed CSV ({exc})") from None


def _rows(reader):
    """The data rows of ``reader``, blank lines skipped (as ``stljax verify`` does)."""
    while (fields := _read(reader)) is not None:
        if fields and any(f.strip() for f in fields):
            yield fields


# ---------------------------------------------------------------------------------------------
# The specification


@dataclass(frozen=True)
class _Spec:
    """The parsed specification and what every stream's monitor is made with."""

    formula: object
    signals: tuple[str, ...]
    labels: tuple[str, ...]  # text of each critical predicate
    horizon: int
    dt: float | None
    options: dict

    @classmethod
    def build(cls, text: str, args: argparse.Namespace, signals, regions,
              from_file: bool) -> _Spec:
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
        if self.dt is None:
            return f"horizon {self.horizon} steps: a verdict is final {self.horizon} samples " \
                   "after its own"
        seconds = _show_float(self.horizon * self.dt)
        return (f"horizon {self.horizon} steps = {seconds} s: a verdict is final {seconds} s "
                "after its sample")


# ---------------------------------------------------------------------------------------------
# Columns


@dataclass(frozen=True)
class _Columns:
    header: list[str]
    stream: int | None  # index in the header, or None (one stream)
    time: int | None  # or None (no time stamps)
    channels: list[int]

    @property
    def signals(self) -> tuple[str, ...]:
        return tuple(self.header[c] for c in self.channels)

    @classmethod
    def find(cls, header: list[str], args: argparse.Namespace) -> _Columns:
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

        stream = find(args.stream_column, _ID_COLUMNS, "stream")
        time = find(args.time_column, _TIME_COLUMNS, "time")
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
            if name not in header or header.index(name) in special:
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

    def __init__(self, key: str | None, monitor) -> None:
        self.key = key
        self.monitor = monitor
        self.samples = 0
        self.counts = [0, 0, 0, 0]  # per Status value
        self.decimals: int | None = None  # of the printed times, fixed at the first sample
        self.last_stamp: float | None = None

    def clock(self) -> int:
        """Decimals of the printed times: enough for dt and the start time (at most 12)."""
        if self.decimals is None:
            monitor = self.monitor
            self.decimals = max(_decimals(monitor.dt or 0.0),
                                _decimals(monitor.start_time or 0.0))
        return self.decimals


class _Session:
    """The streams of one run: takes rows, prints verdicts, counts them."""

    def __init__(self, spec: _Spec, columns: _Columns, out: _Output,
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
        self.failed = False

    def take(self, fields: list[str], line: int) -> bool:
        """One data row (input line ``line``); True when --fail-fast stops here."""
        from stljax.errors import SignalError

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
        times = None
        if columns.time is not None:
            times = [_cell(fields, columns.time, header, line, missing_ok=False)]
        sample = self.np.array([_cell(fields, c, header, line, missing_ok=True)
                                for c in columns.channels], dtype=self.dtype)
        stream = self.streams.get(key)
        if stream is None:
            stream = self.streams[key] = _Stream(key, self.spec.monitor())
        try:
            done = stream.monitor.update(sample, times=times)
        except SignalError:  # a time stamp off the grid: the monitor took nothing
            raise UsageError(self._bad_stamp(stream, times[0], line)) from None
        stream.samples += 1
        stream.last_stamp = None if times is None else times[0]
        return self._emit(stream, done)

    def _bad_stamp(self, stream: _Stream, stamp: float, line: int) -> str:
        """What is wrong with a time stamp the monitor refused, in the printed time format."""
        where = f"line {line}" + ("" if stream.key is None else f", stream {stream.key!r}")
        where += f", column {self.columns.header[self.columns.time]!r}"
        what = f"sample {stream.samples}: time stamp {_show_float(stamp)} s"
        previous = stream.last_stamp
        if previous is not None and not stamp > previous:
            return f"{where}: {what} is not after the previous one ({_show_float(previous)} s)"
        expected = self._time(stream, stream.samples, stream.clock())
        return f"{where}: {what}, expected {expected} s (dt = {_show_float(self.spec.dt)} s)"

    def finish(self) -> bool:
        """End of input: every stream's remaining verdicts; True when --fail-fast stopped."""
        for stream in self.streams.values():
            if self._emit(stream, stream.monitor.finish()):
                return True
        return False

    def _emit(self, stream: _Stream, done) -> bool:
        if len(done) == 0:
            return False
        np = self.np
        rho = np.asarray(done.robustness) + 0.0  # + 0.0: -0.0 (a negated 0) is printed as 0
        status = np.where(np.isnan(rho), 3, np.where(rho > 0, 0, np.where(rho < 0, 2, 1)))
        single = rho.dtype == np.float32
        decimals = stream.clock()
        stop = False
        for j in range(len(done)):
            code = int(status[j])
            stream.counts[code] += 1
            if code == 0 and self.violations_only:
                continue
            critical = "", ""
            if done.critical_steps is not None and done.critical_steps[j] >= 0:
                step = int(done.critical_steps[j])
                critical = (self._time(stream, step, decimals),
                            self.spec.labels[int(done.critical_predicates[j])])
            self.out.verdict(stream.key, self._time(stream, int(done.steps[j]), decimals),
                             _show_robustness(float(rho[j]), single), code, *critical)
            if code != 0:
                self.failed = True
                if self.fail_fast:
                    stop = True
                    break
        self.out.flush()
        return stop

    @staticmethod
    def _time(stream: _Stream, step: int, decimals: int) -> str:
        monitor = stream.monitor
        if monitor.dt is None:
            return str(step)
        seconds = (monitor.start_time or 0.0) + step * monitor.dt
        return _show_float(float(f"{seconds:.{decimals}f}"))

    def summary(self, stderr: TextIO, note: str | None = None) -> None:
        streams = list(self.streams.values())
        total = _Stream(None, None)
        for s in streams:
            total.samples += s.samples
            total.counts = [a + b for a, b in zip(total.counts, s.counts, strict=True)]
        head = f"{len(streams)} streams, " if len(streams) > 1 else ""
        print(f"{_PROG}: {head}{_counts(total)}" + (f" ({note})" if note else ""), file=stderr)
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


class _Output:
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
