"""A priori error bound of the smooth robustness of `stljax.smooth`.

Every soft operation of the smooth kernels is a log-sum-exp over ``k`` terms (or a nest of
them), monotone and 1-Lipschitz in the sup norm, and differs from the exact min/max by at most
``log(k)/beta``: the plain soft max lies in ``[max, max + log(k)/beta]``, the sound one (shifted
down by ``log(k)/beta``) in ``[max - log(k)/beta, max]``, and the soft min in
``[min - log(k)/beta, min]``. By induction over the formula in negation normal form, with
``e`` the error of a node (``|smooth - exact| <= e``; for the sound variant
``exact - e <= smooth <= exact``):

    e(predicate) = e(true) = e(false) = 0
    e(and/or of k operands)        = max e(operand) + log(k)/beta
    e(G[a,b] / F[a,b] phi)         = e(phi) + log(n)/beta,  n = b - a + 1 (unbounded: T - a)
    e(l U[a,b] r), e(l R[a,b] r)   = max(e(l), e(r)) + c_until/beta

where ``c_until = log(a + n + 1) + log(n)`` (strict: ``log(a + n) + log(n)``): soft until is
the direct definition (`stljax.smooth_windows.soft_until`), an outer log-sum-exp over the
``n`` witness times ``t'`` (``n = b - a + 1``, or ``T - a`` for an unbounded window) of an
inner one over ``right(t')`` and the ``a + n`` (at most) samples of ``left`` on ``[t, t']``.

So ``C(phi, T) = beta * bound`` is a sum of logarithms of window widths along the worst
root-to-leaf path: ``O(depth · log T)``. The bound holds at every evaluation time, for both
until conventions and with or without the truncated semantics (clipped windows have fewer
terms, which only lowers the error).
"""

from __future__ import annotations

import math

from stljax.formula import Always
from stljax.formula import And
from stljax.formula import Eventually
from stljax.formula import FalseF
from stljax.formula import Formula
from stljax.formula import Or
from stljax.formula import Predicate
from stljax.formula import Release
from stljax.formula import TrueF
from stljax.formula import Until
from stljax.formula import nnf
from stljax.robustness import UNTIL_CONVENTIONS


def _log(n: int) -> float:
    return math.log(max(int(n), 1))


def until_constant(start: int, end: int | None, T: int, *, strict: bool) -> float:
    """``c_until`` of ``U[start, end]`` (or release) on signals of ``T`` samples (module doc)."""
    n = (end - start + 1) if end is not None else T - start
    n = max(min(n, T), 1)
    held = start + n if not strict else start + n - 1
    return _log(held + 1) + _log(n)


def smooth_error_constant(formula: Formula, T: int, *, until: str = "inclusive") -> float:
    """``C(phi, T)``: ``beta * smooth_error_bound`` (dimensionless), see the module doc.

    Raises:
        ValueError: ``T < 1`` or an unknown ``until``.
    """
    if until not in UNTIL_CONVENTIONS:
        raise ValueError(f"until must be one of {UNTIL_CONVENTIONS}, got {until!r}")
    if isinstance(T, bool) or not isinstance(T, int) or T < 1:
        raise ValueError(f"T must be a positive number of samples, got {T!r}")
    strict = until == "strict"
    memo: dict[int, float] = {}

    def walk(node: Formula) -> float:
        key = id(node)
        if key in memo:
            return memo[key]
        if isinstance(node, TrueF | FalseF | Predicate):
            value = 0.0
        elif isinstance(node, And | Or):
            value = max(walk(op) for op in node.operands) + _log(len(node.operands))
        elif isinstance(node, Always | Eventually):
            n = (node.end - node.start + 1) if node.end is not None else T - node.start
            value = walk(node.child) + _log(min(n, T))
        elif isinstance(node, Until | Release):
            value = max(walk(node.left), walk(node.right)) + until_constant(
                node.start, node.end, T, strict=strict)
        else:
            raise TypeError(f"unexpected node in negation normal form: {type(node).__name__}")
        memo[key] = value
        return value

    return walk(nnf(formula))


def smooth_error_bound(
    formula: Formula, beta: float, T: int, *, until: str = "inclusive"
) -> float:
    """Bound on ``|smooth - exact|`` for signals of ``T`` samples at temperature ``beta``.

    For the sound variant the smooth value lies in ``[exact - bound, exact]``.

    Args:
        formula: the specification.
        beta: temperature (> 0), in 1/(signal unit).
        T: number of samples of the signal.
        until: the until convention.

    Returns:
        ``smooth_error_constant(formula, T) / beta``, in the unit of the signal.

    >>> from stljax.formula import Predicate, always
    >>> round(smooth_error_bound(always(Predicate((0,), (1.0,), 0.0), 0, 9), 10.0, 10), 4)
    0.2303
    """
    beta = float(beta)
    if not (math.isfinite(beta) and beta > 0):
        raise ValueError(f"beta must be a positive, finite number, got {beta!r}")
    return smooth_error_constant(formula, T, until=until) / beta
