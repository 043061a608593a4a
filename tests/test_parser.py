"""Tests of `stljax.language.parser` (and `stljax.language.lexer`): both syntaxes, round trips,
every error."""

from __future__ import annotations

import doctest
import re

import numpy as np
import pytest
from helpers import examples
from helpers import formulas
from hypothesis import given
from hypothesis import settings

import stljax.language.lexer
import stljax.language.parser
from stljax.errors import ParseError
from stljax.language.formula import Always
from stljax.language.formula import And
from stljax.language.formula import Eventually
from stljax.language.formula import FalseF
from stljax.language.formula import Implies
from stljax.language.formula import Not
from stljax.language.formula import Or
from stljax.language.formula import Predicate
from stljax.language.formula import Release
from stljax.language.formula import TrueF
from stljax.language.formula import Until
from stljax.language.lexer import tokenize
from stljax.language.parser import parse
from stljax.language.printing import to_string
from stljax.language.regions import Polytope

SIGNALS = ["x", "y", "vx", "vy"]
OBSTACLE_XS, OBSTACLE_YS = [-0.2, 0.2, 0.2, -0.2], [-0.3, -0.3, 0.1, 0.1]
GOAL_XS, GOAL_YS = [0.5, 0.9, 0.9, 0.5], [0.5, 0.5, 0.9, 0.9]
GOAL2_XS, GOAL2_YS = [-0.9, -0.5, -0.5, -0.9], [0.5, 0.5, 0.9, 0.9]
CONSTANTS = {
    "xs": OBSTACLE_XS, "ys": OBSTACLE_YS,
    "xg": GOAL_XS, "yg": GOAL_YS,
    "xg2": GOAL2_XS, "yg2": GOAL2_YS,
}
LANE = Polytope.from_box([-1.0], [1.0], name="lane")
GOAL = Polytope.from_box([0.5, 0.5], [0.9, 0.9], name="goal")
REGIONS = {"lane": LANE, "goal": GOAL}

x = Predicate((0,), (1.0,), 0.0)  # x >= 0
y = Predicate((1,), (1.0,), 0.0)  # y >= 0
z = Predicate((2,), (1.0,), 0.0)  # vx >= 0


def faces(phi: object) -> list[tuple]:
    """The face predicates of a membership formula, rounded and sorted (hulls order faces)."""
    preds = phi.operands if isinstance(phi, And) else (phi,)
    assert all(isinstance(q, Predicate) for q in preds)
    return sorted(
        (q.channels, tuple(np.round(q.coefficients, 12) + 0.0), round(q.bound, 12) + 0.0)
        for q in preds
    )


def p(text: str, **kwargs) -> object:
    kwargs.setdefault("signals", SIGNALS)
    return parse(text, **kwargs)


# ---------------------------------------------------------------------------------------------
# The paper's syntax


def test_go_to_goal_example_from_the_paper():
    spec = "alw (not(X(1:2,t) in [xs, ys]) and ev_[15,20](X(1:2,t) in [xg, yg]))"
    phi = parse(spec, constants=CONSTANTS, dt=0.1)
    obstacle = Polytope.from_coordinate_lists(OBSTACLE_XS, OBSTACLE_YS)
    goal = Polytope.from_coordinate_lists(GOAL_XS, GOAL_YS)
    expected = Always(
        And((Not(obstacle.inside((0, 1))), Eventually(goal.inside((0, 1)), 150, 200))), 0, None
    )
    assert phi == expected


def test_multi_waypoint_example_from_the_paper():
    spec = """alw (not(X(1:2,t) in [xs, ys]) and
              ev_[15,20](X(1:2,t) in [xg, yg]) and
              ev_[25,30](X(1:2,t) in [xg2, yg2]))"""
    phi = parse(spec, constants=CONSTANTS, dt=0.1)
    obstacle = Polytope.from_coordinate_lists(OBSTACLE_XS, OBSTACLE_YS)
    goal1 = Polytope.from_coordinate_lists(GOAL_XS, GOAL_YS)
    goal2 = Polytope.from_coordinate_lists(GOAL2_XS, GOAL2_YS)
    expected = Always(
        And((
            Not(obstacle.inside((0, 1))),
            Eventually(goal1.inside((0, 1)), 150, 200),
            Eventually(goal2.inside((0, 1)), 250, 300),
        )),
    )
    assert phi == expected


