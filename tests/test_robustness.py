"""Exact robustness kernels: golden values, random formulas against the slow reference, NaN,
errors, dtypes and the compile-once-per-structure cache.

Every test runs once per engine (`ENGINES` but "auto"): the module fixture `engine` rebinds
`robustness` and `robustness_trace` here to the chosen engine.
"""

from __future__ import annotations

import functools
import importlib
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import UNTIL_CONVENTIONS
from helpers import assert_close
from helpers import examples
from helpers import formulas
from helpers import reference_robustness
from helpers import reference_trace
from hypothesis import HealthCheck
from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st

from stljax.errors import SignalError
from stljax.kernels.robustness import robustness
from stljax.kernels.robustness import robustness_trace
from stljax.language.formula import FalseF
from stljax.language.formula import Implies
from stljax.language.formula import Not
from stljax.language.formula import Predicate
from stljax.language.formula import Release
from stljax.language.formula import TrueF
from stljax.language.formula import always
from stljax.language.formula import eventually
from stljax.language.formula import until
from stljax.language.horizon import horizon
from stljax.language.regions import Polytope

# The package exports the function `robustness` under the module's name, so fetch the module.
robustness_module = importlib.import_module("stljax.kernels.robustness")

INF = math.inf


@pytest.fixture(scope="module", params=["jax", "native", "fused"], autouse=True)
def engine(request):
    """Run the module's tests with ``engine=request.param`` (module scope: hypothesis)."""
    names = {"robustness": robustness_module.robustness,
             "robustness_trace": robustness_module.robustness_trace}
    for name, fn in names.items():
        globals()[name] = functools.partial(fn, engine=request.param)
    yield request.param
    globals().update(names)


def pred(channel: int = 0, coefficient: float = 1.0, bound: float = 0.0) -> Predicate:
    """``coefficient * s[channel] >= bound``, robustness ``coefficient * s[channel] - bound``."""
    return Predicate((channel,), (coefficient,), bound)


X = np.array([[1.0], [-2.0], [3.0], [0.0], [2.0]])  # x = 1, -2, 3, 0, 2
P = pred()  # rho = x


# ---------------------------------------------------------------------------------------------
# Golden values, computed by hand from the definitions


@pytest.mark.parametrize(
    ("formula", "expected"),
    [
        (always(P, 0, 2), [-2.0, -2.0, 0.0]),
        (eventually(P, 1, 3), [3.0, 3.0]),
        (always(P), [-2.0, -2.0, 0.0, 0.0, 2.0]),
        (eventually(P), [3.0, 3.0, 3.0, 2.0, 2.0]),
        (always(P, 2, 2), [3.0, 0.0, 2.0]),
        (always(eventually(P, 0, 1), 0, 1), [1.0, 3.0, 2.0]),  # F[0,1]: 1, 3, 3, 2
        (always(eventually(P, 0, 1)), [1.0, 2.0, 2.0, 2.0]),  # unbounded G ends at t = 3
        (Implies(P, pred(bound=1.0)), [0.0, 2.0, 2.0, 0.0, 1.0]),  # max(-x, x - 1)
        (Not(eventually(P, 0, 1)), [-1.0, -3.0, -3.0, -2.0]),
        (always(TrueF(), 0, 3), [INF, INF]),
        (eventually(FalseF(), 0, 3), [-INF, -INF]),
        (P | FalseF(), [1.0, -2.0, 3.0, 0.0, 2.0]),
        (P & TrueF(), [1.0, -2.0, 3.0, 0.0, 2.0]),
    ],
    ids=str,
)
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_golden_traces(formula, expected, dtype):
    got = robustness_trace(formula, X.astype(dtype))
    assert got.dtype == dtype
    np.testing.assert_array_equal(np.asarray(got), np.array(expected, dtype=dtype))
    assert float(robustness(formula, X.astype(dtype))) == expected[0]


@pytest.mark.parametrize(
    ("formula", "expected"),
    [
        (eventually(P, 1, 3), [3.0, 3.0, 2.0, 2.0, -INF]),
        (always(P, 2, 3), [0.0, 0.0, 2.0, INF, INF]),
        (always(P, 1, None), [-2.0, 0.0, 0.0, 2.0, INF]),
        (until(TrueF(), P, 3, 4), [2.0, 2.0, -INF, -INF, -INF]),  # F[3,4] via until
        (Release(FalseF(), P, 3, 4), [0.0, 2.0, INF, INF, INF]),  # G[3,4] via release
    ],
    ids=str,
)
def test_golden_truncated_traces(formula, expected):
    got = robustness_trace(formula, X, truncate=True)
    np.testing.assert_array_equal(np.asarray(got), expected)
    for t, value in enumerate(expected):
        assert float(robustness(formula, X, t, truncate=True)) == value


