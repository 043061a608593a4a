"""The MILP back ends (`planners.milp.solvers`): HiGHS and Gurobi give the same plans.

Gurobi runs for real, under the size-limited licence that pip's gurobipy carries (2000
variables and 2000 rows), so every model here is small. Each plan is re-checked with the
exact kernels (``Plan.exact_rho``) on both back ends.
"""

from __future__ import annotations

import io
import sys

import numpy as np
import pytest
from helpers import double_integrator_toml
from helpers import interrupt_after
from helpers import small
from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st

from planners import progress
from planners.cli.main import main
from planners.errors import InfeasibleSpecError
from planners.errors import SolverError
from planners.errors import SolverUnavailableError
from planners.milp import model as milp_model
from planners.milp.encoding.base import ModelArrays
from planners.milp.options import MilpOptions
from planners.milp.planner import build_model
from planners.milp.planner import plan_milp
from planners.milp.solvers import SOLVERS
from planners.milp.solvers import SolveLimits
from planners.milp.solvers import gurobi as gurobi_backend
from planners.milp.solvers import open_solver
from planners.mpc.loop import run_mpc
from planners.mpc.options import MpcOptions
from planners.plan import PlanStatus
from planners.scenarios.scenario import load_scenario

gp = pytest.importorskip("gurobipy", reason="the test extra installs gurobipy")

STLPY = ("reach-avoid", "either-or", "narrow-passage", "multi-target", "random-multitarget",
         "stepping-stones", "door-puzzle")


def _same_optimum(a, b, objective: str) -> None:
    assert a.status is PlanStatus.OPTIMAL and b.status is PlanStatus.OPTIMAL
    # both proven to the same relative gap (1e-4 for min-input, 1e-6 for max-rho)
    tol = 2e-4 if objective == "min-input" else 2e-6
    assert abs(a.objective - b.objective) <= tol * max(1.0, abs(a.objective))
    for plan in (a, b):  # the exact re-check, on both back ends
        if objective == "min-input":
            assert plan.meets, plan.exact_rho
        else:  # the solver's rho is the exact robustness of its own trajectory
            assert plan.exact_rho == pytest.approx(plan.solver_rho, abs=1e-6)
    assert a.meets == b.meets


@pytest.mark.parametrize("name", [*STLPY, "go-to-goal"])
@pytest.mark.parametrize("objective", ["max-rho", "min-input"])
def test_gurobi_reaches_highs_optimum_with_the_same_checks(name, objective):
    sc = small(name).with_options(objective=objective)
    try:
        highs = plan_milp(sc)
    except InfeasibleSpecError:
        with pytest.raises(InfeasibleSpecError):
            plan_milp(sc, solver="gurobi")
        return
    gurobi = plan_milp(sc, solver="gurobi")
    assert highs.info["solver"] == "highs" and gurobi.info["solver"] == "gurobi"
    assert highs.model_size == gurobi.model_size  # the same model on both
    _same_optimum(highs, gurobi, objective)


def test_warm_started_plans_agree():
    sc = small("narrow-passage").with_options(objective="min-input")
    cold = plan_milp(sc)
    for solver in SOLVERS:
        warm = plan_milp(sc, warm_start=cold, solver=solver)
        assert warm.info["warm_start_used"] is True
        _same_optimum(cold, warm, "min-input")


def test_standard_encoding_on_gurobi():
    sc = small("narrow-passage")
    options = MilpOptions(encoding="standard")
    _same_optimum(plan_milp(sc, options), plan_milp(sc, options, solver="gurobi"), "max-rho")


def test_a_loose_gap_stops_early_and_says_optimal_to_that_gap():
    sc = load_scenario("door-puzzle").with_options(mip_rel_gap=0.5)
    exact = plan_milp(load_scenario("door-puzzle"), solver="gurobi")
    loose = plan_milp(sc, solver="gurobi")
    assert loose.status is PlanStatus.OPTIMAL and loose.meets
    assert loose.mip_gap <= 0.5
    # max-rho: the loose plan is at most the optimum, and within the gap of it
    assert loose.objective <= exact.objective + 1e-9
    assert loose.objective >= exact.objective - 0.5 * abs(exact.objective) - 1e-9


@pytest.mark.parametrize("solver", SOLVERS)
def test_time_limit_gives_the_best_plan_or_says_none_was_found(solver):
    sc = load_scenario("door-puzzle").with_options(time_limit=0.02)
    try:
        plan = plan_milp(sc, MilpOptions(choice_cuts=False), solver=solver)
    except SolverError as exc:
        label = {"highs": "HiGHS", "gurobi": "Gurobi"}[solver]
        assert f"{label} stopped (time limit" in str(exc).replace("Time limit", "time limit")
        assert "raise the time limit" in str(exc)
        return
    assert plan.status in (PlanStatus.TIME_LIMIT, PlanStatus.OPTIMAL)
    if plan.status is PlanStatus.TIME_LIMIT:
        assert plan.mip_gap is None or plan.mip_gap >= 0
    assert plan.exact_rho >= plan.solver_rho - 1e-6  # the solver's rho is a lower bound


