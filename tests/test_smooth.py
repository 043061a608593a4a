"""stljax.smooth.robustness: golden values, error bound vs exact (random formulas), soundness,
convergence,
shapes, options and errors."""

from __future__ import annotations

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

from stljax.errors import SignalError
from stljax.kernels import windows
from stljax.kernels.robustness import robustness
from stljax.kernels.robustness import robustness_trace
from stljax.language.formula import Always
from stljax.language.formula import Eventually
from stljax.language.formula import FalseF
from stljax.language.formula import Historically
from stljax.language.formula import Not
from stljax.language.formula import Once
from stljax.language.formula import Predicate
from stljax.language.formula import Release
from stljax.language.formula import Since
from stljax.language.formula import Trigger
from stljax.language.formula import TrueF
from stljax.language.formula import Until
from stljax.language.formula import always
from stljax.language.formula import eventually
from stljax.language.formula import until
from stljax.language.horizon import horizon
from stljax.smooth import robustness as smooth
from stljax.smooth import windows as sw
from stljax.smooth.bound import smooth_error_bound
from stljax.smooth.robustness import smooth_robustness
from stljax.smooth.robustness import smooth_robustness_fn
from stljax.smooth.robustness import smooth_robustness_trace

P0 = Predicate((0,), (1.0,), 0.5)  # s[0] >= 0.5
P1 = Predicate((1,), (1.0,), 0.0)  # s[1] >= 0


def _lse(values, beta):
    values = np.asarray(values, float)
    m = values.max()
    return m + np.log(np.exp(beta * (values - m)).sum()) / beta


# ---------------------------------------------------------------------------------------------
# Golden values


def test_golden_eventually_and_always():
    x = np.array([[0.0], [1.0], [0.25]])
    beta = 3.0
    v = x[:, 0] - 0.5
    f = smooth_robustness(eventually(P0, 0, 2), x, beta=beta)
    np.testing.assert_allclose(f, _lse(v, beta), rtol=1e-12)
    g = smooth_robustness(always(P0, 0, 2), x, beta=beta)
    np.testing.assert_allclose(g, -_lse(-v, beta), rtol=1e-12)
    sound = smooth_robustness(eventually(P0, 0, 2), x, beta=beta, sound=True)
    np.testing.assert_allclose(sound, _lse(v, beta) - np.log(3) / beta, rtol=1e-12)


def test_golden_until_is_the_direct_definition():
    # (s0 >= 0.5) U[0,2] (s1 >= 0): smax over t' of smin(r(t'), l[0..t']), one LSE each.
    x = np.array([[1.0, -1.0], [0.8, 0.2], [0.3, 1.0]])
    beta = 4.0
    l, r = x[:, 0] - 0.5, x[:, 1]

    def smin(values):
        return -_lse(-np.asarray(values), beta)

    terms = [smin(np.concatenate([[r[k]], l[: k + 1]])) for k in range(3)]
    got = smooth_robustness(until(P0, P1, 0, 2), x, beta=beta)
    np.testing.assert_allclose(got, _lse(terms, beta), rtol=1e-12)
    strict_terms = [smin(np.concatenate([[r[k]], l[:k]])) for k in range(3)]
    got = smooth_robustness(until(P0, P1, 0, 2), x, beta=beta, until="strict")
    np.testing.assert_allclose(got, _lse(strict_terms, beta), rtol=1e-12)
    # Release is the dual: smin over t' of smax(r(t'), l[0..t']), sound shift log(count).
    sound_terms = [_lse(np.concatenate([[r[k]], l[: k + 1]]), beta) - np.log(k + 2) / beta
                   for k in range(3)]
    got = smooth_robustness(Release(P0, P1, 0, 2), x, beta=beta, sound=True)
    np.testing.assert_allclose(got, smin(sound_terms), rtol=1e-12)


