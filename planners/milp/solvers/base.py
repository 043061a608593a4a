"""What every MILP back end does: the `Solver` interface and one solve's `SolveOutcome`.

A back end holds one solver model of a `ModelArrays` matrix model (``min c·x``, rows
``row_lower <= A x <= row_upper``, column bounds, binaries) and keeps it between solves: the
receding-horizon MPC changes column bounds, row bounds and integrality in place and solves
again, warm from the solver's own state. Columns and rows keep the indices of the arrays on
every back end (a back end that needs helper columns keeps them out of sight), so
`planners.milp.model.MilpModel` and everything above it read the same values everywhere.
"""

from __future__ import annotations

import abc
import contextlib
import os
import sys
from collections.abc import Callable
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from planners.plan import PlanStatus


@dataclass(frozen=True)
class SolveLimits:
    """How one solve stops.

    Attributes:
        time_limit: seconds (inf: none); the solver then returns its best incumbent.
        threads: solver threads (None: the solver's default).
        mip_rel_gap, mip_abs_gap: stopping gaps (None: the solver's defaults).
        options: the back end's own options by its own names (e.g. HiGHS's
            ``mip_heuristic_run_rins``), applied after the above.
    """

    time_limit: float = float("inf")
    threads: int | None = None
    mip_rel_gap: float | None = None
    mip_abs_gap: float | None = None
    options: tuple[tuple[str, object], ...] = ()


@dataclass(frozen=True)
class SolveOutcome:
    """What one solve found, in the model's own (minimisation) sense.

    Attributes:
        status: the mapped `PlanStatus`; status_text: the solver's own name for it.
        values: ``(n_cols,)`` column values, or None without a feasible solution.
        objective: objective of ``values`` (None without a solution).
        bound: the solver's bound on the optimum (a MIP's dual bound; an LP's optimum).
        gap: relative MIP gap as the solver reports it (None for an LP or without a solution).
        nodes: branch-and-bound nodes.
    """

    status: PlanStatus
    status_text: str
    values: np.ndarray | None
    objective: float | None
    bound: float | None
    gap: float | None
    nodes: int


@contextlib.contextmanager
def quiet_stdout(active: bool = True) -> Iterator[None]:
    """Silence C-level stdout (a solver's banner, or Gurobi's "Interrupt request received"),
    where a command prints its results."""
    if not active:
        yield
        return
    sys.stdout.flush()
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # pragma: no cover - no real stdout
        yield
        return
    saved = os.dup(fd)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(devnull)
        os.close(saved)


#: ``(seconds since the solve started, objective)`` of each improving incumbent.
IncumbentHook = Callable[[float, float], None]


class Solver(abc.ABC):
    """One solver model of a `ModelArrays`, changed in place and solved again.

    Subclasses load the arrays in ``__init__(arrays, verbose=...)``. Index arguments are
    ``int32`` arrays of the arrays' column or row indices; bounds may be ``±inf``.
    """

    #: The back end's name (``MilpOptions.solver``; `SOLVER_LABELS` has its name in words).
    name: str = ""
    #: Whether a MIP re-solve after small changes is quicker from the solver's state of the
    #: last solve and a start than from scratch (the MPC's MIP steps; docs/choices.md).
    warm_mips: bool = True

    @abc.abstractmethod
    def set_col_bounds(self, cols: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> None:
        """Set the bounds of columns ``cols``."""

    @abc.abstractmethod
    def set_row_bounds(self, rows: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> None:
        """Set the bounds (right-hand sides) of rows ``rows``."""

    @abc.abstractmethod
    def set_integrality(self, cols: np.ndarray, integer: np.ndarray) -> None:
        """Make columns ``cols`` integer (True) or continuous (False)."""

    @abc.abstractmethod
    def set_start(self, values: np.ndarray) -> None:
        """A full ``(n_cols,)`` starting solution for the next MIP solve."""

    @abc.abstractmethod
    def solve(self, limits: SolveLimits, *, watch: bool = False, maximise: bool = False,
              on_incumbent: IncumbentHook | None = None) -> SolveOutcome:
        """Solve with the current bounds and integrality.

        Args:
            limits: time limit, threads, gaps and the back end's own options.
            watch: report the solve to the current `planners.progress` monitor (incumbent,
                bound, gap, nodes) and stop it on Ctrl-C (status INTERRUPTED).
            maximise: the model minimises a negated objective: the monitor shows the plan's.
            on_incumbent: called at each improving incumbent.
        """

    @abc.abstractmethod
    def solve_quietly(self, time_limit: float,
                      limits: SolveLimits | None = None) -> SolveOutcome:
        """Solve again for an auxiliary result (a warm start's completion, a polish LP): no
        progress report, this time limit; the thread count of ``limits`` (None: as the last
        solve's)."""

    @abc.abstractmethod
    def forget(self) -> None:
        """Drop the solver's state from earlier solves (basis, incumbents): a cold start."""

    @abc.abstractmethod
    def write(self, path: str) -> None:
        """Write the model with its current bounds (MPS or LP, by the file's suffix)."""
