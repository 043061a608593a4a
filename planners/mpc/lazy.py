"""One MPC step: which rows are live, and the paper's lazy activation of obstacle rows.

At step ``t`` (local index ``i`` is absolute time ``tau = t - h + i``) an invariant instance
``(p, i)`` is *required* when its body fits in the window (``i + depth <= L - 1``), reads a
predicted sample (``i + depth > h``: instances on known samples only are checked exactly on
the executed trajectory instead, see `planners.mpc.loop`) and ``tau`` lies in the part's window.

* ``obstacles="full"``: every required instance is live in every solve.
* ``obstacles="lazy"`` (the paper's activation): required instances of *lazy* parts (those
  whose body needs binaries, such as ``x not in P``) start switched off. After each solve the
  predicted window is checked with the exact kernels (`planners.mpc.check`); every required
  instance whose robustness is below ``rho_min`` is switched on, and the step is solved again,
  until the prediction is clean. Switched-on instances stay on, by absolute time, for the rest
  of the run while they are in the window, so the next steps start from them. The active
  goal is treated the same way: its window rows (binaries) are switched on only when the
  prediction does not already meet it with margin at an allowed time.

Lazy activation loses nothing: each solve is a relaxation of the full step problem (a subset
of its rows), so a relaxed optimum that passes the exact check of every left-out row is an
optimum of the full problem.

Switching is done by fixing activation columns (`planners.mpc.model`); the binaries of
switched-off instances lose their integrality, so a step without live binaries is an LP.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planners.errors import SolverError
from planners.milp.model import MilpSolution
from planners.mpc.check import TraceChecker
from planners.mpc.model import StepBounds
from planners.mpc.model import WindowModel
from planners.mpc.presolve import FacePresolve
from planners.mpc.spec import MpcSpec
from planners.plan import PlanStatus

OBSTACLE_MODES = ("lazy", "full")

#: A predicted instance counts as violated below rho_min - VIOLATION_TOLERANCE (the solver
#: meets live rows to its feasibility tolerance, 1e-7).
VIOLATION_TOLERANCE = 1e-7


@dataclass(frozen=True)
class StepRequest:
    """What one step asks of the window model (before lazy activation).

    Attributes:
        t: the step; fixed_states, past_inputs: as in `StepBounds`.
        required: ``(n_parts, L)`` bool, required invariant instances.
        goal_allowed: ``(n_goals, L)`` bool; goal_on: ``(n_goals,)`` bool.
        terminal_target, damping, predicted_lower, predicted_upper: as in `StepBounds`.
        warm_start: ``(n_u, m)`` inputs for HiGHS, or None.
    """

    t: int
    fixed_states: np.ndarray
    past_inputs: np.ndarray
    required: np.ndarray
    goal_allowed: np.ndarray
    goal_on: np.ndarray
    terminal_target: np.ndarray | None
    warm_start: np.ndarray | None
    damping: np.ndarray | None = None
    predicted_lower: np.ndarray | None = None
    predicted_upper: np.ndarray | None = None


@dataclass(frozen=True)
class StepOutcome:
    """The result of solving one step.

    Attributes:
        solution: the last solve's `MilpSolution` (``values`` None when it failed).
        iterations: solves in the lazy loop (1 in full mode).
        solve_time: seconds in HiGHS over those solves.
        live_binaries: binaries left integral in the last solve.
        nodes: branch-and-bound nodes of the last solve.
        activated: instances switched on by the lazy check in this step.
        clean: the returned prediction passed the exact check (always True in full mode).
        goal_rows: the active goal's rows were live in the last solve.
    """

    solution: MilpSolution
    iterations: int
    solve_time: float
    live_binaries: int
    nodes: int
    activated: int
    clean: bool
    goal_rows: bool


class Instances:
    """Which invariant and goal instances each step needs (vectorised over the window).

    Args:
        spec: the split specification; history: h; length: L.
    """

    def __init__(self, spec: MpcSpec, history: int, length: int) -> None:
        i = np.arange(length)
        self.h, self.L = history, length
        self.i = i

        def static(depths):
            d = np.asarray(depths, np.int64)[:, None]
            return (i + d <= length - 1) & (i + d > history)

        parts, goals = spec.invariants, spec.goals
        self.part_static = static([p.depth for p in parts]).reshape(len(parts), length)
        self.part_first = np.array([max(p.window[0], 0) for p in parts], np.int64)[:, None]
        self.part_last = np.array([np.iinfo(np.int64).max if p.window[1] is None
                                   else p.window[1] for p in parts], np.int64)[:, None]
        self.goal_static = static([g.depth for g in goals]).reshape(len(goals), length)
        self.goal_first = np.array([g.window[0] for g in goals], np.int64)[:, None]
        self.goal_last = np.array([g.window[1] for g in goals], np.int64)[:, None]

    def required(self, t: int) -> np.ndarray:
        """``(n_parts, L)`` bool: the invariant instances step ``t`` must impose: the body fits
        in the window, reads a predicted sample, and its absolute time is in the window."""
        tau = t - self.h + self.i
        return self.part_static & (tau >= self.part_first) & (tau <= self.part_last)

    def goals(self, t: int) -> np.ndarray:
        """``(n_goals, L)`` bool: local times at which each goal may still be met."""
        tau = t - self.h + self.i
        return self.goal_static & (tau >= self.goal_first) & (tau <= self.goal_last)


class LazySet:
    """The lazily switched-on invariant instances, kept by (part, absolute time)."""

    def __init__(self, n_parts: int) -> None:
        self.on = [set() for _ in range(n_parts)]

    def mask(self, t: int, history: int, length: int) -> np.ndarray:
        """``(n_parts, L)`` bool of the switched-on instances in step ``t``'s window."""
        out = np.zeros((len(self.on), length), bool)
        first = t - history
        for p, taus in enumerate(self.on):
            if taus:
                local = np.fromiter(taus, np.int64) - first
                local = local[(local >= 0) & (local < length)]
                out[p, local] = True
        return out

    def add(self, p: int, taus: np.ndarray) -> None:
        self.on[p].update(int(x) for x in taus)

    def forget_before(self, tau: int) -> None:
        """Drop instances older than ``tau`` (they left the window)."""
        for taus in self.on:
            old = [x for x in taus if x < tau]
            for x in old:
                taus.discard(x)


