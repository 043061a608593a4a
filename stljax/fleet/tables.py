"""Tables of trajectories: Parquet files (one, a directory or a glob), Arrow tables and pandas
DataFrames, in long or wide form, read in pieces of bounded size.

* **Long form**: one row per sample. An id column (`ID_COLUMNS`, or ``id_column``; without one
  a table is one trajectory, named after its file), a time column in seconds (`TIME_COLUMNS`,
  or ``time_column``; a timestamp or duration column is converted to seconds; without one
  samples are steps) and one column per channel, matched **by name** (``signals``; default:
  every other numeric column, in schema order; `stljax.fleet.run.verify` passes the names the
  formula was parsed with). A trajectory's rows may be interleaved with
  other trajectories' rows within a piece; they keep the order of their first row.
* **Wide form**: one row per trajectory; the channels (and the time, if any) are list columns.

A piece is a run of a file's row groups (or an in-memory table). A trajectory belongs to the
piece that holds its first row and is read whole, across the following row groups when it
spans them, so memory is bounded by the piece, not by the file.

Times: within a trajectory they must increase by the time step ``dt`` (within 1e-6 of it, plus
1e-9 of the times' magnitude, as for CSV). ``dt`` is the one given, else the mean step of the
first trajectory with two samples (`infer_dt`, said in a note); a trajectory out of step is
invalid with the row that broke it (`stljax.verification.results.Invalid.BAD_INPUT`), not the
run. Rows count from 0, as in pandas and Arrow.

Values keep their dtype: float32 and float64 columns are read as they are (a mix gives
float64), integer columns become float64, a null is a missing sample (NaN: the trajectory is
invalid with the step and channel).
"""

from __future__ import annotations

import glob
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stljax.dtypes import float_dtype
from stljax.errors import TrajectoryFileError
from stljax.verification.trajectories import ArraySource
from stljax.verification.trajectories import ListSource
from stljax.verification.trajectories import TrajectorySource
from stljax.verification.trajectories import aligned_empty
from stljax.verification.trajectory_files import ID_COLUMNS
from stljax.verification.trajectory_files import TIME_COLUMNS

__all__ = [
    "PARQUET_SUFFIXES",
    "Piece",
    "TableLayout",
    "Tables",
    "is_table",
    "open_tables",
    "read_pieces",
]

PARQUET_SUFFIXES = (".parquet", ".pq")
"""File extensions read as Parquet (a directory is searched for them, recursively)."""

FLEET_EXTRA = "stlkit[fleet]"


def require_pyarrow():
    """The `pyarrow` module, or ImportError naming the extra that installs it."""
    try:
        import pyarrow
        import pyarrow.parquet  # noqa: F401
    except ImportError:  # pragma: no cover - the test extra installs it
        raise ImportError(
            f"reading tables needs pyarrow: pip install '{FLEET_EXTRA}'"
        ) from None
    return pyarrow


@dataclass(frozen=True)
class TableLayout:
    """How to read a table: which columns hold what, and the time step.

    Attributes:
        signals: channel columns, by name, in this order (default: every numeric column but
            the id and time columns, in the first table's schema order).
        id_column: the trajectory id column (default: one of `ID_COLUMNS`, any case).
        time_column: the time column, seconds (default: one of `TIME_COLUMNS`, any case).
        dt: the time step, seconds (default: inferred from the time column, `infer_dt`).
    """

    signals: tuple[str, ...] | None = None
    id_column: str | None = None
    time_column: str | None = None
    dt: float | None = None


@dataclass(frozen=True, eq=False)
class Piece:
    """Rows of one file (row groups ``first .. stop - 1``) or one in-memory table.

    Attributes:
        label: the file, relative to the input directory (or as given), or ``"table"``.
        path: the file, or None for an in-memory ``table``.
        row_groups: ``(first, stop)``, or None for the whole file or table.
        nbytes: uncompressed bytes of its rows (task sizing).
        table: the in-memory table (Arrow), or None.
        first_row: row of the in-memory table's first row in the table it was cut from.
    """

    label: str
    path: str | None
    row_groups: tuple[int, int] | None
    nbytes: int
    table: object = None
    first_row: int = 0


