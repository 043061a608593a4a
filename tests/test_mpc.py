"""Closed-loop runs of the receding-horizon MPC (`planners.mpc.loop`) on the paper's scenarios.

Every run is re-checked here with the exact kernels on regions rebuilt from the scenario, not
through the MPC's own split of the specification.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import double_integrator_toml

from planners.mpc.loop import run_mpc
from planners.mpc.options import MpcOptions
from planners.mpc.result import MpcStatus
from planners.scenarios.scenario import Scenario
from planners.scenarios.scenario import load_scenario
from stljax.kernels.robustness import robustness
from stljax.kernels.robustness import robustness_trace

TOL = 1e-6

GO_TO_GOAL_SPEC = "alw(not(X(1:2,t) in obstacle)) and ev_[15,20](X(1:2,t) in goal)"
# The straight pull toward the goal passes the obstacle's corner, so the lazy mode has to
# switch obstacle rows on (the built-in scenarios never need it).
CORNER = double_integrator_toml("corner", GO_TO_GOAL_SPEC)
IMPOSSIBLE = double_integrator_toml("impossible-window",
                                    GO_TO_GOAL_SPEC.replace("ev_[15,20]", "ev_[1,2]"))
TOO_FAST = double_integrator_toml(
    "too-fast", "alw(not(X(1:2,t) in wall))", x0=(-0.9, 0.0, 1.0, 0.0),
    regions={"wall": '{ lower = [-0.4, -0.9], upper = [-0.2, 0.9], role = "obstacle" }'})


def _windows(scenario: Scenario) -> dict[str, tuple[int, int]]:
    return {"go-to-goal": {"goal": (150, 200)},
            "multi-waypoint": {"waypoint1": (150, 200), "waypoint2": (250, 300)},
            "corner": {"goal": (150, 200)}}[scenario.name]


def check_closed_loop(scenario: Scenario, result, *, obstacle_margin: float) -> None:
    """The executed run meets everything the paper's scenarios ask (independent re-check)."""
    assert result.status is MpcStatus.SUCCESS, result.summary()
    assert result.failures == ()
    x, u = result.states, result.inputs
    assert x.shape == (result.n_steps + 1, 4) and u.shape == (result.n_steps, 2)
    # Every bound.
    assert np.all(x >= scenario.state_lower - TOL) and np.all(x <= scenario.state_upper + TOL)
    assert np.all(u >= scenario.input_lower - TOL) and np.all(u <= scenario.input_upper + TOL)
    # The executed path follows the plant (here the model itself, or the unicycle's samples).
    signal = result.signal
    assert np.allclose(signal, x)
    roles = dict(scenario.roles)
    for name, region in scenario.regions.items():
        if roles[name] == "obstacle":
            trace = np.asarray(robustness_trace(region.outside((0, 1)), signal))
            assert trace.min() >= 0.0, f"{name}: collision"
            assert trace.min() >= obstacle_margin - TOL, f"{name}: margin {trace.min()}"
    # Every goal window met, with the margin, at the step the MPC reports.
    windows = _windows(scenario)
    for goal in result.goals:
        first, last = windows[goal.name]
        assert goal.met_step is not None and first <= goal.met_step <= last
        inside = np.asarray(robustness_trace(scenario.regions[goal.name].inside((0, 1)),
                                             signal))
        assert inside[goal.met_step] >= result.rho_min - TOL
        assert goal.satisfied
    # The whole specification, exact, on the executed trajectory.
    rho = float(robustness(scenario.formula, signal, 0, truncate=True))
    assert rho == pytest.approx(result.spec_rho, abs=1e-9)
    assert rho >= min(result.rho_min, obstacle_margin) - TOL


@pytest.fixture(scope="module")
def go_to_goal():
    scenario = load_scenario("go-to-goal")
    return scenario, run_mpc(scenario, MpcOptions(threads=1))


@pytest.fixture(scope="module")
def multi_waypoint():
    scenario = load_scenario("multi-waypoint")
    return scenario, run_mpc(scenario, MpcOptions(threads=1))


@pytest.fixture(scope="module")
def corner_runs():
    scenario = Scenario.from_toml(CORNER, source="corner")
    # Tight gaps: both runs must return the optimum itself, not a plan within 1e-4 of it.
    options = {"threads": 1, "max_time": 15.0, "mip_rel_gap": 1e-9}
    lazy = run_mpc(scenario, MpcOptions(obstacles="lazy", **options))
    full = run_mpc(scenario, MpcOptions(obstacles="full", **options))
    return scenario, lazy, full


def test_go_to_goal_closed_loop(go_to_goal):
    scenario, result = go_to_goal
    check_closed_loop(scenario, result, obstacle_margin=result.rho_min)
    assert result.rho_min == 0.2
    assert result.options["horizon"] == 20 and result.options["history"] == 20
    assert result.dt == pytest.approx(0.1)
    # Stops once the goal is met: the run is as long as the met step.
    assert result.n_steps == result.goals[0].met_step


def test_multi_waypoint_closed_loop_visits_in_order(multi_waypoint):
    scenario, result = multi_waypoint
    check_closed_loop(scenario, result, obstacle_margin=result.rho_min)
    first, second = result.goals
    assert first.met_step < second.met_step == result.n_steps


