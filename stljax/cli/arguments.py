"""What the ``stljax`` sub-commands share: the usage error, argument types and the SPEC argument
(the specification text, or a file holding it). Light: no JAX, no NumPy."""

from __future__ import annotations

import argparse
import math
import re
from pathlib import Path


class UsageError(Exception):
    """Bad usage or unreadable input: printed as one line, exit code 2."""


# ---------------------------------------------------------------------------------------------
# Argument types


def positive_float(text: str) -> float:
    """A finite number > 0 (``--dt``)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def count(minimum: int):
    """An argument type: an integer >= ``minimum``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value

    parse.__name__ = "integer"
    return parse


def names(text: str) -> tuple[str, ...]:
    """Comma-separated names, none empty or given twice (``--signals x,y``)."""
    parts = tuple(part.strip() for part in text.split(","))
    if not parts or any(not name for name in parts):
        raise argparse.ArgumentTypeError(f"expected comma-separated names, got {text!r}")
    if len(set(parts)) != len(parts):
        raise argparse.ArgumentTypeError(f"a name is given twice in {text!r}")
    return parts


# ---------------------------------------------------------------------------------------------
# SPEC: a text or a file


def is_file(path: Path) -> bool:
    """Whether ``path`` is an existing file (False for a text too long to be a file name)."""
    try:
        return path.is_file()
    except OSError:  # e.g. a specification too long to be a file name
        return False


_EXTENSION = re.compile(r"\.[A-Za-z][A-Za-z0-9]{0,7}\Z")


def looks_like_path(spec: str) -> bool:
    """A spec argument that names a file rather than holding one: a slash, or a file
    extension at the end (``spec.stl``, ``specs/reach.txt``)."""
    spec = spec.strip()
    return "/" in spec or "\\" in spec or _EXTENSION.search(spec) is not None


def spec_text(spec: str) -> str:
    """The text of the specification file ``spec``; `UsageError` when it cannot be read."""
    try:
        return Path(spec).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"{spec}: cannot read the specification file ({exc})") from None