@dataclass(frozen=True, eq=False)
class Tables:
    """Trajectory tables opened for verification (`open_tables`).

    Attributes:
        pieces: the pieces, in input order (files sorted by path).
        signals: the channel names (given, or from the first table's schema).
        id_column, time_column: the columns found (None: absent).
        dt: the time step, seconds (given or inferred), or None (no time column).
        dtype: the channels' dtype (float32 only when every channel column of every file is).
        wide: the channels are list columns (one row per trajectory).
        several_files: the pieces come from more than one file (results name the file).
        notes: what was inferred, one sentence each.
    """

    pieces: tuple[Piece, ...]
    signals: tuple[str, ...]
    id_column: str | None
    time_column: str | None
    dt: float | None
    dtype: np.dtype
    wide: bool
    several_files: bool
    notes: tuple[str, ...] = ()

    @property
    def layout(self) -> TableLayout:
        """The layout every piece is read with (columns and ``dt`` fixed)."""
        return TableLayout(self.signals, self.id_column, self.time_column, self.dt)


def is_table(source: object) -> bool:
    """Whether ``source`` is read by this module: an Arrow table or record batch, a pandas
    DataFrame, or a path (or glob) to Parquet files or a directory of them."""
    if isinstance(source, str | os.PathLike):
        text = os.fspath(source)
        path = Path(text)
        return (path.suffix.lower() in PARQUET_SUFFIXES or path.is_dir()
                or glob.has_magic(text))
    kind = type(source)
    module = kind.__module__.split(".")[0]
    return (module == "pyarrow" and kind.__name__ in ("Table", "RecordBatch")) or (
        module == "pandas" and kind.__name__ == "DataFrame"
    )


# ---------------------------------------------------------------------------------------------
# Opening: files, schemas, columns, dt


DEFAULT_PIECE_BYTES = 64 * 2**20
"""Uncompressed bytes of rows per piece of a large file (whole row groups: at least one)."""


def open_tables(
    source: object, layout: TableLayout = TableLayout(), *,
    piece_bytes: int = DEFAULT_PIECE_BYTES,
) -> Tables:
    """Find the pieces of ``source`` and fix how they are read.

    Reads only the files' footers (schemas, row groups), and the first piece's id and time
    columns when ``dt`` must be inferred.

    Args:
        source: a Parquet file, a directory (searched recursively for `PARQUET_SUFFIXES`), a
            glob, an Arrow table or record batch, or a pandas DataFrame.
        layout: the columns and time step (`TableLayout`).
        piece_bytes: a file larger than this is split into pieces of whole row groups.

    Raises:
        TrajectoryFileError: no file, an unreadable first file, a column that is missing
            from the first table or ambiguous, no channel column, or a bad ``dt``.
        ImportError: pyarrow is not installed (names the extra).
    """
    pa = require_pyarrow()
    import pyarrow.parquet as pq

    pieces: list[Piece] = []
    if isinstance(source, str | os.PathLike):
        files = _parquet_files(source)
        root = _root(source)
        schemas, first_error, where = [], None, None
        for path in files:
            label = str(path.relative_to(root)) if root is not None else str(path)
            try:
                metadata = pq.read_metadata(path)
            except (OSError, pa.ArrowException) as exc:
                first_error = first_error or TrajectoryFileError(
                    path, f"not a readable Parquet file ({str(exc).strip()})")
                pieces.append(Piece(label, str(path), None, 0))  # its rows say why when read
                continue
            schemas.append(metadata.schema.to_arrow_schema())
            where = where or path
            pieces.extend(_file_pieces(label, str(path), metadata, piece_bytes))
        if not schemas:
            raise first_error
        first = schemas[0]
    else:
        table = _as_arrow(source)
        pieces.append(Piece("table", None, None, int(table.nbytes), table))
        schemas, first, where = [table.schema], table.schema, "the table"
    columns = _columns(first, layout, where)
    if columns.id is None and not columns.wide:  # a file is one trajectory: read it whole
        pieces = _whole_files(pieces)
    signals = columns.signals
    dtype = _channel_dtype(schemas, signals)
    notes = []
    if columns.id is None:
        notes.append(f"{where}: no trajectory id column ({_names(ID_COLUMNS)}): each "
                     f"{'row' if columns.wide else 'table'} is one trajectory")
    dt = layout.dt
    if dt is not None:
        dt = float(dt)
        if not (np.isfinite(dt) and dt > 0):
            raise TrajectoryFileError(where, f"dt must be a positive number of seconds, got {dt}")
    if columns.time is None:
        if dt is None:
            notes.append(f"{where}: no time column ({_names(TIME_COLUMNS)}): samples are steps")
    elif dt is None:
        fixed = TableLayout(signals, columns.id, columns.time, None)
        readable = next(p for p in pieces if p.path is None or p.path == str(where))
        dt, origin = infer_dt(readable, fixed, columns.wide)
        if dt is not None:
            notes.append(f"time step dt = {dt!r} s inferred from column {columns.time!r} "
                         f"({origin}); every trajectory is checked against it")
    return Tables(
        pieces=tuple(pieces), signals=signals, id_column=columns.id, time_column=columns.time,
        dt=dt, dtype=dtype, wide=columns.wide,
        several_files=len({p.label if p.path is None else p.path for p in pieces}) > 1,
        notes=tuple(notes),
    )


