"""The gradient planner: smooth robustness, many restarts at once, certified by the exact kernels.

`plan_gradient` solves, for a `Scenario`, the smooth relaxation of the MILP planner's problem
over the whole horizon, open loop:

    min over u_0..u_{T_u-1}   -min(rho_beta(phi, y), cap) + lambda sum_t ||u_t||_1
                              + w sum_t ||violation of the state bounds at t||^2
    s.t. x_{t+1} = A x_t + B u_t (or the unicycle), y_t = C x_t + D u_t, u_t in the input box

where ``rho_beta`` is the smooth robustness of `stljax.smooth` (sound variant by default: a
certified lower bound of the exact one), the input box is kept by the reparametrisation
``u = lo + (hi - lo)(tanh(theta) + 1)/2`` and the state bounds by the smooth penalty. For the
max-rho objective ``cap = +inf`` and ``lambda`` is the scenario's input weight; for min-input
``cap = rho_min + cap_margin`` (robustness above it is not rewarded, so the input cost takes
over) and ``lambda = min_input_weight``. Adam (optax) runs R restarts in one vectorised,
jit-compiled program (`planners.gradient_loop`) while ``beta`` is annealed geometrically.

Each restart proposes its final iterate and its best checkpoint; the plan is the proposal
that is best by the **exact** robustness (`stljax.robustness`, float64): for max-rho the
largest ``rho - lambda ||u||_1`` within the state bounds, for min-input the least ``||u||_1``
among those with ``rho >= rho_min`` (else the largest rho). The returned `Plan` carries the
exact robustness, the smooth one (``solver_rho``: the loss's variant at the final temperature
``beta_end``; ``info["sound_rho"]``, a certified lower bound), iterations, and compile time
(``build_time``) apart from run time (``solve_time``).

The unicycle (``GradientOptions(model="unicycle")``) is planned directly, which the MILP
cannot: states ``[x, y, theta]``, inputs ``[v, omega]`` within ``±speed_limit``,
``±turn_rate_limit``, and the specification read on ``[x, y, v cos theta, v sin theta]`` (the
double integrator's signal), bounded by the scenario's state bounds.

>>> from planners.scenario import load_scenario
>>> plan = plan_gradient(load_scenario("reach-avoid"))           # doctest: +SKIP
>>> plan.satisfied                                               # doctest: +SKIP
True
"""

from __future__ import annotations

import math
import numbers
import time
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from planners.dynamics import LinearSystem
from planners.dynamics import rollout
from planners.gradient_loop import LoopConfig
from planners.gradient_loop import LoopData
from planners.gradient_loop import compiled_runner
from planners.gradient_loop import trajectory
from planners.plan import Plan
from planners.plan import PlanStatus
from planners.scenario import Scenario
from planners.unicycle import Unicycle
from stljax.formula import predicates
from stljax.horizon import horizon as formula_horizon
from stljax.robustness import robustness
from stljax.smooth import smooth_robustness

MODELS = ("linear", "unicycle")
INPUT_MAPS = ("tanh", "clip")
OBJECTIVES = ("min-input", "max-rho")


