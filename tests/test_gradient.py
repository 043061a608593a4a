"""planners.gradient.planner: plans are consistent with the dynamics, the bounds and the exact
kernels;
the best restart is chosen by the exact robustness; compilation is reused; the unicycle."""

from __future__ import annotations

import math
from dataclasses import replace

import jax
import numpy as np
import pytest

from planners.gradient import loop as gradient_loop
from planners.gradient.planner import GradientOptions
from planners.gradient.planner import plan_gradient
from planners.models.dynamics import rollout
from planners.models.unicycle import Unicycle
from planners.plan import PlanStatus
from planners.scenarios.scenario import load_scenario
from stljax.kernels.robustness import robustness

# Small and quick: the full-size runs are in benchmarks/bench_gradient.py.
QUICK = GradientOptions(restarts=32, iterations=600, check_every=50)


@pytest.fixture(scope="module")
def reach_avoid():
    return load_scenario("reach-avoid")


@pytest.fixture(scope="module")
def plan(reach_avoid):
    return plan_gradient(reach_avoid, options=QUICK)


def test_plan_is_consistent_with_dynamics_bounds_and_exact_kernels(reach_avoid, plan):
    sc = reach_avoid
    assert plan.planner == "gradient" and plan.status is PlanStatus.FEASIBLE
    assert plan.states.shape == (sc.horizon + 1, 4) and plan.inputs.shape == (sc.horizon, 2)
    np.testing.assert_allclose(plan.states, rollout(sc.system, sc.x0, plan.inputs), atol=1e-12)
    np.testing.assert_allclose(plan.signal, plan.states @ sc.system.C.T, atol=1e-12)
    assert np.all(plan.inputs >= sc.input_lower) and np.all(plan.inputs <= sc.input_upper)
    assert np.all(plan.states >= sc.state_lower) and np.all(plan.states <= sc.state_upper)
    exact = float(robustness(sc.formula, plan.signal))
    assert plan.exact_rho == pytest.approx(exact, abs=1e-12)
    assert plan.satisfied  # 32 restarts certify reach-avoid
    assert plan.objective == pytest.approx(plan.exact_rho)  # max-rho with lambda = 0
    # The sound smooth robustness is a lower bound of the exact one.
    assert plan.info["sound_rho"] <= plan.exact_rho + 1e-5
    assert plan.info["restarts"] == 32 and plan.info["tour_restarts"] == 16
    assert plan.info["hops"] == 1 and plan.info["iterations"] == 2 * 600
    assert plan.build_time >= 0 and plan.solve_time > 0 and plan.mip_gap is None


def test_best_restart_is_chosen_by_the_exact_robustness(plan):
    per_restart = plan.info["restart_exact_rho"]
    assert per_restart.shape == (32,)
    assert plan.exact_rho == pytest.approx(np.max(per_restart), abs=1e-12)
    assert plan.info["certified_restarts"] == int(np.sum(per_restart > 0))


def test_second_call_and_new_numbers_do_not_compile_again(reach_avoid, plan):
    again = plan_gradient(reach_avoid, options=QUICK)
    assert not again.info["compiled"] and again.build_time == 0.0
    np.testing.assert_array_equal(again.inputs, plan.inputs)  # deterministic for a seed
    moved = reach_avoid.with_options(input_weight=0.01)
    other = plan_gradient(moved, options=GradientOptions(restarts=32, iterations=600,
                                                         check_every=50, seed=3))
    assert not other.info["compiled"]
    assert other.objective == pytest.approx(other.exact_rho - 0.01 * other.input_l1)


def test_basin_hopping_keeps_the_first_round_and_can_only_improve(reach_avoid, plan):
    single = plan_gradient(reach_avoid, options=replace(QUICK, hops=0))
    assert single.info["hops"] == 0 and single.info["iterations"] == 600
    assert not single.info["compiled"]  # the hops reuse the same program
    assert single.exact_rho == pytest.approx(plan.info["first_round_rho"], abs=1e-12)
    assert plan.exact_rho >= single.exact_rho


def test_stop_when_certified_ends_early(reach_avoid):
    opts = GradientOptions(restarts=32, iterations=600, check_every=10, stop_when_certified=True)
    fast = plan_gradient(reach_avoid, options=opts)
    assert fast.satisfied
    assert fast.info["stopped_early"] and fast.info["iterations"] < 600
    assert fast.info["hops"] == 0  # certified in the first round: no basin hopping


