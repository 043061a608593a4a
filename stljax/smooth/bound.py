"""A priori error bound of the smooth robustness of `stljax.smooth.robustness`.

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

and the same for the past-time operators (``O``/``H`` as ``F``/``G``, since/trigger as
until/release): their windows ``[t - b, t - a]`` have the same sizes, clipped at time 0 instead
of at the end of the signal (an unbounded one holds at most ``T - a`` samples),

where ``c_until = log(a + n + 1) + log(n)`` (strict: ``log(a + n) + log(n)``): soft until is
the direct definition (`stljax.smooth.windows.soft_until`), an outer log-sum-exp over the
``n`` witness times ``t'`` (``n = b - a + 1``, or ``T - a`` for an unbounded window) of an
inner one over ``right(t')`` and the ``a + n`` (at most) samples of ``left`` on ``[t, t']``
(since: ``[t', t]``).

So ``C(phi, T) = beta * bound`` is a sum of logarithms of window widths along the worst
root-to-leaf path: ``O(depth · log T)``. The bound holds at every evaluation time, for both
until conventions and with or without the truncated semantics (clipped windows have fewer
terms, which only lowers the error).

These bounds are for real arithmetic. In floating point the sound variant also subtracts a
rounding margin (`rounding_margin`, of the order of ``N u |signal|`` for ``N`` rounded
operations along a chain and unit roundoff ``u``) so that ``sound <= exact`` holds for the
computed values too: ``exact - bound - margin <= sound <= exact``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from stljax.kernels.evaluation import PlanNode
from stljax.kernels.robustness import UNTIL_CONVENTIONS
from stljax.language.formula import Always
from stljax.language.formula import And
from stljax.language.formula import Eventually
from stljax.language.formula import FalseF
from stljax.language.formula import Formula
from stljax.language.formula import Historically
from stljax.language.formula import Once
from stljax.language.formula import Or
from stljax.language.formula import Predicate
from stljax.language.formula import Release
from stljax.language.formula import Since
from stljax.language.formula import Trigger
from stljax.language.formula import TrueF
from stljax.language.formula import Until
from stljax.language.formula import nnf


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
        elif isinstance(node, Always | Eventually | Once | Historically):
            n = (node.end - node.start + 1) if node.end is not None else T - node.start
            value = walk(node.child) + _log(min(n, T))
        elif isinstance(node, Until | Release | Since | Trigger):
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

    >>> from stljax.language.formula import Predicate, always
    >>> round(smooth_error_bound(always(Predicate((0,), (1.0,), 0.0), 0, 9), 10.0, 10), 4)
    0.2303
    """
    beta = float(beta)
    if not (math.isfinite(beta) and beta > 0):
        raise ValueError(f"beta must be a positive, finite number, got {beta!r}")
    return smooth_error_constant(formula, T, until=until) / beta


# ---------------------------------------------------------------------------------------------
# Rounding: what the sound variant subtracts so that it stays below the exact value in floats


@dataclass(frozen=True)
class RoundingConstants:
    """Static constants of the rounding margin of a plan on signals of ``T`` samples.

    Attributes:
        error_constant: ``C(phi, T)`` (`smooth_error_constant`): every intermediate value lies
            within ``C / beta`` of the range of the predicate values.
        operations: ``N``, a bound on the number of rounded soft operations (each one ulp-sized
            error, `rounding_margin`) along any root-to-leaf chain of the computation.
        width: the largest number of channels of a predicate.
    """

    error_constant: float
    operations: int
    width: int


