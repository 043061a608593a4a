"""Printing verification results: the summary table, and per-trajectory rows in CSV or JSON.

`ResultWriter` writes one row per trajectory as chunks finish (and flushes), so an interrupted
run keeps the rows it finished. Row fields:

``trajectory`` (id in the input file, or index), ``index`` (position in the input), ``status``,
``robustness`` (the shortest decimal that reads back as the computed value in the computation's
dtype: ``0.1``, not ``0.10000000149011612``, for float32), ``critical_step``,
``critical_time`` (seconds; only with ``dt``), ``critical_predicate`` (text), ``reason`` (why
invalid).

* ``.csv``: a header, then one line per row; robustness ``nan`` where invalid.
* ``.json``: ``{"spec": ..., "trajectories": [rows...], "summary": {...}}``; the rows are
  streamed, the summary is written at the end. Non-finite robustness is written as ``null``
  (NaN) or the strings ``"inf"``/``"-inf"`` (JSON has no infinities).
* ``.jsonl``: one JSON object per line, rows only.
* ``.parquet``: one row group per chunk (pyarrow, ``stlkit[fleet]``); robustness float64 (NaN
  where invalid), missing steps and times null. An interrupted run's file is closed with the
  rows finished, so it reads back.

Rows of tables (`stljax.fleet`) name their ``file`` (when several files were read) and the
``row`` of their first sample in it instead of the ``index``, so they join back onto a fleet's
metadata.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Iterator
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from stljax.language.formula import Formula
from stljax.language.printing import to_string
from stljax.verification.diagnostics import critical_predicates
from stljax.verification.diagnostics import predicate_label
from stljax.verification.results import ChunkResult
from stljax.verification.results import Status
from stljax.verification.results import Summary
from stljax.verification.results import VerificationResult

__all__ = ["OUTPUT_SUFFIXES", "ResultWriter", "format_summary"]

OUTPUT_SUFFIXES = (".csv", ".json", ".jsonl", ".parquet")

_FIELDS = (
    "trajectory", "index", "status", "robustness", "critical_step", "critical_time",
    "critical_predicate", "reason",
)


def format_summary(
    result: VerificationResult, summary: Summary, *, dt: float | None = None,
    signals: Sequence[str] | None = None,
) -> str:
    """The summary table and the worst trajectories, as printed by ``stljax verify``."""
    names = signals if signals is not None else result.signals
    n = max(summary.n, 1)
    lines = [f"specification  {to_string(result.formula, names)}"]
    lines.append(f"trajectories   {summary.n}")
    for label, count in (
        ("satisfied", summary.satisfied),
        ("boundary", summary.boundary),
        ("violated", summary.violated),
        ("invalid", summary.invalid),
    ):
        line = f"  {label:<12} {count:>10}  {_percent(count, n):>6}"
        if label == "invalid" and summary.invalid_reasons:
            line += "  (" + ", ".join(f"{k}: {v}" for k, v in summary.invalid_reasons.items()) + ")"
        lines.append(line)
    if summary.minimum is None:
        lines.append("robustness     no valid trajectory")
    else:
        lines.append(
            f"robustness     min {summary.minimum:.6g}   median {summary.median:.6g}   "
            f"max {summary.maximum:.6g}   (over {summary.n - summary.invalid} valid)"
        )
    if summary.worst:
        lines.append("")
        lines.append(f"worst {len(summary.worst)} trajectories")
        table = [("trajectory", "robustness", "status", "critical time", "critical predicate")]
        for i in summary.worst:
            table.append((
                result.label(i),
                f"{result.robustness[i]:.6g}",
                Status(int(result.status[i])).label,
                _time_text(int(result.critical_time[i]), dt),
                result.critical_label(i) if names is None else _label(result, i, names),
            ))
        lines.extend(_columns(table))
    invalid = np.flatnonzero(result.status == Status.INVALID)
    if invalid.size:
        lines.append("")
        shown = invalid[:5]
        more = f" (first {len(shown)} of {invalid.size})" if invalid.size > len(shown) else ""
        lines.append(f"invalid trajectories{more}")
        lines.extend(f"  {result.label(int(i))}: {result.reason(int(i))}" for i in shown)
    return "\n".join(lines)


def _percent(count: int, n: int) -> str:
    """``count`` of ``n`` in percent, to 0.1; never 0.0% for a count above 0 nor 100.0%
    for one below ``n`` (so the table cannot contradict its counts)."""
    share = 100.0 * count / n
    if 0 < count and share < 0.05:
        return "<0.1%"
    if count < n and share >= 99.95:
        return ">99.9%"
    return f"{share:.1f}%"


def _label(result: VerificationResult, i: int, names: Sequence[str]) -> str:
    k = int(result.critical_predicate[i])
    return result.critical_label(i) if k < 0 else predicate_label(result.predicates[k], names)


def _time_text(step: int, dt: float | None) -> str:
    if step < 0:
        return "-"
    return f"step {step}" if dt is None else f"{step * dt:.6g} s (step {step})"


def _columns(rows: list[tuple[str, ...]]) -> list[str]:
    widths = [max(len(row[c]) for row in rows) for c in range(len(rows[0]))]
    out = []
    for row in rows:
        cells = [row[0].rjust(widths[0]), row[1].rjust(widths[1])]
        cells += [cell.ljust(w) for cell, w in zip(row[2:], widths[2:], strict=True)]
        out.append("  " + "  ".join(cells).rstrip())
    return out


class ResultWriter:
    """Writes per-trajectory rows to ``.csv``, ``.json`` or ``.jsonl`` as chunks finish.

    Args:
        path: output file (its extension picks the format; the parent directory must exist).
        formula: the verified formula (for the JSON header and the predicate texts).
        ids: trajectory labels, or None for indices.
        signals: channel names for printing predicates and reasons.
        dt: sampling period, seconds; adds the ``critical_time`` column.
        tables: rows come from tables: a ``row`` column instead of ``index``.
        files: and from several files: a ``file`` column first.

    Raises:
        ValueError: unknown extension; OSError: the file cannot be created; ImportError:
            ``.parquet`` without pyarrow.
    """

    def __init__(
        self, path: str | os.PathLike, *, formula: Formula, ids: Sequence[str] | None = None,
        signals: Sequence[str] | None = None, dt: float | None = None, tables: bool = False,
        files: bool = False,
    ) -> None:
        self.path = Path(path)
        self.kind = self.path.suffix.lower()
        if self.kind not in OUTPUT_SUFFIXES:
            raise ValueError(
                f"{self.path}: unknown output format {self.kind or '(no extension)'!r}; use one "
                f"of {', '.join(OUTPUT_SUFFIXES)}"
            )
        self.ids = ids
        self.signals = None if signals is None else tuple(signals)
        self.dt = dt
        self.labels = [predicate_label(p, self.signals) for p in critical_predicates(formula)]
        fields = [f for f in _FIELDS if f != "critical_time" or dt is not None]
        if tables:
            fields[fields.index("index")] = "row"
        self.fields = (["file"] if files else []) + fields
        self.rows = 0
        self.single = False  # the results are float32 (from the chunks written)
        if self.kind == ".parquet":
            self.handle = _ParquetRows(self.path, self.fields)
            return
        self.handle = open(self.path, "w", newline="", encoding="utf-8")  # noqa: SIM115
        if self.kind == ".csv":
            csv.writer(self.handle).writerow(self.fields)
        elif self.kind == ".json":
            spec = json.dumps(to_string(formula, self.signals))
            self.handle.write(f'{{\n"spec": {spec},\n"dt": {json.dumps(dt)},\n"trajectories": [')
        self.handle.flush()

    def write(
        self, part: ChunkResult, *, ids: Sequence[str] | None = None,
        files: Sequence[str] | None = None, rows: np.ndarray | None = None,
    ) -> None:
        """Append the rows of one chunk (in the chunk's order) and flush; ``ids``, ``files``
        and ``rows`` (first rows in their files) label this chunk's rows when given (tables:
        a task's), else its indices label them."""
        buffer = io.StringIO()
        self.single = part.dtype == np.float32
        if self.kind == ".parquet":
            self.handle.write(self._columns(part, ids, files, rows))
            self.rows += len(part)
            return
        rows = self._rows(part, ids, files, rows)
        if self.kind == ".csv":
            writer = csv.writer(buffer)
            for row in rows:
                writer.writerow([_csv_value(row[f]) for f in self.fields])
        else:
            for row in rows:
                text = json.dumps({f: _json_value(row[f]) for f in self.fields}, allow_nan=False)
                if self.kind == ".json":
                    buffer.write(("\n" if self.rows == 0 else ",\n") + text)
                else:
                    buffer.write(text + "\n")
                self.rows += 1
        self.handle.write(buffer.getvalue())
        self.handle.flush()

    def close(self, summary: Summary | None = None) -> None:
        """Finish the file (the JSON summary needs ``summary``; None leaves it out)."""
        if self.handle.closed:
            return
        if self.kind == ".parquet":
            self.handle.close()
            return
        if self.kind == ".json":
            self.handle.write("\n]")
            if summary is not None:
                text = json.dumps(_summary_json(summary, single=self.single))
                self.handle.write(',\n"summary": ' + text)
            self.handle.write("\n}\n")
        self.handle.close()

    def _rows(self, part: ChunkResult, ids=None, files=None, rows=None) -> Iterator[dict]:
        single = self.single
        for k, i in enumerate(part.indices.tolist()):
            status = Status(int(part.status[k]))
            step = int(part.critical_time[k])
            predicate = int(part.critical_predicate[k])
            yield {
                "file": files[k] if files is not None else "",
                "trajectory": self._id(k, i, ids),
                "index": i,
                "row": int(rows[k]) if rows is not None else i,
                "status": status.label,
                "robustness": _shortest(float(part.robustness[k]), single=single),
                "critical_step": step if step >= 0 else None,
                "critical_time": (
                    None if step < 0 or self.dt is None else round(step * self.dt, 9)
                ),
                "critical_predicate": self.labels[predicate] if predicate >= 0 else "",
                "reason": part.reason(k, self.signals) if status == Status.INVALID else "",
            }


    def _id(self, k: int, i: int, ids) -> str:
        if ids is not None:
            return ids[k]
        return self.ids[i] if self.ids is not None else str(i)

    def _columns(self, part: ChunkResult, ids, files, rows) -> dict[str, object]:
        """One chunk as columns (the Parquet row group)."""
        steps = part.critical_time
        found = steps >= 0
        invalid = part.status == Status.INVALID
        labels = np.array(self.labels + [""], dtype=object)
        columns = {
            "file": list(files) if files is not None else [""] * len(part),
            "trajectory": [self._id(k, i, ids) for k, i in enumerate(part.indices.tolist())],
            "index": part.indices,
            "row": np.asarray(rows if rows is not None else part.indices, dtype=np.int64),
            "status": [Status(int(v)).label for v in part.status.tolist()],
            "robustness": np.asarray(part.robustness, dtype=np.float64),
            "critical_step": (steps, ~found),
            "critical_time": (np.round(steps * (self.dt or 0.0), 9), ~found),
            "critical_predicate": labels[part.critical_predicate].tolist(),
            "reason": [part.reason(k, self.signals) if invalid[k] else ""
                       for k in range(len(part))],
        }
        return {name: columns[name] for name in self.fields}


class _ParquetRows:
    """A Parquet file written one row group per chunk (`ResultWriter`)."""

    def __init__(self, path: Path, fields: list[str]) -> None:
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:  # pragma: no cover - the test extra installs it
            raise ImportError("--out .parquet needs pyarrow: pip install 'stlkit[fleet]'") from None
        self.pa = pa
        kinds = {"file": pa.string(), "trajectory": pa.string(), "index": pa.int64(),
                 "row": pa.int64(), "status": pa.string(), "robustness": pa.float64(),
                 "critical_step": pa.int64(), "critical_time": pa.float64(),
                 "critical_predicate": pa.string(), "reason": pa.string()}
        self.schema = pa.schema([(name, kinds[name]) for name in fields])
        self.writer = pq.ParquetWriter(path, self.schema)
        self.closed = False

    def write(self, columns: dict[str, object]) -> None:
        pa = self.pa
        arrays = []
        for field in self.schema:
            value = columns[field.name]
            if isinstance(value, tuple):  # (values, null mask)
                arrays.append(pa.array(value[0], type=field.type, mask=value[1]))
            else:
                arrays.append(pa.array(value, type=field.type))
        self.writer.write_table(pa.Table.from_arrays(arrays, schema=self.schema))

    def flush(self) -> None:
        """Row groups are on disk once written; the footer comes with `close`."""

    def close(self) -> None:
        if not self.closed:
            self.writer.close()
            self.closed = True


def _shortest(value: float | None, *, single: bool) -> float | None:
    """``value``, or for a float32 result the float of its shortest float32 decimal (which
    ``repr`` then prints with at most 9 digits, and which reads back as the same float32);
    a value that is no float32 (a median, the mean of two) is kept as it is."""
    if not single or value is None or not math.isfinite(value):
        return value
    if float(np.float32(value)) != value:
        return value
    return float(str(np.float32(value)))


def _csv_value(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _json_value(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return value


def _summary_json(summary: Summary, *, single: bool = False) -> dict:
    return {
        "n": summary.n,
        "satisfied": summary.satisfied,
        "boundary": summary.boundary,
        "violated": summary.violated,
        "invalid": summary.invalid,
        "invalid_reasons": summary.invalid_reasons,
        "robustness_min": _json_value(_shortest(summary.minimum, single=single)),
        "robustness_median": _json_value(_shortest(summary.median, single=single)),
        "robustness_max": _json_value(_shortest(summary.maximum, single=single)),
        "worst": list(summary.worst),
    }
