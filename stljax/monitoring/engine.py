"""The online monitor's compiled step: new samples in, the values that became final out.

Streams run in step (every stream of a batch has the same number of samples), so the times a
node has computed are shared and only the values are per stream: values live in ``(rows, B)``
arrays, a row per time slot, and every loop over streams is the innermost one, over contiguous
memory. One call takes a chunk of samples in passes of at most ``lead`` samples: the
predicates of the pass, then every node (children first) computes the values its operands now
allow, at most ``lead`` of them, so that no node runs further ahead of its parents than
`stljax.monitoring.program` sized its ring for. After the last sample (``final``) passes go on
without samples, and every window reads the identity of its min/max past the last sample, which
is how the offline truncated semantics clips it.

Each value is the offline kernels' to the bit (`stljax.kernels.evaluation`): the predicates
``((s_0 a_0 + s_1 a_1) + ...) - b`` without fused multiply-add in XLA:CPU's float mode (FTZ and
DAZ, set by the caller), NaN-propagating ``llvm.minimum``/``llvm.maximum`` (which order -0 below
+0) for every combination, over the same windows. A bounded window (G, F, O, H) is the van Herk /
Gil-Werman algorithm streamed: for width ``w`` the child's times are cut into blocks of ``w``;
when a block completes its suffix extremes are computed once, and the window at any time is the
suffix extreme of one block combined with the running extreme of the next: O(1) per value
whatever the width, no branch on the data, the child's identity standing for the times before
the first sample (past windows) and after the last one (final). Until and since over a bounded
window loop over it (O(b) per value); an unbounded past window keeps one running value (since:
``s(t) = min(l(t), max(r(t), s(t-1)))``, strict ``max(r(t), min(l(t), s(t-1)))``).

With ``explain`` every value carries its witness, ``time * P + occurrence`` of the predicate
sample it equals up to sign (-1: a constant or a NaN decided). On ties a window keeps its
earliest time and a boolean node its first operand; within until and since, the right operand
at ``t'`` before the left one held up to it (any of the tied samples has the value).
"""

from __future__ import annotations

import numba
import numpy as np

from stljax.kernels.intrinsics import maximum
from stljax.kernels.intrinsics import minimum
from stljax.monitoring.program import AUX
from stljax.monitoring.program import COUNT
from stljax.monitoring.program import END
from stljax.monitoring.program import FIRST
from stljax.monitoring.program import KIND
from stljax.monitoring.program import POLARITY
from stljax.monitoring.program import PRED
from stljax.monitoring.program import RING
from stljax.monitoring.program import RING_CAP
from stljax.monitoring.program import START

# Columns of the integer state ``(N, STATE)``, shared by the streams: the next time to
# compute; the next (shifted) time a window takes, and that of an until/since's gap window.
READY, ABSORBED, ABSORBED_GAP = range(3)
STATE = 3

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")
# small helpers: LLVM inlines them (numba's own inlining compiled the kernel 3x slower)
_inline = numba.njit(cache=True, error_model="numpy")

# Kind codes (`stljax.monitoring.program.KINDS`).
_TRUE, _FALSE, _PRED, _NOT, _AND, _OR, _IMPLIES = 0, 1, 2, 3, 4, 5, 6
_ALWAYS, _EVENTUALLY, _UNTIL, _RELEASE = 7, 8, 9, 10
_ONCE, _HISTORICALLY, _SINCE, _TRIGGER = 11, 12, 13, 14


@_inline
def _op(x, y, is_min):
    return minimum(x, y) if is_min else maximum(x, y)


@_inline
def _keeps(v, x):
    """Whether ``v``, the min/max of ``x`` and another value, is ``x`` (for the witness)."""
    return v == x and np.signbit(v) == np.signbit(x)


@_inline
def _slot(nodes, row, t):
    return nodes[row, RING] + (t & (nodes[row, RING_CAP] - 1))