def _root(source) -> Path | None:
    """The directory file labels are relative to: the directory given, or a glob's part
    before its first pattern (None for one file: its label is the path as given)."""
    text = os.fspath(source)
    if Path(text).is_dir():
        return Path(text)
    if not glob.has_magic(text):
        return None
    parts = []
    for part in Path(text).parts:
        if glob.has_magic(part):
            break
        parts.append(part)
    return Path(*parts) if parts else Path(".")


def _parquet_files(source) -> list[Path]:
    text = os.fspath(source)
    path = Path(text)
    if path.is_dir():
        files = sorted(p for p in path.rglob("*") if p.suffix.lower() in PARQUET_SUFFIXES
                       and p.is_file())
        if not files:
            raise TrajectoryFileError(path, f"the directory holds no {'/'.join(PARQUET_SUFFIXES)}"
                                      " file")
        return files
    if glob.has_magic(text):
        files = sorted(Path(p) for p in glob.glob(text, recursive=True) if Path(p).is_file())
        if not files:
            raise TrajectoryFileError(text, "no file matches the pattern")
        return files
    if not path.exists():
        raise TrajectoryFileError(path, "no such file")
    return [path]


def _as_arrow(source):
    import pyarrow as pa

    if isinstance(source, pa.RecordBatch):
        return pa.Table.from_batches([source])
    if isinstance(source, pa.Table):
        return source
    return pa.Table.from_pandas(source, preserve_index=False)  # a DataFrame (is_table)


def _whole_files(pieces: list[Piece]) -> list[Piece]:
    """One piece per file (the pieces of a split file merged)."""
    merged: dict[object, Piece] = {}
    for piece in pieces:
        key = piece.path if piece.path is not None else id(piece)
        if key in merged:
            before = merged[key]
            piece = Piece(before.label, before.path, None, before.nbytes + piece.nbytes)
        elif piece.row_groups is not None:
            piece = Piece(piece.label, piece.path, None, piece.nbytes)
        merged[key] = piece
    return list(merged.values())


def _file_pieces(label: str, path: str, metadata, piece_bytes: int) -> list[Piece]:
    groups = metadata.num_row_groups
    sizes = [metadata.row_group(g).total_byte_size for g in range(groups)]
    if groups <= 1 or sum(sizes) <= piece_bytes:
        return [Piece(label, path, None, int(sum(sizes)))]
    pieces, first, size = [], 0, 0
    for g, nbytes in enumerate(sizes):
        if g > first and size + nbytes > piece_bytes:
            pieces.append(Piece(label, path, (first, g), size))
            first, size = g, 0
        size += nbytes
    pieces.append(Piece(label, path, (first, groups), size))
    return pieces


@dataclass(frozen=True)
class _Columns:
    id: str | None
    time: str | None
    signals: tuple[str, ...]
    wide: bool


def _names(names: Sequence[str]) -> str:
    return " or ".join(repr(n) for n in names)


