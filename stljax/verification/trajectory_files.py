"""Trajectory files: ``.npy`` (memory-mapped), ``.npz`` and ``.csv``, and input coercion.

* ``.npy``: one ``(N, T, n)`` array, opened with ``np.load(mmap_mode="r")`` as an
  `stljax.verification.trajectories.ArraySource` (streamed with bounded memory).
* ``.npz``: one ``(T_i, n_i)`` array per trajectory (`NpzSource` reads a member only when its
  chunk is read), or one stacked ``(N, T, n)`` array (streamed from the archive, compressed or
  not).
* ``.csv``: a header row naming the columns (trajectory id, time in seconds, channels: found
  by name, in any order), then one row per sample (`read_csv`).

`open_trajectories` picks the reader from the file's extension; `as_source` turns anything
`stljax.verification.pipeline.verify` accepts into a source. Problems with a file raise
`stljax.verification.trajectories.TrajectoryFileError`, which names the file and where possible the
row and
column (or archive member) at fault.
"""

from __future__ import annotations

import contextlib
import csv
import math
import os
import struct
import tokenize
import zipfile
import zlib
from collections.abc import Iterator
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import numpy as np

from stljax.dtypes import float_dtype
from stljax.verification.trajectories import ArraySource
from stljax.verification.trajectories import Block
from stljax.verification.trajectories import ListSource
from stljax.verification.trajectories import TrajectoryFileError
from stljax.verification.trajectories import TrajectorySource
from stljax.verification.trajectories import aligned_empty

__all__ = [
    "SUFFIXES",
    "NpzSource",
    "TrajectorySet",
    "as_source",
    "open_trajectories",
    "read_csv",
]

SUFFIXES = (".npy", ".npz", ".csv")
"""File extensions `open_trajectories` reads."""