@_jit
def advance(nodes, children, channels, counts, weights, bounds, consts, strict, explain, lead,
            samples, n0, unknown, final, vals, wits, aux, auxw, ints, out, out_wits):
    """Advance the streams by one chunk of samples, or by the final passes.

    Args:
        nodes, children, channels, counts: the program's tables (int64).
        weights: ``(P, K)``, bounds ``(P,)``, consts ``(2,)`` = (+inf, -inf): in the dtype.
        strict: the strict until/since convention; explain: keep witnesses; lead: the most
            values a node computes per pass (the program's).
        samples: ``(B, k, n)`` new samples; with ``unknown`` only ``k`` counts: samples whose
            predicate values are unknown (+1: each node's lower bound, -1: its upper bound).
        n0: samples seen before this chunk; final: no more samples (``n0`` in all): finish.
        vals, wits: ``(R, B)`` rings of values and witnesses; aux, auxw ``(A, B)`` window state;
            ints ``(N, STATE)``: updated in place.
        out, out_wits: ``(B, M)``: the root's new values (and witnesses), in time order.

    Returns:
        How many root values were produced (for every stream).
    """
    N = nodes.shape[0]
    root = N - 1
    m = 0
    k = samples.shape[1]
    start = 0
    while True:  # one pass per `lead` samples, or per final round
        if final:
            if ints[root, READY] >= n0:
                break
            stop = start
            n = n0
        else:
            if start >= k:
                break
            stop = min(start + lead, k)
            n = n0 + stop
        for row in range(N):
            if nodes[row, KIND] <= _PRED:
                done = 0
                if not final:
                    _leaves(row, n0 + start, samples, start, stop, unknown, nodes, channels,
                            counts, weights, bounds, consts, explain, vals, wits, ints)
                    done = stop - start
            else:
                done = _node(row, n, final, lead, nodes, children, consts, strict, explain,
                             vals, wits, aux, auxw, ints)
            if row == root:
                m = _emit(root, ints[root, READY] - done, done, m, nodes, explain, vals, wits,
                          out, out_wits)
        start = stop
    return m


@_jit
def _emit(root, first, count, m, nodes, explain, vals, wits, out, out_wits):
    B = vals.shape[1]
    for t in range(first, first + count):
        slot = _slot(nodes, root, t)
        for s in range(B):
            out[s, m] = vals[slot, s]
            if explain:
                out_wits[s, m] = wits[slot, s]
        m += 1
    return m


@_jit
def _leaves(row, tau0, samples, start, stop, unknown, nodes, channels, counts, weights, bounds,
            consts, explain, vals, wits, ints):
    kind = nodes[row, KIND]
    B = vals.shape[1]
    P = counts.shape[0]
    p = nodes[row, PRED]
    for i in range(start, stop):
        tau = tau0 + i - start
        slot = _slot(nodes, row, tau)
        if kind == _TRUE or kind == _FALSE or unknown != 0:
            if kind == _TRUE:
                v = consts[0]
            elif kind == _FALSE:
                v = consts[1]
            else:
                v = consts[1] if unknown * nodes[row, POLARITY] > 0 else consts[0]
            for s in range(B):
                vals[slot, s] = v
                if explain:
                    wits[slot, s] = -1
            continue
        bound = bounds[p]
        w0 = weights[p, 0]
        c0 = channels[p, 0]
        for s in range(B):
            acc = samples[s, i, c0] * w0
            for j in range(1, counts[p]):
                acc = acc + samples[s, i, channels[p, j]] * weights[p, j]
            v = acc - bound
            vals[slot, s] = v
            if explain:
                wits[slot, s] = tau * P + p if v == v else -1
    ints[row, READY] = tau0 + stop - start


