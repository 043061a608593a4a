"""Printing formulas in the conventional syntax, so that ``parse(to_string(phi)) == phi``.

Every compound node is fully parenthesised, floats are printed with ``repr`` (shortest
round-trip form) and intervals in steps, so the text parses back to an equal formula.
"""

from __future__ import annotations

from collections.abc import Sequence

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


def to_string(formula: Formula, signals: Sequence[str] | None = None) -> str:
    """The formula in the conventional syntax.

    Args:
        formula: any formula.
        signals: optional channel names; channel ``i`` prints as ``signals[i]``, else ``s[i]``.
    """
    return _print(formula, tuple(signals) if signals is not None else None)


def _channel(index: int, signals: tuple[str, ...] | None) -> str:
    if signals is not None and index < len(signals):
        return signals[index]
    return f"s[{index}]"


def predicate_to_string(pred: Predicate, signals: Sequence[str] | None = None) -> str:
    """``2.0*s[0] - s[1] >= 0.5`` style text of one predicate.

    A predicate whose leading coefficient is negative prints as ``... <= ...`` of its negation
    (``s[0] <= 1.0`` rather than ``-s[0] >= -1.0``); both parse to the same predicate.
    """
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


def _interval(start: int, end: int | None) -> str:
    if start == 0 and end is None:
        return ""
    return f"[{start},{'inf' if end is None else end}]"


def _print(node: Formula, signals: tuple[str, ...] | None) -> str:
    if isinstance(node, TrueF):
        return "true"
    if isinstance(node, FalseF):
        return "false"
    if isinstance(node, Predicate):
        return predicate_to_string(node, signals)
    if isinstance(node, Not):
        return f"!({_print(node.child, signals)})"
    if isinstance(node, And | Or):
        sep = " & " if isinstance(node, And) else " | "
        return "(" + sep.join(_print(op, signals) for op in node.operands) + ")"
    if isinstance(node, Implies):
        return f"({_print(node.left, signals)} -> {_print(node.right, signals)})"
    if isinstance(node, Always | Eventually):
        letter = "G" if isinstance(node, Always) else "F"
        return f"{letter}{_interval(node.start, node.end)}({_print(node.child, signals)})"
    if isinstance(node, Until | Release):
        letter = "U" if isinstance(node, Until) else "R"
        left, right = _print(node.left, signals), _print(node.right, signals)
        return f"({left} {letter}{_interval(node.start, node.end)} {right})"
    raise TypeError(f"unknown formula node {type(node).__name__}")
