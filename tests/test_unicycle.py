"""The unicycle (RK4), and the feedback-linearisation map (eq. 4), its guard and its inverse."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import examples
from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st

from planners.models.dynamics import ModelError
from planners.models.dynamics import double_integrator_2d
from planners.models.unicycle import V_MIN
from planners.models.unicycle import Unicycle
from planners.models.unicycle import feedback_linearization
from planners.models.unicycle import linearization_rates
from planners.models.unicycle import unicycle_derivative
from planners.models.unicycle import unicycle_step
from planners.models.unicycle import unicycle_to_double_integrator


def _circle(pose0: np.ndarray, v: float, omega: float, t: float) -> np.ndarray:
    """Exact unicycle pose after ``t`` seconds of constant ``v``, ``omega != 0``."""
    x, y, theta = pose0
    return np.array([
        x + v / omega * (np.sin(theta + omega * t) - np.sin(theta)),
        y - v / omega * (np.cos(theta + omega * t) - np.cos(theta)),
        theta + omega * t,
    ])


@pytest.fixture(autouse=True)
def float64_model():
    """Each test checks the model to float64 precision, in a local ``jax.enable_x64(True)``:
    the model runs in its caller's configuration, and the planners call it under one (the
    session stays in JAX's default configuration)."""
    with jax.enable_x64(True):
        yield


# -- the unicycle -------------------------------------------------------------------------------


def test_derivative_is_eq_1():
    d = unicycle_derivative(jnp.array([0.0, 0.0, np.pi / 2]), jnp.array([2.0, 0.5]))
    np.testing.assert_allclose(np.asarray(d), [0.0, 2.0, 0.5], atol=1e-15)


def test_rk4_converges_at_fourth_order_on_a_circle():
    pose0 = np.array([0.1, -0.2, 0.3])
    v, omega, steps, dt = 1.0, 2.0, 30, 0.1
    controls = jnp.tile(jnp.array([v, omega]), (steps, 1))
    exact = _circle(pose0, v, omega, steps * dt)
    errors = []
    for substeps in (1, 2, 4, 8):
        final = Unicycle(dt, substeps).rollout(pose0, controls)[-1]
        errors.append(np.abs(np.asarray(final) - exact).max())
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all((ratios > 14.0) & (ratios < 18.0)), (errors, ratios)  # 2^4 = 16
    assert errors[2] < 1e-9  # the default 4 sub-steps at dt = 0.1 s


@pytest.mark.parametrize("substeps", [3, 9, 12])  # unrolled below 9, a loop from 9
def test_substeps_equal_shorter_samples_with_the_same_control(substeps):
    pose, control = np.array([0.1, 0.2, 0.3]), np.array([0.7, -1.3])
    one = unicycle_step(pose, control, 0.05 * substeps, substeps=substeps)
    many = Unicycle(0.05, 1).rollout(pose, np.tile(control, (substeps, 1)))[-1]
    np.testing.assert_allclose(np.asarray(one), np.asarray(many), rtol=1e-13, atol=1e-13)


def test_straight_line_is_exact():
    final = Unicycle(0.1, 1).rollout(np.array([0.0, 0.0, np.pi / 4]), jnp.tile(
        jnp.array([1.0, 0.0]), (10, 1)))[-1]
    np.testing.assert_allclose(np.asarray(final), [np.sqrt(0.5), np.sqrt(0.5), np.pi / 4],
                               atol=1e-14)


def test_rollout_equals_repeated_steps_and_broadcasts():
    rng = np.random.default_rng(0)
    pose0 = rng.normal(size=(3, 3))
    controls = rng.normal(size=(3, 5, 2))
    model = Unicycle(0.1, 3)
    X = np.asarray(model.rollout(pose0, controls))
    assert X.shape == (3, 6, 3)
    np.testing.assert_array_equal(X[:, 0], pose0)
    for b in range(3):
        pose = pose0[b]
        for k in range(5):
            pose = np.asarray(unicycle_step(pose, controls[b, k], 0.1, substeps=3))
            np.testing.assert_allclose(X[b, k + 1], pose, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(np.asarray(model.step(pose0, controls[:, 0])), X[:, 1], atol=1e-13)
    # one pose, a batch of control sequences
    assert model.rollout(pose0[0], controls).shape == (3, 6, 3)


@pytest.mark.slow
def test_rollout_is_differentiable():
    model = Unicycle(0.1)
    pose0 = jnp.array([0.0, 0.0, 0.2])
    controls = jnp.asarray(np.random.default_rng(1).normal(size=(6, 2)))

    def final_x(c):
        return model.rollout(pose0, c)[-1, 0]

    grad = np.asarray(jax.jit(jax.grad(final_x))(controls))
    h = 1e-6
    for k, j in [(0, 0), (2, 1), (5, 0)]:
        bump = np.zeros((6, 2))
        bump[k, j] = h
        fd = (final_x(controls + bump) - final_x(controls - bump)) / (2 * h)
        assert grad[k, j] == pytest.approx(float(fd), rel=1e-6, abs=1e-9)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"dt": 0.0}, "dt must be a positive"), ({"dt": -1.0}, "dt must be a positive"),
     ({"substeps": 0}, "substeps must be an integer >= 1"),
     ({"substeps": 2.0}, "substeps must be an integer >= 1")],
)
def test_unicycle_validates_its_parameters(kwargs, match):
    with pytest.raises(ModelError, match=match):
        Unicycle(**kwargs)


