"""``stljax verify``: check a trajectory file against a specification.

    stljax verify SPEC TRAJECTORIES [--dt 0.1] [--signals x,y,vx,vy] [--regions regions.toml]
                  [--out results.csv|results.json|results.jsonl] [--worst 10] [--chunk N]
                  [--dtype float32|float64] [--id-column NAME] [--time-column NAME]
    stljax verify SPEC FLEET.parquet|DIR|"GLOB" [--cluster local[:N]|tcp://HOST:PORT]
                  [--workers N] [--out results.parquet] ...
    stljax verify --example [--out ...]

SPEC is the specification text or a file holding it. TRAJECTORIES is a ``.npy`` ``(N, T, n)``
array (memory-mapped, streamed in chunks), an ``.npz`` (one ``(T, n)`` array per trajectory, or
one stacked array) or a ``.csv`` (a header naming the columns: trajectory id ``id`` or
``trajectory``, time ``time`` or ``t`` in seconds, channels by name; without ``--dt`` the time
step is inferred from the time column and said on stderr). A summary and the worst
trajectories go to stdout, a progress bar to stderr when it is a terminal, and ``--out``
receives one row per trajectory as chunks finish. Values are computed in the file's dtype
(float64 stays float64; CSV is float64) unless ``--dtype`` says otherwise.

Parquet (a file, a directory of them or a quoted glob; long or wide tables, columns found by
name as for CSV) is read in tasks of whole trajectories (`stljax.fleet`), here one after the
other or, with ``--cluster``/``--workers``, on a Dask cluster; rows are written as tasks
finish, naming the file (several files) and the first row of each trajectory.

Exit codes: 0 every trajectory satisfies the specification, 1 some is violated, on the boundary
or invalid, 2 bad usage or unreadable input (one line on stderr naming the file, row or column).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import TextIO

from stljax.cli.arguments import UsageError
from stljax.cli.arguments import count
from stljax.cli.arguments import is_file
from stljax.cli.arguments import looks_like_path
from stljax.cli.arguments import names
from stljax.cli.arguments import positive_float
from stljax.cli.arguments import spec_text
from stljax.cli.progress_bar import ProgressBar

NAME = "verify"
HELP = "verify trajectories (.npy, .npz, .csv, Parquet) against an STL specification"

_PROG = "stljax verify"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("spec", nargs="?", metavar="SPEC",
                        help="specification text, or a file holding it")
    parser.add_argument("trajectories", nargs="?", metavar="TRAJECTORIES",
                        help="trajectory file: .npy (N, T, n), .npz, .csv or .parquet; or a "
                             "directory or quoted glob of Parquet files")
    parser.add_argument("--dt", type=positive_float, default=None, metavar="SECONDS",
                        help="sampling period: interval bounds of SPEC are then in seconds")
    parser.add_argument("--signals", type=names, default=None, metavar="NAMES",
                        help="comma-separated channel names, e.g. x,y,vx,vy (CSV, Parquet: "
                             "the columns to use; default: every other (numeric) column)")
    parser.add_argument("--regions", type=Path, default=None, metavar="TOML",
                        help="regions file: [regions.NAME] tables with lower/upper or xs/ys")
    parser.add_argument("--out", type=Path, default=None, metavar="FILE",
                        help="write one row per trajectory to FILE (.csv, .json, .jsonl or "
                             ".parquet)")
    parser.add_argument("--worst", type=count(0), default=10, metavar="K",
                        help="list the K trajectories of lowest robustness (default 10)")
    from stljax.verification.pipeline import DEFAULT_CHUNK_BYTES

    mib = DEFAULT_CHUNK_BYTES / 2**20
    parser.add_argument("--chunk", type=count(1), default=None, metavar="N",
                        help=f"trajectories per device batch (default: about {mib:g} MiB of "
                             f"signal on a CPU, {4 * mib:g} MiB on an accelerator)")
    parser.add_argument("--dtype", choices=("float32", "float64"), default=None,
                        help="compute in this dtype (default: the file's; float32 is faster "
                             "on float64 data, less precise)")
    parser.add_argument("--id-column", default=None, metavar="NAME",
                        help="CSV, Parquet: the trajectory id column (default: 'id' or "
                             "'trajectory')")
    parser.add_argument("--time-column", default=None, metavar="NAME",
                        help="CSV, Parquet: the time column, seconds (default: 'time' or 't')")
    parser.add_argument("--cluster", default=None, metavar="WHERE",
                        help="run on Dask: local (one worker process per core), local:N, or "
                             "a scheduler address tcp://HOST:PORT (needs stlkit[fleet])")
    parser.add_argument("--task-mib", type=positive_float, default=None, metavar="MIB",
                        help="Parquet or --cluster: input MiB per task (default 32: a few "
                             "tenths of a second of work, scheduler overhead under 5%%)")
    parser.add_argument("--workers", type=count(1), default=None, metavar="N",
                        help="run on a local Dask cluster of N worker processes (= --cluster "
                             "local:N)")
    parser.add_argument("--no-diagnostics", action="store_true",
                        help="skip the critical time and predicate (faster)")
    parser.add_argument("--example", action="store_true",
                        help="verify a built-in set of Go-To-Goal trajectories (no files needed)")
    parser.add_argument("--example-size", type=count(1), default=1000, metavar="N",
                        help="trajectories in the built-in example (default 1000)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the built-in example")


def run(args: argparse.Namespace) -> int:
    """Run the command; returns the exit code."""
    try:
        return _run(args, stdout=sys.stdout, stderr=sys.stderr)
    except UsageError as exc:
        print(f"{_PROG}: error: {exc}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace, *, stdout: TextIO, stderr: TextIO) -> int:
    from stljax.errors import FormulaError
    from stljax.errors import ParseError
    from stljax.errors import RegionError
    from stljax.language.regions_file import RegionsFileError
    from stljax.verification.trajectories import TrajectoryFileError

    _check_out(args)
    cluster = _cluster(args)
    if not args.example and args.trajectories is not None and _is_table(args.trajectories):
        from stljax.cli.fleet_run import run_tables

        return run_tables(args, cluster, stdout=stdout, stderr=stderr)
    try:
        job = _example_job(args) if args.example else _file_job(args, stderr)
    except (TrajectoryFileError, RegionsFileError) as exc:
        raise UsageError(str(exc)) from None
    except ParseError as exc:
        raise UsageError(f"cannot parse the specification: {exc}") from None
    except (FormulaError, RegionError, ValueError, TypeError) as exc:
        raise UsageError(f"bad specification or options: {exc}") from None
    formula, trajectories, signals, ids, n_channels = job
    if len(trajectories) == 0:
        raise UsageError(f"{args.trajectories}: the file holds no trajectories")
    from stljax.verification.pipeline import verify
    from stljax.verification.report import ResultWriter  # JAX is imported from here on
    from stljax.verification.trajectory_files import as_source

    if cluster is not None:
        from stljax.cli.fleet_run import run_arrays

        return run_arrays(args, cluster, formula, trajectories, signals, ids, n_channels,
                          stdout=stdout, stderr=stderr)
    trajectories = as_source(trajectories)
    _check_shapes(args, formula, trajectories, signals, n_channels)

    writer = None
    if args.out is not None:
        try:
            writer = ResultWriter(args.out, formula=formula, ids=ids, signals=signals, dt=args.dt)
        except (OSError, ValueError) as exc:
            message = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            raise UsageError(f"{args.out}: cannot write the results: {message}") from None
    bar = ProgressBar(stderr, _PROG) if stderr.isatty() else None
    try:
        result = verify(
            formula, trajectories, chunk=args.chunk, n_channels=n_channels, signals=signals,
            dtype=args.dtype, diagnostics=not args.no_diagnostics,
            on_chunk=None if writer is None else writer.write,
            progress=None if bar is None else bar.update,
        )
    except KeyboardInterrupt:
        if bar is not None:
            bar.close()
        if writer is not None:
            writer.close()
            print(f"{_PROG}: interrupted; finished rows are in {args.out}", file=stderr)
        else:
            print(f"{_PROG}: interrupted", file=stderr)
        return 130
    except TrajectoryFileError as exc:
        if writer is not None:
            writer.close()
        raise UsageError(str(exc)) from None
    finally:
        if bar is not None:
            bar.close()
    return report(result, writer, args, dt=args.dt, stdout=stdout)


def report(result, writer, args: argparse.Namespace, *, dt: float | None,
           stdout: TextIO) -> int:
    """Close ``--out`` with the summary, print the summary and the worst trajectories, and
    return the exit code (0: every trajectory satisfies the specification, else 1)."""
    from stljax.verification.report import format_summary

    summary = result.summary(worst=args.worst)
    if writer is not None:
        writer.close(summary)
    print(format_summary(result, summary, dt=dt), file=stdout)
    if writer is not None:
        print(f"\nresults written to {args.out}", file=stdout)
    return 0 if summary.all_satisfied else 1


def _is_table(name: str) -> bool:
    """Parquet, a directory or a glob (`stljax.fleet.tables.is_table`, without importing it)."""
    import glob

    path = Path(name)
    return path.suffix.lower() in (".parquet", ".pq") or is_dir(path) or glob.has_magic(name)


def is_dir(path: Path) -> bool:
    try:
        return path.is_dir()
    except OSError:
        return False


def _cluster(args: argparse.Namespace) -> tuple[str, int | str] | None:
    """``--cluster``/``--workers`` as `stljax.fleet.cluster.parse_cluster` reads them."""
    if args.cluster is None and args.workers is None:
        return None
    from stljax.fleet.cluster import ClusterError
    from stljax.fleet.cluster import parse_cluster

    if args.cluster is not None and args.workers is not None:
        kind, value = parse_cluster(args.cluster)
        if kind != "local":
            raise UsageError("--workers starts a local cluster; it does not go with "
                             f"--cluster {args.cluster}")
        raise UsageError(f"give --cluster local:{args.workers} or --workers {args.workers}, "
                         "not both")
    try:
        return parse_cluster(args.cluster) if args.cluster is not None else (
            "local", args.workers)
    except ClusterError as exc:
        raise UsageError(str(exc)) from None


def _check_out(args: argparse.Namespace) -> None:
    """Refuse an ``--out`` that names one of the input files (it would be overwritten)."""
    if args.out is None:
        return
    inputs = [("TRAJECTORIES", args.trajectories), ("--regions", args.regions)]
    if args.spec is not None and is_file(Path(args.spec)):
        inputs.append(("SPEC", args.spec))
    out = Path(args.out)
    for what, name in inputs:
        if name is None:
            continue
        path = Path(name)
        same = out.resolve() == path.resolve()
        if not same and out.exists() and path.exists():
            try:
                same = os.path.samefile(out, path)
            except OSError:
                same = False
        if same:
            raise UsageError(
                f"--out {args.out} is the input file {name} ({what}); it would be overwritten: "
                "choose another output file"
            )


def _check_shapes(args, formula, source, signals, n_channels) -> None:
    """File-level mismatches are bad input: no trajectory has the channels the
    specification needs, or every one is shorter than it needs."""
    import numpy as np

    from stljax.verification.results import Requirements

    needs = Requirements.of(formula, n_channels=n_channels)
    usable = np.ones(len(source), dtype=bool)
    usable[list(source.problems)] = False
    if not usable.any():
        return  # each is reported invalid with its own reason
    name = args.trajectories
    widths = source.channels[usable]
    fits = needs.channels_ok(widths)
    if not fits.any():
        counts = sorted({int(w) for w in widths})
        have = (f"{counts[0]} channels" if len(counts) == 1
                else f"{counts[0]} to {counts[-1]} channels")
        if needs.exact and signals is not None:
            want = f"--signals names {len(signals)} ({', '.join(signals)})"
        else:
            want = f"the specification reads {needs.channels} channels"
        raise UsageError(f"{name}: the trajectories have {have} but {want}")
    lengths = source.lengths[usable][fits]
    if (lengths < needs.length).all():
        horizon = needs.length - 1
        seconds = "" if args.dt is None else f" = {horizon * args.dt:g} s at dt {args.dt:g} s"
        raise UsageError(
            f"{name}: every trajectory is shorter than the specification needs: the longest "
            f"has {int(lengths.max())} samples, it needs {needs.length} (horizon {horizon} "
            f"steps{seconds}, + 1)"
        )


def _example_job(args: argparse.Namespace):
    if args.spec is not None or args.trajectories is not None:
        raise UsageError("--example takes no SPEC or TRAJECTORIES")
    if args.regions is not None or args.signals is not None or args.dt is not None:
        raise UsageError("--example brings its own --regions, --signals and --dt")
    if args.id_column is not None or args.time_column is not None:
        raise UsageError("--id-column and --time-column are for CSV files, not --example")
    from stljax.language.examples import go_to_goal

    example = go_to_goal(args.example_size, seed=args.seed)
    args.dt = example.dt
    formula = example.formula()
    signals = example.signals
    return formula, example.trajectories, signals, None, len(signals)


def _file_job(args: argparse.Namespace, stderr: TextIO):
    if args.spec is None or args.trajectories is None:
        raise UsageError("give SPEC and TRAJECTORIES (or --example)")
    from stljax.errors import ParseError
    from stljax.language.parser import parse
    from stljax.language.regions_file import read_regions
    from stljax.verification.trajectory_files import open_trajectories

    from_file = is_file(Path(args.spec))
    text = spec_text(args.spec) if from_file else args.spec
    regions = read_regions(args.regions) if args.regions is not None else None
    is_csv = Path(args.trajectories).suffix.lower() == ".csv"
    if not is_csv and (args.id_column is not None or args.time_column is not None):
        raise UsageError("--id-column and --time-column are for CSV files")
    opened = open_trajectories(args.trajectories, signals=args.signals, dt=args.dt,
                               id_column=args.id_column, time_column=args.time_column)
    for note in opened.notes:
        print(f"{_PROG}: {note}", file=stderr)
    if opened.time_column is not None and opened.dt is None:
        raise UsageError(
            f"{args.trajectories}: cannot infer the time step from column "
            f"{opened.time_column!r}: no trajectory has two samples; give --dt"
        )
    args.dt = opened.dt if args.dt is None else args.dt
    signals = args.signals if args.signals is not None else opened.signals
    try:
        formula = parse(text, signals=signals, regions=regions, dt=args.dt)
    except ParseError:
        if not from_file and looks_like_path(args.spec):
            raise UsageError(f"no such spec file: {args.spec}") from None
        raise
    n_channels = None if signals is None else len(signals)
    return formula, opened.source, signals, opened.source.ids, n_channels
