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
verdict is printed and flushed as soon as the samples it depends on have arrived (rows that
arrived together go to the monitors in one call, `stljax.cli.stream_monitor`); at the end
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
import os
import sys
from pathlib import Path
from typing import TextIO

from stljax.cli.arguments import UsageError
from stljax.cli.arguments import is_file
from stljax.cli.arguments import names
from stljax.cli.arguments import positive_float
from stljax.cli.arguments import spec_text
from stljax.cli.stream_monitor import PROG as _PROG
from stljax.cli.stream_monitor import Columns
from stljax.cli.stream_monitor import LineSource
from stljax.cli.stream_monitor import Output
from stljax.cli.stream_monitor import Session
from stljax.cli.stream_monitor import Spec
from stljax.cli.stream_monitor import data_rows
from stljax.cli.stream_monitor import read_row

NAME = "monitor"
HELP = "monitor a CSV stream on stdin against an STL specification, verdicts as they are final"

_BROKEN_PIPE = 141  # 128 + SIGPIPE: what a shell reports for a reader that went away

_EPILOG = """\
input: a header line naming the columns, then one sample per line (comma-separated). An empty
  cell or 'nan' in a channel is a NaN sample; blank lines are skipped. Reading stops at the
  first bad line (wrong field count, a cell that is not a number, a wrong time stamp): exit 2.

output (stdout, one line per verdict, flushed as it is printed):
  csv:  [stream,]time,robustness,verdict,critical_time,critical_predicate
        (without --dt: step and critical_step instead of time and critical_time)
  text: [STREAM  ]t=TIME s  VERDICT  robustness RHO  critical PREDICATE at t=TIME s
  time is the verdict's time in seconds (step 0 at the stream's first time stamp, else 0);
  robustness the shortest decimal that reads back as the computed value; verdict satisfied
  (> 0), boundary (0), violated (< 0) or invalid (NaN); critical_predicate the predicate
  whose sample at critical_time decided the value.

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
    stdin = getattr(sys.stdin, "buffer", sys.stdin)  # bytes: decoded line by line as UTF-8
    try:
        return _run(args, stdin=stdin, stdout=sys.stdout, stderr=sys.stderr)
    except UsageError as exc:
        print(f"{_PROG}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        _silence_stdout()
        return _BROKEN_PIPE


def _silence_stdout() -> None:
    """After the reader of stdout went away: send what is left in the buffer to /dev/null, so
    that Python's flush at exit does not fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, AttributeError, ValueError, io.UnsupportedOperation):
        pass


def _run(args: argparse.Namespace, *, stdin, stdout: TextIO, stderr: TextIO) -> int:
    """The command on given streams (``stdin`` binary or text); `UsageError` for bad usage or
    input, after the verdicts that were final before it were printed."""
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
        spec = Spec.build(text, args, args.signals, regions, from_file)
    if stdin.isatty():
        print(f"{_PROG}: reading CSV from the terminal: a header line, then one sample per "
              "line; Ctrl-D ends", file=stderr)
    source = LineSource(stdin)
    reader = csv.reader(iter(source.readline, ""))
    header = read_row(reader)
    if header is None:
        raise UsageError("standard input is empty: expected a header line naming the columns "
                         "(e.g. time,x,y)")
    columns = Columns.find([h.strip() for h in header], args)
    if spec is None:
        spec = Spec.build(text, args, columns.signals, regions, from_file)
    if columns.time is not None and args.dt is None:
        raise UsageError(
            f"line 1, column {columns.header[columns.time]!r}: time stamps need --dt SECONDS, "
            "the sampling period they are checked against"
        )
    print(f"{_PROG}: {columns.describe()}; {spec.describe()}", file=stderr)
    out = Output(stdout, args.format, stream=columns.stream is not None, dt=args.dt)
    session = Session(spec, columns, out, args)
    try:
        stopped = _feed(session, source, reader)
    except KeyboardInterrupt:
        out.flush()
        session.summary(stderr, note="interrupted")
        return 130
    session.summary(stderr, note="stopped at the first violation (--fail-fast)"
                    if stopped else None)
    return 1 if session.failed else 0


def _feed(session: Session, source: LineSource, reader) -> bool:
    """Every data row to the session: rows that arrived together in one batch, each batch as
    soon as no further row is waiting; True when --fail-fast stopped."""
    rows = data_rows(reader)
    while True:
        try:
            fields = next(rows, None)
            if fields is None:
                break
            session.take(fields, reader.line_num)
        except UsageError:  # a bad line: first what was final before it
            if session.flush():
                return True
            raise
        if (not source.ready or session.full) and session.flush():
            return True
    return session.finish()