def _columns(schema, layout: TableLayout, where) -> _Columns:
    import pyarrow as pa

    header = list(schema.names)
    duplicates = sorted({n for n in header if header.count(n) > 1})
    if duplicates:
        raise TrajectoryFileError(where, f"columns named more than once: {duplicates}")
    wanted = set(layout.signals or ())
    listed = ", ".join(header)

    def find(given: str | None, known: Sequence[str], what: str) -> str | None:
        if given is not None:
            if given not in header:
                raise TrajectoryFileError(where, f"no such {what} column (columns: {listed})",
                                          column=given)
            return given
        found = [h for h in header if h.lower() in known and h not in wanted]
        if len(found) > 1:
            raise TrajectoryFileError(
                where, f"columns {' and '.join(map(repr, found))} could both be the {what} "
                f"column; name the one to use (--{what}-column)",
            )
        return found[0] if found else None

    id_name = find(layout.id_column, ID_COLUMNS, "id")
    time_name = find(layout.time_column, TIME_COLUMNS, "time")
    if id_name is not None and id_name == time_name:
        raise TrajectoryFileError(where, "the id and time columns are the same column",
                                  column=id_name)
    special = {id_name, time_name}
    if layout.signals is None:
        chosen = tuple(h for h in header if h not in special
                       and _numeric(_value_type(schema.field(h).type)))
        if not chosen:
            raise TrajectoryFileError(
                where, f"no numeric channel column besides the id and time columns ({listed})"
            )
    else:
        chosen = tuple(layout.signals)
        for name in chosen:
            if name not in header or name in special:
                others = ", ".join(h for h in header if h not in special) or "none"
                raise TrajectoryFileError(
                    where, f"no such channel column (channel columns: {others})", column=name
                )
    kinds = {name: schema.field(name).type for name in chosen}
    wide = {name for name, kind in kinds.items() if _is_list(kind)}
    if wide and len(wide) != len(chosen):
        flat = sorted(set(chosen) - wide)
        raise TrajectoryFileError(
            where, f"channels {sorted(wide)} are list columns (one row per trajectory) but "
            f"{flat} are not; a table is long (one row per sample) or wide, not both",
        )
    for name, kind in kinds.items():
        if not _numeric(_value_type(kind)):
            raise TrajectoryFileError(where, f"channel column holds {kind}, not numbers",
                                      column=name)
    if time_name is not None:
        kind = schema.field(time_name).type
        if bool(wide) != _is_list(kind):
            raise TrajectoryFileError(
                where, f"the time column is {'not ' if wide else ''}a list column but the "
                f"channels {'are' if wide else 'are not'}", column=time_name,
            )
        if not (_numeric(_value_type(kind)) or _is_time(_value_type(kind))):
            raise TrajectoryFileError(where, f"time column holds {kind}, not numbers or times",
                                      column=time_name)
    del pa
    return _Columns(id_name, time_name, chosen, bool(wide))


def _is_list(kind) -> bool:
    import pyarrow as pa

    return pa.types.is_list(kind) or pa.types.is_large_list(kind) or (
        pa.types.is_fixed_size_list(kind))


def _value_type(kind):
    return kind.value_type if _is_list(kind) else kind


def _numeric(kind) -> bool:
    import pyarrow as pa

    return pa.types.is_floating(kind) or pa.types.is_integer(kind) or pa.types.is_boolean(kind)


def _is_time(kind) -> bool:
    import pyarrow as pa

    return pa.types.is_timestamp(kind) or pa.types.is_duration(kind)


def _channel_dtype(schemas, signals: Sequence[str]) -> np.dtype:
    """float64 unless every channel column of every schema is float32 (or float16)."""
    dtypes = []
    for schema in schemas:
        for name in signals:
            if name in schema.names:
                kind = _value_type(schema.field(name).type)
                if _numeric(kind):
                    dtypes.append(float_dtype(kind.to_pandas_dtype(), f"column {name!r}"))
    return np.result_type(*dtypes) if dtypes else np.dtype(np.float64)


def infer_dt(piece: Piece, layout: TableLayout, wide: bool) -> tuple[float | None, str]:
    """The mean time step of the first trajectory with two samples (rounded to 12 digits),
    and where it was read; None when no trajectory of the piece has two samples."""
    table = _read_table(piece, [c for c in (layout.id_column, layout.time_column) if c],
                        ids=None if wide else layout.id_column)
    if wide:
        times = table.column(layout.time_column).combine_chunks()
        for i in range(len(times)):
            values = times[i].values
            if values is not None and len(values) >= 2:
                t = _seconds(values)
                return _round((t[-1] - t[0]) / (len(t) - 1)), f"{piece.label}, row {i}"
        return None, ""
    t = _seconds(table.column(layout.time_column))
    codes, names = _id_codes(table, layout.id_column)
    starts, order = _runs(codes)
    if order is not None:
        t, codes = t[order], codes[order]
    ends = np.append(starts[1:], len(codes))
    for s, e in zip(starts.tolist(), ends.tolist(), strict=True):
        if e - s >= 2:
            name = names[codes[s]] if names is not None else piece.label
            return _round((t[e - 1] - t[s]) / (e - s - 1)), f"trajectory {name!r} of {piece.label}"
    return None, ""


def _round(step: float) -> float:
    return float(f"{float(step):.12g}")


# ---------------------------------------------------------------------------------------------
# Reading pieces


