"""``stljax verify`` on tables (Parquet files, a directory, a glob) and on a Dask cluster: open,
parse the specification against the tables' columns, run the tasks with a progress line,
write rows as tasks finish, print the summary and what happened on the way."""

from __future__ import annotations

import argparse
import glob
from dataclasses import replace
from pathlib import Path
from typing import TextIO

from stljax.cli.arguments import UsageError
from stljax.cli.arguments import is_file
from stljax.cli.arguments import looks_like_path
from stljax.cli.arguments import spec_text
from stljax.cli.progress_bar import ProgressBar

_PROG = "stljax verify"


def run_tables(args: argparse.Namespace, cluster, *, stdout: TextIO, stderr: TextIO) -> int:
    """Verify Parquet tables; returns the exit code (`UsageError` for bad input)."""
    from stljax.errors import FormulaError
    from stljax.errors import ParseError
    from stljax.errors import RegionError
    from stljax.errors import TrajectoryFileError
    from stljax.language.formula import predicates
    from stljax.language.parser import parse
    from stljax.language.regions_file import RegionsFileError
    from stljax.language.regions_file import read_regions

    if args.spec is None:
        raise UsageError("give SPEC and TRAJECTORIES (or --example)")
    _check_out_is_not_input(args)
    try:
        from stljax.fleet.tables import TableLayout
        from stljax.fleet.tables import open_tables

        tables = open_tables(args.trajectories, TableLayout(
            signals=args.signals, id_column=args.id_column, time_column=args.time_column,
            dt=args.dt,
        ))
    except ImportError as exc:
        raise UsageError(str(exc)) from None
    except TrajectoryFileError as exc:
        raise UsageError(str(exc)) from None
    for note in tables.notes:
        print(f"{_PROG}: {note}", file=stderr)
    if tables.time_column is not None and tables.dt is None:
        raise UsageError(f"{args.trajectories}: cannot infer the time step from column "
                         f"{tables.time_column!r}: the first table has no trajectory with two "
                         "samples; give --dt")
    from_file = is_file(Path(args.spec))
    text = spec_text(args.spec) if from_file else args.spec
    try:
        regions = read_regions(args.regions) if args.regions is not None else None
        formula = parse(text, signals=tables.signals, regions=regions, dt=tables.dt)
    except RegionsFileError as exc:
        raise UsageError(str(exc)) from None
    except ParseError as exc:
        if not from_file and looks_like_path(args.spec):
            raise UsageError(f"no such spec file: {args.spec}") from None
        raise UsageError(f"cannot parse the specification: {exc}") from None
    except (FormulaError, RegionError, ValueError) as exc:
        raise UsageError(f"bad specification or options: {exc}") from None
    if args.signals is None:  # read only the columns the specification names
        used = sorted({c for p in predicates(formula) for c in p.channels})
        if len(used) < len(tables.signals):
            names = tuple(tables.signals[c] for c in used)
            try:
                tables = open_tables(args.trajectories, replace(tables.layout, signals=names))
            except TrajectoryFileError as exc:
                raise UsageError(str(exc)) from None
            formula = parse(text, signals=names, regions=regions, dt=tables.dt)
    return _run(args, cluster, formula, tables, signals=tables.signals, dt=tables.dt,
                tables=tables, stdout=stdout, stderr=stderr)


def run_arrays(args, cluster, formula, trajectories, signals, ids, n_channels, *,
               stdout: TextIO, stderr: TextIO) -> int:
    """Verify a ``.npy`` file or the built-in example on a cluster."""
    if ids is not None:
        raise UsageError("--cluster takes Parquet tables, .npy files or --example; read "
                         f"{args.trajectories} in one process (leave out --cluster)")
    source = args.trajectories if not args.example else trajectories
    return _run(args, cluster, formula, source, signals=signals, dt=args.dt, tables=None,
                n_channels=n_channels, stdout=stdout, stderr=stderr)


