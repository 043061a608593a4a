"""Fleet verification split into tasks: which trajectories each task verifies, the task itself,
and the gathering of task results into one `stljax.verification.results.VerificationResult`.

A task verifies whole trajectories with `stljax.verification.pipeline.verify`: a few pieces of
tables (small files packed together up to `DEFAULT_TASK_BYTES`, large files split by row
groups), or a slice of an array or list. Task results are gathered in task order, whatever
order they finished in, so a run gives the same result on one process and on a cluster.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from dataclasses import field

import numpy as np

from stljax.fleet.tables import Piece
from stljax.fleet.tables import TableLayout
from stljax.fleet.tables import read_pieces
from stljax.language.formula import Formula
from stljax.verification.diagnostics import critical_predicates
from stljax.verification.pipeline import verify as verify_source
from stljax.verification.results import ChunkResult
from stljax.verification.results import Invalid
from stljax.verification.results import Requirements
from stljax.verification.results import Status
from stljax.verification.results import VerificationResult
from stljax.verification.trajectories import ArraySource
from stljax.verification.trajectories import ListSource

__all__ = ["DEFAULT_TASK_BYTES", "RunOptions", "Task", "TaskResult", "gather", "run_task"]

DEFAULT_TASK_BYTES = 32 * 2**20
"""Uncompressed input bytes per task: about 0.1-0.3 s of work on one core, which keeps the
scheduler's few milliseconds per task under 5 % (docs/performance.md, "Fleet")."""


@dataclass(frozen=True)
class RunOptions:
    """What every task passes to `stljax.verification.pipeline.verify` (see there).

    Attributes:
        t, chunk, n_channels, signals, until, diagnostics: as for ``verify``.
        dtype: the computation dtype, fixed for the whole run (never the task's own).
        jax_cache: JAX's persistent compilation cache for worker processes, as
            ``(directory, min_compile_seconds)`` (None: leave theirs alone).
    """

    t: int = 0
    chunk: int | None = None
    n_channels: int | None = None
    signals: tuple[str, ...] | None = None
    until: str = "inclusive"
    dtype: str = "float64"
    diagnostics: bool = True
    jax_cache: tuple[str, float] | None = None


@dataclass(frozen=True, eq=False)
class Task:
    """One task's trajectories: table ``pieces`` read with ``layout``, or ``data`` (an array
    or list slice, or a ``.npy`` path with ``(lo, hi)`` to memory-map) starting at input
    position ``offset``."""

    key: int
    pieces: tuple[Piece, ...] = ()
    layout: TableLayout | None = None
    wide: bool = False
    data: object = None
    npy: tuple[str, int, int] | None = None
    offset: int = 0
    nbytes: int = 0


@dataclass(frozen=True, eq=False)
class TaskResult:
    """The verdicts of one task (arrays as in `VerificationResult`), with where it ran.

    Attributes:
        key: the task's key; offset: input position of its first trajectory (arrays).
        ids, files: per-trajectory ids and file labels (tables), or None.
        first_rows: per-trajectory first row in its file (tables), or None.
        messages: position in the task -> reason of a `Invalid.BAD_INPUT` trajectory.
        dtype: the computation dtype (the robustness holds its values as float64).
        worker: ``host:pid`` of the process that ran it; seconds: its wall time there.
    """

    key: int
    offset: int
    arrays: dict[str, np.ndarray]
    ids: tuple[str, ...] | None
    files: tuple[str, ...] | None
    first_rows: np.ndarray | None
    messages: dict[int, str] = field(default_factory=dict)
    dtype: str = "float64"
    worker: str = ""
    seconds: float = 0.0

    def __len__(self) -> int:
        return int(self.arrays["robustness"].shape[0])

    def chunk(self, requirements: Requirements) -> ChunkResult:
        """As a `ChunkResult` (indices: positions in the input for arrays, in the task for
        tables), for the result writers."""
        return ChunkResult(
            indices=np.arange(len(self), dtype=np.int64) + self.offset,
            requirements=requirements, dtype=np.dtype(self.dtype), messages=self.messages,
            **self.arrays,
        )


_ARRAYS = ("robustness", "status", "critical_time", "critical_predicate", "invalid",
           "invalid_step", "invalid_channel", "lengths", "channels")

_CONFIGURED = threading.Lock()
_CACHE_SET: list[str] = []


