"""The MILP planner on hand-computable problems: every operator, both objectives, both
encodings, tight and constant big-M, errors, statuses and model reuse.

Every plan is re-checked: for max-rho the solver's rho equals the exact robustness
(`stljax.kernels.robustness`) of its own trajectory to 1e-6; for min-input the exact robustness is
at
least rho_min - 1e-6; the trajectory obeys the dynamics and the bounds.
"""

from __future__ import annotations

import subprocess
import sys

import highspy
import numpy as np
import pytest

from planners.errors import InfeasibleSpecError
from planners.errors import SolverError
from planners.milp.options import MilpOptions
from planners.milp.planner import build_model
from planners.milp.planner import plan_from_solution
from planners.milp.planner import plan_milp
from planners.milp.solvers.highs import plan_status
from planners.models.dynamics import LinearSystem
from planners.plan import Plan
from planners.plan import PlanStatus
from planners.scenarios.scenario import PlannerOptions
from planners.scenarios.scenario import Scenario
from planners.scenarios.scenario import load_scenario
from stljax.language.formula import Always
from stljax.language.formula import And
from stljax.language.formula import Eventually
from stljax.language.formula import FalseF
from stljax.language.formula import Implies
from stljax.language.formula import Not
from stljax.language.formula import Or
from stljax.language.formula import Predicate
from stljax.language.formula import Release
from stljax.language.formula import TrueF
from stljax.language.formula import Until

TOL = 1e-6


def ge(c: float) -> Predicate:
    """``x >= c``."""
    return Predicate((0,), (1.0,), c)


def le(c: float) -> Predicate:
    """``x <= c``."""
    return Predicate((0,), (-1.0,), -c)


INTEGRATOR = LinearSystem([[1.0]], [[1.0]], [[1.0]], [[0.0]], 1.0)  # x_{t+1} = x_t + u_t


def integrator(spec, *, horizon=None, objective="max-rho", rho_min=0.0, x0=0.0, **kw):
    """1-D integrator, |x| <= 5, |u| <= 1, x0 = 0."""
    return Scenario(
        name="integrator", system=INTEGRATOR, x0=[x0], state_lower=[-5.0], state_upper=[5.0],
        input_lower=[-1.0], input_upper=[1.0], regions={}, spec=spec, signals=("x",),
        options=PlannerOptions(objective=objective, rho_min=rho_min, horizon=horizon, **kw),
    )


def check_plan(plan: Plan, scenario: Scenario) -> None:
    """The re-check every test plan goes through."""
    assert plan.status.has_plan
    if plan.objective_kind == "max-rho":
        if np.isfinite(plan.exact_rho):
            assert abs(plan.solver_rho - plan.exact_rho) <= TOL, (plan.solver_rho,
                                                                   plan.exact_rho)
    else:
        assert plan.exact_rho >= plan.rho_min - TOL
    sys_ = scenario.system
    x, u = plan.states, plan.inputs
    np.testing.assert_allclose(x[0], scenario.x0, atol=1e-9)
    np.testing.assert_allclose(x[1:], x[:-1] @ sys_.A.T + u[: x.shape[0] - 1] @ sys_.B.T,
                               atol=1e-7)
    assert np.all(x >= scenario.state_lower - 1e-7) and np.all(x <= scenario.state_upper + 1e-7)
    assert np.all(u >= scenario.input_lower - 1e-7) and np.all(u <= scenario.input_upper + 1e-7)


# ---------------------------------------------------------------------------------------------
# Golden values, every operator


