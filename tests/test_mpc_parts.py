"""The MPC's parts: spec split, instance masks, reachable boxes, presolve, guide, exact checks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers import double_integrator_toml
from helpers import examples
from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st

import planners.milp.model
from planners.errors import ScenarioError
from planners.models.dynamics import LinearSystem
from planners.models.dynamics import double_integrator_2d
from planners.mpc.check import TraceChecker
from planners.mpc.guide import VisibilityGuide
from planners.mpc.guide import segment_hits
from planners.mpc.lazy import Instances
from planners.mpc.lazy import LazySet
from planners.mpc.loop import run_mpc
from planners.mpc.model import ReachableBounds
from planners.mpc.model import build_window_model
from planners.mpc.options import MpcOptions
from planners.mpc.presolve import FacePresolve
from planners.mpc.spec import MpcSpecError
from planners.mpc.spec import split_spec
from planners.mpc.strategy import obstacle_polytope
from planners.mpc.strategy import region_centre
from planners.mpc.strategy import region_predicates
from planners.scenarios.scenario import Scenario
from planners.scenarios.scenario import load_scenario
from stljax.kernels.robustness import robustness
from stljax.kernels.robustness import robustness_trace
from stljax.language.parser import parse
from stljax.language.regions import Polytope

SIGNALS = ("x", "y", "vx", "vy")
REGIONS = {
    "A": Polytope.from_box([-0.3, -0.5], [0.2, 0.3], name="A"),
    "B": Polytope.from_box([0.5, -0.9], [0.8, -0.6], name="B"),
    "g1": Polytope.from_box([0.3, 0.2], [0.9, 0.8], name="g1"),
    "g2": Polytope.from_box([-0.9, 0.2], [-0.4, 0.8], name="g2"),
}


def _spec(text: str, *, max_steps: int = 1000, horizon: int = 20):
    formula = parse(text, signals=list(SIGNALS), regions=REGIONS, dt=0.1)
    return split_spec(formula, signals=SIGNALS, max_steps=max_steps, horizon=horizon)


# -- the split ----------------------------------------------------------------------------


def test_split_paper_go_to_goal():
    spec = _spec("alw(not(X(1:2,t) in A)) and ev_[15,20](X(1:2,t) in g1)")
    (obstacle,) = spec.invariants
    assert obstacle.name == "A" and obstacle.lazy and obstacle.window == (0, None)
    assert obstacle.depth == 0
    (goal,) = spec.goals
    assert goal.name == "g1" and goal.window == (150, 200) and goal.depth == 0


def test_split_orders_goals_by_window_and_splits_invariants():
    spec = _spec("alw(not((x, y) in A) & not((x, y) in B)) & F[25,30]((x, y) in g2) "
                 "& F[15,20]((x, y) in g1) & G[1,2](vx <= 0.5) & x >= -0.7")
    assert [p.name for p in spec.invariants][:2] == ["A", "B"]
    assert [g.name for g in spec.goals] == ["g1", "g2"]
    speed = [p for p in spec.invariants if p.window == (10, 20)]
    assert len(speed) == 1 and not speed[0].lazy          # convex: no binaries, never lazy
    initial = [p for p in spec.invariants if p.window == (0, 0)]
    assert len(initial) == 1 and initial[0].covers(0) and not initial[0].covers(1)


def test_split_unbounded_goal_window_ends_with_the_run():
    spec = _spec("F[1,inf]((x, y) in g1)", max_steps=300)
    assert spec.goals[0].window == (10, 300)


@pytest.mark.parametrize("text, match", [
    ("F[0,1](G[0,3]((x, y) in g1))", "reads 30 steps ahead"),
    ("F[150,160]((x, y) in g1)", "after the end of the run"),
    ("false", "constantly false"),
])
def test_split_rejects_what_the_mpc_cannot_impose(text, match):
    with pytest.raises(MpcSpecError, match=match):
        _spec(text, max_steps=100)


# -- instances and the lazy set -----------------------------------------------------------


def test_instances_cover_the_predicted_times_in_window():
    spec = _spec("G[0.3,3](x <= 0.9) & F[0.5,0.8](G[0,0.2]((x, y) in g1))")
    inst = Instances(spec, history=4, length=4 + 6 + 1)
    req = inst.required(2)                 # local i is absolute time i - 2
    assert np.flatnonzero(req[0]).tolist() == list(range(5, 11))  # tau 3..8, i > h = 4
    goals = inst.goals(2)                  # depth 2: i + 2 > 4 and i + 2 <= 10, tau in 5..8
    assert np.flatnonzero(goals[0]).tolist() == [7, 8]
    assert not inst.required(40).any()     # past the window


def test_lazy_set_keeps_absolute_times():
    lazy = LazySet(1)
    lazy.add(0, np.array([12, 13, 30]))
    mask = lazy.mask(t=15, history=5, length=11)      # window 10 .. 20
    assert np.flatnonzero(mask[0]).tolist() == [2, 3]
    lazy.forget_before(13)
    assert lazy.on[0] == {13, 30}


# -- reachable boxes and the presolve -----------------------------------------------------


@settings(max_examples=examples(40), deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=4, max_size=4),
       st.lists(st.floats(-0.25, 0.25), min_size=20, max_size=20))
def test_reachable_boxes_contain_every_rollout(x0, inputs):
    system = double_integrator_2d(0.1)
    reach = ReachableBounds(system.A, system.B, [-0.25] * 2, [0.25] * 2, [-2.0] * 4,
                            [2.0] * 4, 10)
    lo, hi = reach(np.array(x0))
    x = np.array(x0)
    u = np.array(inputs).reshape(10, 2)
    for k in range(10):
        x = system.A @ x + system.B @ u[k]
        inside = (x >= lo[k] - 1e-12) & (x <= hi[k] + 1e-12)
        assert inside.all() or np.any(np.abs(x) > 2.0)


@pytest.fixture(scope="module")
def window_model():
    spec = _spec("alw(not((x, y) in A)) & F[15,20]((x, y) in g1)")
    system = double_integrator_2d(0.1)
    model = build_window_model(system, spec, history=2, horizon=4, state_lower=[-1.0] * 4,
                               state_upper=[1.0] * 4, input_lower=[-0.25] * 2,
                               input_upper=[0.25] * 2, rho_min=0.2, terminal_channels=(0, 1))
    return spec, system, model


def test_window_model_layout(window_model):
    spec, _, model = window_model
    lay = model.layout
    assert lay.length == 7 and lay.state_cols.shape == (7, 4)
    assert lay.input_cols.shape == (6, 2)
    assert (lay.act_cols[0] >= 0).all() and (lay.goal_cols[0] >= 0).all()
    # Every binary belongs to one (part or goal, local time) instance.
    assert lay.integer_cols.size == 7 * 4 + 7
    assert set(np.unique(lay.integer_kind)) == {0, 1}


def test_face_presolve_decides_far_and_single_faces(window_model):
    spec, system, model = window_model
    pre = FacePresolve(spec, model.layout, system.C, system.D, 0.2, model.built_upper)
    L = model.layout.length
    lo = np.tile([-0.95, -0.1, 0.0, 0.0], (L, 1))
    hi = np.tile([-0.85, 0.0, 0.0, 0.0], (L, 1))        # far left of A: x <= -0.5 holds
    result = pre(lo, hi)
    assert result.holds.all()
    lo = np.tile([-0.6, -0.1, 0.0, 0.0], (L, 1))
    hi = np.tile([-0.4, 0.0, 0.0, 0.0], (L, 1))         # only the left face can hold
    result = pre(lo, hi)
    assert not result.holds.any()
    faces = [op for op in spec.invariants[0].body.operands]
    left = [k for k, op in enumerate(faces) if op.channels == (0,) and op.coefficients[0] < 0]
    assert (result.forced == left[0]).all()
    cols, blo, bhi, fixed = pre.binary_bounds(result, np.ones((1, L), bool))
    assert fixed.all() and blo.sum() == L and bhi.sum() == L
    lo = np.tile([-0.8, -0.9, 0.0, 0.0], (L, 1))
    hi = np.tile([0.6, 0.6, 0.0, 0.0], (L, 1))          # around A: every face possible
    result = pre(lo, hi)
    assert (result.forced == -1).all() and not result.holds.any()


# -- guide and strategy -------------------------------------------------------------------


@settings(max_examples=examples(60), deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=4, max_size=4))
def test_segment_hits_matches_sampling(coords):
    box = Polytope.from_box([-0.3, -0.2], [0.2, 0.4])
    p, q = np.array(coords[:2]), np.array(coords[2:])
    s = np.linspace(0.0, 1.0, 4001)[:, None]
    depth = box.signed_distance(p + s * (q - p))
    if np.abs(depth).min() < 1e-3 and depth.max() < 1e-3:
        return  # grazing a face: sampling cannot tell
    assert segment_hits(box, p, q) == bool(depth.max() > 0.0)


def test_guide_goes_round_the_obstacle():
    box = Polytope.from_box([-0.3, -0.5], [0.2, 0.3])
    guide = VisibilityGuide((box,), 0.2, np.array([-1.0, -1.0]), np.array([1.0, 1.0]))
    point, at_goal = guide.waypoint(np.array([-0.6, -0.4]), np.array([0.6, 0.5]))
    assert not at_goal
    np.testing.assert_allclose(point, [-0.55, 0.55])   # the corner grown by 0.2 + 0.05
    point, at_goal = guide.waypoint(np.array([-0.55, 0.56]), np.array([0.6, 0.5]))
    assert at_goal and np.allclose(point, [0.6, 0.5])


def test_region_centre_and_obstacle_polytope():
    spec = _spec("alw(not((x, y) in A)) & F[15,20]((x, y) in g1)")
    channels, centre = region_centre(region_predicates(spec.goals[0].body))
    assert channels == (0, 1)
    np.testing.assert_allclose(centre, [0.6, 0.5], atol=1e-9)
    box = obstacle_polytope(spec.invariants[0].body, (0, 1))
    np.testing.assert_allclose(box.vertices().min(axis=0), [-0.3, -0.5], atol=1e-9)
    np.testing.assert_allclose(box.vertices().max(axis=0), [0.2, 0.3], atol=1e-9)


# -- exact checks -------------------------------------------------------------------------


@settings(max_examples=examples(25), deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_trace_checker_matches_the_public_kernels(seed):
    rng = np.random.default_rng(seed)
    bodies = (
        parse("!((x, y) in A)", signals=list(SIGNALS), regions=REGIONS),
        parse("G[0,3]((x, y) in g1) | F[1,2](vx >= 0.1)", signals=list(SIGNALS),
              regions=REGIONS),
    )
    checker = TraceChecker(bodies, 4)
    signal = rng.uniform(-1.0, 1.0, (12, 4))
    for k, body in enumerate(bodies):
        np.testing.assert_allclose(checker.trace(k, signal),
                                   np.asarray(robustness_trace(body, signal)), atol=1e-12)


# -- the loop -----------------------------------------------------------------------------


def test_model_is_built_once_per_run(monkeypatch):
    built = []
    original = planners.milp.model.MilpModel.__init__

    def counting(self, *args, **kwargs):
        built.append(1)
        original(self, *args, **kwargs)

    monkeypatch.setattr(planners.milp.model.MilpModel, "__init__", counting)
    scenario = load_scenario("go-to-goal")
    result = run_mpc(scenario, MpcOptions(threads=1, max_time=15.0))
    assert result.success and result.n_steps == 150
    assert built == [1]


def test_nested_goal_body_stay_in_the_region():
    """A goal body with its own horizon (stay 0.5 s inside) and an until-free invariant."""
    text = double_integrator_toml(
        "stay", "G(vx <= 0.3) & F[2,3](G[0,0.5]((x, y) in goal))", x0=(0, 0, 0, 0),
        regions={"goal": '{ lower = [0.05, -0.3], upper = [0.65, 0.3], role = "goal" }'},
        rho_min=0.1)
    scenario = Scenario.from_toml(text, source="stay")
    result = run_mpc(scenario, MpcOptions(threads=1, max_time=4.0))
    assert result.success, result.summary()
    goal = result.goals[0]
    assert 20 <= goal.met_step <= 30 and result.n_steps == goal.met_step + 5
    assert float(robustness(scenario.formula, result.signal, 0, truncate=True)) >= 0.1 - 1e-6


def test_options_that_do_not_suit_the_scenario_are_clear_errors():
    # each field is checked by MpcOptions (tests/test_mpc_options.py); run_mpc checks the pair
    line = Scenario(name="line", system=LinearSystem([[1.0]], [[1.0]], [[1.0]], [[0.0]], 1.0),
                    x0=[0.0], state_lower=[-5.0], state_upper=[5.0], input_lower=[-1.0],
                    input_upper=[1.0], regions={}, spec="ev_[0,3](x >= 2)", signals=("x",))
    with pytest.raises(ScenarioError, match="the unicycle plant needs the 2D double integrator"):
        run_mpc(line, MpcOptions(plant="unicycle"))
    unbounded = dataclasses.replace(line, state_lower=np.array([-np.inf]))
    with pytest.raises(ScenarioError, match="the MPC needs finite state bounds"):
        run_mpc(unbounded)
    with pytest.raises(TypeError, match="options must be an MpcOptions, got dict"):
        run_mpc(load_scenario("go-to-goal"), {"horizon": 10})
