"""Lazy row generation (`planners.milp.lazy`): the same optimum as the full MILP, fewer binaries.

Every lazy plan is compared with the full model's plan (``MilpOptions(lazy=None)``) on the same
problem: the objectives agree to the MIP gap, and the plan meets the whole specification by the
exact kernels (min-input: rho >= rho_min; max-rho: the solver's rho is the exact rho).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers import examples
from helpers import formulas
from hypothesis import HealthCheck
from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st

from planners.cli.commands.plan import summary_table
from planners.errors import InfeasibleSpecError
from planners.errors import SolverError
from planners.milp.lazy import LazyOptions
from planners.milp.lazy import LazyPart
from planners.milp.lazy import needs_binaries
from planners.milp.lazy import split_lazy
from planners.milp.lazy import violated_instances
from planners.milp.options import MilpOptions
from planners.milp.planner import plan_milp
from planners.models.dynamics import LinearSystem
from planners.scenarios.scenario import PlannerOptions
from planners.scenarios.scenario import Scenario
from planners.scenarios.scenario import load_scenario
from stljax.language.formula import Always
from stljax.language.formula import And
from stljax.language.formula import Eventually
from stljax.language.formula import Implies
from stljax.language.formula import Not
from stljax.language.formula import Or
from stljax.language.formula import Predicate
from stljax.language.formula import TrueF
from stljax.language.formula import nnf
from stljax.language.horizon import horizon

GO_TO_GOAL_40 = "alw(not(X(1:2,t) in obstacle)) and ev_[3,4](X(1:2,t) in goal)"
ALWAYS_ALL = LazyOptions(min_instances=0, full_fraction=1.0)  # never activate a part whole


def ge(c: float, channel: int = 0) -> Predicate:
    return Predicate((channel,), (1.0,), c)


def short_go_to_goal(**options):
    sc = dataclasses.replace(load_scenario("go-to-goal"), spec=GO_TO_GOAL_40)
    return sc.with_options(**options) if options else sc


def check_against_full(sc, lazy_plan):
    full = plan_milp(sc, MilpOptions(lazy=None))
    assert lazy_plan.status.name == full.status.name == "OPTIMAL"
    scale = 1.0 + abs(full.objective)
    assert abs(lazy_plan.objective - full.objective) <= 2e-4 * scale
    if lazy_plan.objective_kind == "max-rho":
        assert abs(lazy_plan.solver_rho - lazy_plan.exact_rho) <= 1e-6
    else:
        assert lazy_plan.exact_rho >= lazy_plan.rho_min - 1e-6
    return full


# -- splitting ----------------------------------------------------------------------------


def test_needs_binaries():
    p, q = ge(0.0), ge(1.0, 1)
    assert not needs_binaries(p)
    assert not needs_binaries(And((p, q)))
    assert not needs_binaries(Always(And((p, q)), 0, 5))
    assert needs_binaries(Or((p, q)))
    assert needs_binaries(Eventually(p, 0, 3))
    assert needs_binaries(Always(Or((p, q)), 0, 2))


def test_split_lazy_takes_only_branching_always_conjuncts():
    p, q = ge(0.0), ge(1.0, 1)
    avoid = Always(Or((p, q)))  # unbounded: to the last sample
    late = Always(Or((p, q)), 2, 4)
    convex = Always(p, 0, 3)
    goal = Eventually(q, 1, 2)
    base, parts = split_lazy(And((avoid, convex, goal, late)), 10)
    assert base == And((convex, goal))
    assert [part.conjunct for part in parts] == [avoid, late]
    np.testing.assert_array_equal(parts[0].times, np.arange(0, 11))
    np.testing.assert_array_equal(parts[1].times, [2, 3, 4])
    base, parts = split_lazy(avoid, 10)
    assert base == TrueF() and len(parts) == 1
    base, parts = split_lazy(goal, 10)
    assert base == goal and parts == ()
    base, parts = split_lazy(And((avoid, goal)), 10, min_instances=12)  # 11 instances
    assert base == And((avoid, goal)) and parts == ()


def test_violated_instances_use_the_exact_robustness():
    body = Or((ge(1.0), ge(1.0, 1)))  # x >= 1 or y >= 1
    part = LazyPart(conjunct=Always(body), body=body, times=np.arange(5))
    signal = np.array([[2.0, 0.0], [0.0, 0.0], [0.0, 1.1], [1.05, 0.0], [np.nan, 5.0]])
    np.testing.assert_array_equal(violated_instances(part, signal, 0.1), [1, 3, 4])
    np.testing.assert_array_equal(violated_instances(part, signal, -2.0), [4])  # NaN: violated


# -- the same optimum as the full model -----------------------------------------------------


def test_go_to_goal_min_input_matches_the_full_model_with_fewer_binaries():
    sc = short_go_to_goal()
    lazy = plan_milp(sc, MilpOptions(lazy=ALWAYS_ALL))
    full = check_against_full(sc, lazy)
    info = lazy.info["lazy"]
    assert info["complete"] and info["rounds"] >= 2
    assert 0 < info["active_instances"][0] < info["instances"][0] == 41
    assert lazy.model_size.n_binary < full.model_size.n_binary
    assert "lazy" not in full.info


def test_max_rho_matches_the_full_model():
    sc = short_go_to_goal(objective="max-rho", input_weight=0.01)
    lazy = plan_milp(sc, MilpOptions(lazy=ALWAYS_ALL))
    check_against_full(sc, lazy)
    assert lazy.objective == pytest.approx(lazy.exact_rho - 0.01 * lazy.input_l1, abs=1e-6)


@pytest.mark.parametrize("name", ["reach-avoid", "either-or", "narrow-passage"])
def test_stlpy_scenarios_match_the_full_model(name):
    sc = load_scenario(name).with_constants(T=10) if name != "either-or" else (
        load_scenario(name).with_constants(T=10, dwell=2, latest=8))
    check_against_full(sc, plan_milp(sc, MilpOptions(lazy=LazyOptions(min_instances=0))))


def test_default_encodes_short_parts_whole():
    plan = plan_milp(short_go_to_goal())  # 41 instances < min_instances: no row generation
    assert "lazy" not in plan.info


def test_full_fraction_activates_a_mostly_active_part_whole():
    lazy = LazyOptions(min_instances=0, full_fraction=0.0)
    plan = plan_milp(short_go_to_goal(), MilpOptions(lazy=lazy))
    info = plan.info["lazy"]
    assert info["active_instances"] == info["instances"] == [41]
    assert info["rounds"] == 2


def test_dilation_activates_neighbours():
    sc = short_go_to_goal()
    tight = plan_milp(sc, MilpOptions(lazy=LazyOptions(dilation=0, min_instances=0,
                                                       full_fraction=1.0)))
    wide = plan_milp(sc, MilpOptions(lazy=LazyOptions(dilation=3, min_instances=0,
                                                      full_fraction=1.0)))
    assert wide.info["lazy"]["history"][1]["active"] > tight.info["lazy"]["history"][1]["active"]
    assert wide.objective == pytest.approx(tight.objective, rel=2e-4)


def test_round_limit_falls_back_to_the_full_model():
    sc = short_go_to_goal()
    plan = plan_milp(sc, MilpOptions(lazy=LazyOptions(max_rounds=1, min_instances=0)))
    assert "lazy" not in plan.info  # the full model's plan
    check_against_full(sc, plan)


# -- failures -------------------------------------------------------------------------------


def test_infeasible_spec_is_reported_through_the_lazy_path():
    # the goal is beyond reach within the window: the base problem is infeasible
    sc = dataclasses.replace(
        load_scenario("go-to-goal"),
        spec="alw(not(X(1:2,t) in obstacle)) and ev_[0.1,0.2](X(1:2,t) in goal)")
    with pytest.raises(InfeasibleSpecError, match="best achievable robustness"):
        plan_milp(sc)


def test_time_limit_without_a_plan_is_a_clear_error():
    with pytest.raises(SolverError, match="without any feasible plan|time limit"):
        plan_milp(short_go_to_goal().with_options(time_limit=1e-9), MilpOptions(lazy=ALWAYS_ALL))


def test_time_limit_in_a_later_round_names_the_rounds(monkeypatch):
    # round 1 plans, round 2 runs out of time without a plan: the error counts every round's
    # seconds, not the last round's few
    from planners.milp.model import MilpModel
    from planners.milp.model import MilpSolution
    from planners.plan import PlanStatus

    real_solve = MilpModel.solve
    calls = []

    def solve(self, **kwargs):
        calls.append(1)
        if len(calls) == 1:
            return dataclasses.replace(real_solve(self, **kwargs), solve_time=7.25)
        return MilpSolution(status=PlanStatus.TIME_LIMIT, model_status="Time limit reached",
                            values=None, objective=None, mip_gap=None, dual_bound=None,
                            solve_time=0.0, node_count=0)

    monkeypatch.setattr(MilpModel, "solve", solve)
    with pytest.raises(SolverError, match=r"after 7\.2 s in 2 rounds of lazy row generation"):
        plan_milp(short_go_to_goal().with_options(time_limit=30.0), MilpOptions(lazy=ALWAYS_ALL))


def test_out_of_time_with_a_warm_start_returns_the_best_full_plan(monkeypatch):
    # the rounds ran out of time on a relaxed incumbent that misses left-out instances: with a
    # warm start that meets the spec, the time limit still returns a plan of the full problem
    import planners.milp.planner as milp
    from planners.milp.lazy import LazyResult
    from planners.milp.lazy import solve_lazy

    sc = short_go_to_goal()
    reference = plan_milp(sc, MilpOptions(lazy=None))

    def first_round_only(build, solve, parts, signal_of, threshold_of, **kwargs):
        done = solve_lazy(build, solve, parts, signal_of, threshold_of,
                          **dict(kwargs, options=LazyOptions(max_rounds=1, min_instances=0,
                                                             full_fraction=1.0)))
        assert not done.complete  # round 1 (no obstacle rows) crosses the obstacle
        return LazyResult(done.model, done.solution, 1, False, done.active, done.build_time,
                          done.solve_time, done.history)

    monkeypatch.setattr(milp, "solve_lazy", first_round_only)
    plan = plan_milp(sc.with_options(time_limit=30.0), MilpOptions(lazy=ALWAYS_ALL),
                     warm_start=reference)
    assert plan.status.has_plan
    assert plan.info["lazy"]["fallback"] == "the warm start in the full model"
    assert plan.info["lazy"]["bound"] <= reference.objective + 1e-6
    assert plan.objective <= reference.objective + 1e-6
    assert plan.exact_rho >= sc.options.rho_min - 1e-6
    assert "out of time" in summary_table(sc, plan)
    # without a warm start the same situation is a clear error
    with pytest.raises(SolverError,
                       match="ran out after 1 rounds of lazy row generation.*give a warm start"):
        plan_milp(sc.with_options(time_limit=30.0), MilpOptions(lazy=ALWAYS_ALL))


@pytest.mark.parametrize("bad", [dict(dilation=-1), dict(max_rounds=0), dict(min_instances=1.5),
                                 dict(full_fraction=2.0), dict(dilation=True)])
def test_options_are_validated(bad):
    with pytest.raises(ValueError):
        LazyOptions(**bad)


def test_go_to_goal_splits_into_its_goal_and_one_avoid_part():
    sc = short_go_to_goal()
    base, parts = split_lazy(nnf(sc.formula), sc.horizon)
    assert len(parts) == 1 and isinstance(base, Eventually)


# -- random formulas ------------------------------------------------------------------------

N = 3
FREE = LinearSystem(np.zeros((N, N)), np.eye(N), np.eye(N), np.zeros((N, N)), 1.0)


def free_scenario(formula, T, x0, objective, rho_min=0.0):
    """``x_{t+1} = u_t`` in 3 channels within the unit box: every signal is reachable."""
    return Scenario(
        name="random", system=FREE, x0=np.asarray(x0), state_lower=[-1.0] * N,
        state_upper=[1.0] * N, input_lower=[-1.0] * N, input_upper=[1.0] * N, regions={},
        spec=formula, signals=("a", "b", "c"),
        options=PlannerOptions(objective=objective, rho_min=rho_min, horizon=T),
    )


@settings(max_examples=examples(10), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(formulas(n_channels=N, max_leaves=5, max_end=3, constants=False),
       formulas(n_channels=N, max_leaves=4, max_end=3, constants=False),
       st.integers(0, 3), st.integers(3, 6),
       st.lists(st.sampled_from([-1.0, 0.0, 0.5]), min_size=N, max_size=N))
def test_random_always_conjuncts_keep_the_optimum(body, other, start, width, x0):
    spec = And((Always(body, start, start + width), other))
    T = horizon(spec) + 1
    sc = free_scenario(spec, T, x0, "max-rho")
    try:
        full = plan_milp(sc.with_options(mip_rel_gap=1e-8), MilpOptions(lazy=None))
    except InfeasibleSpecError:
        with pytest.raises(InfeasibleSpecError):
            plan_milp(sc, MilpOptions(lazy=ALWAYS_ALL))
        return
    lazy = plan_milp(sc.with_options(mip_rel_gap=1e-8), MilpOptions(lazy=ALWAYS_ALL))
    if not np.isfinite(full.exact_rho):
        assert lazy.exact_rho == full.exact_rho
        return
    assert lazy.exact_rho == pytest.approx(full.exact_rho, abs=1e-6)
    assert abs(lazy.solver_rho - lazy.exact_rho) <= 1e-6


@pytest.mark.parametrize("other, start", [
    (Always(Implies(Predicate((0,), (-1.0,), 0.0), Not(Always(Predicate((0,), (-0.5,), 0.0),
                                                                0, 0))), 1, 1), 2),
    (Always(Implies(Predicate((0,), (-1.0,), -0.5), Not(Always(Predicate((0,), (0.25,), 0.0),
                                                                 0, None))), 1, 1), 1),
])
def test_value_cuts_of_a_lazy_instance_are_taken_at_its_time(other, start):
    """Found by the random test above: the value cut of a choice inside a lazy instance (here
    ``G[1,1](... | F ...)``, required at step 1) was computed at step 0, where x0 = -1 caps
    the choice's robustness: the lazy plan was the full one's but its solver rho was -0.5
    (or its optimum 0.25 where the full one's is 0.5)."""
    spec = And((Always(Predicate((0,), (1.0,), 0.0), start, start + 3), other))
    sc = free_scenario(spec, horizon(spec) + 1, [-1.0, -1.0, -1.0], "max-rho")
    full = plan_milp(sc.with_options(mip_rel_gap=1e-8), MilpOptions(lazy=None))
    lazy = plan_milp(sc.with_options(mip_rel_gap=1e-8), MilpOptions(lazy=ALWAYS_ALL))
    assert lazy.exact_rho == pytest.approx(full.exact_rho, abs=1e-6)
    assert abs(lazy.solver_rho - lazy.exact_rho) <= 1e-6
    assert abs(full.solver_rho - full.exact_rho) <= 1e-6


def test_value_cuts_of_a_choice_required_at_several_times():
    """``G[0,3] F s0 >= 0`` made lazy requires ``F s0 >= 0`` at four times: one choice with
    four instances. Its value cuts forced the other instances' options off, an infeasible LP,
    and the lazy model was reported infeasible where the full one has rho 0."""
    spec = And((Always(Eventually(Predicate((0,), (1.0,), 0.0), 0, None), 0, 3),
                Predicate((0,), (1.0,), 0.0)))
    sc = free_scenario(spec, horizon(spec) + 1, [0.0, -1.0, -1.0], "max-rho")
    full = plan_milp(sc.with_options(mip_rel_gap=1e-8), MilpOptions(lazy=None))
    lazy = plan_milp(sc.with_options(mip_rel_gap=1e-8), MilpOptions(lazy=ALWAYS_ALL))
    assert lazy.exact_rho == pytest.approx(full.exact_rho, abs=1e-6) == 0.0
    assert lazy.info["lazy"]["active_instances"] == [4]


def test_plan_summary_shows_the_lazy_rounds():
    sc = short_go_to_goal()
    lazy = summary_table(sc, plan_milp(sc, MilpOptions(lazy=ALWAYS_ALL)))
    assert "lazy rows" in lazy and "of 41" in lazy
    assert "lazy rows" not in summary_table(sc, plan_milp(sc, MilpOptions(lazy=None)))
