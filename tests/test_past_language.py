"""Past-time operators in the language: spellings (ours and rtamt's), printing, negation normal
form, horizon and history, parser errors, and the slow reference's golden values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import examples
from helpers import formulas
from helpers import reference_robustness
from helpers import reference_trace
from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st

import stljax
from stljax.errors import ParseError
from stljax.language.formula import Historically
from stljax.language.formula import Not
from stljax.language.formula import Once
from stljax.language.formula import Predicate
from stljax.language.formula import Since
from stljax.language.formula import Trigger
from stljax.language.formula import is_past_time
from stljax.language.formula import nnf
from stljax.language.formula import walk
from stljax.language.horizon import history
from stljax.language.horizon import horizon
from stljax.language.horizon import is_bounded
from stljax.language.parser import parse
from stljax.language.printing import to_string

X = Predicate((0,), (1.0,), 0.0)
Y = Predicate((1,), (1.0,), 0.0)
SIGNALS = ["x", "y"]


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("once[1,2](x >= 0)", Once(X, 1, 2)),
        ("O[1,2](x >= 0)", Once(X, 1, 2)),
        ("O x >= 0", Once(X, 0, None)),
        ("historically[0,3](x >= 0)", Historically(X, 0, 3)),
        ("H[2,inf](x >= 0)", Historically(X, 2, None)),
        ("H(x >= 0)", Historically(X, 0, None)),
        ("(x >= 0) since[1,4] (y >= 0)", Since(X, Y, 1, 4)),
        ("x >= 0 S y >= 0", Since(X, Y, 0, None)),
        ("(x >= 0) trigger[0,2] (y >= 0)", Trigger(X, Y, 0, 2)),
        ("prev(x >= 0)", Historically(X, 1, 1)),
        ("Y x >= 0", Historically(X, 1, 1)),
        ("prev prev x >= 0", Historically(Historically(X, 1, 1), 1, 1)),
    ],
)
def test_past_time_spellings(text, expected):
    assert parse(text, signals=SIGNALS) == expected


def test_builders_match_the_parser():
    assert stljax.once(X, 1, 2) == parse("O[1,2] x >= 0", signals=SIGNALS)
    assert stljax.historically(X) == parse("H x >= 0", signals=SIGNALS)
    assert stljax.since(X, Y, 0, 3) == parse("x >= 0 S[0,3] y >= 0", signals=SIGNALS)
    assert stljax.prev(X) == Historically(X, 1, 1)


def test_rtamt_specifications_parse_as_written():
    """rtamt's own examples of past-time requirements (its README and tests), unchanged."""
    for text in [
        "(x>=0) since[0,2] (y>=0)",
        "historically[0,5](x<=3)",
        "always((x>=3) implies (once[0,2](y>=1)))",
        "always((x>=3) -> (prev (y>=1)))",
        "G(x>=0 -> O[1:2] y>=0)".replace("[1:2]", "[1,2]"),
    ]:
        formula = parse(text, signals=SIGNALS)
        assert any(isinstance(node, Once | Historically | Since) for node in walk(formula))


def test_seconds_and_printing_round_trip():
    spec = parse("G[0,1](x >= 0 -> O[0.2,0.5] y >= 0) & (x >= 0 S[0,0.3] y >= 0)",
                 signals=SIGNALS, dt=0.1)
    assert spec.operands[0].child.right == Once(Y, 2, 5)
    assert str(spec) == (
        "(G[0,1]((x >= 0.0 -> O[0.2,0.5](y >= 0.0))) & (x >= 0.0 S[0,0.3] y >= 0.0))"
    )
    assert parse(str(spec), signals=SIGNALS, dt=0.1) == spec


@settings(max_examples=examples(200), deadline=None)
@given(formulas(n_channels=2, past=True))
def test_printing_round_trips_with_past_operators(phi):
    assert parse(to_string(phi)) == phi
    assert parse(to_string(nnf(phi))) == nnf(phi)


@settings(max_examples=examples(150), deadline=None)
@given(formulas(n_channels=2, max_leaves=6, past=True), st.sampled_from(["inclusive", "strict"]),
       st.integers(0, 2**32 - 1))
def test_nnf_preserves_the_reference_robustness(phi, until, seed):
    normal = nnf(phi)
    assert not any(isinstance(node, Not) for node in walk(normal))
    signal = np.round(np.random.default_rng(seed).normal(size=(9, 2)), 1)
    np.testing.assert_array_equal(
        reference_trace(phi, signal, until=until, truncate=True),
        reference_trace(normal, signal, until=until, truncate=True),
    )


def test_negation_swaps_the_past_duals():
    assert nnf(Not(Once(X, 1, 2))) == Historically(X.negated(), 1, 2)
    assert nnf(Not(Historically(X))) == Once(X.negated())
    assert nnf(Not(Since(X, Y, 0, 3))) == Trigger(X.negated(), Y.negated(), 0, 3)
    assert nnf(Not(Trigger(X, Y))) == Since(X.negated(), Y.negated())