@_jit
def _node(row, n, final, lead, nodes, children, consts, strict, explain, vals, wits, aux, auxw,
          ints):
    """Compute the values of node ``row`` that its operands allow, with ``n`` samples in
    (``final``: no more to come), at most ``lead``. Returns how many."""
    kind = nodes[row, KIND]
    if kind <= _PRED:
        return 0
    t0 = ints[row, READY]
    first = nodes[row, FIRST]
    c0 = children[first]
    a = nodes[row, START]
    b = nodes[row, END]
    if kind <= _IMPLIES:
        hi = n
        for j in range(nodes[row, COUNT]):
            hi = min(hi, ints[children[first + j], READY])
    elif kind == _ALWAYS or kind == _EVENTUALLY:
        hi = n if final and ints[c0, READY] >= n else ints[c0, READY] - b
    elif kind == _ONCE or kind == _HISTORICALLY:
        hi = min(n, ints[c0, READY] + a)
    elif kind == _UNTIL or kind == _RELEASE:
        ready = min(ints[c0, READY], ints[children[first + 1], READY])
        hi = n if final and ready >= n else ready - b
    else:
        hi = min(n, ints[c0, READY], ints[children[first + 1], READY] + a)
    t1 = min(hi, t0 + lead)
    if t1 <= t0:
        return 0
    if kind <= _IMPLIES:
        _boolean(row, kind, t0, t1, first, nodes, children, explain, vals, wits)
    elif kind <= _EVENTUALLY or kind <= _HISTORICALLY and kind >= _ONCE:
        is_min = kind == _ALWAYS or kind == _HISTORICALLY
        past = kind >= _ONCE
        if b < 0:
            _running(row, c0, t0, t1, a, is_min, consts, nodes, explain, vals, wits, aux, auxw)
        else:
            _blocks(row, c0, t0, t1, a, b, past, n if final else -1, is_min, consts, nodes,
                    explain, vals, wits, aux, auxw, ints)
    elif kind == _UNTIL or kind == _RELEASE:
        _binary_blocks(row, c0, children[first + 1], t0, t1, a, b, False, n if final else -1,
                       kind == _RELEASE, strict, consts, nodes, explain, vals, wits, aux, auxw,
                       ints)
    elif b >= 0:
        _binary_blocks(row, c0, children[first + 1], t0, t1, a, b, True, -1,
                       kind == _TRIGGER, strict, consts, nodes, explain, vals, wits, aux, auxw,
                       ints)
    else:
        _since(row, c0, children[first + 1], t0, t1, a, kind == _TRIGGER, strict, consts,
               nodes, explain, vals, wits, aux, auxw)
    ints[row, READY] = t1
    return t1 - t0


@_jit
def _boolean(row, kind, t0, t1, first, nodes, children, explain, vals, wits):
    B = vals.shape[1]
    count = nodes[row, COUNT]
    c0 = children[first]
    for t in range(t0, t1):
        out = _slot(nodes, row, t)
        s0 = _slot(nodes, c0, t)
        if kind == _NOT:
            for s in range(B):
                vals[out, s] = -vals[s0, s]
                if explain:
                    wits[out, s] = wits[s0, s]
        elif kind == _IMPLIES:
            s1 = _slot(nodes, children[first + 1], t)
            for s in range(B):
                x = -vals[s0, s]
                v = maximum(x, vals[s1, s])
                vals[out, s] = v
                if explain:
                    wits[out, s] = -1 if v != v else (wits[s0, s] if _keeps(v, x) else
                                                      wits[s1, s])
        else:
            is_min = kind == _AND
            for s in range(B):
                vals[out, s] = vals[s0, s]
                if explain:
                    wits[out, s] = wits[s0, s]
            for j in range(1, count):
                sj = _slot(nodes, children[first + j], t)
                for s in range(B):
                    x = vals[out, s]
                    v = _op(x, vals[sj, s], is_min)
                    vals[out, s] = v
                    if explain and not _keeps(v, x):
                        wits[out, s] = wits[sj, s]
            if explain:
                for s in range(B):
                    if vals[out, s] != vals[out, s]:
                        wits[out, s] = -1


