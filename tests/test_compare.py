"""planners.milp.warmstart and planners.compare: complete warm starts, timed solves, the cross-check
and its bug detector, the figure and the ``planners compare`` command."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from matplotlib.figure import Figure

from planners.cli.main import main
from planners.compare import _checks
from planners.compare import compare_planners
from planners.compare import compare_table
from planners.compare import comparison_summary
from planners.gradient.planner import GradientOptions
from planners.gradient.planner import plan_gradient
from planners.milp.planner import build_model
from planners.milp.warmstart import apply_warm_start
from planners.milp.warmstart import solve_timed
from planners.milp.warmstart import violations
from planners.milp.warmstart import warm_start_solution
from planners.plan import PlanStatus
from planners.plots.compare import plot_comparison
from planners.scenarios.scenario import load_scenario

QUICK = GradientOptions(restarts=32, iterations=600, check_every=50)


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("reach-avoid")


@pytest.fixture(scope="module")
def gradient_plan(scenario):
    return plan_gradient(scenario, options=QUICK)


@pytest.fixture(scope="module")
def comparison(scenario):
    return compare_planners(scenario, gradient_options=QUICK, time_limit=30.0)


def test_warm_start_is_a_complete_feasible_solution(scenario, gradient_plan):
    model = build_model(scenario)
    warm = warm_start_solution(model, gradient_plan)
    assert warm.feasible, warm.message
    assert warm.values.shape == (model.arrays.n_cols,)
    row, bound, integrality = violations(model, warm.values)
    assert max(row, bound, integrality) <= 1e-7
    z = warm.values[model.integer_cols]
    assert np.array_equal(z, np.round(z)) and z.size > 0
    # The LP polish keeps the gradient plan's choices and can only improve its robustness.
    assert warm.polished and warm.rho >= gradient_plan.exact_rho - 1e-6
    # Without the polish the warm start is the gradient trajectory itself.
    raw = warm_start_solution(model, gradient_plan, polish=False)
    lay = model.layout
    np.testing.assert_allclose(raw.values[lay.state_cols], gradient_plan.states, atol=1e-9)
    assert raw.rho == pytest.approx(gradient_plan.exact_rho, abs=1e-6)
    # The model's bounds are restored: a cold solve still finds the optimum.
    solved = solve_timed(model)
    assert solved.status is PlanStatus.OPTIMAL and solved.objective == pytest.approx(-0.5)


def test_warm_solve_starts_from_the_warm_start(scenario, gradient_plan):
    model = build_model(scenario)
    warm = warm_start_solution(model, gradient_plan)
    timed = solve_timed(model, warm=warm)
    assert timed.status is PlanStatus.OPTIMAL
    assert timed.first_incumbent_time is not None
    assert timed.incumbents[0][1] <= warm.objective + 1e-7  # the first incumbent is ours
    assert timed.best_incumbent_time <= timed.total_time


def test_infeasible_plans_give_no_warm_start(scenario, gradient_plan):
    model = build_model(scenario)
    states = np.array(gradient_plan.states)
    states[3, 2] = 5.0  # vx far above its bound of 1
    bad = replace(gradient_plan, states=states)
    warm = warm_start_solution(model, bad)
    assert not warm.feasible and "leaves the model's bounds" in warm.message
    with pytest.raises(ValueError, match="infeasible warm start"):
        apply_warm_start(model, warm)
    with pytest.raises(ValueError, match="plan states have shape"):
        warm_start_solution(model, replace(gradient_plan, states=states[:5]))


def test_comparison_is_consistent(comparison):
    c = comparison
    assert c.consistent, c.problems
    assert c.milp_optimal and c.milp.exact_rho == pytest.approx(0.5, abs=1e-6)
    assert c.milp.exact_rho >= c.gradient.exact_rho - 1e-6
    assert c.warm is not None and c.warm.status is PlanStatus.OPTIMAL
    assert c.milp_warm.exact_rho == pytest.approx(c.milp.exact_rho, abs=1e-6)
    assert np.isfinite(c.distance_max) and 0 <= c.distance_mean <= c.distance_max
    assert 0 < c.rho_ratio <= 1 + 1e-6
    assert c.warm_speedup is not None and c.warm_speedup > 0


def test_dominance_violation_is_reported(scenario, comparison):
    c = comparison
    # Plant a bug: a MILP "optimum" below the gradient plan, a feasible point of the model.
    worse = replace(c.milp, exact_rho=c.gradient.exact_rho - 0.1,
                    solver_rho=c.gradient.exact_rho - 0.1)
    problems = _checks(scenario, c.gradient, worse, None, c.cold, c.warm_start)
    assert any("below the gradient plan" in p for p in problems)
    mismatch = replace(c.milp, solver_rho=c.milp.exact_rho + 0.01)
    assert any("above the exact rho" in p for p in _checks(scenario, c.gradient, mismatch, None,
                                                     c.cold, c.warm_start))


def test_tables_and_figure(scenario, comparison, tmp_path):
    text = comparison_summary(comparison)
    assert "exact rho" in text and "MILP warm" in text and "checks: ok" in text
    table = compare_table([comparison])
    assert "reach-avoid" in table and "ok" in table.splitlines()[-1]
    fig = plot_comparison(scenario, comparison, path=tmp_path / "fig.png")
    assert isinstance(fig, Figure) and (tmp_path / "fig.png").stat().st_size > 0
    labels = [line.get_label() for line in fig.axes[0].get_lines()]
    assert any(label.startswith("gradient") for label in labels)
    assert any(label.startswith("MILP") for label in labels)


@pytest.mark.slow
def test_cli_compare(tmp_path, capsys):
    out = tmp_path / "cmp.png"
    code = main(["compare", "reach-avoid", "--restarts", "32", "--iterations", "600",
                 "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "MILP cold" in captured.out and "checks: ok" in captured.out
    assert out.stat().st_size > 0


def test_cli_compare_usage_errors(capsys):
    assert main(["compare"]) == 2
    assert "give either a SCENARIO or --all" in capsys.readouterr().err
    assert main(["compare", "reach-avoid", "--all"]) == 2
    assert main(["compare", "no-such-scenario"]) == 2
    assert "unknown scenario" in capsys.readouterr().err
    assert main(["compare", "reach-avoid", "--restarts", "0"]) == 2


# -- plan_milp(warm_start="gradient") and planners plan --warm-start gradient -------------------


@pytest.mark.slow
def test_plan_milp_warm_started_from_the_gradient_planner(scenario):
    from planners.milp.planner import plan_milp

    cold = plan_milp(scenario.with_options(threads=1))
    warm = plan_milp(scenario.with_options(threads=1), warm_start="gradient")
    seed = warm.info["warm_start"]
    assert seed["source"] == "gradient" and seed["seconds"] > 0
    assert seed["exact_rho"] >= 0  # stopped at its first plan that meets the spec
    assert warm.info["warm_start_used"] is True
    assert warm.status is PlanStatus.OPTIMAL
    assert warm.objective == pytest.approx(cold.objective, abs=1e-6)
    assert abs(warm.solver_rho - warm.exact_rho) <= 1e-6
    assert "warm_start" not in cold.info


def test_an_unknown_warm_start_source_is_an_error(scenario):
    from planners.milp.planner import plan_milp

    with pytest.raises(ValueError,
                       match=r"warm_start must be a Plan, inputs or one of \('gradient', 'mpc'\)"):
        plan_milp(scenario, warm_start="milp")


def test_cli_plan_warm_start(capsys):
    assert main(["plan", "reach-avoid", "--warm-start", "gradient"]) == 0
    out = capsys.readouterr().out
    assert "warm start  gradient plan, exact rho" in out
    assert "HiGHS started from the best plan with its choices, objective" in out
    assert main(["plan", "reach-avoid", "--warm-start", "milp"]) == 2
    assert "invalid choice" in capsys.readouterr().err