MAX_RHO_CASES = [
    # (name, formula, horizon, best robustness)
    ("predicate", ge(-1.0), 1, 1.0),
    ("eventually", Eventually(ge(2.0), 0, 3), None, 1.0),
    ("always", Always(ge(2.0), 1, 3), None, -1.0),
    ("and", And((Eventually(ge(2.0), 0, 3), Always(le(4.0), 0, 3))), None, 1.0),
    ("or", Eventually(Or((ge(3.0), le(-2.0))), 0, 2), None, 0.0),
    ("not", Not(Always(le(1.0), 0, 2)), None, 1.0),
    ("implies", Implies(ge(1.0), Eventually(ge(3.0), 0, 2)), None, 1.0),
    ("until", Until(ge(-1.0), ge(2.0), 1, 4), None, 1.0),
    ("release", Release(ge(2.0), le(0.5), 0, 3), None, 0.5),
    ("nested", Always(Eventually(ge(1.0), 0, 2), 0, 2), None, 1.0),
    ("unbounded always", Always(le(2.5)), 4, 2.5),
    ("unbounded eventually", Eventually(ge(3.0)), 4, 1.0),
    ("true and", And((TrueF(), Eventually(ge(2.0), 0, 3))), None, 1.0),
    ("or with false", Or((FalseF(), Eventually(ge(2.0), 0, 3))), None, 1.0),
]


@pytest.mark.parametrize("encoding", ["strong", "standard"])
@pytest.mark.parametrize(("name", "formula", "horizon", "best"), MAX_RHO_CASES,
                         ids=[c[0] for c in MAX_RHO_CASES])
def test_max_rho_golden(name, formula, horizon, best, encoding):
    sc = integrator(formula, horizon=horizon)
    plan = plan_milp(sc, MilpOptions(encoding=encoding))
    check_plan(plan, sc)
    assert plan.status is PlanStatus.OPTIMAL
    assert plan.solver_rho == pytest.approx(best, abs=TOL)
    assert plan.exact_rho == pytest.approx(best, abs=TOL)


MIN_INPUT_CASES = [
    # (name, formula, rho_min, least sum |u|)
    ("reach", Eventually(ge(2.0), 2, 4), 0.0, 2.0),
    ("reach with margin", Eventually(ge(2.0), 2, 4), 0.5, 2.5),
    ("there and back", And((Eventually(le(-1.0), 0, 4), Always(ge(1.0), 3, 4))), 0.0, 3.0),
    ("either side", Eventually(Or((ge(3.0), le(-2.0))), 0, 4), 0.0, 2.0),
    ("until", Until(ge(-0.5), ge(2.0), 0, 4), 0.0, 2.0),
    ("release", Release(ge(1.0), le(-1.0), 1, 3), 0.0, 1.0),
]


@pytest.mark.parametrize("big_m", ["tight", 1000.0])
@pytest.mark.parametrize(("name", "formula", "rho_min", "fuel"), MIN_INPUT_CASES,
                         ids=[c[0] for c in MIN_INPUT_CASES])
def test_min_input_golden(name, formula, rho_min, fuel, big_m):
    sc = integrator(formula, objective="min-input", rho_min=rho_min, big_m=big_m)
    plan = plan_milp(sc)
    check_plan(plan, sc)
    assert plan.objective == pytest.approx(fuel, abs=1e-7)
    assert plan.input_l1 == pytest.approx(fuel, abs=1e-7)
    assert plan.rho_min == rho_min and plan.solver_rho == rho_min


def test_until_is_inclusive():
    # phi must also hold at the witness time: x <= 1 and x >= 3 at the same step is impossible.
    sc = integrator(Until(le(1.0), ge(3.0), 0, 4))
    plan = plan_milp(sc)
    check_plan(plan, sc)
    assert plan.exact_rho == pytest.approx(-1.0, abs=TOL)


def test_both_encodings_and_big_m_agree_on_a_scenario():
    sc = load_scenario("reach-avoid")
    values = []
    for encoding, big_m in (("strong", "tight"), ("strong", 1000.0), ("standard", 1000.0)):
        plan = plan_milp(sc.with_options(big_m=big_m), MilpOptions(encoding=encoding))
        check_plan(plan, sc)
        values.append(plan.exact_rho)
    assert max(values) - min(values) <= TOL


# ---------------------------------------------------------------------------------------------
# Binaries only where the logic needs them


def test_conjunction_and_always_need_no_binary():
    spec = And((Always(le(3.0), 0, 4), Always(ge(-2.0), 1, 4), ge(-0.5)))
    model = build_model(integrator(spec))
    assert model.size.n_binary == 0


