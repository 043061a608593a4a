"""Shared test helpers: random formula strategies, the tolerance policy, the slow reference.

Every kernel test compares against the slow reference written straight from the definitions
(see `reference_robustness` below) on formulas drawn from `formulas()`.
"""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from stljax.formula import Always
from stljax.formula import And
from stljax.formula import Eventually
from stljax.formula import FalseF
from stljax.formula import Formula
from stljax.formula import Implies
from stljax.formula import Not
from stljax.formula import Or
from stljax.formula import Predicate
from stljax.formula import Release
from stljax.formula import TrueF
from stljax.formula import Until

# Tolerance policy: absolute+relative, by dtype.
TOLERANCE = {np.dtype("float64"): 1e-9, np.dtype("float32"): 1e-5}


def tolerance(dtype: np.dtype | type) -> float:
    return TOLERANCE[np.dtype(dtype)]


_coefficient = st.sampled_from([1.0, -1.0, 2.0, -0.5, 0.25, 3.0])
_bound = st.floats(min_value=-2.0, max_value=2.0, allow_nan=False, width=32).map(float)


@st.composite
def predicates_strategy(draw: st.DrawFn, n_channels: int = 3) -> Predicate:
    k = draw(st.integers(min_value=1, max_value=min(2, n_channels)))
    channels = draw(
        st.lists(st.integers(0, n_channels - 1), min_size=k, max_size=k, unique=True)
    )
    coefficients = [draw(_coefficient) for _ in channels]
    return Predicate(tuple(channels), tuple(coefficients), draw(_bound))


@st.composite
def intervals(draw: st.DrawFn, max_end: int = 6, allow_unbounded: bool = True):
    start = draw(st.integers(0, max_end))
    if allow_unbounded and draw(st.integers(0, 7)) == 0:
        return start, None
    end = draw(st.integers(start, max_end))  # zero-width windows when end == start
    return start, end


def formulas(
    n_channels: int = 3,
    max_leaves: int = 12,
    max_end: int = 6,
    allow_unbounded: bool = True,
    constants: bool = True,
) -> st.SearchStrategy[Formula]:
    """Random formulas over every operator (nesting depth typically >= 4)."""
    leaves = predicates_strategy(n_channels)
    if constants:
        leaves = st.one_of(leaves, leaves, leaves, leaves, st.just(TrueF()), st.just(FalseF()))

    def extend(children: st.SearchStrategy[Formula]) -> st.SearchStrategy[Formula]:
        interval = intervals(max_end=max_end, allow_unbounded=allow_unbounded)
        pair = st.tuples(children, children)
        return st.one_of(
            children.map(Not),
            st.lists(children, min_size=2, max_size=3).map(lambda ops: And(tuple(ops))),
            st.lists(children, min_size=2, max_size=3).map(lambda ops: Or(tuple(ops))),
            pair.map(lambda p: Implies(*p)),
            st.tuples(children, interval).map(lambda c: Always(c[0], *c[1])),
            st.tuples(children, interval).map(lambda c: Eventually(c[0], *c[1])),
            st.tuples(pair, interval).map(lambda c: Until(*c[0], *c[1])),
            st.tuples(pair, interval).map(lambda c: Release(*c[0], *c[1])),
        )

    return st.recursive(leaves, extend, max_leaves=max_leaves)