@dataclass(frozen=True, eq=False)
class PieceTrajectories:
    """The trajectories of some pieces, ready for `stljax.verification.pipeline.verify`.

    Attributes:
        source: the trajectories (faulty ones in ``source.faults``).
        ids: ``(N,)`` trajectory ids.
        files: ``(N,)`` the label of each trajectory's piece.
        first_rows: ``(N,)`` int64 row of each trajectory's first sample in its file (-1:
            unknown).
    """

    source: TrajectorySource
    ids: tuple[str, ...]
    files: tuple[str, ...]
    first_rows: np.ndarray


@dataclass
class _Read:
    label: str
    ids: list[str]
    arrays: list[np.ndarray]  # (T_i, n) each; or one (N, T, n) in `stacked`
    stacked: np.ndarray | None
    faults: dict[int, str]
    first_rows: list[int]


def read_pieces(pieces: Sequence[Piece], layout: TableLayout, *, wide: bool,
                dtype: np.dtype) -> PieceTrajectories:
    """Read pieces into one source (one ``(N, T, n)`` array when every trajectory has the
    same length, else a ragged list). A piece that cannot be read, or lacks a column, makes
    its trajectories (or, when even its ids cannot be read, one entry for the file) invalid
    with the reason; it does not raise."""
    import pyarrow as pa

    reads = []
    for piece in pieces:
        try:
            reads.append(_read_piece(piece, layout, wide=wide, dtype=dtype))
        except (TrajectoryFileError, OSError, pa.ArrowException) as exc:
            reads.append(_failed(piece, layout, _message(exc), dtype))
    return _combine(reads, len(layout.signals), dtype)


def _message(exc: BaseException) -> str:
    if isinstance(exc, TrajectoryFileError):
        return exc.message if exc.column is None else f"column {exc.column!r}: {exc.message}"
    if isinstance(exc, OSError) and exc.strerror:
        return f"cannot read the file: {exc.strerror}"
    return f"cannot read the file ({str(exc).strip() or type(exc).__name__})"


def _failed(piece: Piece, layout: TableLayout, message: str, dtype) -> _Read:
    """Every trajectory of a piece that cannot be read, by id if the ids can be read."""
    ids = [piece.label]
    if layout.id_column is not None:
        try:
            table = _read_table(piece, [layout.id_column], ids=layout.id_column)
            codes, names = _id_codes(table, layout.id_column)
            _, first = np.unique(codes, return_index=True)  # ids in order of their first row
            ids = [names[codes[i]] if codes[i] >= 0 else "" for i in np.sort(first)] or ids
        except Exception:  # noqa: BLE001 - the first message says what is wrong
            pass
    n = len(layout.signals)
    empty = np.empty((0, n), dtype)
    return _Read(piece.label, ids, [empty] * len(ids), None,
                 dict.fromkeys(range(len(ids)), message), [-1] * len(ids))


def _read_table(piece: Piece, names: list[str], *, ids: str | None = None):
    """The piece's rows, ``names`` columns only. ``ids``: the id column of a long table,
    ``names[0]``; a piece of a split file then owns the trajectories whose first row it holds
    (its row groups, without the rows of a trajectory begun before them, with the rest of its
    last one). A string id column is read dictionary-encoded (no hashing of the ids)."""
    return _read_rows(piece, names, ids=ids)[0]


def _read_rows(piece: Piece, names: list[str], *, ids: str | None = None):
    """`_read_table`, and the row of its first row in the file."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    if piece.path is None:
        table = piece.table
        missing = [c for c in names if c not in table.column_names]
        if missing:
            raise TrajectoryFileError("table", "no such column", column=missing[0])
        return table.select(names), piece.first_row
    if not Path(piece.path).exists():
        raise OSError(2, "no such file", piece.path)
    handle = pq.ParquetFile(piece.path, read_dictionary=[ids] if ids is not None else None)
    present = handle.schema_arrow.names
    missing = [c for c in names if c not in present]
    if missing:
        raise TrajectoryFileError(piece.path, f"no such column (columns: {', '.join(present)})",
                                  column=missing[0])
    if piece.row_groups is None:
        return handle.read(columns=names), 0
    first, stop = piece.row_groups
    table = handle.read_row_groups(range(first, stop), columns=names)
    metadata = handle.metadata
    offset = sum(metadata.row_group(g).num_rows for g in range(first))
    if ids is None:  # one row per trajectory (wide): any row group boundary is a cut
        return table, offset
    return _own_rows(handle, table, first, stop, names, pa, offset)


def _own_rows(handle, table, first: int, stop: int, names: list[str], pa, offset: int):
    """A split file's pieces own the trajectories whose first row they hold."""
    id_name = names[0]  # the id column comes first (`_read_piece`)
    if first > 0:
        before = handle.read_row_group(first - 1, columns=[id_name]).column(0)
        if len(before):
            skip = _leading(table.column(0), before[-1])
            table, offset = table.slice(skip), offset + skip
    groups = handle.metadata.num_row_groups
    if stop < groups and table.num_rows:
        last, extra, group = table.column(0)[-1], [], stop
        while group < groups:
            rows = handle.read_row_group(group, columns=names)
            k = _leading(rows.column(0), last)
            if k:
                extra.append(rows.slice(0, k))
            if k < rows.num_rows:
                break
            group += 1
        if extra:
            table = pa.concat_tables([table, *extra])
    return table, offset


