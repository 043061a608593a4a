"""Tests of the formula core: node invariants, operators, builders, negation normal form."""

from __future__ import annotations

import dataclasses
import doctest

import numpy as np
import pytest
from helpers import examples
from helpers import formulas
from hypothesis import given
from hypothesis import settings

import stljax.language.formula
from stljax.errors import FormulaError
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
from stljax.language.formula import always
from stljax.language.formula import conj
from stljax.language.formula import disj
from stljax.language.formula import eventually
from stljax.language.formula import linear_predicate
from stljax.language.formula import n_channels
from stljax.language.formula import nnf
from stljax.language.formula import predicates
from stljax.language.formula import until
from stljax.language.formula import walk

a = Predicate((0,), (1.0,), 0.0)
b = Predicate((1,), (1.0,), 0.5)
c = Predicate((2,), (-2.0,), 1.0)
d = Predicate((0, 1), (1.0, -1.0), 0.0)


# ---------------------------------------------------------------------------------------------
# Predicates


def test_predicate_is_canonicalised_by_channel():
    p = Predicate((2, 0), (3, -1), 1)
    assert p.channels == (0, 2)
    assert p.coefficients == (-1.0, 3.0)
    assert p.bound == 1.0
    assert all(type(v) is float for v in (*p.coefficients, p.bound))
    assert p == Predicate((0, 2), (-1.0, 3.0), 1.0)
    assert p.n_channels == 3


def test_predicate_accepts_numpy_scalars():
    p = Predicate((np.int64(1),), (np.float32(2.0),), np.float64(0.5))
    assert p == Predicate((1,), (2.0,), 0.5)
    assert type(p.channels[0]) is int


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"channels": (), "coefficients": ()}, r"a predicate needs at least one channel"),
        ({"channels": (0, 1), "coefficients": (1.0,)}, r"predicate has 2 channels but 1 coeff"),
        ({"channels": (-1,), "coefficients": (1.0,)}, r"channel indices must be >= 0, got \(-1,\)"),
        ({"channels": (1, 1), "coefficients": (1.0, 2.0)}, r"must be distinct, got \(1, 1\)"),
        ({"channels": (0.5,), "coefficients": (1.0,)}, r"channel index must be an integer .* 0.5"),
        ({"channels": (True,), "coefficients": (1.0,)}, r"channel index must be an integer.*True"),
        ({"channels": (0,), "coefficients": (float("nan"),)}, r"coefficients must be finite"),
        ({"channels": (0,), "coefficients": (float("inf"),)}, r"coefficients must be finite"),
        ({"channels": (0, 1), "coefficients": (0.0, 0.0)}, r"predicate coefficients are all zero"),
        ({"channels": (0,), "coefficients": ("a",)}, r"coefficient must be a real number.*'a'"),
        ({"channels": (0,), "coefficients": (1.0,), "bound": float("inf")},
         r"predicate bound must be finite, got inf"),
        ({"channels": (0,), "coefficients": (1.0,), "bound": None},
         r"predicate bound must be a real number, got None"),
    ],
)
def test_predicate_invariants(kwargs, pattern):
    with pytest.raises(FormulaError, match=pattern):
        Predicate(**kwargs)


def test_predicate_negation():
    p = Predicate((0, 3), (2.0, -1.0), 0.5, name="wall")
    q = p.negated()
    assert q.coefficients == (-2.0, 1.0)
    assert q.bound == -0.5
    assert q.name == "!wall"
    assert q.negated() == p
    assert Predicate((0,), (1.0,)).negated().name is None


def test_equality_and_hash_ignore_the_predicate_name():
    p, q = Predicate((0,), (1.0,), 1.0, name="one"), Predicate((0,), (1.0,), 1.0, name="two")
    assert p == q
    assert hash(p) == hash(q)
    assert len({p, q}) == 1
    assert Always(p, 0, 3) == Always(q, 0, 3)
    assert p != Predicate((0,), (1.0,), 2.0)
    assert p != Predicate((1,), (1.0,), 1.0)


def test_linear_predicate_drops_zero_coefficients():
    p = linear_predicate([0.0, 2.0, 0.0, -1.0], 0.25, name="lin")
    assert p == Predicate((1, 3), (2.0, -1.0), 0.25)
    assert p.name == "lin"
    with pytest.raises(FormulaError, match=r"predicate coefficients are all zero"):
        linear_predicate([0.0, 0.0])


# ---------------------------------------------------------------------------------------------
# Boolean and temporal nodes


@pytest.mark.parametrize("kind", [And, Or])
@pytest.mark.parametrize("operands", [(), (a,)])
def test_n_ary_nodes_need_two_operands(kind, operands):
    with pytest.raises(FormulaError, match=rf"{kind.__name__} needs at least 2 operands, got "
                       rf"{len(operands)}"):
        kind(operands)


