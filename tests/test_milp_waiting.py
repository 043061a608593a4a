"""Waiting dominance (`planners.milp.waiting`): when it applies, and that it keeps the optimum.

From rest, a min-input plan may wait at x0 for free, so a reach-avoid goal ``F[a,b] gamma``
may be required at ``b`` alone. The tests check the conditions one by one (each failing one
turns the reduction off), the delay of a warm start, and that `plan_milp` returns the same
optimal cost with and without the reduction on problems where the unreduced optimum meets
the goal before the window's end.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from planners.cli.commands.plan import summary_table
from planners.milp.options import MilpOptions
from planners.milp.planner import plan_milp
from planners.milp.planner import read_coordinates
from planners.milp.waiting import waiting_reduction
from planners.models.dynamics import rollout
from planners.scenarios.scenario import load_scenario
from stljax.kernels.robustness import robustness
from stljax.language.formula import Eventually
from stljax.language.formula import nnf

GO_TO_GOAL_40 = "alw(not(X(1:2,t) in obstacle)) and ev_[3,4](X(1:2,t) in goal)"


@pytest.fixture(scope="module")
def scenario():
    sc = dataclasses.replace(load_scenario("go-to-goal"), spec=GO_TO_GOAL_40)
    return sc.with_options(threads=1)


def _reduce(sc, **changes):
    args = dict(objective=sc.options.objective, A=sc.system.A, D=sc.system.D,
                x0=sc.x0, input_lower=sc.input_lower, input_upper=sc.input_upper, n_fixed=1,
                horizon=sc.horizon)
    formula = changes.pop("formula", nnf(sc.formula))
    args.update(changes)
    return waiting_reduction(formula, **args)


def _with_spec(sc, spec):
    return dataclasses.replace(sc, spec=spec)


def test_reach_avoid_from_rest_requires_the_goal_at_the_window_end(scenario):
    reduction = _reduce(scenario)
    assert reduction is not None
    assert reduction.goal_time == 40
    goals = [c for c in reduction.formula.operands if isinstance(c, Eventually)]
    assert len(goals) == 1 and (goals[0].start, goals[0].end) == (40, 40)
    assert reduction.summary() == {"goal": str(reduction.goal), "goal_time": 40}


@pytest.mark.parametrize("spec", [
    # two eventualities cannot both be delayed onto their window ends
    "alw(not(X(1:2,t) in obstacle)) and ev_[3,4](X(1:2,t) in goal) and ev_[1,2](X(1,t) >= 0)",
    # a nested temporal operator in the invariant, in the goal, or an invariant from t > 0
    "alw(ev_[0,1](not(X(1:2,t) in obstacle))) and ev_[3,4](X(1:2,t) in goal)",
    "alw(not(X(1:2,t) in obstacle)) and ev_[3,4](alw_[0,0.5](X(1:2,t) in goal))",
    "alw_[1,4](not(X(1:2,t) in obstacle)) and ev_[3,4](X(1:2,t) in goal)",
    # the goal window is a single step already: nothing to reduce
    "alw(not(X(1:2,t) in obstacle)) and ev_[4,4](X(1:2,t) in goal)",
    # no eventually, or one under a disjunction
    "alw(not(X(1:2,t) in obstacle))",
    "alw(not(X(1:2,t) in obstacle)) and (ev_[3,4](X(1:2,t) in goal) or X(1,t) >= 0.9)",
])
def test_no_reduction_for_other_specification_shapes(scenario, spec):
    assert _reduce(_with_spec(scenario, spec)) is None


def test_no_reduction_unless_from_rest_with_free_waiting(scenario):
    assert _reduce(scenario, objective="max-rho") is not None  # rho cannot drop either
    assert _reduce(scenario, objective="no-such-objective") is None
    moving = np.array([-0.6, -0.4, 0.1, 0.0])  # x0 with a velocity: waiting is impossible
    assert _reduce(scenario, x0=moving) is None
    assert _reduce(scenario, input_lower=np.array([0.01, -0.25])) is None  # u = 0 not allowed
    assert _reduce(scenario, D=np.ones((4, 2))) is None  # the signal reads the input
    assert _reduce(scenario, n_fixed=2) is None  # a receding-horizon model with a past
    assert _reduce(scenario, horizon=39) is None  # the window ends after the horizon


def test_a_state_formula_at_time_zero_may_stay(scenario):
    spec = ("X(1,t) <= 0 and alw(not(X(1:2,t) in obstacle)) and ev_[3,4](X(1:2,t) in goal)")
    assert _reduce(_with_spec(scenario, spec)) is not None


def test_shift_delays_the_last_goal_visit_onto_the_window_end(scenario):
    free = plan_milp(scenario, MilpOptions(waiting=False))
    reduction = _reduce(scenario)
    sc = scenario
    shifted = reduction.shift(free.inputs, sc.system, sc.x0, sc.options.rho_min)
    signal = rollout(sc.system, sc.x0, shifted) @ sc.system.C.T
    with_goal_at_end = robustness(reduction.formula, signal, 0)
    assert float(with_goal_at_end) >= sc.options.rho_min - 1e-6
    assert float(robustness(sc.formula, signal, 0)) >= sc.options.rho_min - 1e-6
    assert np.sum(np.abs(shifted)) <= np.sum(np.abs(free.inputs)) + 1e-9
    # a plan that never visits the goal is returned as it is
    idle = np.zeros_like(free.inputs)
    assert np.array_equal(reduction.shift(idle, sc.system, sc.x0, sc.options.rho_min), idle)


@pytest.mark.parametrize("spec, x0", [
    (GO_TO_GOAL_40, None),
    ("alw(not(X(1:2,t) in obstacle)) and ev_[2,4](X(1:2,t) in goal)", None),
    ("alw(not(X(1:2,t) in obstacle)) and ev_[2.5,4](X(1:2,t) in goal)", [-0.6, 0.4, 0.0, 0.0]),
    ("alw(not(X(1:2,t) in obstacle)) and ev_[0,3](X(1:2,t) in goal)", [0.2, 0.6, 0.0, 0.0]),
])
def test_same_optimal_cost_with_and_without_the_reduction(scenario, spec, x0):
    sc = _with_spec(scenario, spec)
    if x0 is not None:
        sc = dataclasses.replace(sc, x0=np.asarray(x0, float))
    reduced = plan_milp(sc)
    free = plan_milp(sc, MilpOptions(waiting=False))
    assert "waiting" in reduced.info and "waiting" not in free.info
    assert reduced.status.name == free.status.name == "OPTIMAL"
    assert reduced.objective == pytest.approx(free.objective, rel=2e-4, abs=1e-6)
    # the reduced plan is a plan of the original specification (recomputed exactly)
    assert reduced.spec == sc.formula
    assert reduced.exact_rho >= sc.options.rho_min - 1e-6
    assert "required at step" in summary_table(sc, reduced)


@pytest.mark.parametrize("name, spec, weight", [
    ("go-to-goal", GO_TO_GOAL_40, 0.0),
    ("go-to-goal", "alw(not(X(1:2,t) in obstacle)) and ev_[2,4](X(1:2,t) in goal)", 0.01),
    ("reach-avoid", None, 0.0),
])
def test_max_rho_keeps_its_optimum_and_the_exact_rho(name, spec, weight):
    sc = load_scenario(name)
    sc = (_with_spec(sc, spec) if spec else sc.with_constants(T=10)).with_options(
        objective="max-rho", input_weight=weight, threads=1)
    reduced = plan_milp(sc)
    free = plan_milp(sc, MilpOptions(waiting=False))
    assert "waiting" in reduced.info and "waiting" not in free.info
    assert reduced.status.name == free.status.name == "OPTIMAL"
    assert reduced.objective == pytest.approx(free.objective, abs=1e-6)
    assert abs(reduced.solver_rho - reduced.exact_rho) <= 1e-6
    assert reduced.model_size.n_binary < free.model_size.n_binary
    # a warm start is delayed onto its best goal visit and kept
    warm = plan_milp(sc, warm_start=free)
    assert warm.info["warm_start_used"] is True
    assert warm.objective == pytest.approx(free.objective, abs=1e-6)


def test_a_warm_start_that_meets_the_goal_early_is_delayed_and_used(scenario):
    # a plan that reaches the goal by 3.8 s: it meets the spec, but not the reduced one
    early = plan_milp(_with_spec(scenario, "alw(not(X(1:2,t) in obstacle)) and "
                                 "ev_[3.6,3.8](X(1:2,t) in goal)").with_options(horizon=40),
                      MilpOptions(waiting=False))
    signal = early.signal
    goal = _reduce(scenario).goal.child
    assert float(robustness(goal, signal, 40)) < scenario.options.rho_min
    best = plan_milp(scenario, MilpOptions(waiting=False))
    for tighten in (False, True):
        plan = plan_milp(scenario, MilpOptions(tighten=tighten), warm_start=early)
        assert plan.info["warm_start_used"] is True
        assert "waiting" in plan.info
        assert plan.objective == pytest.approx(best.objective, rel=2e-4, abs=1e-6)
        assert plan.exact_rho >= scenario.options.rho_min - 1e-6


def test_read_coordinates_are_the_states_the_predicates_see(scenario):
    assert read_coordinates(scenario.formula, scenario.system.C).tolist() == [0, 1]
