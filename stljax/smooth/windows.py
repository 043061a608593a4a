"""Log-sum-exp soft min/max, O(T) sliding windows of any associative operation, and soft until.

Soft max and soft min at temperature ``beta > 0``:

    smax_beta(x_1..x_k) = (1/beta) log sum_i exp(beta x_i)   in [max x, max x + log(k)/beta]
    smin_beta(x_1..x_k) = -smax_beta(-x_1..-x_k)             in [min x - log(k)/beta, min x]

Everything here works in the unit of the signal with the temperature ``beta`` as data (a
traced scalar, default 1): ``smax_beta(a, b) = m + log1p(exp(-beta |a - b|)) / beta`` with
``m = max(a, b)``. Only differences of values are multiplied by ``beta``, and they enter an
``exp`` of a non-positive number, so no ``beta`` that is finite in the dtype overflows, whatever
the signal's magnitude (scaling the values themselves by ``beta`` overflows for ``beta |x|``
beyond the dtype's range). The functions are `lse2` (two terms), `lse_reduce`,
`lse_cumulative` and `lse_sliding`, of a kind ``"max"`` or ``"min"``.

`lse2` and `lse_reduce` have custom JVPs: values and gradients are finite for any finite input
at any scale (``beta = 1e4`` included), the gradient is the soft-argmax weight vector (1/2,
1/2 at a tie), and ``±inf`` entries (the identities used as padding, `FalseF`, empty windows)
get weight 0 or a finite split, never ``0 * inf`` (the double-``where`` trick). NaN propagates.
The derivative with respect to ``beta`` is ``(sum_i w_i x_i - out) / beta`` (``w`` the weights).

Log-sum-exp is associative and nests exactly, ``smax(smax(A), smax(B)) = smax(A ∪ B)``, so the
van Herk / Gil-Werman block prefix/suffix scheme of `stljax.kernels.windows` computes a sliding
log-sum-exp in O(T) whatever the width, with the same value as the direct sum over each
window. `associative_sliding` and `associative_cumulative` are that scheme for *any*
associative operation with an identity (``jnp.minimum`` with +inf gives the exact sliding min),
so the exact kernels can share them; unlike the exact kernels' version it never combines a
block with itself, so the operation need not be idempotent.

The *sound* soft max subtracts ``log(k)/beta``, ``k`` the number of terms, which puts it in
``[max x - log(k)/beta, max x]``; the soft min is already below the min. `SoftOps` applies
that shift once per reduction with the static term counts.

Soft until is the direct definition with soft operations (inclusive convention,
``I = [t, t']``; strict: ``I = [t, t'-1]``):

    U(t) = smax over t' in [t+a, t+b] of smin(right(t'), smin left[I])

one log-sum-exp over exactly the terms of each exact min/max, so its error is
``(log(b + 2) + log(b - a + 1)) / beta`` and the value at a time does not depend on
which times are evaluated. It costs ``O(L w)`` for ``L`` evaluation times and a window of
``w = b - a + 1`` samples (``O(w)`` at the single time a planner evaluates), as one
`jax.lax.scan` over the window offsets. The exact kernels' O(T) block and clamp-scan schemes
rest on the distributivity of min over max, which log-sum-exp lacks: applied to soft operations
they give a different function, whose value at a time depends on the alignment of the blocks,
with a looser bound and programs slower to compile (docs/performance.md).
Release is the same algebra with the roles of min and max exchanged (``outer="min"``), never a
negation, so the sound variant stays below the exact value there too. The error bounds are in
`stljax.smooth.bound`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from stljax.kernels.windows import pad_end

Kind = Literal["min", "max"]
ScanMethod = Literal["sequential", "tree"]
BinaryOp = Callable[[jax.Array, jax.Array], jax.Array]

def other(kind: Kind) -> Kind:
    """The dual kind: ``"min"`` for ``"max"`` and back."""
    return "min" if kind == "max" else "max"


def identity(kind: Kind, dtype: jnp.dtype) -> jax.Array:
    """The identity of ``kind`` (+inf for min, -inf for max) as a scalar of ``dtype``."""
    return jnp.asarray(jnp.inf if kind == "min" else -jnp.inf, dtype)


# ---------------------------------------------------------------------------------------------
# Stable log-sum-exp with finite gradients everywhere


def _safe_weight(
    x: jax.Array, out: jax.Array, fallback: jax.Array, sign: float, beta: jax.Array | float
) -> jax.Array:
    """``exp(sign * beta * (x - out))`` where ``out`` is finite, else ``fallback``.

    Only used inside JVP rules (never differentiated), so the unselected branch may hold
    ``inf - inf`` without harm.
    """
    finite = jnp.isfinite(out)
    return jnp.where(finite, jnp.exp(sign * beta * (x - jnp.where(finite, out, 0.0))), fallback)


def _sign(kind: Kind) -> float:
    return 1.0 if kind == "max" else -1.0


def _beta_term(w: jax.Array, x: jax.Array, out: jax.Array) -> jax.Array:
    """``w * (x - out)``, 0 where the weight is 0 (``x`` or ``out`` infinite: no ``0 * inf``)."""
    return jnp.where(w > 0, w * (x - jnp.where(jnp.isfinite(out), out, 0.0)), 0.0)


@functools.partial(jax.custom_jvp, nondiff_argnums=(2,))
def lse2(a: jax.Array, b: jax.Array, kind: Kind = "max", beta: jax.Array | float = 1.0
         ) -> jax.Array:
    """Soft max ``log(exp(beta a) + exp(beta b)) / beta`` (``kind="min"``: the soft min).

    Exact at ``±inf``, NaN-propagating, no overflow for any ``beta > 0`` finite in the dtype.
    The gradient is the pair of soft-argmax weights; where the result is infinite (an infinite
    operand) it is 1 for the dominant operand and 1/2 each at a tie.
    """
    sign = _sign(kind)
    m = jnp.maximum(a, b) if kind == "max" else jnp.minimum(a, b)
    # A finite extreme: a - b is finite or ±inf. Otherwise (±inf, NaN) the extreme itself is
    # the value; the other branch is discarded and never differentiated (custom JVP below).
    gap = beta * jnp.abs(a - b)
    return jnp.where(jnp.isfinite(m), m + sign * jnp.log1p(jnp.exp(-gap)) / beta, m)


@lse2.defjvp
def _lse2_jvp(kind, primals, tangents):
    a, b, beta = primals
    ta, tb, tbeta = tangents
    out = lse2(a, b, kind, beta)
    sign = _sign(kind)
    wins = (a > b) if kind == "max" else (a < b)
    split = wins.astype(out.dtype) + 0.5 * (a == b).astype(out.dtype)
    wa = _safe_weight(a, out, split, sign, beta)
    wb = _safe_weight(b, out, 1.0 - split, sign, beta)
    d_beta = (_beta_term(wa, a, out) + _beta_term(wb, b, out)) / beta
    return out, wa * ta + wb * tb + d_beta * tbeta


@functools.partial(jax.custom_jvp, nondiff_argnums=(1,))
def lse_reduce(x: jax.Array, kind: Kind = "max", beta: jax.Array | float = 1.0) -> jax.Array:
    """Soft max (or min) over the last axis, kept with size 1; safe at ``±inf`` like `lse2`.

    An empty axis gives the identity (``-inf`` for max, ``+inf`` for min). Where the result is
    infinite the gradient is spread evenly over the entries equal to the extreme.
    """
    sign = _sign(kind)
    if x.shape[-1] == 0:
        return jnp.full(x.shape[:-1] + (1,), -sign * jnp.inf, x.dtype)
    m = (jnp.max if kind == "max" else jnp.min)(x, axis=-1, keepdims=True)
    finite = jnp.isfinite(m)
    m_safe = jnp.where(finite, m, 0.0)
    total = jnp.sum(jnp.exp(sign * beta * (x - m_safe)), axis=-1, keepdims=True)
    return jnp.where(finite, m_safe + sign * jnp.log(jnp.where(finite, total, 1.0)) / beta, m)


@lse_reduce.defjvp
def _lse_reduce_jvp(kind, primals, tangents):
    (x, beta), (tx, tbeta) = primals, tangents
    out = lse_reduce(x, kind, beta)
    if x.shape[-1] == 0:
        return out, jnp.zeros_like(out)
    extreme = (jnp.max if kind == "max" else jnp.min)(x, axis=-1, keepdims=True)
    at = (x == extreme).astype(x.dtype)
    even = at / jnp.maximum(jnp.sum(at, axis=-1, keepdims=True), 1.0)
    w = _safe_weight(x, out, even, _sign(kind), beta)
    d_beta = jnp.sum(_beta_term(w, x, out), axis=-1, keepdims=True) / beta
    return out, jnp.sum(w * tx, axis=-1, keepdims=True) + d_beta * tbeta


# ---------------------------------------------------------------------------------------------
# Generic O(T) scans and sliding windows of an associative operation


def associative_cumulative(
    x: jax.Array, op: BinaryOp, *, reverse: bool = False, method: ScanMethod = "sequential"
) -> jax.Array:
    """Inclusive prefix (``reverse``: suffix) combination along the last axis, O(n) work.

    Args:
        x: ``(..., n)`` array.
        op: associative binary operation, elementwise on arrays.
        reverse: suffix instead of prefix.
        method: ``"sequential"``, a `jax.lax.scan` (O(n) depth; the default: on CPU as fast as
            the tree at planning sizes and quicker to compile, docs/performance.md), or
            ``"tree"``, `jax.lax.associative_scan` (O(log n) depth).
    """
    n = x.shape[-1]
    if n <= 1:
        return x
    if method == "tree":
        return lax.associative_scan(op, x, reverse=reverse, axis=x.ndim - 1)
    if method != "sequential":
        raise ValueError(f"method must be 'sequential' or 'tree', got {method!r}")
    steps = jnp.moveaxis(x, -1, 0)

    def fold(carry: jax.Array, value: jax.Array) -> tuple[jax.Array, jax.Array]:
        out = op(value, carry) if reverse else op(carry, value)
        return out, out

    first = steps[-1] if reverse else steps[0]
    rest = steps[:-1] if reverse else steps[1:]
    _, outs = lax.scan(fold, first, rest, reverse=reverse)
    outs = jnp.concatenate([outs, first[None]] if reverse else [first[None], outs], axis=0)
    return jnp.moveaxis(outs, 0, -1)


def associative_sliding(
    x: jax.Array, width: int, op: BinaryOp, fill: float | jax.Array
) -> jax.Array:
    """Sliding-window combination ``out[i] = op(x[i], .., x[i + width - 1])`` in O(n).

    Block prefix/suffix scheme (van Herk / Gil-Werman): pad to whole blocks of ``width`` with
    ``fill`` (the identity of ``op``), scan each block forwards and backwards, and combine the
    tail of block ``i // width`` with the head of the next one; a window that starts a block is
    the block's suffix alone, so every sample enters each window exactly once and ``op`` need
    not be idempotent.

    Args:
        x: ``(..., n)`` array, time on the last axis.
        width: window length in samples, ``1 <= width <= n``.
        op: associative binary operation, elementwise on arrays.
        fill: its identity (+inf for min, -inf for max and log-add-exp).

    Returns:
        ``(..., n - width + 1)`` array.
    """
    n = x.shape[-1]
    if not 1 <= width <= n:
        raise ValueError(f"window width must be in [1, {n}], got {width}")
    out_len = n - width + 1
    if width == 1:
        return x
    if width <= 4 or out_len == 1:  # a few shifted copies fuse into one pass
        if out_len == 1:
            return associative_cumulative(x, op)[..., -1:]
        return functools.reduce(op, [x[..., k : k + out_len] for k in range(width)])
    blocks = -(-n // width)
    xb = pad_end(x, blocks * width, fill).reshape(x.shape[:-1] + (blocks, width))
    prefix = associative_cumulative(xb, op).reshape(x.shape[:-1] + (blocks * width,))
    suffix = associative_cumulative(xb, op, reverse=True).reshape(x.shape[:-1] + (blocks * width,))
    tail = suffix[..., :out_len]
    joined = op(tail, prefix[..., width - 1 : width - 1 + out_len])
    # A window that starts a block is that whole block: the suffix alone (``op`` need not be
    # idempotent, log-add-exp is not).
    aligned = (np.arange(out_len) % width) == 0
    return jnp.where(aligned, tail, joined)


# ---------------------------------------------------------------------------------------------
# Soft min/max of a kind at temperature beta (plain; `SoftOps` adds the sound shifts)


def _lse_op(kind: Kind, beta: jax.Array | float) -> BinaryOp:
    return lambda a, b: lse2(a, b, kind, beta)


def lse_cumulative(
    x: jax.Array, kind: Kind, beta: jax.Array | float = 1.0, *, reverse: bool = False
) -> jax.Array:
    """Soft prefix (``reverse``: suffix) max or min along the last axis."""
    return associative_cumulative(x, _lse_op(kind, beta), reverse=reverse)


def lse_sliding(x: jax.Array, width: int, kind: Kind, beta: jax.Array | float = 1.0
                ) -> jax.Array:
    """Soft sliding-window max or min, ``(..., n)`` → ``(..., n - width + 1)``, O(n)."""
    return associative_sliding(x, width, _lse_op(kind, beta), identity(kind, x.dtype))


def shift_down(x: jax.Array, counts: np.ndarray | int, beta: jax.Array | float = 1.0
               ) -> jax.Array:
    """``x - log(counts) / beta``: the sound correction of a soft max over ``counts`` terms.

    ``counts`` is static (a NumPy array broadcasting against ``x``, or an int); a count of 0
    (an empty window, whose value is already the identity) shifts by nothing.
    """
    logs = np.log(np.maximum(np.asarray(counts, dtype=np.float64), 1.0))
    if not np.any(logs):
        return x
    return x - jnp.asarray(logs, x.dtype) / beta


class SoftOps:
    """Soft min/max of a variant: ``sound`` shifts every soft max by ``-log(k) / beta``.

    Attributes:
        sound: the sound variant.
        beta: the temperature (a scalar of the computation dtype, may be traced).
    """

    def __init__(self, sound: bool, beta: jax.Array | float = 1.0) -> None:
        self.sound = bool(sound)
        self.beta = beta

    def finish(self, x: jax.Array, kind: Kind, counts: np.ndarray | int) -> jax.Array:
        """Apply the sound shift to a plain soft ``kind`` over ``counts`` terms."""
        if self.sound and kind == "max":
            return shift_down(x, counts, self.beta)
        return x

    def two(self, a: jax.Array, b: jax.Array, kind: Kind) -> jax.Array:
        return self.finish(lse2(a, b, kind, self.beta), kind, 2)

    def many(self, xs: list[jax.Array], kind: Kind) -> jax.Array:
        """Soft ``kind`` of several equally shaped arrays (one log-sum-exp)."""
        if len(xs) == 1:
            return xs[0]
        if len(xs) == 2:
            return self.two(xs[0], xs[1], kind)
        stacked = jnp.stack(xs, axis=-1)
        return self.finish(lse_reduce(stacked, kind, self.beta)[..., 0], kind, len(xs))

    def reduce(self, x: jax.Array, kind: Kind) -> jax.Array:
        """Soft ``kind`` over the last axis, kept as an axis of size 1."""
        return self.finish(lse_reduce(x, kind, self.beta), kind, x.shape[-1])


# ---------------------------------------------------------------------------------------------
# Soft until


def soft_until(
    left: jax.Array, right: jax.Array, start: int, width: int, length: int, ops: SoftOps, *,
    strict: bool = False, outer: Kind = "max",
) -> jax.Array:
    """Soft until (``outer="max"``) or release (``"min"``) by its direct definition.

    ``U(t) = outer over t' in [t + start, t + start + width] of
    inner(right(t'), inner left[t..t'])`` (``left[t..t'-1]`` when ``strict``), one
    log-sum-exp per min/max over exactly these terms (module doc). A `jax.lax.scan` over the
    window offsets keeps the running soft min of ``left`` and the running soft max of the
    terms: ``O(length * width)`` work, ``O(length)`` memory.

    Args:
        left: ``(B, m)`` left operand at times ``lo .. lo + m - 1``.
        right: ``(B, m - start)`` right operand at times ``lo + start ..``.
        start: ``a``, the window start.
        width: the last window offset, ``b - a`` (any larger offset reads only padding).
        length: the number of evaluation times ``lo .. lo + length - 1``.
        ops: the soft operations of the variant.
        strict: the strict convention.
        outer: ``"max"`` (until) or ``"min"`` (release: the roles of min and max swap).

    Returns:
        ``(B, length)``; the identity of ``outer`` where the window holds no sample.
    """
    inner = other(outer)
    dtype = left.dtype
    inner_id, outer_id = identity(inner, dtype), identity(outer, dtype)
    m, n_right = left.shape[-1], right.shape[-1]
    width = max(0, min(width, n_right - 1))  # offsets past the last sample add identities
    left_p = pad_end(left, length + start + width, inner_id)
    right_p = pad_end(right, length + width, outer_id)
    position = np.arange(length)
    # The running soft inner of left over [t, t'] is kept plain (no sound shift): it nests
    # into one log-sum-exp with right(t'), whose sound shift counts all the terms.
    beta = ops.beta
    if start > 0:
        held = lse_sliding(pad_end(left, length + start - 1, inner_id), start, inner, beta)
    else:
        held = jnp.full(left.shape[:-1] + (length,), inner_id, dtype)
    acc = jnp.full(left.shape[:-1] + (length,), outer_id, dtype)
    shift_inner = ops.sound and inner == "max"

    def offset(carry: tuple[jax.Array, jax.Array], d: jax.Array):
        acc, held = carry
        l_d = lax.dynamic_slice_in_dim(left_p, start + d, length, axis=-1)
        r_d = lax.dynamic_slice_in_dim(right_p, d, length, axis=-1)
        if strict:
            term = lse2(r_d, held, inner, beta)
            held = lse2(held, l_d, inner, beta)
            n_left = jnp.clip(m - position, 0, start + d)
        else:
            held = lse2(held, l_d, inner, beta)
            term = lse2(r_d, held, inner, beta)
            n_left = jnp.clip(m - position, 0, start + d + 1)
        if shift_inner:  # the sound soft max over right(t') and the held samples
            term = term - jnp.log((n_left + 1).astype(dtype)) / beta
        return (lse2(acc, term, outer, beta), held), None

    (acc, _), _ = lax.scan(offset, (acc, held), jnp.arange(width + 1))
    return ops.finish(acc, outer, np.clip(n_right - position, 0, width + 1))
