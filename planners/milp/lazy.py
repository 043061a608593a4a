"""Lazy row generation for the open-loop MILP: obstacle rows only where the plan needs them.

A root conjunct ``G[a,b] psi`` whose body needs binaries (``x not in P`` is a disjunction of
the obstacle's faces) is a family of *instances*, one per time of its window. Most of them
are slack at the optimum -- the vehicle is far from the obstacle -- yet each costs a binary
per face, and their big-M rows give an LP relaxation so weak that HiGHS cannot close the gap
of the paper's Go-To-Goal over T = 200 (the dual bound stalls at the obstacle-free cost).

`solve_lazy` starts from the problem without those instances and repeats:

1. solve the MILP with the instances activated so far (exactly, to the requested gaps);
2. recompute every left-out instance on the plan with the exact kernels
   (`stljax.kernels.robustness.robustness_trace` of ``psi``), and activate those below the threshold
   -- ``rho_min`` (min-input) or the solver's rho (max-rho) -- together with their neighbours
   within `LazyOptions.dilation` steps (the path usually re-enters next to where it left);
3. stop when no instance is violated.

Each solve is a relaxation of the full problem (a subset of its rows), so its optimum is a
bound of the full optimum; a relaxed optimum that meets every left-out instance is therefore
an optimum of the full problem, and its gap is the full problem's gap. Nothing is
approximated: the result is the full MILP's optimum, with far fewer binaries. The MPC does the
same per receding-horizon step (`planners.mpc.lazy`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from dataclasses import field

import numpy as np

from planners.milp.encoding.base import window_bounds
from planners.milp.model import MilpModel
from planners.milp.model import MilpSolution
from planners.plan import PlanStatus
from stljax.language.formula import Always
from stljax.language.formula import And
from stljax.language.formula import Eventually
from stljax.language.formula import Formula
from stljax.language.formula import Or
from stljax.language.formula import Release
from stljax.language.formula import TrueF
from stljax.language.formula import Until
from stljax.language.formula import conj
from stljax.language.formula import walk
from stljax.language.horizon import horizon as formula_horizon

#: A left-out instance counts as violated below the threshold minus this (HiGHS meets its
#: rows to a feasibility tolerance of 1e-7; plans are checked against the solver to 1e-6).
VIOLATION_TOLERANCE = 1e-7

_BRANCHING = (Or, Eventually, Until, Release)


@dataclass(frozen=True)
class LazyPart:
    """A root conjunct ``G[a,b] body`` whose instances are activated on demand.

    Attributes:
        conjunct: the `Always` node (NNF).
        body: its operand.
        times: ``(k,)`` signal indices at which ``body`` must hold (the window at ``t = 0``).
    """

    conjunct: Always
    body: Formula
    times: np.ndarray


@dataclass(frozen=True)
class LazyOptions:
    """How instances are activated.

    Each round is a whole MILP solve, so row generation pays when few of many instances
    matter (long horizons) and loses when the full model is small anyway (docs/choices.md).
    Hence short parts are encoded whole from the start, and a part is activated whole once it
    is mostly active.

    Attributes:
        dilation: also activate the instances within this many steps of a violated one.
        max_rounds: give up row generation after this many solves and solve the full model.
        min_instances: parts with fewer instances are not generated lazily (`split_lazy`).
        full_fraction: a part is activated whole once more than this fraction of its
            instances would be active.
    """

    dilation: int = 2
    max_rounds: int = 30
    min_instances: int = 60
    full_fraction: float = 0.5

    def __post_init__(self) -> None:
        for name in ("dilation", "min_instances"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
        if (isinstance(self.max_rounds, bool) or not isinstance(self.max_rounds, int)
                or self.max_rounds < 1):
            raise ValueError(f"max_rounds must be an integer >= 1, got {self.max_rounds!r}")
        if not 0.0 <= self.full_fraction <= 1.0:
            raise ValueError(f"full_fraction must be in [0, 1], got {self.full_fraction!r}")


@dataclass
class LazyResult:
    """The last model and solution of row generation, and what it took.

    Attributes:
        model, solution: the final solve (a relaxation whose optimum meets every instance).
        rounds: number of solves; complete: every instance met (False: stopped early).
        active: per lazy part, the activated instance times.
        build_time, solve_time: seconds over all rounds.
        history: per round ``(active instances, binaries, solve seconds, objective)``.
    """

    model: MilpModel
    solution: MilpSolution
    rounds: int
    complete: bool
    active: list[np.ndarray]
    build_time: float
    solve_time: float
    history: list[dict] = field(default_factory=list)

    def summary(self, parts: tuple[LazyPart, ...]) -> dict:
        """A JSON-friendly digest for `Plan.info`."""
        return {
            "rounds": self.rounds,
            "complete": self.complete,
            "active_instances": [int(a.size) for a in self.active],
            "instances": [int(p.times.size) for p in parts],
            "history": self.history,
        }


def needs_binaries(formula: Formula) -> bool:
    """True when the encoding of ``formula`` (NNF) branches: a disjunction or a choice of time."""
    return any(isinstance(node, _BRANCHING) for node in walk(formula))


def split_lazy(
    formula_nnf: Formula, horizon: int, *, truncate: bool = False, min_instances: int = 0
) -> tuple[Formula, tuple[LazyPart, ...]]:
    """The root conjuncts that are always-windows over a branching body, and the rest.

    Args:
        formula_nnf: the specification in negation normal form, required at ``t = 0``.
        horizon: the model's last time index T.
        truncate: the truncated semantics (windows cut at T).
        min_instances: such conjuncts with fewer instances stay in the base.

    Returns:
        ``(base, parts)``: the conjunction of the other conjuncts (`TrueF` when none) and one
        `LazyPart` per lazy conjunct.
    """
    conjuncts = formula_nnf.operands if isinstance(formula_nnf, And) else (formula_nnf,)
    keep: list[Formula] = []
    parts: list[LazyPart] = []
    zero = np.zeros(1, np.int64)
    for c in conjuncts:
        if isinstance(c, Always) and needs_binaries(c.child):
            first, last = window_bounds(zero, c.start, c.end, horizon, truncate=truncate,
                                        child_horizon=formula_horizon(c.child), what=str(c))
            times = np.arange(int(first[0]), int(last[0]) + 1, dtype=np.int64)
            if times.size and times.size >= min_instances:
                parts.append(LazyPart(conjunct=c, body=c.child, times=times))
                continue
        keep.append(c)
    base = conj(*keep) if keep else TrueF()
    return base, tuple(parts)


def violated_instances(
    part: LazyPart, signal: np.ndarray, threshold: float, *, truncate: bool = False
) -> np.ndarray:
    """Times of ``part`` at which the exact robustness of its body is below ``threshold``.

    Args:
        part: the lazy conjunct.
        signal: ``(T + 1, n_signals)`` the plan's signal.
        threshold: rho_min (min-input) or the solver's rho (max-rho).
        truncate: the truncated semantics.

    Returns:
        ``(k,)`` signal indices (NaN robustness counts as violated).
    """
    import jax

    from stljax.kernels.robustness import robustness_trace

    with jax.enable_x64(True):
        trace = np.asarray(robustness_trace(part.body, np.asarray(signal, np.float64),
                                            truncate=truncate))
    values = trace[part.times]
    bad = ~(values >= threshold - VIOLATION_TOLERANCE)
    return part.times[bad]


def _dilate(times: np.ndarray, part: LazyPart, radius: int) -> np.ndarray:
    if radius == 0 or times.size == 0:
        return times
    near = (times[:, None] + np.arange(-radius, radius + 1)[None, :]).ravel()
    return np.intersect1d(near, part.times)


def solve_lazy(
    build: Callable[[tuple[tuple[Formula, np.ndarray], ...]], MilpModel],
    solve: Callable[[MilpModel, float | None], MilpSolution],
    parts: tuple[LazyPart, ...],
    signal_of: Callable[[MilpModel, MilpSolution], np.ndarray],
    threshold_of: Callable[[MilpModel, MilpSolution], float],
    *,
    time_limit: float | None,
    options: LazyOptions = LazyOptions(),
    truncate: bool = False,
) -> LazyResult:
    """Row generation (module docstring) over user-supplied build and solve steps.

    Args:
        build: ``requirements -> model``: the MILP with the base formula and, for each lazy
            part, its body required at the given times.
        solve: ``(model, seconds left or None) -> solution``.
        parts: from `split_lazy`.
        signal_of: the plan's ``(T + 1, n_signals)`` signal from a feasible solution.
        threshold_of: the robustness every instance must reach for that solution.
        time_limit: seconds for all rounds together (None: no limit).
        options: `LazyOptions`.
        truncate: the truncated semantics.

    Returns:
        The `LazyResult`; ``complete`` is False when a round stopped without a feasible plan
        (infeasible, time limit) or `LazyOptions.max_rounds` was reached; the caller decides.
    """
    active = [np.zeros(0, np.int64) for _ in parts]
    history: list[dict] = []
    build_time = solve_time = 0.0
    start = time.perf_counter()
    for rounds in range(1, options.max_rounds + 1):
        t0 = time.perf_counter()
        model = build(tuple((p.body, a) for p, a in zip(parts, active, strict=True)))
        build_time += time.perf_counter() - t0
        left = None
        if time_limit is not None:
            left = max(time_limit - (time.perf_counter() - start), 0.0)
        solution = solve(model, left)
        solve_time += solution.solve_time
        history.append({"active": int(sum(a.size for a in active)),
                        "binaries": int(model.size.n_binary),
                        "solve_time": round(float(solution.solve_time), 4),
                        "objective": solution.objective,
                        "status": solution.status.name})
        if solution.values is None:
            return LazyResult(model, solution, rounds, False, active, build_time, solve_time,
                              history)
        signal = signal_of(model, solution)
        threshold = threshold_of(model, solution)
        added = 0
        for i, part in enumerate(parts):
            bad = np.setdiff1d(violated_instances(part, signal, threshold, truncate=truncate),
                               active[i])
            if bad.size:
                grown = np.union1d(active[i], _dilate(bad, part, options.dilation))
                if grown.size > options.full_fraction * part.times.size:
                    grown = part.times
                added += grown.size - active[i].size
                active[i] = grown
        if added == 0:
            return LazyResult(model, solution, rounds, True, active, build_time, solve_time,
                              history)
        if solution.status is PlanStatus.INTERRUPTED:  # Ctrl-C: the caller keeps this plan
            break
        if solution.status is not PlanStatus.OPTIMAL and left is not None and left <= 0:
            break
    return LazyResult(model, solution, rounds, False, active, build_time, solve_time, history)
