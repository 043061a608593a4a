"""planners.gradient.initial and planners.gradient.routes: the gradient planner's tour restarts
(targets and avoided regions read from the spec, routes around obstacles, tracking inputs)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from planners.gradient.initial import initial_parameters
from planners.gradient.initial import parameters_of_inputs
from planners.gradient.initial import target_points
from planners.gradient.initial import tour_orders
from planners.gradient.initial import tracking_inputs
from planners.gradient.loop import inputs_from_parameters
from planners.gradient.routes import RouteMap
from planners.gradient.routes import avoid_regions
from planners.gradient.routes import visit_targets
from planners.models.dynamics import rollout
from planners.scenarios.scenario import load_scenario
from stljax.language.parser import parse
from stljax.language.regions import Polytope


@pytest.fixture(scope="module")
def door():
    return load_scenario("door-puzzle")


def test_targets_are_the_positive_regions_and_avoided_ones_the_negated(door):
    targets = visit_targets(door.formula)
    assert len(targets) == 3  # key1, key2, goal; the doors and walls are negated
    assert all(t.channels == (0, 1) for t in targets)
    assert len(avoid_regions(door.formula)) == 7  # five walls and two doors
    lo, hi = np.array([0.0, 0.0]), np.array([15.0, 10.0])
    points, radii, mask = target_points(targets, (0, 1), lo, hi, np.zeros(2))
    np.testing.assert_allclose(points[:2], [[1.5, 1.5], [1.5, 8.5]], atol=1e-6)
    np.testing.assert_allclose(radii, [0.5, 0.5, 0.4], atol=1e-6)
    # The goal (0.8 x 1.8) has a segment of Chebyshev centres: x = 14.5, 4.5 <= y <= 5.5.
    assert points[2, 0] == pytest.approx(14.5) and 4.5 - 1e-6 <= points[2, 1] <= 5.5 + 1e-6
    assert mask.all()


def test_a_region_clipped_away_by_the_box_is_not_a_target():
    box = Polytope.from_box([5.0, 5.0], [6.0, 6.0], name="far")
    formula = parse("F[0,3] ((x, y) in far)", regions={"far": box}, signals=["x", "y"])
    targets = visit_targets(formula)
    points, radii, _ = target_points(targets, (0, 1), np.zeros(2), np.ones(2), np.zeros(2))
    assert points.shape == (0, 2) and radii.shape == (0,)


def test_tour_orders_cover_every_order_when_few():
    orders = tour_orders(3, 20, np.random.default_rng(0))
    assert len(orders) == 20
    assert len(set(orders)) == 15  # 6 + 6 + 3 orders of the non-empty subsets
    full = {(0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)}
    assert set(orders[:6]) == full and orders[15:] == orders[:5]  # longest first, cycled
    many = tour_orders(8, 5, np.random.default_rng(0))  # 8 targets: random orders
    assert len(many) == 5 and all(len(set(o)) == len(o) >= 1 for o in many)


def test_tracking_recovers_a_reachable_trajectory(door):
    rng = np.random.default_rng(1)
    u_true = rng.uniform(-0.3, 0.3, (12, 2))
    states = rollout(door.system, door.x0, u_true)
    refs = (states @ door.system.C.T)[None, :, :2]
    u = tracking_inputs(door.system, door.x0, (0, 1), refs, np.ones((1, 13)),
                        door.input_lower, door.input_upper, iterations=3000)
    assert u.shape == (1, 12, 2) and np.all(np.abs(u) <= 0.5)
    tracked = rollout(door.system, door.x0, u[0])
    np.testing.assert_allclose(tracked[:, :2], states[:, :2], atol=0.05)


def test_parameters_invert_the_input_map():
    lo, hi = np.array([-0.5, -1.0]), np.array([0.5, 2.0])
    u = np.array([[0.1, 1.5], [-0.4, -0.9], [0.0, 0.5]])
    for input_map in ("tanh", "clip"):
        theta = parameters_of_inputs(u, lo, hi, input_map)
        with jax.enable_x64(True):  # the float64 round trip (as the exact rating runs it)
            back = np.asarray(inputs_from_parameters(jnp.asarray(theta), jnp.asarray(lo),
                                                     jnp.asarray(hi), input_map=input_map))
        np.testing.assert_allclose(back, u, atol=1e-9)


def test_routes_go_around_a_wall_through_its_gap():
    wall = Polytope.from_box([4.0, 0.0], [5.0, 8.0], name="wall")  # gap for y in (8, 10)
    formula = parse("G[0,5] !((x, y) in wall)", regions={"wall": wall}, signals=["x", "y"])
    routes = RouteMap(np.zeros(2), np.array([10.0, 10.0]), (0, 1), avoid_regions(formula),
                      rng=np.random.default_rng(0), cells=40)
    for variant in range(routes.variants):
        path = routes.route(np.array([1.0, 1.0]), np.array([9.0, 1.0]), variant)
        np.testing.assert_array_equal(path[0], [1.0, 1.0])
        np.testing.assert_array_equal(path[-1], [9.0, 1.0])
        dense = np.concatenate([a + np.linspace(0, 1, 50)[:, None] * (b - a)
                                for a, b in zip(path[:-1], path[1:], strict=True)])
        inside = (dense[:, 0] > 4.0) & (dense[:, 0] < 5.0) & (dense[:, 1] < 8.0)
        assert not inside.any()
        assert dense[:, 1].max() > 8.0


def test_initial_guesses(door):
    kw = dict(restarts=16, input_steps=30, n_inputs=2, init_scale=0.5, tour_fraction=0.5,
              system=door.system, x0=door.x0, horizon=30, state_lower=door.state_lower,
              state_upper=door.state_upper, input_lower=door.input_lower,
              input_upper=door.input_upper)
    guess = initial_parameters(door.formula, seed=3, **kw)
    again = initial_parameters(door.formula, seed=3, **kw)
    np.testing.assert_array_equal(guess.parameters, again.parameters)
    assert guess.tours == 8 and guess.channels == (0, 1)
    assert np.all(guess.parameters[0] == 0.0)
    assert np.all(guess.guide_weight[1:9] > 0) and np.all(guess.guide_weight[9:] == 0)
    assert guess.guide.shape == (16, 31, 2)
    np.testing.assert_allclose(guess.guide[1:9, 0], np.broadcast_to(door.x0[:2], (8, 2)))
    # A tour's inputs keep the input box (they are the tracking inputs, not random ones).
    u = np.asarray(inputs_from_parameters(jnp.asarray(guess.parameters),
                                          jnp.asarray(door.input_lower),
                                          jnp.asarray(door.input_upper)))
    assert np.all(np.abs(u) <= 0.5)
    none = initial_parameters(door.formula, seed=3, **{**kw, "system": None})
    assert none.tours == 0 and none.channels == () and np.all(none.guide_weight == 0)
