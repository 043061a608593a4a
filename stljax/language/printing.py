"""Printing formulas in the conventional syntax, so that they parse back to an equal formula.

Every compound node is fully parenthesised and floats are printed with ``repr`` (shortest
round-trip form). A formula from `stljax.parse` prints with the names and the unit of time it
was written in (its `stljax.language.formula.SpecContext`): ``parse(str(spec), signals=..., dt=...)
==
spec`` with the same ``signals`` and ``dt``; a formula built by hand prints channels as
``s[i]`` and intervals in steps, and ``parse(to_string(phi)) == phi``.
"""

from __future__ import annotations

from collections.abc import Sequence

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
from stljax.language.formula import Trigger
from stljax.language.formula import TrueF
from stljax.language.formula import Until
from stljax.language.formula import spec_context
from stljax.language.formula import steps_to_seconds_text

Names = tuple[str | None, ...] | None

_LETTERS = {
    Always: "G", Eventually: "F", Once: "O", Historically: "H",
    Until: " U", Release: " R", Since: " S", Trigger: " trigger",
}


def to_string(
    formula: Formula, signals: Sequence[str | None] | None = None, *, dt: float | None = None
) -> str:
    """The formula in the conventional syntax.

    Args:
        formula: any formula.
        signals: channel names; channel ``i`` prints as ``signals[i]``, else ``s[i]``. Default:
            the names the formula was parsed with (`stljax.language.formula.spec_context`), if any.
        dt: print interval bounds in seconds of this sampling period (they must then be parsed
            with the same ``dt``; ``dt=1`` prints steps). Default: the ``dt`` the formula was
            parsed with, if any; else steps.

    >>> from stljax.language.parser import parse
    >>> str(parse("F[5,8](x >= 1)", signals=["x"], dt=0.1))
    'F[5,8](x >= 1.0)'
    >>> to_string(parse("F[5,8](x >= 1)", signals=["x"], dt=0.1), dt=1)
    'F[50,80](x >= 1.0)'
    """
    context = spec_context(formula) if signals is None or dt is None else None
    if signals is None and context is not None:
        signals = context.signals
    if dt is None and context is not None:
        dt = context.dt
    if dt is not None and not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt!r}")
    names = tuple(signals) if signals is not None else None
    return _print(formula, names, None if dt is None else float(dt))


def _channel(index: int, signals: Names) -> str:
    if signals is not None and index < len(signals) and signals[index] is not None:
        return signals[index]
    return f"s[{index}]"


def predicate_to_string(pred: Predicate, signals: Sequence[str | None] | None = None) -> str:
    """``2.0*s[0] - s[1] >= 0.5`` style text of one predicate.

    A predicate whose leading coefficient is negative prints as ``... <= ...`` of its negation
    (``s[0] <= 1.0`` rather than ``-s[0] >= -1.0``); both parse to the same predicate. Without
    ``signals`` it uses the names it was parsed with, if any.
    """
    if signals is None and pred.context is not None:
        signals = pred.context.signals
    names = tuple(signals) if signals is not None else None
    relation = ">="
    if pred.coefficients[0] < 0:
        pred, relation = pred.negated(), "<="
    text = ""
    for k, (ch, c) in enumerate(zip(pred.channels, pred.coefficients, strict=True)):
        ref = _channel(ch, names)
        magnitude = abs(c)
        term = ref if magnitude == 1.0 else f"{magnitude!r}*{ref}"
        if k == 0:
            text = f"-{term}" if c < 0 else term
        else:
            text += f" - {term}" if c < 0 else f" + {term}"
    return f"{text} {relation} {pred.bound + 0.0!r}"


def _bound(steps: int, dt: float | None) -> str:
    return str(steps) if dt is None else steps_to_seconds_text(steps, dt)


def _interval(start: int, end: int | None, dt: float | None) -> str:
    if start == 0 and end is None:
        return ""
    return f"[{_bound(start, dt)},{'inf' if end is None else _bound(end, dt)}]"


def _print(node: Formula, signals: Names, dt: float | None) -> str:
    if isinstance(node, TrueF):
        return "true"
    if isinstance(node, FalseF):
        return "false"
    if isinstance(node, Predicate):
        return predicate_to_string(node, () if signals is None else signals)
    if isinstance(node, Not):
        return f"!({_print(node.child, signals, dt)})"
    if isinstance(node, And | Or):
        sep = " & " if isinstance(node, And) else " | "
        return "(" + sep.join(_print(op, signals, dt) for op in node.operands) + ")"
    if isinstance(node, Implies):
        return f"({_print(node.left, signals, dt)} -> {_print(node.right, signals, dt)})"
    if isinstance(node, Always | Eventually | Once | Historically):
        interval = _interval(node.start, node.end, dt)
        return f"{_LETTERS[type(node)]}{interval}({_print(node.child, signals, dt)})"
    if isinstance(node, Until | Release | Since | Trigger):
        left, right = _print(node.left, signals, dt), _print(node.right, signals, dt)
        return f"({left}{_LETTERS[type(node)]}{_interval(node.start, node.end, dt)} {right})"
    raise TypeError(f"unknown formula node {type(node).__name__}")