# l = s[0], r = s[1] on two steps: inclusive needs l at t' too, strict only before t'.
LR = np.array([[1.0, -5.0], [-3.0, 4.0]])
L, R = pred(0), pred(1)


@pytest.mark.parametrize(
    ("formula", "inclusive", "strict"),
    [
        # t'=0: min(r0, l0) = -5 | r0 = -5;  t'=1: min(r1, l0, l1) = -3 | min(r1, l0) = 1
        (until(L, R, 0, 1), -3.0, 1.0),
        # t'=0: max(r0, l0) = 1 | r0 = -5;  t'=1: max(r1, l0, l1) = 4 | max(r1, l0) = 4
        (Release(L, R, 0, 1), 1.0, -5.0),
        (until(L, R, 1, 1), -3.0, 1.0),
        (until(L, R, 0, None), -3.0, 1.0),
        (until(L, R, 0, 0), -5.0, -5.0),
    ],
    ids=str,
)
def test_the_two_until_conventions(formula, inclusive, strict):
    assert float(robustness(formula, LR)) == inclusive
    assert float(robustness(formula, LR, until="inclusive")) == inclusive
    assert float(robustness(formula, LR, until="strict")) == strict
    assert float(robustness_trace(formula, LR, until="strict")[0]) == strict


def test_release_is_the_dual_of_until():
    signal = np.random.default_rng(3).normal(size=(4, 12, 2))
    for convention in UNTIL_CONVENTIONS:
        for window in [(0, 3), (2, 5), (1, None)]:
            lhs = robustness_trace(Release(L, R, *window), signal, until=convention)
            rhs = -robustness_trace(until(~L, ~R, *window), signal, until=convention)
            np.testing.assert_array_equal(np.asarray(lhs), np.asarray(rhs))


def test_navigation_spec_by_hand():
    # The paper's G(!(in obstacle)) & F[a,b](in goal), on a 5-step path in the plane.
    obstacle = Polytope.from_box([0.0, 0.0], [1.0, 1.0], name="obstacle")
    goal = Polytope.from_box([3.0, 0.0], [4.0, 1.0], name="goal")
    spec = always(obstacle.outside((0, 1))) & eventually(goal.inside((0, 1)), 2, 3)
    path = np.array([[-1.0, 0.5], [0.5, 2.0], [2.0, 0.5], [3.5, 0.5], [3.8, 0.2]])
    # distance outside the obstacle: 1, 1, 1, 2.5, 2.8 -> G = 1
    # depth inside the goal at t = 2, 3: -1, 0.5 -> F = 0.5
    assert float(robustness(spec, path)) == pytest.approx(0.5)
    path[3] = [3.5, 0.1]  # goal depth at t = 3 becomes min(.5, .5, .9, .1) = 0.1
    assert float(robustness(spec, path)) == pytest.approx(0.1)
    path[1] = [0.5, 0.9]  # now inside the obstacle by 0.1 at t = 1
    assert float(robustness(spec, path)) == pytest.approx(-0.1)


# ---------------------------------------------------------------------------------------------
# Random formulas against the slow reference


def _signal(rng, shape, ties):
    x = rng.normal(size=shape)
    return np.round(x) if ties else np.round(x, 2)


@settings(max_examples=examples(30), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    formula=formulas(n_channels=3, max_leaves=10, max_end=5),
    extra=st.integers(0, 4),
    seed=st.integers(0, 2**32 - 1),
    until_convention=st.sampled_from(UNTIL_CONVENTIONS),
    truncate=st.booleans(),
    ties=st.booleans(),
)
def test_trace_matches_reference_float64(formula, extra, seed, until_convention, truncate, ties):
    rng = np.random.default_rng(seed)
    h = horizon(formula)
    length = int(rng.integers(1, h + 3)) if truncate else h + 1 + extra
    signal = _signal(rng, (length, 3), ties)
    got = robustness_trace(formula, signal, until=until_convention, truncate=truncate)
    expected = reference_trace(formula, signal, until=until_convention, truncate=truncate)
    assert_close(got, expected, np.float64)


