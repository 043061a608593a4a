"""Issue 18, items 20 and 21: the sound smooth robustness stays below the exact robustness in
floating point, and no temperature that is finite in the dtype overflows."""

from __future__ import annotations

import dataclasses
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import examples
from helpers import formulas
from helpers import reference_trace
from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st

from stljax.kernels.robustness import robustness
from stljax.kernels.robustness import robustness_trace
from stljax.language.formula import Formula
from stljax.language.formula import Implies
from stljax.language.formula import Not
from stljax.language.formula import Predicate
from stljax.language.formula import always
from stljax.language.formula import eventually
from stljax.language.horizon import horizon
from stljax.language.parser import parse
from stljax.smooth.robustness import beta_range
from stljax.smooth.robustness import smooth_robustness
from stljax.smooth.robustness import smooth_robustness_fn
from stljax.smooth.robustness import smooth_robustness_trace

# ---------------------------------------------------------------------------------------------
# Item 20: sound means sound in floating point


def test_sound_smooth_is_not_above_exact_by_a_rounding_error():
    spec = parse("1.7*x >= -0.388", signals=["x"])
    x = np.array([[-0.22823530435562134]], np.float32)
    exact = float(robustness(spec, x, engine="jax"))
    assert exact < 0  # -1.68e-08 (the real value is -1.74e-08)
    for beta in (1.0, 100.0, 12345.0):
        sound = float(smooth_robustness(spec, x, beta=beta, sound=True))
        assert sound <= exact
        assert sound >= exact - 1e-5  # the rounding margin is a few ulps of |1.7 x| + 0.388


def _retune(node: Formula, x: np.ndarray, rng: np.random.Generator) -> Formula:
    """The formula with awkward (non-dyadic) coefficients, each predicate's bound put at its
    real value at a random sample of ``x``: robustness values at rounding level."""
    if isinstance(node, Predicate):
        coefficients = tuple(float(np.float32(c * rng.uniform(0.3, 3.0)))
                             for c in node.coefficients)
        sample = x[rng.integers(x.shape[0]), rng.integers(x.shape[1])]
        bound = sum(c * float(sample[ch]) for ch, c in zip(node.channels, coefficients,
                                                             strict=True))
        return Predicate(node.channels, coefficients, bound)
    if isinstance(node, Not):
        return Not(_retune(node.child, x, rng))
    if isinstance(node, Implies):
        return Implies(_retune(node.left, x, rng), _retune(node.right, x, rng))
    if hasattr(node, "operands"):
        return dataclasses.replace(node, operands=tuple(_retune(o, x, rng) for o in node.operands))
    if hasattr(node, "child"):
        return dataclasses.replace(node, child=_retune(node.child, x, rng))
    if hasattr(node, "left"):
        return dataclasses.replace(node, left=_retune(node.left, x, rng),
                                   right=_retune(node.right, x, rng))
    return node  # true, false


def _check_sound_below_exact(formula, seed, beta, until, truncate, dtype,
                             engines=("jax", "native")):
    rng = np.random.default_rng(seed)
    T = 8 if truncate else horizon(formula) + 3
    x = rng.normal(scale=rng.choice([1.0, 30.0]), size=(3, T, 3)).astype(dtype)
    formula = _retune(formula, x.astype(np.float64), rng)
    kw = dict(until=until, truncate=truncate)
    sound = np.asarray(smooth_robustness_trace(formula, x, beta=beta, sound=True, **kw))
    assert sound.dtype == dtype
    for engine in engines:
        exact = np.asarray(robustness_trace(formula, x, engine=engine, **kw))
        assert (sound <= exact).all(), (engine, (sound - exact).max())
        assert not ((sound > 0) & (exact <= 0)).any()
    real = np.stack([reference_trace(formula, s, **kw) for s in x.astype(np.float64)])
    assert (sound.astype(np.float64) <= real).all()


_CASES = dict(
    formula=formulas(max_leaves=6, max_end=4),
    seed=st.integers(0, 2**31 - 1),
    beta=st.floats(1.0, 1e6),
    until=st.sampled_from(["inclusive", "strict"]),
    truncate=st.booleans(),
)


