"""Parsing STL specifications into `Formula` trees.

Two syntaxes are accepted, and may be mixed:

* The paper's (Go-To-Goal and Multi-Waypoint examples)::

      alw (not(X(1:2,t) in [xs, ys]) and ev_[15,20](X(1:2,t) in [xg, yg]))

  ``alw_[a,b]`` / ``ev_[a,b]`` (also ``alw[a,b]``, ``ev[a,b]``), ``not``, ``and``, ``or``.
  ``X(i,t)`` is channel ``i`` of the state, **1-based** as in MATLAB; ``X(i:j,t)`` the channels
  ``i..j`` inclusive (``X(1:2,t)`` is channels 0 and 1). ``[xs, ys]`` is the convex hull of the
  points ``(xs[k], ys[k])``; ``xs`` and ``ys`` are names from ``constants`` or literal lists
  ``[0.1, 0.3, 0.3]`` (more lists give a region of higher dimension). Plain ``alw(...)`` without
  an interval means the whole signal, ``Always(phi, 0, None)``: the window runs from the time of
  evaluation to the last sample, whatever the signal's length. `stljax.language.horizon.horizon`
  counts
  such an unbounded operator as its start only (0 for plain ``alw``), since it needs no sample
  beyond the end of the signal.

* A conventional one: ``G[a,b]``, ``F[a,b]``, ``always[a,b]``, ``eventually[a,b]`` (without
  interval: unbounded), ``[a, inf]``, binary ``U[a,b]``/``until[a,b]`` and
  ``R[a,b]``/``release[a,b]`` (without interval: ``[0, inf]``), ``!``/``not``,
  ``&``/``&&``/``and``, ``|``/``||``/``or``, ``->``/``implies`` (right-associative), ``true``,
  ``false``, linear comparisons ``2*x - y + 0.5 >= 0``, ``3*(x - y) <= 1``, ``x/2 > y``, and
  memberships ``x in lane`` (1-D region) or ``(x, y) in goal``. Past-time operators with
  rtamt's spellings: ``O[a,b]``/``once[a,b]``, ``H[a,b]``/``historically[a,b]`` (without
  interval: back to the first sample), binary ``S[a,b]``/``since[a,b]`` and its dual
  ``trigger[a,b]``, and ``prev``/``Y`` (the previous sample, ``H[1,1]``: +inf at time 0, as
  rtamt's ``prev``).

Precedence, loosest first: ``->``, ``|``, ``&``, ``U``/``R``/``S`` (chaining them needs
parentheses), unary (``!`` and the temporal prefixes, whose operand is the next unary formula:
``G x >= 0 & y >= 0`` is ``(G(x >= 0)) & (y >= 0)``), comparisons and ``in``, then ``+ -``,
``* /`` and unary minus. Comments run from ``#`` or ``%`` to the end of the line.

Semantics of the pieces:

* ``lhs >= rhs`` and ``lhs > rhs`` are the `Predicate` with robustness ``lhs - rhs``;
  ``lhs <= rhs`` and ``lhs < rhs`` the one with robustness ``rhs - lhs``. Strict and non-strict
  comparisons give the same predicate: robustness semantics do not tell them apart (only the
  sign of the robustness at exactly 0 would differ, and it is 0 either way).
* ``s in P`` is ``P.inside(channels)`` (the conjunction of the face predicates, robustness the
  signed distance to the faces), and ``not(s in P)`` is ``Not`` of it.
* Channels are named by ``signals`` (``["x", "y"]`` or ``{"x": 0, "y": 1}``); ``s[i]``
  (0-based) is always accepted: it is what `stljax.language.printing.to_string` prints without
  names.
* Interval bounds are steps (whole numbers) unless ``dt`` is given; then they are seconds and
  must be multiples of ``dt``: ``ev_[15,20]`` with ``dt=0.1`` is steps ``[150, 200]``.

``parse(to_string(phi)) == phi`` for every formula built by hand, and
``parse(to_string(phi, names), signals=names) == phi``: an ``a op b op c`` chain gives one
n-ary node, and parentheses keep nested nodes nested. A parsed formula prints with the names
and seconds it was written in, ``parse(str(spec), signals=..., dt=...) == spec``.

>>> from stljax.language.parser import parse
>>> from stljax.language.regions import Polytope
>>> goal = Polytope.from_box([0.5, 0.5], [0.9, 0.9])
>>> phi = parse("G[0,10](x - y <= 1) & F[2,5] (x, y) in goal", signals=["x", "y"],
...             regions={"goal": goal})
>>> str(phi.operands[0])
'G[0,10](x - y <= 1.0)'
>>> str(parse("F[5,8](x >= 1)", signals=["x"], dt=0.1))  # seconds stay seconds
'F[5,8](x >= 1.0)'
"""

