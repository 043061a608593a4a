"""Verdicts a user can trust in ``planners run``, ``plan`` and ``compare`` (issue #18).

One rule decides "met": exact robustness >= rho_min - `RHO_TOLERANCE`; the headline, the table
and the exit code all follow it. Solver bounds are not called trajectory values, options are
checked before any solve, the MPC applies inputs inside their box, and the gradient planner's
"certified" means the exact robustness, never the smooth one alone.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from helpers import double_integrator_toml

from planners.cli.main import main
from planners.compare import _checks
from planners.compare import compare_planners
from planners.compare import comparison_summary
from planners.gradient.planner import GradientOptions
from planners.mpc.loop import run_mpc
from planners.mpc.options import MpcOptions
from planners.mpc.result import MpcStatus
from planners.plan import RHO_TOLERANCE
from planners.plan import PlanStatus
from planners.plan import meets_requirement
from planners.scenarios.scenario import load_scenario


def test_one_tolerance_decides_met():
    assert RHO_TOLERANCE == 1e-6
    assert meets_requirement(-1e-9, 0.0) and meets_requirement(0.2 - 1e-7, 0.2)
    assert not meets_requirement(0.19999, 0.2) and not meets_requirement(-2e-6, None)
    assert not meets_requirement(float("nan"), 0.0)


# -- planners run --------------------------------------------------------------------------


def test_run_reach_avoid_touching_an_obstacle_face_is_a_success(capsys):
    # The executed trajectory touches an obstacle face at -1e-09: within the tolerance the
    # table calls "met"; the headline and the exit code must say the same.
    code = main(["run", "reach-avoid"])
    out = capsys.readouterr().out
    assert "(rho_min 0: met)" in out
    assert "reach-avoid: success" in out, out
    assert "failure at step" not in out and " NO" not in out
    assert code == 0


def test_run_multi_waypoint_unicycle_below_rho_min_is_not_a_success(capsys):
    # The unicycle's path keeps the obstacle at 0.19999 < rho_min 0.2: the table says NOT met,
    # so the headline must not say success and the exit code is 1.
    code = main(["run", "multi-waypoint", "--plant", "unicycle"])
    out = capsys.readouterr().out
    assert "(rho_min 0.2: NOT met)" in out
    assert "multi-waypoint: not met" in out, out
    assert "success" not in out
    assert code == 1


def test_mpc_applies_every_input_inside_the_input_box():
    scenario = load_scenario("reach-avoid")
    result = run_mpc(scenario, MpcOptions(threads=1))
    assert result.status is MpcStatus.SUCCESS, result.summary()
    assert result.inputs.shape[0] == result.n_steps > 0
    assert (result.inputs >= scenario.input_lower).all(), result.inputs.min(axis=0)
    assert (result.inputs <= scenario.input_upper).all(), result.inputs.max(axis=0)


# -- planners plan -------------------------------------------------------------------------

FAR_GOAL = double_integrator_toml("far-goal", "ev_[1,2](X(1:2,t) in goal)")  # out of reach


@pytest.fixture()
def far_goal(tmp_path):
    path = tmp_path / "far-goal.toml"
    path.write_text(FAR_GOAL)
    return str(path)


def _no_solve(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("solved before the options were checked")

    monkeypatch.setattr("planners.milp.planner.plan_milp", refuse)


def _one_line_exit_2(code, capsys, message):
    captured = capsys.readouterr()
    assert code == 2, captured
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("planners "), lines
    assert message in lines[0], lines[0]


@pytest.mark.parametrize("out, message", [
    ("fig.xyz", "unsupported figure format '.xyz'"),
    ("fig", "no file extension"),
    ("no-such-folder/fig.png", "no folder"),
    (".", "it is a folder"),
])
def test_plan_checks_out_before_solving(out, message, tmp_path, monkeypatch, capsys):
    _no_solve(monkeypatch)
    target = tmp_path if out == "." else tmp_path / out
    _one_line_exit_2(main(["plan", "reach-avoid", "--out", str(target)]), capsys, message)


def test_run_and_compare_check_out_before_solving(tmp_path, monkeypatch, capsys):
    def refuse(*args, **kwargs):
        raise AssertionError("solved before the options were checked")

    monkeypatch.setattr("planners.mpc.loop.run_mpc", refuse)
    monkeypatch.setattr("planners.compare.compare_planners", refuse)
    bad = str(tmp_path / "fig.xyz")
    _one_line_exit_2(main(["run", "reach-avoid", "--out", bad]), capsys, "'.xyz'")
    _one_line_exit_2(main(["compare", "reach-avoid", "--out", bad]), capsys, "'.xyz'")
    _one_line_exit_2(main(["run", "reach-avoid", "--threads", "0"]), capsys, "--threads")


@pytest.mark.parametrize("gap", ["2", "1", "-0.1"])
def test_plan_mip_gap_of_one_or_more_is_refused(gap, monkeypatch, capsys):
    _no_solve(monkeypatch)
    _one_line_exit_2(main(["plan", "reach-avoid", "--mip-gap", gap]), capsys,
                     "--mip-gap must be at least 0 and below 1")


def test_plan_time_limit_nan_is_refused(monkeypatch, capsys):
    _no_solve(monkeypatch)
    _one_line_exit_2(main(["plan", "reach-avoid", "--time-limit", "nan"]), capsys,
                     "time_limit must be a positive number of seconds, got nan")


def test_mip_rel_gap_of_one_or_more_is_refused_by_the_api():
    from planners.errors import ScenarioError

    with pytest.raises(ScenarioError, match="mip_rel_gap must be below 1"):
        load_scenario("reach-avoid").with_options(mip_rel_gap=2.0)


@pytest.mark.parametrize("argv, why", [
    (["--objective", "max-rho", "--warm-start", "mpc"], "the objective is max-rho"),
    ([], "no --warm-start is given"),
    (["--warm-start", "mpc", "--encoding", "standard"], "the encoding is standard"),
])
def test_plan_tighten_where_it_cannot_apply_is_refused(argv, why, monkeypatch, capsys):
    _no_solve(monkeypatch)
    _one_line_exit_2(main(["plan", "reach-avoid", "--tighten", *argv]), capsys, why)


def test_plan_tighten_that_did_nothing_says_so(monkeypatch, capsys):
    import planners.milp.planner

    real = planners.milp.planner.plan_milp

    def missed(scenario, options, **kwargs):  # as when the warm start misses the spec
        return real(scenario, replace(options, tighten=False), warm_start=None)

    monkeypatch.setattr(planners.milp.planner, "plan_milp", missed)
    code = main(["plan", "reach-avoid", "--objective", "min-input", "--tighten",
                 "--warm-start", "mpc"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "note: --tighten did nothing" in captured.err


def test_plan_optimal_at_negative_rho_states_the_bound_and_not_met(far_goal, capsys):
    code = main(["plan", far_goal, "--objective", "max-rho"])
    out = capsys.readouterr().out
    rows = dict(line.split(None, 1) for line in out.splitlines() if line.strip())
    assert rows["status"].startswith("optimal (proven optimal to the MIP gap: no plan has "
                                     "rho - lambda sum|u| above -"), rows["status"]
    assert "within the requested gap" not in out
    assert rows["verdict"].startswith("NOT met (exact rho -")
    assert code == 1


def test_plan_verdict_row_and_exit_code_agree_at_the_tolerance(capsys):
    code = main(["plan", "reach-avoid"])
    out = capsys.readouterr().out
    assert "verdict     met (exact rho" in out
    assert code == 0


def test_infeasible_message_says_best_found_when_the_search_stopped(far_goal, monkeypatch):
    import dataclasses

    import planners.milp.planner
    from planners.errors import InfeasibleSpecError
    from planners.plan import PlanStatus
    from planners.scenarios.scenario import Scenario

    real = planners.milp.planner.plan_milp

    def time_limited(scenario, *args, **kwargs):  # the diagnosis's max-rho search at its limit
        plan = real(scenario, *args, **kwargs)
        if scenario.options.objective == "max-rho":
            plan = dataclasses.replace(plan, status=PlanStatus.TIME_LIMIT)
        return plan

    monkeypatch.setattr(planners.milp.planner, "plan_milp", time_limited)
    scenario = Scenario.from_toml(FAR_GOAL, source="far-goal")
    with pytest.raises(InfeasibleSpecError, match=r"the best robustness found \(the search "
                       r"for a better one stopped at the time limit, not proven the best\) is "
                       r"-\d") as info:
        real(scenario)
    assert not info.value.witness.best_rho_proven
    monkeypatch.undo()
    with pytest.raises(InfeasibleSpecError, match="the best achievable robustness is -"):
        real(scenario)


# -- planners compare ----------------------------------------------------------------------

QUICK = GradientOptions(restarts=32, iterations=600, check_every=50)


@pytest.fixture(scope="module")
def comparison():
    return compare_planners(load_scenario("reach-avoid"), gradient_options=QUICK,
                            time_limit=30.0)


def test_compare_time_limited_milp_rho_below_its_trajectory_is_not_a_bug(comparison):
    c = comparison
    sc = load_scenario("reach-avoid").with_options(objective="max-rho")
    # At its time limit the solver's rho is a bound of the trajectory's, not its value.
    limited = replace(c.milp, status=PlanStatus.TIME_LIMIT, solver_rho=c.milp.exact_rho - 0.5)
    assert _checks(sc, c.gradient, limited, None, c.cold, c.warm_start) == []
    # A proven optimum must agree with its trajectory; no plan's rho may exceed it.
    optimal = replace(limited, status=PlanStatus.OPTIMAL)
    assert any("proven optimal with solver rho" in p
               for p in _checks(sc, c.gradient, optimal, None, c.cold, c.warm_start))
    unsound = replace(limited, solver_rho=c.milp.exact_rho + 0.01)
    assert any("above the exact rho" in p
               for p in _checks(sc, c.gradient, unsound, None, c.cold, c.warm_start))


def test_compare_table_words_follow_the_status(comparison):
    c = comparison
    gradient = replace(c.gradient, exact_rho=-0.15)  # in bounds (FEASIBLE), spec not met
    limited = replace(c.milp, status=PlanStatus.TIME_LIMIT)
    text = comparison_summary(replace(c, gradient=gradient, milp=limited,
                                      milp_warm=replace(c.milp_warm,
                                                        status=PlanStatus.TIME_LIMIT)))
    rows = {line.split("  ")[0]: line for line in text.splitlines()}
    assert "feasible" not in rows["status"] and "best found" in rows["status"]
    assert "time limit: best found" in rows["status"]
    assert rows["spec met"].split()[2] == "NO"
    assert "best plan found s" in rows and "optimum found s" not in rows
    proven = comparison_summary(c)
    assert "optimum found s" in proven and "optimal" in proven


# -- the gradient planner's "certified" ----------------------------------------------------


@pytest.mark.slow
def test_gradient_stop_when_certified_needs_the_exact_rho(monkeypatch):
    # The sound smooth rho may exceed the exact one by a rounding error: an early stop that
    # the exact kernels do not confirm must not end the round, nor be called certified.
    import planners.gradient.planner

    real = planners.gradient.planner.rate_candidates

    def exact_disagrees(problem, result):
        pool = real(problem, result)
        pool.exact = pool.exact - 100.0
        return pool

    monkeypatch.setattr(planners.gradient.planner, "rate_candidates", exact_disagrees)
    options = GradientOptions(restarts=32, iterations=600, check_every=10, hops=0,
                              stop_when_certified=True)
    plan = planners.gradient.planner.plan_gradient(load_scenario("reach-avoid"), options=options)
    assert not plan.info["stopped_early"]
    assert plan.info["iterations"] >= 600  # the whole schedule ran
    assert plan.exact_rho < 0 and not plan.satisfied
    assert plan.info["certified"] is False and plan.info["certified_restarts"] == 0


def test_gradient_certified_is_exact_rho_positive():
    from planners.gradient.planner import certified

    assert not certified(0.0, None) and not certified(-1e-9, None) and certified(1e-9, None)
    assert not certified(0.1, 0.2) and certified(0.2, 0.2)
    np.testing.assert_array_equal(certified(np.array([-1.0, 0.0, 0.5]), None),
                                  [False, False, True])


# ---------------------------------------------------------------------------------------------
# Past-time operators: the exact planners' big-M encoding has no rows for them


_PAST_SPECS = [
    ("F[0,30]((x, y) in goal & O[0,5] !((x, y) in obstacle))", "once"),
    ("G[0,30](H[0,3] !((x, y) in obstacle)) & F[0,30]((x, y) in goal)", "historically"),
    ("F[0,30]((x, y) in goal & (!((x, y) in obstacle) S[0,10] x <= -0.5))", "since"),
    ("F[0,30]((x, y) in goal & prev !((x, y) in obstacle))", "historically"),
]


@pytest.mark.parametrize("spec, operator", _PAST_SPECS)
def test_past_operators_are_one_clear_error_of_the_exact_planners(spec, operator, tmp_path,
                                                                  monkeypatch, capsys):
    from planners.errors import ScenarioError
    from planners.milp.model import build_milp
    from planners.milp.planner import build_model
    from planners.milp.planner import plan_milp
    from planners.mpc.spec import MpcSpecError

    path = tmp_path / "past.toml"
    path.write_text(double_integrator_toml("past", spec))
    scenario = load_scenario(str(path))
    named = f"past-time operator {operator} in "
    for warm_start in (None, "gradient", "mpc"):  # refused before any seed is planned
        with pytest.raises(ScenarioError, match=f"scenario 'past': the MILP planner .*{named}"):
            plan_milp(scenario, warm_start=warm_start)
    with pytest.raises(ScenarioError, match=named):
        build_model(scenario)
    system = scenario.system
    with pytest.raises(ScenarioError, match=f"the big-M encoding cannot encode the {named}"):
        build_milp(system.A, system.B, system.C, system.D, scenario.x0[None], scenario.formula,
                   scenario.horizon, state_lower=scenario.state_lower,
                   state_upper=scenario.state_upper, input_lower=scenario.input_lower,
                   input_upper=scenario.input_upper)
    with pytest.raises(MpcSpecError, match=f"the MPC cannot encode the {named}"):
        run_mpc(scenario)
    _one_line_exit_2(main(["plan", str(path)]), capsys, named)
    _one_line_exit_2(main(["plan", str(path), "--warm-start", "gradient"]), capsys, named)
    _one_line_exit_2(main(["run", str(path)]), capsys, named)
    def refuse(*args, **kwargs):
        raise AssertionError("the gradient planner ran before the spec was checked")

    monkeypatch.setattr("planners.compare.plan_gradient", refuse)
    with pytest.raises(ScenarioError, match=named):
        compare_planners(scenario)
    _one_line_exit_2(main(["compare", str(path)]), capsys, named)