@settings(max_examples=examples(10), deadline=None)
@given(**_CASES)
def test_sound_smooth_below_exact_on_random_float32_cases(formula, seed, beta, until, truncate):
    _check_sound_below_exact(formula, seed, beta, until, truncate, np.float32)


@settings(max_examples=examples(10), deadline=None)
@given(**_CASES)
def test_sound_smooth_below_exact_on_random_float64_cases(formula, seed, beta, until, truncate):
    with jax.enable_x64(True):
        _check_sound_below_exact(formula, seed, beta, until, truncate, np.float64)


# The past-time operators, against the JAX kernels (the CPU engines' own tests cover theirs)
_PAST_CASES = dict(_CASES, formula=formulas(max_leaves=6, max_end=4, past=True))


@settings(max_examples=examples(10), deadline=None)
@given(**_PAST_CASES, dtype=st.sampled_from([np.float32, np.float64]))
def test_sound_smooth_below_exact_on_random_past_cases(formula, seed, beta, until, truncate,
                                                       dtype):
    with jax.enable_x64(dtype == np.float64):
        _check_sound_below_exact(formula, seed, beta, until, truncate, dtype, engines=("jax",))


# ---------------------------------------------------------------------------------------------
# Item 21: huge temperatures


SPEC = parse("G[0,3](x >= c) & F[0,3](x <= c + 1) | (x >= c) U[0,2] (x >= c + 0.5)",
             signals=["x"], constants={"c": 0.0})


@pytest.mark.parametrize("sound", [False, True])
@pytest.mark.parametrize(
    ("beta", "offset"), [(3e38, 0.0), (1e30, 1e15), (float(np.finfo(np.float32).max), 0.0)]
)
def test_huge_beta_gives_neither_nan_nor_inf(beta, offset, sound):
    spec = SPEC if offset == 0 else parse(
        "G[0,3](x >= 1e15) & F[0,3](x <= 1e15 + 1e8) | (x >= 1e15) U[0,2] (x >= 1e15 + 5e7)",
        signals=["x"])
    x = (offset + np.array([0.3, 0.1, 0.7, 0.2, 0.9, 0.5]) * max(offset * 1e-7, 1.0)).astype(
        np.float32)[:, None]
    exact = float(robustness(spec, x, engine="jax"))
    got = float(smooth_robustness(spec, x, beta=beta, sound=sound))
    assert np.isfinite(got)
    # plain: the exact value up to float32 rounding; sound: below it by the rounding margin
    assert abs(got - exact) <= (1e-4 if sound else 1e-6) * max(abs(offset), 1.0)
    assert not sound or got <= exact
    fn = smooth_robustness_fn(spec, sound=sound, dtype=np.float32)
    grad = jax.grad(fn, argnums=(0, 1))(jnp.asarray(x), jnp.float32(beta))
    assert np.isfinite(np.asarray(grad[0])).all() and np.isfinite(float(grad[1]))


def test_huge_beta_gradients_are_the_exact_subgradient():
    spec = always(Predicate((0,), (1.0,), 0.0)) & eventually(Predicate((0,), (-1.0,), -2.0))
    x = jnp.asarray([[0.5], [0.25], [1.0]], jnp.float32)
    grad = jax.grad(smooth_robustness_fn(spec, dtype=np.float32))(x, jnp.float32(3e38))
    np.testing.assert_array_equal(np.asarray(grad), [[0.0], [1.0], [0.0]])


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_beta_outside_the_dtypes_finite_range_is_a_clear_error(dtype):
    low, high = beta_range(dtype)
    x = np.zeros((4, 1), dtype)
    spec = parse("G(x >= 0)", signals=["x"])
    with jax.enable_x64(dtype == np.float64):
        smooth_robustness(spec, x, beta=high)  # the largest finite value is fine
        for beta in (high * 4 if dtype == np.float32 else np.inf, low / 4, -1.0, np.nan):
            with pytest.raises(ValueError, match=re.escape(
                    f"beta must be a positive number in [{low:.3g}, {high:.3g}] for "
                    f"{np.dtype(dtype).name} signals")):
                smooth_robustness(spec, x, beta=beta)