@functools.cache
def rounding_constants(plan: PlanNode, T: int, strict: bool) -> RoundingConstants:
    """`RoundingConstants` of an NNF plan (`stljax.kernels.evaluation.build_plan` of `nnf`).

    Operations counted per node, on top of the worst child (every count is an upper bound):
    an and/or of ``k`` operands ``k + 3`` (a ``k``-term log-sum-exp and the sound shift); a
    window of ``w`` samples ``min(w, T) + 4`` (a scan of up to ``w`` two-term log-sum-exps,
    one combine, the shift); an until/release over ``[a, b]`` ``min(b, T) + 8`` (the running
    soft min of ``left`` over up to ``b + 1`` samples, then two operations and a shift per
    witness time, and the outer scan). The past-time operators count as their future duals
    (the same computations on the time-reversed operands). An operation with an infinite
    operand is exact.
    """

    def walk(node: PlanNode) -> tuple[float, int, int]:
        if node.kind in ("true", "false"):
            return 0.0, 0, 0
        if node.kind == "pred":
            return 0.0, 0, len(node.channels)
        parts = [walk(child) for child in node.children]
        c = max(p[0] for p in parts)
        n = max(p[1] for p in parts)
        width = max(p[2] for p in parts)
        if node.kind in ("and", "or"):
            k = len(node.children)
            return c + _log(k), n + k + 3, width
        w = (node.end - node.start + 1) if node.end is not None else T - node.start
        w = max(min(w, T), 1)
        if node.kind in ("always", "eventually", "once", "historically"):
            return c + _log(w), n + w + 4, width
        if node.kind in ("until", "release", "since", "trigger"):
            reach = T if node.end is None else min(node.end, T)
            return (c + until_constant(node.start, node.end, T, strict=strict),
                    n + reach + 8, width)
        raise TypeError(f"unexpected plan node in negation normal form: {node.kind}")

    c, n, width = walk(plan)
    return RoundingConstants(c, n, width)


def rounding_margin(
    scale: jax.Array, beta: jax.Array, constants: RoundingConstants, dtype: np.dtype
) -> jax.Array:
    """The amount the sound variant subtracts to cover floating-point rounding.

    With ``u`` the unit roundoff of ``dtype`` and ``S = scale`` an upper bound on
    ``sum_i |a_i s_i| + |b|`` over every predicate and sample of a trajectory:

    * a predicate computed in floating point is within ``(n + 1) u S`` of its real value
      (``n`` channels; any summation order, fused multiply-adds included), and its
      coefficients were rounded to ``dtype`` (``u S``) - once for the smooth computation and
      once for the exact robustness it must stay below: ``(2n + 4) u S``;
    * every soft operation is 1-Lipschitz in the sup norm, so errors of its inputs pass
      through unchanged, and adds its own: at most ``u (|out| + 16 / beta)`` for a two-term
      log-sum-exp, with ``exp``, ``log`` and ``log1p`` accurate to 4 ulp (the ``log1p`` term
      is at most ``log 2 / beta`` and its argument's error is damped by ``z exp(-z) <= 1/e``),
      ``|out| <= V = S + C / beta``; a ``k``-term one counts as ``k + 2`` two-term ones;
    * the min/max of the exact kernels round nothing.

    The margin is twice the first-order sum ``u ((2n + 4) S + (N + 2) (V + 16 / beta))``
    (covering the second-order terms and the rounding of this very computation while
    ``N u`` is small), plus a few smallest normal numbers for flushed subnormals. It is of
    the order of ``N u S``: 1e-4 relative for ``N = 1000`` in float32, 1e-13 in float64.

    Args:
        scale: ``(B,)`` the bound ``S`` per trajectory, in the signal's unit.
        beta: the temperature (scalar of ``dtype``).
        constants: `rounding_constants` of the plan.
        dtype: the computation dtype.

    Returns:
        ``(B,)`` margins in the signal's unit (held constant under differentiation).
    """
    info = jnp.finfo(dtype)
    u = float(info.eps) / 2
    n, width = constants.operations, constants.width
    slack = (constants.error_constant + 16.0) / beta
    first = u * ((2 * width + 4) * scale + (n + 2) * (scale + slack))
    margin = 2.0 * first + (n + 2 * width + 8) * float(info.tiny)
    return jax.lax.stop_gradient(margin.astype(dtype))