def test_paper_syntax_with_literal_coordinate_lists():
    spec = "X(1:2,t) in [[0.1, 0.3, 0.3, 0.1], [0.2, 0.2, 0.4, 0.4]]"
    expected = Polytope.from_box([0.1, 0.2], [0.3, 0.4]).inside((0, 1))
    assert faces(parse(spec)) == faces(expected)
    assert parse(spec) == Polytope.from_vertices(
        [[0.1, 0.2], [0.3, 0.2], [0.3, 0.4], [0.1, 0.4]]
    ).inside((0, 1))


def test_literal_coordinates_may_be_negative_or_named_numbers():
    spec = "X(1:2,t) in [[-0.5, a, a, -0.5], [-1, -1, +0.5, 0.5]]"
    expected = Polytope.from_box([-0.5, -1.0], [0.25, 0.5]).inside((0, 1))
    assert faces(parse(spec, constants={"a": 0.25})) == faces(expected)


def test_region_of_three_coordinate_lists_is_a_3d_hull():
    cube = "[[0,1,0,1,0,1,0,1],[0,0,1,1,0,0,1,1],[0,0,0,0,1,1,1,1]]"
    phi = parse(f"X(2:4,t) in {cube}")
    assert faces(phi) == faces(Polytope.from_box([0, 0, 0], [1, 1, 1]).inside((1, 2, 3)))


def test_literal_region_is_named_by_its_text():
    phi = parse("X(1:2,t) in [xg, yg]", constants=CONSTANTS)
    assert {pred.name for pred in phi.operands} == {f"[xg, yg][{i}]" for i in range(4)}


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("alw_[0,5](s[0] >= 0)", Always(x, 0, 5)),
        ("alw[0,5](s[0] >= 0)", Always(x, 0, 5)),
        ("alw(s[0] >= 0)", Always(x, 0, None)),
        ("ev_[2,3](s[0] >= 0)", Eventually(x, 2, 3)),
        ("ev(s[0] >= 0)", Eventually(x, 0, None)),
        ("not(s[0] >= 0)", Not(x)),
        ("s[0] >= 0 and s[1] >= 0 or s[2] >= 0", Or((And((x, y)), z))),
        ("X(3,t) >= 0", z),
        ("X(1,t) - X(2,t) >= 0", Predicate((0, 1), (1.0, -1.0), 0.0)),
    ],
)
def test_paper_keywords(text, expected):
    assert parse(text) == expected


def test_x_single_channel_is_usable_in_linear_expressions():
    assert parse("X(3,t) <= 1") == Predicate((2,), (-1.0,), -1.0)
    assert parse("2*X(4,t) + X(1,t) >= 0.5") == Predicate((0, 3), (1.0, 2.0), 0.5)


def test_unbounded_always_has_no_end():
    phi = parse("alw (s[0] >= 0)")
    assert isinstance(phi, Always)
    assert (phi.start, phi.end) == (0, None)