from __future__ import annotations

import math
import numbers
import re
from collections.abc import Mapping
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from stljax.errors import FormulaError
from stljax.errors import ParseError
from stljax.errors import RegionError
from stljax.language.formula import Always
from stljax.language.formula import And
from stljax.language.formula import Eventually
from stljax.language.formula import FalseF
from stljax.language.formula import Formula
from stljax.language.formula import Historically
from stljax.language.formula import Implies
from stljax.language.formula import Not
from stljax.language.formula import Once
from stljax.language.formula import Or
from stljax.language.formula import Predicate
from stljax.language.formula import Release
from stljax.language.formula import Since
from stljax.language.formula import SpecContext
from stljax.language.formula import Trigger
from stljax.language.formula import TrueF
from stljax.language.formula import Until
from stljax.language.formula import seconds_to_steps
from stljax.language.formula import show_value
from stljax.language.lexer import Token
from stljax.language.lexer import tokenize
from stljax.language.regions import Polytope

__all__ = ["RESERVED_WORDS", "parse"]

_NOT = ("!", "not")
_AND = ("&", "&&", "and")
_OR = ("|", "||", "or")
_IMPLIES = ("->", "implies")
_UNTIL = {
    "U": Until, "until": Until, "R": Release, "release": Release,
    "S": Since, "since": Since, "trigger": Trigger,
}
_PREFIX = {
    "G": Always, "always": Always, "alw": Always, "alw_": Always,
    "F": Eventually, "eventually": Eventually, "ev": Eventually, "ev_": Eventually,
    "O": Once, "once": Once, "H": Historically, "historically": Historically,
}
_PREVIOUS = ("prev", "Y")
_INTERVAL_REQUIRED = ("alw_", "ev_")
_RELATIONS = (">=", ">", "<=", "<")

RESERVED_WORDS = frozenset(
    {*_NOT, *_AND, *_OR, *_IMPLIES, *_UNTIL, *_PREFIX, *_PREVIOUS, "true", "false", "in",
     "inf"}
)
"""Words of the syntax that cannot name a signal, a region or a constant."""

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


# ---------------------------------------------------------------------------------------------
# Public entry point


def parse(
    text: str,
    *,
    signals: Sequence[str] | Mapping[str, int] | None = None,
    regions: Mapping[str, Polytope] | None = None,
    constants: Mapping[str, float | Sequence[float]] | None = None,
    dt: float | None = None,
) -> Formula:
    """Parse a specification (see the module docstring for the syntax).

    Args:
        text: the specification; newlines and comments allowed.
        signals: channel names, a sequence (name -> position) or a mapping name -> channel
            index. ``s[i]`` is accepted whatever is given; ``X(i:j,t)`` may not go beyond the
            declared channels.
        regions: name -> `Polytope`, for ``x in name``.
        constants: name -> number (usable in expressions and interval bounds) or list of
            numbers (coordinate lists of ``[xs, ys]`` regions).
        dt: sampling period in seconds. When given, interval bounds are seconds and are
            converted to steps; otherwise they are steps.

    Returns:
        The formula; time in steps. Its predicates carry the declared names and ``dt`` (a
        `stljax.language.formula.SpecContext`, ignored by equality): ``str(formula)`` prints them,
        and
        the robustness functions then require exactly the declared channel count.

    Raises:
        ParseError: the text is not a valid specification (message with line, column and a
            caret under the offending character).
        TypeError, ValueError: ``signals``, ``regions``, ``constants`` or ``dt`` is malformed.
    """
    if not isinstance(text, str):
        raise TypeError(f"the specification must be a str, got {type(text).__name__}")
    env = _Environment.build(signals, regions, constants, dt)
    parser = _Parser(text, env)
    try:
        return parser.parse()
    except RecursionError:
        raise parser.error(
            "the specification is nested too deeply to parse (Python's recursion limit)",
            parser.token.position,
        ) from None