def _leading(column, value) -> int:
    """How many first entries of ``column`` equal ``value``."""
    import pyarrow.compute as pc

    if not value.is_valid:
        return 0
    same = pc.fill_null(pc.equal(column, value), False).to_numpy(zero_copy_only=False)
    return int(same.size if same.all() else np.argmin(same))


def _read_piece(piece: Piece, layout: TableLayout, *, wide: bool, dtype) -> _Read:
    names = [c for c in (layout.id_column, layout.time_column) if c] + list(layout.signals)
    table, offset = _read_rows(piece, names, ids=None if wide else layout.id_column)
    schema = _columns(table.schema, layout, piece.path or "table")  # the same columns, checked
    if schema.wide != wide:
        raise TrajectoryFileError(piece.path or "table",
                                  "wide (list columns) where the first table is long, or "
                                  "long where it is wide")
    if wide:
        return _read_wide(piece, table, layout, dtype, offset)
    return _read_long(piece, table, layout, dtype, offset)


def _id_codes(table, id_column: str | None) -> tuple[np.ndarray, list[str] | None]:
    """Per-row int64 codes numbered in order of first appearance (-1: null id), and the ids
    they stand for (None without an id column: every row is code 0)."""
    import pyarrow as pa
    import pyarrow.compute as pc

    if id_column is None:
        return np.zeros(table.num_rows, dtype=np.int64), None
    column = table.column(id_column)
    if pa.types.is_dictionary(column.type):  # read dictionary-encoded: its codes as they are
        column = table.select([id_column]).unify_dictionaries().column(0)
        dictionary = column.chunk(0).dictionary if column.num_chunks else pa.array([], pa.string())
        codes = np.concatenate([c.indices.to_numpy(zero_copy_only=False) for c in column.chunks]
                               ) if column.num_chunks else np.zeros(0)
        if column.null_count:
            valid = np.concatenate([c.is_valid().to_numpy(zero_copy_only=False)
                                    for c in column.chunks])
            codes = np.where(valid, np.nan_to_num(codes), -1)
        return codes.astype(np.int64), [str(v) for v in dictionary.to_pylist()]
    encoded = pc.dictionary_encode(column.combine_chunks())  # codes: order of first appearance
    codes = encoded.indices.to_numpy(zero_copy_only=False)
    codes = np.where(np.isnan(codes), -1, codes).astype(np.int64) if codes.dtype.kind == "f" else (
        codes.astype(np.int64))
    return codes, [str(v) for v in encoded.dictionary.to_pylist()]


def _runs(codes: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """Start rows of each trajectory's rows, and the row order that makes every trajectory's
    rows consecutive (None: they already are)."""
    if codes.size == 0:
        return np.zeros(0, dtype=np.int64), None
    starts = np.flatnonzero(np.r_[True, codes[1:] != codes[:-1]])
    if np.unique(codes[starts]).size == starts.size:
        return starts, None
    _, first, inverse = np.unique(codes, return_index=True, return_inverse=True)
    rank = np.empty(first.size, dtype=np.int64)
    rank[np.argsort(first)] = np.arange(first.size)  # trajectories by their first row
    order = np.argsort(rank[inverse.reshape(-1)], kind="stable")
    sorted_codes = codes[order]
    return np.flatnonzero(np.r_[True, sorted_codes[1:] != sorted_codes[:-1]]), order


def _seconds(column) -> np.ndarray:
    """A numeric, timestamp or duration column as float64 seconds (null: NaN)."""
    import pyarrow as pa

    kind = column.type
    if _is_time(kind):
        scale = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}[kind.unit]
        ticks = column.cast(pa.int64()).to_numpy(zero_copy_only=False)
        return ticks.astype(np.float64) * scale
    return np.asarray(column.to_numpy(zero_copy_only=False), dtype=np.float64)