# ---------------------------------------------------------------------------------------------
# The conventional syntax


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("G[1,4] x >= 0", Always(x, 1, 4)),
        ("F[0,2](x >= 0)", Eventually(x, 0, 2)),
        ("always[1,4] x >= 0", Always(x, 1, 4)),
        ("eventually[1,4] x >= 0", Eventually(x, 1, 4)),
        ("G x >= 0", Always(x)),
        ("F x >= 0", Eventually(x)),
        ("G[3, inf] x >= 0", Always(x, 3, None)),
        ("F[0,inf](x >= 0)", Eventually(x, 0, None)),
        ("x >= 0 U[1,3] y >= 0", Until(x, y, 1, 3)),
        ("x >= 0 until[1,3] y >= 0", Until(x, y, 1, 3)),
        ("x >= 0 U y >= 0", Until(x, y, 0, None)),
        ("x >= 0 R[0,2] y >= 0", Release(x, y, 0, 2)),
        ("x >= 0 release[0,2] y >= 0", Release(x, y, 0, 2)),
        ("x >= 0 R y >= 0", Release(x, y)),
        ("!x >= 0", Not(x)),
        ("not x >= 0", Not(x)),
        ("!!x >= 0", Not(Not(x))),
        ("x >= 0 & y >= 0", And((x, y))),
        ("x >= 0 && y >= 0", And((x, y))),
        ("x >= 0 and y >= 0", And((x, y))),
        ("x >= 0 | y >= 0", Or((x, y))),
        ("x >= 0 || y >= 0", Or((x, y))),
        ("x >= 0 or y >= 0", Or((x, y))),
        ("x >= 0 -> y >= 0", Implies(x, y)),
        ("x >= 0 implies y >= 0", Implies(x, y)),
        ("true", TrueF()),
        ("false", FalseF()),
        ("true & false", And((TrueF(), FalseF()))),
        ("((x >= 0))", x),
    ],
)
def test_conventional_syntax(text, expected):
    assert p(text) == expected


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        # -> is loosest and right-associative.
        ("x >= 0 -> y >= 0 -> vx >= 0", Implies(x, Implies(y, z))),
        ("(x >= 0 -> y >= 0) -> vx >= 0", Implies(Implies(x, y), z)),
        ("x >= 0 | y >= 0 -> vx >= 0", Implies(Or((x, y)), z)),
        # | is looser than &.
        ("x >= 0 | y >= 0 & vx >= 0", Or((x, And((y, z))))),
        ("x >= 0 & y >= 0 | vx >= 0", Or((And((x, y)), z))),
        # & is looser than U.
        ("x >= 0 & y >= 0 U vx >= 0", And((x, Until(y, z)))),
        ("x >= 0 U y >= 0 | vx >= 0", Or((Until(x, y), z))),
        # U is looser than unary operators.
        ("!x >= 0 U G y >= 0", Until(Not(x), Always(y))),
        ("G[0,2] x >= 0 & y >= 0", And((Always(x, 0, 2), y))),
        ("G[0,2] (x >= 0 & y >= 0)", Always(And((x, y)), 0, 2)),
        ("F G x >= 0", Eventually(Always(x))),
        ("!G x >= 0", Not(Always(x))),
        # Chains give one n-ary node; parentheses keep nesting.
        ("x >= 0 & y >= 0 & vx >= 0", And((x, y, z))),
        ("(x >= 0 & y >= 0) & vx >= 0", And((And((x, y)), z))),
        ("x >= 0 | (y >= 0 | vx >= 0)", Or((x, Or((y, z))))),
        ("(x >= 0 U y >= 0) U vx >= 0", Until(Until(x, y), z)),
    ],
)
def test_precedence_and_associativity(text, expected):
    assert p(text) == expected


@pytest.mark.parametrize(
    ("text", "channels", "coefficients", "bound"),
    [
        ("2*x - y + 0.5 >= 0", (0, 1), (2.0, -1.0), -0.5),
        ("3*(x - y) <= 1", (0, 1), (-3.0, 3.0), -1.0),
        ("x/2 > y", (0, 1), (0.5, -1.0), 0.0),
        ("x >= 1", (0,), (1.0,), 1.0),
        ("x <= 1", (0,), (-1.0,), -1.0),
        ("1 <= x", (0,), (1.0,), 1.0),
        ("-x >= -2", (0,), (-1.0,), -2.0),
        ("x + y + x >= 0", (0, 1), (2.0, 1.0), 0.0),
        ("x - y + y - vx >= 0", (0, 2), (1.0, -1.0), 0.0),  # y cancels and is dropped
        ("(x + 1)/4 >= y*2", (0, 1), (0.25, -2.0), -0.25),
        ("-(x - 2*y) <= 3e-1", (0, 1), (1.0, -2.0), -0.3),
        ("k*x >= k", (0,), (1.5,), 1.5),
        ("x*k >= 1.", (0,), (1.5,), 1.0),
        ("vy >= .5", (3,), (1.0,), 0.5),
        ("s[2] - s[0] >= 1e-3", (0, 2), (-1.0, 1.0), 1e-3),
    ],
)
def test_linear_expressions(text, channels, coefficients, bound):
    phi = p(text, constants={"k": 1.5})
    assert isinstance(phi, Predicate)
    assert phi.channels == channels
    np.testing.assert_allclose(phi.coefficients, coefficients, rtol=0, atol=1e-15)
    assert phi.bound == pytest.approx(bound, abs=1e-15)


@pytest.mark.parametrize(("strict", "loose"), [("x > y", "x >= y"), ("x < 2", "x <= 2")])
def test_strict_and_non_strict_comparisons_give_the_same_predicate(strict, loose):
    assert p(strict) == p(loose)