def test_binary_counts_per_operator():
    sc = integrator(And((Eventually(ge(2.0), 2, 4), Always(Or((ge(1.0), le(-1.0))), 1, 4))))
    model = build_model(sc, MilpOptions(reachability=False))
    stats = model.info.stats.binaries
    assert stats == {"eventually": 3, "or": 8}
    assert model.size.n_binary == 11
    # stlpy's standard encoding: one binary per predicate and time.
    standard = build_model(sc, MilpOptions(encoding="standard"))
    assert standard.size.n_binary == 3 + 2 * 4


def test_one_step_window_needs_no_binary():
    model = build_model(integrator(Eventually(ge(2.0), 3, 3)))
    assert model.size.n_binary == 0


def test_reachability_drops_unreachable_window_steps():
    # x_t <= t: the goal x >= 2.5 cannot be met before t = 3, so only t = 3, 4, 5 get binaries.
    sc = integrator(Eventually(ge(2.5), 0, 5), objective="min-input", horizon=5)
    model = build_model(sc)
    assert model.info.stats.binaries == {"eventually": 3}
    # Without reachability only x_0 (fixed) is known to miss the goal.
    assert build_model(sc, MilpOptions(reachability=False)).info.stats.binaries == {"eventually": 5}
    plan = plan_milp(sc)
    check_plan(plan, sc)
    assert plan.objective == pytest.approx(2.5)


def test_go_to_goal_model_size():
    sc = load_scenario("go-to-goal")
    # 4 obstacle faces at each step but the first (x0 is known to be outside) and 51 window
    # steps; nothing else is binary.
    plain = build_model(sc, MilpOptions(choice_cuts=False, reachability=False))
    assert plain.info.stats.binaries == {"or": 4 * 200, "eventually": 51}
    assert plain.size.n_binary == 851
    # Early steps cannot reach the obstacle's margin box: those disjunctions need no binary.
    model = build_model(sc, MilpOptions(choice_cuts=False))
    assert model.info.stats.binaries["eventually"] == 51
    assert model.info.stats.binaries["or"] < 4 * 201
    assert model.info.stats.pruned_choices > 0
    standard = build_model(sc, MilpOptions(encoding="standard"))
    assert standard.size.n_binary == 4 * 201 + 4 * 51


# ---------------------------------------------------------------------------------------------
# Infeasibility


def test_empty_shrunk_region_is_reported_before_solving():
    sc = load_scenario("go-to-goal").with_options(rho_min=0.3)
    with pytest.raises(InfeasibleSpecError, match=r"region 'goal' has Chebyshev radius 0\.25"
                       ) as info:
        plan_milp(sc)
    assert info.value.window == (150, 200)


def test_infeasible_reports_best_rho_and_failing_conjunct():
    reach = Eventually(ge(4.0), 2, 3)  # x_3 <= 3: the best robustness is -1
    sc = integrator(And((Always(le(5.0), 0, 3), reach)), objective="min-input")
    with pytest.raises(InfeasibleSpecError, match=r"best achievable robustness is -1\b") as info:
        plan_milp(sc)
    assert info.value.best_rho == pytest.approx(-1.0, abs=TOL)
    assert info.value.subformula == reach
    assert info.value.window == (2, 3)


def test_infeasible_always_names_the_critical_step():
    sc = integrator(And((Always(le(0.5), 0, 4), Always(ge(2.0), 3, 4))), objective="min-input")
    with pytest.raises(InfeasibleSpecError) as info:
        plan_milp(sc)
    assert info.value.best_rho == pytest.approx(-0.75, abs=TOL)
    assert info.value.window is not None and info.value.window[0] == info.value.window[1]


def test_unsatisfiable_structure():
    sc = integrator(And((Eventually(ge(1.0), 0, 2), FalseF())))
    with pytest.raises(InfeasibleSpecError, match="satisfies the specification"):
        plan_milp(sc)


# ---------------------------------------------------------------------------------------------
# Solver statuses, time limits, warm starts


def test_every_highs_status_is_mapped():
    members = [getattr(highspy.HighsModelStatus, n) for n in dir(highspy.HighsModelStatus)
               if n.startswith("k")]
    assert members
    for status in members:
        assert isinstance(plan_status(status), PlanStatus)
    assert plan_status(highspy.HighsModelStatus.kOptimal) is PlanStatus.OPTIMAL
    assert plan_status(highspy.HighsModelStatus.kTimeLimit) is PlanStatus.TIME_LIMIT
    assert all(s.message for s in PlanStatus)


