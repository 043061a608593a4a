"""Objective-cutoff bound tightening (`planners.milp.tighten`): valid bounds, the same optimum.

The bounds must contain every plan that costs at most the cutoff (checked on the optimal plan
of the untightened model), and a tightened solve must return the cold solve's optimum, with the
solver's robustness equal to the exact one.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

import planners.milp.tighten as milp_tighten
from planners.cli.commands.plan import summary_table
from planners.milp.options import MilpOptions
from planners.milp.planner import build_model
from planners.milp.planner import plan_from_solution
from planners.milp.planner import plan_milp
from planners.milp.tighten import solve_tightened
from planners.milp.tighten import tighten_state_bounds
from planners.plan import PlanStatus
from planners.scenarios.scenario import load_scenario

# The paper's Go-To-Goal with a goal window of [3, 4] s (T = 40): a few seconds in all.
GO_TO_GOAL_40 = "alw(not(X(1:2,t) in obstacle)) and ev_[3,4](X(1:2,t) in goal)"


@pytest.fixture(scope="module")
def scenario():
    sc = dataclasses.replace(load_scenario("go-to-goal"), spec=GO_TO_GOAL_40)
    return sc.with_options(threads=1)


@pytest.fixture(scope="module")
def cold(scenario):
    return plan_milp(scenario, MilpOptions(tighten=False))


def test_bounds_contain_every_plan_within_the_cutoff(scenario, cold):
    model = build_model(scenario)
    bounds = tighten_state_bounds(model, cold.objective * 1.05, threads=1)
    assert not bounds.infeasible
    assert bounds.lower.shape == bounds.upper.shape == model.layout.state_cols.shape
    assert np.all(bounds.lower <= cold.states + 1e-9)
    assert np.all(cold.states <= bounds.upper + 1e-9)
    np.testing.assert_array_equal(bounds.lower[0], scenario.x0)
    np.testing.assert_array_equal(bounds.upper[0], scenario.x0)
    # an input budget bounds the speed: |v| <= |v0| + dt * budget, far inside the box [-1, 1]
    speed = np.maximum(np.abs(bounds.lower[:, 2:]), np.abs(bounds.upper[:, 2:]))
    assert np.all(speed <= scenario.dt * cold.objective * 1.05 + 1e-6)
    assert bounds.lps == 1 + 2 * 4 * (model.layout.state_cols.shape[0] - 1)
    # a larger cutoff gives looser bounds; two workers give the same bounds as one
    loose = tighten_state_bounds(model, cold.objective * 2.0, threads=2)
    assert np.all(loose.lower <= bounds.lower + 1e-9) and np.all(bounds.upper <= loose.upper + 1e-9)
    again = tighten_state_bounds(model, cold.objective * 1.05, threads=2)
    np.testing.assert_allclose(again.lower, bounds.lower, atol=1e-7)
    np.testing.assert_allclose(again.upper, bounds.upper, atol=1e-7)


def test_bounds_of_chosen_coordinates_only(scenario, cold):
    # the positions alone (what the spec reads): half the LPs, the same position bounds, the
    # velocities keep the model's box
    model = build_model(scenario)
    every = tighten_state_bounds(model, cold.objective * 1.05, threads=1)
    some = tighten_state_bounds(model, cold.objective * 1.05, threads=1, coordinates=[0, 1])
    assert some.lps == 1 + 2 * 2 * (model.layout.state_cols.shape[0] - 1)
    np.testing.assert_allclose(some.lower[:, :2], every.lower[:, :2], atol=1e-7)
    np.testing.assert_allclose(some.upper[:, :2], every.upper[:, :2], atol=1e-7)
    velocities = model.layout.state_cols[:, 2:]
    np.testing.assert_array_equal(some.lower[:, 2:], model.col_lower[velocities])
    np.testing.assert_array_equal(some.upper[:, 2:], model.col_upper[velocities])


def test_a_cutoff_below_the_relaxation_is_reported_infeasible(scenario):
    model = build_model(scenario)
    bounds = tighten_state_bounds(model, -1.0, threads=1)  # sum |u| cannot be negative
    assert bounds.infeasible
    np.testing.assert_array_equal(bounds.lower, model.col_lower[model.layout.state_cols])


def test_tightened_bounds_drop_binaries_and_keep_the_optimum(scenario, cold):
    model = build_model(scenario)
    bounds = tighten_state_bounds(model, cold.objective * 1.05, threads=1)
    tight = build_model(scenario, step_bounds=(bounds.lower, bounds.upper))
    assert tight.size.n_binary < model.size.n_binary
    solution = tight.solve(threads=1)
    assert solution.status is PlanStatus.OPTIMAL
    assert solution.objective == pytest.approx(cold.objective, rel=2e-4)
    with pytest.raises(ValueError, match="per-step state bounds that depend on its initial"):
        tight.set_fixed_states(scenario.x0[None, :])


def test_plan_milp_tightens_from_a_warm_start(scenario, cold):
    plan = plan_milp(scenario, MilpOptions(tighten=True), warm_start=cold)
    rounds = plan.info["tighten"]["rounds"]
    assert rounds and rounds[0]["cutoff"] >= cold.objective
    assert rounds[-1]["binaries"] == plan.model_size.n_binary
    assert plan.status is PlanStatus.OPTIMAL
    assert plan.objective == pytest.approx(cold.objective, rel=2e-4)
    assert plan.exact_rho >= scenario.options.rho_min - 1e-6
    assert "tighten" not in cold.info
    assert "tighten" not in plan_milp(scenario, warm_start=cold).info  # off by default
    row = next(line for line in summary_table(scenario, plan).splitlines()
               if line.startswith("bounds"))
    assert f"cost <= {rounds[0]['cutoff']:.6g}: {rounds[0]['binaries']} binaries" in row


@pytest.fixture(scope="module")
def costlier(scenario):
    """A plan that meets the spec with a larger margin: feasible here, and costlier."""
    return plan_milp(scenario.with_options(rho_min=0.23), MilpOptions(tighten=False))


def _solves(model_solutions):
    """A `solve_tightened` solve that relabels its first solutions as TIME_LIMIT ones."""
    calls = []

    def solve(model, seconds, inputs):
        solution = model.solve(threads=1, warm_start=inputs)
        if len(calls) < model_solutions:
            solution = dataclasses.replace(solution, status=PlanStatus.TIME_LIMIT)
        calls.append(seconds)
        return solution
    return solve, calls


def test_a_better_incumbent_starts_a_new_round(scenario, cold, costlier):
    assert costlier.objective > cold.objective * 1.05
    solve, calls = _solves(1)
    result = solve_tightened(lambda b: build_model(scenario, step_bounds=None if b is None else
                                                   (b.lower, b.upper)),
                             solve, costlier.inputs, time_limit=None, threads=1)
    assert len(result.rounds) == 2 and len(calls) == 2
    assert calls == [milp_tighten.ROUND_SECONDS] * 2  # not the last round: a slice again
    first, second = result.rounds
    # the cutoff is the best plan with the warm start's choices (`polish_solution`)
    model = build_model(scenario)
    start = model.arrays.col_cost @ model.polish_solution(
        model.complete_warm_start(costlier.inputs))
    assert cold.objective * 1.02 < start < costlier.objective
    assert first["cutoff"] == pytest.approx(start, rel=1e-5)
    assert second["cutoff"] == pytest.approx(cold.objective, rel=2e-4)
    assert second["binaries"] <= first["binaries"]
    assert result.solution.objective == pytest.approx(cold.objective, rel=2e-4)


def test_no_new_round_once_the_time_limit_has_run_out(scenario, costlier):
    # the first round's solve ends at the caller's time limit with a much cheaper plan: that
    # plan is returned, no further bounds (their LPs would overrun the limit)
    calls = []

    def solve(model, seconds, inputs):
        time.sleep(seconds)
        calls.append(seconds)
        solution = model.solve(threads=1, warm_start=inputs)
        return dataclasses.replace(solution, status=PlanStatus.TIME_LIMIT)

    result = solve_tightened(lambda b: build_model(scenario, step_bounds=None if b is None else
                                                   (b.lower, b.upper)),
                             solve, costlier.inputs, time_limit=1.0, threads=1)
    assert len(calls) == 1 and calls[0] < milp_tighten.ROUND_SECONDS
    assert len(result.rounds) == 1 and result.solution.status is PlanStatus.TIME_LIMIT
    assert result.solution.objective < costlier.objective


def test_no_better_incumbent_solves_on_with_the_same_bounds(scenario, cold):
    solve, calls = _solves(1)
    result = solve_tightened(lambda b: build_model(scenario, step_bounds=None if b is None else
                                                   (b.lower, b.upper)),
                             solve, cold.inputs, time_limit=60.0, threads=1)
    assert len(result.rounds) == 1 and len(calls) == 2  # the optimum cannot improve
    assert calls[0] == milp_tighten.ROUND_SECONDS and 0 < calls[1] < 60.0
    assert result.rounds[0]["status"] == "OPTIMAL"


def test_solve_tightened_needs_a_warm_start_that_meets_the_spec(scenario, cold):
    solve, calls = _solves(0)
    result = solve_tightened(lambda b: build_model(scenario), solve,
                             np.zeros_like(cold.inputs), time_limit=None)
    assert result is None and not calls


def test_a_warm_start_that_misses_the_spec_is_not_a_cutoff(scenario, cold):
    # zero inputs stay at x0, outside the goal: no cutoff, the usual solve
    plan = plan_milp(scenario, MilpOptions(tighten=True), warm_start=np.zeros_like(cold.inputs))
    assert "tighten" not in plan.info
    assert plan.objective == pytest.approx(cold.objective, rel=2e-4)


def test_max_rho_is_not_tightened(scenario, cold):
    sc = scenario.with_options(objective="max-rho")
    plan = plan_milp(sc, MilpOptions(tighten=True), warm_start=cold)
    assert "tighten" not in plan.info


@pytest.mark.parametrize("bad, message", [
    (lambda lo, hi: (lo[:-1], hi), "step_bounds must be"),
    (lambda lo, hi: (lo * np.nan, hi), "contain NaN"),
    (lambda lo, hi: (lo + 5.0, hi + 5.0), "do not meet the state box"),
])
def test_step_bounds_are_validated(scenario, bad, message):
    model = build_model(scenario)
    lo, hi = model.col_lower[model.layout.state_cols], model.col_upper[model.layout.state_cols]
    with pytest.raises(ValueError, match=message):
        build_model(scenario, step_bounds=bad(lo.copy(), hi.copy()))


def test_complete_warm_start(scenario, cold):
    model = build_model(scenario)
    full = model.complete_warm_start(cold.inputs)
    assert full is not None
    assert float(model.arrays.col_cost @ full) == pytest.approx(cold.objective, rel=1e-6)
    assert model.complete_warm_start(np.zeros_like(cold.inputs)) is None
    with pytest.raises(ValueError, match="warm start inputs must have shape"):
        model.complete_warm_start(np.zeros((3, 2)))


def test_polish_solution_is_the_best_plan_with_the_same_choices(scenario, cold, costlier):
    model = build_model(scenario)
    completed = model.complete_warm_start(costlier.inputs)
    assert model.arrays.col_cost @ completed == pytest.approx(costlier.objective, rel=1e-6)
    best = model.polish_solution(completed)
    # the same faces and witness time with the smaller margin: cheaper, never below the optimum
    cost = float(model.arrays.col_cost @ best)
    assert cold.objective - 1e-6 <= cost < costlier.objective - 1.0
    z = best[model.integer_cols]
    np.testing.assert_array_equal(z, np.round(z))
    # a MILP point: its plan meets the spec
    plan = plan_from_solution(model, scenario, _solution(model, best))
    assert plan.exact_rho >= scenario.options.rho_min - 1e-6
    assert plan.objective == pytest.approx(cost, rel=1e-9)
    # no LP round, or the optimum (nothing to improve): the solution itself
    np.testing.assert_array_equal(model.polish_solution(completed, rounds=0), completed)
    optimum = model.complete_warm_start(cold.inputs)
    assert model.arrays.col_cost @ model.polish_solution(optimum) == pytest.approx(
        cold.objective, rel=1e-6)


def test_polish_solution_raises_rho_of_a_max_rho_plan(scenario, costlier):
    sc = scenario.with_options(objective="max-rho")
    model = build_model(sc)
    completed = model.complete_warm_start(costlier.inputs)
    assert completed[model.layout.rho_col] == pytest.approx(costlier.exact_rho, abs=1e-6)
    plan = plan_from_solution(model, sc, _solution(model, model.polish_solution(completed)))
    assert plan.exact_rho > costlier.exact_rho + 0.01
    assert plan.solver_rho == pytest.approx(plan.exact_rho, abs=1e-6)


def test_plan_milp_starts_from_the_polished_warm_start(scenario, cold, costlier, monkeypatch):
    from planners.milp.model import MilpModel

    seen = []
    polish = MilpModel.polish_solution

    def spy(self, values, *args, **kwargs):
        out = polish(self, values, *args, **kwargs)
        seen.append((float(self.arrays.col_cost @ values), float(self.arrays.col_cost @ out)))
        return out

    monkeypatch.setattr(MilpModel, "polish_solution", spy)
    plan = plan_milp(scenario, MilpOptions(lazy=None), warm_start=costlier)
    assert plan.info["warm_start_used"] is True
    assert len(seen) == 1 and seen[0][0] == pytest.approx(costlier.objective, rel=1e-6)
    assert seen[0][1] < costlier.objective - 1.0
    assert plan.info["warm_start_objective"] == pytest.approx(seen[0][1], rel=1e-9)
    assert plan.objective == pytest.approx(cold.objective, rel=2e-4)
    # MilpModel.solve alone (the MPC's solves) starts from the warm start as it is
    solution = build_model(scenario).solve(threads=1, warm_start=costlier.inputs)
    assert solution.warm_start_used is True and len(seen) == 1
    assert solution.warm_start_objective == pytest.approx(costlier.objective, rel=1e-6)
    # max-rho reports the start's rho (HiGHS minimises -rho): above the warm plan's own
    sc = scenario.with_options(objective="max-rho")
    rho_plan = plan_milp(sc, MilpOptions(lazy=None), warm_start=costlier)
    assert rho_plan.info["warm_start_objective"] > costlier.exact_rho + 0.01
    rho_plan = dataclasses.replace(rho_plan, info={**rho_plan.info, "warm_start": {
        "source": "gradient", "exact_rho": costlier.exact_rho, "seconds": 0.1,
        "compile_time": 0.0}})
    row = next(line for line in summary_table(sc, rho_plan).splitlines()
               if line.startswith("warm start"))
    start = rho_plan.info["warm_start_objective"]
    assert row.endswith(f"HiGHS started from the best plan with its choices, objective "
                        f"{start:.6g}")


def _solution(model, values):
    from planners.milp.model import MilpSolution

    return MilpSolution(status=PlanStatus.FEASIBLE, model_status="warm start", values=values,
                        objective=float(model.arrays.col_cost @ values), mip_gap=None,
                        dual_bound=None, solve_time=0.0, node_count=0)


def test_the_mpc_seed_is_its_closed_loop_inputs():
    from planners.milp.planner import _seed

    sc = dataclasses.replace(load_scenario("go-to-goal"),
                             spec="alw(not(X(1:2,t) in obstacle)) and ev_[6,8](X(1:2,t) in goal)")
    inputs, seed = _seed(sc, "mpc")
    assert inputs.shape == (sc.horizon, 2)
    assert seed["source"] == "mpc" and seed["compile_time"] == 0.0
    assert seed["exact_rho"] >= sc.options.rho_min - 1e-9  # the MPC met the spec
    assert build_model(sc).complete_warm_start(inputs) is not None  # a cutoff for `tighten`


def test_an_mpc_run_shorter_than_the_horizon_is_padded_with_zeros(scenario, monkeypatch):
    import planners.seeds
    from planners.milp.planner import _seed

    class ShortRun:
        inputs = np.full((7, 2), 0.1)
        spec_rho = 0.3
        status = PlanStatus.OPTIMAL  # any member with a name

    monkeypatch.setattr(planners.seeds, "run_mpc", lambda sc, options: ShortRun())
    inputs, seed = _seed(scenario, "mpc")
    assert inputs.shape == (scenario.horizon, 2)
    np.testing.assert_array_equal(inputs[:7], 0.1)
    np.testing.assert_array_equal(inputs[7:], 0.0)
    assert seed["exact_rho"] == 0.3 and seed["status"] == "OPTIMAL"


def test_an_mpc_seed_that_misses_the_spec_is_reported_unused(scenario, cold):
    # a goal window of [3, 4] s is too short for the MPC from x0: no cutoff, the cold optimum
    plan = plan_milp(scenario, MilpOptions(tighten=True), warm_start="mpc")
    seed = plan.info["warm_start"]
    assert seed["source"] == "mpc" and seed["exact_rho"] < scenario.options.rho_min
    assert "tighten" not in plan.info and plan.info["warm_start_used"] is False
    assert plan.objective == pytest.approx(cold.objective, rel=2e-4)
    row = next(line for line in summary_table(scenario, plan).splitlines()
               if line.startswith("warm start"))
    assert "mpc plan, exact rho" in row and "compilation" not in row
    assert row.endswith("not a feasible MILP point: unused")


def test_the_summary_says_when_there_is_no_lower_bound_yet(scenario, cold):
    def gap_row(plan):
        return next(line for line in summary_table(scenario, plan).splitlines()
                    if line.startswith("MIP gap"))

    assert gap_row(cold).endswith(f"{100 * cold.mip_gap:.3g} %")
    # HiGHS stopped in its root node (multi-waypoint with a 60 s limit): gap inf
    stopped = dataclasses.replace(cold, status=PlanStatus.TIME_LIMIT, mip_gap=float("inf"))
    assert gap_row(stopped).endswith(
        "unknown (no lower bound yet: the time limit ran out in the root node)")
    assert gap_row(dataclasses.replace(cold, mip_gap=None)).endswith("-")