def test_predicate_is_named_by_its_source_text():
    assert p("2*x   -  y >= 0").name == "2*x - y >= 0"


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("x in lane", LANE.inside((0,))),
        ("(x, y) in goal", GOAL.inside((0, 1))),
        ("(vx, vy) in goal", GOAL.inside((2, 3))),
        ("(y, x) in goal", GOAL.inside((1, 0))),
        ("X(1:2,t) in goal", GOAL.inside((0, 1))),
        ("X(3:4, t) in goal", GOAL.inside((2, 3))),
        ("X(2,t) in lane", LANE.inside((1,))),
        ("X(2:2,t) in lane", LANE.inside((1,))),
        ("(s[0], s[3]) in goal", GOAL.inside((0, 3))),
        ("(x) in lane", LANE.inside((0,))),
        ("!(x, y) in goal", Not(GOAL.inside((0, 1)))),
        ("not((x, y) in goal)", Not(GOAL.inside((0, 1)))),
        ("G (x, y) in goal & vx in lane", And((Always(GOAL.inside((0, 1))), LANE.inside((2,))))),
    ],
)
def test_membership_in_named_regions(text, expected):
    assert p(text, regions=REGIONS) == expected


def test_signals_as_a_mapping():
    phi = parse("2*v - w >= 1", signals={"w": 0, "v": 5})
    assert phi == Predicate((0, 5), (-1.0, 2.0), 1.0)


def test_indexed_channels_are_always_accepted():
    assert parse("s[7] >= 1", signals=["x"]) == Predicate((7,), (1.0,), 1.0)
    with pytest.raises(ParseError, match="has no signal in it"):  # the same channel: cancels
        parse("s[0] - x >= 1", signals=["x"])
    assert parse("s[1] - x >= 1", signals=["x"]) == Predicate((0, 1), (-1.0, 1.0), 1.0)


def test_comments_whitespace_and_newlines():
    text = """
        # safety first
        G[0, 10] (x >= 0   % stay right of the wall
                  &
                  y >= 0)     # and above it
        # trailing comment
    """
    assert p(text) == Always(And((x, y)), 0, 10)


def test_dt_converts_seconds_to_steps():
    assert p("F[15,20] x >= 0", dt=0.1) == Eventually(x, 150, 200)
    assert p("F[0.3, 0.7] x >= 0", dt=0.1) == Eventually(x, 3, 7)
    assert p("G[1.5, inf] x >= 0", dt=0.5) == Always(x, 3, None)
    assert p("x >= 0 U[0.2,0.4] y >= 0", dt=0.05) == Until(x, y, 4, 8)


def test_named_interval_bounds():
    assert p("F[a,b] x >= 0", constants={"a": 2, "b": 5}) == Eventually(x, 2, 5)
    assert p("F[a,b] x >= 0", constants={"a": 15, "b": 20}, dt=0.1) == Eventually(x, 150, 200)


def test_integral_float_step_bounds_are_accepted_without_dt():
    assert p("F[2.0, 5.] x >= 0") == Eventually(x, 2, 5)


def test_reserved_words_do_not_clash_with_names_that_contain_them():
    phi = parse("Gx >= 0 & inside >= 0 & F1 >= 0", signals=["Gx", "inside", "F1"])
    assert phi == And((x, y, z))


# ---------------------------------------------------------------------------------------------
# Round trips


@settings(max_examples=examples(300), deadline=None)
@given(formulas(n_channels=4))
def test_round_trip_through_str(phi):
    assert parse(str(phi)) == phi


@settings(max_examples=examples(200), deadline=None)
@given(formulas(n_channels=4))
def test_round_trip_through_named_signals(phi):
    assert parse(to_string(phi, SIGNALS), signals=SIGNALS) == phi
    # Channels without a name print as s[i], which parses back too.
    assert parse(to_string(phi, SIGNALS[:2]), signals=SIGNALS[:2]) == phi


def test_round_trip_of_the_paper_example():
    spec = "alw (not(X(1:2,t) in [xs, ys]) and ev_[15,20](X(1:2,t) in [xg, yg]))"
    phi = parse(spec, constants=CONSTANTS, dt=0.1)
    assert str(phi).count("F[15,20]") == 1  # printed in the seconds it was written in
    assert parse(str(phi), dt=0.1) == phi
    assert parse(to_string(phi, SIGNALS), signals=SIGNALS, dt=0.1) == phi
    assert parse(to_string(phi, dt=1)) == phi  # dt=1: steps


def test_round_trip_keeps_awkward_floats_exact():
    pred = Predicate((0, 2), (0.1, -1e-07), 1.0000000000000002)
    assert parse(str(pred)) == pred
    assert parse(str(pred.negated())) == pred.negated()


# ---------------------------------------------------------------------------------------------
# Errors


def _check_error(error: ParseError, line: int, column: int) -> None:
    assert (error.line, error.column) == (line, column)
    # The printed message ends with the source line and a caret under the column.
    *_, source_line, caret = str(error).split("\n")
    assert source_line == "  " + error.source_line
    assert caret == "  " + " " * (column - 1) + "^"