def test_result_reports_times_and_subspecs(go_to_goal):
    _, result = go_to_goal
    t = result.times
    for name in ("solve", "python", "plant", "objective"):
        assert getattr(t, name).shape == (result.n_steps,)
    assert np.all(t.solve > 0) and np.all(t.python >= 0) and np.all(t.lazy_iterations >= 1)
    assert result.total_solve_time == pytest.approx(t.solve.sum())
    assert result.build_time > 0 and result.setup_time >= result.build_time
    assert [s.kind for s in result.subspecs] == ["invariant", "goal"]
    for sub in result.subspecs:
        assert sub.trace.shape == (result.n_steps + 1,)
    assert result.spec_trace.shape == (result.n_steps + 1,)
    with pytest.raises(ValueError):
        result.states[0, 0] = 1.0  # frozen arrays
    text = result.summary()
    assert "go-to-goal: success" in text and "solver time" in text and "python time" in text


def test_lazy_activation_is_exact(corner_runs):
    """Lazy obstacle rows give the full encoding's optimum at every step."""
    scenario, lazy, full = corner_runs
    check_closed_loop(scenario, lazy, obstacle_margin=lazy.rho_min)
    check_closed_loop(scenario, full, obstacle_margin=full.rho_min)
    assert lazy.times.lazy_iterations.max() > 1          # rows were switched on lazily
    assert np.all(full.times.lazy_iterations == 1)
    # Each step solves the same problem as long as the two closed loops agree so far, and then
    # the optima must agree. Where a step's optimum is not unique the two may apply different
    # (equally cheap) inputs and the loops part: the step before that must be such a tie.
    assert lazy.n_steps == full.n_steps
    same = np.all(np.abs(lazy.states - full.states) <= 1e-5, axis=1)
    shared = int(np.argmin(same)) if not same.all() else same.size  # states 0..shared-1 agree
    steps = min(shared, lazy.n_steps)
    assert steps >= lazy.n_steps // 3, steps
    np.testing.assert_allclose(lazy.times.objective[:steps], full.times.objective[:steps],
                               rtol=1e-4, atol=1e-5)
    if shared < same.size:
        np.testing.assert_allclose(lazy.times.objective[shared - 1],
                                   full.times.objective[shared - 1], rtol=1e-6, atol=1e-6)
    # ... while solving far fewer MIPs.
    assert (lazy.times.live_binaries > 0).sum() < (full.times.live_binaries > 0).sum()


def test_unicycle_plant_executes_the_nonlinear_path():
    scenario = load_scenario("go-to-goal")
    result = run_mpc(scenario, MpcOptions(plant="unicycle", threads=1))
    assert result.status is MpcStatus.SUCCESS, result.summary()
    assert result.poses is not None and result.poses.shape == (result.n_steps + 1, 3)
    np.testing.assert_allclose(result.signal[:, :2], result.poses[:, :2])
    obstacle = scenario.regions["obstacle"].outside((0, 1))
    assert np.asarray(robustness_trace(obstacle, result.signal)).min() >= 0.0
    goal = result.goals[0]
    assert 150 <= goal.met_step <= 200
    # The measured state is the unicycle's: its velocity points along its heading.
    heading = result.poses[1:, 2]
    v = result.states[1:, 2:]
    cross = v[:, 0] * np.sin(heading) - v[:, 1] * np.cos(heading)
    assert np.abs(cross).max() < 1e-9


def test_impossible_window_fails_clearly_without_crashing():
    scenario = Scenario.from_toml(IMPOSSIBLE, source="impossible")
    result = run_mpc(scenario, MpcOptions(threads=1))
    assert result.status is MpcStatus.FAILED and not result.success
    first = result.failures[0]
    assert first.step == 0 and first.kind == "infeasible" and first.name == "goal"
    assert first.window == (10, 20)
    assert "goal 'goal'" in first.message and "[10, 20]" in first.message
    assert first.action.startswith("safety-only")
    deadline = [f for f in result.failures if f.kind == "deadline"]
    assert len(deadline) == 1 and deadline[0].step == 20 and deadline[0].action == "stop"
    assert result.n_steps == 20
    # The safety-only fallback still avoided the obstacle.
    obstacle = scenario.regions["obstacle"].outside((0, 1))
    assert np.asarray(robustness_trace(obstacle, result.signal)).min() >= result.rho_min - TOL
    assert "failed" in result.summary()


def test_unavoidable_obstacle_names_the_invariant():
    scenario = Scenario.from_toml(TOO_FAST, source="too-fast")
    result = run_mpc(scenario, MpcOptions(threads=1, max_time=0.5))
    assert result.status is MpcStatus.FAILED
    first = result.failures[0]
    assert first.step == 0 and first.kind == "infeasible" and first.name == "wall"
    assert first.window == (1, 20)
    assert first.action == "zero input"  # no earlier plan to fall back on
    assert all(f.action == "previous plan's next input" or f.action == "zero input"
               for f in result.failures if f.kind == "infeasible")


def test_strategy_none_misses_the_far_window():
    """Why a strategy is needed: the paper's loop as printed waits until the window is in the
    horizon, and from rest the goal is then out of reach."""
    scenario = load_scenario("go-to-goal")
    result = run_mpc(scenario, MpcOptions(strategy="none", threads=1))
    assert result.status is MpcStatus.FAILED
    kinds = {f.kind for f in result.failures}
    assert "deadline" in kinds
    assert result.goals[0].met_step is None


def test_cold_steps_give_the_warm_steps_plans(go_to_goal):
    scenario, warm = go_to_goal
    cold = run_mpc(scenario, MpcOptions(threads=1, warm_start=False))
    assert cold.success and cold.n_steps == warm.n_steps
    np.testing.assert_allclose(cold.times.objective, warm.times.objective, rtol=1e-4,
                               atol=1e-5)
    np.testing.assert_allclose(cold.states, warm.states, atol=1e-5)
