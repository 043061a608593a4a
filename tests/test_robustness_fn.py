"""`robustness_fn`: the traceable entry point, inside a caller's own jit, vmap and grad."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import UNTIL_CONVENTIONS
from helpers import assert_close
from helpers import examples
from helpers import formulas
from helpers import reference_robustness
from hypothesis import HealthCheck
from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st

from stljax.errors import SignalError
from stljax.kernels.robustness import robustness
from stljax.kernels.robustness import robustness_fn
from stljax.language.formula import Predicate
from stljax.language.formula import always
from stljax.language.formula import eventually
from stljax.language.formula import until
from stljax.language.horizon import horizon


def pred(channel: int, coefficient: float = 1.0, bound: float = 0.0) -> Predicate:
    return Predicate((channel,), (coefficient,), bound)


NAV_LIKE = always(pred(0, -1.0, -2.0)) & eventually(pred(1), 2, 4)


@settings(max_examples=examples(20), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    formula=formulas(n_channels=2, max_leaves=8, max_end=4, past=True),
    t=st.integers(0, 6),
    seed=st.integers(0, 2**32 - 1),
    until_convention=st.sampled_from(UNTIL_CONVENTIONS),
    truncate=st.booleans(),
)
def test_inside_a_jit_matches_reference(formula, t, seed, until_convention, truncate):
    rng = np.random.default_rng(seed)
    length = t + 1 + (int(rng.integers(0, 3)) if truncate else horizon(formula))
    signal = rng.normal(size=(3, length, 2))
    rho = robustness_fn(formula, t=t, until=until_convention, truncate=truncate)
    with jax.enable_x64(True):  # float64 in the caller's jit needs x64 (robustness_fn's doc)
        got = np.asarray(jax.jit(lambda s: rho(s))(signal))  # the caller's jit, default options
    expected = [
        reference_robustness(formula, s, t, until=until_convention, truncate=truncate)
        for s in signal
    ]
    assert_close(got, expected, np.float64)


def test_same_values_as_robustness_with_nan_and_inf():
    rng = np.random.default_rng(0)
    signal = rng.normal(size=(5, 9, 3))
    signal[1, 7, 2] = np.nan  # a channel the formula never reads
    signal[2, 3, 1] = np.nan  # a read channel
    signal[3, 0, 0] = np.inf
    rho = jax.jit(robustness_fn(NAV_LIKE))
    with jax.enable_x64(True):  # float64, as `robustness` computes the float64 signal
        got = np.asarray(rho(signal))
    np.testing.assert_array_equal(got, np.asarray(robustness(NAV_LIKE, signal)))
    assert np.isnan(got[1]) and np.isnan(got[2]) and not np.isnan(got[[0, 3, 4]]).any()


def test_vmap_grad_and_scan_in_a_callers_computation():
    spec = until(pred(0), pred(1), 0, 3)
    rho = robustness_fn(spec)
    signal = np.random.default_rng(1).normal(size=(4, 2, 6, 2))

    @jax.jit
    def caller(s):
        per_batch = jax.vmap(rho)(s)  # (4, 2)
        grad = jax.grad(lambda x: rho(x).sum())(s)
        total, _ = jax.lax.scan(lambda c, x: (c + rho(x).sum(), None), 0.0, s)
        return per_batch, grad, total

    with jax.enable_x64(True):  # float64, as `robustness` computes the float64 signal
        per_batch, grad, total = caller(signal)
    expected = np.asarray(robustness(spec, signal))
    np.testing.assert_allclose(np.asarray(per_batch), expected)
    np.testing.assert_allclose(float(total), expected.sum())
    assert grad.shape == signal.shape and np.isfinite(np.asarray(grad)).all()


def test_float32_and_batch_shapes_are_kept():
    rho = robustness_fn(NAV_LIKE, t=1)
    signal = jnp.zeros((2, 3, 8, 2), jnp.float32)
    out = jax.jit(rho)(signal)
    assert out.shape == (2, 3) and out.dtype == jnp.float32


def test_errors():
    with pytest.raises(ValueError, match="until must be one of"):
        robustness_fn(NAV_LIKE, until="weak")
    with pytest.raises(SignalError, match="t must be an integer"):
        robustness_fn(NAV_LIKE, t=1.5)
    with pytest.raises(TypeError, match="expected a Formula"):
        robustness_fn("G p")
    rho = robustness_fn(NAV_LIKE)
    with pytest.raises(SignalError, match="needs at least 5 samples"):
        jax.jit(rho)(np.zeros((3, 4, 2)))
    with pytest.raises(SignalError, match="needs 2 channels"):
        jax.jit(rho)(np.zeros((3, 8, 1)))