def test_golden_past_operators_are_the_direct_definitions():
    # at t = 3: O[1,3] over t' = 0..2; (s0 >= 0.5) S[0,2] (s1 >= 0) over t' = 1..3
    x = np.array([[0.9, 0.4], [1.0, -1.0], [0.8, 0.2], [0.3, 1.0]])
    beta = 4.0
    l, r = x[:, 0] - 0.5, x[:, 1]

    def smin(values):
        return -_lse(-np.asarray(values), beta)

    got = smooth_robustness(Once(P0, 1, 3), x, 3, beta=beta)
    np.testing.assert_allclose(got, _lse(l[0:3], beta), rtol=1e-12)
    got = smooth_robustness(Historically(P0, 1, 3), x, 3, beta=beta, sound=True)
    np.testing.assert_allclose(got, smin(l[0:3]), rtol=1e-12)
    got = smooth_robustness(Once(P0), x, 3, beta=beta, sound=True)
    np.testing.assert_allclose(got, _lse(l, beta) - np.log(4) / beta, rtol=1e-12)
    assert float(smooth_robustness(Once(P0, 4, 6), x, 3, beta=beta)) == -np.inf  # empty
    terms = [smin(np.concatenate([[r[k]], l[k:4]])) for k in (1, 2, 3)]
    got = smooth_robustness(Since(P0, P1, 0, 2), x, 3, beta=beta)
    np.testing.assert_allclose(got, _lse(terms, beta), rtol=1e-12)
    strict_terms = [smin(np.concatenate([[r[k]], l[k + 1 : 4]])) for k in (1, 2, 3)]
    got = smooth_robustness(Since(P0, P1, 0, 2), x, 3, beta=beta, until="strict")
    np.testing.assert_allclose(got, _lse(strict_terms, beta), rtol=1e-12)
    # Trigger is the dual: smin over t' of smax(r(t'), l[t'..3]), sound shift log(count).
    sound_terms = [_lse(np.concatenate([[r[k]], l[k:4]]), beta) - np.log(5 - k) / beta
                   for k in (1, 2, 3)]
    got = smooth_robustness(Trigger(P0, P1, 0, 2), x, 3, beta=beta, sound=True)
    np.testing.assert_allclose(got, smin(sound_terms), rtol=1e-12)


@pytest.mark.parametrize("spec", [
    until(P0, P1, 1, 4) & Release(P0, P1, 2, 6), eventually(until(P1, P0, 0, None), 1, 5),
    Since(P0, P1, 1, 4) & Trigger(P0, P1, 2, 6), Once(Since(P1, P0, 0, None), 1, 5)
    | Historically(eventually(P0, 0, 2), 2, 9),
])
def test_value_at_a_time_equals_the_trace_entry(spec):
    x = np.random.default_rng(0).normal(size=(2, 20, 2))
    for sound in (True,):  # the alignment does not depend on the variant
        trace = np.asarray(smooth_robustness_trace(spec, x, beta=3.0, sound=sound))
        for t in (5,):
            got = smooth_robustness(spec, x, t, beta=3.0, sound=sound)
            np.testing.assert_allclose(got, trace[:, t], rtol=1e-10, atol=1e-12)


def test_golden_sliding_trace_equals_direct_window_sums():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(40, 1))
    beta = 2.5
    for width in (1, 3, 5, 8, 13):
        spec = eventually(Predicate((0,), (1.0,), 0.0), 0, width - 1)
        got = np.asarray(smooth_robustness_trace(spec, x, beta=beta))
        want = [_lse(x[i : i + width, 0], beta) for i in range(40 - width + 1)]
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


# ---------------------------------------------------------------------------------------------
# Against the exact kernels on random formulas