class StepSolver:
    """Solves steps of the window model (see the module docstring).

    Args:
        model: the window model; spec: the split specification.
        checker: exact traces; formula ``p`` is invariant ``p``'s body.
        system: the prediction model (for the predicted signal).
        mode: ``"lazy"`` or ``"full"``.
        rho_min: the margin.
        max_iterations: lazy solves per step at most.
        warm_start: keep HiGHS's state between steps (the LP basis) and give MIP solves the
            shifted previous plan as a start; without it the solver's state is cleared before
            every step, so each step starts cold.
        mip_start: with ``warm_start``, whether MIP solves also get the shifted previous plan
            as a start (HiGHS completes it into a full solution).
        presolve: decide obstacle instances over the reachable states first
            (`planners.mpc.presolve`).
        solve_options: keyword arguments of `MilpModel.solve` (time limit, gaps, threads...).
    """

    def __init__(self, model: WindowModel, spec: MpcSpec, checker: TraceChecker, system, *,
                 mode: str, rho_min: float, max_iterations: int, warm_start: bool,
                 solve_options: dict, mip_start: bool = True, presolve: bool = True) -> None:
        if mode not in OBSTACLE_MODES:
            raise ValueError(f"obstacles must be one of {OBSTACLE_MODES}, got {mode!r}")
        self.model = model
        self.spec = spec
        self.checker = checker
        self.C = np.asarray(system.C, float)
        self.D = np.asarray(system.D, float)
        self.mode = mode
        self.rho_min = float(rho_min)
        self.max_iterations = int(max_iterations)
        self.warm_start = bool(warm_start)
        self.solve_options = dict(solve_options)
        self.mip_start = bool(warm_start) and mip_start
        self.presolve = FacePresolve(spec, model.layout, self.C, self.D, rho_min,
                                     model.built_upper) if presolve else None
        self._forced = False
        self.lazy = LazySet(len(spec.invariants))
        self.lazy_parts = np.array([p.lazy for p in spec.invariants], bool)

    def predicted_signal(self, values: np.ndarray) -> np.ndarray:
        """``(L, p)`` signal of a solution's window."""
        lay = self.model.layout
        states = values[lay.state_cols]
        inputs = np.zeros((lay.length, lay.input_cols.shape[1]))
        u = values[lay.input_cols]
        inputs[: u.shape[0]] = u
        return states @ self.C.T + inputs @ self.D.T

    def solve(self, request: StepRequest, *, disabled: np.ndarray | None = None,
              goals: bool = True) -> StepOutcome:
        """Solve step ``request.t``.

        Args:
            request: the step's requirements.
            disabled: ``(n_parts,)`` bool, invariants left out entirely (diagnosis of an
                infeasible step), or None.
            goals: False leaves every goal out (the safety-only fallback).
        """
        lay = self.model.layout
        h, L = lay.history, lay.length
        t = request.t
        required = request.required.copy()
        if disabled is not None:
            required[np.asarray(disabled, bool)] = False
        lazy = self.mode == "lazy"
        lazy_rows = self.lazy_parts if lazy else np.zeros_like(self.lazy_parts)
        self.lazy.forget_before(t - h)
        wanted = request.goal_on & goals
        goal_rows = not lazy  # lazy mode: goal rows only once the prediction misses the goal
        n_inv = len(self.spec.invariants)
        total, iterations, activated = 0.0, 0, 0
        if not self.warm_start:
            self.model.milp.solver.forget()
        presolved = None
        while True:
            iterations += 1
            on = required.copy()
            if lazy_rows.any():
                on[lazy_rows] &= self.lazy.mask(t, h, L)[lazy_rows]
            if (on & self.model.impossible).any():
                # An instance that no state within the bounds can meet: infeasible as it is.
                p, i = np.argwhere(on & self.model.impossible)[0]
                solution = MilpSolution(
                    status=PlanStatus.INFEASIBLE, values=None, objective=None, mip_gap=None,
                    model_status=f"Infeasible ({self.spec.invariants[p].text} cannot hold "
                                 "anywhere within the state bounds)",
                    dual_bound=None, solve_time=0.0, node_count=0)
                return StepOutcome(solution, iterations, total, 0, 0, activated, False,
                                   goal_rows)
            goal_on = wanted & goal_rows
            extra, fixed = None, np.zeros_like(on)
            if self.presolve is not None and self.presolve.parts.size:
                if (presolved is None and request.predicted_lower is not None
                        and on[self.presolve.parts].any()):
                    lo = np.vstack([request.fixed_states, request.predicted_lower])
                    hi = np.vstack([request.fixed_states, request.predicted_upper])
                    presolved = self.presolve(lo, hi)
                    required[presolved.parts] &= ~presolved.holds
                    on[presolved.parts] &= ~presolved.holds
                if presolved is not None:
                    cols, blo, bhi, fixed = self.presolve.binary_bounds(presolved, on)
                    extra = (cols, blo, bhi)
                    self._forced = True
                elif self._forced:  # undo the previous step's fixed faces
                    cols, blo, bhi, fixed = self.presolve.binary_bounds(
                        self.presolve.undecided(L), on)
                    extra = (cols, blo, bhi)
                    self._forced = False
            self.model.apply(StepBounds(
                fixed_states=request.fixed_states, past_inputs=request.past_inputs,
                activations=on, goal_allowed=request.goal_allowed,
                goal_on=goal_on, terminal_target=request.terminal_target,
                damping=request.damping, predicted_lower=request.predicted_lower,
                predicted_upper=request.predicted_upper, extra=extra))
            live = self.model.set_integrality(on & ~fixed,
                                              request.goal_allowed & goal_on[:, None])
            # The shifted plan is given to MIP solves only: for an LP, HiGHS's own basis from the
            # previous solve is the quicker warm start (docs/choices.md). A back end whose MIP
            # re-solves are quicker from scratch (Gurobi) starts every MIP step cold.
            cold_mip = live > 0 and not self.model.milp.solver.warm_mips
            if cold_mip and self.warm_start:
                self.model.milp.solver.forget()
            ws = request.warm_start if (self.mip_start and live > 0 and not cold_mip) else None
            try:
                solution = self.model.milp.solve(warm_start=ws, polish=live > 0,
                                                 **self.solve_options)
            except SolverError as exc:  # HiGHS refused to run: the step fails, the run goes on
                solution = MilpSolution(status=PlanStatus.ERROR, model_status=str(exc),
                                        values=None, objective=None, mip_gap=None,
                                        dual_bound=None, solve_time=0.0, node_count=0)
            total += solution.solve_time
            if solution.values is None or not (lazy_rows.any() or wanted.any()):
                return StepOutcome(solution, iterations, total, live, solution.node_count,
                                   activated, solution.values is not None, goal_rows)
            if not lazy:
                return StepOutcome(solution, iterations, total, live, solution.node_count,
                                   activated, True, goal_rows)
            signal = self.predicted_signal(solution.values)
            found = 0
            for p in np.flatnonzero(lazy_rows):
                candidates = required[p] & ~on[p]
                if not candidates.any():
                    continue
                trace = self.checker.trace(int(p), signal)
                bad = np.zeros(L, bool)
                bad[: trace.size] = trace < self.rho_min - VIOLATION_TOLERANCE
                bad &= candidates
                if bad.any():
                    self.lazy.add(int(p), np.flatnonzero(bad) + (t - h))
                    found += int(bad.sum())
            if not goal_rows and wanted.any():
                g = int(np.flatnonzero(wanted)[0])
                trace = self.checker.trace(n_inv + g, signal)
                allowed = request.goal_allowed[g][: trace.size]
                if not (trace[allowed] >= self.rho_min).any():
                    goal_rows = True
                    found += 1
            activated += found
            if found == 0 or iterations >= self.max_iterations:
                return StepOutcome(solution, iterations, total, live, solution.node_count,
                                   activated, found == 0, goal_rows)
