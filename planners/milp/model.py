"""A reusable solver model of an STL planning problem: build once, change bounds, solve again.

`build_milp` assembles, with NumPy/SciPy-style COO arrays, the whole mixed-integer program

    variables  x_0..x_N (states), u_0..u_{N-1} (inputs), a_t >= |u_t| (when the objective
               has an input cost), rho (max-rho problem), binaries and auxiliaries of the spec
    rows       x_{t+1} = A x_t + B u_t for t >= k - 1 (the first k states are fixed by column
               bounds: the initial state, and optionally known past states)
               a_t - u_t >= 0, a_t + u_t >= 0
               the specification's rows (`planners.milp.encoding.strong` or the stlpy-style
               baseline)
    objective  min sum |u|              (``"min-input"``, every predicate with margin rho_min)
               max rho - lambda sum |u| (``"max-rho"``)

and passes it to a back end of `planners.milp.solvers` (HiGHS by default, Gurobi) in one
call. `MilpModel` keeps the solver's model so a caller (the receding-horizon MPC) can change
column and row bounds -- the fixed states, a window's binaries -- and solve again,
warm-started with `MilpModel.solve(warm_start=...)`. The value cuts' LPs run on HiGHS
whatever the back end, so every back end solves the same model.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass
from dataclasses import field

import numpy as np

from planners.milp.diagnosis import check_encodable
from planners.milp.encoding.base import Builder
from planners.milp.encoding.base import ModelArrays
from planners.milp.encoding.base import SignalMap
from planners.milp.encoding.bounds import reachable_state_bounds
from planners.milp.encoding.bounds import robustness_trace_from
from planners.milp.encoding.standard import StandardEncoder
from planners.milp.encoding.strong import EncodingStats
from planners.milp.encoding.strong import SpecEncoder
from planners.milp.solvers import SolveLimits
from planners.milp.solvers import open_solver
from planners.milp.solvers.base import IncumbentHook
from planners.milp.solvers.highs import HIGHS_STATUS
from planners.plan import ModelSize
from planners.plan import PlanStatus
from stljax.language.formula import Formula

OBJECTIVES = ("min-input", "max-rho")
ENCODINGS = ("strong", "standard")

#: LP rounds of `MilpModel.polish_solution` at most, and the relative gain below which it
#: stops.
WARM_START_ROUNDS = 8
WARM_START_GAIN = 1e-9


# ---------------------------------------------------------------------------------------------
# Layout and solution


@dataclass(frozen=True)
class Layout:
    """Where the problem's quantities live among the model's columns.

    Attributes:
        state_cols: ``(N+1, n)``; input_cols: ``(N_u, m)``; abs_cols: ``(N_u, m)`` or empty.
        rho_col: the robustness column, or -1.
        n_fixed: how many leading states are fixed by column bounds (1: just x0).
        A, B: the dynamics, for rollouts of warm starts.
    """

    state_cols: np.ndarray
    input_cols: np.ndarray
    abs_cols: np.ndarray
    rho_col: int
    n_fixed: int
    A: np.ndarray
    B: np.ndarray


@dataclass(frozen=True)
class MilpSolution:
    """One solve.

    Attributes:
        status: mapped `PlanStatus`; model_status: the solver's own name for it.
        values: ``(n_cols,)`` column values, or None when there is no feasible solution.
        objective: objective value (None without a solution).
        mip_gap: relative gap reported by the solver; dual_bound: its bound on the objective
            (an LP's optimal objective when the model has no binaries).
        solve_time: seconds in the solver (warm-start completion, MIP, polish LP);
            node_count: branch-and-bound nodes; polished: the binaries of ``values`` are
            exact 0/1 (as the solver returned them, or after the LP polish);
            warm_start_used: whether a given warm start was feasible and passed to the solver
            (None: none given); warm_start_objective: the objective of the solution passed
            (after `MilpModel.polish_solution` when asked), or None; solver: the back end.
    """

    status: PlanStatus
    model_status: str
    values: np.ndarray | None
    objective: float | None
    mip_gap: float | None
    dual_bound: float | None
    solve_time: float
    node_count: int
    polished: bool = False
    warm_start_used: bool | None = None
    warm_start_objective: float | None = None
    solver: str = "highs"


@dataclass
class BuildInfo:
    encoding: str
    objective: str
    big_m: str | float
    reachability: bool
    stats: EncodingStats
    build_time: float = 0.0
    encode_time: float = 0.0
    rho_bounds: tuple[float, float] = (-np.inf, np.inf)
    extra: dict = field(default_factory=dict)


class MilpModel:
    """A solver model of an STL planning problem, kept for re-solves.

    Build it with `build_milp`. Between solves, change bounds with `set_fixed_states`,
    `change_col_bounds` or `change_row_bounds`; the encoding's big-M values stay valid as long
    as no state is moved outside the bounds the model was built with (a model built with
    ``reachability=True`` depends on the initial state and refuses `set_fixed_states`).
    ``solver`` is the back end (`planners.milp.solvers`), which holds the solver's own model.
    """

    def __init__(self, arrays: ModelArrays, layout: Layout, info: BuildInfo, *,
                 verbose: bool = False, solver: str = "highs") -> None:
        self.arrays = arrays
        self.layout = layout
        self.info = info
        self.verbose = verbose
        self.integer_cols = np.flatnonzero(arrays.col_integer).astype(np.int32)
        self.solver = open_solver(solver, arrays, verbose=verbose)
        self.col_lower = arrays.col_lower.copy()
        self.col_upper = arrays.col_upper.copy()
        n_states = layout.state_cols.size
        self._box_lower = np.full(n_states, -np.inf)  # build_milp sets the state box
        self._box_upper = np.full(n_states, np.inf)

    # -- sizes ----------------------------------------------------------------------------

    @property
    def size(self) -> ModelSize:
        n_bin = int(self.integer_cols.size)
        return ModelSize(n_continuous=self.arrays.n_cols - n_bin, n_binary=n_bin,
                         n_rows=self.arrays.n_rows, n_nonzeros=self.arrays.n_nonzeros)

    # -- changing the model ---------------------------------------------------------------

    def change_col_bounds(self, cols, lower, upper) -> None:
        """Set bounds of columns ``cols`` (arrays broadcast to ``cols``)."""
        cols = np.asarray(cols, np.int32).ravel()
        lower = np.broadcast_to(np.asarray(lower, float), cols.shape).copy()
        upper = np.broadcast_to(np.asarray(upper, float), cols.shape).copy()
        if np.any(lower > upper):
            i = int(np.argmax(lower > upper))
            raise ValueError(f"column {cols[i]}: lower bound {lower[i]} > upper {upper[i]}")
        self.solver.set_col_bounds(cols, lower, upper)
        self.col_lower[cols] = lower
        self.col_upper[cols] = upper

    def change_row_bounds(self, rows, lower, upper) -> None:
        """Set bounds (right-hand sides) of rows ``rows``."""
        rows = np.asarray(rows, np.int32).ravel()
        lower = np.broadcast_to(np.asarray(lower, float), rows.shape).copy()
        upper = np.broadcast_to(np.asarray(upper, float), rows.shape).copy()
        self.solver.set_row_bounds(rows, lower, upper)

    def set_fixed_states(self, states: np.ndarray) -> None:
        """Change the fixed leading states (``(k, n)``, ``k`` as built; the last is x0)."""
        states = np.asarray(states, float)
        k = self.layout.n_fixed
        if states.shape != (k, self.layout.state_cols.shape[1]):
            raise ValueError(
                f"fixed states must have shape {(k, self.layout.state_cols.shape[1])}, "
                f"got {states.shape}"
            )
        if self.info.reachability or self.info.extra.get("step_bounds"):
            raise ValueError(
                "this model's big-M values were tightened with per-step state bounds that "
                "depend on its initial state (reachable states or step_bounds); build it with "
                "reachability=False and no step_bounds to change the fixed states"
            )
        cols = self.layout.state_cols[:k].ravel()
        flat = states.ravel()
        box_lo, box_hi = self._box_lower[: flat.size], self._box_upper[: flat.size]
        if np.any(flat < box_lo - 1e-9) or np.any(flat > box_hi + 1e-9):
            raise ValueError(f"fixed states {states.tolist()} are outside the state bounds")
        self.change_col_bounds(cols, flat, flat)

    # -- solving --------------------------------------------------------------------------

    def solve(
        self, *, time_limit: float | None = None, threads: int | None = None,
        mip_rel_gap: float | None = None, mip_abs_gap: float | None = None,
        warm_start: np.ndarray | None = None, polish: bool = True,
        improve_warm_start: bool = False,
        options: Mapping[str, Mapping[str, object]] | None = None,
        on_incumbent: IncumbentHook | None = None,
    ) -> MilpSolution:
        """Solve (again) with the current bounds.

        Args:
            time_limit: seconds; the solver then returns its best incumbent (TIME_LIMIT).
            threads: solver threads (None: the solver's default).
            mip_rel_gap, mip_abs_gap: stopping gaps (None: the solver's defaults; HiGHS's are
                1e-4 and 1e-6).
            warm_start: ``(N_u, m)`` inputs; the states are rolled out from the fixed states,
                the binaries completed (`complete_warm_start`), and the solution given to
                the solver as its start.
            polish: after the MIP, when a binary is integral only to a tolerance, fix the
                binaries to their rounded values and re-solve the LP, so that no row is relaxed
                (Gurobi's binaries are exact 0/1 as a rule, HiGHS's most of the time: no LP).
            improve_warm_start: start from `polish_solution` of the warm start (the best plan
                with its discrete choices, a few LPs) instead of the warm start itself: worth
                it for a plan that merely meets the spec (a gradient plan), wasted on one that
                is nearly optimal already (the MPC's shifted previous plan).
            options: the back ends' own options, by back end name (``{"highs": {...},
                "gurobi": {...}}``); only the running back end's are applied.
            on_incumbent: called with ``(seconds, objective)`` at each improving incumbent.
        """
        solver = self.solver
        limits = SolveLimits(
            time_limit=float(time_limit) if time_limit is not None else np.inf,
            threads=threads, mip_rel_gap=mip_rel_gap, mip_abs_gap=mip_abs_gap,
            options=tuple(dict((options or {}).get(solver.name, {})).items()))
        start = time.perf_counter()
        warm_used = start_objective = None
        if warm_start is not None:
            start_objective = self._set_warm_start(np.asarray(warm_start, float), limits,
                                                   improve=improve_warm_start)
            warm_used = start_objective is not None
        outcome = solver.solve(limits, watch=True, maximise=self.info.objective == "max-rho",
                               on_incumbent=on_incumbent)
        values, objective = outcome.values, outcome.objective
        polished = False
        if polish and self.integer_cols.size and values is not None:
            z = values[self.integer_cols]
            if np.array_equal(z, np.round(z)):  # exact 0/1 already: no row is relaxed
                polished = True
            else:
                polished_values, polished_obj = self._polish(values)
                if polished_values is not None:
                    values, objective, polished = polished_values, polished_obj, True
        elapsed = time.perf_counter() - start
        return MilpSolution(
            status=outcome.status, model_status=outcome.status_text, values=values,
            objective=objective, mip_gap=outcome.gap, dual_bound=outcome.bound,
            solve_time=elapsed, node_count=outcome.nodes, polished=polished,
            warm_start_used=warm_used, warm_start_objective=start_objective,
            solver=solver.name)

    def _polish(self, values: np.ndarray):
        """Fix binaries at their rounded values, solve the LP, restore the model."""
        solver = self.solver
        cols = self.integer_cols
        z = np.round(values[cols])
        lo, hi = self.col_lower[cols], self.col_upper[cols]
        z = np.clip(z, lo, hi)
        solver.set_integrality(cols, np.zeros(cols.size, bool))
        solver.set_col_bounds(cols, z, z)
        try:
            outcome = solver.solve_quietly(np.inf)
            ok = outcome.status is PlanStatus.OPTIMAL and outcome.values is not None
            out = (outcome.values, outcome.objective) if ok else (None, None)
        finally:
            solver.set_col_bounds(cols, lo, hi)
            solver.set_integrality(cols, np.ones(cols.size, bool))
        return out

    def _set_warm_start(self, inputs: np.ndarray, limits: SolveLimits, *,
                        improve: bool) -> float | None:
        """Give the solver the starting solution `complete_warm_start` builds from ``inputs``
        (then `polish_solution` with ``improve``); returns its objective.

        Returns None when the trajectory does not meet the model's constraints (then nothing
        is passed to the solver).
        """
        time_limit = limits.time_limit if np.isfinite(limits.time_limit) else None
        full = self.complete_warm_start(inputs, time_limit, limits=limits)
        if full is None:
            return None
        if improve:
            full = self.polish_solution(full, time_limit)
        self.solver.set_start(full)
        return float(self.arrays.col_cost @ full)

    def complete_warm_start(self, inputs: np.ndarray, time_limit: float | None = None, *,
                            limits: SolveLimits | None = None) -> np.ndarray | None:
        """All column values of the plan with these ``(N_u, m)`` inputs, or None.

        The states are rolled out from the fixed states; the binaries and auxiliaries are
        completed by solving the model with the trajectory fixed (the choices are then
        independent, so presolve settles them at once; the abs-input columns come out as
        ``|u|``). None when the trajectory does not meet the model's constraints. ``limits``:
        the coming solve's, whose thread count the completion uses (None: the last solve's).
        """
        lay = self.layout
        n_u = lay.input_cols.shape[0]
        m = lay.input_cols.shape[1]
        inputs = np.asarray(inputs, float)
        if inputs.shape != (n_u, m):
            raise ValueError(f"warm start inputs must have shape {(n_u, m)}, got {inputs.shape}")
        k = lay.n_fixed
        states = np.empty(lay.state_cols.shape)
        states[:k] = self.col_lower[lay.state_cols[:k]]
        for t in range(k - 1, lay.state_cols.shape[0] - 1):  # rollout of a small system
            states[t + 1] = lay.A @ states[t] + lay.B @ inputs[t]
        cols = np.concatenate([lay.state_cols[k:].ravel(), lay.input_cols.ravel()]).astype(
            np.int32)
        vals = np.concatenate([states[k:].ravel(), inputs.ravel()])
        return self.solve_with_fixed(cols, vals, time_limit=min(time_limit or 10.0, 10.0),
                                     limits=limits, tol=1e-7)

    def solve_with_fixed(self, cols: np.ndarray, vals: np.ndarray, *, time_limit: float,
                         limits: SolveLimits | None = None,
                         tol: float = 0.0) -> np.ndarray | None:
        """The solver's solution with columns ``cols`` fixed at ``vals`` (then the bounds are
        restored and the solver's state dropped), or None: a value more than ``tol`` outside
        its column's bounds, or no feasible completion."""
        lo, hi = self.col_lower[cols].copy(), self.col_upper[cols].copy()
        if np.any(vals < lo - tol) or np.any(vals > hi + tol):
            return None
        vals = np.clip(vals, lo, hi)
        solver = self.solver
        solver.set_col_bounds(cols, vals, vals)
        try:
            outcome = solver.solve_quietly(float(time_limit), limits)
        finally:
            solver.set_col_bounds(cols, lo, hi)
        solver.forget()
        return outcome.values

    def polish_solution(self, values: np.ndarray, time_limit: float | None = None, *,
                        rounds: int = WARM_START_ROUNDS) -> np.ndarray:
        """The best plan with the discrete choices of a feasible solution ``values``.

        With the binaries fixed at ``values``' (which option of every choice it takes: the
        faces of each obstacle, the witness times) the model is an LP; its optimum is the
        best plan taking the same choices. That plan may meet further options (it ends on a
        face boundary), so it is labelled again (`complete_warm_start`) and re-optimised, up
        to ``rounds`` LPs or until the objective stops improving. A gradient plan that merely
        meets the spec becomes the optimum of its choices: the solver then starts from an
        incumbent near the optimum instead of searching for one (docs/performance.md).
        Returns ``values`` itself when no LP improves it.
        """
        full = np.asarray(values, float)
        objective = float(self.arrays.col_cost @ full)
        for r in range(rounds):
            if r:
                again = self.complete_warm_start(full[self.layout.input_cols], time_limit)
                if again is None:  # pragma: no cover - the LP's plan meets the model
                    break
                full = again
            better, value = self._polish(full)
            if better is None or value >= objective:
                break
            gain = objective - value
            full, objective = better, value
            if gain <= WARM_START_GAIN * (1.0 + abs(objective)):
                break
        return full

    def write_mps(self, path: str) -> None:
        """Write the model (with its current bounds) to an MPS file."""
        self.solver.write(str(path))