def test_min_input_objective_meets_rho_min(reach_avoid):
    opts = QUICK
    plan = plan_gradient(reach_avoid, objective="min-input", rho_min=0.1, options=opts)
    assert plan.objective_kind == "min-input" and plan.rho_min == 0.1
    assert plan.status is PlanStatus.FEASIBLE
    assert plan.exact_rho >= 0.1
    assert plan.objective == pytest.approx(plan.input_l1)


@pytest.mark.slow
def test_unicycle_is_planned_directly(reach_avoid):
    opts = GradientOptions(model="unicycle", restarts=32, iterations=600, check_every=50,
                           speed_limit=1.0, turn_rate_limit=1.0)
    plan = plan_gradient(reach_avoid, options=opts)
    assert plan.states.shape == (11, 3) and plan.inputs.shape == (10, 2)
    assert np.all(np.abs(plan.inputs) <= [1.0, 1.0])
    with jax.enable_x64(True):
        poses = np.asarray(Unicycle(dt=1.0).rollout(plan.states[0], plan.inputs))
    np.testing.assert_allclose(plan.states, poses, atol=1e-9)
    speed = np.append(plan.inputs[:, 0], plan.inputs[-1, 0])
    np.testing.assert_allclose(plan.signal[:, 2], speed * np.cos(poses[:, 2]), atol=1e-9)
    assert plan.exact_rho == pytest.approx(float(robustness(reach_avoid.formula, plan.signal)))
    assert plan.satisfied and plan.info["model"] == "unicycle"


def test_float64_and_clip_map(reach_avoid):
    opts = GradientOptions(restarts=4, iterations=50, check_every=50, dtype="float64",
                           input_map="clip")
    plan = plan_gradient(reach_avoid, options=opts)
    assert math.isfinite(plan.exact_rho) and plan.info["dtype"] == "float64"
    assert np.all(np.abs(plan.inputs) <= 0.5)


@pytest.mark.slow
def test_python_loop_baseline_matches_the_compiled_loop(reach_avoid):
    from planners.gradient.problem import build_problem

    opts = GradientOptions(restarts=2, iterations=6, check_every=6)
    problem = build_problem(reach_avoid, opts, objective=None, rho_min=None, horizon=None,
                       input_weight=None)
    runner, _ = gradient_loop.compiled_runner(problem.cfg, problem.data)
    compiled = np.asarray(runner.run(problem.data).final_inputs)
    looped = np.asarray(gradient_loop.build_python_loop(problem.cfg)(problem.data))
    np.testing.assert_allclose(compiled, looped, rtol=1e-5, atol=1e-6)


@pytest.mark.slow
def test_past_time_spec_is_planned(reach_avoid):
    # reach the goal and stay there for three steps: H[0,2] under F, through the smooth
    # kernels' past windows
    spec = "G[0,T] !((x, y) in obstacle) & F[2,T] H[0,2] ((x, y) in goal)"
    scenario = replace(reach_avoid, spec=spec).with_constants(T=13)
    opts = GradientOptions(restarts=16, iterations=300, check_every=50)
    plan = plan_gradient(scenario, options=opts)
    exact = float(robustness(scenario.formula, plan.signal, engine="jax"))
    assert plan.exact_rho == pytest.approx(exact, abs=1e-12)
    assert plan.satisfied and plan.info["sound_rho"] <= plan.exact_rho
    goal = scenario.regions["goal"]
    inside = np.all(plan.signal[:, :2] @ np.asarray(goal.normals).T <= goal.offsets, axis=1)
    assert any(inside[k : k + 3].all() for k in range(len(inside) - 2))


def test_errors_are_clear(reach_avoid):
    with pytest.raises(ValueError, match="restarts must be a positive integer"):
        GradientOptions(restarts=0)
    with pytest.raises(ValueError, match="model must be one of"):
        GradientOptions(model="bicycle")
    with pytest.raises(ValueError, match="learning_rate must be a positive"):
        GradientOptions(learning_rate=-1.0)
    with pytest.raises(ValueError, match="refine_fraction must be in"):
        GradientOptions(refine_fraction=2.0)
    with pytest.raises(ValueError, match="tour_fraction must be in"):
        GradientOptions(tour_fraction=-0.1)
    with pytest.raises(ValueError, match="hops must be a non-negative integer, got -1"):
        GradientOptions(hops=-1)
    with pytest.raises(ValueError, match="hop_scale must be a non-negative"):
        GradientOptions(hop_scale=float("nan"))
    with pytest.raises(ValueError, match="objective must be one of"):
        plan_gradient(reach_avoid, objective="fastest", options=QUICK)
    with pytest.raises(ValueError, match="shorter than the spec's horizon 10"):
        plan_gradient(reach_avoid, horizon=5, options=QUICK)