# ---------------------------------------------------------------------------------------------
# Names given by the caller


@dataclass(frozen=True)
class _Environment:
    signals: dict[str, int]
    n_declared: int | None  # channel count declared by `signals` (None: no names given)
    regions: dict[str, Polytope]
    constants: dict[str, float | tuple[float, ...]]
    dt: float | None

    @property
    def context(self) -> SpecContext | None:
        """The context the predicates carry (None when neither signals nor dt were given)."""
        if self.n_declared is None and self.dt is None:
            return None
        signals = None
        if self.n_declared is not None:
            names: list[str | None] = [None] * self.n_declared
            for name, index in self.signals.items():
                names[index] = name
            signals = tuple(names)
        return SpecContext(signals, self.dt)

    @classmethod
    def build(cls, signals, regions, constants, dt) -> _Environment:
        names: dict[str, str] = {}

        def claim(name: object, what: str) -> str:
            if not isinstance(name, str) or not _NAME.match(name):
                raise ValueError(f"{what} name must be an identifier, got {name!r}")
            if name in RESERVED_WORDS:
                raise ValueError(f"{what} name {name!r} is a reserved word of the syntax")
            if name in names:
                raise ValueError(f"name {name!r} is given both as {names[name]} and as {what}")
            names[name] = what
            return name

        signal_map: dict[str, int] = {}
        if isinstance(signals, str):
            raise TypeError(f"signals must be a sequence of names or a mapping, got {signals!r}")
        if isinstance(signals, Mapping):
            for name, index in signals.items():
                if isinstance(index, bool) or not isinstance(index, numbers.Integral):
                    raise TypeError(f"channel index of signal {name!r} must be an int: {index!r}")
                if index < 0:
                    raise ValueError(f"channel index of signal {name!r} must be >= 0: {index}")
                signal_map[claim(name, "signal")] = int(index)
            if len(set(signal_map.values())) != len(signal_map):
                raise ValueError(f"two signals share a channel index: {dict(signals)}")
        elif signals is not None:
            for index, name in enumerate(signals):
                signal_map[claim(name, "signal")] = index
        n_declared = None if signals is None else max(signal_map.values(), default=-1) + 1

        region_map: dict[str, Polytope] = {}
        for name, region in (regions or {}).items():
            if not isinstance(region, Polytope):
                raise TypeError(
                    f"region {name!r} must be a Polytope, got {type(region).__name__}"
                )
            region_map[claim(name, "region")] = region

        constant_map: dict[str, float | tuple[float, ...]] = {}
        for name, value in (constants or {}).items():
            claim(name, "constant")
            constant_map[name] = _constant_value(name, value)

        if dt is not None:
            if isinstance(dt, bool) or not isinstance(dt, numbers.Real):
                raise TypeError(f"dt must be a number of seconds, got {show_value(dt)}")
            if not (math.isfinite(dt) and dt > 0):
                raise ValueError(f"dt must be a finite number > 0, got {show_value(dt)}")
            dt = float(dt)
        return cls(signal_map, n_declared, region_map, constant_map, dt)

    def known(self) -> str:
        parts = []
        if self.signals:
            parts.append("signals " + ", ".join(self.signals))
        if self.constants:
            parts.append("constants " + ", ".join(self.constants))
        if self.regions:
            parts.append("regions " + ", ".join(self.regions))
        known = "; ".join(parts) if parts else "no names were given"
        return f"known: {known} (s[i] is channel i)"