@settings(max_examples=examples(7), deadline=None)
@given(
    formula=formulas(max_leaves=8, max_end=5, past=True),
    seed=st.integers(0, 2**31 - 1),
    T=st.integers(1, 24),
    beta=st.sampled_from([2.0, 20.0, 300.0]),
    until_convention=st.sampled_from(["inclusive", "strict"]),
    truncate=st.booleans(),
)
def test_within_bound_and_sound_below_exact(formula, seed, T, beta, until_convention, truncate):
    if not truncate and T < horizon(formula) + 1:
        T = horizon(formula) + 1
    x = np.random.default_rng(seed).normal(size=(2, T, 3))
    kw = dict(until=until_convention, truncate=truncate)
    exact = np.asarray(robustness_trace(formula, x, **kw))
    plain = np.asarray(smooth_robustness_trace(formula, x, beta=beta, **kw))
    sound = np.asarray(smooth_robustness_trace(formula, x, beta=beta, sound=True, **kw))
    bound = smooth_error_bound(formula, beta, T, until=until_convention)
    finite = np.isfinite(exact)
    # Infinite exact values (constants, empty windows) are reproduced exactly.
    np.testing.assert_array_equal(plain[~finite], exact[~finite])
    np.testing.assert_array_equal(sound[~finite], exact[~finite])
    assert np.isfinite(plain[finite]).all() and np.isfinite(sound[finite]).all()
    tol = 1e-9 * (1 + np.abs(exact[finite]))
    assert (np.abs(plain[finite] - exact[finite]) <= bound + tol).all()
    assert (sound[finite] <= exact[finite] + tol).all()
    assert (sound[finite] >= exact[finite] - bound - tol).all()


@settings(max_examples=examples(5), deadline=None)
@given(formula=formulas(max_leaves=6, max_end=3, allow_unbounded=False, past=True),
       seed=st.integers(0, 2**31 - 1))
def test_exact_kernel_agrees_with_reference_at_large_beta(formula, seed):
    T = horizon(formula) + 4
    x = np.random.default_rng(seed).normal(size=(T, 3))
    ref = reference_trace(formula, x)
    got = np.asarray(smooth_robustness_trace(formula, x, beta=1e4))
    bound = smooth_error_bound(formula, 1e4, T)
    finite = np.isfinite(ref)
    np.testing.assert_array_equal(got[~finite], ref[~finite])
    assert (np.abs(got[finite] - ref[finite]) <= bound + 1e-9).all()


@pytest.mark.parametrize("sound", [False, True])
def test_converges_to_exact_as_beta_grows(sound):
    spec = (always(~P0, 0, 3) | until(P0, P1, 1, 6)) & eventually(always(P1, 0, 2), 0, 10)
    x = np.random.default_rng(3).normal(size=(5, 30, 2))
    exact = np.asarray(robustness(spec, x))
    errors = []
    for beta in (1.0, 10.0, 100.0, 1e3, 1e4):
        got = np.asarray(smooth_robustness(spec, x, beta=beta, sound=sound))
        err = np.abs(got - exact).max()
        assert err <= smooth_error_bound(spec, beta, 30) + 1e-12
        errors.append(err)
    assert errors[-1] < 5e-3
    assert errors[-1] < errors[0] / 100


def test_bound_is_reached_up_to_a_small_factor_on_ties():
    # All terms equal: the plain soft max is exactly max + log(k)/beta.
    x = np.ones((10, 1))
    spec = eventually(Predicate((0,), (1.0,), 0.0), 0, 9)
    got = float(smooth_robustness(spec, x, beta=5.0))
    np.testing.assert_allclose(got - 1.0, smooth_error_bound(spec, 5.0, 10), rtol=1e-12)


# ---------------------------------------------------------------------------------------------
# Shapes, dtypes, options


