"""The STL formula language: immutable, hashable AST nodes, builders and negation normal form.

Time inside a formula is in integer steps. Intervals are closed, ``[start, end]`` with
``0 <= start <= end``, relative to the time of evaluation ``t``: ``[t+start, t+end]`` for the
future-time operators (always, eventually, until, release), ``[t-end, t-start]`` for the
past-time ones (once, historically, since, trigger; ``prev`` is ``H[1,1]``). ``end=None``
means unbounded: a future window reaches the last sample of the signal (or of the planning
horizon), a past window the first sample. A past window is clipped at time 0, and an empty
window gives the identity of its min/max (as rtamt).

A `Predicate` is the linear inequality ``sum_i coefficients[i] * s[channels[i]] - bound >= 0``;
its robustness is the left-hand side. The predicates that `stljax.parse` builds also carry a
`SpecContext` (the declared signal names and ``dt``), which equality and hashing ignore: it lets
``str(spec)`` print the names and seconds the user wrote, and the robustness functions check
that a signal has exactly the declared channels (`spec_context`).

>>> from stljax.language.formula import Predicate, always, eventually
>>> near_wall = Predicate(channels=(0,), coefficients=(1.0,), bound=0.5)
>>> spec = always(~near_wall) & eventually(near_wall, 2, 5)
>>> str(spec)
'(G(!(s[0] >= 0.5)) & F[2,5](s[0] >= 0.5))'
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable
from collections.abc import Iterator
from collections.abc import Sequence
from dataclasses import dataclass
from dataclasses import field

from stljax.errors import FormulaError
from stljax.errors import SignalError

_DT_TOLERANCE = 1e-9  # relative: how close to a multiple of dt a bound in seconds must be


class Formula:
    """Base class of every node. Supports ``&`` (and), ``|`` (or), ``~`` (not)."""

    __slots__ = ()

    @property
    def children(self) -> tuple[Formula, ...]:
        return ()

    def __and__(self, other: Formula) -> Formula:
        return conj(self, _check_formula(other, "&"))

    def __or__(self, other: Formula) -> Formula:
        return disj(self, _check_formula(other, "|"))

    def __invert__(self) -> Formula:
        return Not(self)

    def implies(self, other: Formula) -> Formula:
        return Implies(self, _check_formula(other, "implies"))

    def __str__(self) -> str:
        from stljax.language.printing import to_string

        return to_string(self)


def show_value(value: object) -> str:
    """How messages show a value: a NumPy or JAX scalar as the Python number (``0.2``, never
    ``np.float64(0.2)``), anything else by its ``repr``."""
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        return repr(int(value))
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        return repr(float(value))
    if getattr(value, "shape", None) == () and getattr(value, "dtype", None) is not None:
        try:
            return show_value(value.item())  # 0-d NumPy or JAX arrays
        except (TypeError, ValueError, AttributeError):
            pass
    return repr(value)


@dataclass(frozen=True)
class SpecContext:
    """What `stljax.parse` was told about a specification, kept on the predicates it builds.

    Attributes:
        signals: the declared name of each channel, ``None`` for a channel without a name (a
            mapping with gaps); ``None`` when no names were declared. ``len(signals)`` is the
            declared channel count.
        dt: the sampling period in seconds when interval bounds were written in seconds, else
            ``None`` (bounds in steps).
    """

    signals: tuple[str | None, ...] | None = None
    dt: float | None = None

    @property
    def n_declared(self) -> int | None:
        """The declared channel count (``None``: no signals declared)."""
        return None if self.signals is None else len(self.signals)

    def names(self) -> str:
        """The declared names for messages: ``x, y, v``."""
        signals = self.signals or ()
        return ", ".join(name or f"s[{i}]" for i, name in enumerate(signals))


def shared_context(leaves: Iterable[Predicate | TrueF | FalseF]) -> SpecContext | None:
    """The context that every leaf carrying one agrees on, else ``None`` (no leaf carries one,
    or two carry different ones). Leaves built by hand carry none."""
    found: SpecContext | None = None
    for leaf in leaves:
        context = leaf.context
        if context is None:
            continue
        if found is not None and context != found:
            return None
        found = context
    return found


def spec_context(formula: Formula) -> SpecContext | None:
    """The `SpecContext` of a formula built by `stljax.parse` (see `shared_context`)."""
    return shared_context(
        node for node in walk(formula) if isinstance(node, Predicate | TrueF | FalseF)
    )


def check_channels(n: int, formula: Formula | Iterable[Predicate], where: str = "") -> int:
    """The channel count ``formula`` reads, after checking a signal of ``n`` channels.

    One rule for the API and the command line: a formula parsed with declared signals (its
    `SpecContext`) needs exactly the declared channels; any other formula at least the
    channels it reads.

    Args:
        n: the signal's channel count.
        formula: the formula, or its predicates.
        where: appended to the messages (e.g. the signal's shape or file).

    Raises:
        SignalError: naming both counts (and the declared names).
    """
    preds = tuple(
        (node for node in walk(formula) if isinstance(node, Predicate))
        if isinstance(formula, Formula) else formula
    )
    needed = max((p.n_channels for p in preds), default=0)
    context = shared_context(preds)
    declared = None if context is None else context.n_declared
    if declared is not None and needed > declared:
        raise SignalError(
            f"formula reads channel {needed - 1}, beyond the {declared} declared signals "
            f"({context.names()}){where}"
        )
    if declared is not None and n != declared:
        raise SignalError(
            f"signal has {n} channels but the formula was parsed with {declared} declared "
            f"signals ({context.names()}){where}"
        )
    if n < needed:
        raise SignalError(
            f"formula reads channel {needed - 1}, so it needs {needed} channels, but the "
            f"signal has {n}{where}"
        )
    return needed


def seconds_to_steps(seconds: float, dt: float) -> int | None:
    """``seconds / dt`` as a whole number of steps, or ``None`` when ``seconds`` is not a
    multiple of ``dt`` (to a relative tolerance of 1e-9, the parser's rule)."""
    ratio = seconds / dt
    steps = round(ratio)
    if abs(ratio - steps) > _DT_TOLERANCE * max(1.0, abs(ratio)):
        return None
    return int(steps)


def steps_to_seconds_text(steps: int, dt: float) -> str:
    """The shortest decimal text of ``steps * dt`` seconds that `seconds_to_steps` reads back
    as ``steps`` (``50`` steps at ``dt = 0.1`` is ``"5"``)."""
    seconds = steps * dt
    for digits in range(1, 18):
        text = repr(float(f"{seconds:.{digits}g}"))  # "50.0", not "5e+01"
        if seconds_to_steps(float(text), dt) == steps:
            return text[:-2] if text.endswith(".0") else text
    return repr(seconds)


def _check_formula(value: object, operator: str) -> Formula:
    if not isinstance(value, Formula):
        raise TypeError(f"operand of {operator!r} must be a Formula, got {type(value).__name__}")
    return value


def _check_step(value: object, what: str) -> int:
    if isinstance(value, bool):
        raise FormulaError(f"{what} must be an integer number of steps, got {value!r}")
    if not isinstance(value, numbers.Integral):
        if isinstance(value, numbers.Real) and float(value).is_integer():
            return int(value)
        raise FormulaError(
            f"{what} must be an integer number of steps, got {show_value(value)}"
        )
    return int(value)


def _check_real(value: object, what: str) -> float:
    if not isinstance(value, bool | str | bytes):
        try:
            return float(value)  # also NumPy and 0-d JAX scalars
        except (TypeError, ValueError):
            pass
    raise FormulaError(f"{what} must be a real number, got {show_value(value)}")


def _check_interval(start: object, end: object) -> tuple[int, int | None]:
    a = _check_step(start, "interval start")
    if a < 0:
        raise FormulaError(f"interval start must be >= 0, got {a}")
    if end is None:
        return a, None
    b = _check_step(end, "interval end")
    if b < a:
        raise FormulaError(f"interval end must be >= start, got [{a},{b}]")
    return a, b


@dataclass(frozen=True)
class TrueF(Formula):
    """The constant true: robustness +inf. ``context`` as for `Predicate`."""

    context: SpecContext | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class FalseF(Formula):
    """The constant false: robustness -inf. ``context`` as for `Predicate`."""

    context: SpecContext | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class Predicate(Formula):
    """Linear predicate ``coefficients · s[channels] - bound >= 0``.

    Attributes:
        channels: indices of the signal channels used, distinct, >= 0.
        coefficients: one finite coefficient per channel, not all zero.
        bound: finite right-hand side.
        name: optional label for diagnostics; ignored by equality and hashing.
        context: the `SpecContext` of the specification `stljax.parse` built it from (names
            and dt, for printing and channel checks); ignored by equality, hashing and repr.
    """

    channels: tuple[int, ...]
    coefficients: tuple[float, ...]
    bound: float = 0.0
    name: str | None = field(default=None, compare=False)
    context: SpecContext | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        channels = tuple(_check_step(c, "channel index") for c in self.channels)
        coefficients = tuple(_check_real(c, "predicate coefficient") for c in self.coefficients)
        if not channels:
            raise FormulaError("a predicate needs at least one channel")
        if len(channels) != len(coefficients):
            raise FormulaError(
                f"predicate has {len(channels)} channels but {len(coefficients)} coefficients"
            )
        if min(channels) < 0:
            raise FormulaError(f"channel indices must be >= 0, got {channels}")
        if len(set(channels)) != len(channels):
            raise FormulaError(f"channel indices must be distinct, got {channels}")
        if not all(math.isfinite(c) for c in coefficients):
            raise FormulaError(f"predicate coefficients must be finite, got {coefficients}")
        if all(c == 0.0 for c in coefficients):
            raise FormulaError("predicate coefficients are all zero")
        if self.context is not None and not isinstance(self.context, SpecContext):
            raise TypeError(f"context must be a SpecContext, got {type(self.context).__name__}")
        bound = _check_real(self.bound, "predicate bound")
        if not math.isfinite(bound):
            raise FormulaError(f"predicate bound must be finite, got {bound!r}")
        # Canonical order by channel so equal inequalities compare equal.
        order = sorted(range(len(channels)), key=channels.__getitem__)
        object.__setattr__(self, "channels", tuple(channels[i] for i in order))
        object.__setattr__(self, "coefficients", tuple(coefficients[i] for i in order))
        object.__setattr__(self, "bound", bound)

    @property
    def n_channels(self) -> int:
        """Smallest channel count a signal needs for this predicate."""
        return max(self.channels) + 1

    def negated(self) -> Predicate:
        """The predicate whose robustness is minus this one's."""
        name = None if self.name is None else f"!{self.name}"
        return Predicate(
            self.channels, tuple(-c for c in self.coefficients), -self.bound, name=name,
            context=self.context,
        )


@dataclass(frozen=True)
class Not(Formula):
    """Negation: robustness ``-rho(child)``."""

    child: Formula

    def __post_init__(self) -> None:
        _check_formula(self.child, "Not")

    @property
    def children(self) -> tuple[Formula, ...]:
        return (self.child,)


def _check_operands(kind: str, operands: Sequence[Formula]) -> tuple[Formula, ...]:
    operands = tuple(operands)
    if len(operands) < 2:
        raise FormulaError(f"{kind} needs at least 2 operands, got {len(operands)}")
    for op in operands:
        _check_formula(op, kind)
    return operands


@dataclass(frozen=True)
class And(Formula):
    """n-ary conjunction: robustness is the min over its operands."""

    operands: tuple[Formula, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "operands", _check_operands("And", self.operands))

    @property
    def children(self) -> tuple[Formula, ...]:
        return self.operands


@dataclass(frozen=True)
class Or(Formula):
    """n-ary disjunction: robustness is the max over its operands."""

    operands: tuple[Formula, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "operands", _check_operands("Or", self.operands))

    @property
    def children(self) -> tuple[Formula, ...]:
        return self.operands


@dataclass(frozen=True)
class Implies(Formula):
    """Implication ``left -> right``, i.e. ``!left | right``."""

    left: Formula
    right: Formula

    def __post_init__(self) -> None:
        _check_formula(self.left, "Implies")
        _check_formula(self.right, "Implies")

    @property
    def children(self) -> tuple[Formula, ...]:
        return (self.left, self.right)


@dataclass(frozen=True)
class _Temporal(Formula):
    """A unary temporal operator over ``[start, end]`` steps (``end=None``: unbounded)."""

    child: Formula
    start: int = 0
    end: int | None = None

    def __post_init__(self) -> None:
        _check_formula(self.child, type(self).__name__)
        a, b = _check_interval(self.start, self.end)
        object.__setattr__(self, "start", a)
        object.__setattr__(self, "end", b)

    @property
    def children(self) -> tuple[Formula, ...]:
        return (self.child,)


@dataclass(frozen=True)
class Always(_Temporal):
    """``G[start,end] child``: robustness is the min of ``rho(child)`` over ``[t+start, t+end]``."""


@dataclass(frozen=True)
class Eventually(_Temporal):
    """``F[start,end] child``: robustness is the max of ``rho(child)`` over ``[t+start, t+end]``."""


@dataclass(frozen=True)
class _Binary(Formula):
    left: Formula
    right: Formula
    start: int = 0
    end: int | None = None

    def __post_init__(self) -> None:
        _check_formula(self.left, type(self).__name__)
        _check_formula(self.right, type(self).__name__)
        a, b = _check_interval(self.start, self.end)
        object.__setattr__(self, "start", a)
        object.__setattr__(self, "end", b)

    @property
    def children(self) -> tuple[Formula, ...]:
        return (self.left, self.right)


@dataclass(frozen=True)
class Until(_Binary):
    """``left U[start,end] right``.

    rho(t) = max over t' in [t+start, t+end] of min(rho_right(t'), min over t'' in [t, t'] of
    rho_left(t'')). The kernels also offer the convention with t'' in [t, t'-1] (rtamt, stlpy).
    """


@dataclass(frozen=True)
class Release(_Binary):
    """``left R[start,end] right``, the dual of until: ``!(!left U[start,end] !right)``.

    rho(t) = min over t' in [t+start, t+end] of max(rho_right(t'), max over t'' in [t, t'] of
    rho_left(t'')). It exists so that negation normal form needs no `Not` above an until.
    """


@dataclass(frozen=True)
class Once(_Temporal):
    """``O[start,end] child``: robustness is the max of ``rho(child)`` over ``[t-end, t-start]``.

    The window is clipped at the first sample (``end=None``: back to time 0); an empty window
    (``t < start``) gives -inf, the identity of max (as rtamt)."""


@dataclass(frozen=True)
class Historically(_Temporal):
    """``H[start,end] child``: robustness is the min of ``rho(child)`` over ``[t-end, t-start]``.

    The window is clipped at the first sample; an empty window gives +inf. ``prev child`` is
    ``H[1,1] child``: the previous sample, +inf at time 0 (rtamt's ``prev``)."""


@dataclass(frozen=True)
class Since(_Binary):
    """``left S[start,end] right``, the past mirror of until.

    rho(t) = max over t' in [t-end, t-start], t' >= 0, of min(rho_right(t'), min over t'' in
    [t', t] of rho_left(t'')). With the kernels' ``until="strict"`` convention t'' runs over
    ``(t', t]`` (rtamt's since). An empty window gives -inf.
    """


@dataclass(frozen=True)
class Trigger(_Binary):
    """``left trigger[start,end] right``, the dual of since: ``!(!left S[start,end] !right)``.

    rho(t) = min over t' in [t-end, t-start], t' >= 0, of max(rho_right(t'), max over t'' in
    [t', t] of rho_left(t'')) (``(t', t]`` when strict). It exists so that negation normal form
    needs no `Not` above a since. An empty window gives +inf.
    """


TEMPORAL_UNARY = (Always, Eventually)
TEMPORAL_BINARY = (Until, Release)
PAST_UNARY = (Once, Historically)
PAST_BINARY = (Since, Trigger)
FUTURE = TEMPORAL_UNARY + TEMPORAL_BINARY
"""The future-time operators: their windows ``[t+start, t+end]`` look ahead."""
PAST = PAST_UNARY + PAST_BINARY
"""The past-time operators: their windows ``[t-end, t-start]`` look back."""


# ---------------------------------------------------------------------------------------------
# Builders


def conj(*operands: Formula) -> Formula:
    """Conjunction of the operands, flattening nested `And`s; one operand is returned as is."""
    flat: list[Formula] = []
    for op in operands:
        _check_formula(op, "conj")
        flat.extend(op.operands if isinstance(op, And) else (op,))
    if not flat:
        return TrueF()
    return flat[0] if len(flat) == 1 else And(tuple(flat))


def disj(*operands: Formula) -> Formula:
    """Disjunction of the operands, flattening nested `Or`s; one operand is returned as is."""
    flat: list[Formula] = []
    for op in operands:
        _check_formula(op, "disj")
        flat.extend(op.operands if isinstance(op, Or) else (op,))
    if not flat:
        return FalseF()
    return flat[0] if len(flat) == 1 else Or(tuple(flat))


def always(child: Formula, start: int = 0, end: int | None = None) -> Always:
    """``G[start,end] child`` (``end=None``: to the end of the signal)."""
    return Always(child, start, end)


def eventually(child: Formula, start: int = 0, end: int | None = None) -> Eventually:
    """``F[start,end] child`` (``end=None``: to the end of the signal)."""
    return Eventually(child, start, end)


def until(left: Formula, right: Formula, start: int = 0, end: int | None = None) -> Until:
    """``left U[start,end] right``."""
    return Until(left, right, start, end)


def once(child: Formula, start: int = 0, end: int | None = None) -> Once:
    """``O[start,end] child`` (``end=None``: back to the first sample)."""
    return Once(child, start, end)


def historically(child: Formula, start: int = 0, end: int | None = None) -> Historically:
    """``H[start,end] child`` (``end=None``: back to the first sample)."""
    return Historically(child, start, end)


def since(left: Formula, right: Formula, start: int = 0, end: int | None = None) -> Since:
    """``left S[start,end] right``."""
    return Since(left, right, start, end)


def prev(child: Formula) -> Historically:
    """``prev child``: ``child`` at the previous sample, +inf at time 0 (``H[1,1] child``)."""
    return Historically(child, 1, 1)


def is_past_time(formula: Formula) -> bool:
    """True when the formula has no future-time operator (it reads no sample after ``t``)."""
    return not any(isinstance(node, FUTURE) for node in walk(formula))


def linear_predicate(
    coefficients: Sequence[float], bound: float = 0.0, *, name: str | None = None
) -> Predicate:
    """Predicate ``coefficients · s - bound >= 0`` over channels ``0..n-1``; zeros are dropped."""
    pairs = [(i, float(c)) for i, c in enumerate(coefficients) if float(c) != 0.0]
    if not pairs:
        raise FormulaError("predicate coefficients are all zero")
    channels, coeffs = zip(*pairs, strict=True)
    return Predicate(tuple(channels), tuple(coeffs), bound, name=name)


# ---------------------------------------------------------------------------------------------
# Traversal and normal form


def walk(formula: Formula) -> Iterator[Formula]:
    """All nodes of the formula, parents before children (pre-order)."""
    stack = [formula]
    while stack:
        node = stack.pop()
        yield node
        stack.extend(reversed(node.children))


def predicates(formula: Formula) -> tuple[Predicate, ...]:
    """The distinct predicates of the formula, in order of first appearance."""
    seen: dict[Predicate, None] = {}
    for node in walk(formula):
        if isinstance(node, Predicate):
            seen.setdefault(node, None)
    return tuple(seen)


def n_channels(formula: Formula) -> int:
    """Smallest channel count a signal needs for this formula (0 if it has no predicate)."""
    return max((p.n_channels for p in predicates(formula)), default=0)


_DUAL = {Until: Release, Release: Until, Since: Trigger, Trigger: Since}


def nnf(formula: Formula) -> Formula:
    """Negation normal form: no `Not` and no `Implies`; negations are folded into predicates.

    Robustness is preserved exactly: ``rho(nnf(phi), s, t) == rho(phi, s, t)``.
    """
    return _nnf(formula, negate=False)


def _nnf(node: Formula, negate: bool) -> Formula:
    if isinstance(node, TrueF):
        return FalseF(context=node.context) if negate else node
    if isinstance(node, FalseF):
        return TrueF(context=node.context) if negate else node
    if isinstance(node, Predicate):
        return node.negated() if negate else node
    if isinstance(node, Not):
        return _nnf(node.child, not negate)
    if isinstance(node, Implies):
        return _nnf(Or((Not(node.left), node.right)), negate)
    if isinstance(node, And | Or):
        parts = [_nnf(op, negate) for op in node.operands]
        flip = isinstance(node, And) == negate  # And under negation becomes Or
        return disj(*parts) if flip else conj(*parts)
    if isinstance(node, Always | Eventually):
        child = _nnf(node.child, negate)
        kind = type(node)
        if negate:
            kind = Eventually if kind is Always else Always
        return kind(child, node.start, node.end)
    if isinstance(node, Once | Historically):
        child = _nnf(node.child, negate)
        kind = type(node)
        if negate:
            kind = Once if kind is Historically else Historically
        return kind(child, node.start, node.end)
    if isinstance(node, Until | Release | Since | Trigger):
        left, right = _nnf(node.left, negate), _nnf(node.right, negate)
        kind = type(node)
        if negate:
            kind = _DUAL[kind]
        return kind(left, right, node.start, node.end)
    raise TypeError(f"unknown formula node {type(node).__name__}")
