"""The HiGHS back end (the default): one `highspy.Highs` per model, passed in one call.

HiGHS is a required dependency, so this back end is always there; the model-building LPs
(value cuts, `planners.milp.tighten`) use HiGHS on every back end, so the model is the same
whichever solver runs the MIP.
"""

from __future__ import annotations

import contextlib

import highspy
import numpy as np

from planners.errors import SolverError
from planners.milp.encoding.base import ModelArrays
from planners.milp.solvers.base import IncumbentHook
from planners.milp.solvers.base import SolveLimits
from planners.milp.solvers.base import SolveOutcome
from planners.milp.solvers.base import Solver
from planners.milp.solvers.base import quiet_stdout
from planners.plan import PlanStatus
from planners.progress import watch_highs

_MS = HIGHS_STATUS = highspy.HighsModelStatus
_STATUS = {
    _MS.kOptimal: PlanStatus.OPTIMAL,
    _MS.kModelEmpty: PlanStatus.OPTIMAL,
    _MS.kInfeasible: PlanStatus.INFEASIBLE,
    _MS.kUnboundedOrInfeasible: PlanStatus.INFEASIBLE,
    _MS.kUnbounded: PlanStatus.UNBOUNDED,
    _MS.kTimeLimit: PlanStatus.TIME_LIMIT,
    _MS.kIterationLimit: PlanStatus.ITERATION_LIMIT,
    _MS.kSolutionLimit: PlanStatus.SOLUTION_LIMIT,
    _MS.kObjectiveBound: PlanStatus.FEASIBLE,
    _MS.kObjectiveTarget: PlanStatus.FEASIBLE,
    _MS.kInterrupt: PlanStatus.INTERRUPTED,
    _MS.kHighsInterrupt: PlanStatus.INTERRUPTED,
    _MS.kMemoryLimit: PlanStatus.MEMORY_LIMIT,
    _MS.kNotset: PlanStatus.ERROR,
    _MS.kLoadError: PlanStatus.ERROR,
    _MS.kModelError: PlanStatus.ERROR,
    _MS.kPresolveError: PlanStatus.ERROR,
    _MS.kSolveError: PlanStatus.ERROR,
    _MS.kPostsolveError: PlanStatus.ERROR,
    _MS.kUnknown: PlanStatus.ERROR,
}


def plan_status(model_status: highspy.HighsModelStatus) -> PlanStatus:
    """The `PlanStatus` of a HiGHS model status (every member of the enum is mapped)."""
    return _STATUS.get(model_status, PlanStatus.ERROR)


_BANNER_SHOWN = False
_THREADS = [0]  # the thread count HiGHS's global scheduler was started with (0: HiGHS's choice)


def use_threads(threads: int | None) -> int:
    """HiGHS's ``threads`` option; restarts its global scheduler when the count changes."""
    wanted = 0 if threads is None else int(threads)
    if wanted < 0:
        raise ValueError(f"threads must be >= 1, got {threads}")
    if wanted != _THREADS[0]:
        highspy.Highs.resetGlobalScheduler(True)
        _THREADS[0] = wanted
    return wanted


def new_highs(verbose: bool = False) -> highspy.Highs:
    """A `highspy.Highs` with its console output off unless ``verbose``."""
    global _BANNER_SHOWN
    with quiet_stdout(not verbose and not _BANNER_SHOWN):
        h = highspy.Highs()
    _BANNER_SHOWN = True
    h.setOptionValue("output_flag", bool(verbose))
    return h


def highs_lp(arrays: ModelArrays, cost: np.ndarray, col_lower: np.ndarray,
             col_upper: np.ndarray) -> highspy.HighsLp:
    """The continuous part of ``arrays`` as a HiGHS LP (rowwise matrix) with these columns."""
    lp = highspy.HighsLp()
    lp.num_col_, lp.num_row_ = arrays.n_cols, arrays.n_rows
    lp.col_cost_, lp.col_lower_, lp.col_upper_ = cost, col_lower, col_upper
    lp.row_lower_, lp.row_upper_ = arrays.row_lower, arrays.row_upper
    lp.a_matrix_.format_ = highspy.MatrixFormat.kRowwise
    lp.a_matrix_.num_col_, lp.a_matrix_.num_row_ = arrays.n_cols, arrays.n_rows
    lp.a_matrix_.start_ = arrays.row_start.astype(np.int32)
    lp.a_matrix_.index_ = arrays.row_index.astype(np.int32)
    lp.a_matrix_.value_ = arrays.row_value
    return lp


