"""A formula plan flattened into a program of array instructions, for the compiled CPU engine.

`compile_program` walks a `PlanNode` tree exactly as the JAX evaluator (`stljax.kernels.evaluation`)
does, fixing each node's static time range ``[lo, hi]`` for a signal of ``T`` samples, and emits
one instruction per node in post-order (children first, the root last). Instruction ``k``
writes row ``k`` of a per-trajectory buffer, indexed by absolute time step. `stljax.kernels.native`
runs the program over a batch.

An instruction is one row of an ``(K, 8)`` int64 array, ``[kind, lo, hi, c0, c1, a, b, aux]``:

======== ========================================================================================
kind     meaning
======== ========================================================================================
FILL     ``aux = +1``: +inf, ``-1``: -inf on ``[lo, hi]``
PRED     min (``aux = 0``) or max (``aux = 1``) over the predicates ``args[c0:c1]`` (rows of
         the predicate tables), each negated first when ``a = 1``: a region's inside/outside
         in one pass
NEG      ``-row[c0]``
MIN/MAX  min/max over the rows ``args[c0:c1]`` (n-ary and / or)
IMPLIES  ``max(-row[c0], row[c1])``
WMIN/WMAX window ``[t + a, min(t + b, aux)]`` of ``row[c0]`` (``b = -1``: unbounded; ``aux``:
         the last time the operand is evaluated, later samples count as the identity)
UNTIL    ``row[c0] U[a, b] row[c1]`` (``c0 = -1``: a left operand that is never read, +inf);
         ``aux``: the last sample any window reads (``e_hi`` of
         `stljax.kernels.evaluation.until_reach`)
EXPR     the pointwise sub-formula ``expressions[c0]`` (only with ``fuse_pointwise``: run by the
         generated kernels of `stljax.kernels.fused`, one loop per sub-formula)
PMIN/PMAX past window ``[max(0, t - b), t - a]`` of ``row[c0]`` (historically / once; ``b = -1``:
         from 0); a time ``t < a`` reads nothing (the identity)
SINCE    ``row[c0] S[a, b] row[c1]`` (``c0 = -1``: a left operand that is never read, +inf;
         ``b = -1``: from 0, as every window that reaches time 0, `since_window`); ``aux``:
         the first sample any window reads (``v0`` of `since_reach`); a time ``t < a``
         reads nothing (-inf)
======== ========================================================================================

Release ``l R r`` becomes ``NEG(UNTIL(NEG l, NEG r))``, its definition, and trigger ``l T r``
``NEG(SINCE(NEG l, NEG r))``. Past operators read their operands at times up to their own,
so they add nothing to a node's horizon; a time before ``a`` has an empty window.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from stljax.kernels.evaluation import PlanNode
from stljax.kernels.evaluation import until_reach
from stljax.language.formula import Predicate

FILL, PRED, NEG, MIN, MAX, IMPLIES, WMIN, WMAX, UNTIL, EXPR, PMIN, PMAX, SINCE = range(13)

_UNBOUNDED = -1


@dataclass(frozen=True)
class Program:
    """A plan's instructions for one signal length and one range of evaluation times.

    Attributes:
        ops: ``(K, 8)`` int64 instructions (module doc); row ``K - 1`` is the root.
        args: ``(A,)`` int64 operand rows of the n-ary MIN/MAX instructions.
        row_length: samples per buffer row, ``T`` plus the padding that windows read past
            the end of their operand (and a since's time-reversed rows past time 0).
        out_lo: first evaluation time; out_hi: last.
        expressions: the pointwise sub-formulas of the EXPR instructions.
    """

    ops: np.ndarray
    args: np.ndarray
    row_length: int
    out_lo: int
    out_hi: int
    expressions: tuple[PlanNode, ...] = ()

    @property
    def n_out(self) -> int:
        return self.out_hi - self.out_lo + 1


@dataclass(frozen=True)
class PredicateTables:
    """The predicates' numbers in the signal dtype, read through the used-channel planes.

    Attributes:
        used: ``(U,)`` int64 channels any predicate reads, sorted (the planes' channels).
        rows: ``(P, C)`` int64 plane row of each predicate's channels (padded with 0).
        weights: ``(P, C)`` coefficients (padded with 0).
        counts: ``(P,)`` int64 number of channels of each predicate.
        bounds: ``(P,)`` right-hand sides.
    """

    used: np.ndarray
    rows: np.ndarray
    weights: np.ndarray
    counts: np.ndarray
    bounds: np.ndarray


def predicate_tables(predicates: Sequence[Predicate], dtype: np.dtype) -> PredicateTables:
    """`PredicateTables` for the predicates of a plan (in plan index order)."""
    used = sorted({c for p in predicates for c in p.channels})
    row_of = {c: r for r, c in enumerate(used)}
    width = max((len(p.channels) for p in predicates), default=1)
    size = max(len(predicates), 1)  # numba needs non-empty tables
    rows = np.zeros((size, width), np.int64)
    weights = np.zeros((size, width), dtype)
    counts = np.zeros(size, np.int64)
    bounds = np.zeros(size, dtype)
    for i, pred in enumerate(predicates):
        counts[i] = len(pred.channels)
        rows[i, : counts[i]] = [row_of[c] for c in pred.channels]
        weights[i, : counts[i]] = pred.coefficients
        bounds[i] = pred.bound
    return PredicateTables(np.asarray(used, np.int64), rows, weights, counts, bounds)


@functools.lru_cache(maxsize=256)
def compile_program(
    plan: PlanNode, T: int, lo: int, hi: int, *, strict: bool, truncate: bool,
    fuse_pointwise: bool = False,
) -> Program:
    """The program evaluating ``plan`` at the times ``lo..hi`` of signals of ``T`` samples.

    ``[lo, hi]`` must lie where the root is defined (as for `stljax.kernels.evaluation._evaluate`).
    With ``fuse_pointwise`` every maximal sub-formula without a temporal operator is one EXPR
    instruction.
    """
    builder = _Builder(T, strict, truncate, fuse_pointwise)
    builder.emit(plan, lo, hi)
    ops = np.asarray(builder.ops, np.int64).reshape(-1, 8)
    args = np.asarray(builder.args or [0], np.int64)
    row_length = max(T + plan.horizon + 1, builder.reversed_length)
    return Program(ops, args, row_length, lo, hi, tuple(builder.expressions))


def since_reach(node: PlanNode, lo: int, hi: int) -> tuple[int, int] | None:
    """``(first time, v0)`` of a past node at the times ``lo..hi``: the first time whose
    window ``[t - b, t - a]`` is not empty (``max(lo, a)``) and the first sample any window
    reads (``max(0, t - b)`` at that time, 0 when unbounded), or None when every window is
    empty (``hi < a``)."""
    first = max(lo, node.start)
    if first > hi:
        return None
    return first, 0 if node.end is None else max(0, first - node.end)


def since_window(v0: int, hi: int, a: int, b: int) -> tuple[int, int]:
    """``(b', e)`` of the since kernel on time-reversed rows (``s = hi - t``): the window end
    ``b'`` (-1: to ``e``, which every window reaching ``e`` is) and ``e = hi - v0``, the
    reversed first sample (where the until kernel's rows end)."""
    e = hi - v0
    return (-1 if b < 0 or b >= e else b), e


def _predicate_group(node: PlanNode) -> tuple[list[int], bool, bool] | None:
    """``(predicate indices, max, negate)`` when ``node`` is a predicate, an and/or of
    predicates, or the negation of either (``-min(p) = max(-p)``); else None."""
    negate = node.kind == "not"
    inner = node.children[0] if negate else node
    if inner.kind == "pred":
        return [inner.index], False, negate
    if inner.kind in ("and", "or") and all(c.kind == "pred" for c in inner.children):
        return [c.index for c in inner.children], (inner.kind == "or") != negate, negate
    return None


class _Builder:
    """Emits instructions in post-order, mirroring `stljax.kernels.evaluation._Evaluator`'s
    ranges."""

    def __init__(self, T: int, strict: bool, truncate: bool, fuse_pointwise: bool) -> None:
        self.T, self.strict, self.truncate, self.fuse = T, strict, truncate, fuse_pointwise
        self.ops: list[list[int]] = []
        self.args: list[int] = []
        self.expressions: list[PlanNode] = []
        self.reversed_length = 0  # the longest time-reversed row of a since

    def last(self, node: PlanNode) -> int:
        return self.T - 1 if self.truncate else self.T - 1 - node.horizon

    def add(self, kind: int, lo: int, hi: int, c0: int = 0, c1: int = 0, a: int = 0,
            b: int = 0, aux: int = 0) -> int:
        self.ops.append([kind, lo, hi, c0, c1, a, b, aux])
        return len(self.ops) - 1

    def emit(self, node: PlanNode, lo: int, hi: int) -> int:
        """Instructions for ``node`` on ``[lo, hi]``; returns its row."""
        kind = node.kind
        if self.fuse and node.pointwise:
            self.expressions.append(node)
            return self.add(EXPR, lo, hi, len(self.expressions) - 1)
        if kind in ("true", "false"):
            return self.add(FILL, lo, hi, aux=1 if kind == "true" else -1)
        group = _predicate_group(node)
        if group is not None:
            indices, use_max, negate = group
            start = len(self.args)
            self.args.extend(indices)
            return self.add(PRED, lo, hi, start, len(self.args), int(negate), aux=int(use_max))
        if kind == "not":
            return self.add(NEG, lo, hi, self.emit(node.children[0], lo, hi))
        if kind in ("and", "or"):
            rows = [self.emit(child, lo, hi) for child in node.children]
            start = len(self.args)
            self.args.extend(rows)
            return self.add(MIN if kind == "and" else MAX, lo, hi, start, len(self.args))
        if kind == "implies":
            left, right = (self.emit(child, lo, hi) for child in node.children)
            return self.add(IMPLIES, lo, hi, left, right)
        if kind in ("always", "eventually"):
            return self.window(node, lo, hi, WMIN if kind == "always" else WMAX)
        if kind in ("until", "release"):
            return self.until(node, lo, hi, negate=kind == "release")
        if kind in ("once", "historically"):
            return self.past_window(node, lo, hi, PMIN if kind == "historically" else PMAX)
        if kind in ("since", "trigger"):
            return self.since(node, lo, hi, negate=kind == "trigger")
        raise TypeError(f"unknown plan node {kind!r}")

    def window(self, node: PlanNode, lo: int, hi: int, kind: int) -> int:
        (child,) = node.children
        c_lo = lo + node.start
        c_hi = self.last(child) if node.end is None else min(hi + node.end, self.last(child))
        if c_lo > c_hi:  # every window is empty (truncated semantics only)
            return self.add(FILL, lo, hi, aux=1 if kind == WMIN else -1)
        row = self.emit(child, c_lo, c_hi)
        end = _UNBOUNDED if node.end is None else node.end
        return self.add(kind, lo, hi, row, 0, node.start, end, c_hi)

    def until(self, node: PlanNode, lo: int, hi: int, *, negate: bool) -> int:
        left_node, right_node = node.children
        e_hi = until_reach(node, lo, hi, min(self.last(left_node), self.last(right_node)))
        if e_hi is None:
            out = self.add(FILL, lo, hi, aux=-1)
            return self.add(NEG, lo, hi, out) if negate else out
        right = self.negated(right_node, lo + node.start, e_hi, negate)
        left_hi = e_hi - 1 if self.strict else e_hi
        left = -1
        if left_hi >= lo:
            left = self.negated(left_node, lo, left_hi, negate)
        end = _UNBOUNDED if node.end is None else node.end
        out = self.add(UNTIL, lo, hi, left, right, node.start, end, e_hi)
        return self.add(NEG, lo, hi, out) if negate else out

    def past_window(self, node: PlanNode, lo: int, hi: int, kind: int) -> int:
        reach = since_reach(node, lo, hi)
        if reach is None:  # every window is empty
            return self.add(FILL, lo, hi, aux=1 if kind == PMIN else -1)
        _, v0 = reach
        row = self.emit(node.children[0], v0, hi - node.start)
        end = _UNBOUNDED if node.end is None else node.end
        return self.add(kind, lo, hi, row, 0, node.start, end)

    def since(self, node: PlanNode, lo: int, hi: int, *, negate: bool) -> int:
        left_node, right_node = node.children
        reach = since_reach(node, lo, hi)
        if reach is None:
            out = self.add(FILL, lo, hi, aux=-1)
            return self.add(NEG, lo, hi, out) if negate else out
        first, v0 = reach
        a = node.start
        right = self.negated(right_node, v0, hi - a, negate)
        # strict: left is read on (t', t] only, so never at the first sample v0
        left_lo = v0 + 1 if self.strict else v0
        left = -1
        if left_lo <= hi:
            left = self.negated(left_node, left_lo, hi, negate)
        end = _UNBOUNDED if node.end is None else node.end
        b, e = since_window(v0, hi, a, end)
        # the until kernel pads its reversed rows to the last sample its windows reach
        self.reversed_length = max(self.reversed_length,
                                   max(hi - first + (a if b < 0 else b), e) + 1)
        out = self.add(SINCE, lo, hi, left, right, a, b, v0)
        return self.add(NEG, lo, hi, out) if negate else out

    def negated(self, node: PlanNode, lo: int, hi: int, negate: bool) -> int:
        """``node`` (negated when ``negate``) on ``[lo, hi]``; a pointwise one stays one EXPR
        when fusing."""
        if not negate:
            return self.emit(node, lo, hi)
        if self.fuse and node.pointwise:
            return self.emit(PlanNode("not", (node,), horizon=node.horizon, reads=node.reads),
                             lo, hi)
        return self.add(NEG, lo, hi, self.emit(node, lo, hi))
