"""Objective-cutoff bound tightening: per-step state bounds from an incumbent's cost.

Once a plan that meets the spec is known, with cost ``U`` (the min-input objective
``sum |u|``), only plans costing at most ``U`` matter. For every state coordinate ``i`` and
step ``t``, the minimum and maximum of ``x_t[i]`` over the LP relaxation of the model plus the
row ``cost · x <= U`` are bounds that every such plan obeys (optimisation-based bound
tightening, OBBT). With an input cost they are tight: a vehicle that may spend only ``U`` on
its inputs can change its speed by at most ``dt U``, so it cannot reach most of the state box.
Rebuilding the model with these bounds (`planners.milp.model.build_milp`'s ``step_bounds``)
gives smaller big-M values and drops the options the bounds rule out, without losing the
optimum: the rebuilt model has every plan of cost ``<= U``, the optimum among them.

Each bound is one LP; the ``2 n (N + 1)`` LPs share one HiGHS instance per worker thread,
taken in time order for each coordinate and direction with the primal simplex (the previous
basis stays feasible when only the objective changes: a few milliseconds each,
docs/choices.md). HiGHS releases the GIL while it solves, so the workers run in parallel.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import highspy
import numpy as np

from planners.milp.model import MilpModel
from planners.milp.model import MilpSolution
from planners.milp.solvers.highs import highs_lp
from planners.milp.solvers.highs import new_highs
from planners.plan import PlanStatus

#: Relative and absolute slack added outward to every LP bound (HiGHS solves to tolerances of
#: about 1e-7); the same slack on the cutoff keeps the incumbent itself feasible.
BOUND_SLACK = 1e-6


@dataclass(frozen=True)
class StepBounds:
    """Per-step state bounds valid for every plan that costs at most ``cutoff``.

    Attributes:
        lower, upper: ``(N + 1, n)`` state bounds per step (the fixed states pinned).
        cutoff: the cost bound used (the incumbent's cost plus `BOUND_SLACK`).
        infeasible: no plan of the LP relaxation costs at most ``cutoff`` (then no bound
            was tightened).
        lps: LPs solved; seconds: wall time.
    """

    lower: np.ndarray
    upper: np.ndarray
    cutoff: float
    infeasible: bool
    lps: int
    seconds: float


def tighten_state_bounds(model: MilpModel, cost: float, *, threads: int = 2,
                         coordinates: np.ndarray | None = None) -> StepBounds:
    """Bounds of the states per step over the LP relaxation of ``model`` with cost <= ``cost``.

    Args:
        model: a built model (minimisation; its objective is the cost).
        cost: an upper bound of the optimal objective, e.g. the cost of a plan that meets the
            spec.
        threads: worker threads (one HiGHS instance each).
        coordinates: the state coordinates to bound (default: all); the others keep the
            model's bounds.
    """
    start = time.perf_counter()
    layout = model.layout
    cutoff = float(cost) + BOUND_SLACK * (1.0 + abs(float(cost)))
    xs = layout.state_cols
    lower, upper = model.col_lower[xs].copy(), model.col_upper[xs].copy()
    steps = np.arange(layout.n_fixed, xs.shape[0])
    dims = range(xs.shape[1]) if coordinates is None else np.asarray(coordinates, np.int64)
    jobs = [(int(d), sign) for d in dims for sign in (1.0, -1.0)]
    n_workers = max(1, min(int(threads), len(jobs)))
    batches = [jobs[i::n_workers] for i in range(n_workers)]

    def work(batch):
        h = _relaxation(model, cutoff)
        h.run()
        if h.getModelStatus() != highspy.HighsModelStatus.kOptimal:
            return None
        out = []
        for d, sign in batch:
            values = np.full(steps.size, -sign * np.inf)
            for j, t in enumerate(steps):
                col = int(xs[t, d])
                h.changeColCost(col, sign)
                h.run()
                if h.getModelStatus() == highspy.HighsModelStatus.kOptimal:
                    values[j] = sign * h.getInfo().objective_function_value
                h.changeColCost(col, 0.0)
            out.append((d, sign, values))
        return out

    with ThreadPoolExecutor(n_workers) as pool:
        results = list(pool.map(work, batches))
    if any(r is None for r in results):
        return StepBounds(lower, upper, cutoff, True, n_workers, time.perf_counter() - start)
    for d, sign, values in (item for r in results for item in r):
        slack = BOUND_SLACK * (1.0 + np.abs(values))
        if sign > 0:
            lower[steps, d] = np.maximum(lower[steps, d], values - slack)
        else:
            upper[steps, d] = np.minimum(upper[steps, d], values + slack)
    lower, upper = np.minimum(lower, upper), np.maximum(lower, upper)
    lps = n_workers + len(jobs) * steps.size
    return StepBounds(lower, upper, cutoff, False, lps, time.perf_counter() - start)


def _relaxation(model: MilpModel, cutoff: float) -> highspy.Highs:
    """The LP relaxation of ``model`` with ``cost · x <= cutoff`` and a zero objective."""
    arrays = model.arrays
    h = new_highs(False)
    for name, value in (("presolve", "off"), ("solver", "simplex"), ("simplex_strategy", 4)):
        h.setOptionValue(name, value)
    h.passModel(highs_lp(arrays, np.zeros(arrays.n_cols), model.col_lower, model.col_upper))
    cols = np.flatnonzero(arrays.col_cost).astype(np.int32)
    h.addRow(-np.inf, cutoff, cols.size, cols, arrays.col_cost[cols])
    return h


#: Every round but the last solves for `ROUND_SECONDS`; if its incumbent is then
#: `ROUND_IMPROVEMENT` (relative) cheaper than the cutoff, the next round tightens the bounds
#: with it, otherwise the same model solves on for the time left: a few seconds find a near
#: optimal incumbent, and re-tightening on every small gain costs more than it saves
#: (docs/choices.md).
ROUND_SECONDS = 3.0
ROUND_IMPROVEMENT = 0.02
#: Rounds of bounds at most (the last one solves to the end).
MAX_ROUNDS = 4


@dataclass(frozen=True)
class TightenedSolve:
    """What `solve_tightened` returns: the last model and its solution, and per round the
    cutoff, the bounds' LPs and seconds, the model's binaries and the solve."""

    model: MilpModel
    solution: MilpSolution
    rounds: tuple[dict, ...]
    build_time: float
    solve_time: float


def solve_tightened(
    build: Callable[[StepBounds | None], MilpModel],
    solve: Callable[[MilpModel, float | None, np.ndarray], MilpSolution],
    warm_start: np.ndarray, *, time_limit: float | None, threads: int = 2,
    coordinates: np.ndarray | None = None,
) -> TightenedSolve | None:
    """Solve a min-input model from a warm start, tightening the bounds with each incumbent.

    Round r: bounds from the incumbent's cost (`tighten_state_bounds` on the previous round's
    model), a model built with them, solved from the incumbent (see `ROUND_SECONDS`; the last
    round solves to the end). None when the warm start does not meet the model's constraints
    (no cutoff).

    Args:
        build: step bounds (None: the plain model) -> a built model.
        solve: (model, seconds or None, warm-start inputs) -> its solution.
        warm_start: ``(N_u, m)`` inputs of a plan.
        time_limit: seconds for all rounds (None: no limit).
        threads: worker threads of the bound LPs.
        coordinates: the state coordinates to bound (`tighten_state_bounds`).
    """
    start = time.perf_counter()

    def seconds_left() -> float | None:
        return None if time_limit is None else max(time_limit - (time.perf_counter() - start),
                                                   0.0)

    model = build(None)
    build_time = time.perf_counter() - start
    full = model.complete_warm_start(warm_start, time_limit)
    if full is None:
        return None
    full = model.polish_solution(full, time_limit)  # the best plan with its choices
    cost = float(model.arrays.col_cost @ full)
    inputs = full[model.layout.input_cols]
    rounds: list[dict] = []
    solve_time = 0.0
    for r in range(MAX_ROUNDS):
        bounds = tighten_state_bounds(model, cost, threads=threads, coordinates=coordinates)
        solve_time += bounds.seconds
        if not bounds.infeasible:
            build_start = time.perf_counter()
            model = build(bounds)
            build_time += time.perf_counter() - build_start
        left = seconds_left()
        last = r == MAX_ROUNDS - 1
        seconds = left if last else min(ROUND_SECONDS, np.inf if left is None else left)
        solution = solve(model, seconds, inputs)
        solve_time += solution.solve_time
        rounds.append({"cutoff": bounds.cutoff, "lps": bounds.lps,
                       "bounds_seconds": bounds.seconds, "binaries": model.size.n_binary,
                       "solve_seconds": solution.solve_time, "status": solution.status.name,
                       "objective": solution.objective})
        if last or solution.status is not PlanStatus.TIME_LIMIT or solution.values is None:
            break
        left = seconds_left()
        if left is not None and left <= 0.0:  # the caller's time limit, not the round's
            break
        inputs = solution.values[model.layout.input_cols]
        if solution.objective < cost - ROUND_IMPROVEMENT * abs(cost):
            cost = float(solution.objective)
            continue
        solution = solve(model, left, inputs)  # no better bounds: solve on for the time left
        solve_time += solution.solve_time
        rounds[-1].update(solve_seconds=rounds[-1]["solve_seconds"] + solution.solve_time,
                          status=solution.status.name, objective=solution.objective)
        break
    return TightenedSolve(model, solution, tuple(rounds), build_time, solve_time)