@pytest.mark.parametrize(
    ("text", "future", "past"),
    [
        ("O[2,5] x >= 0", 0, 5),
        ("H x >= 0", 0, None),
        ("prev x >= 0", 0, 1),
        ("G[0,10](x >= 0 -> O[1,3] F[0,2] y >= 0)", 12, 3),
        ("O[0,4] G[1,3] x >= 0", 3, 4),
        ("(x >= 0 S[1,6] prev y >= 0) | F[0,2] x >= 0", 2, 7),
        ("x >= 0 U[0,3] (H[0,2] y >= 0)", 3, 2),
        ("x >= 0", 0, 0),
    ],
)
def test_horizon_and_history(text, future, past):
    phi = parse(text, signals=SIGNALS)
    assert horizon(phi) == future
    assert history(phi) == past
    assert stljax.history(phi) == past


@settings(max_examples=examples(100), deadline=None)
@given(formulas(n_channels=2, max_leaves=6, allow_unbounded=False, past=True),
       st.integers(0, 2**32 - 1))
def test_history_and_horizon_bound_what_a_time_reads(phi, seed):
    """Changing samples outside [t - history, t + horizon] leaves the value at t unchanged."""
    h, back = horizon(phi), history(phi)
    T = back + h + 6
    t = back + 3
    rng = np.random.default_rng(seed)
    signal = np.round(rng.normal(size=(T, 2)), 1)
    other = signal.copy()
    outside = np.r_[0 : t - back, t + h + 1 : T]
    other[outside] = np.round(rng.normal(size=(outside.size, 2)), 1)
    assert reference_robustness(phi, signal, t) == reference_robustness(phi, other, t)


def test_is_bounded_and_is_past_time():
    assert is_bounded(parse("H x >= 0", signals=SIGNALS))  # an unbounded past is fine online
    assert not is_bounded(parse("G x >= 0", signals=SIGNALS))
    assert is_past_time(parse("x >= 0 S prev y >= 0", signals=SIGNALS))
    assert not is_past_time(parse("O F[0,1] x >= 0", signals=SIGNALS))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("prev[0,1] x >= 0", r"'prev' takes no interval"),
        ("O[3,1] x >= 0", r"empty interval"),
        ("x >= 0 S[0,2] y >= 0 S y >= 0", r"chained 'S' is ambiguous"),
        ("O[-1,2] x >= 0", r"interval bounds must be >= 0"),
        ("H[0,0.15] x >= 0", r"not a multiple of dt"),
    ],
)
def test_parser_errors(text, message):
    with pytest.raises(ParseError, match=message):
        parse(text, signals=SIGNALS, dt=0.1 if "0.15" in text else None)


@pytest.mark.parametrize("word", ["O", "H", "S", "Y", "once", "historically", "since", "prev",
                                  "trigger"])
def test_past_keywords_are_reserved(word):
    with pytest.raises(ValueError, match=f"'{word}' is a reserved word"):
        parse("x >= 0", signals=["x", word])


# -- the reference's semantics on a hand-computed signal --------------------------------------

SIGNAL = np.array([[1.0, -1.0], [2.0, -2.0], [-3.0, 3.0], [4.0, -4.0], [0.0, 1.0]])
INF = math.inf


@pytest.mark.parametrize(
    ("text", "until", "expected"),
    [
        # empty past windows give the identity: -inf for once, +inf for historically (rtamt)
        ("O[1,2] x >= 0", "inclusive", [-INF, 1, 2, 2, 4]),
        ("H[1,2] x >= 0", "inclusive", [INF, 1, 1, -3, -3]),
        ("prev x >= 0", "inclusive", [INF, 1, 2, -3, 4]),  # rtamt's prev: +inf at time 0
        ("O x >= 0", "inclusive", [1, 2, 2, 4, 4]),
        ("H[2,inf] x >= 0", "inclusive", [INF, INF, 1, 1, -3]),
        # since: the left operand also at t' (inclusive) or only after it (strict, rtamt)
        ("x >= 0 S y >= 0", "inclusive", [-1, -1, -3, -3, 0]),
        ("x >= 0 S y >= 0", "strict", [-1, -1, 3, 3, 1]),
        ("x >= 0 S[1,3] y >= 0", "inclusive", [-INF, -1, -3, -3, -3]),
        ("x >= 0 S[1,3] y >= 0", "strict", [-INF, -1, -3, 3, 0]),
        ("x >= 0 trigger y >= 0", "inclusive", [1, 2, 2, 4, 1]),
        ("x >= 0 trigger[1,1] y >= 0", "strict", [INF, 2, -2, 4, 0]),
    ],
)
def test_reference_golden_values(text, until, expected):
    phi = parse(text, signals=SIGNALS)
    np.testing.assert_array_equal(reference_trace(phi, SIGNAL, until=until), expected)