def _constant_value(name: str, value: object) -> float | tuple[float, ...]:
    def number(v: object) -> float:
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            raise TypeError(
                f"constant {name!r} must be a number or a list of numbers: {show_value(value)}"
            )
        if not math.isfinite(v):
            raise ValueError(f"constant {name!r} must be finite, got {show_value(value)}")
        return float(v)

    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        return number(value)
    if isinstance(value, np.ndarray) and value.ndim == 1:
        return tuple(number(v) for v in value.tolist())
    if isinstance(value, Sequence) and not isinstance(value, str):
        return tuple(number(v) for v in value)
    raise TypeError(
        f"constant {name!r} must be a number or a list of numbers, got {show_value(value)}"
    )


# ---------------------------------------------------------------------------------------------
# Values built while parsing


@dataclass
class _Linear:
    """Affine expression ``sum(terms[ch] * s[ch]) + constant``."""

    terms: dict[int, float]
    constant: float

    def scaled(self, factor: float) -> _Linear:
        return _Linear({ch: c * factor for ch, c in self.terms.items()}, self.constant * factor)

    def plus(self, other: _Linear, sign: float) -> _Linear:
        terms = dict(self.terms)
        for ch, c in other.terms.items():
            terms[ch] = terms.get(ch, 0.0) + sign * c
        return _Linear(terms, self.constant + sign * other.constant)

    def channel(self) -> int | None:
        """The channel if this is a bare reference ``s[ch]``, else None."""
        if len(self.terms) == 1 and self.constant == 0.0:
            ((ch, c),) = self.terms.items()
            if c == 1.0:
                return ch
        return None


@dataclass(frozen=True)
class _Channels:
    """A vector of channels: ``X(1:2,t)`` or ``(x, y)``; only usable with ``in``."""

    indices: tuple[int, ...]


@dataclass(frozen=True)
class _Item:
    value: Formula | _Linear | _Channels
    start: int  # position of its first character
    end: int  # position just after its last character


# ---------------------------------------------------------------------------------------------
# Recursive descent


