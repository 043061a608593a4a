"""The exact planner: one mixed-integer linear program over the whole horizon, solved by HiGHS
(default) or Gurobi (`planners.milp.solvers`).

`plan_milp` solves, for a `Scenario` with dynamics ``x_{t+1} = A x_t + B u_t``, signal
``y_t = C x_t + D u_t``, state and input boxes and a specification phi (horizon T), either

    min  sum_t ||u_t||_1        s.t.  rho(phi, y) >= rho_min            ("min-input", the
                                                                         paper's eq. 12/15)
    max  rho(phi, y) - lambda sum_t ||u_t||_1                           ("max-rho")

through the encoding of `planners.milp.encoding.strong` (negation normal form; binaries only for
disjunctions, eventually, until and release; per-row tight big-M; value cuts on root-level
eventually windows), and returns a `Plan` whose robustness is recomputed with the exact kernels
of `stljax.kernels.robustness`. The model is built in one `highspy` ``passModel`` call
(`planners.milp.model`); `build_model` returns it for callers that re-solve with changed
bounds (the receding-horizon MPC). Long always-conjuncts are generated lazily
(`planners.milp.lazy`); a min-input warm start that meets the spec bounds the cost and, through
it, the states of every step (`planners.milp.tighten`). From rest, a reach-avoid goal is
required at the end of its window only, which keeps the optimal cost and drops the window's
binaries (`planners.milp.waiting`).

Failures are explicit: a specification that cannot be met raises `InfeasibleSpecError` naming
the sub-formula and window that attain the best achievable robustness (found by re-solving the
max-rho problem; "the best found" when that search stops at its time limit), or the region
that ``rho_min`` empties (found before any solve); a solver stopped without any feasible plan
raises `SolverError`.

>>> from planners.scenarios.scenario import load_scenario
>>> plan = plan_milp(load_scenario("reach-avoid"))          # doctest: +SKIP
>>> plan.status.has_plan and plan.exact_rho >= plan.rho_min - 1e-6   # doctest: +SKIP
True
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np

from planners.errors import InfeasibleSpecError
from planners.errors import InfeasibleWitness
from planners.errors import SolverError
from planners.milp.diagnosis import check_encodable
from planners.milp.diagnosis import check_regions
from planners.milp.diagnosis import witness_from_plan
from planners.milp.lazy import solve_lazy
from planners.milp.lazy import split_lazy
from planners.milp.model import MilpModel
from planners.milp.model import MilpSolution
from planners.milp.model import build_milp
from planners.milp.options import ENCODINGS  # noqa: F401 (re-exported)
from planners.milp.options import MilpOptions
from planners.milp.solvers import SOLVER_LABELS
from planners.milp.solvers import check_solver
from planners.milp.tighten import solve_tightened
from planners.milp.waiting import WaitingReduction
from planners.milp.waiting import waiting_reduction
from planners.plan import Plan
from planners.plan import PlanStatus
from planners.progress import phase
from planners.scenarios.scenario import Scenario
from stljax.language.formula import Formula
from stljax.language.formula import nnf
from stljax.language.formula import predicates
from stljax.language.printing import to_string

# Gaps: HiGHS's defaults for the input cost; for max-rho the solver's rho must match the exact
# robustness of its own trajectory to 1e-6, which holds once the absolute gap is below that.
_DEFAULT_GAPS = {"min-input": (1e-4, 1e-6), "max-rho": (1e-6, 1e-7)}


def build_model(
    scenario: Scenario, options: MilpOptions | None = None, *,
    fixed_states: np.ndarray | None = None, eval_times: np.ndarray | None = None,
    truncate: bool = False, formula_nnf: Formula | None = None,
    requirements: tuple[tuple[Formula, np.ndarray], ...] = (),
    step_bounds: tuple[np.ndarray, np.ndarray] | None = None,
) -> MilpModel:
    """Build (and pass to the solver) the MILP of a scenario without solving it.

    Args:
        scenario: the problem; its `PlannerOptions` give the objective, rho_min, big-M,
            horizon and input weight (change them with ``scenario.with_options(...)``).
        options: `MilpOptions` (default: ``MilpOptions()``); of them the encoding,
            ``reachability`` (makes the model specific to x0; use False for a model whose
            fixed states will change), ``choice_cuts`` (x0-specific too) and
            ``verbose`` and ``solver`` apply here.
        fixed_states: ``(k, n)`` leading states fixed (default: just ``x0``).
        eval_times: signal indices at which the spec must hold (default ``[0]``).
        truncate: truncated semantics at the horizon's end instead of an error.
        formula_nnf: encode this NNF formula instead of the scenario's (a part of it: the
            base of lazy row generation, `planners.milp.lazy`).
        requirements: further ``(NNF formula, signal indices)`` pairs (see `build_milp`).
        step_bounds: per-step state bounds (see `build_milp`; `planners.milp.tighten`).
    """
    options = _options(options)
    sc = scenario
    opts = sc.options
    system = sc.system
    fixed = sc.x0[None, :] if fixed_states is None else np.atleast_2d(
        np.asarray(fixed_states, float))
    if fixed.shape[1] != system.n_states:
        raise ValueError(f"fixed_states must have {system.n_states} columns, got {fixed.shape}")
    times = np.asarray([0] if eval_times is None else eval_times, np.int64)
    T = sc.horizon
    if opts.horizon is None:
        T = max(T + int(times.max()), fixed.shape[0] - 1, 1)
    formula = nnf(sc.formula) if formula_nnf is None else formula_nnf
    _check_encodable(sc, formula)
    if opts.objective == "min-input":
        check_regions(nnf(sc.formula), opts.rho_min, signals=sc.signals)
    try:
        return build_milp(
            system.A, system.B, system.C, system.D, fixed, formula, T,
            state_lower=sc.state_lower, state_upper=sc.state_upper,
            input_lower=sc.input_lower, input_upper=sc.input_upper,
            objective=opts.objective, rho_min=opts.rho_min, input_weight=opts.input_weight,
            big_m=opts.big_m, reachability=options.reachability, encoding=options.encoding,
            eval_times=times, truncate=truncate, choice_cuts=options.choice_cuts,
            verbose=options.verbose, requirements=requirements, step_bounds=step_bounds,
            solver=options.solver,
        )
    except ValueError as exc:
        if isinstance(exc, InfeasibleSpecError):
            raise
        raise ValueError(f"scenario {sc.name!r}: {exc}") from None


def plan_milp(
    scenario: Scenario, options: MilpOptions | None = None, *,
    warm_start: Plan | np.ndarray | str | None = None, solver: str | None = None,
) -> Plan:
    """Plan open loop over the whole horizon (see the module docstring).

    Args:
        scenario: the problem; its `PlannerOptions` give the objective (``"min-input"`` or
            ``"max-rho"``), rho_min (metres for region predicates), big_m, horizon (steps),
            time_limit (seconds; on expiry the best plan so far is returned, status
            TIME_LIMIT, with its gap), threads, mip_rel_gap (None: 1e-4 for min-input, 1e-6
            for max-rho) and the input weight lambda of max-rho; change them with
            ``scenario.with_options(time_limit=10, ...)``.
        options: how the MILP is built and solved (`MilpOptions`; default ``MilpOptions()``).
        warm_start: a `Plan` or ``(T_u, m)`` inputs, given to the solver as a starting solution
            after `MilpModel.polish_solution` (the best plan with its discrete choices); or
            ``"gradient"``: plan first with the gradient planner (`planners.seeds`,
            stopped at its first plan that meets the spec) and start from that plan; or
            ``"mpc"``: run the receding-horizon MPC closed loop over the horizon and start
            from its inputs (zero after it stops). The seed's seconds are in
            ``info["warm_start"]``, not in ``solve_time``.
        solver: the back end, ``"highs"`` or ``"gurobi"``: shorthand for
            ``MilpOptions(solver=...)`` (None: the options' own, HiGHS by default).

    Returns:
        The `Plan` (``planner="milp"``); with lazy row generation ``info["lazy"]`` holds the
        rounds and the activated instances, and ``model_size`` is the final round's model;
        with tightening ``info["tighten"]`` holds its rounds (their LPs count in
        ``solve_time``); with the waiting reduction ``info["waiting"]`` says so.

    Raises:
        InfeasibleSpecError: the specification cannot be met (with ``rho >= rho_min``).
        SolverError: the solver stopped without any feasible plan, or failed.
        SolverUnavailableError: the solver cannot run here (package, licence, model size).
    """
    options = _options(options)
    if solver is not None and solver != options.solver:
        options = dataclasses.replace(options, solver=solver)
    check_solver(options.solver)  # before any work: a missing package or licence
    sc = scenario
    opts = sc.options
    _check_encodable(sc, sc.formula)  # before any seed is planned
    rel_default, abs_default = _DEFAULT_GAPS[opts.objective]
    seed_info = None
    if isinstance(warm_start, str):
        warm_start, seed_info = _seed(sc, warm_start)
    inputs0 = None
    if warm_start is not None:
        inputs0 = warm_start.inputs if isinstance(warm_start, Plan) else np.asarray(warm_start)
    strong = options.encoding == "strong"
    spec_nnf = nnf(sc.formula)
    reduction = None
    if options.waiting and strong:
        system = sc.system
        reduction = waiting_reduction(
            spec_nnf, objective=opts.objective, A=system.A, D=system.D, x0=sc.x0,
            input_lower=sc.input_lower, input_upper=sc.input_upper, n_fixed=1,
            horizon=sc.horizon)
    if reduction is not None:
        spec_nnf = reduction.formula
        if inputs0 is not None:
            threshold = float(opts.rho_min) if opts.objective == "min-input" else None
            inputs0 = reduction.shift(inputs0, sc.system, sc.x0, threshold)
    solve_kwargs = dict(
        threads=opts.threads,
        mip_rel_gap=opts.mip_rel_gap if opts.mip_rel_gap is not None else rel_default,
        mip_abs_gap=options.mip_abs_gap if options.mip_abs_gap is not None else abs_default,
        warm_start=inputs0, polish=options.polish, improve_warm_start=True,
        options={"highs": MAX_RHO_HIGHS_OPTIONS} if opts.objective == "max-rho" else None)
    if options.tighten and inputs0 is not None and opts.objective == "min-input" and strong:
        plan = _plan_tightened(sc, spec_nnf, inputs0, options, solve_kwargs)
        if plan is not None:
            return _with_seed(plan, seed_info, reduction)
    if options.lazy is not None and strong:
        base, parts = split_lazy(spec_nnf, sc.horizon, min_instances=options.lazy.min_instances)
        if parts:
            return _with_seed(_plan_lazy(sc, spec_nnf, base, parts, options, solve_kwargs),
                              seed_info, reduction)
    start = time.perf_counter()
    phase("building the MILP")
    model = build_model(sc, options, formula_nnf=spec_nnf)
    build_time = time.perf_counter() - start
    phase(f"MILP ({model.size.n_binary} binaries)")
    solution = model.solve(time_limit=opts.time_limit, **solve_kwargs)
    if solution.values is None:
        _raise_for(solution, sc, options)
    return _with_seed(plan_from_solution(model, sc, solution, build_time=build_time), seed_info,
                      reduction)


def _check_encodable(sc: Scenario, formula: Formula) -> None:
    """`check_encodable`, the message naming the scenario."""
    check_encodable(formula, signals=sc.signals, planner=f"scenario {sc.name!r}: the MILP planner")


def _options(options: MilpOptions | None) -> MilpOptions:
    if options is None:
        return MilpOptions()
    if not isinstance(options, MilpOptions):
        raise TypeError(f"options must be a MilpOptions, got {type(options).__name__} (the "
                        "scenario's options change with scenario.with_options(...))")
    return options


#: HiGHS options of max-rho solves: every trajectory is feasible there (rho is free), so the
#: feasibility-jump heuristic only finds what any rollout gives; min-input keeps it
#: (docs/choices.md).
MAX_RHO_HIGHS_OPTIONS = {"mip_heuristic_run_feasibility_jump": False}


#: Named warm-start sources of ``plan_milp(warm_start=NAME)``: each maps a scenario to the plan
#: or ``(T_u, m)`` inputs to start from and what it took. Registered from above the MILP
#: (`planners.seeds`: the gradient planner and the MPC), so this package imports neither.
SEED_SOURCES: dict[str, Callable[[Scenario], tuple[Plan | np.ndarray, dict]]] = {}


def register_seed(name: str, source: Callable[[Scenario], tuple[Plan | np.ndarray, dict]]):
    """Make ``plan_milp(warm_start=name)`` start from ``source(scenario)``."""
    SEED_SOURCES[name] = source


def _seed(sc: Scenario, source: str) -> tuple[Plan | np.ndarray, dict]:
    """The plan (or inputs) to warm-start ``sc`` from, and what it took
    (``info["warm_start"]``)."""
    if source not in SEED_SOURCES:
        raise ValueError(f"warm_start must be a Plan, inputs or one of {tuple(SEED_SOURCES)}, "
                         f"got {source!r}")
    start = time.perf_counter()
    phase(f"warm start: {source} planner")
    seed, info = SEED_SOURCES[source](sc)
    return seed, {"source": source, "seconds": time.perf_counter() - start, **info}


def _with_seed(plan: Plan, seed_info: dict | None, reduction: WaitingReduction | None) -> Plan:
    info = dict(plan.info)
    if seed_info is not None:
        info["warm_start"] = seed_info
    if reduction is not None:
        info["waiting"] = reduction.summary()
    return dataclasses.replace(plan, info=info)


#: HiGHS options of the tightened solves, which start from an incumbent near the optimum
#: within tight bounds: no RINS/RENS sub-MIPs searching for better plans (docs/choices.md).
TIGHTENED_HIGHS_OPTIONS = {"mip_heuristic_run_rins": False, "mip_heuristic_run_rens": False}


def read_coordinates(formula: Formula, C: np.ndarray) -> np.ndarray:
    """The state coordinates that the predicates of ``formula`` read through ``y = C x``."""
    channels = sorted({c for p in predicates(formula) for c in p.channels})
    if not channels:
        return np.zeros(0, np.int64)
    return np.flatnonzero(np.any(np.asarray(C)[channels] != 0.0, axis=0))


def _plan_tightened(sc: Scenario, spec_nnf: Formula, inputs0: np.ndarray,
                    options: MilpOptions, solve_kwargs: dict) -> Plan | None:
    """`plan_milp` by objective-cutoff bound tightening from a warm start
    (`planners.milp.tighten.solve_tightened`) for the specification ``spec_nnf``; None when
    the warm start misses it."""
    opts = sc.options

    def build(bounds):
        step = None if bounds is None else (bounds.lower, bounds.upper)
        phase("building the MILP" + ("" if bounds is None else " (tightened bounds)"))
        return build_model(sc, options, step_bounds=step, formula_nnf=spec_nnf)

    def solve(model: MilpModel, seconds: float | None, inputs: np.ndarray) -> MilpSolution:
        # solve_tightened starts from the polished warm start, then from the incumbents:
        # no second polish per round
        phase(f"MILP, tightened ({model.size.n_binary} binaries)")
        return model.solve(time_limit=seconds, **dict(
            solve_kwargs, warm_start=inputs, improve_warm_start=False,
            options={"highs": dict((solve_kwargs["options"] or {}).get("highs", {}),
                                   **TIGHTENED_HIGHS_OPTIONS)}))

    result = solve_tightened(build, solve, inputs0, time_limit=opts.time_limit,
                             threads=opts.threads or 2,
                             coordinates=read_coordinates(spec_nnf, sc.system.C))
    if result is None:
        return None
    solution = result.solution
    if solution.values is None:  # only if the solver failed: the warm start is a plan
        _raise_for(solution, sc, options, elapsed=result.solve_time)
    plan = plan_from_solution(result.model, sc, solution, build_time=result.build_time)
    info = dict(plan.info, tighten={"rounds": list(result.rounds)})
    return dataclasses.replace(plan, solve_time=float(result.solve_time), info=info)


def _plan_lazy(sc: Scenario, spec_nnf: Formula, base: Formula, parts, options: MilpOptions,
               solve_kwargs: dict) -> Plan:
    """`plan_milp` by lazy row generation (`planners.milp.lazy.solve_lazy`) for the
    specification ``spec_nnf`` (split into ``base`` and ``parts``); ``sc`` and ``options``
    carry every option, ``solve_kwargs`` are `MilpModel.solve`'s."""
    opts = sc.options
    lazy_options = options.lazy

    rounds = [0]

    def build(requirements):
        rounds[0] += 1
        phase(f"building the MILP (lazy round {rounds[0]})")
        return build_model(sc, options, formula_nnf=base, requirements=requirements)

    def solve(model: MilpModel, seconds_left: float | None) -> MilpSolution:
        phase(f"MILP, lazy round {rounds[0]} ({model.size.n_binary} binaries)")
        return model.solve(time_limit=seconds_left, **solve_kwargs)

    def threshold(model: MilpModel, solution: MilpSolution) -> float:
        if opts.objective == "min-input":
            return float(opts.rho_min)
        constant = model.info.extra.get("constant_rho")
        return float(solution.values[model.layout.rho_col]) if constant is None else constant

    result = solve_lazy(build, solve, parts, lambda m, s: plan_signal(m, sc, s)[2], threshold,
                        time_limit=opts.time_limit, options=lazy_options)
    solution = result.solution
    # Ctrl-C: keep the round's incumbent; its exact rho tells whether it meets the spec
    interrupted = solution.status is PlanStatus.INTERRUPTED and solution.values is not None
    if not result.complete and not interrupted:
        out_of_time = (result.rounds < lazy_options.max_rounds
                       and solution.status is not PlanStatus.INFEASIBLE)
        if out_of_time and solve_kwargs["warm_start"] is not None:
            return _plan_from_warm_start(sc, spec_nnf, result, parts, options, solve_kwargs)
        if solution.values is None:
            _raise_for(solution, sc, options, elapsed=result.solve_time, rounds=result.rounds)
        if result.rounds < lazy_options.max_rounds:
            raise SolverError(
                f"scenario {sc.name!r}: the time limit ({opts.time_limit:g} s) ran out after "
                f"{result.rounds} rounds of lazy row generation, before a plan met every "
                "instance of the always-conjuncts; raise the time limit, give a warm start "
                "(warm_start='mpc' or 'gradient', --warm-start on the command line) or pass "
                "MilpOptions(lazy=None)")
        return plan_milp(sc, dataclasses.replace(options, lazy=None, tighten=False),
                         warm_start=solve_kwargs["warm_start"])
    plan = plan_from_solution(result.model, sc, solution, build_time=result.build_time)
    info = dict(plan.info, lazy=result.summary(parts))
    return dataclasses.replace(plan, solve_time=float(result.solve_time), info=info)


#: Seconds the full model gets in `_plan_from_warm_start` (after the time limit has run out):
#: enough to complete the warm start into a solution and hand it back.
WARM_START_FALLBACK_SECONDS = 1.0


def _plan_from_warm_start(sc: Scenario, spec_nnf: Formula, result, parts,
                          options: MilpOptions, solve_kwargs: dict) -> Plan:
    """Lazy rounds ran out of time with a warm start given: the full model (every instance),
    started from the warm start, returns it -- or better -- as the time-limit incumbent.

    A relaxed round's incumbent that misses a left-out instance is no plan of the full
    problem, but the warm start may be; so the time limit still returns the best plan known,
    with the full model's gap (``info["lazy"]["bound"]`` keeps the last round's dual bound in
    the plan's objective sense, a valid bound of the full problem too: a lower bound of the
    input cost, an upper bound of max-rho's objective). Overshoots the time limit by at most
    `WARM_START_FALLBACK_SECONDS` plus the build.
    """
    start = time.perf_counter()
    model = build_model(sc, options, formula_nnf=spec_nnf)
    build_time = time.perf_counter() - start
    solution = model.solve(time_limit=WARM_START_FALLBACK_SECONDS, **solve_kwargs)
    if solution.values is None:
        raise SolverError(
            f"scenario {sc.name!r}: the time limit ({sc.options.time_limit:g} s) ran out after "
            f"{result.rounds} rounds of lazy row generation, before a plan met every instance "
            "of the always-conjuncts, and the warm start does not meet the specification; "
            "raise the time limit or pass MilpOptions(lazy=None)")
    plan = plan_from_solution(model, sc, solution, build_time=result.build_time + build_time)
    bound = result.solution.dual_bound  # the model minimises: max-rho's is -(rho - ...)
    if bound is not None and model.info.objective == "max-rho":
        bound = -bound
    lazy = dict(result.summary(parts), fallback="the warm start in the full model",
                bound=bound)
    return dataclasses.replace(plan, solve_time=float(result.solve_time + solution.solve_time),
                               info=dict(plan.info, lazy=lazy))


def plan_signal(model: MilpModel, scenario: Scenario, solution: MilpSolution):
    """``(states, inputs, signal)`` of a feasible solution: ``(N+1, n)``, ``(N_u, m)`` and
    ``(N+1, n_signals)`` with ``y_t = C x_t + D u_t``."""
    lay = model.layout
    x = solution.values
    states = x[lay.state_cols]
    inputs = x[lay.input_cols]
    system = scenario.system
    n_samples = states.shape[0]
    u_sig = np.zeros((n_samples, system.n_inputs))
    u_sig[: min(n_samples, inputs.shape[0])] = inputs[:n_samples]
    return states, inputs, states @ system.C.T + u_sig @ system.D.T


def plan_from_solution(model: MilpModel, scenario: Scenario, solution: MilpSolution, *,
                       build_time: float = 0.0, eval_times: np.ndarray | None = None,
                       truncate: bool = False) -> Plan:
    """Turn a feasible `MilpSolution` of ``model`` into a `Plan` (exact rho recomputed)."""
    if solution.values is None:
        raise SolverError(f"no feasible solution to turn into a plan ({solution.model_status})")
    lay = model.layout
    x = solution.values
    states, inputs, signal = plan_signal(model, scenario, solution)
    system = scenario.system
    times = np.asarray([0] if eval_times is None else eval_times, np.int64)
    exact = exact_robustness(scenario.formula, signal, times, truncate=truncate)
    opts = scenario.options
    constant = model.info.extra.get("constant_rho")
    if model.info.objective == "max-rho":
        solver_rho = float(x[lay.rho_col]) if constant is None else float(constant)
        rho_min = None
    else:
        solver_rho = float(opts.rho_min)
        rho_min = float(opts.rho_min)
    info = {
        "solver": solution.solver,
        "model_status": solution.model_status,
        "encoding": model.info.encoding,
        "big_m": model.info.big_m,
        "reachability": model.info.reachability,
        "node_count": solution.node_count,
        "dual_bound": solution.dual_bound,
        "polished": solution.polished,
        "warm_start_used": solution.warm_start_used,
        "warm_start_objective": (None if solution.warm_start_objective is None else (
            -solution.warm_start_objective if model.info.objective == "max-rho"
            else solution.warm_start_objective)),
        "columns_by_kind": model.arrays.kind_counts(),
        "binaries_by_operator": dict(model.info.stats.binaries),
        "largest_big_m": model.info.stats.largest_m,
        "encode_time": model.info.encode_time,
        "choice_cuts": model.info.extra.get("choice_cuts"),
        "eval_times": times.tolist(),
    }
    # the model minimises; a max-rho plan reports the maximised rho - lambda sum|u|.
    objective = float(solution.objective)
    if model.info.objective == "max-rho":
        objective = -objective
    return Plan(
        states=states, inputs=inputs, signal=signal, dt=system.dt, spec=scenario.formula,
        objective_kind=model.info.objective, objective=objective,
        solver_rho=solver_rho, exact_rho=exact, rho_min=rho_min, status=solution.status,
        mip_gap=solution.mip_gap, build_time=float(build_time or model.info.build_time),
        solve_time=float(solution.solve_time), model_size=model.size, planner="milp",
        info=info,
    )


def exact_robustness(formula, signal: np.ndarray, times, *, truncate: bool = False) -> float:
    """``min_t rho(formula, signal, t)`` over ``times`` with `stljax.kernels.robustness` in
    float64."""
    import jax

    from stljax.kernels.robustness import robustness

    with jax.enable_x64(True):
        values = [float(robustness(formula, np.asarray(signal, np.float64), int(t),
                                   truncate=truncate)) for t in np.atleast_1d(times)]
    return float(min(values))


def _raise_for(solution: MilpSolution, sc: Scenario, options: MilpOptions, *,
               elapsed: float | None = None, rounds: int = 1) -> None:
    """Raise the error for a solve without a plan; ``elapsed`` and ``rounds``: the seconds
    and solves of lazy row generation (default: this one solve)."""
    status = solution.status
    time_limit = sc.options.time_limit
    name = sc.name
    label = SOLVER_LABELS[solution.solver]
    if status is PlanStatus.INFEASIBLE:
        opts = sc.options
        if opts.objective == "min-input" and options.diagnose:
            try:
                best = plan_milp(sc.with_options(objective="max-rho", input_weight=0.0),
                                 MilpOptions(encoding=options.encoding, diagnose=False,
                                             verbose=options.verbose, solver=options.solver))
            except InfeasibleSpecError as exc:
                raise InfeasibleSpecError(
                    f"scenario {name!r}: no trajectory within the dynamics and bounds satisfies "
                    "the specification at all (even its best robustness is -inf)", exc.witness
                ) from None
            except SolverError:
                best = None
            if best is not None:
                witness = witness_from_plan(sc.formula, best.signal, best.horizon,
                                            best_rho=best.exact_rho, rho_min=opts.rho_min,
                                            proven=best.status is PlanStatus.OPTIMAL)
                raise InfeasibleSpecError(_infeasible_message(sc, witness), witness)
        witness = InfeasibleWitness(subformula=sc.formula, window=None, best_rho=-np.inf,
                                    rho_min=sc.options.rho_min)
        what = ("the specification cannot be met with rho >= "
                f"{sc.options.rho_min:g}" if sc.options.objective == "min-input"
                else "no trajectory within the dynamics and bounds satisfies the specification")
        raise InfeasibleSpecError(f"scenario {name!r}: {what} ({label}: infeasible)", witness)
    if status.has_plan:
        seconds = solution.solve_time if elapsed is None else elapsed
        spent = f"{seconds:.1f} s" if rounds == 1 else (
            f"{seconds:.1f} s in {rounds} rounds of lazy row generation")
        raise SolverError(
            f"scenario {name!r}: {label} stopped ({solution.model_status}) after "
            f"{spent} without any feasible plan; raise the time limit "
            f"(now {time_limit:g} s) or give a warm start (warm_start='mpc' or 'gradient', "
            "--warm-start on the command line)"
        )
    raise SolverError(f"scenario {name!r}: {label} failed: {solution.model_status} "
                      f"({status.message})")


def _infeasible_message(sc: Scenario, witness: InfeasibleWitness) -> str:
    sub = to_string(witness.subformula, sc.signals)
    where = ""
    if witness.window is not None:
        a, b = witness.window
        dt = sc.dt
        where = (f" at step {a} ({a * dt:g} s)" if a == b
                 else f" over steps [{a}, {b}] ({a * dt:g}-{b * dt:g} s)")
    best = ("the best achievable robustness is" if witness.best_rho_proven else
            "the best robustness found (the search for a better one stopped at the time "
            "limit, not proven the best) is")
    return (
        f"scenario {sc.name!r}: the specification cannot be met with rho >= "
        f"{witness.rho_min:g}: {best} {witness.best_rho:.4g}, attained by {sub}{where}"
    )
