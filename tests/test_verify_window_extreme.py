"""The one-pass diagnostics (`stljax.verification.diagnostics.critical_at`,
`stljax.kernels.window_extreme`) against
the chain through the kernel's recorded traces: same robustness, time and predicate, ties
included."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import examples
from helpers import formulas
from hypothesis import HealthCheck
from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st

from stljax.kernels.robustness import _evaluate
from stljax.kernels.robustness import _predicate_arrays
from stljax.kernels.robustness import build_plan
from stljax.kernels.robustness import robustness
from stljax.kernels.window_extreme import _block_size
from stljax.kernels.window_extreme import pointwise_critical
from stljax.kernels.window_extreme import pointwise_value
from stljax.kernels.window_extreme import window_extreme
from stljax.language.formula import Always
from stljax.language.formula import And
from stljax.language.formula import Eventually
from stljax.language.formula import Historically
from stljax.language.formula import Implies
from stljax.language.formula import Not
from stljax.language.formula import Once
from stljax.language.formula import Or
from stljax.language.formula import Predicate
from stljax.language.formula import Release
from stljax.language.formula import TrueF
from stljax.language.formula import Until
from stljax.language.horizon import horizon
from stljax.verification.diagnostics import critical_at
from stljax.verification.diagnostics import critical_chain
from stljax.verification.pipeline import verify
from stljax.verification.results import Invalid
from stljax.verification.results import Status

P0 = Predicate((0,), (1.0,), 0.0)  # s[0] >= 0
P1 = Predicate((1,), (1.0,), 0.5)  # s[1] >= 0.5
P01 = Predicate((0, 1), (1.0, -2.0), 0.1)
BOX = And((P0, P1, P01.negated()))


def _inputs(formula, signals):
    plan, preds = build_plan(formula)
    needed = max((p.n_channels for p in preds), default=1)
    weights, bounds = _predicate_arrays(preds, needed, np.dtype(signals.dtype))
    return plan, jnp.asarray(signals), jnp.asarray(weights), jnp.asarray(bounds)


def _one_pass(formula, signals, t, strict):
    plan, x, weights, bounds = _inputs(formula, signals)
    fn = jax.jit(lambda x, w, b: critical_at(plan, x, w, b, t, strict=strict))
    return tuple(np.asarray(a) for a in fn(x, weights, bounds))


def _through_traces(formula, signals, t, strict):
    """The reference: every node's trace recorded, then the chain through them."""
    plan, x, weights, bounds = _inputs(formula, signals)

    def fn(x, w, b):
        root, record = _evaluate(plan, x, w, b, t, t, strict=strict, truncate=False,
                                 record=True)
        time, occurrence = critical_chain(plan, record, t, x.shape[0], strict=strict)
        return root[:, 0], time, occurrence

    return tuple(np.asarray(a) for a in jax.jit(fn)(x, weights, bounds))


def _assert_same(formula, signals, t=0, until="inclusive", *, kernel=True):
    strict = until == "strict"
    rho, time, occurrence = _one_pass(formula, signals, t, strict)
    ref_rho, ref_time, ref_occurrence = _through_traces(formula, signals, t, strict)
    np.testing.assert_array_equal(rho, ref_rho)
    np.testing.assert_array_equal(time, ref_time)
    np.testing.assert_array_equal(occurrence, ref_occurrence)
    if kernel:  # the public kernel too (one more compilation)
        np.testing.assert_array_equal(rho, np.asarray(robustness(formula, signals, t,
                                                                 until=until)))


def _signals(shape, seed, *, ties):
    signals = np.random.default_rng(seed).normal(size=shape)
    signals = np.round(signals) if ties else signals  # few distinct values: many ties
    return signals.astype(np.float32)  # the dtype JAX traces in by default (x64 off)


# Window lengths: short (one level), a divisor near sqrt (no tail), a prime (a tail).
@pytest.mark.parametrize("length", [7, 33, 500, 211])
@pytest.mark.parametrize("ties", [False, True], ids=["distinct", "ties"])
@pytest.mark.parametrize("operator", [Always, Eventually])
def test_window_over_a_pointwise_operand(length, ties, operator):
    formula = operator(Or((BOX, Not(P1))), 0, None)
    _assert_same(formula, _signals((30, length, 2), length, ties=ties))