@pytest.mark.parametrize("kind", [And, Or])
def test_n_ary_nodes_accept_any_sequence_and_store_a_tuple(kind):
    node = kind([a, b, c])
    assert node.operands == (a, b, c)
    assert node.children == (a, b, c)
    assert hash(node) == hash(kind((a, b, c)))


@pytest.mark.parametrize(
    "build",
    [
        lambda: Not(1.0),
        lambda: And((a, "b")),
        lambda: Or((None, a)),
        lambda: Implies(a, 3),
        lambda: Always("phi", 0, 3),
        lambda: Eventually([a]),
        lambda: Until(a, 0),
        lambda: Release(0, a),
    ],
)
def test_nodes_reject_non_formula_operands(build):
    with pytest.raises(TypeError, match=r"must be a Formula, got"):
        build()


@pytest.mark.parametrize("kind", [Always, Eventually])
@pytest.mark.parametrize(
    ("start", "end", "pattern"),
    [
        (-1, 3, r"interval start must be >= 0, got -1"),
        (4, 3, r"interval end must be >= start, got \[4,3\]"),
        (0.5, 3, r"interval start must be an integer number of steps, got 0.5"),
        (0, 2.5, r"interval end must be an integer number of steps, got 2.5"),
        (0, float("inf"), r"interval end must be an integer number of steps, got inf"),
        (True, 3, r"interval start must be an integer number of steps, got True"),
        ("1", 3, r"interval start must be an integer number of steps, got '1'"),
    ],
)
def test_bad_intervals(kind, start, end, pattern):
    with pytest.raises(FormulaError, match=pattern):
        kind(a, start, end)


@pytest.mark.parametrize("kind", [Until, Release])
def test_bad_intervals_of_binary_operators(kind):
    with pytest.raises(FormulaError, match=r"interval end must be >= start, got \[5,1\]"):
        kind(a, b, 5, 1)
    with pytest.raises(FormulaError, match=r"interval start must be >= 0"):
        kind(a, b, -2, None)


def test_intervals_are_normalised_to_int():
    node = Always(a, 2.0, np.int64(5))
    assert (node.start, node.end) == (2, 5)
    assert type(node.start) is int and type(node.end) is int
    assert Eventually(a).end is None and Eventually(a).start == 0
    assert Until(a, b, 3, 3).end == 3  # a zero-width window is allowed


def test_nodes_are_immutable():
    for node in (a, Not(a), And((a, b)), Always(a, 0, 2), Until(a, b, 1, 2), TrueF()):
        field = dataclasses.fields(node)[0].name if dataclasses.fields(node) else "x"
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(node, field, None)


def test_nodes_are_hashable_and_compare_by_structure():
    phi = Always(And((a, Not(b))), 1, 4)
    same = Always(And((a, Not(b))), 1, 4)
    assert phi == same and hash(phi) == hash(same)
    assert phi != Always(And((a, Not(b))), 1, 5)
    assert phi != Eventually(And((a, Not(b))), 1, 4)
    assert Until(a, b) != Release(a, b)
    assert Until(a, b) != Until(b, a)
    assert TrueF() == TrueF() and TrueF() != FalseF()
    assert len({phi, same, TrueF(), TrueF()}) == 2


def test_children():
    assert a.children == () and TrueF().children == ()
    assert Not(a).children == (a,)
    assert Implies(a, b).children == (a, b)
    assert Eventually(a, 0, 1).children == (a,)
    assert Release(a, b, 0, 1).children == (a, b)


# ---------------------------------------------------------------------------------------------
# Operators and builders


def test_operators_build_nodes():
    assert a & b == And((a, b))
    assert a | b == Or((a, b))
    assert ~a == Not(a)
    assert ~~a == Not(Not(a))
    assert a.implies(b) == Implies(a, b)


def test_operators_flatten_chains():
    assert a & b & c == And((a, b, c))
    assert (a & b) & (c & d) == And((a, b, c, d))
    assert a | (b | c) == Or((a, b, c))
    assert (a & b) | c == Or((And((a, b)), c))  # no flattening across kinds
    assert a & (b | c) == And((a, Or((b, c))))


def test_operators_reject_non_formulas():
    with pytest.raises(TypeError, match=r"operand of '&' must be a Formula, got int"):
        a & 1
    with pytest.raises(TypeError, match=r"operand of '\|' must be a Formula, got str"):
        a | "b"
    with pytest.raises(TypeError, match=r"operand of 'implies' must be a Formula, got NoneType"):
        a.implies(None)
    with pytest.raises(TypeError):
        1 & a


