"""`verify` with tables and clusters: plan the tasks, run them here or on a Dask cluster, and
gather one result.

Without ``client`` the tasks run one after the other in this process (a plain loop over the
files); with a `dask.distributed.Client` they are submitted to its workers and their results
stream back as they finish. Either way the result is gathered in task order from the same
tasks, so the numbers are the same, bit for bit. A worker that dies mid-run loses nothing:
Dask recomputes the tasks it held elsewhere, each task's result is taken once, and the run
says which worker left and how many tasks were recomputed (`VerificationResult.notes`).
"""

from __future__ import annotations

import os
import time
import uuid
import warnings
from collections.abc import Callable
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from stljax.dtypes import computation_dtype
from stljax.fleet.tables import Piece
from stljax.fleet.tables import TableLayout
from stljax.fleet.tables import Tables
from stljax.fleet.tables import _id_codes
from stljax.fleet.tables import is_table
from stljax.fleet.tables import open_tables
from stljax.fleet.tasks import DEFAULT_TASK_BYTES
from stljax.fleet.tasks import RunOptions
from stljax.fleet.tasks import Task
from stljax.fleet.tasks import TaskResult
from stljax.fleet.tasks import gather
from stljax.fleet.tasks import run_task
from stljax.language.formula import Formula
from stljax.language.formula import spec_context
from stljax.verification.pipeline import verify as verify_source
from stljax.verification.results import VerificationResult
from stljax.verification.trajectories import TrajectorySource

__all__ = ["FleetProgress", "verify"]

FleetProgress = Callable[[TaskResult, int, int], None]
"""``on_task(result, tasks_done, tasks_total)``: called as each task's result arrives."""


def verify(
    formula: Formula,
    trajectories: object,
    *,
    t: int = 0,
    chunk: int | None = None,
    n_channels: int | None = None,
    signals: Sequence[str] | None = None,
    until: str = "inclusive",
    dtype: str | np.dtype | type | None = None,
    diagnostics: bool = True,
    layout: TableLayout | None = None,
    client: object = None,
    task_bytes: int = DEFAULT_TASK_BYTES,
    on_task: FleetProgress | None = None,
    jax_cache: str | None = None,
    **single,
) -> VerificationResult:
    """Robustness, status and diagnostics of every trajectory, from arrays, files or tables,
    in this process or on a Dask cluster.

    Arrays, lists and ``.npy``/``.npz``/``.csv`` files without ``client`` go straight to
    `stljax.verification.pipeline.verify` (its keyword arguments ``devices``, ``on_chunk``
    and ``progress`` are passed on). Tables (`stljax.fleet.tables`: Parquet files, a
    directory or glob of them, an Arrow table, a pandas DataFrame), and anything given with
    ``client``, are verified in tasks of about ``task_bytes`` (`stljax.fleet.tasks`).

    Args:
        formula, t, chunk, n_channels, until, dtype, diagnostics: as for
            `stljax.verification.pipeline.verify`.
        trajectories: a ``(N, T, n)`` array, a list of ``(T_i, n_i)`` arrays, a file path
            (``.npy``, ``.npz``, ``.csv``, ``.parquet``), a directory or glob of Parquet files,
            an Arrow table or a pandas DataFrame.
        signals: channel names; for tables, the channel columns (unless ``layout`` names
            them).
        layout: for tables, the id, time and channel columns and the time step
            (`stljax.fleet.tables.TableLayout`).
        client: a `dask.distributed.Client`; None runs the tasks here.
        task_bytes: input bytes per task.
        on_task: called as each task's result arrives (`FleetProgress`).
        jax_cache: JAX's persistent compilation cache directory for the workers (default:
            this process's, when it has one: ``stljax`` commands set it).

    Returns:
        One `stljax.verification.results.VerificationResult`, in input order (tables: files
        sorted by path, trajectories in order of their first row). For tables it has the ids,
        the files (more than one file) and notes (the time step inferred, workers lost).

    Raises:
        As `stljax.verification.pipeline.verify`; TrajectoryFileError for tables that cannot
        be opened (a file that cannot be read later fails only its own trajectories);
        ImportError naming ``stlkit[fleet]`` when pyarrow or dask is missing.
    """
    if not is_table(trajectories) and client is None:
        if layout is not None:
            raise ValueError("layout= is for tables (Parquet, Arrow, pandas)")
        return verify_source(formula, trajectories, t=t, chunk=chunk, n_channels=n_channels,
                             signals=signals, until=until, dtype=dtype,
                             diagnostics=diagnostics, **single)
    if single:
        raise ValueError(f"{', '.join(sorted(single))}: not for tables or a cluster "
                         "(use on_task= to follow the tasks)")
    if not isinstance(formula, Formula):
        raise TypeError(f"formula must be a Formula, got {type(formula).__name__}")
    if isinstance(task_bytes, bool) or not isinstance(task_bytes, int) or task_bytes < 1:
        raise ValueError(f"task_bytes must be a positive integer, got {task_bytes!r}")
    options = dict(t=t, chunk=chunk, until=until, diagnostics=diagnostics,
                   jax_cache=_cache(jax_cache) if client is not None else None)
    if is_table(trajectories):
        if layout is None:
            layout = TableLayout(signals=None if signals is None else tuple(signals))
        layout = _named_channels(formula, layout)
        tables = open_tables(trajectories, layout, piece_bytes=task_bytes)
        if n_channels is not None and n_channels != len(tables.signals):
            raise ValueError(f"n_channels={n_channels} but the table has "
                             f"{len(tables.signals)} channel columns {tables.signals}")
        run = RunOptions(n_channels=len(tables.signals), signals=tables.signals,
                         dtype=computation_dtype(dtype, tables.dtype, "the tables").name,
                         **options)
        tasks = table_tasks(tables, task_bytes)
        split = frozenset(p.label for task in tasks for p in task.pieces  # cut files/tables
                          if p.row_groups is not None or (p.path is None and len(tasks) > 1))
        extra = dict(split_files=split, several_files=tables.several_files)
        notes = list(tables.notes)
        if layout.signals is None and len(tables.signals) > 1:
            notes.append(f"the formula names no signals: channels {', '.join(tables.signals)} "
                         "in the table's column order (give signals= to choose)")
    else:
        tasks, data_dtype = array_tasks(trajectories, task_bytes)
        run = RunOptions(n_channels=n_channels,
                         signals=None if signals is None else tuple(signals),
                         dtype=computation_dtype(dtype, data_dtype, "the trajectories").name,
                         **options)
        extra, notes = {}, []
    _check_options(formula, run)
    if client is None:
        results = _run_here(formula, tasks, run, on_task)
    else:
        results, lost = _run_on(client, formula, tasks, run, on_task)
        notes.extend(lost)
    return gather(formula, results, options=run, notes=notes, **extra)


