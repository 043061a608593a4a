"""Trajectory files: ``.npy`` (memory-mapped), ``.npz`` and ``.csv``, and input coercion.

* ``.npy``: one ``(N, T, n)`` array, opened with ``np.load(mmap_mode="r")`` as an
  `stljax.trajectories.ArraySource` (streamed with bounded memory).
* ``.npz``: one ``(T_i, n_i)`` array per trajectory (`NpzSource` reads a member only when its
  chunk is read), or one stacked ``(N, T, n)`` array (streamed from the archive, compressed or
  not).
* ``.csv``: a header row, then columns trajectory id, time, channels (`read_csv`).

`open_trajectories` picks the reader from the file's extension; `as_source` turns anything
`stljax.verify.verify` accepts into a source. Problems with a file raise
`stljax.trajectories.TrajectoryFileError`, which names the file and where possible the row and
column (or archive member) at fault.
"""

from __future__ import annotations

import csv
import math
import os
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import numpy as np

from stljax.trajectories import ArraySource
from stljax.trajectories import Block
from stljax.trajectories import ListSource
from stljax.trajectories import TrajectoryFileError
from stljax.trajectories import TrajectorySource
from stljax.trajectories import aligned_empty
from stljax.trajectories import float_dtype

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
        try:
            self._zip = zipfile.ZipFile(self.path)
        except (OSError, zipfile.BadZipFile) as exc:
            raise TrajectoryFileError(path, f"not a readable .npz archive ({exc})") from None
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
        indices = np.asarray(indices, dtype=np.int64)
        if self._stacked is not None:
            rows = self._stacked.read(int(indices[0]), int(indices[-1]) + 1)
            data = rows[:, :steps]
            return Block.of(data if data.dtype == self.dtype else data.astype(self.dtype),
                            rows[:, steps:])
        arrays = []
        for i in indices:
            with self._zip.open(self._names[int(i)]) as member:
                array = np.lib.format.read_array(member, allow_pickle=False)
            arrays.append(array.reshape(array.shape[0], -1))
        return Block.gather(arrays, steps, self.dtype)

    def close(self) -> None:
        self._zip.close()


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
    except ValueError as exc:
        raise TrajectoryFileError(path, f"member {member!r} is not a .npy array ({exc})",
                                  column=member) from None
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
    """

    source: TrajectorySource
    signals: tuple[str, ...] | None
    path: Path


def read_csv(
    path: str | os.PathLike, *, signals: Sequence[str] | None = None, dt: float | None = None
) -> TrajectorySet:
    """Read a CSV file: header row, then columns trajectory id, time, channels.

    Rows of a trajectory may be interleaved with other trajectories' rows; trajectories keep the
    order of their first row. Within a trajectory the times must increase with a constant step
    (equal to ``dt`` when given). An empty cell or ``nan`` is a missing value: the trajectory is
    reported invalid, not the file.

    Args:
        path: the file.
        signals: channel columns to use, by header name, in this order; default: every column
            after the first two.
        dt: expected time step between samples, seconds.

    Returns:
        A `TrajectorySet` over a `ListSource` whose ids are the trajectory ids of the file.

    Raises:
        TrajectoryFileError: unreadable file, missing header or column, a cell that is not a
            number, or irregular times (the message names the row and column).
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
            columns = _csv_columns(path, header, signals)
            ids, blocks = _csv_rows(path, reader, header, columns)
        except csv.Error as exc:
            raise TrajectoryFileError(path, f"malformed CSV ({exc})", row=reader.line_num) from None
        except UnicodeDecodeError as exc:
            raise TrajectoryFileError(path, f"not a UTF-8 text file ({exc.reason})") from None
    arrays = []
    for key in ids:
        times, rows, first_rows = blocks[key]
        _check_times(path, np.asarray(times), first_rows, header[1], dt)
        arrays.append(np.asarray(rows, dtype=np.float64).reshape(len(rows), len(columns)))
    return TrajectorySet(
        ListSource(arrays, ids=ids), tuple(header[c] for c in columns), path
    )


def _csv_columns(path, header: list[str], signals: Sequence[str] | None) -> list[int]:
    if len(header) < 3:
        raise TrajectoryFileError(
            path,
            f"the header must name at least 3 columns (trajectory id, time, channels), got "
            f"{header}",
            row=1,
        )
    if all(_is_number(h) for h in header if h):
        raise TrajectoryFileError(
            path, "the first row must be a header (trajectory id, time, channel names), got "
            "numbers", row=1,
        )
    names = header[2:]
    for k, name in enumerate(header):
        if not name:
            raise TrajectoryFileError(path, f"column {k + 1} of the header has no name", row=1)
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise TrajectoryFileError(
            path, f"channel columns named more than once: {duplicates}", row=1
        )
    if signals is None:
        return list(range(2, len(header)))
    chosen = []
    for name in signals:
        if name not in names:
            raise TrajectoryFileError(
                path, f"no such channel column (channel columns: {', '.join(names)})",
                row=1, column=name,
            )
        chosen.append(2 + names.index(name))
    return chosen


def _csv_rows(path, reader, header: list[str], columns: list[int]):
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
        key = fields[0].strip()
        if not key:
            raise TrajectoryFileError(path, "empty trajectory id", row=row, column=header[0])
        time = _cell(path, fields[1], row, header[1], missing_ok=False)
        values = [_cell(path, fields[c], row, header[c], missing_ok=True) for c in columns]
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


def _check_times(path, times: np.ndarray, rows: list[int], column: str, dt: float | None) -> None:
    if times.size < 2:
        return
    steps = np.diff(times)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0)) + 1
        raise TrajectoryFileError(
            path,
            f"time {times[k]!r} does not increase after {times[k - 1]!r} (row {rows[k - 1]}) "
            "within the same trajectory",
            row=rows[k], column=column,
        )
    expected = dt if dt is not None else float(steps[0])
    tolerance = 1e-6 * expected + 1e-9 * np.max(np.abs(times))
    off = np.abs(steps - expected) > tolerance
    if np.any(off):
        k = int(np.argmax(off)) + 1
        what = f"dt = {dt!r}" if dt is not None else f"the first step {expected!r}"
        raise TrajectoryFileError(
            path,
            f"time step {steps[k - 1]!r} from row {rows[k - 1]} differs from {what}; samples "
            "must be evenly spaced",
            row=rows[k], column=column,
        )


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


# ---------------------------------------------------------------------------------------------
# Opening files and coercing inputs


def open_trajectories(
    path: str | os.PathLike, *, signals: Sequence[str] | None = None, dt: float | None = None
) -> TrajectorySet:
    """Open a ``.npy`` (memory-mapped), ``.npz`` or ``.csv`` trajectory file.

    Args:
        path: the file; its extension picks the format.
        signals: for CSV, the channel columns to use by header name (default: all after id and
            time). Ignored for NumPy files (their channels have no names).
        dt: for CSV, the expected time step in seconds.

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
        return read_csv(path, signals=signals, dt=dt)
    if suffix == ".npz":
        return TrajectorySet(NpzSource(path), None, path)
    try:
        array = np.load(path, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise TrajectoryFileError(path, f"not a readable .npy array ({exc})") from None
    if array.ndim != 3:
        raise TrajectoryFileError(
            path, f"expected an array of shape (N, T, n), got shape {array.shape}"
        )
    try:
        source = ArraySource(array)
    except TypeError as exc:
        raise TrajectoryFileError(path, str(exc)) from None
    return TrajectorySet(source, None, path)


def as_source(trajectories: object) -> TrajectorySource:
    """Coerce what `stljax.verify.verify` accepts into a `TrajectorySource`.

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