@_jit
def _running(row, c0, t0, t1, a, is_min, consts, nodes, explain, vals, wits, aux, auxw):
    """Unbounded once/historically: the running extreme of the child up to ``t - a``."""
    B = vals.shape[1]
    r = nodes[row, AUX]
    for t in range(t0, t1):
        out = _slot(nodes, row, t)
        if t < a:
            for s in range(B):
                vals[out, s] = consts[0] if is_min else consts[1]
                if explain:
                    wits[out, s] = -1
            continue
        src = _slot(nodes, c0, t - a)
        for s in range(B):
            x = vals[src, s]
            if t == a:
                v = x
                wv = wits[src, s] if explain else -1
            else:
                old = aux[r, s]
                v = _op(old, x, is_min)
                wv = (auxw[r, s] if _keeps(v, old) else wits[src, s]) if explain else -1
            if v != v:
                wv = -1
            aux[r, s] = v
            vals[out, s] = v
            if explain:
                auxw[r, s] = wv
                wits[out, s] = wv


@_inline
def _valid(u, end):
    return u >= 0 and (end < 0 or u < end)


@_jit
def _absorb(c0, hi, w, shift, end, is_min, base, row, col, consts, nodes, explain, vals, wits,
            aux, auxw, ints):
    """Take the child's values up to shifted time ``hi`` into a window's blocks of ``w`` (rows
    ``base..base+w-1``: the last complete block's suffix extremes; ``base+w``: the running
    extreme of the current block); ``ints[row, col]``: the next shifted time to take. The
    child's identity stands for times before 0 and from ``end`` on (``end < 0``: none)."""
    B = vals.shape[1]
    ident = consts[0] if is_min else consts[1]
    running = base + w
    for v_time in range(ints[row, col], hi + 1):
        u = v_time - shift
        j = v_time % w
        ok = _valid(u, end)
        src = _slot(nodes, c0, u) if ok else 0
        for s in range(B):
            x = vals[src, s] if ok else ident
            if j == 0:
                aux[running, s] = x
                if explain:
                    auxw[running, s] = wits[src, s] if ok else -1
            else:
                old = aux[running, s]
                v = _op(old, x, is_min)
                aux[running, s] = v
                if explain and not _keeps(v, old):
                    auxw[running, s] = wits[src, s] if ok else -1
        if j == w - 1:  # a block completes: its suffix extremes, latest first
            for i in range(w - 1, -1, -1):
                ui = u - (w - 1 - i)
                ok = _valid(ui, end)
                si = _slot(nodes, c0, ui) if ok else 0
                for s in range(B):
                    x = vals[si, s] if ok else ident
                    if i == w - 1:
                        aux[base + i, s] = x
                        if explain:
                            auxw[base + i, s] = wits[si, s] if ok else -1
                    else:
                        later = aux[base + i + 1, s]
                        v = _op(x, later, is_min)
                        aux[base + i, s] = v
                        if explain:
                            auxw[base + i, s] = ((wits[si, s] if ok else -1)
                                                 if _keeps(v, x) else auxw[base + i + 1, s])
    ints[row, col] = max(ints[row, col], hi + 1)


@_inline
def _query(s, lo, w, base, is_min, explain, aux, auxw):
    """The extreme over the shifted times ``lo..lo+w-1`` (all taken): one block's suffix
    extreme, with the next block's running one unless ``lo`` starts a block."""
    j = lo % w
    if j == 0:
        return aux[base, s], (auxw[base, s] if explain else -1)
    x = aux[base + j, s]
    v = _op(x, aux[base + w, s], is_min)
    wv = (auxw[base + j, s] if _keeps(v, x) else auxw[base + w, s]) if explain else -1
    return v, wv


