"""Exact JAX kernels on the past-time operators (once, historically, since, trigger): golden
values, random formulas mixing past and future operators against the slow reference, NaN,
dtypes and the compile-once-per-structure cache.

The CPU engines' past-time support is tested with them (test_native.py, test_fused.py).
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
from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st

from stljax.language.formula import Always
from stljax.language.formula import FalseF
from stljax.language.formula import Historically
from stljax.language.formula import Once
from stljax.language.formula import Predicate
from stljax.language.formula import Since
from stljax.language.formula import Trigger
from stljax.language.formula import TrueF
from stljax.language.formula import Until
from stljax.language.formula import always
from stljax.language.formula import eventually
from stljax.language.formula import prev
from stljax.language.horizon import horizon

robustness_module = importlib.import_module("stljax.kernels.robustness")
robustness = functools.partial(robustness_module.robustness, engine="jax")
robustness_trace = functools.partial(robustness_module.robustness_trace, engine="jax")

INF = math.inf


def pred(channel: int = 0, coefficient: float = 1.0, bound: float = 0.0) -> Predicate:
    return Predicate((channel,), (coefficient,), bound)


X = np.array([[1.0], [-2.0], [3.0], [0.0], [2.0]])  # x = 1, -2, 3, 0, 2
P = pred()  # rho = x


# ---------------------------------------------------------------------------------------------
# Golden values, computed by hand from the definitions


GOLDEN = [
    # (formula, non-truncated trace, truncated trace)
    (Once(P, 0, 2), [1.0, 1.0, 3.0, 3.0, 3.0], None),
    (Historically(P, 1, 2), [INF, 1.0, -2.0, -2.0, 0.0], None),
    (Once(P), [1.0, 1.0, 3.0, 3.0, 3.0], None),
    (Historically(P, 1, None), [INF, 1.0, -2.0, -2.0, -2.0], None),
    (Once(P, 2, 2), [-INF, -INF, 1.0, -2.0, 3.0], None),
    (prev(P), [INF, 1.0, -2.0, 3.0, 0.0], None),
    (Historically(P, 0, 0), [1.0, -2.0, 3.0, 0.0, 2.0], None),
    (Once(FalseF(), 0, 3), [-INF] * 5, None),
    (Historically(TrueF(), 1, 3), [INF] * 5, None),
    # a future window above a past one, and back: past operators add no horizon
    (eventually(Once(P, 1, 2), 0, 1), [1.0, 1.0, 3.0, 3.0], [1.0, 1.0, 3.0, 3.0, 3.0]),
    (Once(eventually(P, 0, 1), 0, 2), [1.0, 3.0, 3.0, 3.0], [1.0, 3.0, 3.0, 3.0, 3.0]),
    (Historically(eventually(P, 0, 1), 1, 3), [INF, 1.0, 1.0, 1.0],
     [INF, 1.0, 1.0, 1.0, 2.0]),
]


@pytest.mark.parametrize(("formula", "expected", "truncated", "truncate"), [
    # truncation changes nothing at horizon 0 (the random tests below draw it there too)
    (*case, truncate) for case in GOLDEN
    for truncate in ((False, True) if horizon(case[0]) else (False,))
], ids=str)
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_golden_past_traces(formula, expected, truncated, truncate, dtype):
    if truncate:
        expected = expected if truncated is None else truncated
    got = robustness_trace(formula, X.astype(dtype), truncate=truncate)
    assert got.dtype == dtype  # float64 in float64 with x64 off
    assert isinstance(got, np.ndarray if dtype == np.float64 else jax.Array)
    np.testing.assert_array_equal(np.asarray(got), np.array(expected, dtype=dtype))
    for t in (1, len(expected) - 1):  # single times t > 0 (each t compiles on its own)
        at = robustness(formula, X.astype(dtype), t, truncate=truncate)
        assert at.dtype == dtype and float(at) == expected[t], (t, float(at), expected[t])
    np.testing.assert_array_equal(expected, reference_trace(formula, X, truncate=truncate))


# l = s[0], r = s[1]: l = 1, -3, 2 and r = -5, 4, 0
LR = np.array([[1.0, -5.0], [-3.0, 4.0], [2.0, 0.0]])
L, R = pred(0), pred(1)


@pytest.mark.parametrize(
    ("formula", "inclusive", "strict"),
    [
        # t = 2, t' = 0, 1, 2: min(r, l on [t', 2]) = -5, -3, 0 | on (t', 2]: -5, 2, 0
        (Since(L, R, 0, 2), [-5.0, -3.0, 0.0], [-5.0, 4.0, 2.0]),
        (Since(L, R, 0, None), [-5.0, -3.0, 0.0], [-5.0, 4.0, 2.0]),
        (Since(L, R, 1, 2), [-INF, -5.0, -3.0], [-INF, -5.0, 2.0]),
        (Since(L, R, 0, 0), [-5.0, -3.0, 0.0], [-5.0, 4.0, 0.0]),
        (Since(L, R, 2, None), [-INF, -INF, -5.0], [-INF, -INF, -5.0]),
        # t = 2: max(r, l on [t', 2]) = 2, 4, 2 | on (t', 2]: 2, 4, 0
        (Trigger(L, R, 0, 2), [1.0, 1.0, 2.0], [-5.0, -3.0, 0.0]),
        (Trigger(L, R, 1, None), [INF, 1.0, 2.0], [INF, -3.0, 2.0]),
        (Trigger(L, R, 0, 0), [1.0, 4.0, 2.0], [-5.0, 4.0, 0.0]),
    ],
    ids=str,
)
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_golden_since_and_trigger(formula, inclusive, strict, dtype):
    # horizon 0: truncation changes nothing (the random tests below draw it)
    signal = LR.astype(dtype)
    for convention, expected in [("inclusive", inclusive), ("strict", strict)]:
        got = robustness_trace(formula, signal, until=convention)
        assert got.dtype == dtype
        np.testing.assert_array_equal(np.asarray(got), np.array(expected, dtype=dtype))
        at = robustness(formula, signal, 2, until=convention)
        assert at.dtype == dtype and float(at) == expected[2]
        np.testing.assert_array_equal(expected, reference_trace(formula, LR, until=convention))


def test_trigger_is_the_dual_of_since():
    signal = np.random.default_rng(3).normal(size=(4, 12, 2))
    for convention in UNTIL_CONVENTIONS:
        for window in [(0, 3), (2, 5), (1, None), (0, 0)]:
            lhs = robustness_trace(Trigger(L, R, *window), signal, until=convention)
            rhs = -robustness_trace(Since(~L, ~R, *window), signal, until=convention)
            np.testing.assert_array_equal(np.asarray(lhs), np.asarray(rhs))


# ---------------------------------------------------------------------------------------------
# Random formulas with past and future operators against the slow reference


def _signal(rng, shape, ties):
    x = rng.normal(size=shape)
    return np.round(x) if ties else np.round(x, 2)


@settings(max_examples=examples(20))
@given(
    formula=formulas(n_channels=3, max_leaves=10, max_end=5, past=True),
    extra=st.integers(0, 6),
    seed=st.integers(0, 2**32 - 1),
    until_convention=st.sampled_from(UNTIL_CONVENTIONS),
    truncate=st.booleans(),
    dtype=st.sampled_from([np.float64, np.float32]),
)
def test_past_trace_matches_reference(formula, extra, seed, until_convention, truncate, dtype):
    rng = np.random.default_rng(seed)
    h = horizon(formula)
    length = int(rng.integers(1, h + 8)) if truncate else h + 1 + extra
    signal = _signal(rng, (length, 3), dtype == np.float64 and rng.random() < 0.5)
    signal = signal.astype(dtype)
    got = robustness_trace(formula, signal, until=until_convention, truncate=truncate)
    assert got.dtype == dtype
    expected = reference_trace(formula, signal, until=until_convention, truncate=truncate)
    assert_close(got, expected, dtype)


@settings(max_examples=examples(16))
@given(
    formula=formulas(n_channels=3, max_leaves=10, max_end=5, past=True),
    batch=st.sampled_from([(), (3,), (2, 3)]),
    t=st.integers(0, 9),
    extra=st.integers(0, 3),
    seed=st.integers(0, 2**32 - 1),
    until_convention=st.sampled_from(UNTIL_CONVENTIONS),
    truncate=st.booleans(),
    dtype=st.sampled_from([np.float64, np.float32]),
)
def test_past_robustness_at_t_matches_reference(
    formula, batch, t, extra, seed, until_convention, truncate, dtype
):
    rng = np.random.default_rng(seed)
    h = horizon(formula)
    length = t + 1 + (int(rng.integers(0, h + 2)) if truncate else h + extra)
    signal = _signal(rng, batch + (length, 3), False).astype(dtype)
    got = robustness(formula, signal, t, until=until_convention, truncate=truncate)
    assert got.shape == batch and got.dtype == dtype
    flat = signal.reshape((-1, length, 3))
    expected = [reference_robustness(formula, s, t, until=until_convention, truncate=truncate)
                for s in flat]
    assert_close(np.asarray(got).reshape(-1), expected, dtype)


@settings(max_examples=examples(8))
@given(
    formula=formulas(n_channels=2, max_leaves=8, max_end=4, past=True),
    seed=st.integers(0, 2**32 - 1),
    until_convention=st.sampled_from(UNTIL_CONVENTIONS),
    with_nan=st.booleans(),
)
def test_past_recorded_evaluation_equals_the_stored_one(formula, seed, until_convention,
                                                        with_nan):
    # record=True (diagnostics) evaluates without the lax.cond that stores window operands
    rng = np.random.default_rng(seed)
    length = horizon(formula) + 1 + int(rng.integers(0, 4))
    signal = _signal(rng, (2, length, 2), False)
    if with_nan:
        signal[1, rng.integers(0, length), rng.integers(0, 2)] = np.nan
    plan, preds = robustness_module.build_plan(formula)
    weights, bounds = robustness_module._predicate_arrays(preds, 2, np.dtype(np.float64))
    strict = until_convention == "strict"
    hi = length - 1 - horizon(formula)
    got = np.asarray(robustness_trace(formula, signal, until=until_convention))
    with jax.enable_x64(True):
        recorded, record = robustness_module._evaluate(
            plan, jnp.asarray(signal), jnp.asarray(weights), jnp.asarray(bounds), 0, hi,
            strict=strict, truncate=False, record=True,
        )
        recorded = np.asarray(recorded)
    np.testing.assert_allclose(recorded, got, rtol=1e-12, atol=1e-12)
    t = int(rng.integers(0, hi + 1))
    rho = np.asarray(robustness(formula, signal, t, until=until_convention))
    with jax.enable_x64(True):
        at_t, _ = robustness_module._evaluate(
            plan, jnp.asarray(signal), jnp.asarray(weights), jnp.asarray(bounds), t, t,
            strict=strict, truncate=False, record=True, nan_check=True,
        )
        at_t = np.asarray(at_t)
    np.testing.assert_allclose(at_t[:, 0], rho, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(
    ("formula", "until_convention"),
    [
        (Historically(P, 3, 80), "inclusive"),
        (Once(P, 0, 70), "inclusive"),
        (Since(P, pred(1), 2, 75), "inclusive"),
        (Since(P, pred(1), 2, 75), "strict"),
        (Trigger(pred(1), P, 0, 66), "strict"),
        (Once(Historically(P, 0, 65) | pred(1), 5, 70), "inclusive"),
        (Since(P, pred(1), 1, None), "strict"),
    ],
    ids=str,
)
def test_wide_past_windows_match_reference(formula, until_convention):
    # windows wider than DOUBLING_MAX_WIDTH (64) take the block (van Herk) paths
    rng = np.random.default_rng(len(str(formula)))
    signal = _signal(rng, (2, 100, 2), True)
    got = robustness_trace(formula, signal, until=until_convention)
    for trajectory, trace in zip(signal, np.asarray(got), strict=True):
        assert_close(trace, reference_trace(formula, trajectory, until=until_convention),
                     np.float64)
    at = robustness(formula, signal, 90, until=until_convention)
    assert_close(at, np.asarray(got)[:, 90], np.float64)


# ---------------------------------------------------------------------------------------------
# NaN


def test_nan_anywhere_gives_nan_past_robustness():
    spec = Once(P, 1, 2)  # at t = 4 reads x at t = 2, 3 only
    signals = np.zeros((5, 8, 3))
    signals[..., 0] = np.arange(8)
    signals[0, 2, 0] = np.nan  # read by the formula
    signals[1, 0, 0] = np.nan  # before the window
    signals[2, 7, 0] = np.nan  # after the evaluation time
    signals[3, 3, 2] = np.nan  # a channel the formula never reads, inside the window
    got = np.asarray(robustness(spec, signals, 4))
    np.testing.assert_array_equal(np.isnan(got), [True, True, True, True, False])
    assert got[4] == 3.0
    # in the trace: exactly the times whose window holds the NaN sample
    trace = np.asarray(robustness_trace(spec, signals[0]))
    np.testing.assert_array_equal(np.isnan(trace), [False, False, False, True, True] + [False] * 3)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize(
    "spec",
    [
        # strict: a window [0, 0] never reads the left operand, which must not count as read
        always(Until(P, TrueF(), 0, 0), 0, 3),
        Historically(Since(P, TrueF(), 0, 0), 0, 3),
        Once(Trigger(P, FalseF(), 0, 0), 0, 3),
        # a time t < a reads nothing (not the left operand either)
        Since(P, TrueF(), 5, 6),
    ],
    ids=str,
)
def test_nan_in_an_unread_operand_still_gives_nan(spec, dtype):
    signal = np.zeros((6, 2), dtype)
    signal[1, 1] = np.nan  # p reads channel 0 only
    for convention in UNTIL_CONVENTIONS:
        t = 0 if isinstance(spec, Always) else 4
        assert np.isnan(float(robustness(spec, signal, t, until=convention))), convention
        clean = float(robustness(spec, np.nan_to_num(signal), t, until=convention))
        assert clean == reference_robustness(spec, np.nan_to_num(signal), t, until=convention)


@settings(max_examples=examples(14))
@given(
    formula=formulas(n_channels=2, max_leaves=8, max_end=4, constants=False, past=True),
    seed=st.integers(0, 2**32 - 1),
    until_convention=st.sampled_from(UNTIL_CONVENTIONS),
    truncate=st.booleans(),
)
def test_nan_in_past_trace_wherever_the_reference_reads_it(formula, seed, until_convention,
                                                           truncate):
    rng = np.random.default_rng(seed)
    length = horizon(formula) + 1 + int(rng.integers(0, 5))
    signal = rng.normal(size=(length, 2))
    signal[rng.integers(0, length), rng.integers(0, 2)] = np.nan
    got = np.asarray(robustness_trace(formula, signal, until=until_convention, truncate=truncate))
    expected = reference_trace(formula, signal, until=until_convention, truncate=truncate)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(expected))
    keep = ~np.isnan(got)
    assert_close(got[keep], expected[keep], np.float64)
    t = int(rng.integers(0, got.shape[0]))
    assert np.isnan(float(robustness(formula, signal, t, until=until_convention,
                                     truncate=truncate)))


# ---------------------------------------------------------------------------------------------
# Compile once per structure


def _past_spec(bound: float, a: int, b: int):
    return Since(pred(0, 1.0, bound), Once(pred(1, -1.0, bound), a, b), 1, b + 2) & Historically(
        pred(0, 2.0, -bound) | pred(1), 0, None)


def test_second_call_with_the_same_past_structure_does_not_retrace():
    rng = np.random.default_rng(1)
    signal = rng.normal(size=(7, 30, 2))
    counts = robustness_module._TRACE_COUNTS
    robustness(_past_spec(0.1, 2, 5), signal, 12)
    robustness_trace(_past_spec(0.1, 2, 5), signal)
    before = dict(counts)
    for bound in (0.1, -0.3):  # same structure, other numbers
        spec = _past_spec(bound, 2, 5)
        got = np.asarray(robustness(spec, signal + bound, 12))
        expected = [reference_robustness(spec, s, 12) for s in signal + bound]
        assert_close(got, expected, np.float64)
        assert_close(robustness_trace(spec, signal + bound)[:, 12], expected, np.float64)
    assert dict(counts) == before
    robustness(_past_spec(0.1, 2, 6), signal, 12)  # another window: a new structure
    assert counts["robustness"] == before["robustness"] + 1
