"""MILP back ends: one `Solver` interface, HiGHS (default) and Gurobi, each in its own module.

May import: planners.milp.encoding, the root helpers (plan, errors, progress); nothing else of
planners.milp.
"""

from __future__ import annotations

from planners.errors import SolverUnavailableError
from planners.milp.encoding.base import ModelArrays
from planners.milp.solvers.base import SolveLimits
from planners.milp.solvers.base import SolveOutcome
from planners.milp.solvers.base import Solver

#: The back ends by name (``MilpOptions.solver``, ``MpcOptions.solver``, ``--solver``).
SOLVERS = ("highs", "gurobi")
#: Their names in messages.
SOLVER_LABELS = {"highs": "HiGHS", "gurobi": "Gurobi"}


def check_solver(name: str) -> None:
    """Raise ValueError for an unknown name, `SolverUnavailableError` when the back end cannot
    run here (package or licence missing): before any work is done."""
    if name not in SOLVERS:
        raise ValueError(f"solver must be one of {', '.join(SOLVERS)}, got {name!r}")
    if name == "gurobi":
        from planners.milp.solvers.gurobi import environment

        environment()


def open_solver(name: str, arrays: ModelArrays, *, verbose: bool = False) -> Solver:
    """A `Solver` of back end ``name`` holding ``arrays``."""
    check_solver(name)
    if name == "gurobi":
        from planners.milp.solvers.gurobi import GurobiSolver

        return GurobiSolver(arrays, verbose=verbose)
    from planners.milp.solvers.highs import HighsSolver

    return HighsSolver(arrays, verbose=verbose)


__all__ = ["SOLVERS", "SOLVER_LABELS", "SolveLimits", "SolveOutcome", "Solver",
           "SolverUnavailableError", "check_solver", "open_solver"]