# ---------------------------------------------------------------------------------------------
# Building


def build_milp(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray,
    fixed_states: np.ndarray, formula_nnf: Formula, horizon: int, *,
    state_lower: np.ndarray, state_upper: np.ndarray,
    input_lower: np.ndarray, input_upper: np.ndarray,
    objective: str = "min-input", rho_min: float = 0.0, input_weight: float = 0.0,
    big_m: str | float = "tight", reachability: bool = True, encoding: str = "strong",
    eval_times: np.ndarray | None = None, truncate: bool = False, choice_cuts: bool = True,
    verbose: bool = False,
    rho_bounds: tuple[float, float] | None = None,
    requirements: tuple[tuple[Formula, np.ndarray], ...] = (),
    step_bounds: tuple[np.ndarray, np.ndarray] | None = None,
    solver: str = "highs",
) -> MilpModel:
    """Assemble the MILP of an STL planning problem and pass it to a back end.

    Args:
        A, B, C, D: discrete dynamics ``x_{t+1} = A x_t + B u_t``; signal ``y_t = C x_t + D u_t``.
        fixed_states: ``(k, n)`` the first k states (the last one is the current state x0).
        formula_nnf: the specification in negation normal form (`stljax.language.formula.nnf`).
        horizon: N, the index of the last state (the model has N + 1 states).
        state_lower, state_upper: ``(n,)`` state box (``±inf`` allowed where unused).
        input_lower, input_upper: ``(m,)`` input box.
        objective: ``"min-input"`` or ``"max-rho"``.
        rho_min: margin of every predicate for ``"min-input"``.
        input_weight: lambda of ``max rho - lambda sum |u|``.
        big_m: ``"tight"`` or a constant M.
        reachability: tighten the bounds used for big-M with the states reachable per step.
        encoding: ``"strong"`` (`planners.milp.encoding.strong`) or ``"standard"`` (stlpy-style
            baseline, always with its constant M, 1000 unless ``big_m`` is a number).
        eval_times: signal indices where the formula must hold (default: 0).
        truncate: cut windows at the horizon instead of raising.
        choice_cuts: add a value cut for every root-level eventually (see `_choice_cuts`).
        rho_bounds: bounds of the robustness column to use instead of those computed from the
            state bounds (the value-cut sub-models use their parent's).
        requirements: further ``(formula in NNF, signal indices)`` pairs that must hold (with
            the margin, or at least rho) at those indices only, encoded with the same encoder
            (strong encoding): the row subsets of lazy row generation (`planners.milp.lazy`).
        step_bounds: ``(lower, upper)``, each ``(N + 1, n)``: state bounds per step that every
            plan of interest obeys (`planners.milp.tighten`), intersected with the box for
            the state columns and the big-M values (the model is then specific to x0).
        verbose: the solver's console output.
        solver: the back end (`planners.milp.solvers.SOLVERS`: ``"highs"``, ``"gurobi"``).

    Raises:
        ScenarioError: the formula has a past-time operator (`check_encodable`).
        ValueError: a bad objective, encoding or horizon.
    """
    start = time.perf_counter()
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    if encoding not in ENCODINGS:
        raise ValueError(f"encoding must be one of {ENCODINGS}, got {encoding!r}")
    for part in (formula_nnf, *(formula for formula, _ in requirements)):
        check_encodable(part, planner="the big-M encoding")
    A, B = np.atleast_2d(np.asarray(A, float)), np.atleast_2d(np.asarray(B, float))
    C, D = np.atleast_2d(np.asarray(C, float)), np.atleast_2d(np.asarray(D, float))
    n, m = B.shape
    fixed_states = np.atleast_2d(np.asarray(fixed_states, float))
    k = fixed_states.shape[0]
    N = int(horizon)
    if N < k - 1:
        raise ValueError(f"horizon {N} is shorter than the {k} fixed states")
    n_u = N + 1 if np.any(D != 0.0) else N
    x_lo = np.broadcast_to(np.asarray(state_lower, float), (n,))
    x_hi = np.broadcast_to(np.asarray(state_upper, float), (n,))
    u_lo = np.broadcast_to(np.asarray(input_lower, float), (m,))
    u_hi = np.broadcast_to(np.asarray(input_upper, float), (m,))

    b = Builder()
    # States: box bounds; the fixed ones pinned by their bounds.
    lower = np.tile(x_lo, (N + 1, 1))
    upper = np.tile(x_hi, (N + 1, 1))
    lower[:k] = fixed_states
    upper[:k] = fixed_states
    if step_bounds is not None:
        step_bounds = tuple(np.asarray(v, float) for v in step_bounds)
        if len(step_bounds) != 2 or any(v.shape != (N + 1, n) for v in step_bounds):
            raise ValueError(f"step_bounds must be (lower, upper), each of shape {(N + 1, n)}")
        if np.any(np.isnan(step_bounds[0])) or np.any(np.isnan(step_bounds[1])):
            raise ValueError("step_bounds contain NaN")
        lower = np.maximum(lower, step_bounds[0])
        upper = np.minimum(upper, step_bounds[1])
        lower[:k] = fixed_states
        upper[:k] = fixed_states
        if np.any(lower > upper):
            t = int(np.argmax(np.any(lower > upper, axis=1)))
            raise ValueError(f"step_bounds at step {t} do not meet the state box")
    xs = b.add_cols((N + 1) * n, lower.ravel(), upper.ravel(), kind="state").reshape(N + 1, n)
    # Inputs before the current state have no effect: pinned to 0 (or the nearest bound).
    in_lo, in_hi = np.tile(u_lo, (n_u, 1)), np.tile(u_hi, (n_u, 1))
    if k > 1:
        in_lo[: k - 1] = in_hi[: k - 1] = np.clip(0.0, u_lo, u_hi)
    us = b.add_cols(n_u * m, in_lo.ravel(), in_hi.ravel(), kind="input").reshape(n_u, m)
    # Dynamics rows x_{t+1} - A x_t - B u_t = 0 for t = k-1 .. N-1.
    steps = np.arange(k - 1, N)
    if steps.size:
        _dynamics_rows(b, A, B, xs, us, steps)
    # Input cost columns a >= |u|.
    weight = 1.0 if objective == "min-input" else float(input_weight)
    if weight < 0:
        raise ValueError(f"input_weight must be >= 0, got {input_weight}")
    if weight > 0:
        cost_steps = np.arange(k - 1, n_u) if k > 1 else np.arange(n_u)
        a = b.add_cols(cost_steps.size * m, 0.0, np.inf, cost=weight, kind="abs-input").reshape(
            cost_steps.size, m)
        abs_full = np.full((n_u, m), -1, dtype=np.int64)
        abs_full[cost_steps] = a
        u_sel = us[cost_steps].ravel()
        cnt = u_sel.size
        rows = np.concatenate([np.arange(cnt), np.arange(cnt), cnt + np.arange(cnt),
                               cnt + np.arange(cnt)])
        cols = np.concatenate([a.ravel(), u_sel, a.ravel(), u_sel])
        vals = np.concatenate([np.ones(cnt), -np.ones(cnt), np.ones(cnt), np.ones(cnt)])
        b.add_rows(rows, cols, vals, np.zeros(2 * cnt), np.inf)
        abs_cols = abs_full
    else:
        abs_cols = np.zeros((0, m), dtype=np.int64)

    # Bounds of each state sample for the big-M values.
    if reachability:
        s_lo, s_hi = np.tile(x_lo, (N + 1, 1)), np.tile(x_hi, (N + 1, 1))
        s_lo[:k], s_hi[:k] = fixed_states, fixed_states
        r_lo, r_hi = reachable_state_bounds(A, B, fixed_states[-1], fixed_states[-1], u_lo,
                                            u_hi, x_lo, x_hi, N - k + 1)
        s_lo[k - 1:], s_hi[k - 1:] = r_lo, r_hi
    else:
        s_lo, s_hi = lower, upper
    if step_bounds is not None:
        s_lo, s_hi = np.maximum(s_lo, lower), np.minimum(s_hi, upper)
    signal = SignalMap(C=C, D=D, state_cols=xs, input_cols=us, state_lower=s_lo,
                       state_upper=s_hi, input_lower=u_lo, input_upper=u_hi)
    times = np.asarray([0] if eval_times is None else eval_times, np.int64)
    if times.size == 0 or times.min() < 0 or times.max() > N:
        raise ValueError(f"evaluation times must lie in [0, {N}], got {times.tolist()}")

    # Robustness bounds over the box (for the rho column and tight M).
    def leaf(bound):
        def f(pred):
            lo_v, hi_v = signal.value_range(pred, np.arange(N + 1))
            return lo_v if bound == "lo" else hi_v
        return f
    parts = ((formula_nnf, times),) + tuple(
        (f, np.asarray(ts, np.int64)) for f, ts in requirements if len(ts))
    with np.errstate(invalid="ignore"):
        rho_lo = min(float(np.min(robustness_trace_from(f, leaf("lo"), N)[ts]))
                     for f, ts in parts)
        rho_hi = min(float(np.min(robustness_trace_from(f, leaf("hi"), N)[ts]))
                     for f, ts in parts)
    if rho_bounds is not None:
        rho_lo, rho_hi = (float(v) for v in rho_bounds)

    enc_start = time.perf_counter()
    rho_col = -1
    # A formula whose robustness is +inf (-inf) for every signal within the bounds needs no
    # rows (cannot be met): constants such as F true, or windows empty at every time.
    constant = None
    if rho_lo == np.inf:
        constant = np.inf
    elif rho_hi == -np.inf:
        constant = -np.inf
    if constant is not None:
        if objective == "max-rho":
            rho_col = int(b.add_cols(1, 0.0, 0.0, kind="rho")[0])
        if constant == -np.inf:
            b.add_rows(np.zeros(0), np.zeros(0), np.zeros(0), np.ones(1), np.inf)  # 0 >= 1
        encoder = None
    elif encoding == "strong":
        if objective == "max-rho":
            lo_b = rho_lo if np.isfinite(rho_lo) else -np.inf
            hi_b = rho_hi if np.isfinite(rho_hi) else np.inf
            rho_col = int(b.add_cols(1, lo_b, hi_b, cost=-1.0, kind="rho")[0])
            encoder = SpecEncoder(b, signal, margin=0.0, rho_col=rho_col, rho_lower=lo_b,
                                  rho_upper=hi_b, big_m=big_m, truncate=truncate)
        else:
            encoder = SpecEncoder(b, signal, margin=rho_min, big_m=big_m, truncate=truncate)
    else:
        const_m = 1000.0 if big_m == "tight" else float(big_m)
        if objective == "max-rho":
            rho_col = int(b.add_cols(1, -np.inf, np.inf, cost=-1.0, kind="rho")[0])
        else:
            rho_col = int(b.add_cols(1, rho_min, np.inf, kind="rho")[0])
        encoder = StandardEncoder(b, signal, rho_col=rho_col, big_m=const_m, truncate=truncate)
    if encoder is not None:
        encoder.require(formula_nnf, times)
        for extra, extra_times in requirements:
            extra_times = np.asarray(extra_times, np.int64)
            if extra_times.size:
                encoder.require(extra, extra_times)
    encode_time = time.perf_counter() - enc_start
    cut_info: dict = {}
    if choice_cuts and encoding == "strong" and encoder is not None and encoder.choices:
        cut_start = time.perf_counter()
        sub = dict(A=A, B=B, C=C, D=D, fixed_states=fixed_states, horizon=N,
                   state_lower=x_lo, state_upper=x_hi, input_lower=u_lo, input_upper=u_hi,
                   objective=objective, rho_min=rho_min, big_m=big_m,
                   reachability=reachability, eval_times=times, truncate=truncate,
                   rho_bounds=(rho_lo, rho_hi),
                   step_bounds=step_bounds)
        cut_info = _choice_cuts(b, encoder.choices, sub, abs_cols, rho_col)
        cut_info["time"] = time.perf_counter() - cut_start
    arrays = b.finish()

    layout = Layout(state_cols=xs, input_cols=us, abs_cols=abs_cols, rho_col=rho_col,
                    n_fixed=k, A=A, B=B)
    info = BuildInfo(encoding=encoding, objective=objective, big_m=big_m,
                     reachability=reachability,
                     stats=encoder.stats if encoder is not None else EncodingStats(),
                     rho_bounds=(rho_lo, rho_hi), encode_time=encode_time,
                     extra={"choice_cuts": cut_info} if cut_info else {})
    info.extra["constant_rho"] = constant
    info.extra["step_bounds"] = step_bounds is not None
    if encoding == "strong" and encoder is not None and encoder.choices:
        info.extra["root_choice"] = encoder.choices[0].cols
    model = MilpModel(arrays, layout, info, verbose=verbose, solver=solver)
    model._box_lower = np.tile(x_lo, N + 1)
    model._box_upper = np.tile(x_hi, N + 1)
    info.build_time = time.perf_counter() - start
    return model


