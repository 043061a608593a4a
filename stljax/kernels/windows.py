"""O(T) sliding-window and until primitives along the last axis of an array.

Every function here works on ``(..., n)`` arrays whose last axis is time (one value per step)
and costs O(n) work whatever the window width: no Python loop over time, no ``n x n`` mask,
no finite stand-in for infinity. They use only elementwise ``jnp.minimum``/``jnp.maximum``
(no reduction primitive), which propagate NaN on every backend.

Narrow windows (at most `DOUBLING_MAX_WIDTH` = 64 samples) use doubling: windows of 2, 4, 8,
... samples from two shifted halves, ``min_2k(s) = min(min_k(s), min_k(s + k))``, the last step
with two overlapping windows (min and max are idempotent); for until,

    B_2k(s) = max(B_k(s), min(M_k(s), B_k(s + k))),   M_2k(s) = min(M_k(s), M_k(s + k)),

with ``M_k`` the min of left over ``k`` samples, and a last step over the remaining ``r``
samples, ``max(B_K(s), min(M_r(s), B_K(s + r)))``. That is ``log2(w) <= 6`` passes of shifted
slices, which XLA fuses: O(n) work with a small constant, faster than the block scans below on
XLA:CPU for such widths (docs/performance.md). Wider windows use the block algorithms.

Sliding min/max (van Herk / Gil-Werman). Pad the input to whole blocks of ``w`` samples with
the identity (+inf for min, -inf for max), take the prefix and suffix cumulative min within
each block (a reshape to ``(..., blocks, w)``), and combine: the window ``[i, i+w-1]`` is the
tail of block ``i // w`` from ``i`` plus the head of the next block up to ``i+w-1``, so
``min[i] = min(suffix[i], prefix[i+w-1])``.

Until over ``[0, w]`` (inclusive convention: ``left`` holds on ``[s, t']``):

    B(s) = max over t' in [s, s+w] of min(right(t'), min left[s..t']).

With blocks of ``L = w + 1`` samples the window ``[s, s+w]`` is the rest of the block ``j`` of
``s`` plus the head of block ``j+1`` up to ``s+w`` (nothing of it when ``s`` starts a block).
Splitting the max over ``t'`` at the block boundary,

    B(s) = max(U_j(s), min(S_j(s), P_{j+1}(s+w)))

where ``U_j(s)`` is the until from ``s`` to the end of block ``j``, ``S_j(s)`` the suffix-min of
``left`` within block ``j`` from ``s``, and ``P_{j+1}(u)`` the prefix-max within block ``j+1`` of
``V(t') = min(right(t'), prefix-min of left from the block start to t')``. ``U`` follows the
backward recurrence ``U(s) = min(left(s), max(right(s), U(s+1)))`` with ``U = -inf`` past the
block end. Each step ``x -> min(l, max(r, x))`` is a clamp ``clip(x, lo, hi)`` with
``lo = min(r, l)``, ``hi = l``; clamps are closed under composition,

    clamp[l1, h1] o clamp[l2, h2] = clamp[clip(l2, l1, h1), clip(h2, l1, h1)],

so ``U`` is a reverse associative scan of clamps within blocks, and ``U(s)`` is the
``lo`` of the composed clamp (a clamp applied to -inf gives its ``lo``).

The strict convention (``left`` holds on ``[s, t'-1]``, as rtamt and stlpy) changes only the
recurrence, ``U(s) = max(right(s), min(left(s), U(s+1)))`` (the clamp ``[r, max(l, r)]``), and
``V``, which uses the exclusive prefix-min of ``left``. An until to the end of the array is the
same clamp scan over the whole array.

The forward part needs no clamp algebra either: ``(M, P) -> (min(M, l), max(P, min(g, M)))``
with ``g = min(r, l)`` (``g = r`` when strict) tracks the prefix-min ``M`` of left and the
prefix-until ``P``; such maps compose as ``(a1, g1) then (a2, g2) = (min(a1, a2),
max(g1, min(g2, a1)))``. So the block until is two scans, one backward (clamps and the
suffix-min together) and one forward.

All scans use `_scan`, a radix-4 scan (O(n) work, O(log n) depth), the fastest on XLA:CPU of
the radixes, blocked scans and time loops that were measured (docs/performance.md).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Literal

import jax
import jax.numpy as jnp
from jax import lax

Kind = Literal["min", "max"]
Elements = tuple[jax.Array, ...]

#: Windows of at most this many samples use doubling (at most 6 fused passes of shifted slices)
#: instead of block scans (see the module docstring).
DOUBLING_MAX_WIDTH = 64


def identity(kind: Kind, dtype: jnp.dtype) -> jax.Array:
    """The identity of ``kind`` (+inf for min, -inf for max) as a scalar of ``dtype``."""
    return jnp.asarray(jnp.inf if kind == "min" else -jnp.inf, dtype)


def combine(kind: Kind) -> Callable[[jax.Array, jax.Array], jax.Array]:
    """The NaN-propagating binary operation ``jnp.minimum`` or ``jnp.maximum``."""
    return jnp.minimum if kind == "min" else jnp.maximum


def reduce(x: jax.Array, kind: Kind, *, keepdims: bool = False) -> jax.Array:
    """Min or max over the last axis (the identity for an empty axis).

    Computed by halving (``op`` of the two, possibly overlapping, halves until one sample is
    left): elementwise min/max propagate NaN on every backend, and on XLA:CPU the halving
    fuses with the producer of ``x``, faster than ``jnp.min`` (docs/performance.md).
    """
    if x.shape[-1] == 0:
        shape = x.shape[:-1] + ((1,) if keepdims else ())
        return jnp.full(shape, identity(kind, x.dtype))
    op = combine(kind)
    while x.shape[-1] > 1:
        n = x.shape[-1]
        half = (n + 1) // 2  # the halves overlap by one sample when n is odd
        x = op(x[..., :half], x[..., n - half :])
    return x if keepdims else x[..., 0]


def pad_end(x: jax.Array, length: int, value: float | jax.Array) -> jax.Array:
    """``x`` cut or padded with ``value`` at the end of the last axis to ``length`` samples."""
    n = x.shape[-1]
    if n >= length:
        return x[..., :length]
    fill = jnp.full(x.shape[:-1] + (length - n,), value, x.dtype)
    return jnp.concatenate([x, fill], axis=-1)


def pad_start(x: jax.Array, length: int, value: float | jax.Array) -> jax.Array:
    """``x`` padded with ``value`` at the start of the last axis to ``length`` samples (its
    last ``length`` samples when longer): a past window's times before 0."""
    n = x.shape[-1]
    if n >= length:
        return x[..., n - length :]
    fill = jnp.full(x.shape[:-1] + (length - n,), value, x.dtype)
    return jnp.concatenate([fill, x], axis=-1)