def _use_cache(cache: tuple[str, float] | None) -> None:
    """Point this process's JAX persistent cache at ``cache`` (once per process), so that a
    worker compiles each kernel once per machine, not once per process start."""
    if cache is None:
        return
    with _CONFIGURED:
        if _CACHE_SET == [cache]:
            return
        import jax

        jax.config.update("jax_compilation_cache_dir", cache[0])
        jax.config.update("jax_persistent_cache_min_compile_time_secs", cache[1])
        _CACHE_SET[:] = [cache]


def run_task(formula: Formula, task: Task, options: RunOptions) -> TaskResult:
    """Verify one task's trajectories (in a worker process, or in this one)."""
    started = time.perf_counter()
    _use_cache(options.jax_cache)
    ids = files = first_rows = None
    if task.pieces:
        read = read_pieces(task.pieces, task.layout, wide=task.wide, dtype=np.dtype(options.dtype))
        source, ids, files, first_rows = read.source, read.ids, read.files, read.first_rows
    elif task.npy is not None:
        path, lo, hi = task.npy
        source = ArraySource(np.load(path, mmap_mode="r", allow_pickle=False)[lo:hi])
    elif isinstance(task.data, list):
        source = ListSource(task.data)
    else:
        source = ArraySource(task.data)
    result = verify_source(
        formula, source, t=options.t, chunk=options.chunk, n_channels=options.n_channels,
        signals=options.signals, until=options.until, dtype=options.dtype,
        diagnostics=options.diagnostics,
    )
    source.close()
    return TaskResult(
        key=task.key, offset=task.offset,
        arrays={name: np.array(getattr(result, name)) for name in _ARRAYS},
        ids=ids, files=files, first_rows=first_rows, messages=dict(result.messages),
        dtype=result.dtype.name,
        worker=f"{os.uname().nodename}:{os.getpid()}",
        seconds=time.perf_counter() - started,
    )


def gather(
    formula: Formula, results: Sequence[TaskResult], *, options: RunOptions,
    split_files: frozenset[str] = frozenset(), several_files: bool = False,
    notes: Sequence[str] = (), devices: int = 1,
) -> VerificationResult:
    """One result from every task's, in task order.

    A trajectory id met in two tasks of the same split file (its rows are not consecutive
    there) is made invalid in both, with the rows where each part begins.
    """
    results = sorted(results, key=lambda r: r.key)
    keys = [r.key for r in results]
    if len(set(keys)) != len(keys):  # pragma: no cover - the runners keep one result a task
        raise RuntimeError("internal error: a task result was gathered twice")
    arrays = {
        name: (np.concatenate([r.arrays[name] for r in results]) if results
               else np.zeros(0, dtype=np.int64 if name != "robustness" else np.float64))
        for name in _ARRAYS
    }
    messages: dict[int, str] = {}
    base = 0
    for r in results:
        messages.update((base + k, text) for k, text in r.messages.items())
        base += len(r)
    tables = bool(results) and results[0].ids is not None
    ids = files = None
    if tables:
        ids = tuple(i for r in results for i in r.ids)
        files = tuple(f for r in results for f in r.files)
        first_rows = np.concatenate([r.first_rows for r in results])
        if split_files:
            _split_duplicates(ids, files, first_rows, split_files, arrays, messages)
    requirements = Requirements.of(formula, t=options.t, n_channels=options.n_channels)
    return VerificationResult(
        formula=formula, requirements=requirements, predicates=critical_predicates(formula),
        ids=ids, signals=options.signals, devices=devices, dtype=np.dtype(options.dtype),
        messages=messages, files=files if several_files else None, notes=tuple(notes),
        **arrays,
    )


def _split_duplicates(ids, files, first_rows, split_files, arrays, messages) -> None:
    seen: dict[tuple[str, str], list[int]] = {}
    for k, (name, label) in enumerate(zip(ids, files, strict=True)):
        if label in split_files:
            seen.setdefault((label, name), []).append(k)
    for (label, name), where in seen.items():
        if len(where) < 2:
            continue
        rows = ", ".join(str(int(first_rows[k])) for k in where)
        for k in where:
            arrays["status"][k] = Status.INVALID
            arrays["invalid"][k] = Invalid.BAD_INPUT
            arrays["robustness"][k] = np.nan
            arrays["critical_time"][k] = -1
            arrays["critical_predicate"][k] = -1
            messages[k] = (f"the rows of trajectory {name!r} are not consecutive in {label}: "
                           f"parts begin at rows {rows}")