@settings(max_examples=examples(18), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    formula=formulas(n_channels=3, max_leaves=10, max_end=5),
    extra=st.integers(0, 3),
    seed=st.integers(0, 2**32 - 1),
    until_convention=st.sampled_from(UNTIL_CONVENTIONS),
    truncate=st.booleans(),
)
def test_trace_matches_reference_float32(formula, extra, seed, until_convention, truncate):
    rng = np.random.default_rng(seed)
    h = horizon(formula)
    length = int(rng.integers(1, h + 3)) if truncate else h + 1 + extra
    signal = _signal(rng, (length, 3), False).astype(np.float32)
    got = robustness_trace(formula, signal, until=until_convention, truncate=truncate)
    assert got.dtype == np.float32
    expected = reference_trace(formula, signal, until=until_convention, truncate=truncate)
    assert_close(got, expected, np.float32)


@settings(max_examples=examples(20), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    formula=formulas(n_channels=3, max_leaves=10, max_end=5),
    batch=st.sampled_from([(), (3,), (2, 3)]),
    t=st.integers(0, 3),
    extra=st.integers(0, 3),
    seed=st.integers(0, 2**32 - 1),
    until_convention=st.sampled_from(UNTIL_CONVENTIONS),
    truncate=st.booleans(),
    dtype=st.sampled_from([np.float64, np.float32]),
)
def test_robustness_at_t_matches_reference(
    formula, batch, t, extra, seed, until_convention, truncate, dtype
):
    rng = np.random.default_rng(seed)
    h = horizon(formula)
    length = t + 1 + (int(rng.integers(0, h + 2)) if truncate else h + extra)
    signal = _signal(rng, batch + (length, 3), False).astype(dtype)
    got = robustness(formula, signal, t, until=until_convention, truncate=truncate)
    assert got.shape == batch
    assert got.dtype == dtype
    flat = signal.reshape((-1, length, 3))
    expected = [
        reference_robustness(formula, s, t, until=until_convention, truncate=truncate)
        for s in flat
    ]
    assert_close(np.asarray(got).reshape(-1), expected, dtype)


