"""Diagnostics: the critical time and predicate really give the reported robustness."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import examples
from helpers import formulas
from helpers import reference_robustness
from helpers import tolerance
from helpers import with_conventions
from hypothesis import HealthCheck
from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st

from stljax.language.formula import Always
from stljax.language.formula import Eventually
from stljax.language.formula import Historically
from stljax.language.formula import Not
from stljax.language.formula import Once
from stljax.language.formula import Predicate
from stljax.language.formula import Release
from stljax.language.formula import Since
from stljax.language.formula import Trigger
from stljax.language.formula import Until
from stljax.language.horizon import horizon
from stljax.verification.diagnostics import critical_predicates
from stljax.verification.pipeline import verify
from stljax.verification.results import Status

UNTIL_CONVENTIONS = ("inclusive", "strict")


def _predicate_value(predicate: Predicate, sample: np.ndarray) -> float:
    return float(
        sum(c * sample[ch] for ch, c in zip(predicate.channels, predicate.coefficients,
                                            strict=True))
        - predicate.bound
    )


def _check_chain(formula, signals, result, t, until, dtype):
    """Every valid trajectory's critical predicate at its critical time gives its robustness."""
    predicates = critical_predicates(formula)
    tol = tolerance(dtype)
    for i in range(len(result)):
        reference = reference_robustness(formula, signals[i], t, until=until)
        rho = result.robustness[i]
        if result.status[i] == Status.INVALID:
            continue
        assert rho == pytest.approx(reference, rel=tol, abs=tol), (str(formula), i)
        k, step = int(result.critical_predicate[i]), int(result.critical_time[i])
        assert 0 <= step < signals.shape[1], (str(formula), i, step)
        if k < 0:  # a constant decided: only +-inf can come from one
            assert np.isinf(rho), (str(formula), i, rho)
            continue
        value = _predicate_value(predicates[k], signals[i, step].astype(np.float64))
        assert value == pytest.approx(rho, rel=tol, abs=tol), (str(formula), i, step, k)


@settings(max_examples=examples(14), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    formula=formulas(n_channels=3, max_leaves=8, max_end=5, past=True),
    extra=st.integers(0, 3),
    t=st.integers(0, 6),
    seed=st.integers(0, 2**32 - 1),
    until=st.sampled_from(UNTIL_CONVENTIONS),
    dtype=st.sampled_from([np.float64, np.float32]),
    ties=st.booleans(),
)
def test_critical_time_and_predicate_give_the_value(formula, extra, t, seed, until, dtype, ties):
    rng = np.random.default_rng(seed)
    length = t + horizon(formula) + 1 + extra
    signals = rng.normal(size=(6, length, 3))
    if ties:  # few distinct values: many ties between operands and time steps
        signals = np.round(signals)
    signals = signals.astype(dtype)
    result = verify(formula, signals, t=t, until=until)
    _check_chain(formula, signals, result, t, until, dtype)


@pytest.mark.parametrize("until", UNTIL_CONVENTIONS)
@pytest.mark.parametrize(
    "formula",
    [
        Until(Predicate((0,), (1.0,), 0.0), Predicate((1,), (1.0,), 0.5), 1, 4),
        Release(Predicate((0,), (1.0,), 0.0), Predicate((1,), (1.0,), 0.5), 0, 3),
        Not(Until(Predicate((0,), (1.0,), 0.0), Predicate((1,), (-1.0,), 0.5), 0, None)),
        Always(Eventually(Predicate((0, 1), (1.0, -2.0), 0.1), 0, 2), 1, 3),
    ],
    ids=["until", "release", "not-until-unbounded", "nested"],
)
def test_binary_and_nested_operators(formula, until):
    rng = np.random.default_rng(11)
    signals = rng.normal(size=(40, horizon(formula) + 4, 2))
    result = verify(formula, signals, until=until)
    _check_chain(formula, signals, result, 0, until, np.float64)


P0, P1 = Predicate((0,), (1.0,), 0.0), Predicate((1,), (1.0,), 0.5)


