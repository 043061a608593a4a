"""LinearSystem, exact zero-order hold, rollouts (NumPy and JAX) and prediction matrices."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.signal
from helpers import examples
from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st

from planners.models.dynamics import LinearSystem
from planners.models.dynamics import ModelError
from planners.models.dynamics import _rollout_jax
from planners.models.dynamics import double_integrator_2d
from planners.models.dynamics import prediction_matrices
from planners.models.dynamics import rollout
from planners.models.dynamics import rollout_jax


def _analytic_double_integrator(dt: float) -> tuple[np.ndarray, np.ndarray]:
    A = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)
    B = np.array([[dt**2 / 2, 0], [0, dt**2 / 2], [dt, 0], [0, dt]], dtype=float)
    return A, B


def _step_by_step(system: LinearSystem, x0: np.ndarray, U: np.ndarray) -> np.ndarray:
    """The slow reference: one trajectory, one ``x = A x + B u`` at a time."""
    states = [np.array(x0, dtype=float)]
    for u in U:
        states.append(system.A @ states[-1] + system.B @ u)
    return np.array(states)


def _random_system(seed: int, n: int = 3, m: int = 2, dt: float = 0.2) -> LinearSystem:
    rng = np.random.default_rng(seed)
    return LinearSystem.from_continuous(rng.normal(size=(n, n)), rng.normal(size=(n, m)), dt)


# -- zero-order hold ----------------------------------------------------------------------------


@pytest.mark.parametrize("dt", [0.1, 0.05, 0.37, 1.0])
def test_zoh_equals_the_analytic_double_integrator(dt):
    system = double_integrator_2d(dt)
    A, B = _analytic_double_integrator(dt)
    np.testing.assert_allclose(system.A, A, rtol=0, atol=1e-15)
    np.testing.assert_allclose(system.B, B, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(system.C, np.eye(4))
    np.testing.assert_array_equal(system.D, np.zeros((4, 2)))
    assert system.dt == dt
    assert (system.n_states, system.n_inputs, system.n_outputs) == (4, 2, 4)


def test_paper_value_at_ts_0_1_is_not_the_printed_continuous_matrix():
    """The paper prints the continuous A (zeros on the diagonal); the discrete one has ones."""
    system = double_integrator_2d()
    assert system.dt == 0.1
    np.testing.assert_array_equal(np.diag(system.A), np.ones(4))
    assert system.B[0, 0] == pytest.approx(0.005, abs=1e-15)


@pytest.mark.parametrize("seed", range(4))
def test_zoh_matches_scipy_cont2discrete(seed):
    rng = np.random.default_rng(seed)
    Ac, Bc = rng.normal(size=(3, 3)), rng.normal(size=(3, 2))
    C, D = rng.normal(size=(2, 3)), rng.normal(size=(2, 2))
    system = LinearSystem.from_continuous(Ac, Bc, 0.3, C=C, D=D)
    Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete((Ac, Bc, C, D), 0.3, method="zoh")
    np.testing.assert_allclose(system.A, Ad, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(system.B, Bd, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(system.C, C)
    np.testing.assert_array_equal(system.D, D)


def test_from_continuous_defaults_output_to_all_states():
    system = LinearSystem.from_continuous([[0.0]], [[1.0]], 0.5)
    np.testing.assert_array_equal(system.C, [[1.0]])
    np.testing.assert_array_equal(system.D, [[0.0]])
    np.testing.assert_allclose(system.B, [[0.5]])


# -- validation, immutability, equality ---------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"A": np.eye(2)[:1]}, "A must be a non-empty square"),
        ({"B": np.ones((3, 1))}, r"B must have shape \(2, m\)"),
        ({"C": np.ones((2, 3))}, r"C must have shape \(p, 2\)"),
        ({"D": np.ones((2, 2))}, r"D must have shape \(2, 1\)"),
        ({"A": [[np.nan, 0], [0, 1]]}, "A has NaN or infinite"),
        ({"A": np.ones(2)}, "A must be a 2-D matrix"),
        ({"A": "ab"}, "A must be a 2-D matrix|numeric"),
        ({"dt": 0.0}, "dt must be a positive"),
        ({"dt": -0.1}, "dt must be a positive"),
        ({"dt": float("inf")}, "dt must be a positive"),
        ({"dt": True}, "dt must be a positive"),
        ({"dt": "0.1"}, "dt must be a positive"),
    ],
)
def test_invalid_systems_raise_model_error(kwargs, match):
    args = {"A": np.eye(2), "B": np.ones((2, 1)), "C": np.eye(2), "D": np.zeros((2, 1)),
            "dt": 0.1}
    args.update(kwargs)
    with pytest.raises(ModelError, match=match):
        LinearSystem(**args)


@pytest.mark.parametrize(
    ("Ac", "Bc", "match"),
    [
        (np.ones((2, 3)), np.ones((2, 1)), "Ac must be a non-empty square"),
        (np.eye(2), np.ones((3, 1)), r"Bc must have shape \(2, m\)"),
        (np.eye(2), np.ones((2, 0)), r"Bc must have shape \(2, m\)"),
    ],
)
def test_from_continuous_validates_shapes(Ac, Bc, match):
    with pytest.raises(ModelError, match=match):
        LinearSystem.from_continuous(Ac, Bc, 0.1)


def test_model_error_is_a_value_error():
    assert issubclass(ModelError, ValueError)


def test_matrices_are_read_only_copies_and_the_system_is_frozen():
    A = np.eye(2)
    system = LinearSystem(A, np.ones((2, 1)), np.eye(2), np.zeros((2, 1)), 0.1)
    A[0, 0] = 5.0
    assert system.A[0, 0] == 1.0
    with pytest.raises(ValueError, match="read-only"):
        system.A[0, 0] = 2.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        system.dt = 0.2


def test_equality_and_hash_compare_values():
    assert double_integrator_2d(0.1) == double_integrator_2d(0.1)
    assert hash(double_integrator_2d(0.1)) == hash(double_integrator_2d(0.1))
    assert double_integrator_2d(0.1) != double_integrator_2d(0.2)
    assert len({double_integrator_2d(0.1), double_integrator_2d(0.1)}) == 1
    assert "n_states=4" in repr(double_integrator_2d())


def test_step_and_output():
    system = _random_system(0)
    x, u = np.array([1.0, -2.0, 0.5]), np.array([0.3, 0.1])
    np.testing.assert_allclose(system.step(x, u), system.A @ x + system.B @ u)
    np.testing.assert_allclose(system.output(x, u), system.C @ x + system.D @ u)
    with pytest.raises(ModelError, match=r"input must have shape \(\.\.\., 2\)"):
        system.step(x, [1.0])


# -- rollouts -----------------------------------------------------------------------------------


@settings(max_examples=examples(30), deadline=None)
@given(
    seed=st.integers(0, 2**16),
    batch=st.sampled_from([(), (1,), (3,), (2, 3)]),
    H=st.sampled_from([0, 1, 3, 7]),  # few distinct shapes: each compiles rollout_jax once
)
def test_rollout_equals_step_by_step_simulation(seed, batch, H):
    rng = np.random.default_rng(seed)
    system = _random_system(seed % 5)
    x0 = rng.normal(size=batch + (3,))
    U = rng.normal(size=batch + (H, 2))
    X = rollout(system, x0, U)
    assert X.shape == batch + (H + 1, 3)
    for index in np.ndindex(*batch):
        np.testing.assert_allclose(X[index], _step_by_step(system, x0[index], U[index]),
                                   rtol=1e-12, atol=1e-12)
    with jax.enable_x64(True):  # float64 (rollout_jax runs in the caller's configuration)
        np.testing.assert_allclose(np.asarray(rollout_jax(system, x0, U)), X, rtol=1e-12,
                                   atol=1e-12)


def test_rollout_broadcasts_batch_dimensions():
    system = double_integrator_2d()
    X = rollout(system, np.zeros(4), np.ones((5, 3, 2)))
    assert X.shape == (5, 4, 4)
    with jax.enable_x64(True):  # float64 (rollout_jax runs in the caller's configuration)
        Xj = rollout_jax(system, np.zeros((2, 1, 4)), np.ones((5, 3, 2)))
        assert Xj.shape == (2, 5, 4, 4)
        np.testing.assert_allclose(np.asarray(Xj)[1, 4], X[4], atol=1e-14)


def test_rollout_of_the_double_integrator_by_hand():
    system = double_integrator_2d(0.1)
    X = rollout(system, [0.0, 0.0, 1.0, 0.0], [[0.0, 2.0], [0.0, 0.0]])
    np.testing.assert_allclose(X[1], [0.1, 0.01, 1.0, 0.2], atol=1e-15)
    np.testing.assert_allclose(X[2], [0.2, 0.03, 1.0, 0.2], atol=1e-15)


@pytest.mark.parametrize(
    ("x0", "U", "match"),
    [
        (np.zeros(3), np.zeros((2, 2)), r"state must have shape \(\.\.\., 4\)"),
        (np.zeros(4), np.zeros(2), r"inputs must have shape \(\.\.\., H, 2\)"),
        (np.zeros(4), np.zeros((2, 3)), r"inputs must have shape \(\.\.\., H, 2\)"),
        (np.zeros((3, 4)), np.zeros((2, 5, 2)), "do not broadcast"),
    ],
)
@pytest.mark.parametrize("simulate", [rollout, rollout_jax])
def test_rollout_validates_shapes(simulate, x0, U, match):
    with pytest.raises(ModelError, match=match):
        simulate(double_integrator_2d(), x0, U)


def test_rollout_jax_is_differentiable_and_jit_friendly():
    with jax.enable_x64(True):  # float64 (rollout_jax runs in the caller's configuration)
        _check_rollout_jax_gradient()


def _check_rollout_jax_gradient():
    system = _random_system(1)
    x0 = jnp.array([0.1, 0.2, -0.3])

    @jax.jit
    def final_sum(U):
        return jnp.sum(rollout_jax(system, x0, U)[-1])

    U = jnp.asarray(np.random.default_rng(2).normal(size=(4, 2)))
    grad = jax.grad(final_sum)(U)
    # X_H is linear in U: d sum(X_H) / d u_j = 1ᵀ A^(H-1-j) B.
    expected = np.stack([np.ones(3) @ np.linalg.matrix_power(system.A, 3 - j) @ system.B
                         for j in range(4)])
    np.testing.assert_allclose(np.asarray(grad), expected, rtol=1e-12)


def test_rollout_jax_compiles_once_per_shape_whatever_the_system():
    x0, U = np.zeros(4), np.zeros((6, 2))
    rollout_jax(double_integrator_2d(0.1), x0, U)
    before = _rollout_jax._cache_size()
    rollout_jax(double_integrator_2d(0.2), x0 + 1.0, U + 0.5)
    assert _rollout_jax._cache_size() == before


def test_rollout_jax_keeps_float32():
    X = rollout_jax(double_integrator_2d(), np.zeros(4, np.float32), np.ones((3, 2), np.float32))
    assert X.dtype == jnp.float32


# -- prediction matrices ------------------------------------------------------------------------


@pytest.mark.parametrize("H", [0, 1, 2, 5, 20])
def test_prediction_matrices_reproduce_the_rollout(H):
    system = _random_system(3, n=4, m=2, dt=0.1)
    rng = np.random.default_rng(H)
    x0, U = rng.normal(size=4), rng.normal(size=(H, 2))
    Phi, Gamma = prediction_matrices(system, H)
    assert Phi.shape == ((H + 1) * 4, 4)
    assert Gamma.shape == ((H + 1) * 4, H * 2)
    X = Phi @ x0 + Gamma @ U.ravel()
    np.testing.assert_allclose(X, rollout(system, x0, U).ravel(), rtol=1e-10, atol=1e-10)


def test_prediction_matrix_blocks():
    system = double_integrator_2d(0.1)
    H, n, m = 4, 4, 2
    Phi, Gamma = prediction_matrices(system, H)
    np.testing.assert_array_equal(Phi[:n], np.eye(n))  # x_0 is the first block
    np.testing.assert_array_equal(Gamma[:n], 0.0)
    for k in range(H + 1):
        np.testing.assert_allclose(Phi[k * n:(k + 1) * n], np.linalg.matrix_power(system.A, k))
        for j in range(H):
            block = Gamma[k * n:(k + 1) * n, j * m:(j + 1) * m]
            expected = (np.linalg.matrix_power(system.A, k - 1 - j) @ system.B if j < k
                        else np.zeros((n, m)))
            np.testing.assert_allclose(block, expected, atol=1e-15)


@pytest.mark.parametrize("H", [-1, 2.5, True, "3"])
def test_prediction_matrices_reject_bad_horizons(H):
    with pytest.raises(ModelError, match="horizon H must be a non-negative integer"):
        prediction_matrices(double_integrator_2d(), H)


def test_input_steps_count_the_last_input_only_when_the_signal_reads_it():
    no_feedthrough = LinearSystem([[1.0]], [[1.0]], [[1.0]], [[0.0]], 1.0)
    feedthrough = LinearSystem([[1.0]], [[1.0]], [[1.0]], [[0.5]], 1.0)
    assert no_feedthrough.input_steps(10) == 10
    assert feedthrough.input_steps(10) == 11