_MAX_CUT_OPTIONS = 4000


def _choice_cuts(b: Builder, choices, sub: dict, abs_cols: np.ndarray, rho_col: int) -> dict:
    """Value cuts for root-level choices (eventually windows and their disjuncts).

    For a choice whose options ``j`` are exclusive (``sum_j z_j = 1``), let ``c_j`` be the LP
    value of the problem made of that conjunct alone with option j forced (its inner binaries
    relaxed). Any plan choosing j costs at least ``c_j`` (min-input) or has robustness at most
    ``r_j`` (max-rho), so the rows

        sum_t |u_t| >= sum_j c_j z_j        or        rho <= sum_j r_j z_j

    are valid; an option whose LP is infeasible has its binary fixed to 0. With the fractional
    window binaries of a big-M eventually the LP relaxation otherwise "switches the goal off";
    these rows bring its bound up to the cost of the cheapest reachable option.
    """
    done = {"choices": 0, "options": 0, "fixed": 0, "lp_solves": 0}
    total = sum(c.cols.size for c in choices)
    if total > _MAX_CUT_OPTIONS:
        done["skipped"] = f"{total} options > {_MAX_CUT_OPTIONS}"
        return done
    max_rho = sub["objective"] == "max-rho"
    for choice in choices:
        # At the times the choice is required: [0] for the specification's own, others for
        # a requirement (a lazy instance of G[a,b] psi requires psi at its own time).
        model = build_milp(formula_nnf=choice.node, choice_cuts=False, input_weight=0.0,
                           solver="highs", **dict(sub, eval_times=choice.times))
        own = model.info.extra.get("root_choice")
        if own is None or own.size != choice.cols.size:  # pragma: no cover - same encoder
            continue
        h = model.solver.highs  # a HiGHS model (solver="highs" below) on every back end
        ints = model.integer_cols
        h.changeColsIntegrality(ints.size, ints, np.zeros(ints.size, dtype=np.uint8))
        h.setOptionValue("time_limit", np.inf)
        values = np.full(own.size, np.nan)
        idx = own.astype(np.int32)
        for j in range(own.size):
            # Option j of its instance forced, the instance's other options off, the other
            # instances' binaries relaxed (a choice required at several times has one
            # instance per time: forcing their options off would make the LP infeasible).
            same = choice.instance == choice.instance[j]
            lo0 = np.zeros(own.size)
            up0 = np.where(same, 0.0, 1.0)
            up0[j] = lo0[j] = 1.0
            h.changeColsBounds(idx.size, idx, lo0, up0)
            h.run()
            status = h.getModelStatus()
            if status == HIGHS_STATUS.kOptimal:
                values[j] = h.getInfo().objective_function_value
            elif status in (HIGHS_STATUS.kInfeasible, HIGHS_STATUS.kUnboundedOrInfeasible):
                values[j] = np.inf
        done["lp_solves"] += own.size
        impossible = np.isposinf(values)
        if impossible.any():
            b.fix_upper(choice.cols[impossible], 0.0)
            done["fixed"] += int(impossible.sum())
        usable = np.isfinite(values)
        if not usable.any():
            continue
        for i in np.unique(choice.instance):
            sel = np.flatnonzero((choice.instance == i) & usable)
            if max_rho:
                # LP value is -r_j (min -rho): rho - sum r_j z_j <= 0.
                cols = np.concatenate([[rho_col], choice.cols[sel]])
                vals = np.concatenate([[1.0], values[sel]])
                b.add_rows(np.zeros(cols.size), cols, vals, np.array([-np.inf]), 0.0)
            else:
                a = abs_cols[abs_cols >= 0].ravel()
                cols = np.concatenate([a, choice.cols[sel]])
                vals = np.concatenate([np.ones(a.size), -values[sel]])
                b.add_rows(np.zeros(cols.size), cols, vals, np.array([0.0]), np.inf)
        done["choices"] += 1
        done["options"] += int(usable.sum())
    return done


def _dynamics_rows(b: Builder, A, B, xs, us, steps) -> None:
    n = A.shape[0]
    n_steps = steps.size
    local = np.arange(n_steps * n).reshape(n_steps, n)
    rows, cols, vals = [local.ravel()], [xs[steps + 1].ravel()], [np.ones(n_steps * n)]
    for mat, src in ((A, xs), (B, us)):
        r, c = np.nonzero(mat)
        rows.append(local[:, r].ravel())
        cols.append(src[steps][:, c].ravel())
        vals.append(np.tile(-mat[r, c], n_steps))
    b.add_rows(np.concatenate(rows), np.concatenate(cols), np.concatenate(vals),
               np.zeros(n_steps * n), np.zeros(n_steps * n))