def test_time_limit_from_a_warm_start_keeps_at_least_the_start_on_gurobi():
    sc = load_scenario("door-puzzle")
    start = plan_milp(sc, solver="gurobi")  # the optimum, 15x sooner than HiGHS's
    plan = plan_milp(sc.with_options(time_limit=0.05), MilpOptions(choice_cuts=False),
                     warm_start=start, solver="gurobi")
    assert plan.status in (PlanStatus.TIME_LIMIT, PlanStatus.OPTIMAL) and plan.meets
    assert plan.info["warm_start_used"] is True
    assert plan.objective >= start.objective - 1e-6


def test_infeasible_spec_is_diagnosed_on_gurobi():
    # the goal is out of reach in 3 steps: the MILP is infeasible, max-rho names the goal
    sc = load_scenario("reach-avoid").with_constants(T=3).with_options(
        objective="min-input", rho_min=0.45)
    with pytest.raises(InfeasibleSpecError) as highs:
        plan_milp(sc)
    with pytest.raises(InfeasibleSpecError) as gurobi:
        plan_milp(sc, solver="gurobi")
    assert "cannot be met with rho >= 0.45" in str(gurobi.value)
    assert "F[0,3]" in str(gurobi.value)
    assert gurobi.value.witness.best_rho == pytest.approx(highs.value.witness.best_rho,
                                                          abs=1e-6)


def test_interrupt_stops_a_gurobi_solve_at_once():
    model = build_model(load_scenario("door-puzzle"), MilpOptions(solver="gurobi"))
    with progress.monitoring("test", stream=io.StringIO(), handle_sigint=False) as monitor:
        monitor.interrupted.set()
        solution = model.solve(threads=1)
    assert solution.status is PlanStatus.INTERRUPTED


def _licence_is_size_limited() -> bool:
    model = gp.Model(env=gurobi_backend.environment())
    model.addMVar(2001)
    try:
        model.optimize()
    except gp.GurobiError as exc:
        return exc.errno == gurobi_backend.SIZE_LIMIT_ERRNO
    return False