def test_time_limit_without_incumbent_is_a_clear_error():
    sc = load_scenario("go-to-goal")
    with pytest.raises(SolverError, match="without any feasible plan.*warm_start=.mpc. or"):
        plan_milp(sc.with_options(time_limit=1e-4), MilpOptions(choice_cuts=False))


def test_time_limit_returns_the_warm_start_incumbent_with_its_gap():
    sc = load_scenario("go-to-goal")
    # A feasible plan: up (rest to rest), then right above the obstacle, then wait in the goal.
    warm = np.zeros((200, 2))
    a_y, a_x = 1.05 / 2.1**2, 1.25 / 2.3**2  # a (N dt)^2 = distance
    warm[:21, 1], warm[21:42, 1] = a_y, -a_y
    warm[42:65, 0], warm[65:88, 0] = a_x, -a_x
    from planners.milp.planner import exact_robustness
    from planners.models.dynamics import rollout

    states = rollout(sc.system, sc.x0, warm)
    assert exact_robustness(sc.formula, states, [0]) >= 0.2 - 1e-9
    model = build_model(sc, MilpOptions(choice_cuts=False))
    sol = model.solve(time_limit=0.2, warm_start=warm)
    assert sol.values is not None
    plan = plan_from_solution(model, sc, sol)
    check_plan(plan, sc)
    assert plan.status in (PlanStatus.TIME_LIMIT, PlanStatus.OPTIMAL)
    assert plan.objective <= np.abs(warm).sum() + 1e-6
    if plan.status is PlanStatus.TIME_LIMIT:
        assert plan.mip_gap is not None and plan.mip_gap > 0


def test_warm_start_has_the_right_shape():
    model = build_model(integrator(Eventually(ge(2.0), 0, 3)))
    with pytest.raises(ValueError, match="warm start inputs must have shape"):
        model.solve(warm_start=np.zeros((2, 1)))