def check(status, what: str, allow_warning: bool = False) -> None:
    """Raise `SolverError` unless a HiGHS call returned kOk (or kWarning when allowed)."""
    if status == highspy.HighsStatus.kOk:
        return
    if allow_warning and status == highspy.HighsStatus.kWarning:
        return
    raise SolverError(f"HiGHS {what} failed with status {status.name}")


class HighsSolver(Solver):
    """A `Solver` on one `highspy.Highs` (``self.highs``)."""

    name = "highs"

    def __init__(self, arrays: ModelArrays, *, verbose: bool = False) -> None:
        self.verbose = bool(verbose)
        self.highs = new_highs(verbose)
        lp = highs_lp(arrays, arrays.col_cost, arrays.col_lower, arrays.col_upper)
        if np.any(arrays.col_integer):
            integrality = np.asarray(arrays.col_integer, bool).astype(np.int32)
            lp.integrality_ = [highspy.HighsVarType(int(v)) for v in integrality]
        # A warning (e.g. entries below 1e-9 that HiGHS drops) is not an error.
        check(self.highs.passModel(lp), "passModel", allow_warning=True)
        self._integer = np.asarray(arrays.col_integer, bool).copy()

    def set_col_bounds(self, cols, lower, upper) -> None:
        check(self.highs.changeColsBounds(cols.size, cols, lower, upper), "changeColsBounds")

    def set_row_bounds(self, rows, lower, upper) -> None:
        check(self.highs.changeRowsBounds(rows.size, rows, lower, upper), "changeRowsBounds")

    def set_integrality(self, cols, integer) -> None:
        integer = np.asarray(integer, bool)
        check(self.highs.changeColsIntegrality(cols.size, cols, integer.astype(np.uint8)),
              "changeColsIntegrality")
        self._integer[cols] = integer

    def set_start(self, values) -> None:
        idx = np.arange(values.size, dtype=np.int32)
        check(self.highs.setSolution(idx.size, idx, np.asarray(values, float)), "setSolution",
              allow_warning=True)

    def solve(self, limits: SolveLimits, *, watch: bool = False, maximise: bool = False,
              on_incumbent: IncumbentHook | None = None) -> SolveOutcome:
        h = self.highs
        opts: dict[str, object] = {"output_flag": self.verbose,
                                   "time_limit": float(limits.time_limit),
                                   "threads": use_threads(limits.threads)}
        if limits.mip_rel_gap is not None:
            opts["mip_rel_gap"] = float(limits.mip_rel_gap)
        if limits.mip_abs_gap is not None:
            opts["mip_abs_gap"] = float(limits.mip_abs_gap)
        opts.update(limits.options)
        for name, value in opts.items():
            check(h.setOptionValue(name, value), f"setOptionValue({name!r})")

        def record(event) -> None:
            data = event.data_out
            on_incumbent(float(data.running_time), float(data.objective_function_value))

        if on_incumbent is not None:
            h.cbMipImprovingSolution.subscribe(record)
        try:
            with watch_highs(h, maximise=maximise) if watch else contextlib.nullcontext():
                check(h.run(), "run", allow_warning=True)
        finally:
            if on_incumbent is not None:
                h.cbMipImprovingSolution.unsubscribe(record)
        return self._outcome()

    def solve_quietly(self, time_limit: float,
                      limits: SolveLimits | None = None) -> SolveOutcome:
        h = self.highs
        if limits is not None:  # the first run starts HiGHS's scheduler: with this count
            check(h.setOptionValue("threads", use_threads(limits.threads)), "setOptionValue")
        h.setOptionValue("output_flag", False)
        h.setOptionValue("time_limit", float(time_limit))
        h.run()
        return self._outcome()

    def _outcome(self) -> SolveOutcome:
        h = self.highs
        status = h.getModelStatus()
        info = h.getInfo()
        has_solution = info.primal_solution_status == highspy.kSolutionStatusFeasible
        values = np.array(h.getSolution().col_value) if has_solution else None
        mip = bool(self._integer.any())
        objective = float(info.objective_function_value) if has_solution else None
        if mip:
            bound = float(info.mip_dual_bound)
        else:  # an LP solved to optimality is its own bound
            bound = objective if status == _MS.kOptimal else None
        return SolveOutcome(
            status=plan_status(status), status_text=h.modelStatusToString(status),
            values=values, objective=objective, bound=bound,
            gap=float(info.mip_gap) if mip and has_solution else None,
            nodes=int(info.mip_node_count) if mip else 0)

    def forget(self) -> None:
        self.highs.clearSolver()

    def write(self, path: str) -> None:
        check(self.highs.writeModel(str(path)), "writeModel", allow_warning=True)