def shift_right(x: jax.Array, value: float | jax.Array) -> jax.Array:
    """``x`` moved one step later along the last axis, ``value`` entering at the start."""
    fill = jnp.full(x.shape[:-1] + (1,), value, x.dtype)
    return jnp.concatenate([fill, x[..., :-1]], axis=-1)


def _scan(
    fn: Callable[[Elements, Elements], Elements],
    elems: Elements,
    ident: Elements,
    *,
    reverse: bool = False,
    radix: int = 4,
) -> Elements:
    """Inclusive scan of an associative ``fn`` along the last axis, in O(n) work.

    ``fn(earlier, later)`` combines tuples of arrays (earlier in scan order first); ``ident``
    holds its identity (scalars). A radix-``k`` scheme: groups of ``k`` consecutive samples
    are scanned by ``k - 1`` applications of ``fn`` on whole columns, the group totals are
    scanned recursively (``n / k`` of them), and each group's exclusive prefix is combined in.
    Unlike `jax.lax.associative_scan` it needs no interior padding and only ``k`` column slices
    of a reshape per level, which makes it faster on XLA:CPU (docs/performance.md).
    """
    if reverse:
        flipped = tuple(jnp.flip(x, axis=-1) for x in elems)
        out = _scan(fn, flipped, ident, radix=radix)
        return tuple(jnp.flip(x, axis=-1) for x in out)
    n = elems[0].shape[-1]
    if n < 2:
        return elems
    k = min(radix, n)
    m = n // k
    batch = elems[0].shape[:-1]
    groups = tuple(x[..., : m * k].reshape(batch + (m, k)) for x in elems)
    columns = [tuple(g[..., 0] for g in groups)]
    for j in range(1, k):
        columns.append(fn(columns[-1], tuple(g[..., j] for g in groups)))
    totals = _scan(fn, columns[-1], ident, radix=radix)  # inclusive, one per group
    before = tuple(
        jnp.concatenate([jnp.full(batch + (1,), i, t.dtype), t[..., :-1]], axis=-1)
        for t, i in zip(totals, ident, strict=True)
    )
    combined = [columns[0] if m == 1 else fn(before, columns[0])]
    combined += [fn(before, c) for c in columns[1:]]
    out = tuple(
        jnp.stack([c[i] for c in combined], axis=-1).reshape(batch + (m * k,))
        for i in range(len(elems))
    )
    if n % k:
        rest = _scan(fn, tuple(x[..., m * k :] for x in elems), ident, radix=radix)
        last = tuple(t[..., -1:] for t in totals)
        rest = fn(last, rest)
        out = tuple(jnp.concatenate([o, r], axis=-1) for o, r in zip(out, rest, strict=True))
    return out


