"""Tests of `stljax.horizon`: the paper's eq. (10), with until and unbounded operators."""

from __future__ import annotations

import pytest
from helpers import examples
from helpers import formulas
from hypothesis import given
from hypothesis import settings

from stljax.language.formula import Always
from stljax.language.formula import And
from stljax.language.formula import Eventually
from stljax.language.formula import FalseF
from stljax.language.formula import Formula
from stljax.language.formula import Implies
from stljax.language.formula import Not
from stljax.language.formula import Or
from stljax.language.formula import Predicate
from stljax.language.formula import Release
from stljax.language.formula import TrueF
from stljax.language.formula import Until
from stljax.language.formula import nnf
from stljax.language.horizon import horizon
from stljax.language.horizon import is_bounded
from stljax.language.parser import parse
from stljax.language.regions import Polytope

mu = Predicate((0,), (1.0,), 0.0)
nu = Predicate((1,), (-1.0,), 0.5)


def _offsets(phi: Formula) -> set[int]:
    """Every offset after t that phi's windows reach (bounded formulas), from the semantics.

    Constants count like predicates: ``G[0,3] true`` still needs its window to exist.
    """
    if isinstance(phi, TrueF | FalseF | Predicate):
        return {0}
    if isinstance(phi, Not):
        return _offsets(phi.child)
    if isinstance(phi, And | Or | Implies):
        return set().union(*(_offsets(child) for child in phi.children))
    if isinstance(phi, Always | Eventually):
        return {k + o for k in range(phi.start, phi.end + 1) for o in _offsets(phi.child)}
    if isinstance(phi, Until | Release):
        # rho(t) = max over t' in [t+a, t+b] of min(rho_right(t'), min over t'' in [t, t'] ...).
        right = {k + o for k in range(phi.start, phi.end + 1) for o in _offsets(phi.right)}
        left = {k + o for k in range(0, phi.end + 1) for o in _offsets(phi.left)}
        return right | left
    raise TypeError(type(phi).__name__)


@pytest.mark.parametrize(
    ("phi", "expected"),
    [
        (mu, 0),
        (TrueF(), 0),
        (FalseF(), 0),
        (Not(mu), 0),
        (Always(mu, 2, 7), 7),  # h(G[a,b] phi) = b + h(phi)
        (Eventually(mu, 0, 3), 3),
        (Not(Eventually(mu, 1, 4)), 4),  # h(!phi) = h(phi)
        (And((Always(mu, 0, 2), Eventually(nu, 1, 5))), 5),  # max over operands
        (Or((Always(mu, 0, 9), Eventually(nu, 1, 5), mu)), 9),
        (Implies(Always(mu, 0, 3), Eventually(nu, 0, 8)), 8),
        (Always(Eventually(mu, 1, 3), 2, 10), 13),  # nesting adds
        (Eventually(Always(Eventually(mu, 0, 1), 0, 2), 5, 5), 8),
        (Until(mu, nu, 1, 4), 4),  # h(phi U[a,b] psi) = b + max(h(phi), h(psi))
        (Until(Always(mu, 0, 6), nu, 0, 2), 8),
        (Until(mu, Eventually(nu, 3, 3), 0, 2), 5),
        (Release(Always(mu, 0, 1), Eventually(nu, 0, 4), 2, 3), 7),
        (Always(Until(Eventually(mu, 0, 2), nu, 1, 3), 0, 10), 15),
        # Unbounded operators reach the end of the signal: they add only their start.
        (Always(mu), 0),
        (Always(mu, 4, None), 4),
        (Eventually(Always(mu, 0, 3), 2, None), 5),
        (Always(Eventually(mu, 0, 2)), 2),  # the paper's plain alw over a bounded ev
        (Until(mu, Always(nu, 0, 3), 1, None), 4),
        (Release(Eventually(mu, 0, 5), nu), 5),
        (And((Always(mu), Eventually(nu, 10, 20))), 20),
    ],
)
def test_horizon_by_hand(phi, expected):
    assert horizon(phi) == expected


def test_horizon_of_the_go_to_goal_spec_in_steps():
    xs, ys = [-0.2, 0.2, 0.2, -0.2], [-0.2, -0.2, 0.2, 0.2]
    spec = "alw (not(X(1:2,t) in [xs, ys]) and ev_[15,20](X(1:2,t) in [xs, ys]))"
    phi = parse(spec, constants={"xs": xs, "ys": ys}, dt=0.1)
    assert horizon(phi) == 200
    assert not is_bounded(phi)
    bounded = parse(spec.replace("alw ", "alw_[0,0.5] "), constants={"xs": xs, "ys": ys}, dt=0.1)
    assert horizon(bounded) == 205 and is_bounded(bounded)


def test_membership_adds_no_horizon():
    goal = Polytope.from_box([0.0, 0.0], [1.0, 1.0])
    assert horizon(goal.inside((0, 1))) == 0
    assert horizon(Eventually(goal.outside((0, 1)), 0, 4)) == 4


@pytest.mark.parametrize(
    ("phi", "bounded"),
    [
        (mu, True),
        (Always(mu, 0, 3), True),
        (Always(mu), False),
        (Not(Eventually(mu, 2, None)), False),
        (And((mu, Until(mu, nu, 0, 2))), True),
        (And((mu, Until(mu, nu, 0, None))), False),
        (Implies(mu, Release(mu, Always(nu), 0, 3)), False),
    ],
)
def test_is_bounded(phi, bounded):
    assert is_bounded(phi) is bounded


@settings(max_examples=examples(150), deadline=None)
@given(formulas(allow_unbounded=False))
def test_horizon_is_the_furthest_sample_a_bounded_formula_reads(phi):
    assert is_bounded(phi)
    assert horizon(phi) == max(_offsets(phi), default=0)


@settings(max_examples=examples(100), deadline=None)
@given(formulas())
def test_horizon_is_unchanged_by_negation_and_normal_form(phi):
    assert horizon(Not(phi)) == horizon(phi)
    assert horizon(nnf(phi)) == horizon(phi)
    assert horizon(nnf(Not(phi))) == horizon(phi)
    assert is_bounded(nnf(phi)) == is_bounded(phi)