def test_conj_and_disj():
    assert conj() == TrueF()
    assert disj() == FalseF()
    assert conj(a) is a
    assert disj(b) is b
    assert conj(a, And((b, c)), d) == And((a, b, c, d))
    assert disj(Or((a, b)), Or((c, d))) == Or((a, b, c, d))
    assert conj(Or((a, b)), c) == And((Or((a, b)), c))
    with pytest.raises(TypeError, match=r"operand of 'conj' must be a Formula"):
        conj(a, 2)
    with pytest.raises(TypeError, match=r"operand of 'disj' must be a Formula"):
        disj([a])


def test_temporal_builders():
    assert always(a) == Always(a, 0, None)
    assert always(a, 1, 3) == Always(a, 1, 3)
    assert eventually(a, 2) == Eventually(a, 2, None)
    assert until(a, b, 0, 4) == Until(a, b, 0, 4)
    assert until(a, b) == Until(a, b, 0, None)


def test_walk_predicates_and_n_channels():
    phi = Always(And((a, Not(b), Until(a, Predicate((5,), (1.0,)), 0, 2))), 0, 3)
    kinds = [type(node).__name__ for node in walk(phi)]
    assert kinds == ["Always", "And", "Predicate", "Not", "Predicate", "Until", "Predicate",
                     "Predicate"]
    assert predicates(phi) == (a, b, Predicate((5,), (1.0,)))
    assert n_channels(phi) == 6
    assert n_channels(TrueF() & FalseF()) == 0


# ---------------------------------------------------------------------------------------------
# Negation normal form


def _has_no_not_or_implies(phi: Formula) -> bool:
    return not any(isinstance(node, Not | Implies) for node in walk(phi))


@pytest.mark.parametrize(
    ("phi", "expected"),
    [
        (Not(a), a.negated()),
        (Not(Not(a)), a),
        (Not(Not(Not(a))), a.negated()),
        (Not(TrueF()), FalseF()),
        (Not(FalseF()), TrueF()),
        (Implies(a, b), Or((a.negated(), b))),
        (Not(Implies(a, b)), And((a, b.negated()))),
        (Not(And((a, b, c))), Or((a.negated(), b.negated(), c.negated()))),
        (Not(Or((a, b))), And((a.negated(), b.negated()))),
        (Not(Always(a, 1, 3)), Eventually(a.negated(), 1, 3)),
        (Not(Eventually(a)), Always(a.negated())),
        (Not(Until(a, b, 0, 4)), Release(a.negated(), b.negated(), 0, 4)),
        (Not(Release(a, b, 2, None)), Until(a.negated(), b.negated(), 2, None)),
        (Always(Not(a), 0, 2), Always(a.negated(), 0, 2)),
        # Conjunctions that meet are flattened (robustness is unchanged).
        (And((Not(Or((a, b))), c)), And((a.negated(), b.negated(), c))),
        (Until(Implies(a, b), Not(c), 1, 2), Until(Or((a.negated(), b)), c.negated(), 1, 2)),
    ],
)
def test_nnf_cases(phi, expected):
    assert nnf(phi) == expected


def test_nnf_of_a_formula_without_negation_is_unchanged():
    phi = Always(And((a, Eventually(Or((b, c)), 1, 2))), 0, 5)
    assert nnf(phi) == phi


@settings(max_examples=examples(150), deadline=None)
@given(formulas())
def test_nnf_removes_every_not_and_implies(phi):
    result = nnf(phi)
    assert _has_no_not_or_implies(result)
    assert nnf(result) == result  # idempotent
    assert _has_no_not_or_implies(nnf(Not(phi)))
    # Double negation disappears: nnf(!!phi) == nnf(phi).
    assert nnf(Not(Not(phi))) == result


@settings(max_examples=examples(100), deadline=None)
@given(formulas(constants=False))
def test_nnf_keeps_the_temporal_skeleton(phi):
    """Every temporal operator keeps its interval; negation only swaps G/F and U/R."""

    def skeleton(node: Formula) -> list:
        return [
            (node.start, node.end, isinstance(node, Always | Eventually))
            for node in walk(node)
            if isinstance(node, Always | Eventually | Until | Release)
        ]

    assert skeleton(nnf(phi)) == skeleton(phi)
    assert skeleton(nnf(Not(phi))) == skeleton(phi)
    # Every predicate of the result is one of the original predicates or its negation.
    allowed = set(predicates(phi)) | {p.negated() for p in predicates(phi)}
    assert set(predicates(nnf(phi))) <= allowed


def test_nnf_rejects_unknown_nodes():
    @dataclasses.dataclass(frozen=True)
    class Strange(Formula):
        pass

    with pytest.raises(TypeError, match=r"unknown formula node Strange"):
        nnf(Not(Strange()))


def test_doctests_of_the_formula_module():
    result = doctest.testmod(stljax.language.formula)
    assert result.failed == 0 and result.attempted > 0