@_jit
def _blocks(row, c0, t0, t1, a, b, past, end, is_min, consts, nodes, explain, vals, wits, aux,
            auxw, ints):
    """A bounded window (module doc): the window of time ``t`` ends at ``t + b`` (future) or
    ``t - a`` (past) and has width ``w = b - a + 1``; a past window's times are shifted by
    ``b`` so that its blocks start at 0."""
    B = vals.shape[1]
    w = b - a + 1
    shift = b if past else 0
    base = nodes[row, AUX]
    for t in range(t0, t1):
        hi = (t - a if past else t + b) + shift
        _absorb(c0, hi, w, shift, end, is_min, base, row, ABSORBED, consts, nodes, explain,
                vals, wits, aux, auxw, ints)
        out = _slot(nodes, row, t)
        for s in range(B):
            v, wv = _query(s, hi - w + 1, w, base, is_min, explain, aux, auxw)
            vals[out, s] = v
            if explain:
                wits[out, s] = -1 if v != v else wv


@_inline
def _pair(left, wl, right, wr, strict, dual):
    """The element of until/since at one time: (held, value) = (l, min(r, l)) (strict: r;
    release/trigger: max)."""
    if strict:
        return left, wl, right, wr
    v = _op(right, left, not dual)
    return left, wl, v, (wr if _keeps(v, right) else wl)


@_inline
def _then(hA, whA, vA, wvA, hB, whB, vB, wvB, dual):
    """Until's composition of an earlier segment A and a later one B: held ``min(hA, hB)``,
    value ``max(vA, min(hA, vB))`` (release: min and max swapped)."""
    held = _op(hA, hB, not dual)
    wh = whA if _keeps(held, hA) else whB
    x = _op(hA, vB, not dual)
    wx = wvB if _keeps(x, vB) else whA
    value = _op(vA, x, dual)
    return held, wh, value, (wvA if _keeps(value, vA) else wx)


@_inline
def _after(hA, whA, vA, wvA, hB, whB, vB, wvB, dual):
    """Since's composition of an earlier segment A and a later one B: held ``min(hA, hB)``,
    value ``max(vB, min(hB, vA))`` (trigger: min and max swapped); A wins ties (earliest)."""
    held = _op(hA, hB, not dual)
    wh = whA if _keeps(held, hA) else whB
    x = _op(vA, hB, not dual)
    wx = wvA if _keeps(x, vA) else whB
    value = _op(x, vB, dual)
    return held, wh, value, (wx if _keeps(value, x) else wvB)


@_jit
def _absorb_pair(c0, c1, hi, w, shift, end, dual, strict, since, base, row, col, consts, nodes,
                 explain, vals, wits, aux, auxw, ints):
    """`_absorb` for the (held, value) elements of until/since: rows ``base..base+w-1`` and
    ``base+w+1..base+2w`` the suffix compositions of the last complete block, ``base+w`` and
    ``base+2w+1`` the running composition of the current one."""
    B = vals.shape[1]
    h_ident = consts[0] if not dual else consts[1]
    v_ident = consts[1] if not dual else consts[0]
    hr = base + w
    vbase = base + w + 1
    vr = vbase + w
    # Times outside the signal (before 0, from ``end`` on) are no elements at all, not
    # identity elements: composed with an identity, a NaN held value (a left operand that no
    # time of the window reads) would turn the value into NaN. They form a prefix (since) or
    # a suffix (until) of the times, so a range of them is empty iff both its ends are.
    for v_time in range(ints[row, col], hi + 1):
        u = v_time - shift
        j = v_time % w
        ok = _valid(u, end)
        sl = _slot(nodes, c0, u) if ok else 0
        sr = _slot(nodes, c1, u) if ok else 0
        after = j != 0 and _valid(u - 1, end)  # the current block holds an element already
        # (outside with j != 0: nothing to add to the running composition)
        for s in range(B if ok or j == 0 else 0):
            if ok:
                h, wh, v, wv = _pair(vals[sl, s], wits[sl, s] if explain else -1, vals[sr, s],
                                     wits[sr, s] if explain else -1, strict, dual)
            else:
                h, wh, v, wv = h_ident, -1, v_ident, -1
            if after:
                if since:
                    h, wh, v, wv = _after(aux[hr, s], auxw[hr, s] if explain else -1,
                                          aux[vr, s], auxw[vr, s] if explain else -1,
                                          h, wh, v, wv, dual)
                else:
                    h, wh, v, wv = _then(aux[hr, s], auxw[hr, s] if explain else -1,
                                         aux[vr, s], auxw[vr, s] if explain else -1,
                                         h, wh, v, wv, dual)
            aux[hr, s] = h
            aux[vr, s] = v
            if explain:
                auxw[hr, s] = wh
                auxw[vr, s] = wv
        if j == w - 1:  # a block completes: its suffix compositions, latest first
            for i in range(w - 1, -1, -1):
                ui = u - (w - 1 - i)
                ok = _valid(ui, end)
                sl = _slot(nodes, c0, ui) if ok else 0
                sr = _slot(nodes, c1, ui) if ok else 0
                rest = i != w - 1 and (_valid(ui + 1, end) or _valid(u, end))
                for s in range(B):
                    if ok:
                        h, wh, v, wv = _pair(vals[sl, s], wits[sl, s] if explain else -1,
                                             vals[sr, s], wits[sr, s] if explain else -1,
                                             strict, dual)
                    else:
                        h, wh, v, wv = h_ident, -1, v_ident, -1
                    if rest:
                        lh, lwh = aux[base + i + 1, s], auxw[base + i + 1, s] if explain else -1
                        lv, lwv = aux[vbase + i + 1, s], auxw[vbase + i + 1, s] if explain \
                            else -1
                        if not ok:
                            h, wh, v, wv = lh, lwh, lv, lwv
                        elif since:
                            h, wh, v, wv = _after(h, wh, v, wv, lh, lwh, lv, lwv, dual)
                        else:
                            h, wh, v, wv = _then(h, wh, v, wv, lh, lwh, lv, lwv, dual)
                    aux[base + i, s] = h
                    aux[vbase + i, s] = v
                    if explain:
                        auxw[base + i, s] = wh
                        auxw[vbase + i, s] = wv
    ints[row, col] = max(ints[row, col], hi + 1)