@pytest.mark.parametrize(
    ("formula", "until"),
    with_conventions([
        Since(P0, P1, 1, 4),
        Trigger(P0, P1, 0, 3),
        Not(Since(P0, Predicate((1,), (-1.0,), 0.5), 0, None)),
        Always(Since(P0, P1, 0, 2), 1, 3),  # a past window at a time per trajectory
        Eventually(Trigger(P0, P1, 2, None), 0, 3),
        Historically(Once(Predicate((0, 1), (1.0, -2.0), 0.1), 0, 2), 1, 3),
        Once(P0 & P1, 3, 9),  # empty windows before time 3
        Always(Once(Eventually(P0, 0, 1), 2, 4) | Historically(P1, 6, None), 0, 4),
    ]),
    ids=str,
)
@pytest.mark.parametrize("t", [2, 7])
def test_past_operators(formula, until, t):
    rng = np.random.default_rng(12)
    signals = np.round(rng.normal(size=(40, t + horizon(formula) + 3, 2)), 1)  # ties
    result = verify(formula, signals, t=t, until=until)
    _check_chain(formula, signals, result, t, until, np.float64)


def test_critical_function_matches_verify():
    from stljax.verification.diagnostics import critical

    formula = Always(Eventually(Predicate((0, 1), (1.0, -2.0), 0.1), 0, 2), 1, None)
    signals = np.random.default_rng(3).normal(size=(9, 8, 2))
    found = critical(formula, signals, t=1, until="strict")
    result = verify(formula, signals, t=1, until="strict")
    np.testing.assert_array_equal(np.asarray(found.robustness), result.robustness)
    np.testing.assert_array_equal(np.asarray(found.time), result.critical_time)
    np.testing.assert_array_equal(np.asarray(found.predicate), result.critical_predicate)


def test_critical_function_rejects_bad_signals():
    from stljax.errors import SignalError
    from stljax.verification.diagnostics import critical

    formula = Eventually(Predicate((1,), (1.0,), 0.0), 0, 3)
    with pytest.raises(SignalError, match=r"shape \(B, T, n\) with n >= 2"):
        critical(formula, np.zeros((2, 5, 1)))
    with pytest.raises(SignalError, match="needs 5 samples"):
        critical(formula, np.zeros((2, 4, 2)), t=1)
    with pytest.raises(ValueError, match="until must be one of"):
        critical(formula, np.zeros((2, 5, 2)), until="weak")


@pytest.mark.parametrize("until", UNTIL_CONVENTIONS)
def test_window_whose_extreme_is_the_identity_is_not_left(until):
    # (false U[1,inf] p): every value in the window is -inf, like the masked times before it;
    # the chain must stay in the window and end at the constant, not at p before the window.
    from stljax.language.formula import FalseF
    from stljax.language.formula import TrueF

    formula = Until(Not(Not(Not(TrueF()))), Predicate((0,), (1.0,), 0.0), 1, None)
    signals = np.random.default_rng(0).normal(size=(6, 3, 1))
    result = verify(formula, signals, until=until)
    assert np.isneginf(result.robustness).all()
    assert (result.critical_predicate == -1).all()
    release = Release(FalseF(), Predicate((0,), (1.0,), 0.0), 1, 2)
    _check_chain(release, signals, verify(release, signals, until=until), 0, until, np.float64)


@pytest.mark.parametrize("length", [5, 128, 129, 200, 500, 1031])
@pytest.mark.parametrize("smallest", [True, False])
def test_two_level_arg_extreme_is_the_first_arg_min(length, smallest):
    import jax.numpy as jnp

    from stljax.verification.diagnostics import _arg_extreme

    rng = np.random.default_rng(length)
    x = np.round(rng.normal(size=(40, length)), 1)  # many ties
    x[3] = np.inf if smallest else -np.inf
    x[4, -1] = -50.0 if smallest else 50.0  # the extreme in the tail
    x[5, :] = 7.0
    expected = np.argmin(x, axis=1) if smallest else np.argmax(x, axis=1)
    np.testing.assert_array_equal(np.asarray(_arg_extreme(jnp.asarray(x), smallest=smallest)),
                                  expected)