class NpzSource(TrajectorySource):
    """An ``.npz`` archive: one ``(T_i, n_i)`` array per trajectory, or one ``(N, T, n)`` array.

    Per-trajectory members are read when their chunk is, so memory is bounded by the chunk; a
    stacked member is streamed from the archive (compressed or not) in order.

    Raises:
        TrajectoryFileError: not a readable archive, or a member is not a numeric array.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self._zip: zipfile.ZipFile | None = None
        try:
            with _reading(self.path, "not a readable .npz archive"):
                self._open(self.path)
        except TrajectoryFileError:
            self.close()
            raise

    def _open(self, path: Path) -> None:
        self._zip = zipfile.ZipFile(path)
        names = [n for n in self._zip.namelist() if n.endswith(".npy")]
        if not names:
            raise TrajectoryFileError(path, "the archive holds no arrays")
        headers = {}
        for name in names:
            with self._zip.open(name) as member:
                headers[name] = _read_header(member, path, name[:-4])
        self._members = [n[:-4] for n in names]
        self._stacked: _StackedMember | None = None
        ranks = {name[:-4]: len(h.shape) for name, h in headers.items()}
        if any(r == 3 for r in ranks.values()):
            if len(names) != 1:
                bad = next(m for m, r in ranks.items() if r == 3)
                raise TrajectoryFileError(
                    path,
                    "an .npz holds either one stacked (N, T, n) array or one (T, n) array per "
                    f"trajectory; member {bad!r} is 3-D but the archive has {len(names)} members",
                    column=bad,
                )
            header = headers[names[0]]
            n, length, width = header.shape
            try:
                self.dtype = float_dtype(header.dtype, "the stacked array")
            except TypeError as exc:
                raise TrajectoryFileError(path, str(exc), column=self._members[0]) from None
            self._stacked = _StackedMember(self._zip, names[0], header, path)
            self.lengths = np.full(n, length, dtype=np.int64)
            self.channels = np.full(n, width, dtype=np.int64)
            self.problems = {}
            self.ids = None
            return
        self.problems = {}
        lengths, widths, dtypes = [], [], []
        for i, name in enumerate(names):
            header = headers[name]
            member = name[:-4]
            shape = header.shape
            problem = None
            if header.dtype.kind not in "biuf" or len(shape) not in (1, 2):
                problem = (
                    f"member {member!r} is not a numeric (T, n) array (dtype {header.dtype}, "
                    f"shape {shape})"
                )
            if problem is not None:
                self.problems[i] = problem
                lengths.append(0)
                widths.append(0)
            else:
                dtypes.append(header.dtype)
                lengths.append(shape[0])
                widths.append(1 if len(shape) == 1 else shape[1])
        self.lengths = np.array(lengths, dtype=np.int64)
        self.channels = np.array(widths, dtype=np.int64)
        self.dtype = (
            float_dtype(np.result_type(*dtypes), "trajectories") if dtypes
            else np.dtype(np.float64)
        )
        self.ids = tuple(self._members)
        self._names = names

    def read(self, indices: np.ndarray, steps: int) -> Block:
        with _reading(self.path, "cannot read the .npz archive"):
            return self._read(indices, steps)

    def _read(self, indices: np.ndarray, steps: int) -> Block:
        indices = np.asarray(indices, dtype=np.int64)
        if self._stacked is not None:
            rows = self._stacked.read(int(indices[0]), int(indices[-1]) + 1)
            data = rows[:, :steps]
            return Block.of(data if data.dtype == self.dtype else data.astype(self.dtype),
                            rows[:, steps:])
        arrays = []
        for i in indices:
            name = self._names[int(i)]
            with _reading(self.path, f"member {name[:-4]!r} cannot be read", member=name[:-4]):
                with self._zip.open(name) as member:
                    array = np.lib.format.read_array(member, allow_pickle=False)
            arrays.append(array.reshape(array.shape[0], -1))
        return Block.gather(arrays, steps, self.dtype)

    def close(self) -> None:
        if self._zip is not None:
            self._zip.close()


_READ_ERRORS = (
    OSError, EOFError, ValueError, zipfile.BadZipFile, zlib.error, struct.error,
    SyntaxError, tokenize.TokenError,  # a damaged .npy header (NumPy parses it as Python)
    MemoryError,  # a damaged header claiming a huge shape
    NotImplementedError,  # an unsupported compression method
    RuntimeError,  # zipfile: an encrypted member
)
"""What reading a damaged or foreign file raises (NumPy, zipfile, zlib)."""


@contextlib.contextmanager
def _reading(path: Path, what: str, *, member: str | None = None) -> Iterator[None]:
    """Turn a low-level read error into one `TrajectoryFileError` naming ``path``."""
    try:
        yield
    except TrajectoryFileError:
        raise
    except _READ_ERRORS as exc:
        raise TrajectoryFileError(path, f"{what} ({_reason(exc)})", column=member) from None


def _reason(exc: BaseException) -> str:
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


@dataclass(frozen=True)
class _Header:
    shape: tuple[int, ...]
    fortran: bool
    dtype: np.dtype
    offset: int


class _StackedMember:
    """Sequential reader of a stacked ``(N, T, n)`` member of a zip archive."""

    def __init__(self, archive: zipfile.ZipFile, name: str, header: _Header, path) -> None:
        if header.fortran:
            raise TrajectoryFileError(
                path, "a stacked array in an .npz must be C-ordered, not Fortran-ordered",
                column=name[:-4],
            )
        self._archive = archive
        self._name = name
        self._header = header
        self._stream: IO[bytes] | None = None
        self._position = -1  # trajectory index the stream is at
        self._path = path

    def read(self, lo: int, hi: int) -> np.ndarray:
        _, length, width = self._header.shape
        if self._stream is None or self._position != lo:
            if self._stream is not None:
                self._stream.close()
            self._stream = self._archive.open(self._name)
            row_bytes = length * width * self._header.dtype.itemsize
            self._stream.seek(self._header.offset + lo * row_bytes)
        rows = aligned_empty((hi - lo, length, width), self._header.dtype)
        view = memoryview(rows).cast("B")
        got = 0
        while got < view.nbytes:
            n = self._stream.readinto(view[got:])
            if not n:
                raise TrajectoryFileError(self._path, "the stacked array is truncated")
            got += n
        self._position = hi
        return rows


def _read_header(stream: IO[bytes], path, member: str) -> _Header:
    try:
        version = np.lib.format.read_magic(stream)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(stream)
        else:
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(stream)
    except _READ_ERRORS as exc:
        raise TrajectoryFileError(path, f"member {member!r} is not a .npy array "
                                  f"({_reason(exc)})", column=member) from None
    return _Header(tuple(shape), bool(fortran), np.dtype(dtype), stream.tell())


# ---------------------------------------------------------------------------------------------
# CSV


@dataclass(frozen=True)
class TrajectorySet:
    """Trajectories read from a file, with what the file says about them.

    Attributes:
        source: the trajectories.
        signals: channel names (CSV header), or None when the file has none.
        path: the file.
        dt: the time step in seconds: the one given, or (CSV) the one inferred from the time
            column; None when neither is known (samples are steps).
        notes: what was inferred from the file (e.g. the time step), one sentence each, for
            the user to see.
        time_column: the CSV column the times were read from, or None.
    """

    source: TrajectorySource
    signals: tuple[str, ...] | None
    path: Path
    dt: float | None = None
    notes: tuple[str, ...] = ()
    time_column: str | None = None


ID_COLUMNS = ("id", "trajectory")
"""Header names (any case) recognised as the trajectory id column of a CSV."""
TIME_COLUMNS = ("time", "t")
"""Header names (any case) recognised as the time column (seconds) of a CSV."""


def read_csv(
    path: str | os.PathLike, *, signals: Sequence[str] | None = None, dt: float | None = None,
    id_column: str | None = None, time_column: str | None = None,
) -> TrajectorySet:
    """Read a CSV file: a header row naming the columns, then one row per sample.

    Columns are found by their header names, in any order: the trajectory id (`ID_COLUMNS`,
    or ``id_column``; none: the file is one trajectory), the time in seconds (`TIME_COLUMNS`,
    or ``time_column``; none: samples are steps) and the channels (``signals``, by name;
    default: every other column, in file order). Rows of a trajectory may be interleaved with
    other trajectories' rows; trajectories keep the order of their first row. Within a
    trajectory the times must increase with a constant step (equal to ``dt`` when given; else
    every trajectory's step must agree and is returned as the set's ``dt``). An empty cell or
    ``nan`` in a channel is a missing value: the trajectory is reported invalid, not the file.

    Args:
        path: the file.
        signals: channel columns to use, by header name, in this order.
        dt: expected time step between samples, seconds.
        id_column, time_column: header names of the id and time columns, when they are not
            among the recognised names.

    Returns:
        A `TrajectorySet` over a `ListSource` whose ids are the trajectory ids of the file, with
        the time step (given or inferred) and notes saying what was inferred.

    Raises:
        TrajectoryFileError: unreadable file, no header, a missing or ambiguous column, a cell
            that is not a number, irregular times, or times that disagree with ``dt`` or with
            each other (the message names the row and column).
    """
    path = Path(path)
    try:
        handle = open(path, newline="", encoding="utf-8-sig")  # noqa: SIM115
    except OSError as exc:
        raise TrajectoryFileError(path, exc.strerror or str(exc)) from None
    with handle:
        reader = csv.reader(handle)
        try:
            header = next(reader, None)
            if header is None:
                raise TrajectoryFileError(path, "the file is empty")
            header = [h.strip() for h in header]
            columns = _csv_columns(path, header, signals, id_column, time_column)
            ids, blocks = _csv_rows(path, reader, header, columns)
        except csv.Error as exc:
            raise TrajectoryFileError(path, f"malformed CSV ({exc})", row=reader.line_num) from None
        except UnicodeDecodeError as exc:
            raise TrajectoryFileError(path, f"not a UTF-8 text file ({exc.reason})") from None
    notes = []
    if columns.id is None:
        notes.append(f"{path}: no trajectory id column ({_names(ID_COLUMNS)}): the file is one "
                     "trajectory")
    arrays = []
    steps: list[tuple[float, str, int]] = []  # (step, id, first row) per trajectory
    for key in ids:
        times, rows, first_rows = blocks[key]
        if columns.time is not None:
            step = _check_times(path, np.asarray(times), first_rows, header[columns.time], dt,
                                one_trajectory=columns.id is None)
            if step is not None:
                steps.append((step, key, first_rows[0]))
        arrays.append(np.asarray(rows, dtype=np.float64).reshape(len(rows), len(columns.channels)))
    if columns.time is None:
        if dt is None:
            notes.append(f"{path}: no time column ({_names(TIME_COLUMNS)}): samples are steps")
    elif dt is None and steps:
        dt = _common_step(path, steps, header[columns.time], columns.id)
        notes.append(f"{path}: time step dt = {dt!r} s inferred from column "
                     f"{header[columns.time]!r}")
    return TrajectorySet(
        ListSource(arrays, ids=ids if columns.id is not None else None),
        tuple(header[c] for c in columns.channels), path, dt=dt, notes=tuple(notes),
        time_column=None if columns.time is None else header[columns.time],
    )


@dataclass(frozen=True)
class _Columns:
    id: int | None  # index in the header, or None (one trajectory)
    time: int | None  # or None (samples are steps)
    channels: list[int]


def _names(names: Sequence[str]) -> str:
    return " or ".join(repr(n) for n in names)


def _csv_columns(
    path, header: list[str], signals: Sequence[str] | None, id_column: str | None,
    time_column: str | None,
) -> _Columns:
    if all(_is_number(h) for h in header if h):
        raise TrajectoryFileError(
            path, "the first row must be a header naming the columns (e.g. id,time,x,y), got "
            "numbers", row=1,
        )
    for k, name in enumerate(header):
        if not name:
            raise TrajectoryFileError(path, f"column {k + 1} of the header has no name", row=1)
    duplicates = sorted({n for n in header if header.count(n) > 1})
    if duplicates:
        raise TrajectoryFileError(path, f"columns named more than once: {duplicates}", row=1)
    wanted = set(signals or ())
    columns = ", ".join(header)

    def find(given: str | None, known: Sequence[str], what: str) -> int | None:
        if given is not None:
            if given not in header:
                raise TrajectoryFileError(
                    path, f"no such {what} column (columns: {columns})", row=1, column=given
                )
            return header.index(given)
        found = [k for k, h in enumerate(header) if h.lower() in known and h not in wanted]
        if len(found) > 1:
            both = " and ".join(repr(header[k]) for k in found)
            raise TrajectoryFileError(
                path, f"columns {both} could both be the {what} column; name the one to use "
                f"(--{what}-column)", row=1,
            )
        return found[0] if found else None

    id_index = find(id_column, ID_COLUMNS, "id")
    time_index = find(time_column, TIME_COLUMNS, "time")
    if id_index is not None and id_index == time_index:
        raise TrajectoryFileError(path, "the id and time columns are the same column", row=1,
                                  column=header[id_index])
    special = {id_index, time_index} - {None}
    if signals is None:
        chosen = [k for k in range(len(header)) if k not in special]
        if not chosen:
            raise TrajectoryFileError(
                path, f"no channel column: the header names only the id and time columns "
                f"({columns})", row=1,
            )
        return _Columns(id_index, time_index, chosen)
    chosen = []
    for name in signals:
        if name not in header or header.index(name) in special:
            others = ", ".join(h for k, h in enumerate(header) if k not in special) or "none"
            raise TrajectoryFileError(
                path, f"no such channel column (channel columns: {others})", row=1, column=name,
            )
        chosen.append(header.index(name))
    return _Columns(id_index, time_index, chosen)


def _csv_rows(path, reader, header: list[str], columns: _Columns):
    ids: list[str] = []
    blocks: dict[str, tuple[list[float], list[list[float]], list[int]]] = {}
    width = len(header)
    for fields in reader:
        row = reader.line_num
        if not fields or all(not f.strip() for f in fields):
            continue
        if len(fields) != width:
            raise TrajectoryFileError(
                path, f"expected {width} fields like the header, got {len(fields)}", row=row
            )
        if columns.id is None:
            key = ""
        else:
            key = fields[columns.id].strip()
            if not key:
                raise TrajectoryFileError(path, "empty trajectory id", row=row,
                                          column=header[columns.id])
        time = math.nan
        if columns.time is not None:
            time = _cell(path, fields[columns.time], row, header[columns.time], missing_ok=False)
        values = [_cell(path, fields[c], row, header[c], missing_ok=True)
                  for c in columns.channels]
        block = blocks.get(key)
        if block is None:
            block = blocks[key] = ([], [], [])
            ids.append(key)
        block[0].append(time)
        block[1].append(values)
        block[2].append(row)
    if not ids:
        raise TrajectoryFileError(path, "the file has a header but no data rows", row=2)
    return ids, blocks


def _cell(path, text: str, row: int, column: str, *, missing_ok: bool) -> float:
    text = text.strip()
    if not text:
        if missing_ok:
            return math.nan
        raise TrajectoryFileError(path, "empty cell", row=row, column=column)
    try:
        value = float(text)
    except ValueError:
        raise TrajectoryFileError(path, f"not a number: {text!r}", row=row, column=column) from None
    if not missing_ok and not math.isfinite(value):
        raise TrajectoryFileError(path, f"time must be finite, got {text!r}", row=row,
                                  column=column)
    return value


def _check_times(
    path, times: np.ndarray, rows: list[int], column: str, dt: float | None, *,
    one_trajectory: bool,
) -> float | None:
    """Check one trajectory's times (increasing, evenly spaced, ``dt`` apart when given);
    returns its step, seconds (the mean step, to 12 digits), or None for a single sample."""
    if times.size < 2:
        return None
    hint = (f" (no id column {_names(ID_COLUMNS)}: the file is read as one trajectory)"
            if one_trajectory else "")
    steps = np.diff(times)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0)) + 1
        raise TrajectoryFileError(
            path,
            f"time {float(times[k])!r} does not increase after {float(times[k - 1])!r} (row "
            f"{rows[k - 1]}) within the same trajectory{hint}",
            row=rows[k], column=column,
        )
    expected = float(dt) if dt is not None else float(steps[0])
    off = np.abs(steps - expected) > _time_tolerance(expected, times)
    if np.any(off):
        k = int(np.argmax(off)) + 1
        what = f"dt = {expected!r}" if dt is not None else f"the first step {_round(expected)!r}"
        raise TrajectoryFileError(
            path,
            f"time step {_round(float(steps[k - 1]))!r} from row {rows[k - 1]} differs from "
            f"{what}; samples must be evenly spaced{hint}",
            row=rows[k], column=column,
        )
    return _round(float(times[-1] - times[0]) / (times.size - 1))


def _time_tolerance(step: float, times: np.ndarray) -> float:
    """How far a time step may be from the expected one: relative 1e-6, plus the rounding of
    the times themselves (1e-9 of their magnitude)."""
    return 1e-6 * step + 1e-9 * float(np.max(np.abs(times)))


def _round(step: float) -> float:
    """A step to 12 significant digits (``0.09999999999999999`` -> ``0.1``)."""
    return float(f"{step:.12g}")


def _common_step(path, steps: list[tuple[float, str, int]], column: str, id_index) -> float:
    """The time step every trajectory shares (their steps must agree to 1e-6)."""
    first, first_id, _ = steps[0]
    for step, key, row in steps[1:]:
        if abs(step - first) > 1e-6 * first:
            raise TrajectoryFileError(
                path,
                f"trajectory {key!r} has time step {step!r} but trajectory {first_id!r} has "
                f"{first!r}; every trajectory must have the same step (or give dt)",
                row=row, column=column,
            )
    return first


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


# ---------------------------------------------------------------------------------------------
# Opening files and coercing inputs


def open_trajectories(
    path: str | os.PathLike, *, signals: Sequence[str] | None = None, dt: float | None = None,
    id_column: str | None = None, time_column: str | None = None,
) -> TrajectorySet:
    """Open a ``.npy`` (memory-mapped), ``.npz`` or ``.csv`` trajectory file.

    Args:
        path: the file; its extension picks the format.
        signals: for CSV, the channel columns to use by header name (default: all but the id
            and time columns). Ignored for NumPy files (their channels have no names).
        dt: the time step in seconds (CSV: checked against the time column).
        id_column, time_column: for CSV, header names of the id and time columns when they
            are not among `ID_COLUMNS` and `TIME_COLUMNS` (`read_csv`).

    Raises:
        TrajectoryFileError: missing or unreadable file, unknown extension, or bad contents.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise TrajectoryFileError(
            path, f"unknown trajectory format {suffix or '(no extension)'!r}; use one of "
            f"{', '.join(SUFFIXES)}"
        )
    if not path.exists():
        raise TrajectoryFileError(path, "no such file")
    if path.is_dir():
        raise TrajectoryFileError(path, "is a directory, not a file")
    if suffix == ".csv":
        return read_csv(path, signals=signals, dt=dt, id_column=id_column,
                        time_column=time_column)
    if suffix == ".npz":
        return TrajectorySet(NpzSource(path), None, path, dt=dt)
    if path.stat().st_size == 0:
        raise TrajectoryFileError(path, "not a readable .npy array (the file is empty)")
    with _reading(path, "not a readable .npy array"):
        array = np.load(path, mmap_mode="r", allow_pickle=False)
    if not isinstance(array, np.ndarray):  # np.load opens a zip archive whatever its name
        array.close()
        raise TrajectoryFileError(path, "not a readable .npy array (it is an .npz archive)")
    if array.ndim != 3:
        raise TrajectoryFileError(
            path, f"expected an array of shape (N, T, n), got shape {array.shape}"
        )
    try:
        source = ArraySource(array)
    except TypeError as exc:
        raise TrajectoryFileError(path, str(exc)) from None
    return TrajectorySet(source, None, path, dt=dt)


