"""The Gurobi back end, through `gurobipy` (``pip install 'stlkit[gurobi]'``).

The arrays go in with Gurobi's matrix API (one ``addMVar``, one ``addMConstr``). A row with two
finite, different bounds (a range) becomes ``A_i x - s_i = 0`` with a helper column ``s_i`` in
``[lower, upper]``, kept after the model's own columns and never shown. Gurobi's tolerances are
set to HiGHS's (feasibility 1e-7, integrality 1e-6) so that a plan passes the same exact
re-check on both back ends.

pip's gurobipy carries a size-limited licence (2000 variables and 2000 rows); a model above
it, a missing licence or a missing package raises `SolverUnavailableError` with one line that
says what to do.
"""

from __future__ import annotations

import importlib
import math

import numpy as np
import scipy.sparse as sparse

from planners.errors import SolverError
from planners.errors import SolverUnavailableError
from planners.milp.encoding.base import ModelArrays
from planners.milp.solvers.base import IncumbentHook
from planners.milp.solvers.base import SolveLimits
from planners.milp.solvers.base import SolveOutcome
from planners.milp.solvers.base import Solver
from planners.milp.solvers.base import quiet_stdout
from planners.plan import PlanStatus
from planners.progress import current

#: Gurobi's error numbers this module tells apart.
SIZE_LIMIT_ERRNO = 10010
#: The limits of the size-limited licence that comes with pip's gurobipy.
FREE_LICENCE_LIMITS = "2000 variables and 2000 constraints"
#: Tolerances matching HiGHS's defaults (primal feasibility, MIP integrality).
TOLERANCES = {"FeasibilityTol": 1e-7, "IntFeasTol": 1e-6}
INSTALL_HINT = "pip install 'stlkit[gurobi]'"

# Gurobi's status codes (GRB.Status) -> PlanStatus
_STATUS = {
    1: (PlanStatus.ERROR, "loaded"),
    2: (PlanStatus.OPTIMAL, "optimal"),
    3: (PlanStatus.INFEASIBLE, "infeasible"),
    4: (PlanStatus.INFEASIBLE, "infeasible or unbounded"),
    5: (PlanStatus.UNBOUNDED, "unbounded"),
    6: (PlanStatus.INFEASIBLE, "cutoff"),
    7: (PlanStatus.ITERATION_LIMIT, "iteration limit"),
    8: (PlanStatus.ITERATION_LIMIT, "node limit"),
    9: (PlanStatus.TIME_LIMIT, "time limit"),
    10: (PlanStatus.SOLUTION_LIMIT, "solution limit"),
    11: (PlanStatus.INTERRUPTED, "interrupted"),
    12: (PlanStatus.ERROR, "numeric"),
    13: (PlanStatus.FEASIBLE, "suboptimal"),
    14: (PlanStatus.ERROR, "in progress"),
    15: (PlanStatus.FEASIBLE, "user objective limit"),
    16: (PlanStatus.TIME_LIMIT, "work limit"),
    17: (PlanStatus.MEMORY_LIMIT, "memory limit"),
    18: (PlanStatus.FEASIBLE, "locally optimal"),  # nonlinear models only
    19: (PlanStatus.INFEASIBLE, "locally infeasible"),
}

_ENV: list = []  # one Gurobi environment per process: its licence is checked once


def gurobipy():
    """The `gurobipy` module, or `SolverUnavailableError` saying how to install it."""
    try:
        return importlib.import_module("gurobipy")
    except ImportError:
        raise SolverUnavailableError(
            f"the Gurobi back end needs the gurobipy package: {INSTALL_HINT} (or choose "
            "solver='highs')") from None


def environment():
    """The process's Gurobi environment (console output off), started once."""
    if _ENV:
        return _ENV[0]
    gp = gurobipy()
    try:
        env = gp.Env(empty=True)
        env.setParam("OutputFlag", 0)
        env.start()
    except gp.GurobiError as exc:
        raise SolverUnavailableError(f"Gurobi cannot start: {exc} (Gurobi's licence message; "
                                     "or choose solver='highs')") from None
    _ENV.append(env)
    return env


def _finite(values: np.ndarray, infinity: float) -> np.ndarray:
    return np.clip(np.asarray(values, float), -infinity, infinity)


