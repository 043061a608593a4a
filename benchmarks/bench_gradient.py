"""Benchmarks of the gradient planner (`planners.gradient.planner`) and the MILP warm start.

* ``time_to_certified``: wall time of `plan_gradient` with ``stop_when_certified`` (stop at the
  first checkpoint, every 10 iterations, where the sound smooth robustness, a lower bound of
  the exact one, is > 0; the plan is then rated by the exact kernels), after compilation
  (reported apart), with a short schedule (400 iterations, step 0.1, beta from 20/L). Target
  on the 2-core machine: a certified reach-avoid plan in under 100 ms.
* ``restarts_scaling``: a fixed number of iterations with R in {1, 64, 1024} restarts, in one
  vectorised call. Target: 1 024 restarts in under 5x the time of one.
* ``loop_vs_python``: the compiled ``lax.while_loop``/``lax.scan`` program against a Python loop
  calling one jitted Adam step (the same iterations).
* ``warm_vs_cold``: HiGHS from scratch vs warm-started from the gradient plan (time to the
  optimum and to the first incumbent). Target: warm never slower than cold.
* ``quality`` (``STLKIT_BENCH_FULL=1``): the gradient plan's exact rho against the MILP optimum
  on every built-in scenario (target: within 10% on at least half of them).
* ``stlpy``: stlpy's ``ScipyGradientSolver`` on reach-avoid, when stlpy is installed.

Cheap sizes by default (CI runs this file once with ``--benchmark-disable``); the other
scenarios and the largest sizes with ``STLKIT_BENCH_FULL=1``. Figures go to
``benchmark.extra_info`` and are printed (``-s``)::

    STLKIT_BENCH_FULL=1 .venv/bin/pytest benchmarks/bench_gradient.py -s -p no:cacheprovider
"""

from __future__ import annotations

import importlib.metadata
import os
import time

import jax
import numpy as np
import pytest

from planners.compare import compare_planners
from planners.gradient import loop as gradient_loop
from planners.gradient.planner import GradientOptions
from planners.gradient.planner import plan_gradient
from planners.gradient.planner import signal_scale
from planners.gradient.problem import build_problem
from planners.milp.planner import build_model
from planners.milp.warmstart import solve_timed
from planners.milp.warmstart import warm_start_solution
from planners.scenarios.scenario import builtin_scenarios
from planners.scenarios.scenario import load_scenario

FULL = os.environ.get("STLKIT_BENCH_FULL") == "1"
CERTIFY_SCENARIOS = ["reach-avoid"] + (["narrow-passage", "go-to-goal"] if FULL else [])
CERTIFY_RESTARTS = [64] + ([1024] if FULL else [])
SCALING_RESTARTS = [1, 64] + ([1024] if FULL else [])
ROUNDS = 7 if FULL else 1
RESULTS: dict[str, float] = {}


def _report(benchmark, name: str, **values) -> None:
    benchmark.extra_info.update(values)
    text = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                     for k, v in values.items())
    print(f"\n[bench_gradient] {name}: {text}")


def _best(benchmark, fallback: float) -> float:
    stats = getattr(benchmark, "stats", None)
    if stats is None:  # --benchmark-disable
        return fallback
    return float(stats.stats.min)


@pytest.mark.parametrize("restarts", CERTIFY_RESTARTS)
@pytest.mark.parametrize("name", CERTIFY_SCENARIOS)
def test_time_to_certified(benchmark, name, restarts):
    scenario = load_scenario(name)
    # A short, hot schedule for speed (the defaults are tuned for the best robustness).
    options = GradientOptions(restarts=restarts, iterations=400, check_every=10,
                              learning_rate=0.1, beta_start=20.0 / signal_scale(scenario),
                              stop_when_certified=True)
    first = plan_gradient(scenario, objective="max-rho", options=options)  # compiles
    start = time.perf_counter()
    plan = benchmark.pedantic(plan_gradient, args=(scenario,),
                              kwargs={"objective": "max-rho", "options": options},
                              rounds=ROUNDS, iterations=1)
    seconds = _best(benchmark, time.perf_counter() - start)
    assert plan.satisfied, f"{name}: no certified plan (exact rho {plan.exact_rho:.3g})"
    _report(benchmark, f"time_to_certified[{name}, R={restarts}]", seconds=seconds,
            compile_s=first.build_time, iterations=plan.info["iterations"],
            exact_rho=plan.exact_rho, sound_rho=plan.info["sound_rho"])


@pytest.mark.parametrize("restarts", SCALING_RESTARTS)
def test_restarts_scaling(benchmark, restarts):
    scenario = load_scenario("reach-avoid")
    options = GradientOptions(restarts=restarts, iterations=400, check_every=50)
    first = plan_gradient(scenario, options=options)
    start = time.perf_counter()
    benchmark.pedantic(plan_gradient, args=(scenario,), kwargs={"options": options},
                       rounds=ROUNDS, iterations=1)
    seconds = _best(benchmark, time.perf_counter() - start)
    RESULTS[f"restarts_{restarts}"] = seconds
    values = {"seconds": seconds, "compile_s": first.build_time}
    if "restarts_1" in RESULTS:
        values["ratio_to_1"] = seconds / RESULTS["restarts_1"]
    _report(benchmark, f"restarts_scaling[R={restarts}]", **values)