def test_batch_shapes_and_trace_lengths():
    spec = until(P0, P1, 1, 3) & always(P1, 0, 2)
    x = np.random.default_rng(0).normal(size=(2, 3, 12, 2))
    assert smooth_robustness(spec, x, beta=5.0).shape == (2, 3)
    assert smooth_robustness_trace(spec, x, beta=5.0).shape == (2, 3, 12 - horizon(spec))
    assert smooth_robustness_trace(spec, x, beta=5.0, truncate=True).shape == (2, 3, 12)
    np.testing.assert_allclose(
        smooth_robustness(spec, x, 2, beta=5.0),
        smooth_robustness_trace(spec, x, beta=5.0)[..., 2], rtol=1e-12)


def test_float32_stays_float32_and_close_to_float64():
    spec = eventually(always(P0, 0, 4), 0, 20) | until(P1, P0, 0, None)
    x = np.random.default_rng(0).normal(size=(4, 40, 2))
    r64 = smooth_robustness(spec, x, beta=50.0)
    r32 = smooth_robustness(spec, x.astype(np.float32), beta=50.0)
    assert r32.dtype == jnp.float32
    np.testing.assert_allclose(r32, r64, atol=1e-5)


def test_nan_sample_gives_nan():
    x = np.zeros((2, 6, 2))
    x[1, 5, 1] = np.nan  # never read by the formula's windows at t=0
    got = np.asarray(smooth_robustness(eventually(P0, 0, 2), x, beta=3.0))
    assert np.isfinite(got[0]) and np.isnan(got[1])


def test_constants_and_empty_truncated_windows():
    x = np.zeros((5, 2))
    assert float(smooth_robustness(TrueF(), x)) == np.inf
    # The sound shift counts the operands (static), so false still costs log(2)/beta.
    got = float(smooth_robustness(FalseF() | P0, x, beta=10.0, sound=True))
    np.testing.assert_allclose(got, -0.5 - np.log(2) / 10.0, rtol=1e-12)
    assert float(smooth_robustness(FalseF() | P0, x, beta=10.0)) == -0.5
    tail = smooth_robustness_trace(eventually(P0, 2, 3), x, truncate=True)
    assert np.all(np.asarray(tail)[-2:] == -np.inf)
    tail = smooth_robustness_trace(Release(P0, P1, 2, 3), x, truncate=True)
    assert np.all(np.asarray(tail)[-2:] == np.inf)


def test_negation_normal_form_is_used():
    spec = Not(until(P0, P1, 0, 4)) | Not(always(P0, 1, 2))
    x = np.random.default_rng(5).normal(size=(3, 10, 2))
    for sound in (False, True):
        got = np.asarray(smooth_robustness(spec, x, beta=7.0, sound=sound))
        exact = np.asarray(robustness(spec, x))
        assert (np.abs(got - exact) <= smooth_error_bound(spec, 7.0, 10) + 1e-12).all()
        if sound:
            assert (got <= exact + 1e-12).all()


def test_second_call_does_not_compile_again_even_with_a_new_beta():
    spec = always(P0, 0, 3) & eventually(P1, 2, 5) & Until(P0, P1, 0, 2)
    x = np.random.default_rng(0).normal(size=(3, 11, 2))
    smooth_robustness(spec, x, beta=1.0)
    before = smooth._TRACE_COUNTS["smooth_robustness"]
    smooth_robustness(spec, x + 1.0, beta=2.0)
    smooth_robustness(spec, x, beta=jnp.asarray(30.0))
    # Changing only a predicate's numbers keeps the structure, hence the compilation.
    smooth_robustness(always(Predicate((0,), (2.0,), -1.0), 0, 3) & eventually(P1, 2, 5)
                      & Until(P0, P1, 0, 2), x, beta=1.0)
    assert smooth._TRACE_COUNTS["smooth_robustness"] == before


def test_traceable_function_matches_public_one_under_jit_and_vmap():
    spec = eventually(P0, 0, 6) & always(P1 | P0, 0, 8)
    x = np.random.default_rng(2).normal(size=(4, 12, 2))
    fn = smooth_robustness_fn(spec, sound=True)
    with jax.enable_x64(True):  # the traced function runs in the caller's configuration
        batched = jax.jit(jax.vmap(fn, in_axes=(0, None)))(jnp.asarray(x), 9.0)
    assert batched.dtype == np.float64
    np.testing.assert_allclose(batched, smooth_robustness(spec, x, beta=9.0, sound=True),
                               rtol=1e-12)