def test_quiet_unless_verbose():
    code = (
        "from planners.milp.planner import plan_milp\n"
        "from planners.scenarios.scenario import load_scenario\n"
        "plan_milp(load_scenario('reach-avoid'))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout == ""


def test_verbose_shows_the_highs_log(capfd):
    plan_milp(integrator(Eventually(ge(2.0), 0, 3)), MilpOptions(verbose=True))
    assert "rows" in capfd.readouterr().out


# ---------------------------------------------------------------------------------------------
# Model reuse (the receding-horizon MPC changes bounds and re-solves)


def test_resolve_after_changing_the_initial_state():
    spec = And((Eventually(ge(2.0), 2, 4), Always(le(3.0), 0, 4)))
    sc = integrator(spec, objective="min-input")
    model = build_model(sc, MilpOptions(reachability=False, choice_cuts=False))
    first = plan_from_solution(model, sc, model.solve())
    assert first.objective == pytest.approx(2.0)
    model.set_fixed_states(np.array([[1.5]]))
    moved = integrator(spec, objective="min-input", x0=1.5)
    second = plan_from_solution(model, moved, model.solve())
    check_plan(second, moved)
    assert second.objective == pytest.approx(0.5)
    assert second.objective == pytest.approx(plan_milp(moved).objective)


def test_x0_specific_model_refuses_new_fixed_states():
    model = build_model(integrator(Eventually(ge(2.0), 2, 4), objective="min-input"))
    with pytest.raises(ValueError, match="reachability=False"):
        model.set_fixed_states(np.array([[1.0]]))


def test_fixed_past_states():
    # Known history x = [-1, -0.5], then plan from x = -0.5 (index 1) onwards.
    spec = Eventually(ge(1.0), 0, 3)
    sc = integrator(spec, horizon=3)
    model = build_model(sc, MilpOptions(reachability=False),
                        fixed_states=np.array([[-1.0], [-0.5]]))
    plan = plan_from_solution(model, sc, model.solve())
    np.testing.assert_allclose(plan.states[:2, 0], [-1.0, -0.5])
    assert plan.exact_rho == pytest.approx(0.5, abs=TOL)  # x_3 <= -0.5 + 2


def test_change_bounds_and_mps(tmp_path):
    sc = integrator(Eventually(ge(1.0), 0, 3), objective="min-input")
    model = build_model(sc, MilpOptions(reachability=False, choice_cuts=False))
    model.change_col_bounds(model.layout.input_cols.ravel(), -0.5, 0.5)  # slower inputs
    plan = plan_from_solution(model, sc, model.solve())
    assert np.abs(plan.inputs).max() <= 0.5 + 1e-9
    assert plan.exact_rho >= -TOL
    path = tmp_path / "model.mps"
    model.write_mps(path)
    assert path.read_text().startswith("NAME")
    with pytest.raises(ValueError, match="lower bound"):
        model.change_col_bounds([0], 1.0, 0.0)


def test_thread_counts_give_the_same_plan():
    sc = integrator(And((Eventually(ge(2.0), 2, 4), Always(Or((ge(1.0), le(-1.0))), 1, 4))),
                    objective="min-input")
    objectives = {threads: plan_milp(sc.with_options(threads=threads)).objective
                  for threads in (1, 2, None)}
    assert max(objectives.values()) - min(objectives.values()) <= 1e-7


def test_encoder_activation_columns_switch_instances():
    """`SpecEncoder.require(activation=...)`: an instance binds only when its column is 1."""
    from planners.milp.encoding.base import Builder
    from planners.milp.encoding.base import SignalMap
    from planners.milp.encoding.strong import SpecEncoder

    b = Builder()
    xs = b.add_cols(2, -5.0, 5.0, kind="state").reshape(2, 1)
    switch = b.add_cols(2, np.array([0.0, 1.0]), np.array([0.0, 1.0]), kind="switch")
    signal = SignalMap(C=np.eye(1), D=np.zeros((1, 1)), state_cols=xs,
                       input_cols=np.zeros((0, 1), np.int64), state_lower=np.full((2, 1), -5.0),
                       state_upper=np.full((2, 1), 5.0), input_lower=np.array([-1.0]),
                       input_upper=np.array([1.0]))
    enc = SpecEncoder(b, signal, margin=0.0)
    enc.require(ge(1.0), np.array([0, 1]), activation=switch)  # x_t >= 1 where switched on
    arrays = b.finish()
    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    lp = highspy.HighsLp()
    lp.num_col_, lp.num_row_ = arrays.n_cols, arrays.n_rows
    lp.col_cost_ = np.array([1.0, 1.0] + [0.0] * (arrays.n_cols - 2))  # min x_0 + x_1
    lp.col_lower_, lp.col_upper_ = arrays.col_lower, arrays.col_upper
    lp.row_lower_, lp.row_upper_ = arrays.row_lower, arrays.row_upper
    lp.a_matrix_.format_ = highspy.MatrixFormat.kRowwise
    lp.a_matrix_.start_ = arrays.row_start.astype(np.int32)
    lp.a_matrix_.index_ = arrays.row_index.astype(np.int32)
    lp.a_matrix_.value_ = arrays.row_value
    h.passModel(lp)
    h.run()
    x = np.array(h.getSolution().col_value)[xs.ravel()]
    np.testing.assert_allclose(x, [-5.0, 1.0], atol=1e-7)  # off: free; on: bound
    with pytest.raises(ValueError, match="one column per time"):
        enc.require(ge(1.0), np.array([0, 1]), activation=switch[:1])


@pytest.mark.slow
def test_warm_start_with_threads_in_a_fresh_process():
    """The warm start's completion solve must start HiGHS's scheduler with the requested
    thread count (it used to start it with the default, and the MIP then failed)."""
    code = (  # the warm-started solve is the first HiGHS run of its process
        "import numpy as np\n"
        "from planners.milp.planner import plan_milp\n"
        "from planners.scenarios.scenario import load_scenario\n"
        "sc = load_scenario('reach-avoid')\n"
        "again = plan_milp(sc.with_options(threads=1), warm_start=np.zeros((10, 2)))\n"
        "print(again.status.name, again.info['warm_start_used'])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split()[0] == "OPTIMAL"