@pytest.mark.parametrize("driver", ["compiled", "python"])
def test_loop_vs_python(benchmark, driver):
    scenario = load_scenario("reach-avoid")
    options = GradientOptions(restarts=64, iterations=200, check_every=200)
    problem = build_problem(scenario, options, objective=None, rho_min=None, horizon=None,
                       input_weight=None)
    if driver == "compiled":
        runner, _ = gradient_loop.compiled_runner(problem.cfg, problem.data)

        def run():
            return jax.block_until_ready(runner.run(problem.data).final_inputs)
    else:
        looped = gradient_loop.build_python_loop(problem.cfg)

        def run():
            return jax.block_until_ready(looped(problem.data))
    run()  # compile
    start = time.perf_counter()
    benchmark.pedantic(run, rounds=ROUNDS, iterations=1)
    seconds = _best(benchmark, time.perf_counter() - start)
    RESULTS[f"loop_{driver}"] = seconds
    values = {"seconds": seconds, "per_iteration_us": 1e6 * seconds / 200}
    if "loop_compiled" in RESULTS and driver == "python":
        values["python_over_compiled"] = seconds / RESULTS["loop_compiled"]
    _report(benchmark, f"loop_vs_python[{driver}]", **values)


WARM_SCENARIOS = ["reach-avoid"] + (["either-or", "narrow-passage", "stepping-stones",
                                     "random-multitarget"] if FULL else [])


@pytest.mark.parametrize("name", WARM_SCENARIOS)
def test_warm_vs_cold(benchmark, name):
    scenario = load_scenario(name).with_options(objective="max-rho")
    plan = plan_gradient(scenario, options=GradientOptions(restarts=64))
    gaps = {"mip_rel_gap": 1e-6, "mip_abs_gap": 1e-7, "time_limit": 120.0}

    def cold():
        return solve_timed(build_model(scenario), **gaps)

    def warm():
        model = build_model(scenario)
        start = time.perf_counter()
        ws = warm_start_solution(model, plan)
        solved = solve_timed(model, warm=ws, **gaps)
        return solved, time.perf_counter() - start

    cold_runs = [cold() for _ in range(ROUNDS)]
    warm_runs = [warm() for _ in range(ROUNDS)]
    benchmark.pedantic(lambda: None, rounds=1, iterations=1)
    cold_best = min(r.total_time for r in cold_runs)
    warm_best = min(t for _, t in warm_runs)
    c, (w, _) = cold_runs[0], warm_runs[0]
    assert c.objective == pytest.approx(w.objective, abs=1e-5)
    _report(benchmark, f"warm_vs_cold[{name}]", cold_s=cold_best,
            warm_s_incl_warm_start=warm_best, speedup=cold_best / warm_best,
            cold_first_incumbent_s=c.first_incumbent_time or float("nan"),
            warm_first_incumbent_s=w.first_incumbent_time or float("nan"),
            gradient_rho=plan.exact_rho, optimum=-c.objective)


@pytest.mark.skipif(not FULL, reason="all built-in scenarios: STLKIT_BENCH_FULL=1")
def test_quality_against_milp(benchmark):
    rows = []
    for name in builtin_scenarios():
        c = compare_planners(load_scenario(name), gradient_options=GradientOptions(restarts=256),
                             time_limit=120.0)
        rows.append((name, c.gradient.exact_rho, c.milp.exact_rho if c.milp else float("nan"),
                     c.milp_optimal, c.within_10_percent, c.consistent))
        assert c.consistent, c.problems
    benchmark.pedantic(lambda: None, rounds=1, iterations=1)
    judged = [r for r in rows if r[4] is not None]
    within = sum(bool(r[4]) for r in judged)
    for r in rows:
        print(f"[bench_gradient] quality {r[0]}: gradient {r[1]:.4g}, milp {r[2]:.4g}"
              f"{'' if r[3] else ' (not optimal)'}, within 10%: {r[4]}")
    _report(benchmark, "quality", within_10_percent=within, judged=len(judged))
    assert within >= len(judged) / 2


def test_stlpy_scipy_gradient_solver(benchmark):
    pytest.importorskip("stlpy")
    from stlpy.benchmarks import ReachAvoid
    from stlpy.solvers import ScipyGradientSolver
    from stlpy.systems import DoubleIntegrator

    problem = ReachAvoid(goal_bounds=(7, 8, 8, 9), obstacle_bounds=(3, 5, 4, 6), T=10)
    spec = problem.GetSpecification()
    system = DoubleIntegrator(2)
    x0 = np.array([1.0, 2.0, 0.0, 0.0])

    def solve():
        solver = ScipyGradientSolver(spec, system, x0, 10)
        return solver.Solve()

    start = time.perf_counter()
    benchmark.pedantic(solve, rounds=ROUNDS, iterations=1)
    _report(benchmark, "stlpy ScipyGradientSolver[reach-avoid]",
            seconds=_best(benchmark, time.perf_counter() - start),
            version=importlib.metadata.version("stlpy"))