# ---------------------------------------------------------------------------------------------
# The generic window pieces


def test_associative_sliding_min_equals_exact_sliding():
    x = jnp.asarray(np.random.default_rng(0).normal(size=(3, 40)))
    for width in (1, 2, 4, 5, 7, 16, 33, 40):
        got = sw.associative_sliding(x, width, jnp.minimum, jnp.inf)
        np.testing.assert_array_equal(got, windows.sliding(x, width, "min"))


def test_soft_sliding_is_finite_at_huge_beta_and_wide_windows():
    x = jnp.asarray(np.random.default_rng(0).normal(size=(2, 500)))
    beta = 1e4
    sliding = jax.jit(lambda v, w: sw.lse_sliding(v * beta, w, "max") / beta, static_argnums=1)
    for width in (100, 500):
        out = sliding(x, width)
        assert np.isfinite(np.asarray(out)).all()
        np.testing.assert_allclose(out, windows.sliding(x, width, "max"), atol=1e-3)


# ---------------------------------------------------------------------------------------------
# Errors


def test_errors_are_clear():
    x = np.zeros((4, 2))
    with pytest.raises(ValueError, match="beta must be a positive"):
        smooth_robustness(P0, x, beta=0.0)
    with pytest.raises(ValueError, match="beta must be a positive"):
        smooth_robustness(P0, x, beta=np.inf)
    with pytest.raises(ValueError, match="until must be one of"):
        smooth_robustness(P0, x, until="weak")
    with pytest.raises(SignalError, match="needs at least 7 samples"):
        smooth_robustness(eventually(P0, 0, 6), x)
    with pytest.raises(SignalError, match="needs 3 channels"):
        smooth_robustness(Predicate((2,), (1.0,), 0.0), x)
    with pytest.raises(SignalError, match="at least 2 dimensions"):
        smooth_robustness(P0, np.zeros(4))
    with pytest.raises(ValueError, match="T must be a positive"):
        smooth_error_bound(P0, 1.0, 0)
    with pytest.raises(SignalError, match="needs at least 7 samples"):
        smooth_robustness_fn(eventually(P0, 0, 6))(jnp.zeros((4, 2)), 1.0)


def test_bound_values_for_simple_formulas():
    assert smooth_error_bound(P0, 1.0, 5) == 0.0
    np.testing.assert_allclose(smooth_error_bound(P0 & P1, 2.0, 5), np.log(2) / 2)
    np.testing.assert_allclose(smooth_error_bound(always(P0), 1.0, 8), np.log(8))
    np.testing.assert_allclose(smooth_error_bound(Always(Eventually(P0, 0, 3), 2, 5), 1.0, 20),
                               np.log(4) + np.log(4))


def test_past_operators_have_the_bounds_of_their_future_duals():
    from stljax.kernels.evaluation import build_plan
    from stljax.smooth.bound import rounding_constants
    from stljax.smooth.bound import smooth_error_constant

    pairs = [(Once(P0, 1, 4), eventually(P0, 1, 4)), (Historically(P0), always(P0)),
             (Since(P0, P1, 2, 6), until(P0, P1, 2, 6)), (Trigger(P0, P1, 0, None),
                                                          Release(P0, P1, 0, None))]
    for past, future in pairs:
        for convention in ("inclusive", "strict"):
            assert smooth_error_constant(past, 12, until=convention) == smooth_error_constant(
                future, 12, until=convention) > 0
        plan_past, _ = build_plan(past)
        plan_future, _ = build_plan(future)
        assert rounding_constants(plan_past, 12, True) == rounding_constants(plan_future, 12,
                                                                             True)