def _check_out_is_not_input(args: argparse.Namespace) -> None:
    """An ``--out`` Parquet file inside the input directory or glob would be read as input
    next time (and named by this one's glob)."""
    if args.out is None or args.out.suffix.lower() not in (".parquet", ".pq"):
        return
    out = args.out.resolve()
    source = Path(args.trajectories)
    inside = False
    try:
        if source.is_dir():
            inside = source.resolve() in out.parents
        elif glob.has_magic(args.trajectories):
            inside = any(Path(p).resolve() == out for p in glob.glob(args.trajectories,
                                                                    recursive=True))
            inside = inside or Path(out).match(str(Path(args.trajectories).resolve()))
    except OSError:
        inside = False
    if inside:
        raise UsageError(f"--out {args.out} is among the input files ({args.trajectories}); "
                         "it would be read as input: write it elsewhere")


def _run(args, cluster, formula, source, *, signals, dt, tables, stdout, stderr,
         n_channels=None) -> int:
    from stljax.fleet.run import verify
    from stljax.verification.report import ResultWriter
    from stljax.verification.results import Requirements

    writer = None
    if args.out is not None:
        try:
            writer = ResultWriter(args.out, formula=formula, signals=signals, dt=dt,
                                  tables=tables is not None,
                                  files=tables is not None and tables.several_files)
        except (OSError, ValueError, ImportError) as exc:
            message = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            raise UsageError(f"{args.out}: cannot write the results: {message}") from None
    requirements = Requirements.of(formula, n_channels=n_channels if tables is None
                                   else len(tables.signals))
    bar = ProgressBar(stderr, _PROG) if stderr.isatty() else None
    done = [0]

    def on_task(result, finished: int, total: int) -> None:
        done[0] += len(result)
        if writer is not None:
            part = result.chunk(requirements)
            if tables is None:
                writer.write(part)
            else:
                writer.write(part, ids=result.ids, files=result.files, rows=result.first_rows)
        if bar is not None:
            bar.tasks(done[0], finished, total)

    try:
        with _client(cluster, stderr) as client:
            result = verify(
                formula, source if tables is None else args.trajectories,
                layout=None if tables is None else tables.layout, client=client,
                chunk=args.chunk, n_channels=n_channels, signals=signals, dtype=args.dtype,
                diagnostics=not args.no_diagnostics, on_task=on_task,
                **({} if args.task_mib is None else
                   {"task_bytes": max(1, int(args.task_mib * 2**20))}),
            )
    except KeyboardInterrupt:
        if bar is not None:
            bar.close()
        if writer is not None:
            writer.close()
            print(f"{_PROG}: interrupted; the {done[0]} finished rows are in {args.out}",
                  file=stderr)
        else:
            print(f"{_PROG}: interrupted", file=stderr)
        return 130
    except (ValueError, ImportError) as exc:  # TrajectoryFileError, ClusterError included
        if writer is not None:
            writer.close()
        raise UsageError(str(exc)) from None
    finally:
        if bar is not None:
            bar.close()
    if len(result) == 0:
        if writer is not None:
            writer.close()
        raise UsageError(f"{args.trajectories}: the tables hold no trajectories")
    for note in result.notes:
        if tables is None or note not in tables.notes:
            print(f"{_PROG}: {note}", file=stderr)
    from stljax.cli.commands.verify import report

    return report(result, writer, args, dt=dt, stdout=stdout)


class _NoClient:
    def __enter__(self):
        return None

    def __exit__(self, *exc) -> None:
        return None


def _client(cluster, stderr: TextIO):
    if cluster is None:
        return _NoClient()
    from stljax.fleet.cluster import connect

    kind, value = cluster
    where = f"a local cluster of {value} worker processes" if kind == "local" else value
    print(f"{_PROG}: starting {where}" if kind == "local" else f"{_PROG}: connecting to {where}",
          file=stderr)
    return connect(kind, value)
