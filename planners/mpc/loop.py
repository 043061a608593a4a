"""The paper's STL receding-horizon MPC (its Problem 2 and Section "STL-based Receding Model
Predictive Control"), closed loop.

At every step ``t`` the window model (`planners.mpc.model`, built once) holds the ``h`` known
past states and the current one (fixed) and ``H`` predicted states, and HiGHS solves

    min  sum_{k=0}^{H-1} |u_{t+k}|_1  (+ the terminal strategy's soft terms)
    s.t. x_{k+1} = A x_k + B u_k,  state and input bounds,
         every invariant body with margin rho_min at every time of t-h .. t+H in its window
             (the paper's eq. 11; see below for the known samples),
         the active goal at some time of its window inside t-h .. t+H (when it is there),

then applies ``u_t`` (clipped to the input box: HiGHS keeps bounds only to its tolerance) to
the plant and moves on, until every goal is met or ``max_time``
(the paper's T_max = 100 s) passes. The specification is split by `planners.mpc.spec`:
``G[a,b] psi`` gives invariants, ``F[a,b] psi`` goals, visited in window order (the paper's
``alpha(g, k)``: only the active goal's rows are live), each discarded once the executed
trajectory meets it (checked with the exact kernels, margin rho_min). Windows beyond the
horizon are handled by the terminal strategy of `planners.mpc.strategy`.

Eq. 11 on known samples: an instance that reads only fixed samples (the past and the current
state) cannot be changed by any input; its row would only make the step infeasible. Such
instances are evaluated exactly on the executed trajectory (every one of them is part of the
final re-check) and their rows are switched off.

Only bounds change between steps: fixed states, past inputs, activation columns (windows
moving, lazy obstacle rows), goal binaries allowed, the goal switch, the predicted states'
reachable boxes and the terminal rows' right-hand sides; the model is built once. With
``warm_start`` HiGHS keeps its LP basis from step to step and MIP solves also get the previous
plan shifted by one step; without it the solver's state is cleared before every step.

How a step stays cheap (all exact: each step's optimum is that of the full MILP):

* obstacle rows are activated lazily (the paper's rule, `planners.mpc.lazy`), and so are the
  active goal's window rows; the binaries of switched-off instances lose their integrality, so
  most steps are LPs that HiGHS re-solves from its basis in well under a millisecond;
* obstacle instances that the states reachable from the current one decide are settled
  before the solve (`planners.mpc.presolve`);
* HiGHS's feasibility-jump, RINS, RENS and reduced-cost heuristics and restarts are off
  (`SOLVER_OPTIONS`).

Infeasible step. The run does not stop: the step is diagnosed and a documented safe action is
applied, and the run is marked failed (`planners.mpc.result.StepFailure`):

1. if a goal was live, solve again without goals (safety only); if that works, the goal is
   named as the failing sub-specification and the safety-only plan's first input is applied;
2. otherwise each invariant with live rows is left out in turn to find the one that makes the
   step infeasible (named in the failure), and the previous plan's next input is applied
   (zero input when there is none left).

A goal whose window passes unmet stops the run (``"deadline"``).

>>> from planners.scenarios.scenario import load_scenario                      # doctest: +SKIP
>>> result = run_mpc(load_scenario("go-to-goal"))                    # doctest: +SKIP
>>> result.success, [g.met_step for g in result.goals]               # doctest: +SKIP
(True, [150])
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np

from planners.errors import ScenarioError
from planners.milp.diagnosis import check_regions
from planners.milp.solvers import SOLVER_LABELS
from planners.milp.solvers import check_solver
from planners.mpc.check import TraceChecker
from planners.mpc.lazy import Instances
from planners.mpc.lazy import StepRequest
from planners.mpc.lazy import StepSolver
from planners.mpc.model import ReachableBounds
from planners.mpc.model import build_window_model
from planners.mpc.options import MpcOptions
from planners.mpc.plant import make_plant
from planners.mpc.recheck import MET_TOLERANCE
from planners.mpc.recheck import build_result
from planners.mpc.result import MpcResult
from planners.mpc.result import MpcStatus
from planners.mpc.result import StepFailure
from planners.mpc.spec import MpcSpec
from planners.mpc.spec import split_spec
from planners.mpc.strategy import make_strategy
from planners.progress import stop_requested
from planners.scenarios.scenario import Scenario
from stljax.language.formula import nnf

#: HiGHS options of every step solve: on the small window models these heuristics and
#: restarts cost more than the branch and bound and find no better plan than the root LP and
#: the shifted previous plan (docs/choices.md).
SOLVER_OPTIONS = {
    "mip_heuristic_run_feasibility_jump": False,
    "mip_heuristic_run_rins": False,
    "mip_heuristic_run_rens": False,
    "mip_heuristic_run_root_reduced_cost": False,
    "mip_allow_restart": False,
}
#: Gurobi options of every step solve: one presolve pass, not Gurobi's several (full mode,
#: multi-waypoint: 1.38-1.44 -> 1.17 s of solver time, docs/choices.md).
GUROBI_STEP_OPTIONS = {"PrePasses": 1}


def run_mpc(
    scenario: Scenario, options: MpcOptions | None = None, *,
    progress: Callable[[int, int], None] | None = None, solver: str | None = None,
) -> MpcResult:
    """Run the receding-horizon MPC on ``scenario`` closed loop (see the module docstring).

    Args:
        scenario: system, initial state, bounds, regions and specification (seconds in the
            spec are converted with the scenario's dt); of its `PlannerOptions` only
            ``rho_min`` is used (when ``options.rho_min`` is None).
        options: `MpcOptions` (default ``MpcOptions()``: the paper's H = h = 20, T_max =
            100 s, lazy obstacle rows, warm starts, the goal strategy).
        progress: called as ``progress(step, max_steps)`` before every step, and once at the
            end with the number of steps executed. Inside a command's
            `planners.progress.monitoring`, Ctrl-C stops the run before the next step (status
            INTERRUPTED, the steps done so far).
        solver: the MILP back end, ``"highs"`` or ``"gurobi"``: shorthand for
            ``MpcOptions(solver=...)`` (None: the options' own, HiGHS by default).

    Returns:
        The `MpcResult`: executed states and inputs, per-step solver and Python times, lazy
        iterations, the exact robustness of the whole spec and of each sub-spec, goal times,
        status and failures.

    Raises:
        ScenarioError: the scenario does not suit the MPC (the unicycle plant needs the 2D
            double integrator; every state bound must be finite).
        planners.mpc.spec.MpcSpecError: the specification has a conjunct the MPC cannot
            impose (see `planners.mpc.spec`).
        InfeasibleSpecError: ``rho_min`` empties a region the specification needs (found
            before any step).
        SolverUnavailableError: the solver cannot run here (package, licence, model size).
    """
    if solver is not None:
        options = dataclasses.replace(options or MpcOptions(), solver=solver)
    o = _check_options(scenario, options)
    horizon, history, obstacles, plant, strategy = (o.horizon, o.history, o.obstacles,
                                                    o.plant, o.strategy)
    rho = float(scenario.options.rho_min if o.rho_min is None else o.rho_min)
    max_steps = int(round(o.max_time / scenario.dt))
    setup_start = time.perf_counter()
    system = scenario.system
    H, h = int(horizon), int(history)
    L = h + H + 1
    spec = split_spec(scenario.formula, signals=scenario.signals, max_steps=max_steps,
                      horizon=H)
    check_regions(nnf(scenario.formula), rho, signals=scenario.signals)
    sig_lo, sig_hi = _signal_bounds(scenario)
    terminal = make_strategy(strategy, spec, rho_min=rho, signal_lower=sig_lo,
                             signal_upper=sig_hi)
    model = build_window_model(
        system, spec, history=h, horizon=H, state_lower=scenario.state_lower,
        state_upper=scenario.state_upper, input_lower=scenario.input_lower,
        input_upper=scenario.input_upper, rho_min=rho, big_m=o.big_m,
        terminal_channels=terminal.channels, terminal_weight=o.terminal_weight,
        damping_weight=o.damping_weight, verbose=o.verbose, solver=o.solver)
    bodies = tuple(p.body for p in spec.invariants) + tuple(g.body for g in spec.goals)
    checker = TraceChecker(bodies, system.n_outputs)
    for index, body_depth in enumerate([p.depth for p in spec.invariants]
                                       + [g.depth for g in spec.goals]):
        checker.compile(index, L)                      # lazy checks of the predicted window
        if index >= len(spec.invariants):
            checker.compile(index, body_depth + 1)     # goal checks of executed samples
    setup_time = time.perf_counter() - setup_start
    solve_options = {"time_limit": o.time_limit, "mip_rel_gap": o.mip_rel_gap,
                     "threads": o.threads, "options": {"highs": dict(SOLVER_OPTIONS),
                                                     "gurobi": dict(GUROBI_STEP_OPTIONS)}}
    solver = StepSolver(model, spec, checker, system, mode=obstacles, rho_min=rho,
                        max_iterations=o.max_lazy_iterations, warm_start=o.warm_start,
                        solve_options=solve_options, mip_start=o.mip_start)
    loop = _Loop(scenario, spec, model, solver, checker, terminal, rho=rho, h=h, L=L,
                 plant=make_plant(plant, system, scenario.x0, heading0=o.heading0))
    loop.run(max_steps, progress)
    result = build_result(scenario, spec, loop, model, rho, setup_time=setup_time, options={
        "horizon": H, "history": h, "obstacles": obstacles, "warm_start": o.warm_start,
        "mip_start": o.mip_start,
        "plant": plant, "strategy": strategy, "max_time": float(o.max_time), "big_m": o.big_m,
        "terminal_weight": o.terminal_weight, "damping_weight": o.damping_weight,
        "time_limit": o.time_limit, "mip_rel_gap": o.mip_rel_gap, "threads": o.threads,
        "solver": o.solver,
    })
    if loop.interrupted:
        result = dataclasses.replace(result, status=MpcStatus.INTERRUPTED)
    return result


def _signal_bounds(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """``(p,)`` bounds of each signal channel ``C x + D u`` over the state and input boxes."""
    sys_ = scenario.system
    lo = np.zeros(sys_.n_outputs)
    hi = np.zeros(sys_.n_outputs)
    with np.errstate(invalid="ignore"):
        for mat, a, b in ((sys_.C, scenario.state_lower, scenario.state_upper),
                          (sys_.D, scenario.input_lower, scenario.input_upper)):
            pos, neg = np.maximum(mat, 0.0), np.minimum(mat, 0.0)
            lo += np.nan_to_num(pos @ np.where(pos.any(0), a, 0.0) + neg @ np.where(
                neg.any(0), b, 0.0), nan=-np.inf)
            hi += np.nan_to_num(pos @ np.where(pos.any(0), b, 0.0) + neg @ np.where(
                neg.any(0), a, 0.0), nan=np.inf)
    return lo, hi


def _check_options(scenario: Scenario, options: MpcOptions | None) -> MpcOptions:
    """The options, checked against the scenario (each field is checked by `MpcOptions`)."""
    if not isinstance(scenario, Scenario):
        raise ScenarioError(f"run_mpc needs a Scenario, got {type(scenario).__name__}")
    options = MpcOptions() if options is None else options
    if not isinstance(options, MpcOptions):
        raise TypeError(f"options must be an MpcOptions, got {type(options).__name__}")
    check_solver(options.solver)  # a missing package or licence: before any work
    if options.plant == "unicycle" and (scenario.system.n_states,
                                        scenario.system.n_inputs) != (4, 2):
        raise ScenarioError("the unicycle plant needs the 2D double integrator "
                            "[x, y, vx, vy] with inputs [ax, ay]")
    if not (np.isfinite(scenario.state_lower).all() and np.isfinite(scenario.state_upper).all()):
        raise ScenarioError(f"scenario {scenario.name!r}: the MPC needs finite state bounds "
                            "(its big-M values come from them)")
    return options


class _Loop:
    """The closed loop's state (executed trajectory, goals, previous plan) and its steps."""

    def __init__(self, scenario: Scenario, spec: MpcSpec, model, solver: StepSolver,
                 checker: TraceChecker, terminal, *, rho: float, h: int, L: int, plant) -> None:
        self.sc = scenario
        self.spec = spec
        self.model = model
        self.solver = solver
        self.checker = checker
        self.terminal = terminal
        self.rho = rho
        self.h, self.L = h, L
        self.plant = plant
        system = scenario.system
        self.C, self.D = np.asarray(system.C, float), np.asarray(system.D, float)
        self.m = system.n_inputs
        self.n_u = model.layout.input_cols.shape[0]
        self.reach = ReachableBounds(system.A, system.B, scenario.input_lower,
                                     scenario.input_upper, scenario.state_lower,
                                     scenario.state_upper, L - 1 - h)
        self.instances = Instances(spec, h, L)
        self.states: list[np.ndarray] = []
        self.inputs: list[np.ndarray] = []
        self.X = np.zeros((0, system.n_states))  # the same, as arrays (grown by doubling)
        self.U = np.zeros((0, self.m))
        self.active = 0 if spec.goals else None
        self.met: dict[int, int] = {}
        self.failures: list[StepFailure] = []
        self.queue: list[np.ndarray] = []  # the last good plan's inputs from the next step on
        self.interrupted = False
        self.rec: dict[str, list] = {k: [] for k in ("solve", "python", "plant", "iterations",
                                                     "live", "nodes", "objective")}

    # -- one run --------------------------------------------------------------------------

    def run(self, max_steps: int, progress) -> None:
        self._observe()
        for t in range(max_steps + 1):
            if not self._update_goals(t) or self.active is None and self.spec.goals:
                break
            if t == max_steps:
                if self.active is not None:
                    self._deadline(t, why="the run reached max_time")
                break
            if stop_requested():  # Ctrl-C in a command (`planners.progress`)
                self.interrupted = True
                break
            if progress is not None:
                progress(t, max_steps)
            start = time.perf_counter()
            u, solve_time, iterations, live, nodes, objective = self._step(t)
            python = time.perf_counter() - start - solve_time
            # HiGHS keeps the input bounds to its feasibility tolerance (1e-7): apply the input
            # inside the box
            u = np.clip(np.asarray(u, float), self.sc.input_lower, self.sc.input_upper)
            start = time.perf_counter()
            self.plant.apply(u)
            self.inputs.append(u)
            self._observe(t + 1)
            plant_time = time.perf_counter() - start
            for key, value in (("solve", solve_time), ("python", python), ("plant", plant_time),
                               ("iterations", iterations), ("live", live), ("nodes", nodes),
                               ("objective", objective)):
                self.rec[key].append(value)
        if progress is not None:  # where the run stopped, not max_steps
            progress(len(self.inputs), max_steps)

    def _observe(self, t: int = 0) -> None:
        x = self.plant.observe()
        lo, hi = self.sc.state_lower, self.sc.state_upper
        outside = (x < lo - MET_TOLERANCE) | (x > hi + MET_TOLERANCE)
        if outside.any():
            k = int(np.argmax(outside))
            self.failures.append(StepFailure(
                step=t, kind="bounds", name=self.sc.signals[k] if k < len(self.sc.signals)
                else f"x[{k}]", text=f"{lo[k]:g} <= x[{k}] <= {hi[k]:g}", subformula=None,
                window=(t, t), action="clipped for the model",
                message=f"state x[{k}] = {x[k]:.6g} left its bounds [{lo[k]:g}, {hi[k]:g}]"))
        x = np.clip(x, lo, hi)
        self.states.append(x)
        if t >= self.X.shape[0]:
            grow = max(2 * self.X.shape[0], 64)
            self.X = np.vstack([self.X, np.zeros((grow, self.X.shape[1]))])
            self.U = np.vstack([self.U, np.zeros((grow, self.m))])
        self.X[t] = x
        if t > 0:
            self.U[t - 1] = self.inputs[t - 1]

    def signal_of(self, states: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """``(k, p)`` signal ``C x + D u`` of ``(k, n)`` states and up to ``k`` inputs."""
        u = np.zeros((states.shape[0], self.m))
        u[: inputs.shape[0]] = inputs[: states.shape[0]]
        return states @ self.C.T + u @ self.D.T

    # -- goals ----------------------------------------------------------------------------

    def _update_goals(self, t: int) -> bool:
        """Discard met goals (in order); False when a window passed unmet (the run stops)."""
        n_inv = len(self.spec.invariants)
        while self.active is not None:
            g = self.spec.goals[self.active]
            tau = t - g.depth
            first, last = g.window
            if tau >= 0 and first <= tau <= last:
                window = np.asarray(self.states[tau: tau + g.depth + 1])
                u = np.asarray(self.inputs[tau: tau + g.depth + 1]).reshape(-1, self.m)
                value = float(self.checker.trace(n_inv + self.active,
                                                 self.signal_of(window, u))[0])
                if value >= self.rho - MET_TOLERANCE:
                    self.met[self.active] = tau
                    self.active = self.active + 1 if self.active + 1 < len(
                        self.spec.goals) else None
                    continue
            if tau >= last:
                self._deadline(t, why=f"its window closed at step {last}")
                return False
            return True
        return True

    def _deadline(self, t: int, *, why: str) -> None:
        g = self.spec.goals[self.active]
        self.failures.append(StepFailure(
            step=t, kind="deadline", name=g.name, text=g.text,
            subformula=self.spec.conjuncts[g.conjunct], window=g.window, action="stop",
            message=f"goal {g.name!r} ({g.text}) was not met in steps [{g.window[0]}, "
                    f"{g.window[1]}] ({why})"))

    # -- one step -------------------------------------------------------------------------

    def _request(self, t: int) -> StepRequest:
        h = self.h
        taus = t - h + np.arange(h + 1)
        fixed = self.X[np.maximum(taus, 0)]
        past = np.where((taus[:h] >= 0)[:, None], self.U[np.maximum(taus[:h], 0)], 0.0)
        goal_allowed = self.instances.goals(t)
        goal_on = np.zeros(len(self.spec.goals), bool)
        if self.active is not None:
            goal_on[self.active] = goal_allowed[self.active].any()
        warm = None
        if self.queue and self.solver.mip_start:
            warm = np.zeros((self.n_u, self.m))
            warm[:h] = past
            k = min(len(self.queue), self.n_u - h)
            warm[h: h + k] = np.asarray(self.queue[:k])
        x = fixed[-1]
        terminal = self.terminal.target(self.active, self.C @ x)
        lo, hi = self.reach(x)
        return StepRequest(
            t=t, fixed_states=fixed, past_inputs=past, required=self.instances.required(t),
            goal_allowed=goal_allowed, goal_on=goal_on,
            terminal_target=None if terminal is None else terminal[0],
            damping=None if terminal is None else terminal[1], warm_start=warm,
            predicted_lower=lo, predicted_upper=hi)

    def _step(self, t: int):
        request = self._request(t)
        outcome = self.solver.solve(request)
        solve_time = outcome.solve_time
        if outcome.solution.values is not None:
            values = outcome.solution.values
            if not outcome.clean:
                self.failures.append(StepFailure(
                    step=t, kind="solver", name="(lazy activation)", text="", subformula=None,
                    window=None, action="applied the last prediction",
                    message=f"lazy activation did not settle in {outcome.iterations} solves; "
                            "the applied plan may violate an obstacle row (raise "
                            "max_lazy_iterations)"))
            plan = values[self.model.layout.input_cols][self.h:]
            self.queue = list(plan[1:])
            return (plan[0], solve_time, outcome.iterations, outcome.live_binaries,
                    outcome.nodes, float(outcome.solution.objective))
        u, extra = self._fallback(t, request, outcome)
        return u, solve_time + extra, outcome.iterations, outcome.live_binaries, \
            outcome.nodes, float("nan")

    def _fallback(self, t: int, request: StepRequest, outcome) -> tuple[np.ndarray, float]:
        """Diagnose a failed step, record it, and return the safe input (module docstring)."""
        extra = 0.0
        kind = "infeasible" if outcome.solution.status.code == "infeasible" else "solver"
        status = outcome.solution.model_status
        label = SOLVER_LABELS[outcome.solution.solver]
        goal = self.active if (self.active is not None and request.goal_on.any()) else None
        if goal is not None:
            retry = self.solver.solve(request, goals=False)
            extra += retry.solve_time
            if retry.solution.values is not None:
                g = self.spec.goals[goal]
                plan = retry.solution.values[self.model.layout.input_cols][self.h:]
                self.queue = list(plan[1:])
                self.failures.append(StepFailure(
                    step=t, kind=kind, name=g.name, text=g.text,
                    subformula=self.spec.conjuncts[g.conjunct], window=g.window,
                    action="safety-only re-solve (goal dropped)",
                    message=f"no input meets goal {g.name!r} ({g.text}) in steps "
                            f"[{g.window[0]}, {g.window[1]}] from the state at step {t} "
                            f"({label}: {status}); applied the safety-only plan"))
                return plan[0], extra
        culprit = None
        live = np.flatnonzero(request.required.any(axis=1))
        for p in live:
            disabled = np.zeros(len(self.spec.invariants), bool)
            disabled[p] = True
            retry = self.solver.solve(request, disabled=disabled, goals=False)
            extra += retry.solve_time
            if retry.solution.values is not None:
                culprit = int(p)
                break
        if self.queue:
            u, action = self.queue.pop(0), "previous plan's next input"
        else:
            u, action = np.zeros(self.m), "zero input"
        if culprit is None:
            name, text, sub, window = "(unknown)", "dynamics and bounds", None, None
            what = "no input meets the dynamics, bounds and invariants"
        else:
            part = self.spec.invariants[culprit]
            name, text, sub = part.name, part.text, part.body
            cols = np.flatnonzero(request.required[culprit])
            first = t - self.h
            window = (int(first + cols.min()), int(first + cols.max()))
            what = f"no input keeps {part.name!r} ({part.text}) over steps [{window[0]}, " \
                   f"{window[1]}]"
        self.failures.append(StepFailure(
            step=t, kind=kind, name=name, text=text, subformula=sub, window=window,
            action=action, message=f"{what} from the state at step {t} ({label}: {status}); "
                                   f"applied the {action}"))
        return np.asarray(u, float), extra