@dataclass(frozen=True)
class GradientOptions:
    """Options of the gradient planner.

    Attributes:
        restarts: R, independent initial guesses optimised together (>= 1).
        iterations: Adam steps (rounded up to a multiple of ``check_every``).
        check_every: steps between checkpoints (each rates every restart; early stop).
        learning_rate: Adam's initial step size in parameter space (``tanh`` units).
        learning_rate_end: the final one (``None``: learning_rate / 25).
        refine_fraction: share of the iterations (the last ones) over which the step size
            decays geometrically from learning_rate to learning_rate_end; before, it is
            constant (exploration).
        beta_start, beta_end: temperature schedule in 1/(signal unit); ``None``: 2/L and
            20000/L, with L the largest finite width of the signal channels the spec reads.
        rho_cap: cap of the robustness term; ``None``: +inf for max-rho,
            ``rho_min + cap_margin`` for min-input.
        cap_margin: ``None``: 0.01 L.
        min_input_weight: lambda of the input cost for the min-input objective.
        state_penalty: w, weight of the squared, width-normalised violation of the state
            bounds shrunk by ``bound_margin``.
        bound_margin: the penalty keeps the states inside the box shrunk by this fraction of
            each finite width, so that the plans keep the true bounds exactly (a hard
            requirement of the MILP, e.g. for warm starts) although a penalty is soft.
        violation_tol: largest width-normalised violation of the true bounds of an
            acceptable plan.
        init_scale: standard deviation of the initial parameters (restart 0 starts at 0).
        sound: use the sound smooth robustness in the loss (a certified lower bound).
        stop_when_certified: stop at the first checkpoint where some restart is certified
            (sound rho > 0, or >= rho_min, within the bounds): the fastest certified plan.
        seed: PRNG seed of the initial guesses.
        model: ``"linear"`` (the scenario's system) or ``"unicycle"``.
        speed_limit: unicycle ``|v|`` bound (m/s); ``None``: the largest finite velocity
            bound of the scenario (states 2 and 3), else 1.
        turn_rate_limit: unicycle ``|omega|`` bound (rad/s).
        initial_heading: unicycle theta_0 (rad); ``None``: the direction of the scenario's
            initial velocity (0 at rest).
        substeps: RK4 steps per sample of the unicycle.
        input_map: ``"tanh"`` (``u = lo + (hi - lo)(tanh(theta) + 1)/2``) or ``"clip"``
            (Adam on the scaled input, projected onto the box after each step).
        dtype: ``"float32"`` (default, fastest on CPU) or ``"float64"`` for the optimisation;
            the exact robustness of the candidates is always computed in float64.
    """

    restarts: int = 64
    iterations: int = 2000
    check_every: int = 25
    learning_rate: float = 0.05
    learning_rate_end: float | None = None
    refine_fraction: float = 0.5
    beta_start: float | None = None
    beta_end: float | None = None
    rho_cap: float | None = None
    cap_margin: float | None = None
    min_input_weight: float = 0.01
    state_penalty: float = 100.0
    bound_margin: float = 1e-3
    violation_tol: float = 1e-9
    init_scale: float = 0.5
    sound: bool = True
    stop_when_certified: bool = False
    seed: int = 0
    model: str = "linear"
    speed_limit: float | None = None
    turn_rate_limit: float = math.pi / 2
    initial_heading: float | None = None
    substeps: int = 4
    input_map: str = "tanh"
    dtype: str = "float32"

    def __post_init__(self) -> None:
        for name in ("restarts", "iterations", "check_every", "substeps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        positive = ["learning_rate", "turn_rate_limit", "violation_tol"]
        nonneg = ["min_input_weight", "state_penalty", "init_scale", "bound_margin"]
        if not 0.0 <= self.refine_fraction <= 1.0:
            raise ValueError(f"refine_fraction must be in [0, 1], got {self.refine_fraction!r}")
        optional_positive = ["beta_start", "beta_end", "speed_limit", "learning_rate_end"]
        for name in positive + [n for n in optional_positive if getattr(self, n) is not None]:
            _check_real(getattr(self, name), name, positive=True)
        for name in nonneg:
            _check_real(getattr(self, name), name, positive=False)
        if self.cap_margin is not None:
            _check_real(self.cap_margin, "cap_margin", positive=False)
        if self.rho_cap is not None and (not isinstance(self.rho_cap, numbers.Real)
                                         or math.isnan(self.rho_cap)):
            raise ValueError(f"rho_cap must be a number, got {self.rho_cap!r}")
        if self.model not in MODELS:
            raise ValueError(f"model must be one of {MODELS}, got {self.model!r}")
        if self.input_map not in INPUT_MAPS:
            raise ValueError(f"input_map must be one of {INPUT_MAPS}, got {self.input_map!r}")
        if self.dtype not in ("float32", "float64"):
            raise ValueError(f"dtype must be 'float32' or 'float64', got {self.dtype!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, numbers.Integral):
            raise ValueError(f"seed must be an integer, got {self.seed!r}")

    @property
    def chunks(self) -> int:
        return -(-self.iterations // self.check_every)


def _check_real(value: object, name: str, *, positive: bool) -> None:
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(
        value) and (value > 0 if positive else value >= 0)
    if not ok:
        kind = "positive" if positive else "non-negative"
        raise ValueError(f"{name} must be a {kind} finite number, got {value!r}")


# ---------------------------------------------------------------------------------------------
# Problem set-up


def signal_scale(scenario: Scenario) -> float:
    """L: the largest finite width of the signal channels the spec reads (1 if none)."""
    read = sorted({c for p in predicates(scenario.formula) for c in p.channels})
    C = scenario.system.C
    widths = []
    for c in read:
        if c >= C.shape[0]:
            continue
        row = C[c]
        nz = np.flatnonzero(row)
        if nz.size == 1:
            j = nz[0]
            w = abs(row[j]) * (scenario.state_upper[j] - scenario.state_lower[j])
            if np.isfinite(w) and w > 0:
                widths.append(float(w))
    return max(widths, default=1.0)


@dataclass(frozen=True)
class _Problem:
    cfg: LoopConfig
    data: LoopData
    objective: str
    rho_min: float | None
    input_weight: float
    scale: float
    bounded_lower: np.ndarray
    bounded_upper: np.ndarray


def _problem(scenario: Scenario, options: GradientOptions, *, objective: str | None,
             rho_min: float | None, horizon: int | None, input_weight: float | None
             ) -> _Problem:
    sc = scenario.with_options(objective=objective, rho_min=rho_min, horizon=horizon,
                               input_weight=input_weight)
    opts = sc.options
    N = int(sc.horizon)
    need = formula_horizon(sc.formula)
    if N < need:
        raise ValueError(f"scenario {sc.name!r}: horizon {N} is shorter than the spec's "
                         f"horizon {need}; plan over at least {need} steps")
    scale = signal_scale(sc)
    beta_start = options.beta_start if options.beta_start is not None else 2.0 / scale
    beta_end = options.beta_end if options.beta_end is not None else 20000.0 / scale
    min_input = opts.objective == "min-input"
    if options.rho_cap is not None:
        cap = float(options.rho_cap)
    elif min_input:
        margin = options.cap_margin if options.cap_margin is not None else 0.01 * scale
        cap = opts.rho_min + margin
    else:
        cap = math.inf
    weight = options.min_input_weight if min_input else opts.input_weight
    target = opts.rho_min if min_input else 0.0
    dtype = np.dtype(options.dtype)
    if options.model == "linear":
        system: LinearSystem | None = sc.system
        uni = None
        x0 = sc.x0
        u_lo, u_hi = sc.input_lower, sc.input_upper
        q_lo, q_hi = sc.state_lower, sc.state_upper
        T_u = N + 1 if np.any(sc.system.D != 0.0) else N
        if sc.system.n_outputs < 1:
            raise ValueError(f"scenario {sc.name!r}: the system has no outputs")
    else:
        if sc.system.n_states != 4 or sc.system.n_outputs != 4:
            raise ValueError(
                f"scenario {sc.name!r}: the unicycle needs a scenario on the 2-D double "
                f"integrator's signal [x, y, vx, vy]; this one has {sc.system.n_outputs} "
                "signal channels"
            )
        system = None
        uni = Unicycle(dt=sc.dt, substeps=options.substeps)
        vx, vy = float(sc.x0[2]), float(sc.x0[3])
        heading = options.initial_heading
        if heading is None:
            heading = math.atan2(vy, vx) if (vx, vy) != (0.0, 0.0) else 0.0
        x0 = np.array([sc.x0[0], sc.x0[1], heading])
        v_max = options.speed_limit
        if v_max is None:
            finite = [b for b in (*np.abs(sc.state_lower[2:4]), *np.abs(sc.state_upper[2:4]))
                      if np.isfinite(b) and b > 0]
            v_max = min(finite) if finite else 1.0
        w_max = options.turn_rate_limit
        u_lo, u_hi = np.array([-v_max, -w_max]), np.array([v_max, w_max])
        q_lo, q_hi = sc.state_lower, sc.state_upper
        T_u = N
    true_lo, true_hi = np.asarray(q_lo, float), np.asarray(q_hi, float)
    width = true_hi - true_lo
    shrink = np.where(np.isfinite(width) & (width > 0), options.bound_margin * width, 0.0)
    q_lo, q_hi = true_lo + shrink, true_hi - shrink
    cfg = LoopConfig(
        formula=sc.formula, horizon=N, input_steps=T_u, model=options.model, system=system,
        unicycle=uni, restarts=options.restarts, chunks=options.chunks,
        chunk_length=options.check_every, sound=options.sound, min_input=min_input,
        stop_when_certified=options.stop_when_certified, input_map=options.input_map,
        dtype=options.dtype,
    )

    def arr(v):
        return jnp.asarray(np.asarray(v, dtype=float), dtype=dtype)

    data = LoopData(
        x0=arr(x0), input_lower=arr(u_lo), input_upper=arr(u_hi),
        bounded_lower=arr(q_lo), bounded_upper=arr(q_hi), input_weight=arr(weight),
        rho_cap=arr(cap), target=arr(target), beta_start=arr(beta_start),
        beta_end=arr(beta_end), learning_rate=arr(options.learning_rate),
        learning_rate_end=arr(options.learning_rate_end if options.learning_rate_end
                              is not None else options.learning_rate / 25),
        refine_fraction=arr(options.refine_fraction),
        state_penalty=arr(options.state_penalty), init_scale=arr(options.init_scale),
        violation_tol=arr(options.bound_margin + options.violation_tol),
        key=jax.random.PRNGKey(int(options.seed)),
    )
    return _Problem(cfg, data, opts.objective, opts.rho_min if min_input else None,
                    float(weight), scale, true_lo, true_hi)


# ---------------------------------------------------------------------------------------------
# Exact rating of the candidates


def _candidate_trajectories(cfg: LoopConfig, inputs: np.ndarray, x0: np.ndarray):
    """Float64 states and signals of ``(k, T_u, m)`` inputs."""
    if cfg.model == "linear":
        sys = cfg.system
        states = rollout(sys, np.broadcast_to(x0, (inputs.shape[0], x0.shape[0])),
                         inputs[:, : cfg.horizon])
        signal = states @ sys.C.T
        if np.any(sys.D != 0.0):
            signal = signal + inputs[:, : cfg.horizon + 1] @ sys.D.T
        return states, signal
    with jax.enable_x64(True):
        states, signal = trajectory(cfg, jnp.asarray(inputs, jnp.float64),
                                    jnp.asarray(x0, jnp.float64))
        return np.asarray(states), np.asarray(signal)


def _violation(q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    width = np.where(np.isfinite(upper - lower) & (upper > lower), upper - lower, 1.0)
    with np.errstate(invalid="ignore"):
        over = np.maximum(q - upper, 0.0)
        under = np.maximum(lower - q, 0.0)
    return np.nan_to_num((over + under) / width).max(axis=(-2, -1))


def _choose(exact: np.ndarray, l1: np.ndarray, viol: np.ndarray, problem: _Problem,
            tol: float) -> int:
    in_bounds = viol <= tol
    if problem.objective == "min-input":
        meets = in_bounds & (exact >= problem.rho_min)
        tier = in_bounds.astype(int) + meets.astype(int)
        value = np.where(meets, -l1, np.where(in_bounds, exact, -viol))
    else:
        tier = in_bounds.astype(int)
        value = np.where(in_bounds, exact - problem.input_weight * l1, -viol)
    value = np.where(np.isnan(value), -np.inf, value)
    order = np.lexsort((-value, -tier))
    return int(order[0])


# ---------------------------------------------------------------------------------------------
# The planner


def plan_gradient(
    scenario: Scenario,
    *,
    objective: str | None = None,
    rho_min: float | None = None,
    horizon: int | None = None,
    input_weight: float | None = None,
    options: GradientOptions | None = None,
) -> Plan:
    """Plan a scenario open loop with the gradient planner (see the module docstring).

    Args:
        scenario: the problem; its `PlannerOptions` give the objective, rho_min, horizon and
            input weight unless overridden here.
        objective: ``"min-input"`` or ``"max-rho"``.
        rho_min: required robustness for min-input (signal units, metres for regions).
        horizon: steps (default: the scenario's).
        input_weight: lambda of the max-rho objective.
        options: `GradientOptions` (restarts, iterations, temperatures, model, ...).

    Returns:
        A `Plan` with ``planner="gradient"``: status FEASIBLE when the plan keeps the state
        bounds (and, for min-input, ``exact rho >= rho_min``), else ITERATION_LIMIT (the best
        plan found, which misses a requirement: see ``info["bounds_violation"]``).

    Raises:
        ValueError: an unknown objective or model, a horizon shorter than the spec's, or a
            scenario the unicycle cannot read.
    """
    options = GradientOptions() if options is None else options
    if objective is not None and objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    problem = _problem(scenario, options, objective=objective, rho_min=rho_min,
                       horizon=horizon, input_weight=input_weight)
    cfg = problem.cfg
    runner, fresh = compiled_runner(cfg, problem.data)
    compile_time = runner.compile_time if fresh else 0.0
    start = time.perf_counter()
    result = jax.block_until_ready(runner.run(problem.data))
    loop_time = time.perf_counter() - start

    rate_start = time.perf_counter()
    inputs = np.concatenate([np.asarray(result.final_inputs, float),
                             np.asarray(result.best_inputs, float)])
    smooth = np.concatenate([np.asarray(result.final_smooth, float),
                             np.asarray(result.best_smooth, float)])
    sound = np.concatenate([np.asarray(result.final_sound, float),
                            np.asarray(result.best_sound, float)])
    x0 = np.asarray(problem.data.x0, float)
    states, signal = _candidate_trajectories(cfg, inputs, x0)
    with jax.enable_x64(True):
        exact = np.asarray(robustness(cfg.formula, signal), float)
    bounded = states if cfg.model == "linear" else signal
    viol = _violation(bounded, problem.bounded_lower, problem.bounded_upper)
    l1 = np.abs(inputs).sum(axis=(-2, -1))
    tol = float(options.violation_tol)
    best = _choose(exact, l1, viol, problem, tol)
    rate_time = time.perf_counter() - rate_start

    chunks_run = int(result.chunks_run)
    beta_final = float(result.beta_final)
    exact_rho = float(exact[best])
    in_bounds = bool(viol[best] <= tol)
    if problem.objective == "min-input":
        ok = in_bounds and exact_rho >= problem.rho_min
        objective_value = float(l1[best])
        solver_rho = float(smooth[best])
    else:
        ok = in_bounds
        objective_value = exact_rho - problem.input_weight * float(l1[best])
        solver_rho = float(smooth[best])
    status = PlanStatus.FEASIBLE if ok else PlanStatus.ITERATION_LIMIT
    R = cfg.restarts
    per_restart = np.where(viol[:R] <= tol, exact[:R], -np.inf)
    per_restart = np.maximum(per_restart, np.where(viol[R:] <= tol, exact[R:], -np.inf))
    info = {
        "model": cfg.model,
        "restarts": R,
        "iterations": chunks_run * cfg.chunk_length,
        "max_iterations": cfg.iterations,
        "check_every": cfg.chunk_length,
        "stopped_early": chunks_run < cfg.chunks,
        "compile_time": compile_time,
        "compiled": fresh,
        "loop_time": loop_time,
        "rate_time": rate_time,
        "smooth_rho": float(smooth[best]),
        "sound_rho": float(sound[best]),
        "smooth_variant": "sound" if cfg.sound else "plain",
        "beta_start": float(problem.data.beta_start),
        "beta_final": beta_final,
        "beta_end": float(problem.data.beta_end),
        "rho_cap": float(problem.data.rho_cap),
        "input_weight": problem.input_weight,
        "bounds_violation": float(viol[best]),
        "chosen": ("final" if best < R else "checkpoint", int(best % R)),
        "restart_exact_rho": per_restart,
        "certified_restarts": int(np.sum(per_restart > (problem.rho_min or 0.0))),
        "signal_scale": problem.scale,
        "dtype": cfg.dtype,
    }
    return Plan(
        states=states[best], inputs=inputs[best], signal=signal[best], dt=scenario.dt,
        spec=scenario.formula, objective_kind=problem.objective, objective=objective_value,
        solver_rho=solver_rho, exact_rho=exact_rho, rho_min=problem.rho_min, status=status,
        mip_gap=None, build_time=compile_time, solve_time=loop_time + rate_time,
        model_size=None, planner="gradient", info=info,
    )


def smooth_rho_of_plan(plan: Plan, *, beta: float, sound: bool = False) -> float:
    """Smooth robustness of a plan's signal at temperature ``beta`` (float64)."""
    with jax.enable_x64(True):
        return float(smooth_robustness(plan.spec, np.asarray(plan.signal, np.float64),
                                       beta=beta, sound=sound))
