"""The gradient planner: smooth robustness, many restarts at once, certified by the exact kernels.

`plan_gradient` solves, for a `Scenario`, the smooth relaxation of the MILP planner's problem
over the whole horizon, open loop:

    min over u_0..u_{T_u-1}   -min(rho_beta(phi, y), cap) + lambda sum_t ||u_t||_1
                              + w sum_t ||violation of the state bounds at t||^2
    s.t. x_{t+1} = A x_t + B u_t (or the unicycle), y_t = C x_t + D u_t, u_t in the input box

where ``rho_beta`` is the smooth robustness of `stljax.smooth.robustness` (sound variant by
default: a
lower bound of the exact one, up to rounding), the input box is kept by the reparametrisation
``u = lo + (hi - lo)(tanh(theta) + 1)/2`` and the state bounds by the smooth penalty. For the
max-rho objective ``cap = +inf`` and ``lambda`` is the scenario's input weight; for min-input
``cap = rho_min + cap_margin`` (robustness above it is not rewarded, so the input cost takes
over) and ``lambda = min_input_weight``. Adam (optax) runs R restarts in one vectorised,
jit-compiled program (`planners.gradient.loop`) while ``beta`` is annealed geometrically.

Initial guesses (`planners.gradient.initial`): restart 0 at the mid-range input, a share
``tour_fraction`` of the others on *tours* (inputs that track a path visiting the spec's
target regions in one of their orders, routed around the regions it avoids; during the first
``guide_fraction`` of the iterations their loss also tracks that path, with a weight decaying
to 0), the rest at random. Ordered visits (``!door U key``) and obstacles that touch the state
bounds trap random guesses in local optima; tours start in the right basin. Then ``hops``
rounds of basin hopping run the same compiled program again from perturbations of the best
candidates so far (by the exact rating), starting colder (``hop_beta_start``).

Each restart of each round proposes its final iterate and its best checkpoint; the plan is
the proposal that is best by the **exact** robustness (`stljax.kernels.robustness`, float64): for
max-rho the largest ``rho - lambda ||u||_1`` within the state bounds, for min-input the least
``||u||_1`` among those with ``rho >= rho_min`` (else the largest rho). The returned `Plan`
carries the exact robustness, the smooth one (``solver_rho``: the loss's variant at the final
temperature ``beta_end``; ``info["sound_rho"]``, the sound variant), ``info["certified"]``
(within the bounds with exact rho > 0 and >= rho_min: `certified`; never the smooth value's
word), iterations, and compile time (``build_time``) apart from run time (``solve_time``,
every round).

The unicycle (``GradientOptions(model="unicycle")``) is planned directly, which the MILP
cannot: states ``[x, y, theta]``, inputs ``[v, omega]`` within ``±speed_limit``,
``±turn_rate_limit``, and the specification read on ``[x, y, v cos theta, v sin theta]`` (the
double integrator's signal), bounded by the scenario's state bounds.

>>> from planners.scenarios.scenario import load_scenario
>>> plan = plan_gradient(load_scenario("reach-avoid"))           # doctest: +SKIP
>>> plan.satisfied                                               # doctest: +SKIP
True
"""

from __future__ import annotations

import contextlib
import functools
import time
from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np

from planners.gradient.initial import parameters_of_inputs
from planners.gradient.loop import compiled_runner
from planners.gradient.options import INPUT_MAPS
from planners.gradient.options import MODELS
from planners.gradient.options import OBJECTIVES
from planners.gradient.options import GradientOptions
from planners.gradient.problem import Problem
from planners.gradient.problem import build_problem
from planners.gradient.problem import signal_scale
from planners.gradient.rating import CandidatePool
from planners.gradient.rating import merge_pools
from planners.gradient.rating import ranking
from planners.gradient.rating import rate_candidates
from planners.plan import Plan
from planners.plan import PlanStatus
from planners.scenarios.scenario import Scenario
from stljax.smooth.robustness import smooth_robustness

__all__ = ["INPUT_MAPS", "MODELS", "OBJECTIVES", "GradientOptions", "plan_gradient",
           "signal_scale", "smooth_rho_of_plan"]


def _hop_data(problem: Problem, pool: CandidatePool, order: np.ndarray, options: GradientOptions,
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


def _in_options_dtype(planner):
    """Run ``planner`` under a local ``jax.enable_x64(True)`` for ``options.dtype ==
    "float64"``: JAX's default configuration (x64 off) would truncate it to float32."""
    @functools.wraps(planner)
    def run(*args, options: GradientOptions | None = None, **kwargs) -> Plan:
        x64 = options is not None and options.dtype == "float64"
        with jax.enable_x64(True) if x64 else contextlib.nullcontext():
            return planner(*args, options=options, **kwargs)
    return run


@_in_options_dtype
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
    problem = build_problem(scenario, options, objective=objective, rho_min=rho_min,
                       horizon=horizon, input_weight=input_weight)
    cfg = problem.cfg
    runner, fresh = compiled_runner(cfg, problem.data)
    compile_time = runner.compile_time if fresh else 0.0
    tol = float(options.violation_tol)
    loop_time = rate_time = 0.0
    pool, order, chunks, stopped, hops = None, np.zeros(0, int), 0, False, 0
    data = problem.data

    def certified_top() -> bool:
        top = order[0]
        return bool(pool.viol[top] <= tol and certified(pool.exact[top], problem.rho_min))

    for round_ in range(1 + options.hops):
        if round_ > 0:
            if cfg.stop_when_certified and certified_top():
                break
            data = _hop_data(problem, pool, order, options, round_)
            hops += 1
        runs = [runner]
        while runs:
            start = time.perf_counter()
            result = jax.block_until_ready(runs.pop().run(data))
            loop_time += time.perf_counter() - start
            start = time.perf_counter()
            rated = rate_candidates(problem, result)
            pool = rated if pool is None else merge_pools(pool, rated)
            order = ranking(pool.exact, pool.l1, pool.viol, problem, tol)
            rate_time += time.perf_counter() - start
            chunks += int(result.chunks_run)
            early = int(result.chunks_run) < cfg.chunks
            if early and not certified_top():
                # stopped on the sound smooth rho alone, which the exact kernels do not
                # confirm: run the round's whole schedule
                full, fresh_full = compiled_runner(replace(cfg, stop_when_certified=False),
                                                   problem.data)
                compile_time += full.compile_time if fresh_full else 0.0
                runs.append(full)
            else:
                stopped = stopped or early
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
    is_certified = in_bounds and certified(exact_rho, problem.rho_min)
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
        "certified": is_certified,
        "certified_restarts": int(np.sum(certified(per_restart, problem.rho_min))),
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


def certified(exact_rho, rho_min: float | None):
    """Whether an exact robustness certifies a plan: ``> 0`` and ``>= rho_min`` (no tolerance;
    elementwise on arrays). Never decided by a smooth value: the sound smooth robustness
    can exceed the exact one by a rounding error."""
    exact_rho = np.asarray(exact_rho, float)
    out = (exact_rho > 0) & (exact_rho >= (0.0 if rho_min is None else rho_min))
    return bool(out) if out.ndim == 0 else out


def smooth_rho_of_plan(plan: Plan, *, beta: float, sound: bool = False) -> float:
    """Smooth robustness of a plan's signal at temperature ``beta`` (float64)."""
    with jax.enable_x64(True):
        return float(smooth_robustness(plan.spec, np.asarray(plan.signal, np.float64),
                                       beta=beta, sound=sound))
