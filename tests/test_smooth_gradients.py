"""stljax.smooth.robustness gradients: against finite differences, finite at ties, under masks
(padding,
constants, empty truncated windows) and at beta = 1e4 with wide windows."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from stljax.language.formula import FalseF
from stljax.language.formula import Historically
from stljax.language.formula import Once
from stljax.language.formula import Predicate
from stljax.language.formula import Release
from stljax.language.formula import Since
from stljax.language.formula import Trigger
from stljax.language.formula import TrueF
from stljax.language.formula import always
from stljax.language.formula import eventually
from stljax.language.formula import until
from stljax.smooth.robustness import smooth_robustness_fn

P0 = Predicate((0,), (1.0,), 0.2)
P1 = Predicate((1,), (1.0,), -0.1)
P01 = Predicate((0, 1), (1.0, -0.5), 0.0)

SPECS = {
    "windows": always(P0 | P1, 0, 4) & eventually(P01, 2, 9),
    "until": until(P0, P1, 1, 5) | Release(P1, P01, 0, 3),
    "unbounded": until(P1, P0, 0, None) & always(eventually(P01, 0, 2)),
    "nested-negation": ~(eventually(always(P0, 0, 2), 0, 4)) | until(P01, ~P1, 2, 4),
}


@pytest.fixture(autouse=True)
def float64_gradients():
    """Each test checks gradients to float64 precision (central differences with h = 1e-6,
    rtol 1e-12 at ties), in a local ``jax.enable_x64(True)``: `smooth_robustness_fn` runs in
    its caller's configuration (the session stays in JAX's default one)."""
    with jax.enable_x64(True):
        yield


def _value_and_grad(spec, **kw):
    fn = smooth_robustness_fn(spec, **kw)
    value = jax.jit(fn)
    grad = jax.jit(jax.grad(fn))
    return value, grad


@pytest.mark.parametrize(("name", "sound", "until_convention"), [
    ("windows", False, "inclusive"), ("windows", True, "inclusive"),
    ("until", False, "inclusive"), ("until", True, "strict"),
    ("unbounded", True, "inclusive"), ("nested-negation", False, "strict"),
])
def test_gradient_equals_finite_differences(name, sound, until_convention):
    spec = SPECS[name]
    x = jnp.asarray(np.random.default_rng(7).normal(size=(12, 2)))
    value, grad = _value_and_grad(spec, sound=sound, until=until_convention)
    beta = jnp.asarray(4.0)
    g = np.asarray(grad(x, beta))
    h = 1e-6
    eye = np.eye(x.size).reshape((x.size,) + x.shape)
    plus = jax.vmap(lambda e: value(x + h * e, beta))(jnp.asarray(eye))
    minus = jax.vmap(lambda e: value(x - h * e, beta))(jnp.asarray(eye))
    fd = np.asarray((plus - minus) / (2 * h)).reshape(x.shape)
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-7)


def test_gradient_at_ties_is_the_even_split():
    x = jnp.full((8, 2), 0.7)
    for spec, expected_sum in ((eventually(P0, 0, 3), 1.0), (always(P0, 0, 7), 1.0)):
        for sound in (False, True):
            _, grad = _value_and_grad(spec, sound=sound)
            g = np.asarray(grad(x, jnp.asarray(1e4)))
            assert np.isfinite(g).all()
            width = spec.end - spec.start + 1
            np.testing.assert_allclose(g[:width, 0], expected_sum / width, rtol=1e-12)
            assert np.all(g[width:] == 0) and np.all(g[:, 1] == 0)


def test_gradients_finite_under_masks_and_constants():
    # Truncated semantics: windows past the end are empty (+-inf identities) or padded;
    # true/false operands are infinite constants. Nothing of it may leak NaN into the gradient.
    spec = (eventually(P0, 3, 12) | FalseF()) & (always(P1, 2, 30) | TrueF()) & (
        until(P0, P1, 2, 9) | Release(P1, P0, 1, 7))
    value_fn, grad_fn = _value_and_grad(spec, truncate=True, t=3)
    x = jnp.asarray(np.random.default_rng(1).normal(size=(10, 2)))
    for beta in (0.5, 30.0, 1e4):
        value = float(value_fn(x, jnp.asarray(beta)))
        g = np.asarray(grad_fn(x, jnp.asarray(beta)))
        assert np.isfinite(value)
        assert np.isfinite(g).all()


Q = Predicate((0,), (1.0,), 0.1)
R = Predicate((0,), (1.0,), -0.3)


@pytest.mark.parametrize(("spec", "T", "sound"), [
    (always(eventually(Q, 0, 150), 0, 100) | eventually(always(R, 3, 250)), 300, False),
    (always(eventually(Q, 0, 150), 0, 100) | eventually(always(R, 3, 250)), 300, True),
    (until(R, Q, 0, None) & Release(Q, R, 3, 20) & eventually(until(Q, R, 1, 9)), 40, True),
])
def test_translation_gradient_sums_to_one_at_huge_beta_and_wide_windows(spec, T, sound):
    # Every predicate reads s[0] with coefficient 1, so rho(x + c) = rho(x) + c exactly (for
    # log-sum-exp too): the gradient sums to 1, with nothing lost to padding or masks.
    _, grad_fn = _value_and_grad(spec, sound=sound)
    x = jnp.asarray(np.random.default_rng(2).normal(size=(T, 1)))
    for beta in (1.0, 1e4):
        g = np.asarray(grad_fn(x, jnp.asarray(beta)))
        assert np.isfinite(g).all()
        np.testing.assert_allclose(g.sum(), 1.0, rtol=1e-9)
        assert (g >= -1e-12).all()  # monotone in every sample


PAST = {
    "past-windows": Historically(P0 | P1, 0, 4) & Once(P01, 2, 9),
    "since": Since(P0, P1, 1, 5) | Trigger(P1, P01, 0, 3),
    "past-unbounded": Since(P1, P0, 0, None) & Historically(eventually(P01, 0, 2)),
    "mixed": ~Once(always(P0, 0, 2), 0, 4) | until(Historically(P01, 1, 3), ~P1, 2, 4),
}


@pytest.mark.parametrize(("name", "sound", "until_convention"), [
    ("past-windows", False, "inclusive"), ("past-windows", True, "strict"),
    ("since", False, "inclusive"), ("since", True, "strict"),
    ("past-unbounded", True, "inclusive"), ("mixed", False, "strict"),
])
def test_past_gradient_equals_finite_differences(name, sound, until_convention):
    spec = PAST[name]
    x = jnp.asarray(np.random.default_rng(8).normal(size=(16, 2)))
    value, grad = _value_and_grad(spec, sound=sound, until=until_convention, t=9)
    beta = jnp.asarray(4.0)
    g = np.asarray(grad(x, beta))
    assert np.abs(g[:9]).sum() > 0  # the past is read
    h = 1e-6
    eye = np.eye(x.size).reshape((x.size,) + x.shape)
    plus = jax.vmap(lambda e: value(x + h * e, beta))(jnp.asarray(eye))
    minus = jax.vmap(lambda e: value(x - h * e, beta))(jnp.asarray(eye))
    fd = np.asarray((plus - minus) / (2 * h)).reshape(x.shape)
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-7)


def test_past_gradients_finite_under_masks_and_ties():
    # Past windows before time 0 are empty (+-inf identities) or padded at the front; ties
    # everywhere at huge beta. Nothing of it may leak NaN into the gradient.
    spec = (Once(P0, 3, 12) | FalseF()) & (Historically(P1, 2, 30) | TrueF()) & (
        Since(P0, P1, 2, 9) | Trigger(P1, P0, 1, 7)) & Historically(Once(P0, 0, 3), 5, None)
    for t, truncate in ((1, True), (9, False)):
        value_fn, grad_fn = _value_and_grad(spec, truncate=truncate, t=t)
        for x in (np.random.default_rng(1).normal(size=(10, 2)), np.full((10, 2), 0.3)):
            for beta in (0.5, 30.0, 1e4):
                value = float(value_fn(jnp.asarray(x), jnp.asarray(beta)))
                g = np.asarray(grad_fn(jnp.asarray(x), jnp.asarray(beta)))
                assert not np.isnan(value)
                assert np.isfinite(g).all()


@pytest.mark.parametrize("sound", [False, True])
def test_past_translation_gradient_sums_to_one_at_huge_beta(sound):
    # as test_translation_gradient_sums_to_one_at_huge_beta_and_wide_windows, for past windows
    spec = Historically(Once(Q, 0, 150), 0, 100) | Once(Historically(R, 0, 250), 3) | Since(
        R, Q, 0, None)
    _, grad_fn = _value_and_grad(spec, sound=sound, t=299)
    x = jnp.asarray(np.random.default_rng(2).normal(size=(300, 1)))
    for beta in (1.0, 1e4):
        g = np.asarray(grad_fn(x, jnp.asarray(beta)))
        assert np.isfinite(g).all()
        np.testing.assert_allclose(g.sum(), 1.0, rtol=1e-9)
        assert (g >= -1e-12).all()


def test_gradient_with_respect_to_beta_is_finite():
    spec = SPECS["windows"]
    fn = smooth_robustness_fn(spec)
    x = jnp.asarray(np.random.default_rng(3).normal(size=(10, 2)))
    d_beta = jax.grad(fn, argnums=1)(x, jnp.asarray(3.0))
    assert np.isfinite(float(d_beta))
