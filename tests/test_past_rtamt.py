"""Our past-time semantics against rtamt's, the peer whose spellings they follow: random
past-time formulas printed by `stljax.to_string`, parsed by rtamt as written, monitored online
sample by sample; our monitor and offline trace (``until="strict"``, rtamt's since) agree with
it exactly on finite signals (rtamt's min/max do not propagate NaN)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from helpers import examples
from hypothesis import assume
from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st

import stljax
from stljax.language.formula import And
from stljax.language.formula import Formula
from stljax.language.formula import Historically
from stljax.language.formula import Implies
from stljax.language.formula import Not
from stljax.language.formula import Once
from stljax.language.formula import Or
from stljax.language.formula import Predicate
from stljax.language.formula import Since
from stljax.language.formula import walk
from stljax.monitoring import Monitor

with warnings.catch_warnings():
    warnings.simplefilter("ignore", DeprecationWarning)  # antlr 4.7's typing.io
    rtamt = pytest.importorskip("rtamt")

SIGNALS = ["x", "y"]


@st.composite
def _window(draw):
    if draw(st.integers(0, 5)) == 0:
        return 0, None  # rtamt writes an unbounded past window without interval only
    start = draw(st.integers(0, 4))
    return start, draw(st.integers(start, 6))


def _past_formulas() -> st.SearchStrategy[Formula]:
    leaves = st.builds(
        lambda ch, c, b: Predicate((ch,), (c,), b),
        st.integers(0, 1), st.sampled_from([1.0, -1.0, 2.0, 0.5]),
        st.sampled_from([0.0, 0.5, -0.5, 1.0]),
    )

    def extend(children):
        pair = st.tuples(children, children)
        return st.one_of(
            children.map(Not),
            pair.map(lambda p: And(p)),
            pair.map(lambda p: Or(p)),
            pair.map(lambda p: Implies(*p)),
            st.tuples(children, _window()).map(lambda c: Once(c[0], *c[1])),
            st.tuples(children, _window()).map(lambda c: Historically(c[0], *c[1])),
            st.tuples(pair, _window()).map(lambda c: Since(*c[0], *c[1])),
            children.map(stljax.prev),
        )

    return st.recursive(leaves, extend, max_leaves=6)


def _rtamt_values(text: str, signal: np.ndarray) -> np.ndarray:
    spec = rtamt.StlDiscreteTimeSpecification()
    for name in SIGNALS:
        spec.declare_var(name, "float")
    spec.spec = text
    spec.parse()
    return np.array([spec.update(i, [("x", float(x)), ("y", float(y))])
                     for i, (x, y) in enumerate(signal)])


@settings(max_examples=examples(60), deadline=None)
@given(_past_formulas(), st.integers(0, 2**32 - 1))
def test_rtamt_agrees_with_our_past_time_semantics(phi, seed):
    # rtamt shares a sub-formula written twice and then updates its state twice a step
    subformulas = [stljax.to_string(node, SIGNALS) for node in walk(phi) if node.children]
    assume(len(set(subformulas)) == len(subformulas))
    text = stljax.to_string(phi, SIGNALS)
    signal = np.round(np.random.default_rng(seed).normal(size=(14, 2)), 1)
    theirs = _rtamt_values(text, signal)
    monitor = Monitor(text, signals=SIGNALS, until="strict")
    ours = np.concatenate([monitor.update(signal).robustness, monitor.finish().robustness])
    np.testing.assert_array_equal(ours, theirs)
    offline = stljax.robustness_trace(stljax.parse(text, signals=SIGNALS),
                                      signal, until="strict")
    np.testing.assert_array_equal(np.asarray(offline), theirs)


def test_the_empty_window_and_prev_conventions_are_rtamt_s():
    signal = np.array([[1.0, -1.0], [2.0, 3.0], [-3.0, 3.0]])
    for text in ["once[1,2](x >= 0)", "historically[1,2](x >= 0)", "prev(x >= 0)",
                 "(x >= 0) since[1,2] (y >= 0)"]:
        monitor = Monitor(text, signals=SIGNALS, until="strict")
        np.testing.assert_array_equal(monitor.update(signal).robustness,
                                      _rtamt_values(text, signal))
