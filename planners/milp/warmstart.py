"""Warm start of the MILP from a plan (usually the gradient planner's), and timed MILP solves.

`warm_start_solution` turns a plan into a *complete* solution of a `MilpModel` (every column:
states, inputs, ``|u|`` columns, rho, binaries and the encoding's auxiliaries) in two steps:

1. *Binaries from the trajectory.* With the states and inputs fixed at the plan's (and, for
   the max-rho objective, the rho column fixed at the plan's exact robustness less a tiny
   slack), every row of the encoding only involves the binaries and auxiliaries, and the
   feasible binaries are exactly those that pick, for every disjunction, eventually, until and
   release instance, an option (disjunct, witness time) that holds on the trajectory with
   that margin. The solver finds them with the trajectory fixed; the choices are then independent,
   so presolve settles them almost at once. This needs no knowledge of the encoder's column
   layout, only `planners.milp.model.Layout`.
2. *Polish* (optional, on by default; `MilpModel.polish_solution`, the same step as
   ``plan_milp``'s warm starts). With those binaries fixed, an LP re-optimises the
   continuous columns (relabelled and repeated while it improves): the warm start is then
   the best plan with the gradient plan's combinatorial choices, at least as good as the
   plan itself.

The vector is checked against every bound and row (to 1e-7) before it is handed to the
solver as its start (`apply_warm_start`). `solve_timed` solves a model while recording, with
the solver's improving-solution callback, the time to the first incumbent and to the final
one.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from planners.milp.model import MilpModel
from planners.milp.model import MilpSolution
from planners.plan import Plan
from planners.plan import PlanStatus


@dataclass(frozen=True)
class WarmStart:
    """A complete MILP solution built from a plan.

    Attributes:
        values: ``(n_cols,)`` every column's value, or None when none could be built.
        feasible: whether ``values`` meets every bound, row and integrality (to ``tol``).
        objective: the model's objective at ``values`` (HiGHS minimises: ``-rho`` for
            max-rho), or None.
        rho: the rho column (max-rho) or the margin rho_min (min-input) of ``values``.
        plan_rho: the exact robustness of the plan it was built from.
        polished: the continuous columns were re-optimised with the binaries fixed.
        max_row_violation, max_bound_violation: worst violations of ``values``.
        build_time: seconds spent building it (both HiGHS solves).
        message: why no feasible warm start exists, or ``""``.
    """

    values: np.ndarray | None
    feasible: bool
    objective: float | None
    rho: float | None
    plan_rho: float
    polished: bool
    max_row_violation: float
    max_bound_violation: float
    build_time: float
    message: str = ""


@dataclass(frozen=True)
class TimedSolve:
    """A MILP solve with its incumbent history.

    Attributes:
        status: the `PlanStatus`; objective: final objective (None without a solution).
        values: the solution's columns, or None.
        total_time: seconds of the whole solve (HiGHS run; no polish).
        first_incumbent_time: HiGHS running time at its first incumbent (None: none).
        best_incumbent_time: HiGHS running time when the final incumbent was found.
        incumbents: ``(time, objective)`` of every improving solution.
        node_count: branch-and-bound nodes; mip_gap: the final relative gap.
        warm_start: the warm start given (None for a cold solve).
        solution: HiGHS's `MilpSolution` (for `planners.milp.planner.plan_from_solution`).
    """

    status: PlanStatus
    objective: float | None
    values: np.ndarray | None
    total_time: float
    first_incumbent_time: float | None
    best_incumbent_time: float | None
    incumbents: tuple[tuple[float, float], ...]
    node_count: int
    mip_gap: float | None
    warm_start: WarmStart | None = None
    solution: MilpSolution | None = None


# ---------------------------------------------------------------------------------------------
# Checking a full solution


def row_activity(model: MilpModel, values: np.ndarray) -> np.ndarray:
    """``A @ values`` for the model's CSR constraint matrix, ``(n_rows,)``."""
    arrays = model.arrays
    counts = np.diff(arrays.row_start)
    rows = np.repeat(np.arange(arrays.n_rows), counts)
    return np.bincount(rows, weights=arrays.row_value * values[arrays.row_index],
                       minlength=arrays.n_rows)


def violations(model: MilpModel, values: np.ndarray) -> tuple[float, float, float]:
    """Worst ``(row, bound, integrality)`` violation of a full column vector."""
    arrays = model.arrays
    act = row_activity(model, values)
    with np.errstate(invalid="ignore"):
        row = np.maximum(np.maximum(arrays.row_lower - act, act - arrays.row_upper), 0.0)
        col = np.maximum(np.maximum(model.col_lower - values, values - model.col_upper), 0.0)
    ints = values[model.integer_cols]
    integ = np.abs(ints - np.round(ints)).max(initial=0.0)
    return (float(np.nan_to_num(row).max(initial=0.0)),
            float(np.nan_to_num(col).max(initial=0.0)), float(integ))


# ---------------------------------------------------------------------------------------------
# Building the warm start


def _fixed_columns(model: MilpModel, plan: Plan) -> tuple[np.ndarray, np.ndarray]:
    lay = model.layout
    states = np.asarray(plan.states, float)
    inputs = np.asarray(plan.inputs, float)
    if states.shape != lay.state_cols.shape:
        raise ValueError(f"plan states have shape {states.shape}, the model's "
                         f"{lay.state_cols.shape} (same scenario and horizon needed)")
    n_u = lay.input_cols.shape[0]
    if inputs.shape[0] < n_u or inputs.shape[1] != lay.input_cols.shape[1]:
        raise ValueError(f"plan inputs have shape {inputs.shape}, the model needs "
                         f"{lay.input_cols.shape}")
    inputs = inputs[:n_u]
    cols = [lay.state_cols.ravel(), lay.input_cols.ravel()]
    vals = [states.ravel(), inputs.ravel()]
    if lay.abs_cols.size:
        used = lay.abs_cols >= 0
        cols.append(lay.abs_cols[used])
        vals.append(np.abs(inputs)[used])
    return np.concatenate(cols).astype(np.int32), np.concatenate(vals)