ERRORS = [
    # (text, keyword arguments, message pattern, line, column)
    ("", {}, r"empty specification", 1, 1),
    ("   \n  ", {}, r"empty specification", 1, 1),
    ("# only a comment\n% and another", {}, r"empty specification", 1, 1),
    ("speed >= 1", {"signals": ["x", "y"]}, r"unknown name 'speed'; known: signals x, y", 1, 1),
    ("x >= 1", {}, r"unknown name 'x'; known: no names were given \(s\[i\] is channel i\)", 1, 1),
    ("x >= a", {"signals": ["x"], "constants": {"b": 1}, "regions": {"goal": GOAL}},
     r"unknown name 'a'; known: signals x; constants b; regions goal", 1, 6),
    ("(x, y) in gaol", {"signals": ["x", "y"], "regions": {"goal": GOAL}},
     r"unknown region 'gaol' \(known regions: goal\)", 1, 11),
    ("x in lane", {"signals": ["x"]}, r"unknown region 'lane' \(known regions: none were given", 1,
     6),
    ("X(1:2,t) in xs", {"constants": {"xs": [1, 2]}}, r"'xs' is a constant, not a region", 1, 13),
    ("x in &", {"signals": ["x"]}, r"expected a region \(a name or \[xs, ys\]\) after 'in'", 1, 6),
    ("(x >= 0", {"signals": ["x"]}, r"unbalanced '\(': it is never closed", 1, 1),
    ("G((x >= 0)\n & y >= 0", {"signals": ["x", "y"]}, r"unbalanced '\(': it is never closed", 1,
     2),
    ("x >= 0)", {"signals": ["x"]}, r"unbalanced '\)': it closes nothing", 1, 7),
    ("(x >= 0))", {"signals": ["x"]}, r"unbalanced '\)': it closes nothing", 1, 9),
    ("F[0,2) x >= 0", {"signals": ["x"]}, r"'\)' does not match the '\[' at line 1, column 2",
     1, 6),
    ("F[0,2 x >= 0", {"signals": ["x"]}, r"unbalanced '\['", 1, 2),
    ("x >= 0 y >= 0", {"signals": ["x", "y"]},
     r"unexpected 'y' after the end of the formula", 1, 8),
    ("x >= 0\n  true", {"signals": ["x"]}, r"unexpected 'true' after the end", 2, 3),
    ("x >= 0 &", {"signals": ["x"]}, r"expected a formula or an expression, got end of input", 1,
     9),
    ("& x >= 0", {"signals": ["x"]}, r"expected a formula or an expression, got '&'", 1, 1),
    ("x >= U", {"signals": ["x"]}, r"expected a formula or an expression, got 'U'", 1, 6),
    ("x @ y", {"signals": ["x", "y"]}, r"unexpected character '@'", 1, 3),
    ("x == 1", {"signals": ["x"]}, r"unexpected character '='", 1, 3),
    ("(x >= 0 y)", {"signals": ["x", "y"]}, r"expected '\)' to close the '\(' at column 1, got 'y'",
     1, 9),
    ("F[5,2] x >= 0", {"signals": ["x"]},
     r"empty interval \[5,2\]: its start is after its end \(5 > 2 steps\)", 1, 3),
    ("G[20, 15] x >= 0", {"signals": ["x"], "dt": 0.1},
     r"empty interval \[20, 15\]: its start is after its end \(200 > 150 steps\)", 1, 3),
    ("F[-1,2] x >= 0", {"signals": ["x"]}, r"interval bounds must be >= 0, got -1", 1, 3),
    ("F[0, -2] x >= 0", {"signals": ["x"]}, r"interval bounds must be >= 0, got -2", 1, 6),
    ("F[a,2] x >= 0", {"signals": ["x"], "constants": {"a": -1}},
     r"interval bounds must be >= 0, got a = -1.0", 1, 3),
    ("F[inf,2] x >= 0", {"signals": ["x"]}, r"an interval cannot start at inf", 1, 3),
    ("F[1 2] x >= 0", {"signals": ["x"]}, r"expected ',' between the bounds of an interval", 1, 5),
    ("F[1,&] x >= 0", {"signals": ["x"]}, r"expected an interval bound", 1, 5),
    ("F[1,c] x >= 0", {"signals": ["x"]}, r"unknown name 'c'", 1, 5),
    ("F[0,xs] x >= 0", {"signals": ["x"], "constants": {"xs": [1]}},
     r"constant 'xs' is a list, not a number \(interval bound\)", 1, 5),
    ("F[15, 20.05] x >= 0", {"signals": ["x"], "dt": 0.1},
     r"interval bound 20.05 s is not a multiple of dt = 0.1 s", 1, 7),
    ("F[0.25, 1] x >= 0", {"signals": ["x"], "dt": 0.1},
     r"interval bound 0.25 s is not a multiple of dt = 0.1 s", 1, 3),
    ("F[0, b] x >= 0", {"signals": ["x"], "dt": 0.1, "constants": {"b": 0.33}},
     r"interval bound b = 0.33 s is not a multiple", 1, 6),
    ("F[0, 2.5] x >= 0", {"signals": ["x"]},
     r"interval bound 2.5 is not a whole number of steps \(bounds are steps unless dt", 1, 6),
    ("ev_(x >= 0)", {"signals": ["x"]}, r"expected an interval '\[a,b\]' after 'ev_', got '\('", 1,
     4),
    ("G[0,1]", {}, r"expected a formula or an expression, got end of input", 1, 7),
    ("X(1:2,t) in [[0,1,0],[0,0,1]] & X(1:3,t) in goal", {"regions": {"goal": GOAL}},
     r"region 'goal' is 2-D but 'X\(1:3,t\)' has 3 channels", 1, 45),
    ("x in goal", {"signals": ["x"], "regions": {"goal": GOAL}},
     r"region 'goal' is 2-D but 'x' has 1 channel \(", 1, 6),
    ("X(1:3,t) in [xs, ys]", {"constants": {"xs": [0, 1, 0], "ys": [0, 0, 1]}},
     r"region \[xs, ys\] is 2-D but 'X\(1:3,t\)' has 3 channels", 1, 13),
    ("X(1:2,t) in [[0, 1], [0, 1]]", {},
     r"invalid region: region '\[\[0, 1\], \[0, 1\]\]': needs at least 3 distinct points in 2D, "
     r"got 2", 1, 13),
    ("\n  X(1:2,t) in [[0, 1, 2], [0, 1, 2]]", {}, r"invalid region: .*collinear", 2, 15),
    ("X(1:2,t) in [[0, 1, 1], [0, 0, 1, 1]]", {},
     r"coordinate lists of region .* have different lengths \[3, 4\]", 1, 13),
    ("X(1:2,t) in [xs, ys]", {"constants": {"xs": 1.0, "ys": [1]}},
     r"constant 'xs' is a number, not a list of coordinates", 1, 14),
    ("X(1:2,t) in [[0, xs], [0]]", {"constants": {"xs": [1.0]}},
     r"constant 'xs' is a list, not a number", 1, 18),
    ("X(1:2,t) in [[0, q], [0]]", {}, r"unknown name 'q'", 1, 18),
    ("X(1:2,t) in [[0, &], [0]]", {}, r"expected a coordinate, got '&'", 1, 18),
    ("X(1:2,t) in [xs, zz]", {"constants": {"xs": [1.0]}}, r"unknown name 'zz'", 1, 18),
    ("X(1:2,t) in [xs, 3]", {"constants": {"xs": [1.0]}},
     r"expected '\[' or a constant name for a list of coordinates, got '3'", 1, 18),
    ("x*y >= 0", {"signals": ["x", "y"]}, r"not linear: 'x' \* 'y' is a product of two signals",
     1, 2),
    ("2*(x + 1)*(y - x) <= 0", {"signals": ["x", "y"]}, r"not linear", 1, 10),
    ("1/x >= 0", {"signals": ["x"]}, r"not linear: division by the signal expression 'x'", 1, 2),
    ("x/(2 - 2) >= 0", {"signals": ["x"]}, r"division by zero", 1, 3),
    ("1 >= 0", {}, r"comparison '1 >= 0' has no signal in it", 1, 1),
    ("x - x + 1 >= 0", {"signals": ["x"]}, r"comparison 'x - x \+ 1 >= 0' has no signal in it", 1,
     1),
    ("2 * k <= 3", {"constants": {"k": 1}}, r"has no signal in it", 1, 1),
    ("1e300 * 1e300 * x >= 0", {"signals": ["x"]}, r"invalid comparison .*must be finite", 1, 1),
    ("x >= 1e999", {"signals": ["x"]}, r"number 1e999 is too large", 1, 6),
    ("X(0,t) >= 0", {}, r"channel indices in X\(...\) are 1-based \(MATLAB style\)", 1, 3),
    ("X(0:2,t) in goal", {"regions": {"goal": GOAL}}, r"1-based", 1, 3),
    ("X(1:5,t) in goal", {"signals": SIGNALS, "regions": {"goal": GOAL}},
     r"channel X\(5,t\) is beyond the 4 declared signals \(x, y, vx, vy\)", 1, 5),
    ("X(7,t) >= 0", {"signals": SIGNALS}, r"beyond the 4 declared signals", 1, 3),
    ("X(2:1,t) in goal", {"regions": {"goal": GOAL}}, r"empty channel slice X\(2:1,t\)", 1, 5),
    ("X(1.5,t) >= 0", {}, r"channel index in X\(...\) must be a whole number >= 1, got '1.5'", 1,
     3),
    ("X(1:2) in goal", {"regions": {"goal": GOAL}}, r"expected ',' and the time 't' in X\(i,t\)",
     1, 6),
    ("X(1,k) >= 0", {}, r"expected the time 't' in X\(i,t\), got 'k'", 1, 5),
    ("X(1,t >= 0", {}, r"unbalanced '\('", 1, 2),
    ("s[-1] >= 0", {}, r"channel index in s\[...\] must be a whole number >= 0, got '-'", 1, 3),
    ("s[0.5] >= 0", {}, r"channel index in s\[...\] must be a whole number >= 0", 1, 3),
    ("X(1:2,t) >= 0", {}, r"channels 'X\(1:2,t\)' can only be used with 'in'", 1, 1),
    ("X(1:2,t)", {}, r"expected a formula, got the channels 'X\(1:2,t\)'", 1, 1),
    ("(x, y) | x >= 0", {"signals": ["x", "y"]}, r"expected a formula, got the channels", 1, 1),
    ("x & y >= 0", {"signals": ["x", "y"]},
     r"expected a formula, got the arithmetic expression 'x' \(compare it with", 1, 1),
    ("G (x + 1)", {"signals": ["x"]},
     r"expected a formula, got the arithmetic expression '\(x \+ 1\)'", 1, 3),
    ("(x >= 0) + 1 >= 0", {"signals": ["x"]},
     r"expected an arithmetic expression, got the formula '\(x >= 0\)'", 1, 1),
    ("-(x >= 0)", {"signals": ["x"]}, r"expected an arithmetic expression, got the formula", 1, 2),
    ("(x >= 0) >= 1", {"signals": ["x"]}, r"expected an arithmetic expression, got the formula", 1,
     1),
    ("0 <= x <= 1", {"signals": ["x"]}, r"chained comparisons are not supported", 1, 8),
    ("x >= 0 U y >= 0 U x >= 1", {"signals": ["x", "y"]},
     r"chained 'U' is ambiguous: add parentheses", 1, 17),
    ("2*x in lane", {"signals": ["x"], "regions": {"lane": LANE}},
     r"the left of 'in' must be a signal, a tuple of signals or X\(i:j,t\), got '2\*x'", 1, 1),
    ("(x, 2) in goal", {"signals": ["x"], "regions": {"goal": GOAL}},
     r"an element of a tuple \(x, y\) must be a signal, got '2'", 1, 5),
    ("(x, x) in goal", {"signals": ["x"], "regions": {"goal": GOAL}},
     r"channel 'x' appears twice in the tuple", 1, 5),
    ("(x, y >= 0", {"signals": ["x", "y"]}, r"unbalanced '\('", 1, 1),
    ("(x >= 0, y) in goal", {"signals": ["x", "y"], "regions": {"goal": GOAL}},
     r"an element of a tuple \(x, y\) must be a signal, got 'x >= 0'", 1, 2),
    ("(x, y y) in goal", {"signals": ["x", "y"], "regions": {"goal": GOAL}},
     r"expected '\)' to close the tuple of signals, got 'y'", 1, 7),
    ("goal >= 0", {"regions": {"goal": GOAL}},
     r"region 'goal' can only be used after 'in' \(as in 'x in goal'\)", 1, 1),
    ("x >= xs", {"signals": ["x"], "constants": {"xs": [1.0, 2.0]}},
     r"constant 'xs' is a list; lists only give region coordinates", 1, 6),
]