def _channels(table, signals: Sequence[str], dtype, rows: int) -> np.ndarray:
    """``(rows, n)`` channel values (null: NaN), 64-byte aligned."""
    data = aligned_empty((rows, len(signals)), dtype)
    for j, name in enumerate(signals):
        column = table.column(name)
        values = column.to_numpy(zero_copy_only=False) if rows else np.empty(0)
        data[:, j] = values
    return data


def _read_long(piece: Piece, table, layout: TableLayout, dtype, offset: int) -> _Read:
    codes, names = _id_codes(table, layout.id_column)
    starts, order = _runs(codes)
    rows = np.arange(table.num_rows, dtype=np.int64) + offset
    data = _channels(table, layout.signals, dtype, table.num_rows)
    times = None if layout.time_column is None else _seconds(table.column(layout.time_column))
    if order is not None:
        data, rows, codes = data[order], rows[order], codes[order]
        times = None if times is None else times[order]
    ends = np.append(starts[1:], codes.size) if starts.size else starts
    faults = {}
    null_ids = np.flatnonzero(codes[starts] < 0)
    for k in null_ids.tolist():
        faults[k] = f"empty trajectory id (row {rows[starts[k]]})"
    if times is not None and layout.dt is not None:
        faults.update(_time_faults(times, rows, starts, ends, layout.dt))
    elif times is not None:  # no dt: one trajectory of single samples, nothing to check
        faults.update(_time_faults(times, rows, starts, ends, None))
    ids = ([piece.label] if names is None else
           [names[c] if c >= 0 else "" for c in codes[starts].tolist()])
    lengths = ends - starts
    stacked = None
    if order is None and lengths.size and (lengths == lengths[0]).all():
        stacked = data.reshape(lengths.size, int(lengths[0]), len(layout.signals))
        arrays = []
    else:
        arrays = [data[s:e] for s, e in zip(starts.tolist(), ends.tolist(), strict=True)]
    return _Read(piece.label, ids, arrays, stacked, faults, rows[starts].tolist())


def _time_faults(times, rows, starts, ends, dt) -> dict[int, str]:
    """Trajectory -> why its times are bad (not finite, not increasing, out of step)."""
    faults: dict[int, str] = {}
    bad_time = np.flatnonzero(~np.isfinite(times))
    run_of_row = np.repeat(np.arange(starts.size), np.diff(np.append(starts, times.size)))
    for r in bad_time[np.unique(run_of_row[bad_time], return_index=True)[1]].tolist():
        faults[int(run_of_row[r])] = f"time must be finite, got {times[r]!r} (row {rows[r]})"
    if times.size < 2:
        return faults
    steps = np.diff(times)
    within = np.ones(steps.size, dtype=bool)
    later = starts[1:]
    within[later[later > 0] - 1] = False  # the step from one trajectory to the next
    backwards = within & ~(steps > 0) & np.isfinite(steps)
    magnitude = np.maximum.reduceat(np.abs(np.nan_to_num(times)),
                                    np.minimum(starts, times.size - 1))
    off = np.zeros(steps.size, dtype=bool)
    if dt is not None:
        tolerance = 1e-6 * dt + 1e-9 * magnitude[run_of_row[1:]]
        off = within & np.isfinite(steps) & (np.abs(steps - dt) > tolerance)
    bad = np.flatnonzero(backwards | off)
    runs = run_of_row[bad + 1]
    for k, position in zip(*np.unique(runs, return_index=True), strict=True):
        if int(k) in faults:
            continue
        i = int(bad[position]) + 1  # the row that broke the trajectory
        if backwards[i - 1]:
            faults[int(k)] = (f"time {times[i]!r} (row {rows[i]}) does not increase after "
                              f"{times[i - 1]!r} (row {rows[i - 1]})")
        else:
            faults[int(k)] = (f"time step {_round(steps[i - 1])!r} s at row {rows[i]} differs "
                              f"from dt = {dt!r} s; samples must be evenly spaced")
    return faults