@settings(max_examples=examples(6), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    formula=formulas(n_channels=2, max_leaves=8, max_end=4),
    seed=st.integers(0, 2**32 - 1),
    until_convention=st.sampled_from(UNTIL_CONVENTIONS),
    with_nan=st.booleans(),
)
def test_recorded_evaluation_equals_the_stored_one(formula, seed, until_convention, with_nan):
    # record=True (diagnostics) evaluates without the lax.cond that stores window operands
    # (here eagerly, op by op: predicates may round differently from the fused kernel)
    rng = np.random.default_rng(seed)
    length = horizon(formula) + 1 + int(rng.integers(0, 3))
    signal = _signal(rng, (2, length, 2), False)
    if with_nan:
        signal[1, rng.integers(0, length), rng.integers(0, 2)] = np.nan
    plan, preds = robustness_module.build_plan(formula)
    weights, bounds = robustness_module._predicate_arrays(preds, 2, np.dtype(np.float64))
    strict = until_convention == "strict"
    hi = length - 1 - horizon(formula)
    got = np.asarray(robustness_trace(formula, signal, until=until_convention))
    with jax.enable_x64(True):  # the internal evaluator in float64, as `robustness` runs it
        recorded, record = robustness_module._evaluate(
            plan, jnp.asarray(signal), jnp.asarray(weights), jnp.asarray(bounds), 0, hi,
            strict=strict, truncate=False, record=True,
        )
        assert record[()][1] is recorded
        recorded = np.asarray(recorded)
    np.testing.assert_allclose(recorded, got, rtol=1e-12, atol=1e-12)
    rho = np.asarray(robustness(formula, signal, until=until_convention))
    with jax.enable_x64(True):
        at_0, _ = robustness_module._evaluate(
            plan, jnp.asarray(signal), jnp.asarray(weights), jnp.asarray(bounds), 0, 0,
            strict=strict, truncate=False, record=True, nan_check=True,
        )
        at_0 = np.asarray(at_0)
    np.testing.assert_allclose(at_0[:, 0], rho, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(
    ("formula", "until_convention"),
    [
        (always(P, 3, 80), "inclusive"),
        (until(P, pred(1), 2, 75), "inclusive"),
        (until(P, pred(1), 2, 75), "strict"),
        (Release(pred(1), P, 0, 66), "strict"),
        (eventually(always(P, 0, 65) | pred(1), 5, 70), "inclusive"),
    ],
    ids=str,
)
def test_wide_windows_match_reference(formula, until_convention):
    # windows wider than DOUBLING_MAX_WIDTH (64) take the block (van Herk) paths
    rng = np.random.default_rng(len(str(formula)))
    signal = _signal(rng, (2, horizon(formula) + 12, 2), True)
    got = robustness_trace(formula, signal, until=until_convention)
    for trajectory, trace in zip(signal, np.asarray(got), strict=True):
        assert_close(trace, reference_trace(formula, trajectory, until=until_convention),
                     np.float64)


# ---------------------------------------------------------------------------------------------
# NaN and infinities


def test_nan_anywhere_gives_nan_robustness():
    spec = eventually(P, 1, 2)  # reads x at t = 1, 2 only
    clean = np.zeros((6, 8, 3))
    clean[..., 0] = np.arange(8)
    signals = np.repeat(clean[None], 4, axis=0).reshape(4, 6, 8, 3)
    signals[0, 1, 2, 0] = np.nan  # read by the formula
    signals[1, 2, 7, 0] = np.nan  # after the horizon
    signals[2, 3, 0, 2] = np.nan  # a channel the formula never reads
    got = np.asarray(robustness(spec, signals))
    assert np.isnan(got[0, 1]) and np.isnan(got[1, 2]) and np.isnan(got[2, 3])
    assert np.isnan(got).sum() == 3
    assert (got[3] == 2.0).all()


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_nan_under_a_dominated_operand_is_not_hidden(dtype):
    big = pred(0, 1.0, -100.0)  # x + 100: dominates every max
    signal = np.zeros((3, 2), dtype)
    signal[1, 1] = np.nan
    for spec in [big | pred(1), eventually(big | pred(1), 0, 2), always(big, 0, 2) | pred(1)]:
        assert np.isnan(float(robustness(spec, signal))), str(spec)
    # in the trace: exactly the times whose evaluation reads the NaN sample
    trace = np.asarray(robustness_trace(eventually(big | pred(1), 0, 1), signal))
    np.testing.assert_array_equal(np.isnan(trace), [True, True])
    trace = np.asarray(robustness_trace(big | pred(1), signal))
    np.testing.assert_array_equal(np.isnan(trace), [False, True, False])


@settings(max_examples=examples(14), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    formula=formulas(n_channels=2, max_leaves=8, max_end=4, constants=False),
    seed=st.integers(0, 2**32 - 1),
    until_convention=st.sampled_from(UNTIL_CONVENTIONS),
    truncate=st.booleans(),
)
def test_nan_in_trace_wherever_the_reference_reads_it(formula, seed, until_convention, truncate):
    rng = np.random.default_rng(seed)
    length = horizon(formula) + 1 + int(rng.integers(0, 4))
    signal = rng.normal(size=(length, 2))
    signal[rng.integers(0, length), rng.integers(0, 2)] = np.nan
    got = np.asarray(robustness_trace(formula, signal, until=until_convention, truncate=truncate))
    expected = reference_trace(formula, signal, until=until_convention, truncate=truncate)
    assert not (np.isnan(expected) & ~np.isnan(got)).any()  # no NaN is lost
    keep = ~np.isnan(got)
    assert_close(got[keep], expected[keep], np.float64)
    assert np.isnan(float(robustness(formula, signal, until=until_convention, truncate=truncate)))


def test_infinite_samples_follow_ieee():
    signal = np.array([[INF, INF], [INF, 1.0], [-INF, 0.0]])
    diff = Predicate((0, 1), (1.0, -1.0), 0.0)  # x - y
    trace = np.asarray(robustness_trace(diff, signal))
    assert np.isnan(trace[0]) and trace[1] == INF and trace[2] == -INF
    assert float(robustness(always(pred(1), 0, 2), signal)) == 0.0
    assert float(robustness(eventually(pred(0), 0, 2), signal)) == INF
    assert float(robustness(always(pred(0), 0, 2), signal)) == -INF
    assert float(robustness(pred(1, 1.0, 0.0), signal)) == INF  # never reads channel 0


# ---------------------------------------------------------------------------------------------
# Dtypes and shapes


def test_integer_and_bool_signals_become_float64():
    ints = np.array([[1], [2], [3]], dtype=np.int32)
    got = robustness_trace(always(P, 0, 1), ints)
    assert got.dtype == np.float64  # whatever JAX's x64 setting (test_robustness_dtype.py)
    np.testing.assert_array_equal(np.asarray(got), [1.0, 2.0])
    assert float(robustness(P, [[True]])) == 1.0
    assert float(robustness(P, [[2], [3]])) == 2.0  # nested lists


def test_extra_channels_are_ignored_and_shapes_kept():
    signal = np.random.default_rng(0).normal(size=(2, 3, 6, 5))
    got = robustness_trace(eventually(pred(2), 0, 2), signal)
    assert got.shape == (2, 3, 4)
    assert robustness(eventually(pred(2), 0, 2), signal, 3).shape == (2, 3)


def test_trace_of_minimal_length_and_empty_batch():
    spec = always(P, 0, 4)
    np.testing.assert_array_equal(np.asarray(robustness_trace(spec, X)), [-2.0])
    assert robustness_trace(spec, np.zeros((0, 5, 1))).shape == (0, 1)
    assert robustness(spec, np.zeros((0, 5, 1))).shape == (0,)


# ---------------------------------------------------------------------------------------------
# Errors


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: robustness(P, np.zeros(5)), r"at least 2 dimensions, got shape \(5,\)"),
        (lambda: robustness_trace(P, 1.0), r"at least 2 dimensions, got shape \(\)"),
        (lambda: robustness(pred(3), np.zeros((4, 2))), r"needs 4 channels, but the signal has 2"),
        (
            lambda: robustness(always(P, 0, 10), np.zeros((5, 1))),
            r"at t=0 needs at least 11 samples \(horizon 10\), but the signal has T=5",
        ),
        (
            lambda: robustness(always(P, 0, 2), np.zeros((5, 1)), 3),
            r"at t=3 needs at least 6 samples",
        ),
        (
            lambda: robustness_trace(always(P, 0, 10), np.zeros((5, 1))),
            r"needs at least 11 samples \(horizon 10\), but the signal has T=5",
        ),
        (lambda: robustness_trace(P, np.zeros((0, 1)), truncate=True), r"at least 1 samples"),
        (lambda: robustness(P, np.zeros((5, 1)), -1), r"t must be >= 0, got -1"),
        (
            lambda: robustness(P, np.zeros((5, 1)), 5, truncate=True),
            r"t must be in \[0, T-1\] = \[0, 4\], got 5",
        ),
        (lambda: robustness(P, np.zeros((5, 1)), 1.5), r"t must be an integer time step, got 1.5"),
        (lambda: robustness(P, np.array([["a"], ["b"]])), r"must hold real numbers, got dtype <U1"),
        (lambda: robustness(P, np.zeros((2, 1), complex)), r"got dtype complex128"),
        (lambda: robustness(P, [[1.0], [1.0, 2.0]]), r"signal is not a numeric array"),
    ],
)
def test_signal_errors(call, match):
    with pytest.raises(SignalError, match=match):
        call()