def cumulative(x: jax.Array, kind: Kind, *, reverse: bool = False) -> jax.Array:
    """Inclusive prefix (or, with ``reverse``, suffix) min or max along the last axis."""
    op = combine(kind)
    ident = identity(kind, x.dtype)
    (out,) = _scan(lambda a, b: (op(a[0], b[0]),), (x,), (ident,), reverse=reverse)
    return out


def sliding(x: jax.Array, width: int, kind: Kind) -> jax.Array:
    """Sliding-window min or max: ``out[i] = op(x[..., i : i + width])``.

    Args:
        x: ``(..., n)`` array, time on the last axis.
        width: window length in samples, ``1 <= width <= n``.
        kind: ``"min"`` or ``"max"``.

    Returns:
        ``(..., n - width + 1)`` array.
    """
    n = x.shape[-1]
    if not 1 <= width <= n:
        raise ValueError(f"window width must be in [1, {n}], got {width}")
    out_len = n - width + 1
    op = combine(kind)
    if width == 1:
        return x
    if out_len == 1:
        return reduce(x, kind, keepdims=True)
    if width <= 4:  # a few shifted copies fuse into one pass
        return functools.reduce(op, [x[..., k : k + out_len] for k in range(width)])
    if width <= DOUBLING_MAX_WIDTH:
        return _sliding_doubling(x, width, op)
    blocks = -(-n // width)
    xb = pad_end(x, blocks * width, identity(kind, x.dtype))
    xb = xb.reshape(x.shape[:-1] + (blocks, width))
    prefix = cumulative(xb, kind).reshape(x.shape[:-1] + (blocks * width,))
    suffix = cumulative(xb, kind, reverse=True).reshape(x.shape[:-1] + (blocks * width,))
    return op(suffix[..., :out_len], prefix[..., width - 1 : width - 1 + out_len])


def _sliding_doubling(x: jax.Array, width: int, op: Callable) -> jax.Array:
    """Sliding min/max by doubling: windows of 2, 4, ... samples from shifted halves, then
    two overlapping power-of-two windows (min and max are idempotent)."""
    size = 1
    while 2 * size <= width:
        x = op(x[..., : x.shape[-1] - size], x[..., size:])
        size *= 2
    rest = width - size
    return op(x[..., : x.shape[-1] - rest], x[..., rest:]) if rest else x


def _clamp_elements(
    left: jax.Array, right: jax.Array, strict: bool
) -> tuple[jax.Array, jax.Array]:
    """The clamp ``[lo, hi]`` of one step of the backward until recurrence."""
    if strict:  # U = max(r, min(l, U'))
        return right, jnp.maximum(left, right)
    return jnp.minimum(right, left), left  # U = min(l, max(r, U'))


def _compose(
    later: tuple[jax.Array, jax.Array], current: tuple[jax.Array, jax.Array]
) -> tuple[jax.Array, jax.Array]:
    """``current o later`` for clamps given as ``(lo, hi)`` pairs."""
    lo1, hi1 = current
    lo2, hi2 = later
    return (
        jnp.minimum(jnp.maximum(lo2, lo1), hi1),
        jnp.minimum(jnp.maximum(hi2, lo1), hi1),
    )


def _compose_with_min(later: Elements, current: Elements) -> Elements:
    """Clamps ``(lo, hi)`` composed as in `_compose`, plus a running min (third entry)."""
    return (*_compose(later[:2], current[:2]), jnp.minimum(later[2], current[2]))


def _held_then_max(earlier: Elements, later: Elements) -> Elements:
    """Forward combination of ``(alpha, gamma)`` pairs: maps ``(M, P) -> (min(M, alpha),
    max(P, min(gamma, M)))``, so that ``alpha`` is a prefix-min and ``gamma`` a prefix-until."""
    return (
        jnp.minimum(earlier[0], later[0]),
        jnp.maximum(earlier[1], jnp.minimum(later[1], earlier[0])),
    )


def _until_scan(left: jax.Array, right: jax.Array, strict: bool) -> jax.Array:
    """``U(s)`` from the backward recurrence over the whole last axis (``U = -inf`` past it)."""
    dtype = left.dtype
    ident = (identity("max", dtype), identity("min", dtype))
    lo, _ = _scan(_compose, _clamp_elements(left, right, strict), ident, reverse=True)
    return lo


def _until_doubling(left: jax.Array, right: jax.Array, size: int, strict: bool) -> jax.Array:
    """Until over windows of ``size`` samples by doubling (see the module docstring)."""
    until = right if strict else jnp.minimum(right, left)  # windows of one sample
    held = [left]  # held[j](s) = min left[s .. s + 2**j - 1]
    power = 1
    while 2 * power <= size:
        n = until.shape[-1] - power
        until = jnp.maximum(
            until[..., :n], jnp.minimum(held[-1][..., :n], until[..., power : power + n])
        )
        m = held[-1].shape[-1] - power
        held.append(jnp.minimum(held[-1][..., :m], held[-1][..., power : power + m]))
        power *= 2
    rest = size - power
    if rest == 0:
        return until
    j = rest.bit_length() - 1  # min left[s .. s + rest - 1] from two windows of 2**j
    shift = rest - 2**j
    m = held[j].shape[-1] - shift
    gap = jnp.minimum(held[j][..., :m], held[j][..., shift : shift + m])
    n = until.shape[-1] - rest
    return jnp.maximum(until[..., :n], jnp.minimum(gap[..., :n], until[..., rest : rest + n]))


def until_suffix(left: jax.Array, right: jax.Array, *, strict: bool = False) -> jax.Array:
    """Until to the end of the array: ``max over t' >= s of min(right(t'), min left[s..t'])``.

    Args:
        left: ``(..., n)`` robustness of the left operand.
        right: ``(..., n)`` robustness of the right operand.
        strict: left must hold on ``[s, t'-1]`` only (rtamt/stlpy convention).

    Returns:
        ``(..., n)`` array; -inf where nothing is left (never, for ``n >= 1``).
    """
    return _until_scan(left, right, strict)


def until_window(
    left: jax.Array, right: jax.Array, width: int, *, strict: bool = False
) -> jax.Array:
    """Until over the window ``[s, s + width]``, in O(n) (see the module docstring).

    Args:
        left: ``(..., n)`` robustness of the left operand.
        right: ``(..., n)`` robustness of the right operand.
        width: ``w >= 0``; ``s`` ranges over ``[0, n - w - 1]``.
        strict: left must hold on ``[s, t'-1]`` only (rtamt/stlpy convention).

    Returns:
        ``(..., n - width)`` array ``B(s) = max over t' in [s, s+w] of
        min(right(t'), min left[s..t'])`` (``left[s..t'-1]`` when strict).
    """
    n = left.shape[-1]
    if not 0 <= width < n:
        raise ValueError(f"until window width must be in [0, {n - 1}], got {width}")
    out_len = n - width
    dtype = left.dtype
    pos_inf, neg_inf = identity("min", dtype), identity("max", dtype)
    if width == 0:
        return right if strict else jnp.minimum(right, left)
    if out_len == 1:
        held = cumulative(left, "min")
        if strict:
            held = shift_right(held, pos_inf)
        return reduce(jnp.minimum(right, held), "max", keepdims=True)
    if width + 1 <= DOUBLING_MAX_WIDTH:
        return _until_doubling(left, right, width + 1, strict)
    block = width + 1
    blocks = -(-n // block)
    total = blocks * block
    batch = left.shape[:-1]

    def blocked(x: jax.Array, fill: jax.Array) -> jax.Array:
        return pad_end(x, total, fill).reshape(batch + (blocks, block))

    lb, rb = blocked(left, pos_inf), blocked(right, neg_inf)
    # backward: the until to the end of the block and the suffix-min of left, in one scan
    until_in_block, _, suffix_min = _scan(
        _compose_with_min, (*_clamp_elements(lb, rb, strict), lb),
        (neg_inf, pos_inf, pos_inf), reverse=True,
    )
    # forward: prefix-until from the block start (left held up to t', or t'-1 when strict)
    _, prefix_until = _scan(
        _held_then_max, (lb, rb if strict else jnp.minimum(rb, lb)), (pos_inf, neg_inf)
    )

    def flat(x: jax.Array) -> jax.Array:
        return x.reshape(batch + (total,))

    head = flat(prefix_until)[..., width : width + out_len]
    offset = lax.broadcasted_iota(jnp.int32, (out_len,), 0) % block
    head = jnp.where(offset == 0, neg_inf, head)
    return jnp.maximum(
        flat(until_in_block)[..., :out_len],
        jnp.minimum(flat(suffix_min)[..., :out_len], head),
    )