def test_unicycle_is_frozen_and_validates_shapes():
    model = Unicycle()
    with pytest.raises(dataclasses.FrozenInstanceError):
        model.dt = 0.2
    with pytest.raises(ModelError, match=r"unicycle state must have shape \(\.\.\., 3\)"):
        model.step(np.zeros(4), np.zeros(2))
    with pytest.raises(ModelError, match=r"unicycle controls must have shape \(\.\.\., H, 2\)"):
        model.rollout(np.zeros(3), np.zeros(2))
    with pytest.raises(ModelError, match="do not broadcast"):
        model.rollout(np.zeros((2, 3)), np.zeros((3, 4, 2)))


# -- feedback linearisation ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ("velocity", "acceleration", "expected"),
    [
        ((1.0, 0.0), (0.0, 0.5), (1.0, 0.0, 0.5)),  # pure lateral: turn left at a / v
        ((0.0, 2.0), (1.0, 0.0), (2.0, 0.0, -0.5)),  # (vx ay - vy ax) / v² = -2 / 4
        ((3.0, 4.0), (0.6, 0.8), (5.0, 1.0, 0.0)),  # along the velocity: speed up only
        ((-1.0, 0.0), (0.0, 1.0), (1.0, 0.0, -1.0)),  # heading π
    ],
)
def test_eq_4_by_hand(velocity, acceleration, expected):
    state = np.array([0.3, -0.1, *velocity])
    v, v_dot, omega = linearization_rates(state, np.array(acceleration))
    np.testing.assert_allclose([float(v), float(v_dot), float(omega)], expected, atol=1e-15)


def test_eq_4_closed_forms():
    rng = np.random.default_rng(3)
    state = np.concatenate([rng.normal(size=(50, 2)), rng.uniform(0.1, 1, (50, 2))], axis=1)
    u = rng.normal(size=(50, 2))
    v, v_dot, omega = (np.asarray(a) for a in linearization_rates(state, u))
    vx, vy, ax, ay = state[:, 2], state[:, 3], u[:, 0], u[:, 1]
    np.testing.assert_allclose(v, np.hypot(vx, vy), rtol=1e-14)
    np.testing.assert_allclose(v_dot, (vx * ax + vy * ay) / v, rtol=1e-12)
    np.testing.assert_allclose(omega, (vx * ay - vy * ax) / v**2, rtol=1e-12)


_angle = st.floats(-np.pi + 1e-6, np.pi - 1e-6)
_rate = st.floats(-2.0, 2.0)


@settings(max_examples=examples(60), deadline=None)
@given(theta=_angle, v=st.floats(0.01, 1.5), v_dot=_rate, omega=_rate,
       position=st.tuples(_rate, _rate))
def test_inverse_then_forward_round_trips(theta, v, v_dot, omega, position):
    pose = np.array([*position, theta])
    state_di, u_di = unicycle_to_double_integrator(pose, v, v_dot=v_dot, omega=omega)
    np.testing.assert_allclose(np.asarray(state_di[:2]), position, atol=1e-15)
    back = linearization_rates(state_di, u_di)
    np.testing.assert_allclose([float(b) for b in back], [v, v_dot, omega], rtol=1e-9, atol=1e-9)


@settings(max_examples=examples(60), deadline=None)
@given(theta=_angle, v=st.floats(-1.5, 1.5).filter(lambda s: abs(s) > 0.01), v_dot=_rate,
       omega=_rate)
def test_round_trip_with_heading_keeps_reversing_speed(theta, v, v_dot, omega):
    pose = np.array([0.0, 0.0, theta])
    state_di, u_di = unicycle_to_double_integrator(pose, v, v_dot=v_dot, omega=omega)
    back = linearization_rates(state_di, u_di, heading=theta)
    np.testing.assert_allclose([float(b) for b in back], [v, v_dot, omega], rtol=1e-9, atol=1e-9)


@settings(max_examples=examples(60), deadline=None)
@given(velocity=st.tuples(_rate, _rate).filter(lambda p: np.hypot(*p) > 0.01),
       acceleration=st.tuples(_rate, _rate))
