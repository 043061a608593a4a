"""The compiled CPU engine: a `stljax.kernels.program.Program` run over a batch with numba.

XLA:CPU runs the JAX kernels at its fused-reduction speed, well above the memory floor
(docs/performance.md). Here each trajectory is evaluated on its own, in a few buffers that stay
in the core's cache: its channels are copied once into contiguous planes, and every instruction
is a tight loop over the plane rows that LLVM vectorises. The kernel releases the GIL, and the
batch is cut into one slice per core, run on a thread pool (numba's own ``parallel=True`` was no
faster and compiled slower, docs/performance.md). The program is data (an int array), so one
compiled kernel serves every formula: numba compiles it once per dtype (on first use) and
caches it on disk.

Exactness. Each predicate ``a . s - b`` is summed in channel order with no fused multiply-add,
in XLA:CPU's floating-point mode (FTZ and DAZ, set around every kernel by `run_in_slices`),
min/max propagate NaN, and every window and until reads exactly the samples of its definition
(no row that no instruction wrote: `nan_filled_buffers` checks it), so the values are the JAX
kernels' to the bit, NaN and infinities included (`stljax.kernels.evaluation`, module doc;
tests/test_trust_engines.py). With
``nan_anywhere`` (robustness at one time) a trajectory with a NaN sample anywhere is NaN, as
the JAX kernels' NaN check makes it. Windows and until cost O(T) whatever their width:
doubling for windows up to 64 samples, van Herk / Gil-Werman blocks beyond, the block until of
`stljax.kernels.windows` (its recurrences written as loops). The past-time operators too: a
past window is a running min/max where it starts at time 0 and a sliding one after, and since
is the until kernel on its operands reversed in time (time 0 becomes the until's last sample).
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import functools
import math
import os
from collections.abc import Callable
from collections.abc import Iterator

import numba
import numpy as np

from stljax.kernels import program as P
from stljax.kernels.deinterleave import copy_four
from stljax.kernels.evaluation import PlanNode
from stljax.kernels.intrinsics import flush_denormals
from stljax.kernels.intrinsics import maximum
from stljax.kernels.intrinsics import minimum
from stljax.kernels.intrinsics import restore_float_mode
from stljax.kernels.windows import DOUBLING_MAX_WIDTH  # the JAX kernels' doubling/blocks threshold
from stljax.language.formula import Predicate

# Work rows per thread: 0-4 windows and until, 5-6 the until doubling's ping-pong buffers, then
# one row per power of two up to DOUBLING_MAX_WIDTH (the doubling's held minima), then the
# since's three time-reversed rows (left, right, result).
_LEVELS = 7
_REVERSED = _LEVELS + DOUBLING_MAX_WIDTH.bit_length()
_WORK_ROWS = _REVERSED + 3

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")
_inline = numba.njit(cache=True, inline="always", error_model="numpy")

# Loops index views from 0 (numba's negative-index wraparound on ``x[lo + t]`` stops LLVM from
# vectorising) and combine with `np.minimum` / `np.maximum`, which propagate NaN as the JAX
# kernels do and vectorise; a loop-invariant ``is_min`` is hoisted out of the loop by LLVM.


@_inline
def _op(a, b, is_min):
    return np.minimum(a, b) if is_min else np.maximum(a, b)


@_inline
def _combine(out, x, is_min):
    """``out = op(out, x)`` elementwise (views of equal length)."""
    for k in range(out.shape[0]):
        out[k] = _op(out[k], x[k], is_min)


@_jit
def _reduce(x, is_min):
    """Min or max of ``x`` (non-empty), NaN-propagating; one vectorised loop (the
    `stljax.kernels.intrinsics`, which LLVM vectorises as a reduction; ``np.minimum`` it does
    not)."""
    acc = x[0]
    if is_min:
        for k in range(1, x.shape[0]):
            acc = minimum(acc, x[k])
    else:
        for k in range(1, x.shape[0]):
            acc = maximum(acc, x[k])
    return acc


@_jit
def _sliding(x, width, is_min, out, tmp, tmp2):
    """``out[k] = op(x[k : k + width])`` for ``k < len(out)``; ``x`` holds
    ``len(out) + width - 1`` samples."""
    n_out = out.shape[0]
    m = n_out + width - 1
    if width <= DOUBLING_MAX_WIDTH:  # windows of 1, 2, 4, ... samples, then two overlapping
        src = x[:m]
        into_tmp2 = False
        size = 1
        while 2 * size <= width:
            m -= size
            a, b, o = src[:m], src[size : size + m], (tmp2 if into_tmp2 else tmp)[:m]
            for k in range(m):
                o[k] = _op(a[k], b[k], is_min)
            src, into_tmp2 = o, not into_tmp2
            size *= 2
        rest = width - size
        a, b = src[:n_out], src[rest : rest + n_out]
        for k in range(n_out):
            out[k] = _op(a[k], b[k], is_min)
        return
    # van Herk / Gil-Werman: prefix (tmp) and suffix (tmp2) within blocks of `width` samples
    for k in range(m):
        v = x[k]
        tmp[k] = v if k % width == 0 else _op(tmp[k - 1], v, is_min)
    tmp2[m - 1] = x[m - 1]
    for k in range(m - 2, -1, -1):
        v = x[k]
        tmp2[k] = v if (k + 1) % width == 0 else _op(tmp2[k + 1], v, is_min)
    a, b = tmp2[:n_out], tmp[width - 1 : width - 1 + n_out]
    for k in range(n_out):
        out[k] = _op(a[k], b[k], is_min)


@_jit
def _window(x, o, lo, hi, a, b, last, is_min, tmp, tmp2):
    """Always (``is_min``) or eventually over ``[t + a, min(t + b, last)]`` (``b < 0``: to
    ``last``) of the row ``x``, written to ``o[lo..hi]``; samples after ``last`` count as the
    identity (written into ``x``)."""
    ident = np.inf if is_min else -np.inf
    if b < 0:  # suffix min/max to `last`
        if lo == hi:
            o[lo] = _reduce(x[lo + a : last + 1], is_min)
            return
        tmp[0] = ident
        acc = tmp[0]  # in the row dtype: a float64 accumulator would convert at every step
        for u in range(hi + a, last + 1):
            acc = _op(acc, x[u], is_min)
        o[hi] = acc
        for t in range(hi - 1, lo - 1, -1):
            if t + a <= last:
                acc = _op(acc, x[t + a], is_min)
            o[t] = acc
        return
    x[last + 1 : hi + b + 1] = ident
    if lo == hi:
        o[lo] = _reduce(x[lo + a : lo + b + 1], is_min)
        return
    _sliding(x[lo + a : hi + b + 1], b - a + 1, is_min, o[lo : hi + 1], tmp, tmp2)


@_jit
def _until_doubling(left, right, size, strict, out, levels, b0, b1):
    """``out[s] = max over t' in [s, s + size - 1] of min(right(t'), min left[s..t'])``
    (``left[s..t'-1]`` when strict), by doubling as `stljax.kernels.windows` does:

        B_2k(s) = max(B_k(s), min(M_k(s), B_k(s + k))),   M_2k(s) = min(M_k(s), M_k(s + k)),

    ``M_k`` the min of left over ``k`` samples (one row of ``levels`` per power of two), then
    the remaining ``r`` samples: ``max(B_K(s), min(M_r(s), B_K(s + r)))``. ``left`` and
    ``right`` hold ``len(out) + size - 1`` samples; ``b0``/``b1`` are ping-pong buffers."""
    n_out = out.shape[0]
    m = n_out + size - 1
    src = b0[:m]
    first = levels[0]
    for k in range(m):
        src[k] = right[k] if strict else np.minimum(right[k], left[k])
        first[k] = left[k]
    power, level, length = 1, 0, m
    into_b1 = True
    while 2 * power <= size:
        n = length - power
        held, dst = levels[level][:n], (b1 if into_b1 else b0)[:n]
        now, later = src[:n], src[power : power + n]
        for k in range(n):
            dst[k] = np.maximum(now[k], np.minimum(held[k], later[k]))
        m_next = m - 2 * power + 1
        h0, h1, h2 = levels[level][:m_next], levels[level][power : power + m_next], \
            levels[level + 1][:m_next]
        for k in range(m_next):
            h2[k] = np.minimum(h0[k], h1[k])
        src, length, into_b1 = dst, n, not into_b1
        power *= 2
        level += 1
    rest = size - power
    if rest == 0:
        out[:] = src[:n_out]
        return
    j = 0
    while 2 ** (j + 1) <= rest:
        j += 1
    shift = rest - 2**j
    g0, g1 = levels[j][:n_out], levels[j][shift : shift + n_out]
    now, later = src[:n_out], src[rest : rest + n_out]
    for k in range(n_out):
        out[k] = np.maximum(now[k], np.minimum(np.minimum(g0[k], g1[k]), later[k]))


@_jit
def _until(left, right, o, lo, hi, a, b, e_hi, strict, work):
    """``left U[a, b] right`` on ``[lo, hi]`` (``b < 0``: to ``e_hi``), module doc of
    `stljax.kernels.windows`; ``left`` is read up to ``e_hi`` (``e_hi - 1`` when strict), ``right``
    from
    ``lo + a`` to ``e_hi``. Pads both rows past those ends with the identities."""
    inf = np.inf
    # the last sample the loops below touch: the backward recurrence of an unbounded until
    # starts at e_hi, where the strict convention never evaluates left (+inf stands there)
    end = max(hi + (a if b < 0 else b), e_hi)
    left[e_hi if strict else e_hi + 1 : end + 1] = inf
    right[e_hi + 1 : end + 1] = -inf
    if lo == hi:  # one time: the held prefix-min of left, then a max over the window
        held, best = inf, -inf
        for u in range(lo, e_hi + 1):
            if strict and u >= lo + a:
                best = np.maximum(best, np.minimum(right[u], held))
            held = np.minimum(held, left[u])
            if not strict and u >= lo + a:
                best = np.maximum(best, np.minimum(right[u], held))
        o[lo] = best
        return
    until, suffix, prefix = work[0], work[1], work[2]
    s0, s1 = lo + a, hi + a
    if 0 <= b and b - a + 1 <= DOUBLING_MAX_WIDTH:
        _until_doubling(left[s0 : end + 1], right[s0 : end + 1], b - a + 1, strict,
                        until[s0 : s1 + 1], work[_LEVELS:], work[5], work[6])
    elif b < 0:  # to the end: the backward recurrence from e_hi (-inf after it)
        acc = -inf
        for s in range(max(end, e_hi), s0 - 1, -1):
            if s <= e_hi:
                if strict:
                    acc = np.maximum(right[s], np.minimum(left[s], acc))
                else:
                    acc = np.minimum(left[s], np.maximum(right[s], acc))
            until[s] = acc
    else:  # blocks of w + 1 samples from s0 (stljax.kernels.windows.until_window)
        w = b - a
        block = w + 1
        acc, held = -inf, inf
        for s in range(end, s0 - 1, -1):  # until to the block end, suffix-min of left
            if (s - s0 + 1) % block == 0 or s == end:
                acc, held = -inf, inf
            if strict:
                acc = np.maximum(right[s], np.minimum(left[s], acc))
            else:
                acc = np.minimum(left[s], np.maximum(right[s], acc))
            held = np.minimum(held, left[s])
            until[s], suffix[s] = acc, held
        held, best = inf, -inf
        for u in range(s0, end + 1):  # prefix-until from the block start
            if (u - s0) % block == 0:
                held, best = inf, -inf
            if strict:
                best = np.maximum(best, np.minimum(right[u], held))
                held = np.minimum(held, left[u])
            else:
                held = np.minimum(held, left[u])
                best = np.maximum(best, np.minimum(right[u], held))
            prefix[u] = best
        for s in range(s0, s1 + 1):
            if (s - s0) % block != 0:
                until[s] = np.maximum(until[s], np.minimum(suffix[s], prefix[s + w]))
    # times whose window [t + a, ...] is empty (t + a > e_hi, truncated semantics only) read
    # nothing: -inf, the identity of the max, whatever left holds before e_hi
    valid = min(hi, e_hi - a)
    o[valid + 1 : hi + 1] = -inf
    held_width = a if strict else a + 1
    out = o[lo : valid + 1]
    if held_width == 0:
        out[:] = until[s0 : valid + a + 1]
        return
    _sliding(left[lo : valid + held_width], held_width, True, out, work[3], work[4])
    _combine(out, until[s0 : valid + a + 1], True)


@_jit
def _past_window(x, o, lo, hi, a, b, is_min, tmp, tmp2):
    """Historically (``is_min``) or once over ``[max(0, t - b), t - a]`` (``b < 0``: from 0) of
    the row ``x``, written to ``o[lo..hi]``; a time ``t < a`` has an empty window (the
    identity). The times whose window starts at 0 take a running min/max, the others
    `_sliding`: O(T) either way."""
    first = max(lo, a)
    if first > lo:
        o[lo : min(first, hi + 1)] = np.inf if is_min else -np.inf
    if first > hi:
        return
    split = hi + 1 if b < 0 else min(hi + 1, max(first, b))  # times before: from sample 0
    if split > first:
        acc = _reduce(x[0 : first - a + 1], is_min)
        o[first] = acc
        for t in range(first + 1, split):
            acc = _op(acc, x[t - a], is_min)
            o[t] = acc
    if split == hi:
        o[hi] = _reduce(x[hi - b : hi - a + 1], is_min)
    elif split < hi:
        _sliding(x[split - b : hi - a + 1], b - a + 1, is_min, o[split : hi + 1], tmp, tmp2)


@_jit
def _since(left, right, o, lo, hi, a, b, v0, strict, work):
    """``left S[a, b] right`` on ``[lo, hi]`` (``b < 0``: from 0): `_until` on the rows
    reversed in time (``s = hi - t``; sample ``v0``, the first any window reads, becomes the
    until's ``e_hi``; `stljax.kernels.program.since_window` gives ``b``). ``left`` is read on
    ``[v0, hi]`` (``(v0, hi]`` when strict), ``right`` on ``[v0, hi - a]``; a time ``t < a``
    has an empty window (-inf)."""
    first = max(lo, a)
    if first > lo:
        o[lo : min(first, hi + 1)] = -np.inf
    if first > hi:
        return
    e = hi - v0
    rev_left, rev_right, rev_out = work[_REVERSED], work[_REVERSED + 1], work[_REVERSED + 2]
    for s in range(e if strict else e + 1):
        rev_left[s] = left[hi - s]
    for s in range(a, e + 1):
        rev_right[s] = right[hi - s]
    # (the until's doubling levels, work[_LEVELS:], stop before the reversed rows)
    _until(rev_left, rev_right, rev_out, 0, hi - first, a, b, e, strict, work)
    for t in range(first, hi + 1):
        o[t] = rev_out[hi - t]


@_inline
def _signed(v, negate):
    return -v if negate else v  # not `v * sign`: a float64 sign would promote the loop


@_jit
def _predicates(o, planes, lo, group, rows, weights, counts, bounds, is_min, negate, tmp):
    """``o = op over the predicates `group` of (a . s - b)`` at the times ``lo ..`` (negated
    first when ``negate``: ``-min(p) = max(-p)``), one fused pass per one-channel predicate.

    (Several predicates in one pass are no faster: the passes run from L1, at the speed of the
    NaN-propagating min/max; docs/performance.md.)"""
    n = o.shape[0]
    for j in range(group.shape[0]):
        p = group[j]
        bound = bounds[p]
        x0 = planes[rows[p, 0]][lo : lo + n]
        w0 = weights[p, 0]
        if counts[p] > 1:  # the sum in channel order, as the JAX kernels, then x0 * 1
            acc = tmp[:n]
            for t in range(n):
                acc[t] = x0[t] * w0
            for i in range(1, counts[p]):
                xi, wi = planes[rows[p, i]][lo : lo + n], weights[p, i]
                for t in range(n):
                    acc[t] = acc[t] + xi[t] * wi
            x0 = acc
            for t in range(n):
                v = _signed(x0[t] - bound, negate)
                if j == 0:
                    o[t] = v
                else:
                    o[t] = _op(o[t], v, is_min)
        elif j == 0:  # (unswitched by hand: LLVM keeps `j == 0` in the loop)
            for t in range(n):
                o[t] = _signed(x0[t] * w0 - bound, negate)
        else:
            for t in range(n):
                o[t] = _op(o[t], _signed(x0[t] * w0 - bound, negate), is_min)


@_inline
def _copy_column(x, c, plane, first):
    for t in range(first, x.shape[0]):
        plane[t] = x[t, c]


@_jit
def copy_planes(x, used, planes):
    """``planes[r] = x[:, used[r]]``: the channels the predicates read, made contiguous. Each
    common channel count gets its own copy of the loop, in which LLVM knows the stride
    (faster than one generic loop, docs/performance.md)."""
    n = x.shape[1]
    for r in range(used.shape[0]):
        if n == 4:
            _copy_column(x, used[r], planes[r], 0)
        elif n == 2:
            _copy_column(x, used[r], planes[r], 0)
        else:
            _copy_column(x, used[r], planes[r], 0)


@_jit
def copy_checked(x, used, planes, steps, limit_bits):
    """`copy_planes` of the first ``steps`` samples and `within` of all: whether every sample
    of ``x`` passes the range check. Four float32 channels are copied by the vector
    transpose of `stljax.kernels.deinterleave`, which checks the samples it loads on the way."""
    first, ok = 0, True
    if x.shape[1] == 4:
        rows = [-1, -1, -1, -1]
        for r in range(used.shape[0]):
            rows[used[r]] = r
        first, ok = copy_four(x[:steps], planes, (rows[0], rows[1], rows[2], rows[3]),
                              limit_bits)
    if not (ok and within(x[first:], limit_bits)):
        return False
    for r in range(used.shape[0]):
        _copy_column(x[:steps], used[r], planes[r], first)
    return True


@_jit
def samples_read(ops):
    """How many leading samples of a trajectory the program reads: one past the last time of
    its predicate (PRED, EXPR) instructions. Only those are copied into the planes (the
    nested until of the benchmarks reads 131 of 1 000)."""
    steps = 0
    for k in range(ops.shape[0]):
        if ops[k, 0] == P.PRED or ops[k, 0] == P.EXPR:
            steps = max(steps, ops[k, 2] + 1)
    return steps


@_jit
def execute(k, ops, args, rows, weights, counts, bounds, strict, buf, planes, work, ones):
    """Run instruction ``k`` of a program on the current trajectory, writing ``buf[k]``."""
    kind, lo, hi, c0, c1, a, b, aux = (ops[k, 0], ops[k, 1], ops[k, 2], ops[k, 3], ops[k, 4],
                                       ops[k, 5], ops[k, 6], ops[k, 7])
    o = buf[k]
    view = o[lo : hi + 1]
    if kind == P.FILL:
        view[:] = np.inf if aux > 0 else -np.inf
    elif kind == P.PRED:
        _predicates(view, planes, lo, args[c0:c1], rows, weights, counts, bounds, aux == 0,
                    a != 0, work[0])
    elif kind == P.NEG:
        x0 = buf[c0][lo : hi + 1]
        for t in range(view.shape[0]):
            view[t] = -x0[t]
    elif kind == P.MIN or kind == P.MAX:
        view[:] = buf[args[c0]][lo : hi + 1]
        for j in range(c0 + 1, c1):
            _combine(view, buf[args[j]][lo : hi + 1], kind == P.MIN)
    elif kind == P.IMPLIES:
        x0, x1 = buf[c0][lo : hi + 1], buf[c1][lo : hi + 1]
        for t in range(view.shape[0]):
            view[t] = np.maximum(-x0[t], x1[t])
    elif kind == P.WMIN or kind == P.WMAX:
        _window(buf[c0], o, lo, hi, a, b, aux, kind == P.WMIN, work[0], work[1])
    elif kind == P.UNTIL:
        left = ones if c0 < 0 else buf[c0]
        _until(left, buf[c1], o, lo, hi, a, b, aux, strict, work)
    elif kind == P.PMIN or kind == P.PMAX:
        _past_window(buf[c0], o, lo, hi, a, b, kind == P.PMIN, work[0], work[1])
    elif kind == P.SINCE:
        left = ones if c0 < 0 else buf[c0]
        _since(left, buf[c1], o, lo, hi, a, b, aux, strict, work)


@_jit
def _run_program(ops, args, rows, weights, counts, bounds, strict, buf, planes, work, ones):
    """Run the program on the trajectory whose channels are in ``planes``, filling ``buf``
    (row k: instruction k)."""
    for k in range(ops.shape[0]):
        execute(k, ops, args, rows, weights, counts, bounds, strict, buf, planes, work, ones)


@_jit
def within(x, limit_bits):
    """Whether every sample of the trajectory ``x`` has ``|x| <= limit`` (False for NaN and
    infinities beyond it), ``limit_bits`` being the limit's bit pattern (`limit_bits`; -1: no
    sample passes). One vectorised pass, at the memory's speed, in integers: IEEE magnitudes
    order as their bit patterns (NaN above infinity), and no floating-point flag of a caller
    (``fastmath``, into which LLVM may inline this) can fold an integer comparison away."""
    flat = x.reshape(-1)
    ok = True
    if flat.itemsize == 4:  # np.bitwise_and keeps int32; `&` widens to int64 (docs/performance.md)
        bits32, mask, limit32 = flat.view(np.int32), np.int32(0x7FFFFFFF), np.int32(limit_bits)
        for k in range(bits32.shape[0]):
            ok &= np.bitwise_and(bits32[k], mask) <= limit32
    else:
        bits64 = flat.view(np.int64)
        for k in range(bits64.shape[0]):
            ok &= (bits64[k] & 0x7FFFFFFFFFFFFFFF) <= limit_bits
    return ok


@_jit
def _infinity_bits(x):
    """The bit pattern of +inf in the dtype of ``x``: `within` it finds the NaN samples."""
    return 0x7F800000 if x.itemsize == 4 else 0x7FF0000000000000


def limit_bits(limit: np.floating) -> int:
    """The bit pattern that `within` compares with: of ``|limit|``, or -1 for a negative
    ``limit`` (no sample passes)."""
    if limit < 0:
        return -1
    return int(np.asarray(limit).view(np.int32 if limit.dtype.itemsize == 4 else np.int64))


@_jit
def work_buffers(signal, n_ops, n_used, row_length):
    """Per-thread buffers: the program rows, the channel planes, the work rows and the
    +inf row of an until whose left operand is never read."""
    dtype = signal.dtype
    return (np.empty((n_ops, row_length), dtype), np.empty((max(n_used, 1), signal.shape[1]),
            dtype), np.empty((_WORK_ROWS, row_length), dtype),
            np.full(row_length, np.inf, dtype))


@_jit
def poison(buf, planes, work):
    """Fill the program rows, the channel planes and the work rows with NaN (the test hook
    `nan_filled_buffers`: a sample read that no instruction wrote shows as NaN)."""
    buf[:] = np.nan
    planes[:] = np.nan
    work[:] = np.nan


@numba.njit(cache=True, nogil=True, error_model="numpy")
def evaluate_batch(signal, ops, args, rows, weights, counts, bounds, used, row_length, out_lo,
                   strict, nan_anywhere, nan_fill, out):
    """Evaluate a program on every trajectory of ``signal`` (releases the GIL: the driver runs
    one call per thread on slices of the batch).

    Args:
        signal: ``(B, T, n)`` C-contiguous float32 or float64.
        ops, args, row_length, out_lo: from `stljax.kernels.program.Program`.
        rows, weights, counts, bounds, used: `stljax.kernels.program.PredicateTables`, in the signal
            dtype.
        strict: the strict until convention.
        nan_anywhere: a NaN sample anywhere makes the trajectory NaN (robustness at one time).
        nan_fill: fill every buffer with NaN before each trajectory (`nan_filled_buffers`).
        out: ``(B, L)`` output, the root at the times ``out_lo ..``.
    """
    K, L, steps = ops.shape[0], out.shape[1], samples_read(ops)
    buf, planes, work, ones = work_buffers(signal, K, used.shape[0], row_length)
    no_nan = _infinity_bits(signal)  # `within` this passes every sample but NaN
    for i in range(signal.shape[0]):
        if nan_fill:
            poison(buf, planes, work)
        if not nan_anywhere:
            copy_planes(signal[i][:steps], used, planes)
        elif not copy_checked(signal[i], used, planes, steps, no_nan):
            out[i] = np.nan
            continue
        _run_program(ops, args, rows, weights, counts, bounds, strict, buf, planes, work, ones)
        out[i] = buf[K - 1][out_lo : out_lo + L]


def evaluate_fused_batch(signal, ops, args, rows, weights, counts, bounds, used, row_length,
                         out_lo, strict, limit, nan_fill, expressions, out, bad):
    """`evaluate_batch` for a program with EXPR instructions, run by the generated
    ``expressions`` of `stljax.kernels.fused` (a first-class function, so that this is compiled
    once);
    a trajectory with a sample beyond the limit (`within`) is flagged in ``bad``. Not jitted
    here: `stljax.kernels.fused` compiles it per dtype with an explicit signature. It lives in this
    module so that numba's cache of it is invalidated with the functions it calls."""
    K, L, steps = ops.shape[0], out.shape[1], samples_read(ops)
    buf, planes, work, ones = work_buffers(signal, K, used.shape[0], row_length)
    for i in range(signal.shape[0]):
        if nan_fill:
            poison(buf, planes, work)
        if not copy_checked(signal[i], used, planes, steps, limit):
            bad[i] = True
            continue
        for k in range(K):
            if ops[k, 0] == P.EXPR:
                expressions(ops[k, 3], planes, ops[k, 1], ops[k, 2], buf[k], weights, bounds)
            else:
                execute(k, ops, args, rows, weights, counts, bounds, strict, buf, planes,
                        work, ones)
        out[i] = buf[K - 1][out_lo : out_lo + L]


# ---------------------------------------------------------------------------------------------
# The driver


@functools.lru_cache(maxsize=256)
def tables(predicates: tuple[Predicate, ...], dtype: np.dtype) -> P.PredicateTables:
    """`stljax.kernels.program.predicate_tables`, cached."""
    return P.predicate_tables(predicates, dtype)


def aligned_empty(shape: tuple[int, ...], dtype: np.dtype) -> np.ndarray:
    """An uninitialised C-contiguous array on a 64-byte boundary, which `jax.device_put`
    wraps without a copy on the CPU."""
    size = math.prod(shape) * dtype.itemsize
    raw = np.empty(size + _ALIGNMENT, np.uint8)
    offset = -raw.ctypes.data % _ALIGNMENT
    return raw[offset : offset + size].view(dtype).reshape(shape)


_ALIGNMENT = 64

#: Trajectory-steps below which the driver runs one thread (a thread's start costs more).
_MIN_STEPS_PER_THREAD = 50_000


@functools.cache
def _pool() -> concurrent.futures.ThreadPoolExecutor:
    return concurrent.futures.ThreadPoolExecutor(_threads(), thread_name_prefix="stljax-native")


@functools.cache
def _threads() -> int:
    return max(len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
               else (os.cpu_count() or 1), 1)


_NAN_FILL = [False]


@contextlib.contextmanager
def nan_filled_buffers() -> Iterator[None]:
    """Test hook: inside, both CPU engines fill every work buffer (program rows, channel
    planes, work rows) with NaN before each trajectory, so that a read of a sample no
    instruction wrote shows as NaN in the result instead of reading stale memory."""
    before = _NAN_FILL[0]
    _NAN_FILL[0] = True
    try:
        yield
    finally:
        _NAN_FILL[0] = before


def nan_fill() -> bool:
    """Whether `nan_filled_buffers` is on."""
    return _NAN_FILL[0]


def run(
    plan: PlanNode,
    predicates: tuple[Predicate, ...],
    signal: np.ndarray,
    lo: int,
    hi: int,
    *,
    strict: bool,
    truncate: bool,
    nan_anywhere: bool,
) -> np.ndarray:
    """``(B, hi - lo + 1)`` robustness (64-byte aligned) of ``plan`` at the times ``lo..hi`` of
    a ``(B, T, n)`` float32/float64 batch."""
    B, T, _ = signal.shape
    prog = P.compile_program(plan, T, lo, hi, strict=strict, truncate=truncate)
    tab = tables(predicates, signal.dtype)
    out = aligned_empty((B, prog.n_out), signal.dtype)
    signal = np.ascontiguousarray(signal).view()
    # one compiled signature for read-only buffers (JAX's, np.load's) and writable ones: the
    # interpreter compiles for ~20 s per signature
    signal.flags.writeable = False
    fill = nan_fill()

    def piece(start: int, stop: int) -> None:
        evaluate_batch(
            signal[start:stop], prog.ops, prog.args, tab.rows, tab.weights, tab.counts,
            tab.bounds, tab.used, prog.row_length, prog.out_lo, strict, nan_anywhere,
            fill, out[start:stop],
        )

    run_in_slices(B, T, piece)
    return out


def run_in_slices(B: int, T: int, piece: Callable[[int, int], None]) -> None:
    """``piece(start, stop)`` on one slice of the ``B`` trajectories per core (one slice for
    small batches), on the thread pool."""
    pieces = max(min(_threads(), B * T // _MIN_STEPS_PER_THREAD), 1)
    cuts = [B * k // pieces for k in range(pieces + 1)]

    def flushed(start: int, stop: int) -> None:  # XLA:CPU's float mode, in this thread
        before = flush_denormals()
        try:
            piece(start, stop)
        finally:
            restore_float_mode(before)

    if pieces == 1:
        flushed(0, B)
        return
    for future in [_pool().submit(flushed, cuts[k], cuts[k + 1]) for k in range(pieces)]:
        future.result()
