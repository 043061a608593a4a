"""Checks of command-line options shared by the ``planners`` commands, run before any solve."""

from __future__ import annotations

import os
from pathlib import Path


def figure_path_problem(path: str) -> str | None:
    """What is wrong with ``path`` as a figure to write (None: nothing).

    The name must end in a format matplotlib writes (``.png``, ``.pdf``, ``.svg``...), must not
    be a folder, and its folder must exist and be writable; checked before a long solve so
    that its result is not lost at the end.
    """
    from matplotlib.backend_bases import FigureCanvasBase

    target = Path(path)
    if target.is_dir():
        return f"cannot write {path}: it is a folder"
    formats = FigureCanvasBase.get_supported_filetypes()
    suffix = target.suffix.lower().lstrip(".")
    if suffix not in formats:
        shown = ", ".join(f".{f}" for f in ("png", "pdf", "svg") if f in formats)
        what = f"unsupported figure format {target.suffix!r}" if suffix else "no file extension"
        return f"cannot write {path}: {what} (use {shown}, ...)"
    folder = target.parent
    if not folder.is_dir():
        return f"cannot write {path}: no folder {str(folder)!r}"
    if not os.access(folder, os.W_OK) or (target.exists() and not os.access(target, os.W_OK)):
        return f"cannot write {path}: permission denied"
    return None


def threads_problem(threads: int | None) -> str | None:
    """What is wrong with a ``--threads`` value (None: nothing)."""
    if threads is not None and threads < 1:
        return f"--threads must be a positive integer, got {threads}"
    return None