def test_forward_then_inverse_round_trips(velocity, acceleration):
    state = np.array([0.5, -0.5, *velocity])
    v, v_dot, omega = linearization_rates(state, np.array(acceleration))
    pose = np.array([0.5, -0.5, np.arctan2(velocity[1], velocity[0])])
    state_back, u_back = unicycle_to_double_integrator(pose, v, v_dot=v_dot, omega=omega)
    np.testing.assert_allclose(np.asarray(state_back), state, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(u_back), acceleration, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("heading", [None, 0.7])
def test_guard_at_rest_is_finite_and_keeps_the_heading(heading):
    state, u = np.array([0.2, 0.1, 0.0, 0.0]), np.array([0.2, -0.1])
    v, v_dot, omega = (float(a) for a in linearization_rates(state, u, heading=heading))
    theta = 0.0 if heading is None else heading
    assert (v, omega) == (0.0, 0.0)
    assert v_dot == pytest.approx(np.cos(theta) * 0.2 - np.sin(theta) * 0.1, abs=1e-15)
    v_cmd, w_cmd = (float(a) for a in feedback_linearization(state, u, dt=0.1, heading=heading))
    assert (v_cmd, w_cmd) == (pytest.approx(0.05 * v_dot, abs=1e-15), 0.0)

    def total(z):
        return sum(jnp.sum(o) for o in linearization_rates(z[:4], z[4:], heading=heading))

    grad = np.asarray(jax.grad(total)(jnp.concatenate([jnp.asarray(state), jnp.asarray(u)])))
    assert np.isfinite(grad).all()


@pytest.mark.parametrize("speed", [0.0, 1e-300, 1e-12, 0.5 * V_MIN, 0.999 * V_MIN])
def test_guard_below_v_min_returns_zero_turn_rate(speed):
    state = np.array([0.0, 0.0, speed, 0.0])
    _, _, omega = linearization_rates(state, np.array([0.0, 1.0]))
    assert float(omega) == 0.0
    _, _, omega = linearization_rates(np.array([0.0, 0.0, 2 * V_MIN, 0.0]), np.array([0.0, 1.0]))
    assert float(omega) == pytest.approx(1.0 / (2 * V_MIN))


def test_feedback_linearization_speed_is_the_mean_over_the_sample():
    state, u = np.array([0.0, 0.0, 0.6, 0.8]), np.array([0.3, 0.4])  # along the velocity
    v, omega = feedback_linearization(state, u, dt=0.2)
    assert float(v) == pytest.approx(1.0 + 0.5 * 0.2 * 0.5)
    assert float(omega) == pytest.approx(0.0, abs=1e-15)
    v0, _ = feedback_linearization(state, u, dt=0.0)
    assert float(v0) == pytest.approx(1.0)


def _one_sample_error(dt: float) -> float:
    """Distance between the double integrator's next position and the unicycle's under eq. 4."""
    state, u = np.array([0.1, 0.2, 0.3, -0.2]), np.array([0.2, 0.25])
    v, omega = feedback_linearization(state, u, dt=dt)
    pose = np.array([0.1, 0.2, np.arctan2(-0.2, 0.3)])
    unicycle = np.asarray(unicycle_step(pose, jnp.stack([v, omega]), dt, substeps=16))
    return float(np.linalg.norm(unicycle[:2] - double_integrator_2d(dt).step(state, u)[:2]))


def test_one_sample_of_eq_4_matches_the_double_integrator_to_third_order():
    errors = [_one_sample_error(dt) for dt in (0.1, 0.05, 0.025)]
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all((ratios > 7.0) & (ratios < 9.0)), (errors, ratios)  # 2^3 = 8
    assert errors[0] < 1e-3


def test_feedback_linearization_is_batched():
    rng = np.random.default_rng(4)
    state, u = rng.normal(size=(2, 5, 4)), rng.normal(size=(2, 5, 2))
    v, omega = feedback_linearization(state, u)
    assert v.shape == omega.shape == (2, 5)
    v1, omega1 = feedback_linearization(state[1, 3], u[1, 3])
    assert float(v[1, 3]) == pytest.approx(float(v1))
    assert float(omega[1, 3]) == pytest.approx(float(omega1))


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: linearization_rates(np.zeros(3), np.zeros(2)),
         r"double-integrator state must have shape \(\.\.\., 4\)"),
        (lambda: linearization_rates(np.zeros(4), np.zeros(3)),
         r"double-integrator input must have shape \(\.\.\., 2\)"),
        (lambda: linearization_rates(np.zeros((2, 4)), np.zeros((3, 2))), "do not broadcast"),
        (lambda: linearization_rates(np.zeros(4), np.zeros(2), v_min=0.0), "v_min must be"),
        (lambda: feedback_linearization(np.zeros(4), np.zeros(2), dt=-0.1), "dt must be"),
        (lambda: unicycle_to_double_integrator(np.zeros(2), 1.0), "unicycle state must have"),
        (lambda: unicycle_to_double_integrator(np.zeros((2, 3)), np.ones(3)), "do not broadcast"),
    ],
)
def test_feedback_linearization_validates_inputs(call, match):
    with pytest.raises(ModelError, match=match):
        call()
