"""Every built-in scenario plans (at a reduced horizon) and passes the exact re-check; the
formulation options (value cuts, convex-hull region rows, symmetry breaking, constant M) never
change the optimum; the figure is drawn."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers import SMALL
from helpers import small

from planners.errors import InfeasibleSpecError
from planners.milp.options import MilpOptions
from planners.milp.planner import plan_milp
from planners.plots.scene import plot_plan
from planners.plots.scene import region_roles
from planners.scenarios.scenario import load_scenario

TOL = 1e-6



def recheck(plan, sc):
    if plan.objective_kind == "max-rho":
        assert abs(plan.solver_rho - plan.exact_rho) <= TOL
    else:
        assert plan.exact_rho >= plan.rho_min - TOL
    x, u = plan.states, plan.inputs
    np.testing.assert_allclose(x[1:], x[:-1] @ sc.system.A.T + u @ sc.system.B.T, atol=1e-7)
    assert np.all(x >= sc.state_lower - 1e-7) and np.all(x <= sc.state_upper + 1e-7)
    assert np.all(np.abs(u) <= np.maximum(-sc.input_lower, sc.input_upper) + 1e-7)


@pytest.mark.parametrize("name", list(SMALL))
def test_every_builtin_plans_and_rechecks(name):
    sc = small(name)
    plan = plan_milp(sc.with_options(time_limit=30))
    assert plan.status.has_plan
    recheck(plan, sc)
    assert plan.model_size.n_binary > 0


@pytest.mark.parametrize("name", ["go-to-goal", "either-or", "narrow-passage"])
def test_formulation_options_keep_the_optimum(name):
    sc = small(name)
    reference = plan_milp(sc.with_options(mip_rel_gap=1e-7))
    recheck(reference, sc)
    sc = sc.with_options(mip_rel_gap=1e-7)
    variants = [
        (sc, MilpOptions(choice_cuts=False)),
        (sc, MilpOptions(reachability=False)),
        (sc.with_options(big_m=1000.0), MilpOptions()),
        (sc, MilpOptions(encoding="standard")),
    ]
    for variant, options in variants:
        plan = plan_milp(variant, options)
        recheck(plan, sc)
        assert plan.objective == pytest.approx(reference.objective, rel=1e-6, abs=1e-6), options


def test_impossible_waypoint_window_names_the_window():
    sc = small("multi-waypoint").with_options(objective="min-input")
    with pytest.raises(InfeasibleSpecError, match=r"best achievable robustness is -0\.2\b.*"
                       r"over steps \[15, 20\] \(1\.5-2 s\)") as info:
        plan_milp(sc)
    assert info.value.best_rho == pytest.approx(-0.2, abs=TOL)
    assert info.value.window == (15, 20)


def test_value_cuts_close_the_goal_window_at_the_root():
    # Without the cut the LP relaxation switches the goal off (bound 0); with it the root
    # bound is the cheapest reachable window time and no branching is needed.
    sc = dataclasses.replace(load_scenario("go-to-goal"),
                             spec="ev_[15,20](X(1:2,t) in goal)")
    # the window as given, not its end
    plan = plan_milp(sc.with_options(horizon=200), MilpOptions(waiting=False))
    recheck(plan, sc)
    assert plan.info["node_count"] <= 1
    assert plan.info["choice_cuts"]["options"] == 51


def test_value_cuts_by_default_warm_started_or_not():
    # the goal window as given (from rest the waiting reduction leaves no window to cut)
    sc = small("go-to-goal")
    cold = plan_milp(sc.with_options(objective="max-rho"), MilpOptions(waiting=False))
    assert cold.info["choice_cuts"]["options"] > 0
    # from a warm start too (on the stlpy benchmarks the bound pays: docs/choices.md)
    warm = plan_milp(sc.with_options(objective="max-rho"), MilpOptions(waiting=False),
                     warm_start=cold)
    recheck(warm, sc)
    assert warm.info["choice_cuts"]["options"] > 0
    assert warm.objective == pytest.approx(cold.objective, abs=1e-6)
    off = plan_milp(sc.with_options(objective="max-rho"),
                    MilpOptions(choice_cuts=False, waiting=False), warm_start=cold)
    assert off.info["choice_cuts"] is None
    assert off.objective == pytest.approx(cold.objective, abs=1e-6)
    # a min-input proof needs the bound they give: kept with a warm start
    plan = plan_milp(sc, MilpOptions(waiting=False))
    again = plan_milp(sc, MilpOptions(waiting=False), warm_start=plan)
    assert again.info["choice_cuts"]["options"] > 0


def test_region_roles_and_figure(tmp_path):
    sc = load_scenario("go-to-goal")
    assert region_roles(sc.formula, list(sc.regions)) == {"obstacle": "obstacle",
                                                          "goal": "goal"}
    plan = plan_milp(small("go-to-goal"))
    path = tmp_path / "gtg.png"
    fig = plot_plan(small("go-to-goal"), plan, path=path)
    assert path.stat().st_size > 1000
    assert len(fig.axes[0].patches) >= 4  # obstacle + margin, goal + margin, state box