@pytest.mark.parametrize(("text", "kwargs", "pattern", "line", "column"), ERRORS)
def test_parse_errors(text, kwargs, pattern, line, column):
    with pytest.raises(ParseError, match=pattern) as info:
        parse(text, **kwargs)
    _check_error(info.value, line, column)
    assert info.value.source == text


def test_deep_nesting_is_a_parse_error_not_a_recursion_error():
    text = "(" * 2000 + "s[0] >= 0" + ")" * 2000
    with pytest.raises(ParseError, match=r"nested too deeply to parse"):
        parse(text)
    assert parse("(" * 40 + "s[0] >= 0" + ")" * 40) == x


def test_parse_error_message_shows_the_offending_line_and_a_caret():
    text = "G[0,10] (x >= 0 &\n    speed <= 2)"
    with pytest.raises(ParseError) as info:
        parse(text, signals=["x"])
    assert str(info.value) == (
        "unknown name 'speed'; known: signals x (s[i] is channel i) (line 2, column 5)\n"
        "      speed <= 2)\n"
        "      ^"
    )
    assert info.value.message.startswith("unknown name 'speed'")


@pytest.mark.parametrize(
    ("kwargs", "error", "pattern"),
    [
        ({"signals": "xy"}, TypeError, r"signals must be a sequence of names or a mapping"),
        ({"signals": ["x", "x"]}, ValueError, r"name 'x' is given both as signal and as signal"),
        ({"signals": ["x", "2y"]}, ValueError, r"signal name must be an identifier, got '2y'"),
        ({"signals": ["G"]}, ValueError, r"signal name 'G' is a reserved word"),
        ({"signals": {"x": -1}}, ValueError, r"channel index of signal 'x' must be >= 0"),
        ({"signals": {"x": 1.0}}, TypeError, r"channel index of signal 'x' must be an int"),
        ({"signals": {"x": 0, "y": 0}}, ValueError, r"two signals share a channel index"),
        ({"signals": ["x"], "regions": {"x": GOAL}}, ValueError,
         r"name 'x' is given both as signal and as region"),
        ({"regions": {"goal": [[0, 1]]}}, TypeError, r"region 'goal' must be a Polytope"),
        ({"constants": {"a": "1"}}, TypeError, r"constant 'a' must be a number or a list"),
        ({"constants": {"a": [1, None]}}, TypeError, r"constant 'a' must be a number or a list"),
        ({"constants": {"a": float("nan")}}, ValueError, r"constant 'a' must be finite"),
        ({"constants": {"and": 1}}, ValueError, r"constant name 'and' is a reserved word"),
        ({"dt": 0.0}, ValueError, r"dt must be a finite number > 0, got 0.0"),
        ({"dt": float("inf")}, ValueError, r"dt must be a finite number > 0"),
        ({"dt": "0.1"}, TypeError, r"dt must be a number of seconds"),
    ],
)
def test_bad_arguments(kwargs, error, pattern):
    with pytest.raises(error, match=pattern):
        parse("true", **kwargs)