def warm_start_solution(model: MilpModel, plan: Plan, *, polish: bool = True,
                        time_limit: float = 10.0, tol: float = 1e-7) -> WarmStart:
    """A complete, checked MILP solution from ``plan`` (see the module docstring).

    Args:
        model: a model of the same scenario and horizon as the plan (`planners.milp.planner.
            build_model`); its bounds are restored afterwards.
        plan: states ``(N+1, n)`` and inputs of the model's sizes, e.g. a gradient plan.
        polish: re-optimise the continuous columns with the binaries fixed
            (`MilpModel.polish_solution`).
        time_limit: seconds for each of the two HiGHS solves.
        tol: feasibility tolerance of the final check.

    Returns:
        A `WarmStart`; ``feasible`` is False (with a ``message``) when the plan breaks a
        bound of the model or, for min-input, has ``rho < rho_min``.
    """
    start = time.perf_counter()
    lay = model.layout
    cols, vals = _fixed_columns(model, plan)
    lo, hi = model.col_lower[cols], model.col_upper[cols]
    out_of_bounds = np.maximum(np.maximum(lo - vals, vals - hi), 0.0).max(initial=0.0)
    plan_rho = float(plan.exact_rho)

    def failed(message: str, bound: float = 0.0) -> WarmStart:
        return WarmStart(None, False, None, None, plan_rho, False, np.inf, bound,
                         time.perf_counter() - start, message)

    if out_of_bounds > tol:
        return failed(f"the plan leaves the model's bounds by {out_of_bounds:.3g}",
                      float(out_of_bounds))
    vals = np.clip(vals, lo, hi)
    if lay.rho_col >= 0 and model.info.objective == "max-rho":
        r_lo, r_hi = model.col_lower[lay.rho_col], model.col_upper[lay.rho_col]
        rho = min(max(plan_rho - 1e-7 * (1.0 + abs(plan_rho)), r_lo), r_hi)
        if not np.isfinite(rho):
            return failed(f"the plan's robustness is {plan_rho}")
        cols = np.append(cols, np.int32(lay.rho_col))
        vals = np.append(vals, rho)
    elif model.info.objective == "min-input" and plan.rho_min is not None and (
            plan_rho < float(plan.rho_min) - 1e-9):
        return failed(f"the plan's robustness {plan_rho:.4g} is below rho_min "
                      f"{plan.rho_min:.4g}")
    full = model.solve_with_fixed(cols, vals, time_limit=time_limit)
    if full is None:
        return failed("no binaries make the model's rows hold on this trajectory")
    full[model.integer_cols] = np.round(full[model.integer_cols])
    polished = False
    if polish and model.integer_cols.size:
        better = model.polish_solution(full, time_limit)  # binaries fixed at 0/1 exactly
        if max(violations(model, better)) <= tol:
            full, polished = better, True
    row_v, bound_v, int_v = violations(model, full)
    feasible = max(row_v, bound_v, int_v) <= tol
    objective = float(model.arrays.col_cost @ full)
    if lay.rho_col >= 0:
        rho_value = float(full[lay.rho_col])
    else:
        rho_value = float(plan.rho_min) if plan.rho_min is not None else None
    return WarmStart(full, feasible, objective, rho_value, plan_rho, polished, row_v,
                     bound_v, time.perf_counter() - start,
                     "" if feasible else f"violations: rows {row_v:.3g}, bounds {bound_v:.3g},"
                                         f" integrality {int_v:.3g}")


def apply_warm_start(model: MilpModel, warm: WarmStart) -> None:
    """Give ``warm`` to the solver as its starting incumbent for the next solve.

    Raises:
        ValueError: the warm start is not feasible.
        SolverError: the solver rejected it.
    """
    if not warm.feasible or warm.values is None:
        raise ValueError(f"infeasible warm start: {warm.message}")
    model.solver.set_start(np.asarray(warm.values, float))


# ---------------------------------------------------------------------------------------------
# Timed solves


def solve_timed(model: MilpModel, *, warm: WarmStart | None = None,
                time_limit: float | None = None, threads: int | None = None,
                mip_rel_gap: float | None = None, mip_abs_gap: float | None = None
                ) -> TimedSolve:
    """Solve ``model`` (optionally from ``warm``), recording the incumbents' times.

    The times are the solver's own running times of its improving-solution events; the
    total is wall-clock around the run. No LP polish (`MilpModel.solve` with
    ``polish=False``).
    """
    incumbents: list[tuple[float, float]] = []
    if warm is not None:
        apply_warm_start(model, warm)
    solution = model.solve(time_limit=time_limit, threads=threads, mip_rel_gap=mip_rel_gap,
                           mip_abs_gap=mip_abs_gap, polish=False,
                           on_incumbent=lambda t, obj: incumbents.append((t, obj)))
    first = incumbents[0][0] if incumbents else None
    best = None
    if incumbents and solution.objective is not None:
        final = solution.objective
        scale = 1e-9 * (1.0 + abs(final))
        best = next((t for t, obj in incumbents if obj <= final + scale), incumbents[-1][0])
    return TimedSolve(
        status=solution.status, objective=solution.objective, values=solution.values,
        total_time=solution.solve_time, first_incumbent_time=first, best_incumbent_time=best,
        incumbents=tuple(incumbents), node_count=solution.node_count,
        mip_gap=solution.mip_gap, warm_start=warm, solution=solution,
    )