@pytest.mark.parametrize("length", [7, 211])
@pytest.mark.parametrize("operator", [Once, Historically])
def test_past_window_over_a_pointwise_operand(length, operator):
    signals = _signals((30, length, 2), length, ties=True)
    for window in ((0, None), (2, length // 2)):
        _assert_same(operator(Or((BOX, Not(P1))), *window), signals, t=length - 1)
    _assert_same(operator(BOX, 3, 5), signals, t=2)  # an empty window


@pytest.mark.parametrize(("t", "until"), [(0, "strict"), (3, "inclusive")])
def test_mixed_fast_and_recorded_nodes(t, until):
    # G and F over pointwise operands take the one-pass route; until, release and the nested
    # operator take the recorded traces; the boolean nodes combine both.
    formula = Implies(
        Eventually(P0, 2, 40),
        And((
            Always(Implies(P0, P1), 1, None),
            Until(P0, P1, 0, 6),
            Not(Release(P1, P01, 1, 4)),
            Always(Eventually(P01, 0, 3), 0, 5),
            P01,
        )),
    )
    signals = _signals((40, t + horizon(formula) + 60, 2), 7 + t, ties=True)
    _assert_same(formula, signals, t=t, until=until)


def test_pointwise_root_and_constants():
    signals = _signals((12, 4, 2), 1, ties=True)
    _assert_same(And((P0, Or((P1, TrueF())))), signals, t=2)
    _assert_same(Always(Or((Not(TrueF()), P1)), 1, None), signals)


@settings(max_examples=examples(4), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    formula=formulas(n_channels=3, max_leaves=6, max_end=5, past=True),
    extra=st.integers(0, 40),
    t=st.integers(0, 6),
    seed=st.integers(0, 2**32 - 1),
    until=st.sampled_from(["inclusive", "strict"]),
    ties=st.booleans(),
)
@pytest.mark.slow
def test_random_formulas_match_the_chain_through_traces(formula, extra, t, seed, until, ties):
    signals = _signals((5, t + horizon(formula) + 1 + extra, 3), seed, ties=ties)
    _assert_same(formula, signals, t=t, until=until, kernel=False)


@pytest.mark.parametrize("smallest", [True, False])
@pytest.mark.parametrize("length", [33, 500])
def test_window_extreme_is_the_first_extreme(smallest, length):
    formula = Or((P0, Not(P1)))
    plan, x, weights, bounds = _inputs(formula, _signals((25, length + 5, 2), length, ties=True))
    x = x.at[3, :, 0].set(-jnp.inf if smallest else jnp.inf).at[3, :, 1].set(0.0)  # all equal
    value, time, occurrence = window_extreme(plan, x, weights, bounds, 2, length + 1,
                                             smallest=smallest)
    values = np.asarray(pointwise_value(plan, x, weights, bounds))[:, 2 : length + 2]
    expected = values.min(axis=1) if smallest else values.max(axis=1)
    position = np.argmin(values, axis=1) if smallest else np.argmax(values, axis=1)
    np.testing.assert_array_equal(np.asarray(value), expected)
    np.testing.assert_array_equal(np.asarray(time), position + 2)
    sample = np.asarray(x)[np.arange(25), position + 2]
    _, chosen = pointwise_critical(plan, jnp.asarray(sample), weights, bounds)
    np.testing.assert_array_equal(np.asarray(occurrence), np.asarray(chosen))
    only, none_time, none_occurrence = window_extreme(plan, x, weights, bounds, 2, length + 1,
                                                      smallest=smallest, locate=False)
    np.testing.assert_array_equal(np.asarray(only), expected)
    assert none_time is None and none_occurrence is None


def test_block_size_prefers_a_divisor_near_the_square_root():
    assert _block_size(500) in (20, 25)
    assert 500 % _block_size(500) == 0
    assert _block_size(211) == 15  # a prime: no divisor, a tail
    for length in range(33, 400):
        assert 8 <= _block_size(length) <= length


def test_huge_finite_samples_are_valid_and_bad_samples_are_found():
    # The device flags a trajectory by its sum, which finite samples can overflow: such a
    # trajectory is checked on the host and stays valid.
    spec = Always(P0, 0, None)
    signals = np.full((4, 6, 2), 3e38, dtype=np.float32)
    signals[1, 2, 1] = np.nan
    signals[2, 4, 0] = -np.inf
    signals[3, 5, 1] = -3e38  # sum finite, nothing bad
    result = verify(spec, signals, diagnostics=True)
    assert [Status(s) for s in result.status] == [
        Status.SATISFIED, Status.INVALID, Status.INVALID, Status.SATISFIED,
    ]
    assert [Invalid(i) for i in result.invalid] == [
        Invalid.NONE, Invalid.NAN, Invalid.INF, Invalid.NONE,
    ]
    assert result.invalid_step.tolist() == [-1, 2, 4, -1]
    assert result.invalid_channel.tolist() == [-1, 1, 0, -1]
    np.testing.assert_array_equal(result.robustness[[0, 3]], np.float32(3e38))
    assert result.critical_time.tolist() == [0, -1, -1, 0]
