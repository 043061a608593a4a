"""Checks of command-line options shared by the ``planners`` commands, run before any solve."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

SOLVER_HELP = ("the MILP solver: highs (default, always installed) or gurobi (pip install "
               "'stlkit[gurobi]' and a Gurobi licence; pip's own licence solves models of up "
               "to 2000 variables and 2000 rows)")


def add_solver_argument(parser: argparse.ArgumentParser) -> None:
    """``--solver {highs,gurobi}``."""
    from planners.milp.solvers import SOLVERS

    parser.add_argument("--solver", choices=SOLVERS, default="highs", help=SOLVER_HELP)


def solver_problem(solver: str) -> str | None:
    """Why ``solver`` cannot run here (package or licence missing; None: it can), checked
    before any work."""
    from planners.errors import SolverUnavailableError
    from planners.milp.solvers import check_solver

    try:
        check_solver(solver)
    except SolverUnavailableError as exc:
        return str(exc)
    return None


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