def test_model_too_large_for_the_free_licence_says_so(capsys):
    if not _licence_is_size_limited():
        pytest.skip("a full Gurobi licence is installed")
    sc = load_scenario("go-to-goal")
    with pytest.raises(SolverUnavailableError, match="too large for Gurobi's size-limited"):
        plan_milp(sc, MilpOptions(lazy=None), solver="gurobi")
    path = "narrow-passage"
    code = main(["plan", path, "--solver", "gurobi", "--horizon", "60", "--encoding",
                 "standard"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err[-1].startswith("planners plan: the model (") and "use solver='highs'" in err[-1]


def test_missing_gurobipy_is_one_line_with_the_install_command(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "gurobipy", None)  # `import gurobipy` fails
    monkeypatch.setattr(gurobi_backend, "_ENV", [])
    with pytest.raises(SolverUnavailableError, match=r"pip install 'stlkit\[gurobi\]'"):
        plan_milp(small("reach-avoid"), solver="gurobi")
    with pytest.raises(SolverUnavailableError):
        run_mpc(load_scenario("go-to-goal"), MpcOptions(solver="gurobi"))
    for argv in (["plan", "reach-avoid"], ["run", "go-to-goal"],
                 ["compare", "reach-avoid", "--restarts", "2"]):
        assert main([*argv, "--solver", "gurobi"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "pip install 'stlkit[gurobi]'" in err[0], err


def test_unknown_solver_names_the_choices():
    with pytest.raises(ValueError, match="solver must be one of highs, gurobi"):
        MilpOptions(solver="cplex")
    with pytest.raises(ValueError, match="solver must be one of highs, gurobi"):
        MpcOptions(solver="cplex")


def test_gurobi_status_codes_are_all_mapped():
    codes = [getattr(gp.GRB.Status, n) for n in dir(gp.GRB.Status) if n.isupper()]
    assert codes and all(code in gurobi_backend._STATUS for code in codes)


@pytest.mark.parametrize("obstacles", ["lazy", "full"])
def test_mpc_runs_on_one_gurobi_model_and_meets_the_spec(obstacles, monkeypatch):
    opened = []
    real = milp_model.open_solver

    def counting(name, arrays, **kw):
        opened.append(name)
        return real(name, arrays, **kw)

    monkeypatch.setattr(milp_model, "open_solver", counting)
    sc = load_scenario("go-to-goal")
    result = run_mpc(sc, MpcOptions(solver="gurobi", obstacles=obstacles))
    assert result.success and result.options["solver"] == "gurobi"
    assert opened == ["gurobi"]  # one model for the whole run
    highs = run_mpc(sc, MpcOptions(obstacles=obstacles, solver="gurobi"), solver="highs")
    assert highs.success and highs.options["solver"] == "highs"
    # the same closed loop: the goal reached at the same step, within a step
    assert abs(result.n_steps - highs.n_steps) <= 1


def test_cli_plan_and_run_with_gurobi(capsys):
    assert main(["plan", "reach-avoid", "--solver", "gurobi"]) == 0
    out = capsys.readouterr().out
    assert "Gurobi's bound" in out and "\nsolver      Gurobi" in out
    assert main(["run", "go-to-goal", "--solver", "gurobi"]) == 0
    assert "solver time (Gurobi)" in capsys.readouterr().out


# -- the back ends themselves, on random small MILPs -----------------------------------------

def _arrays(rng: np.random.Generator, n: int, m: int) -> ModelArrays:
    dense = np.where(rng.random((m, n)) < 0.5, rng.integers(-3, 4, (m, n)), 0).astype(float)
    dense[:, 0] = np.where(dense[:, 0] == 0, 1.0, dense[:, 0])  # no empty row
    start = np.concatenate([[0], np.cumsum((dense != 0).sum(axis=1))])
    index = np.concatenate([np.flatnonzero(r) for r in dense])
    value = dense[dense != 0]
    lo = rng.integers(-6, 1, m).astype(float)
    hi = lo + rng.integers(0, 8, m)
    kind = rng.integers(0, 4, m)  # ranged, equality, >=, <=
    lo = np.where(kind == 3, -np.inf, lo)
    hi = np.where(kind == 2, np.inf, np.where(kind == 1, lo, hi))
    return ModelArrays(
        col_lower=rng.integers(-4, 1, n).astype(float), col_upper=rng.integers(0, 5, n) + 0.0,
        col_cost=rng.integers(-3, 4, n).astype(float), col_integer=rng.random(n) < 0.5,
        col_kind=np.zeros(n, np.int64), kind_names={0: "x"}, row_lower=lo, row_upper=hi,
        row_start=start.astype(np.int64), row_index=index.astype(np.int64), row_value=value)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 8), m=st.integers(1, 8))
def test_backends_agree_on_random_milps_and_in_place_changes(seed, n, m):
    rng = np.random.default_rng(seed)
    arrays = _arrays(rng, n, m)
    solvers = [open_solver(name, arrays) for name in SOLVERS]
    limits = SolveLimits(mip_rel_gap=0.0, mip_abs_gap=0.0)

    def agree() -> None:
        out = [s.solve(limits) for s in solvers]
        assert out[0].status.has_plan == out[1].status.has_plan, out
        if out[0].status is PlanStatus.OPTIMAL:
            assert out[1].status is PlanStatus.OPTIMAL
            assert out[0].objective == pytest.approx(out[1].objective, abs=1e-6)
            for o in out:  # the solution meets the arrays' own rows and bounds
                act = np.add.reduceat(arrays.row_value * o.values[arrays.row_index],
                                      arrays.row_start[:-1]) if arrays.row_index.size else 0
                assert np.all(act >= rows_lo - 1e-6) and np.all(act <= rows_hi + 1e-6)

    rows_lo, rows_hi = arrays.row_lower, arrays.row_upper
    agree()
    # change column bounds, keep each row's kind (ranges stay ranges), relax integrality
    cols = np.arange(n, dtype=np.int32)
    col_lo, col_hi = arrays.col_lower - 1.0, arrays.col_upper + 1.0
    rows = np.arange(m, dtype=np.int32)
    shift = rng.integers(-2, 3, m).astype(float)
    rows_lo, rows_hi = arrays.row_lower + shift, arrays.row_upper + shift
    for s in solvers:
        s.set_col_bounds(cols, col_lo, col_hi)
        s.set_row_bounds(rows, rows_lo, rows_hi)
        s.set_integrality(cols[: n // 2], np.zeros(n // 2, bool))
    agree()


LONG_RUN = double_integrator_toml(
    "long-run", "alw(not(X(1:2,t) in obstacle)) and ev_[600,610](X(1:2,t) in goal)")


@pytest.mark.slow
def test_ctrl_c_in_a_gurobi_run_stops_it_cleanly_with_nothing_stray_on_stdout(tmp_path):
    path = tmp_path / "long.toml"
    path.write_text(LONG_RUN)
    done, _ = interrupt_after(
        ["run", str(path), "--max-time", "1000", "--obstacles", "full", "--solver", "gurobi"],
        lambda line: "MPC step" in line)  # full mode: Gurobi is inside a MIP most of the time
    out, err = done.stdout, done.stderr
    assert done.returncode == 130, err
    assert "Traceback" not in err
    lines = out.splitlines()
    assert lines[0].startswith("scenario long-run: interrupted"), out
    assert "Interrupt request received" not in out
    assert "solver time (Gurobi)" in out
