"""Random formulas over every operator: the MILP's optimum against the exact kernels.

The system is ``x_{t+1} = u_t`` in 3 channels, ``|x|, |u| <= 1``: every signal with the given
``x0`` is reachable, so the max-rho plan must (a) have a solver rho equal to the exact rho of its
trajectory (soundness and optimality of the trajectory's own witnesses) and (b) beat every
sampled signal (completeness: the encoding does not cut off good signals). The min-input plan
at half the best robustness must meet it, and a negative best robustness must make rho >= 0
infeasible, reported with that best value.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import examples
from helpers import formulas
from hypothesis import HealthCheck
from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st

from planners.errors import InfeasibleSpecError
from planners.milp.options import MilpOptions
from planners.milp.planner import plan_milp
from planners.models.dynamics import LinearSystem
from planners.scenarios.scenario import PlannerOptions
from planners.scenarios.scenario import Scenario
from stljax.kernels.robustness import robustness
from stljax.language.horizon import horizon

N = 3
FREE = LinearSystem(np.zeros((N, N)), np.eye(N), np.eye(N), np.zeros((N, N)), 1.0)
TOL = 1e-6


def scenario(formula, T, x0, objective, rho_min=0.0):
    return Scenario(
        name="random", system=FREE, x0=np.asarray(x0), state_lower=[-1.0] * N,
        state_upper=[1.0] * N, input_lower=[-1.0] * N, input_upper=[1.0] * N, regions={},
        spec=formula, signals=("a", "b", "c"),
        options=PlannerOptions(objective=objective, rho_min=rho_min, horizon=T),
    )


def sampled_best(formula, T, x0, rng):
    uniform = rng.uniform(-1.0, 1.0, (150, T + 1, N))
    corners = rng.choice([-1.0, 1.0], (150, T + 1, N))
    signals = np.concatenate([uniform, corners])
    signals[:, 0] = x0
    return float(np.max(np.asarray(robustness(formula, signals))))


def run_case(formula, extra, x0, encoding):
    T = max(horizon(formula), 1) + extra
    rng = np.random.default_rng(0)
    try:
        plan = plan_milp(scenario(formula, T, x0, "max-rho"), MilpOptions(encoding=encoding))
    except InfeasibleSpecError:
        assert sampled_best(formula, T, x0, rng) == -np.inf
        return
    if np.isfinite(plan.exact_rho):
        assert abs(plan.solver_rho - plan.exact_rho) <= TOL
    assert sampled_best(formula, T, x0, rng) <= plan.exact_rho + TOL
    if not np.isfinite(plan.exact_rho):
        return
    best = plan.exact_rho
    rho_min = best / 2 if best > 0 else 0.0
    feasible = scenario(formula, T, x0, "min-input", rho_min)
    if abs(best) <= TOL:  # rho* = 0 up to rounding: feasible or not, both are right
        return
    if best > 0:
        q = plan_milp(feasible, MilpOptions(encoding=encoding))
        assert q.exact_rho >= rho_min - TOL
    else:
        with pytest.raises(InfeasibleSpecError) as info:
            plan_milp(feasible, MilpOptions(encoding=encoding))
        assert info.value.best_rho == pytest.approx(best, abs=TOL)


x0s = st.lists(st.sampled_from([-1.0, -0.5, 0.0, 0.25, 1.0]), min_size=N, max_size=N)


@settings(max_examples=examples(14), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(formulas(n_channels=N, max_leaves=8, max_end=4), st.integers(0, 2), x0s)
def test_random_formulas_strong_encoding(formula, extra, x0):
    run_case(formula, extra, x0, "strong")


@settings(max_examples=examples(12), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(formulas(n_channels=N, max_leaves=6, max_end=3), st.integers(0, 1), x0s)
def test_random_formulas_standard_encoding(formula, extra, x0):
    run_case(formula, extra, x0, "standard")


@settings(max_examples=examples(12), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(formulas(n_channels=N, max_leaves=6, max_end=3), x0s)
def test_random_formulas_constant_big_m_matches_tight(formula, x0):
    T = max(horizon(formula), 1)
    sc = scenario(formula, T, x0, "max-rho")
    try:
        tight = plan_milp(sc)
    except InfeasibleSpecError:
        return
    paper = plan_milp(sc.with_options(big_m=1000.0))
    if np.isfinite(tight.exact_rho):
        assert paper.exact_rho == pytest.approx(tight.exact_rho, abs=TOL)
        assert abs(paper.solver_rho - paper.exact_rho) <= TOL


@settings(max_examples=examples(12), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(formulas(n_channels=N, max_leaves=6, max_end=3, constants=False), x0s)
def test_random_formulas_formulation_options_keep_the_optimum(formula, x0):
    T = max(horizon(formula), 1)
    try:
        best = plan_milp(scenario(formula, T, x0, "max-rho")).exact_rho
    except InfeasibleSpecError:
        return
    if not np.isfinite(best) or best <= TOL:
        return
    sc = scenario(formula, T, x0, "min-input", best / 2)
    sc = sc.with_options(mip_rel_gap=1e-8)
    plain = plan_milp(sc, MilpOptions(choice_cuts=False))
    for options in (MilpOptions(choice_cuts=True), MilpOptions(reachability=False)):
        plan = plan_milp(sc, options)
        assert plan.exact_rho >= best / 2 - TOL
        assert plan.objective == pytest.approx(plain.objective, rel=1e-6, abs=1e-6), options