def _named_channels(formula: Formula, layout: TableLayout) -> TableLayout:
    """The channel columns are the formula's own signal names (by name, never by position)
    when it was parsed with them.

    Raises:
        ValueError: ``signals`` or ``layout.signals`` name other columns than the formula's.
    """
    context = spec_context(formula)
    declared = None if context is None or context.signals is None else tuple(context.signals)
    if declared is None or not all(declared):
        return layout
    if layout.signals is None:
        return replace(layout, signals=declared)
    if tuple(layout.signals) != declared:
        raise ValueError(f"the formula was parsed with signals {', '.join(declared)} but the "
                         f"columns named are {', '.join(layout.signals)}")
    return layout


def _cache(directory: str | None) -> tuple[str, float] | None:
    """The workers' JAX cache: ``directory``, else this process's (None: none set)."""
    import jax

    directory = directory or jax.config.jax_compilation_cache_dir
    if not directory:
        return None
    return str(directory), float(jax.config.jax_persistent_cache_min_compile_time_secs)


def _check_options(formula: Formula, options: RunOptions) -> None:
    """Bad options fail here, once, not in every task."""
    verify_source(formula, np.zeros((0, 1, max(options.n_channels or 1, 1))), t=options.t,
                  chunk=options.chunk, n_channels=options.n_channels, until=options.until,
                  dtype=options.dtype, diagnostics=False)


# ---------------------------------------------------------------------------------------------
# Tasks


def table_tasks(tables: Tables, task_bytes: int = DEFAULT_TASK_BYTES) -> list[Task]:
    """Pieces packed into tasks of about ``task_bytes`` (small files together, in order)."""
    pieces: list[Piece] = []
    for piece in tables.pieces:
        pieces.extend(_cut_table(piece, tables.layout, task_bytes) if piece.path is None
                      else [piece])
    tasks, current, size = [], [], 0
    for piece in pieces:
        if current and size + piece.nbytes > task_bytes:
            tasks.append(current)
            current, size = [], 0
        current.append(piece)
        size += piece.nbytes
    if current:
        tasks.append(current)
    return [Task(key=k, pieces=tuple(group), layout=tables.layout, wide=tables.wide,
                 nbytes=sum(p.nbytes for p in group)) for k, group in enumerate(tasks)]


def _cut_table(piece: Piece, layout: TableLayout, task_bytes: int) -> list[Piece]:
    """An in-memory table in slices of about ``task_bytes``, cut where a trajectory begins."""
    table = piece.table
    if table.nbytes <= task_bytes or table.num_rows < 2:
        return [piece]
    codes, _ = _id_codes(table, layout.id_column)
    if layout.id_column is None:
        return [piece]  # one trajectory (long) or one per row (wide: any row is a start)
    starts = np.flatnonzero(np.r_[True, codes[1:] != codes[:-1]])
    rows = max(1, int(table.num_rows * task_bytes / table.nbytes))
    cuts = np.unique(starts[np.searchsorted(starts, np.arange(0, table.num_rows, rows))])
    bounds = np.append(cuts, table.num_rows).tolist()
    return [Piece(piece.label, None, None, int(table.nbytes * (hi - lo) / table.num_rows),
                  table.slice(lo, hi - lo), first_row=lo)
            for lo, hi in zip(bounds, bounds[1:], strict=False) if hi > lo]