@pytest.mark.parametrize("entry", [robustness, robustness_trace])
def test_bad_until_convention(entry):
    message = r"until must be one of \('inclusive', 'strict'\), got 'x'"
    with pytest.raises(ValueError, match=message):
        entry(P, np.zeros((2, 1)), until="x")


def test_not_a_formula():
    with pytest.raises(TypeError, match="expected a Formula, got str"):
        robustness("F x", np.zeros((2, 1)))


# ---------------------------------------------------------------------------------------------
# Compile once per structure


def _box_spec(lo: float, hi: float, a: int, b: int):
    box = Polytope.from_box([lo, lo], [hi, hi])
    return always(box.outside((0, 1))) & eventually(box.grow(0.5).inside((0, 1)), a, b)


def test_second_call_with_the_same_structure_does_not_retrace(engine):
    if engine != "jax":
        pytest.skip("JAX traces (the native engine compiles once: test_native.py)")
    signal = np.random.default_rng(1).normal(size=(7, 30, 2))
    counts = robustness_module._TRACE_COUNTS
    spec = _box_spec(-0.2, 0.2, 3, 9)
    robustness(spec, signal)
    robustness_trace(spec, signal)
    before = dict(counts)
    robustness(spec, signal)
    robustness_trace(spec, signal)
    robustness(spec, signal + 1.0)
    assert dict(counts) == before


def test_changing_predicate_numbers_does_not_retrace(engine):
    if engine != "jax":
        pytest.skip("JAX traces (the native engine compiles once: test_native.py)")
    rng = np.random.default_rng(2)
    signal = rng.normal(size=(5, 30, 2))
    counts = robustness_module._TRACE_COUNTS
    robustness(_box_spec(-0.2, 0.2, 3, 9), signal)
    robustness_trace(_box_spec(-0.2, 0.2, 3, 9), signal)
    before = dict(counts)
    for lo, hi in [(-0.5, 0.1), (0.3, 0.9)]:
        spec = _box_spec(lo, hi, 3, 9)  # same structure, other numbers
        got = np.asarray(robustness(spec, signal))
        expected = [reference_robustness(spec, s, 0) for s in signal]
        assert_close(got, expected, np.float64)
        assert_close(robustness_trace(spec, signal)[:, 0], expected, np.float64)
    assert dict(counts) == before
    robustness(_box_spec(-0.2, 0.2, 3, 10), signal)  # another window: a new structure
    assert counts["robustness"] == before["robustness"] + 1
