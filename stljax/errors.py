"""Exception types of `stljax`: one per kind of problem, all subclasses of `ValueError`."""

from __future__ import annotations

import os


class FormulaError(ValueError):
    """A formula node was built with invalid arguments (bad interval, empty conjunction, ...)."""


class RegionError(ValueError):
    """A region is degenerate or malformed (NaN, too few or collinear vertices, bad shapes)."""


class SignalError(ValueError):
    """A signal does not fit a formula: wrong rank, too few channels, too short for the horizon."""


class ParseError(ValueError):
    """A specification string could not be parsed.

    Attributes:
        message: what is wrong, without location.
        source: the full source text.
        line: 1-based line number of the offending character.
        column: 1-based column number of the offending character.
    """

    def __init__(self, message: str, source: str, position: int) -> None:
        self.message = message
        self.source = source
        self.position = max(0, min(position, len(source)))
        before = source[: self.position]
        self.line = before.count("\n") + 1
        line_start = before.rfind("\n") + 1
        self.column = self.position - line_start + 1
        line_end = source.find("\n", line_start)
        self.source_line = source[line_start : line_end if line_end >= 0 else len(source)]
        caret = " " * (self.column - 1) + "^"
        super().__init__(
            f"{message} (line {self.line}, column {self.column})\n  {self.source_line}\n  {caret}"
        )


class RegionsFileError(ValueError):
    """A regions file cannot be read; names the file and the region or key at fault.

    Attributes:
        path: the file.
        key: dotted key at fault (``regions.goal.lower``), or None.
        message: what is wrong.
    """

    def __init__(self, path: str | os.PathLike, message: str, *, key: str | None = None) -> None:
        self.path = str(path)
        self.key = key
        self.message = message
        where = self.path if key is None else f"{self.path}, [{key}]"
        super().__init__(f"{where}: {message}")


class TrajectoryFileError(ValueError):
    """A trajectory file cannot be read.

    Attributes:
        path: the file.
        message: what is wrong, without location.
        row: 1-based row of a CSV file (the header is row 1), or None.
        column: column name (CSV) or archive member (NPZ) at fault, or None.
    """

    def __init__(
        self, path: str | os.PathLike, message: str, *, row: int | None = None,
        column: str | None = None,
    ) -> None:
        self.path = str(path)
        self.message = message
        self.row = row
        self.column = column
        where = [self.path]
        if row is not None:
            where.append(f"row {row}")
        if column is not None:
            where.append(f"column {column!r}")
        super().__init__(f"{', '.join(where)}: {message}")