def _read_wide(piece: Piece, table, layout: TableLayout, dtype, offset: int) -> _Read:
    import pyarrow.compute as pc

    n = table.num_rows
    codes, names = _id_codes(table, layout.id_column)
    ids = ([f"{piece.label}[{i + offset}]" for i in range(n)] if names is None else
           [names[c] if c >= 0 else "" for c in codes.tolist()])
    faults: dict[int, str] = {}
    for k in np.flatnonzero(codes < 0).tolist():
        faults[k] = f"empty trajectory id (row {k + offset})"
    lengths, values = {}, {}
    for name in (*layout.signals, *([layout.time_column] if layout.time_column else [])):
        column = table.column(name).combine_chunks()
        lengths[name] = pc.fill_null(pc.list_value_length(column), -1).to_numpy(
            zero_copy_only=False).astype(np.int64)
        values[name] = column
    first = lengths[layout.signals[0]]
    for name, counts in lengths.items():
        for k in np.flatnonzero(counts < 0).tolist():
            faults.setdefault(k, f"no samples: column {name!r} is null (row {k + offset})")
        for k in np.flatnonzero((counts != first) & (counts >= 0) & (first >= 0)).tolist():
            faults.setdefault(k, f"column {name!r} has {counts[k]} samples but "
                                 f"{layout.signals[0]!r} has {first[k]} (row {k + offset})")
    width = len(layout.signals)
    if not all((np.maximum(c, 0) == np.maximum(first, 0)).all() for c in lengths.values()):
        return _read_wide_rows(piece, values, layout, dtype, offset, ids, faults, first)
    counts = np.maximum(first, 0)
    data = aligned_empty((int(counts.sum()), width), dtype)
    for j, name in enumerate(layout.signals):  # the lists' values, all rows at once
        data[:, j] = values[name].flatten().to_numpy(zero_copy_only=False)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    if layout.time_column:
        times = _seconds(values[layout.time_column].flatten())
        rows = np.repeat(np.arange(n, dtype=np.int64) + offset, counts)
        for k, text in _time_faults(times, rows, starts, starts + counts, layout.dt).items():
            faults.setdefault(k, text)
    first_rows = (np.arange(n) + offset).tolist()
    if n and (counts == counts[0]).all():
        return _Read(piece.label, ids, [], data.reshape(n, int(counts[0]), width), faults,
                     first_rows)
    arrays = [data[s:s + c] for s, c in zip(starts.tolist(), counts.tolist(), strict=True)]
    return _Read(piece.label, ids, arrays, None, faults, first_rows)


def _read_wide_rows(piece, values, layout, dtype, offset, ids, faults, first) -> _Read:
    """`_read_wide` row by row, where channels disagree on some row's sample count."""
    arrays = []
    for k in range(len(ids)):
        length = int(max(first[k], 0)) if k not in faults else 0
        array = aligned_empty((length, len(layout.signals)), dtype)
        for j, name in enumerate(layout.signals):
            if length:
                array[:, j] = values[name][k].values.to_numpy(zero_copy_only=False)
        arrays.append(array)
        if layout.time_column and length >= 1:
            t = _seconds(values[layout.time_column][k].values)
            rows = np.full(t.size, k + offset, dtype=np.int64)
            found = _time_faults(t, rows, np.zeros(1, dtype=np.int64), np.array([t.size]),
                                 layout.dt)
            if found:
                faults[k] = found[0]
    return _Read(piece.label, ids, arrays, None, faults, [k + offset for k in range(len(ids))])


def _combine(reads: list[_Read], width: int, dtype) -> PieceTrajectories:
    ids, files, first_rows, faults = [], [], [], {}
    for read in reads:
        base = len(ids)
        ids.extend(read.ids)
        files.extend([read.label] * len(read.ids))
        first_rows.extend(read.first_rows)
        faults.update((base + k, text) for k, text in read.faults.items())
    shapes = {r.stacked.shape[1:] for r in reads if r.stacked is not None}
    if all(r.stacked is not None or not r.ids for r in reads) and len(shapes) <= 1:
        parts = [r.stacked for r in reads if r.stacked is not None]
        if len(parts) == 1:
            stacked = parts[0]
        else:
            shape = (sum(p.shape[0] for p in parts), *(shapes.pop() if shapes else (0, width)))
            stacked = aligned_empty(shape, dtype)
            if parts:
                np.concatenate(parts, out=stacked)
        source: TrajectorySource = ArraySource(stacked, ids=ids)
    else:
        arrays = []
        for read in reads:
            if read.stacked is not None:
                arrays.extend(read.stacked)
            else:
                arrays.extend(read.arrays)
        source = ListSource(arrays, ids=ids)
    source.faults = faults
    return PieceTrajectories(source, tuple(ids), tuple(files),
                             np.asarray(first_rows, dtype=np.int64))