class GurobiSolver(Solver):
    """A `Solver` on one `gurobipy.Model` (``self.model``)."""

    name = "gurobi"
    warm_mips = False  # full-mode MPC: 1.14 s warm, 0.80 s from scratch (docs/choices.md)

    def __init__(self, arrays: ModelArrays, *, verbose: bool = False) -> None:
        gp = gurobipy()
        self._gp = gp
        self._inf = float(gp.GRB.INFINITY)
        self.verbose = bool(verbose)
        self.n_cols, self.n_rows = arrays.n_cols, arrays.n_rows
        self._has_start = False
        try:
            self._load(arrays)
        except gp.GurobiError as exc:
            raise SolverError(f"Gurobi could not load the model: {exc}") from None

    def _load(self, arrays: ModelArrays) -> None:
        gp, inf = self._gp, self._inf
        model = gp.Model(env=environment())
        model.Params.OutputFlag = int(self.verbose)
        for name, value in TOLERANCES.items():
            model.setParam(name, value)
        lo, hi = arrays.row_lower, arrays.row_upper
        ranged = np.isfinite(lo) & np.isfinite(hi) & (lo != hi)
        n_slack = int(ranged.sum())
        self._slack = np.full(arrays.n_rows, -1, np.int64)
        self._slack[ranged] = arrays.n_cols + np.arange(n_slack)
        types = np.where(np.asarray(arrays.col_integer, bool), "I", "C")
        x = model.addMVar(
            arrays.n_cols + n_slack,
            lb=_finite(np.concatenate([arrays.col_lower, lo[ranged]]), inf),
            ub=_finite(np.concatenate([arrays.col_upper, hi[ranged]]), inf),
            obj=np.concatenate([arrays.col_cost, np.zeros(n_slack)]),
            vtype=np.concatenate([types, np.full(n_slack, "C")]))
        matrix = sparse.csr_matrix(
            (arrays.row_value, arrays.row_index, arrays.row_start),
            shape=(arrays.n_rows, arrays.n_cols))
        if n_slack:
            rows = np.flatnonzero(ranged)
            helper = sparse.csr_matrix((-np.ones(n_slack), (rows, np.arange(n_slack))),
                                       shape=(arrays.n_rows, n_slack))
            matrix = sparse.hstack([matrix, helper], format="csr")
        sense, rhs = self._senses(lo, hi, ranged)
        constrs = model.addMConstr(matrix, x, sense, rhs)
        model.update()
        self.model, self.x = model, x
        self._vars = x.tolist()
        self._constrs = constrs.tolist()

    def _senses(self, lo: np.ndarray, hi: np.ndarray, ranged: np.ndarray):
        """Gurobi's sense and right-hand side of rows with bounds ``lo``, ``hi`` (a ranged
        row: ``= 0``, its helper column holding the bounds)."""
        sense = np.where(lo == hi, "=", np.where(np.isfinite(lo), ">", "<"))
        rhs = np.where(lo == hi, lo, np.where(np.isfinite(lo), lo, hi))
        sense = np.where(ranged, "=", sense)
        rhs = _finite(np.where(ranged, 0.0, rhs), self._inf)
        return sense, rhs

    # -- changes --------------------------------------------------------------------------

    def _select(self, items: list, idx: np.ndarray) -> list:
        return [items[i] for i in idx.tolist()]

    def set_col_bounds(self, cols, lower, upper) -> None:
        chosen = self.x[cols]
        chosen.LB = _finite(lower, self._inf)
        chosen.UB = _finite(upper, self._inf)

    def set_row_bounds(self, rows, lower, upper) -> None:
        lower, upper = np.asarray(lower, float), np.asarray(upper, float)
        slack = self._slack[rows]
        ranged = np.isfinite(lower) & np.isfinite(upper) & (lower != upper)
        bad = ranged & (slack < 0)
        if bad.any():
            raise SolverError(f"the Gurobi back end cannot make row {int(rows[bad][0])} a "
                              "range in place (it was built with one bound or equal bounds)")
        helped = slack >= 0
        if helped.any():
            self.set_col_bounds(slack[helped], lower[helped], upper[helped])
        plain = ~helped
        if plain.any():
            sense, rhs = self._senses(lower[plain], upper[plain], ranged[plain])
            chosen = self._select(self._constrs, rows[plain])
            self.model.setAttr("Sense", chosen, sense.tolist())
            self.model.setAttr("RHS", chosen, rhs.tolist())

    def set_integrality(self, cols, integer) -> None:
        integer = np.asarray(integer, bool)
        self.model.setAttr("VType", self._select(self._vars, cols),
                           np.where(integer, "I", "C").tolist())

    def set_start(self, values) -> None:
        start = np.full(len(self._vars), self._gp.GRB.UNDEFINED)
        start[: self.n_cols] = values
        self.x.Start = start
        self._has_start = True

    # -- solving --------------------------------------------------------------------------

    def solve(self, limits: SolveLimits, *, watch: bool = False, maximise: bool = False,
              on_incumbent: IncumbentHook | None = None) -> SolveOutcome:
        params = self.model.Params
        params.OutputFlag = int(self.verbose)
        params.TimeLimit = self._inf if not math.isfinite(limits.time_limit) else float(
            limits.time_limit)
        params.Threads = 0 if limits.threads is None else int(limits.threads)
        params.MIPGap = 1e-4 if limits.mip_rel_gap is None else float(limits.mip_rel_gap)
        params.MIPGapAbs = 1e-10 if limits.mip_abs_gap is None else float(limits.mip_abs_gap)
        try:
            for name, value in limits.options:
                self.model.setParam(name, value)
        except self._gp.GurobiError as exc:
            raise SolverError(f"Gurobi option {name!r}: {exc}") from None
        command = current() if watch else None
        monitor = command if command is not None and command.track_solver else None
        callback = None
        if monitor is not None or on_incumbent is not None:
            callback = self._callback(monitor, on_incumbent, -1.0 if maximise else 1.0)
        if monitor is not None:
            monitor.in_solver = True
        try:
            self._optimize(callback)
        finally:
            if monitor is not None:
                monitor.in_solver = False
        return self._outcome()

    def _callback(self, monitor, on_incumbent, sign: float):
        where_codes = self._gp.GRB.Callback

        def callback(model, where) -> None:
            if monitor is not None and monitor.interrupted.is_set():
                model.terminate()
                return
            if where == where_codes.MIPSOL and on_incumbent is not None:
                on_incumbent(float(model.cbGet(where_codes.RUNTIME)),
                             float(model.cbGet(where_codes.MIPSOL_OBJ)))
            elif where == where_codes.MIP and monitor is not None:
                best = float(model.cbGet(where_codes.MIP_OBJBST))
                bound = float(model.cbGet(where_codes.MIP_OBJBND))
                finite = abs(best) < self._inf
                gap = abs(best - bound) / max(abs(best), 1e-10) if finite else math.inf
                monitor.mip(incumbent=sign * best if finite else None, bound=sign * bound,
                            gap=gap, nodes=int(model.cbGet(where_codes.MIP_NODCNT)))

        return callback

    def _optimize(self, callback=None) -> None:
        """``optimize``; in a command, a Ctrl-C during it is Gurobi's (it stops with status
        INTERRUPTED and prints a line on stdout, where the results go): the line is kept
        off stdout and the command's monitor is told, so that the command stops."""
        gp = self._gp
        command = current()
        try:
            with quiet_stdout(command is not None and not self.verbose):
                self.model.optimize(callback)
            if command is not None and self.model.Status == gp.GRB.INTERRUPTED:
                command.interrupted.set()
        except gp.GurobiError as exc:
            if exc.errno == SIZE_LIMIT_ERRNO:
                raise SolverUnavailableError(
                    f"the model ({self.n_cols} columns, {self.n_rows} rows) is too large for "
                    f"Gurobi's size-limited licence ({FREE_LICENCE_LIMITS}, the licence pip's "
                    "gurobipy comes with): use solver='highs', a shorter horizon, or a full "
                    f"Gurobi licence (Gurobi: {exc})") from None
            raise SolverError(f"Gurobi failed: {exc}") from None
        finally:
            if self._has_start:  # a start is for the next solve only
                self.x.Start = np.full(len(self._vars), gp.GRB.UNDEFINED)
                self._has_start = False

    def solve_quietly(self, time_limit: float,
                      limits: SolveLimits | None = None) -> SolveOutcome:
        params = self.model.Params
        params.OutputFlag = 0
        if limits is not None:
            params.Threads = 0 if limits.threads is None else int(limits.threads)
        params.TimeLimit = self._inf if not math.isfinite(time_limit) else float(time_limit)
        self._optimize()
        return self._outcome()

    def _outcome(self) -> SolveOutcome:
        model = self.model
        status, text = _STATUS.get(int(model.Status), (PlanStatus.ERROR, str(model.Status)))
        has_solution = model.SolCount > 0
        values = np.asarray(self.x.X, float)[: self.n_cols] if has_solution else None
        objective = float(model.ObjVal) if has_solution else None
        mip = bool(model.IsMIP)
        if mip:
            try:
                bound = float(model.ObjBound)
            except self._gp.GurobiError:  # no bound known (e.g. stopped before the root)
                bound = None
        else:
            bound = objective if status is PlanStatus.OPTIMAL else None
        gap = None
        if mip and has_solution:
            gap = float(model.MIPGap)
        return SolveOutcome(status=status, status_text=text, values=values,
                            objective=objective, bound=bound, gap=gap,
                            nodes=int(model.NodeCount) if mip else 0)

    def forget(self) -> None:
        self.model.reset(0)

    def write(self, path: str) -> None:
        try:
            self.model.write(str(path))
        except self._gp.GurobiError as exc:
            raise SolverError(f"Gurobi could not write {path}: {exc}") from None
