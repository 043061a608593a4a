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

Initial guesses (`planners.gradient_init`): restart 0 at the mid-range input, a share
``tour_fraction`` of the others on *tours* (inputs that track a path visiting the spec's
target regions in one of their orders, routed around the regions it avoids; during the first
``guide_fraction`` of the iterations their loss also tracks that path, with a weight decaying
to 0), the rest at random. Ordered visits (``!door U key``) and obstacles that touch the state
bounds trap random guesses in local optima; tours start in the right basin. Then ``hops``
rounds of basin hopping run the same compiled program again from perturbations of the best
candidates so far (by the exact rating), starting colder (``hop_beta_start``).

Each restart of each round proposes its final iterate and its best checkpoint; the plan is
the proposal that is best by the **exact** robustness (`stljax.robustness`, float64): for
max-rho the largest ``rho - lambda ||u||_1`` within the state bounds, for min-input the least
``||u||_1`` among those with ``rho >= rho_min`` (else the largest rho). The returned `Plan`
carries the exact robustness, the smooth one (``solver_rho``: the loss's variant at the final
temperature ``beta_end``; ``info["sound_rho"]``, a certified lower bound), iterations, and
compile time (``build_time``) apart from run time (``solve_time``, every round).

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
from planners.gradient_init import InitialGuess
from planners.gradient_init import initial_parameters
from planners.gradient_init import parameters_of_inputs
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
        init_scale: standard deviation of the random initial parameters (restart 0 starts
            at 0).
        tour_fraction: share of the other restarts that start from a tour of the spec's
            target regions (linear model; see `planners.gradient_init`), in ``[0, 1]``; the
            rest start at random.
        guide_weight: weight of the tour restarts' tracking of their tour's path (a sum of
            squared distances over time divided by L); it decays linearly to 0 at the share
            ``guide_fraction`` of the iterations (a continuation from following the route to
            the specification alone).
        guide_fraction: see guide_weight, in ``[0, 1]``.
        hops: basin-hopping rounds after the first run: each runs the whole schedule again
            (the same compiled program) from perturbations of the best candidates so far by
            the exact rating, and adds its candidates to the pool (skipped once a plan is
            certified when ``stop_when_certified``).
        hop_copies: restarts per perturbed candidate (so ``ceil(R / hop_copies)`` of the
            best candidates are perturbed).
        hop_scale: standard deviation of the perturbation (parameter units).
        tour_beta_start: the first temperature of the tour restarts (they start in a chosen
            basin, which a hot start would blur); ``None``: 200/L, at most beta_end.
        hop_beta_start: the first temperature of the hop rounds (they refine candidates
            that already have the right shape, so they start colder); ``None``: as
            tour_beta_start.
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
    tour_fraction: float = 0.5
    guide_weight: float = 1.0
    guide_fraction: float = 0.25
    hops: int = 1
    hop_copies: int = 8
    hop_scale: float = 0.3
    hop_beta_start: float | None = None
    tour_beta_start: float | None = None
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
        for name in ("restarts", "iterations", "check_every", "substeps", "hop_copies"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if (isinstance(self.hops, bool) or not isinstance(self.hops, numbers.Integral)
                or self.hops < 0):
            raise ValueError(f"hops must be a non-negative integer, got {self.hops!r}")
        positive = ["learning_rate", "turn_rate_limit", "violation_tol"]
        nonneg = ["min_input_weight", "state_penalty", "init_scale", "bound_margin",
                  "guide_weight", "hop_scale"]
        for name in ("refine_fraction", "tour_fraction", "guide_fraction"):
            value = getattr(self, name)
            if not (isinstance(value, numbers.Real) and 0.0 <= value <= 1.0):
                raise ValueError(f"{name} must be in [0, 1], got {value!r}")
        optional_positive = ["beta_start", "beta_end", "speed_limit", "learning_rate_end",
                             "hop_beta_start", "tour_beta_start"]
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


_GUESSES: dict[tuple, InitialGuess] = {}
_GUESSES_KEPT = 16


def _initial_guess(formula, *, system, **kw) -> InitialGuess:
    """`initial_parameters`, remembered for the last few problems (a function of its
    arguments: repeated plans of one problem skip the routing and tracking)."""
    def key_of(v):
        return np.asarray(v).tobytes() if isinstance(v, np.ndarray) else v

    sys_key = None if system is None else tuple(
        np.asarray(getattr(system, m)).tobytes() for m in ("A", "B", "C", "D"))
    key = (formula, sys_key) + tuple((k, key_of(v)) for k, v in sorted(kw.items()))
    hit = _GUESSES.get(key)
    if hit is None:
        hit = initial_parameters(formula, system=system, **kw)
        if len(_GUESSES) >= _GUESSES_KEPT:
            _GUESSES.pop(next(iter(_GUESSES)))
        _GUESSES[key] = hit
    return hit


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
    tours: int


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
    guess = _initial_guess(
        sc.formula, restarts=options.restarts, input_steps=T_u, n_inputs=len(u_lo),
        init_scale=options.init_scale, tour_fraction=options.tour_fraction, seed=options.seed,
        system=system, x0=np.asarray(x0, float), horizon=N, state_lower=true_lo,
        state_upper=true_hi, input_lower=np.asarray(u_lo, float),
        input_upper=np.asarray(u_hi, float), input_map=options.input_map)
    tour_beta = (options.tour_beta_start if options.tour_beta_start is not None
                 else min(200.0 / scale, beta_end))
    cfg = LoopConfig(
        formula=sc.formula, horizon=N, input_steps=T_u, model=options.model, system=system,
        unicycle=uni, restarts=options.restarts, chunks=options.chunks,
        chunk_length=options.check_every, sound=options.sound, min_input=min_input,
        stop_when_certified=options.stop_when_certified, input_map=options.input_map,
        dtype=options.dtype, guide_channels=guess.channels, tour_restarts=guess.tours,
    )

    def arr(v):
        return jnp.asarray(np.asarray(v, dtype=float), dtype=dtype)

    data = LoopData(
        x0=arr(x0), input_lower=arr(u_lo), input_upper=arr(u_hi),
        bounded_lower=arr(q_lo), bounded_upper=arr(q_hi), input_weight=arr(weight),
        rho_cap=arr(cap), target=arr(target), beta_start=arr(beta_start),
        tour_beta_start=arr(tour_beta),
        beta_end=arr(beta_end), learning_rate=arr(options.learning_rate),
        learning_rate_end=arr(options.learning_rate_end if options.learning_rate_end
                              is not None else options.learning_rate / 25),
        refine_fraction=arr(options.refine_fraction),
        state_penalty=arr(options.state_penalty),
        violation_tol=arr(options.bound_margin + options.violation_tol),
        initial=arr(guess.parameters), guide=arr(guess.guide),
        guide_weight=arr(guess.guide_weight / scale), guide_scale=arr(options.guide_weight),
        guide_fraction=arr(options.guide_fraction),
    )
    return _Problem(cfg, data, opts.objective, opts.rho_min if min_input else None,
                    float(weight), scale, true_lo, true_hi, guess.tours)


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


def _ranking(exact: np.ndarray, l1: np.ndarray, viol: np.ndarray, problem: _Problem,
             tol: float) -> np.ndarray:
    """Indices of the candidates, best first, by the exact robustness (see the module)."""
    in_bounds = viol <= tol
    if problem.objective == "min-input":
        meets = in_bounds & (exact >= problem.rho_min)
        tier = in_bounds.astype(int) + meets.astype(int)
        value = np.where(meets, -l1, np.where(in_bounds, exact, -viol))
    else:
        tier = in_bounds.astype(int)
        value = np.where(in_bounds, exact - problem.input_weight * l1, -viol)
    value = np.where(np.isnan(value), -np.inf, value)
    return np.lexsort((-value, -tier))


@dataclass
class _Pool:
    """Every candidate so far (float64), with its exact rating."""

    inputs: np.ndarray
    smooth: np.ndarray
    sound: np.ndarray
    states: np.ndarray
    signal: np.ndarray
    exact: np.ndarray
    viol: np.ndarray
    l1: np.ndarray
    slot: np.ndarray  # the restart (0..R-1) each candidate came from


def _rate(problem: _Problem, result) -> _Pool:
    """The exact ratings of a run's candidates (each restart's final and best iterate)."""
    cfg = problem.cfg
    inputs = np.concatenate([np.asarray(result.final_inputs, float),
                             np.asarray(result.best_inputs, float)])
    smooth = np.concatenate([np.asarray(result.final_smooth, float),
                             np.asarray(result.best_smooth, float)])
    sound = np.concatenate([np.asarray(result.final_sound, float),
                            np.asarray(result.best_sound, float)])
    states, signal = _candidate_trajectories(cfg, inputs, np.asarray(problem.data.x0, float))
    with jax.enable_x64(True):
        exact = np.asarray(robustness(cfg.formula, signal), float)
    bounded = states if cfg.model == "linear" else signal
    viol = _violation(bounded, problem.bounded_lower, problem.bounded_upper)
    l1 = np.abs(inputs).sum(axis=(-2, -1))
    slot = np.tile(np.arange(cfg.restarts), 2)
    return _Pool(inputs, smooth, sound, states, signal, exact, viol, l1, slot)


def _merge(a: _Pool, b: _Pool) -> _Pool:
    return _Pool(*(np.concatenate([getattr(a, f), getattr(b, f)])
                   for f in a.__dataclass_fields__))


def _hop_data(problem: _Problem, pool: _Pool, order: np.ndarray, options: GradientOptions,
              round_: int):
    """Run data whose initial guesses perturb the best candidates (one basin-hopping round).

    The ``E = ceil(R / hop_copies)`` best candidates by the exact rating are each copied
    ``hop_copies`` times (cycled to R restarts) and every copy's parameters get a normal
    perturbation of standard deviation ``hop_scale``; the guide term is off.
    """
    cfg, d = problem.cfg, problem.data
    R = cfg.restarts
    elite = order[: max(1, -(-R // options.hop_copies))]
    lo, hi = np.asarray(d.input_lower, float), np.asarray(d.input_upper, float)
    theta = parameters_of_inputs(pool.inputs[elite], lo, hi, cfg.input_map)
    theta = theta[np.arange(R) % len(elite)]
    rng = np.random.default_rng([int(options.seed), round_])
    theta = theta + options.hop_scale * rng.standard_normal(theta.shape)
    dtype = d.initial.dtype
    beta = options.hop_beta_start
    if beta is None:
        beta = (options.tour_beta_start if options.tour_beta_start is not None
                else min(200.0 / problem.scale, float(d.beta_end)))
    return d._replace(initial=jnp.asarray(theta, dtype),
                      guide_weight=jnp.zeros_like(d.guide_weight),
                      beta_start=jnp.full_like(d.beta_start, beta),
                      tour_beta_start=jnp.full_like(d.beta_start, beta))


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
    tol = float(options.violation_tol)
    target = problem.rho_min if problem.objective == "min-input" else 0.0
    loop_time = rate_time = 0.0
    pool, order, chunks, stopped, hops = None, np.zeros(0, int), 0, False, 0
    data = problem.data
    for round_ in range(1 + options.hops):
        if round_ > 0:
            top = order[0]
            met = pool.exact[top] >= target if problem.rho_min is not None else (
                pool.exact[top] > target)
            if cfg.stop_when_certified and met and pool.viol[top] <= tol:
                break
            data = _hop_data(problem, pool, order, options, round_)
            hops += 1
        start = time.perf_counter()
        result = jax.block_until_ready(runner.run(data))
        loop_time += time.perf_counter() - start
        start = time.perf_counter()
        rated = _rate(problem, result)
        pool = rated if pool is None else _merge(pool, rated)
        order = _ranking(pool.exact, pool.l1, pool.viol, problem, tol)
        rate_time += time.perf_counter() - start
        chunks += int(result.chunks_run)
        stopped = stopped or int(result.chunks_run) < cfg.chunks
        beta_final = float(result.beta_final)
        if round_ == 0:
            first_rho = float(pool.exact[order[0]])
    best = int(order[0])
    inputs, smooth, sound, states, signal = (pool.inputs, pool.smooth, pool.sound,
                                             pool.states, pool.signal)
    exact, viol, l1 = pool.exact, pool.viol, pool.l1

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
    per_restart = np.full(R, -np.inf)
    np.maximum.at(per_restart, pool.slot, np.where(viol <= tol, exact, -np.inf))
    info = {
        "model": cfg.model,
        "restarts": R,
        "tour_restarts": problem.tours,
        "iterations": chunks * cfg.chunk_length,
        "max_iterations": (1 + options.hops) * cfg.iterations,
        "check_every": cfg.chunk_length,
        "stopped_early": stopped,
        "hops": hops,
        "first_round_rho": first_rho,
        "compile_time": compile_time,
        "compiled": fresh,
        "loop_time": loop_time,
        "rate_time": rate_time,
        "smooth_rho": float(smooth[best]),
        "sound_rho": float(sound[best]),
        "smooth_variant": "sound" if cfg.sound else "plain",
        "beta_start": float(problem.data.beta_start),
        "tour_beta_start": float(problem.data.tour_beta_start),
        "beta_final": beta_final,
        "beta_end": float(problem.data.beta_end),
        "rho_cap": float(problem.data.rho_cap),
        "input_weight": problem.input_weight,
        "bounds_violation": float(viol[best]),
        "chosen": ("final" if best % (2 * R) < R else "checkpoint", int(pool.slot[best]),
                   int(best // (2 * R))),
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