def test_text_must_be_a_string():
    with pytest.raises(TypeError, match=r"specification must be a str, got bytes"):
        parse(b"true")


def test_constants_accept_numpy_arrays():
    phi = parse("X(1:2,t) in [xs, ys]", constants={"xs": np.array(GOAL_XS), "ys": GOAL_YS})
    assert phi == Polytope.from_coordinate_lists(GOAL_XS, GOAL_YS).inside((0, 1))


# ---------------------------------------------------------------------------------------------
# Lexer


def test_tokens_positions_and_values():
    tokens = tokenize("G[0,1.5e1](x->y)%c\n&&!z")
    assert [(t.kind, t.text, t.position) for t in tokens] == [
        ("name", "G", 0), ("op", "[", 1), ("number", "0", 2), ("op", ",", 3),
        ("number", "1.5e1", 4), ("op", "]", 9), ("op", "(", 10), ("name", "x", 11),
        ("op", "->", 12), ("name", "y", 14), ("op", ")", 15), ("op", "&&", 19),
        ("op", "!", 21), ("name", "z", 22), ("end", "", 23),
    ]
    assert tokens[4].value == 15.0


def test_doctests_of_the_parser_modules():
    for module in (stljax.language.lexer, stljax.language.parser):
        result = doctest.testmod(module)
        assert result.failed == 0 and result.attempted > 0, module.__name__


def test_every_reserved_word_is_rejected_as_a_name():
    words = sorted(w for w in stljax.language.parser.RESERVED_WORDS if w.isidentifier())
    assert {"G", "F", "U", "R", "alw_", "ev_", "in", "inf", "true", "not"} <= set(words)
    for word in words:
        with pytest.raises(ValueError, match=re.escape(f"'{word}' is a reserved word")):
            parse("true", signals=[word])