@_inline
def _query_pair(s, lo, w, base, dual, since, parts, explain, aux, auxw):
    """The value of the composition over the shifted times ``lo..lo+w-1`` (all taken):
    ``parts`` (`_parts`) says which of its two pieces hold elements."""
    j = lo % w
    vbase = base + w + 1
    if j == 0 or parts == 1:  # one block, or the earlier piece alone
        return aux[vbase + j, s], (auxw[vbase + j, s] if explain else -1)
    if parts == 2:  # the later piece alone
        return aux[vbase + w, s], (auxw[vbase + w, s] if explain else -1)
    hA, whA = aux[base + j, s], auxw[base + j, s] if explain else -1
    vA, wvA = aux[vbase + j, s], auxw[vbase + j, s] if explain else -1
    hB, whB = aux[base + w, s], auxw[base + w, s] if explain else -1
    vB, wvB = aux[vbase + w, s], auxw[vbase + w, s] if explain else -1
    if since:
        h, wh, v, wv = _after(hA, whA, vA, wvA, hB, whB, vB, wvB, dual)
    else:
        h, wh, v, wv = _then(hA, whA, vA, wvA, hB, whB, vB, wvB, dual)
    return v, wv


@_inline
def _parts(lo, w, shift, end):
    """Which pieces of the window ``lo..lo+w-1`` (shifted) hold times inside the signal: 0
    both, 1 the earlier (the last complete block's suffix), 2 the later (the current block)."""
    j = lo % w
    if j == 0:
        return 1
    a0, a1 = lo - shift, lo - j + w - 1 - shift
    b0, b1 = a1 + 1, lo + w - 1 - shift
    if not (_valid(b0, end) or _valid(b1, end)):
        return 1
    if not (_valid(a0, end) or _valid(a1, end)):
        return 2
    return 0