class _Parser:
    def __init__(self, source: str, env: _Environment) -> None:
        self.source = source
        self.env = env
        self.tokens = tokenize(source)
        self.index = 0

    # -- token helpers ------------------------------------------------------------------------

    @property
    def token(self) -> Token:
        return self.tokens[self.index]

    def at(self, *texts: str) -> bool:
        return self.token.kind in ("op", "name") and self.token.text in texts

    def advance(self) -> Token:
        token = self.token
        self.index = min(self.index + 1, len(self.tokens) - 1)
        return token

    def last_end(self) -> int:
        previous = self.tokens[self.index - 1]
        return previous.position + len(previous.text)

    def error(self, message: str, position: int) -> ParseError:
        return ParseError(message, self.source, position)

    def expect(self, text: str, context: str) -> Token:
        if not self.at(text):
            raise self.error(
                f"expected {text!r} {context}, got {self.token.describe()}", self.token.position
            )
        return self.advance()

    def item(self, value: Formula | _Linear | _Channels, start: int) -> _Item:
        return _Item(value, start, self.last_end())

    def text_of(self, item: _Item) -> str:
        return " ".join(self.source[item.start : item.end].split())

    # -- formulas ---------------------------------------------------------------------------

    def parse(self) -> Formula:
        if self.token.kind == "end":
            raise self.error("empty specification (nothing but spaces or comments)", 0)
        result = self.implies()
        if self.token.kind != "end":
            raise self.error(
                f"unexpected {self.token.describe()} after the end of the formula "
                f"(missing operator?)",
                self.token.position,
            )
        return self.formula(result)

    def formula(self, item: _Item) -> Formula:
        if isinstance(item.value, Formula):
            return item.value
        if isinstance(item.value, _Linear):
            raise self.error(
                f"expected a formula, got the arithmetic expression {self.text_of(item)!r} "
                f"(compare it with >=, <=, > or <)",
                item.start,
            )
        raise self.error(
            f"expected a formula, got the channels {self.text_of(item)!r} "
            f"(use them as '... in region')",
            item.start,
        )

    def implies(self) -> _Item:
        left = self.disjunction()
        if not self.at(*_IMPLIES):
            return left
        self.advance()
        right = self.implies()
        return self.item(Implies(self.formula(left), self.formula(right)), left.start)

    def disjunction(self) -> _Item:
        items = [self.conjunction()]
        while self.at(*_OR):
            self.advance()
            items.append(self.conjunction())
        if len(items) == 1:
            return items[0]
        return self.item(Or(tuple(self.formula(i) for i in items)), items[0].start)

    def conjunction(self) -> _Item:
        items = [self.binary_temporal()]
        while self.at(*_AND):
            self.advance()
            items.append(self.binary_temporal())
        if len(items) == 1:
            return items[0]
        return self.item(And(tuple(self.formula(i) for i in items)), items[0].start)

    def binary_temporal(self) -> _Item:
        left = self.unary()
        if not self.at(*_UNTIL):
            return left
        kind = _UNTIL[self.advance().text]
        start, end = self.interval() if self.at("[") else (0, None)
        right = self.unary()
        if self.at(*_UNTIL):
            raise self.error(
                f"chained {self.token.text!r} is ambiguous: add parentheses", self.token.position
            )
        value = kind(self.formula(left), self.formula(right), start, end)
        return self.item(value, left.start)

    def unary(self) -> _Item:
        token = self.token
        if self.at(*_NOT):
            self.advance()
            return self.item(Not(self.formula(self.unary())), token.position)
        if token.kind == "name" and token.text in _PREFIX:
            self.advance()
            if self.at("["):
                start, end = self.interval()
            elif token.text in _INTERVAL_REQUIRED:
                raise self.error(
                    f"expected an interval '[a,b]' after {token.text!r}, got "
                    f"{self.token.describe()}",
                    self.token.position,
                )
            else:
                start, end = 0, None
            child = self.formula(self.unary())
            return self.item(_PREFIX[token.text](child, start, end), token.position)
        if token.kind == "name" and token.text in _PREVIOUS:
            self.advance()
            if self.at("["):
                raise self.error(
                    f"{token.text!r} takes no interval (it is the previous sample; use "
                    f"O[a,b] or H[a,b] for a window)",
                    self.token.position,
                )
            child = self.formula(self.unary())
            return self.item(Historically(child, 1, 1), token.position)
        return self.comparison()

    def interval(self) -> tuple[int, int | None]:
        opener = self.expect("[", "to open an interval")
        start_token = self.token
        start = self.bound(allow_inf=False)
        self.expect(",", "between the bounds of an interval")
        end = self.bound(allow_inf=True)
        self.expect("]", "to close an interval")
        if end is not None and start > end:
            text = self.source[opener.position : self.last_end()]
            raise self.error(
                f"empty interval {text}: its start is after its end ({start} > {end} steps)",
                start_token.position,
            )
        return start, end

    def bound(self, *, allow_inf: bool) -> int | None:
        token = self.token
        if self.at("-"):
            self.advance()
            number = self.token.text if self.token.kind in ("number", "name") else ""
            raise self.error(
                f"interval bounds must be >= 0, got -{number}".rstrip(), token.position
            )
        if token.kind == "number":
            value = _number(token)
        elif token.kind == "name" and token.text == "inf":
            if not allow_inf:
                raise self.error("an interval cannot start at inf", token.position)
            self.advance()
            return None
        elif token.kind == "name" and token.text in self.env.constants:
            value = self.env.constants[token.text]
            if isinstance(value, tuple):
                raise self.error(
                    f"constant {token.text!r} is a list, not a number (interval bound)",
                    token.position,
                )
            if value < 0:
                raise self.error(
                    f"interval bounds must be >= 0, got {token.text} = {value!r}", token.position
                )
        elif token.kind == "name" and token.text not in RESERVED_WORDS:
            raise self.unknown_name(token)
        else:
            raise self.error(
                f"expected an interval bound (a number, a constant or inf), got "
                f"{token.describe()}",
                token.position,
            )
        self.advance()
        return self.steps(value, token)

    def steps(self, value: float, token: Token) -> int:
        dt = self.env.dt
        label = token.text if token.kind == "number" else f"{token.text} = {value!r}"
        if dt is None:
            if not float(value).is_integer():
                raise self.error(
                    f"interval bound {label} is not a whole number of steps (bounds are "
                    f"steps unless dt is given)",
                    token.position,
                )
            return int(value)
        steps = seconds_to_steps(value, dt)
        if steps is None:
            raise self.error(
                f"interval bound {label} s is not a multiple of dt = {dt!r} s",
                token.position,
            )
        return steps

    # -- comparisons and memberships ------------------------------------------------------------

    def comparison(self) -> _Item:
        left = self.additive()
        if self.at(*_RELATIONS):
            relation = self.advance()
            right = self.additive()
            lhs, rhs = self.linear(left), self.linear(right)
            greater = relation.text in (">=", ">")
            robustness = lhs.plus(rhs, -1.0) if greater else rhs.plus(lhs, -1.0)
            item = self.item(self.predicate(robustness, left.start), left.start)
            if self.at(*_RELATIONS):
                raise self.error(
                    "chained comparisons are not supported: write 'a <= x & x <= b'",
                    self.token.position,
                )
            return item
        if self.at("in"):
            self.advance()
            channels = self.channels(left)
            region_start = self.token.position
            region, name = self.region()
            if region.dim != len(channels):
                raise self.error(
                    f"region {name} is {region.dim}-D but {self.text_of(left)!r} has "
                    f"{len(channels)} channel{'s' if len(channels) != 1 else ''}",
                    region_start,
                )
            return self.item(region.inside(channels, context=self.env.context), left.start)
        return left

    def predicate(self, robustness: _Linear, start: int) -> Predicate:
        terms = {ch: c for ch, c in robustness.terms.items() if c != 0.0}
        text = " ".join(self.source[start : self.last_end()].split())
        if not terms:
            raise self.error(f"comparison {text!r} has no signal in it", start)
        channels = tuple(terms)
        try:
            return Predicate(
                channels,
                tuple(terms[ch] for ch in channels),
                0.0 - robustness.constant,  # no -0.0
                name=text,
                context=self.env.context,
            )
        except FormulaError as exc:
            raise self.error(f"invalid comparison {text!r}: {exc}", start) from None

    def channels(self, item: _Item, *, tuple_element: bool = False) -> tuple[int, ...]:
        if isinstance(item.value, _Channels):
            return item.value.indices
        if isinstance(item.value, _Linear) and item.value.channel() is not None:
            return (item.value.channel(),)
        if tuple_element:
            message = "an element of a tuple (x, y) must be a signal"
        else:
            message = "the left of 'in' must be a signal, a tuple of signals or X(i:j,t)"
        raise self.error(f"{message}, got {self.text_of(item)!r}", item.start)

    def region(self) -> tuple[Polytope, str]:
        token = self.token
        if self.at("["):
            return self.literal_region()
        if token.kind == "name" and token.text in self.env.regions:
            self.advance()
            return self.env.regions[token.text], repr(token.text)
        if token.kind == "name" and token.text in self.env.constants:
            raise self.error(
                f"{token.text!r} is a constant, not a region (write [xs, ys] for the hull of "
                f"coordinate lists)",
                token.position,
            )
        if token.kind == "name" and token.text not in RESERVED_WORDS:
            known = ", ".join(self.env.regions) if self.env.regions else "none were given"
            raise self.error(
                f"unknown region {token.text!r} (known regions: {known})", token.position
            )
        raise self.error(
            f"expected a region (a name or [xs, ys]) after 'in', got {token.describe()}",
            token.position,
        )

    def literal_region(self) -> tuple[Polytope, str]:
        opener = self.advance()
        lists = [self.coordinate_list()]
        while self.at(","):
            self.advance()
            lists.append(self.coordinate_list())
        self.expect("]", "to close the region's coordinate lists")
        name = " ".join(self.source[opener.position : self.last_end()].split())
        lengths = sorted({len(values) for values in lists})
        if len(lengths) > 1:
            raise self.error(
                f"the coordinate lists of region {name} have different lengths {lengths}",
                opener.position,
            )
        try:
            if len(lists) == 2:
                region = Polytope.from_coordinate_lists(*lists, name=name)
            else:
                region = Polytope.from_vertices(np.array(lists).T, name=name)
        except RegionError as exc:
            raise self.error(f"invalid region: {exc}", opener.position) from None
        return region, name

    def coordinate_list(self) -> tuple[float, ...]:
        token = self.token
        if token.kind == "name" and token.text in self.env.constants:
            self.advance()
            value = self.env.constants[token.text]
            if not isinstance(value, tuple):
                raise self.error(
                    f"constant {token.text!r} is a number, not a list of coordinates",
                    token.position,
                )
            return value
        if token.kind == "name" and token.text not in RESERVED_WORDS:
            raise self.unknown_name(token)
        self.expect("[", "or a constant name for a list of coordinates")
        values = [self.coordinate()]
        while self.at(","):
            self.advance()
            values.append(self.coordinate())
        self.expect("]", "to close a list of coordinates")
        return tuple(values)

    def coordinate(self) -> float:
        sign = 1.0
        while self.at("-", "+"):
            sign = -sign if self.advance().text == "-" else sign
        token = self.token
        if token.kind == "number":
            self.advance()
            return sign * _number(token)
        if token.kind == "name" and token.text in self.env.constants:
            value = self.env.constants[token.text]
            if isinstance(value, tuple):
                raise self.error(
                    f"constant {token.text!r} is a list, not a number", token.position
                )
            self.advance()
            return sign * value
        if token.kind == "name" and token.text not in RESERVED_WORDS:
            raise self.unknown_name(token)
        raise self.error(f"expected a coordinate, got {token.describe()}", token.position)

    # -- arithmetic -------------------------------------------------------------------------

    def linear(self, item: _Item) -> _Linear:
        if isinstance(item.value, _Linear):
            return item.value
        if isinstance(item.value, _Channels):
            raise self.error(
                f"channels {self.text_of(item)!r} can only be used with 'in' (use X(i,t) "
                f"for one channel)",
                item.start,
            )
        raise self.error(
            f"expected an arithmetic expression, got the formula {self.text_of(item)!r}",
            item.start,
        )

    def additive(self) -> _Item:
        left = self.multiplicative()
        while self.at("+", "-"):
            sign = 1.0 if self.advance().text == "+" else -1.0
            right = self.multiplicative()
            value = self.linear(left).plus(self.linear(right), sign)
            left = self.item(value, left.start)
        return left

    def multiplicative(self) -> _Item:
        left = self.signed()
        while self.at("*", "/"):
            operator = self.advance()
            right = self.signed()
            a, b = self.linear(left), self.linear(right)
            if operator.text == "*":
                if a.terms and b.terms:
                    raise self.error(
                        f"not linear: {self.text_of(left)!r} * {self.text_of(right)!r} is a "
                        f"product of two signals",
                        operator.position,
                    )
                value = b.scaled(a.constant) if not a.terms else a.scaled(b.constant)
            else:
                if b.terms:
                    raise self.error(
                        f"not linear: division by the signal expression {self.text_of(right)!r}",
                        operator.position,
                    )
                if b.constant == 0.0:
                    raise self.error("division by zero", right.start)
                value = _Linear(
                    {ch: c / b.constant for ch, c in a.terms.items()}, a.constant / b.constant
                )
            left = self.item(value, left.start)
        return left

    def signed(self) -> _Item:
        if self.at("-", "+"):
            token = self.advance()
            operand = self.signed()
            value = self.linear(operand)
            return self.item(value.scaled(-1.0) if token.text == "-" else value, token.position)
        return self.atom()

    def atom(self) -> _Item:
        token = self.token
        if token.kind == "number":
            self.advance()
            return self.item(_Linear({}, _number(token)), token.position)
        if self.at("("):
            return self.parenthesised()
        if token.kind == "name":
            return self.name()
        raise self.error(
            f"expected a formula or an expression, got {token.describe()}", token.position
        )

    def parenthesised(self) -> _Item:
        opener = self.advance()
        first = self.implies()
        if not self.at(","):
            self.expect(")", f"to close the '(' at column {self._column(opener.position)}")
            return self.item(first.value, opener.position)
        indices = list(self.channels(first, tuple_element=True))
        while self.at(","):
            self.advance()
            element = self.implies()
            for ch in self.channels(element, tuple_element=True):
                if ch in indices:
                    raise self.error(
                        f"channel {self.text_of(element)!r} appears twice in the tuple",
                        element.start,
                    )
                indices.append(ch)
        self.expect(")", "to close the tuple of signals")
        return self.item(_Channels(tuple(indices)), opener.position)

    def name(self) -> _Item:
        token = self.advance()
        text = token.text
        if text == "true":
            return self.item(TrueF(context=self.env.context), token.position)
        if text == "false":
            return self.item(FalseF(context=self.env.context), token.position)
        if text == "s" and self.at("["):
            return self.indexed_channel(token)
        if text == "X" and self.at("("):
            return self.state_slice(token)
        if text in self.env.signals:
            return self.item(_Linear({self.env.signals[text]: 1.0}, 0.0), token.position)
        if text in self.env.constants:
            value = self.env.constants[text]
            if isinstance(value, tuple):
                raise self.error(
                    f"constant {text!r} is a list; lists only give region coordinates "
                    f"([xs, ys])",
                    token.position,
                )
            return self.item(_Linear({}, value), token.position)
        if text in self.env.regions:
            raise self.error(
                f"region {text!r} can only be used after 'in' (as in 'x in {text}')",
                token.position,
            )
        if text in RESERVED_WORDS:
            raise self.error(
                f"expected a formula or an expression, got {token.describe()}", token.position
            )
        raise self.unknown_name(token)

    def indexed_channel(self, token: Token) -> _Item:
        self.advance()  # '['
        index = self.token
        if index.kind != "number" or not _number(index).is_integer():
            raise self.error(
                f"channel index in s[...] must be a whole number >= 0, got {index.describe()}",
                index.position,
            )
        self.advance()
        self.expect("]", "to close s[...]")
        return self.item(_Linear({int(_number(index)): 1.0}, 0.0), token.position)

    def state_slice(self, token: Token) -> _Item:
        self.advance()  # '('
        first = self.one_based_index()
        last = first
        is_slice = self.at(":")
        if is_slice:
            self.advance()
            last_token = self.token
            last = self.one_based_index()
            if last < first:
                raise self.error(f"empty channel slice X({first}:{last},t)", last_token.position)
        self.expect(",", "and the time 't' in X(i,t)")
        time = self.token
        if not (time.kind == "name" and time.text == "t"):
            raise self.error(
                f"expected the time 't' in X(i,t), got {time.describe()}", time.position
            )
        self.advance()
        self.expect(")", "to close X(i,t)")
        if not is_slice:
            return self.item(_Linear({first - 1: 1.0}, 0.0), token.position)
        return self.item(_Channels(tuple(range(first - 1, last))), token.position)

    def one_based_index(self) -> int:
        token = self.token
        if token.kind != "number" or not _number(token).is_integer():
            raise self.error(
                f"channel index in X(...) must be a whole number >= 1, got {token.describe()}",
                token.position,
            )
        index = int(_number(token))
        if index < 1:
            raise self.error(
                f"channel indices in X(...) are 1-based (MATLAB style): X(1,t) is the first "
                f"channel, got {index}",
                token.position,
            )
        declared = self.env.n_declared
        if declared is not None and index > declared:
            raise self.error(
                f"channel X({index},t) is beyond the {declared} declared signals "
                f"({', '.join(self.env.signals)})",
                token.position,
            )
        self.advance()
        return index

    def unknown_name(self, token: Token) -> ParseError:
        return self.error(f"unknown name {token.text!r}; {self.env.known()}", token.position)

    def _column(self, position: int) -> int:
        return position - (self.source.rfind("\n", 0, position) + 1) + 1


def _number(token: Token) -> float:
    """The value of a ``"number"`` token (0.0 for any other token)."""
    return 0.0 if token.value is None else token.value