def as_source(trajectories: object) -> TrajectorySource:
    """Coerce what `stljax.verification.pipeline.verify` accepts into a `TrajectorySource`.

    Args:
        trajectories: a `TrajectorySource`; a ``(N, T, n)`` array (NumPy, memmap or JAX); a
            list or tuple of ``(T_i, n_i)`` arrays; or a path to a ``.npy``, ``.npz`` or
            ``.csv`` file.

    Raises:
        TrajectoryFileError: a path that cannot be read.
        ValueError: an array that is not ``(N, T, n)``; TypeError: anything else.
    """
    if isinstance(trajectories, TrajectorySource):
        return trajectories
    if isinstance(trajectories, TrajectorySet):
        return trajectories.source
    if isinstance(trajectories, str | os.PathLike):
        return open_trajectories(trajectories).source
    if isinstance(trajectories, list | tuple):
        return ListSource(trajectories)
    if hasattr(trajectories, "shape") and hasattr(trajectories, "dtype"):
        array = np.asarray(trajectories) if not isinstance(trajectories, np.ndarray) else (
            trajectories
        )
        return ArraySource(array)
    raise TypeError(
        "trajectories must be a (N, T, n) array, a list of (T, n) arrays, a path or a "
        f"TrajectorySource, got {type(trajectories).__name__}"
    )