@_jit
def _binary_blocks(row, c0, c1, t0, t1, a, b, since, end, dual, strict, consts, nodes,
                   explain, vals, wits, aux, auxw, ints):
    """Bounded until/release (``since``: since/trigger), O(1) per value: the composition of
    the (held, value) elements over the window (blocks as for `_blocks`), combined with the
    left operand's extreme over the ``a`` steps between ``t`` and the window (until: ``[t,
    t+a-1]``; since: ``[t-a+1, t]``), a window of its own (rows after the pair's)."""
    B = vals.shape[1]
    w = b - a + 1
    shift = b if since else 0
    base = nodes[row, AUX]
    gap = base + 2 * w + 2  # the left operand's window of width a
    empty = consts[1] if not dual else consts[0]
    for t in range(t0, t1):
        out = _slot(nodes, row, t)
        if (since and t < a) or (not since and end >= 0 and t + a >= end):
            for s in range(B):  # an empty window reads nothing
                vals[out, s] = empty
                if explain:
                    wits[out, s] = -1
            continue
        hi = (t - a if since else t + b) + shift
        _absorb_pair(c0, c1, hi, w, shift, end, dual, strict, since, base, row, ABSORBED,
                     consts, nodes, explain, vals, wits, aux, auxw, ints)
        if a > 0:
            g_hi = t if since else t + a - 1
            g_shift = a - 1 if since else 0
            _absorb(c0, g_hi + g_shift, a, g_shift, end, not dual, gap, row, ABSORBED_GAP,
                    consts, nodes, explain, vals, wits, aux, auxw, ints)
        parts = _parts(hi - w + 1, w, shift, end)
        for s in range(B):
            v, wv = _query_pair(s, hi - w + 1, w, base, dual, since, parts, explain, aux, auxw)
            if a > 0:
                g, wg = _query(s, g_hi + g_shift - a + 1, a, gap, not dual, explain, aux, auxw)
                x = _op(g, v, not dual)
                wv = wv if _keeps(x, v) else wg
                v = x
            vals[out, s] = v
            if explain:
                wits[out, s] = -1 if v != v else wv


@_jit
def _since(row, c0, c1, t0, t1, a, dual, strict, consts, nodes, explain, vals, wits, aux, auxw):
    """Unbounded since (trigger: ``dual``): ``min(min of left over (t-a, t] ([t-a, t] when not
    strict), S(t-a))`` with the running since ``S`` advanced to ``t - a``."""
    B = vals.shape[1]
    is_min = not dual
    empty = consts[1] if not dual else consts[0]
    r_row = nodes[row, AUX]
    for t in range(t0, t1):
        out = _slot(nodes, row, t)
        if t < a:
            for s in range(B):
                vals[out, s] = empty
                if explain:
                    wits[out, s] = -1
            continue
        u = t - a
        sl = _slot(nodes, c0, u)
        sr = _slot(nodes, c1, u)
        for s in range(B):
            left, right = vals[sl, s], vals[sr, s]
            wl = wits[sl, s] if explain else -1
            wr = wits[sr, s] if explain else -1
            previous = empty if u == 0 else aux[r_row, s]
            wp = -1 if u == 0 or not explain else auxw[r_row, s]
            # ties go to the earlier samples: the running value's, then the earliest left
            if strict:  # max(r, min(l, previous)); at time 0 no l: (0, t] starts after it
                x = previous if u == 0 else _op(left, previous, is_min)
                wx = wp if u == 0 or _keeps(x, previous) else wl
                state = _op(right, x, not is_min)
                ws = wx if _keeps(state, x) else wr
            else:  # min(l, max(r, previous))
                x = _op(right, previous, not is_min)
                wx = wp if _keeps(x, previous) else wr
                state = _op(left, x, is_min)
                ws = wx if _keeps(state, x) else wl
            aux[r_row, s] = state
            v, wv = state, ws
            for q in range(u + 1 if strict else u, t + 1):
                sq = _slot(nodes, c0, q)
                y = vals[sq, s]
                z = _op(v, y, is_min)
                if explain and not _keeps(z, v):
                    wv = wits[sq, s]
                v = z
            vals[out, s] = v
            if explain:
                auxw[r_row, s] = -1 if state != state else ws
                wits[out, s] = -1 if v != v else wv