def array_tasks(trajectories: object, task_bytes: int) -> tuple[list[Task], np.dtype]:
    """Slices of an array or a list (sent with their tasks), or of a ``.npy`` file given by
    its path (memory-mapped by each task)."""
    from stljax.verification.trajectory_files import open_trajectories

    npy = None
    if isinstance(trajectories, str | os.PathLike):
        opened = open_trajectories(trajectories)
        if opened.path.suffix.lower() != ".npy":
            opened.source.close()
            raise ValueError("with a cluster, give Parquet tables, an array, a list or a .npy "
                             f"file; read {opened.path.suffix} files in one process")
        npy = str(opened.path)
        trajectories = opened.source.array
    if isinstance(trajectories, TrajectorySource):
        raise ValueError("with a cluster, give Parquet tables, an array, a list or a .npy file, "
                         "not a TrajectorySource")
    if isinstance(trajectories, list | tuple):
        items = [np.asarray(a) for a in trajectories]
        sizes = np.array([a.nbytes for a in items], dtype=np.int64)
        bounds = _bounds(np.cumsum(sizes), task_bytes)
        dtypes = [a.dtype for a in items if a.dtype.kind in "biuf"]
        dtype = np.result_type(*dtypes) if dtypes else np.dtype(np.float64)
        tasks = [Task(key=k, data=items[lo:hi], offset=lo, nbytes=int(sizes[lo:hi].sum()))
                 for k, (lo, hi) in enumerate(bounds)]
        return tasks, dtype
    array = trajectories if isinstance(trajectories, np.ndarray) else np.asarray(trajectories)
    if array.ndim != 3:
        raise ValueError(f"a trajectory batch must have shape (N, T, n), got shape {array.shape}")
    per = max(1, array[:1].nbytes)
    bounds = _bounds(np.arange(1, array.shape[0] + 1) * per, task_bytes)
    tasks = []
    for k, (lo, hi) in enumerate(bounds):
        data = None if npy is not None else np.ascontiguousarray(array[lo:hi])
        tasks.append(Task(key=k, data=data, npy=None if npy is None else (npy, lo, hi),
                          offset=lo, nbytes=(hi - lo) * per))
    return tasks, array.dtype


def _bounds(cumulative: np.ndarray, task_bytes: int) -> list[tuple[int, int]]:
    """``[lo, hi)`` runs of items whose sizes add up to about ``task_bytes``."""
    bounds, lo, base = [], 0, 0
    n = int(cumulative.size)
    while lo < n:
        hi = int(np.searchsorted(cumulative, base + task_bytes, side="right"))
        hi = max(hi, lo + 1)
        bounds.append((lo, hi))
        base = int(cumulative[hi - 1])
        lo = hi
    return bounds


# ---------------------------------------------------------------------------------------------
# Running


def _run_here(formula, tasks: list[Task], options: RunOptions, on_task) -> list[TaskResult]:
    results = []
    for task in tasks:
        result = run_task(formula, task, options)
        results.append(result)
        if on_task is not None:
            on_task(result, len(results), len(tasks))
    return results


def _run_on(client, formula, tasks: list[Task], options: RunOptions, on_task):
    """Submit every task, take each result once as it finishes, and say which workers left
    during the run and how many of these tasks were recomputed."""
    from stljax.fleet.cluster import as_completed
    from stljax.fleet.cluster import lost_workers

    run = uuid.uuid4().hex[:12]
    started = time.time()
    keys = {f"stljax-verify-{run}-{task.key}": task.key for task in tasks}
    with warnings.catch_warnings():
        # An in-memory array goes in its tasks, not scattered: scattered data die with
        # their worker, a task's arguments do not (Dask warns of large graphs otherwise).
        warnings.filterwarnings("ignore", message=".*[Ll]arge object.*")
        futures = [client.submit(run_task, formula, task, options, key=key, pure=False)
                   for key, task in zip(keys, tasks, strict=True)]
    results: dict[int, TaskResult] = {}
    try:
        for future in as_completed(futures):
            result = future.result()
            if result.key in results:  # pragma: no cover - one future per task
                continue
            results[result.key] = result
            if on_task is not None:
                on_task(result, len(results), len(tasks))
    except BaseException:
        client.cancel(futures)
        raise
    missing = set(range(len(tasks))) - set(results)
    if missing:  # pragma: no cover - as_completed yields every future
        raise RuntimeError(f"internal error: {len(missing)} tasks returned no result")
    return list(results.values()), lost_workers(client, since=started, keys=set(keys))
