"""Exact quantitative robustness of STL formulas over batches of signals, jit-compiled.

Semantics (the standard quantitative semantics; see `stljax.formula` and DESIGN.md):

    rho(mu, t)          = a · s[t] - b for a predicate ``a · s - b >= 0``
    rho(!phi, t)        = -rho(phi, t);   rho(l -> r) = max(-rho(l), rho(r))
    rho(& / |, t)       = min / max over the operands;  TrueF = +inf, FalseF = -inf
    rho(G[a,b] phi, t)  = min over t' in [t+a, t+b] of rho(phi, t')     (F: max)
    rho(l U[a,b] r, t)  = max over t' in [t+a, t+b] of
                              min(rho(r, t'), min over t'' in I of rho(l, t''))
    rho(l R[a,b] r, t)  = min over t' in [t+a, t+b] of
                              max(rho(r, t'), max over t'' in I of rho(l, t''))

with ``I = [t, t']`` for ``until="inclusive"`` (stlcg; the default, DESIGN.md) and
``I = [t, t'-1]`` for ``until="strict"`` (rtamt, stlpy). Release is the dual of until,
``!(!l U !r)``, under the same convention.

Signal length. ``phi`` at time ``t`` reads samples up to ``t + horizon(phi)``; without
``truncate`` a shorter signal is an error, and the trace holds the ``T - horizon(phi)`` times
where robustness is defined. An unbounded operator (``end=None``) looks to the last time at
which its operand is defined, ``T - 1 - horizon(operand)`` (for until: of both operands).
With ``truncate=True`` every node is defined at every time ``0..T-1``: windows are clipped at
the last sample, and an empty window gives the identity of its min/max (+inf for always and
release, -inf for eventually and until).

NaN. `robustness` is NaN for a trajectory with a NaN anywhere in it, also where no operator
would propagate it: a NaN in a channel that a predicate reads makes the predicate NaN, and the
value of every maximal pointwise subtree (no temporal operator below) gets a term that is 0,
or NaN when one of the channels its predicates do not read is NaN at that sample (nearly
free: it reads the cache lines the predicates read anyway); the times no predicate reads are
checked separately. Every evaluated value reaches the root through NaN-propagating min/max,
which is why a strict until does not evaluate its left operand at the last ``t'``. In traces, NaN
propagates the same way, so a time whose evaluation reads a NaN sample is NaN. Infinite
samples follow IEEE arithmetic. XLA:CPU's YNNPACK fusions drop NaN in min/max reductions
(jaxlib 0.10), so the kernels are compiled without them (`_XLA_OPTIONS`), and reductions are
written as halving trees of elementwise min/max (`stljax.windows.reduce`).

How it is fast (DESIGN.md, "Exact kernels"):

* Compile once per structure. A formula becomes a `PlanNode` tree in which each predicate is
  replaced by its index ``p`` into a stacked ``(n, P)`` coefficient matrix and ``(P,)`` bounds,
  which are traced arguments: changing a predicate's numbers does not recompile. The plan (with
  each predicate's channel set, so that a predicate reads only its own channels and ``0 * inf``
  never appears) and the static options are the `jax.jit` cache key.
* Demand-driven time ranges. Each node is evaluated only over the times its parents read,
  computed statically at trace time: at a single ``t`` a top-level always/eventually is a
  plain reduction over its window, and a predicate under ``F[150,200]`` is computed only on
  ``[150, 200]``.
* Predicates as a fused product: each predicate slices the few channels it reads over its
  time range (strided slices that XLA fuses into the consumer, no copy of the signal) and
  combines them with its coefficients; this fuses with the min/max that follow into one pass
  over the signal. A ``(..., T, n) @ (n, P)`` matrix product measured about 3x slower on
  XLA:CPU for ``n = 4`` (a dot with a 4-long contraction, its output written to memory), and
  it would form ``0 * inf`` for infinite samples on channels a predicate does not read.
* Operands stored once. A window or until reads its operand several times, and XLA:CPU
  fuses a cheap elementwise producer into each consumer, so every consumer would read the
  whole interleaved ``(B, T, n)`` signal again (5 reads of it for the nav spec's trace). The
  operand of every temporal operator (but a plain reduction at a single time, which stays
  fused) is computed in a `jax.lax.cond` whose two branches are the same function: a
  branch's result is a buffer that the consumers read. Measured 1.3-1.6x faster traces on
  XLA:CPU (`jax.lax.optimization_barrier` does not do this: XLA:CPU removes it before
  fusion). A `(B, L)` plane is 4x smaller than the signal it is computed from.
* Windows and until in O(T) whatever the width (`stljax.windows`).

`robustness_fn` returns the kernel as a pure function of the signal, to be traced inside a
caller's own `jax.jit` (which then decides the compiler options).

Internals for reuse (e.g. by diagnostics that follow the arg-min/arg-max chain): `build_plan`
turns a formula into its plan and predicates, and `_evaluate` returns the root trace and,
on request, every node's trace keyed by its path from the root.
"""

from __future__ import annotations

import collections
import functools
import math
import numbers
from collections.abc import Callable
from collections.abc import Sequence
from dataclasses import dataclass
from dataclasses import field
from typing import Literal
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from stljax import windows
from stljax.errors import SignalError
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
from stljax.types import ArrayLike
from stljax.types import Robustness
from stljax.types import Trace

UntilConvention = Literal["inclusive", "strict"]

#: The two until conventions: ``left`` holds on ``[t, t']`` or on ``[t, t'-1]``.
UNTIL_CONVENTIONS: tuple[str, ...] = ("inclusive", "strict")

#: How many times each jitted entry point was traced (a Python-side counter, for tests).
_TRACE_COUNTS: collections.Counter[str] = collections.Counter()


# ---------------------------------------------------------------------------------------------
# Plans: the static structure of a formula


class PlanNode(NamedTuple):
    """One node of a formula's static structure (hashable: part of the jit cache key).

    Attributes:
        kind: ``"true"``, ``"false"``, ``"pred"``, ``"not"``, ``"and"``, ``"or"``,
            ``"implies"``, ``"always"``, ``"eventually"``, ``"until"`` or ``"release"``.
        children: operand plans (``(left, right)`` for implies, until and release).
        start: window start in steps (temporal nodes).
        end: window end in steps, ``None`` for unbounded (temporal nodes).
        index: column of the predicate in the stacked coefficient matrix (``"pred"``).
        channels: channels the predicate reads, sorted (``"pred"``).
        horizon: the node's horizon in steps (`stljax.horizon.horizon`).
        pointwise: no temporal operator below: the value at ``t`` reads the sample ``t`` only.
        reads: a predicate below (the node reads the signal).
    """

    kind: str
    children: tuple[PlanNode, ...] = ()
    start: int = 0
    end: int | None = None
    index: int = -1
    channels: tuple[int, ...] = ()
    horizon: int = 0
    pointwise: bool = True
    reads: bool = False


_TEMPORAL_KINDS = {Always: "always", Eventually: "eventually", Until: "until", Release: "release"}
_BOOLEAN_KINDS = {Not: "not", And: "and", Or: "or", Implies: "implies"}


def build_plan(formula: Formula) -> tuple[PlanNode, tuple[Predicate, ...]]:
    """The static plan of ``formula`` and its predicates, in plan index order.

    Every occurrence of a predicate gets its own index (the plan depends on the structure
    only, never on the numbers).

    Raises:
        TypeError: ``formula`` is not a `Formula`.
    """
    if not isinstance(formula, Formula):
        raise TypeError(f"expected a Formula, got {type(formula).__name__}")
    found: list[Predicate] = []

    def build(node: Formula) -> PlanNode:
        if isinstance(node, TrueF):
            return PlanNode("true")
        if isinstance(node, FalseF):
            return PlanNode("false")
        if isinstance(node, Predicate):
            found.append(node)
            return PlanNode("pred", index=len(found) - 1, channels=node.channels, reads=True)
        children = tuple(build(child) for child in node.children)
        inner = max(child.horizon for child in children)
        reads = any(child.reads for child in children)
        kind = _BOOLEAN_KINDS.get(type(node))
        if kind is not None:
            pointwise = all(child.pointwise for child in children)
            return PlanNode(kind, children, horizon=inner, pointwise=pointwise, reads=reads)
        kind = _TEMPORAL_KINDS.get(type(node))
        if kind is None:
            raise TypeError(f"unknown formula node {type(node).__name__}")
        reach = node.start if node.end is None else node.end
        return PlanNode(
            kind, children, node.start, node.end, horizon=reach + inner, pointwise=False,
            reads=reads,
        )

    return build(formula), tuple(found)


def _predicate_arrays(
    predicates: Sequence[Predicate], n_channels: int, dtype: np.dtype
) -> tuple[np.ndarray, np.ndarray]:
    """``(n, P)`` coefficient matrix and ``(P,)`` bounds of the stacked predicates."""
    weights = np.zeros((n_channels, len(predicates)), dtype=dtype)
    bounds = np.zeros((len(predicates),), dtype=dtype)
    for p, pred in enumerate(predicates):
        weights[list(pred.channels), p] = pred.coefficients
        bounds[p] = pred.bound
    return weights, bounds


# ---------------------------------------------------------------------------------------------
# The evaluator


@dataclass
class _Evaluator:
    """Evaluates plan nodes over static time ranges on one batch of signals.

    Attributes:
        signal: ``(B, T, n)`` signals.
        weights: ``(n_formula, P)`` predicate coefficients (traced).
        bounds: ``(P,)`` predicate bounds (traced).
        strict: the strict until convention.
        truncate: the truncated semantics (every node defined on ``[0, T-1]``).
        record: when not None, filled with ``path -> (lo, trace)`` for every evaluated node.
        nan_check: add to the value of every maximal pointwise subtree that reads the signal
            a term that is 0, or NaN where a channel its predicates do not read is NaN (a
            NaN in a channel they read makes the value NaN anyway), so that a NaN
            anywhere in the samples the formula reads reaches the result (a NaN-propagating
            min/max keeps it); `covered` lists those times.
    """

    signal: jax.Array
    weights: jax.Array
    bounds: jax.Array
    strict: bool
    truncate: bool
    record: dict[tuple[int, ...], tuple[int, jax.Array]] | None = None
    nan_check: bool = False
    covered: list[tuple[int, int]] = field(default_factory=list)
    _planes: dict[tuple[int, int, int], jax.Array] = field(default_factory=dict)
    _nan_terms: dict[tuple[int, int, tuple[int, ...]], jax.Array] = field(default_factory=dict)
    _in_pointwise: bool = False

    @property
    def batch(self) -> int:
        return self.signal.shape[0]

    @property
    def T(self) -> int:
        return self.signal.shape[1]

    @property
    def n(self) -> int:
        return self.signal.shape[2]

    @property
    def dtype(self) -> jnp.dtype:
        return self.signal.dtype

    def last(self, node: PlanNode) -> int:
        """Last time at which ``node`` is defined."""
        return self.T - 1 if self.truncate else self.T - 1 - node.horizon

    def full(self, length: int, value: float) -> jax.Array:
        return jnp.full((self.batch, length), value, self.dtype)

    def evaluate(self, node: PlanNode, lo: int, hi: int, path: tuple[int, ...] = ()) -> jax.Array:
        """``(B, hi - lo + 1)`` robustness of ``node`` at the times ``lo..hi``.

        ``[lo, hi]`` must lie where the node is defined (``0 <= lo <= hi <= last(node)``).
        """
        if self.nan_check and node.pointwise and node.reads and not self._in_pointwise:
            # the top of a pointwise subtree: one NaN term for all its predicates
            self._in_pointwise = True
            out = getattr(self, "_" + node.kind)(node, lo, hi, path)
            self._in_pointwise = False
            term = self.nan_term(lo, hi, _read_channels(node))
            if term is not None:
                out = out + term
        else:
            out = getattr(self, "_" + node.kind)(node, lo, hi, path)
        if self.record is not None:
            self.record[path] = (lo, out)
        return out

    def evaluate_stored(
        self, node: PlanNode, lo: int, hi: int, path: tuple[int, ...]
    ) -> jax.Array:
        """`evaluate`, with the node's value written to memory once (for a window's operand).

        A window or scan reads its operand several times, and XLA:CPU fuses a cheap
        elementwise producer into every consumer: each would read the whole interleaved
        ``(B, T, n)`` signal again to recompute the predicates (or recompute a window below).
        The value is computed in one branch of a `jax.lax.cond` whose two branches are the
        same function (so the predicate, which XLA cannot fold, does not matter): a branch's
        result is a buffer, which the consumers read. Not done when recording traces (the
        branch's inner values cannot leave it) or for a node that reads no signal.
        """
        if not node.reads or self.record is not None:
            return self.evaluate(node, lo, hi, path)
        covered: list[tuple[int, int]] = []

        def branch(signal: jax.Array, weights: jax.Array, bounds: jax.Array) -> jax.Array:
            sub = _Evaluator(signal, weights, bounds, self.strict, self.truncate,
                             nan_check=self.nan_check)
            out = sub.evaluate(node, lo, hi, path)
            covered.extend(sub.covered)
            return out

        pred = jnp.isnan(self.bounds[_first_predicate(node)])
        out = jax.lax.cond(pred, branch, branch, self.signal, self.weights, self.bounds)
        self.covered.extend(sorted(set(covered)))
        return out

    def _children(self, node: PlanNode, lo: int, hi: int, path: tuple[int, ...]) -> list:
        return [self.evaluate(c, lo, hi, path + (i,)) for i, c in enumerate(node.children)]

    # -- atoms and boolean operators ------------------------------------------------------

    def _true(self, node: PlanNode, lo: int, hi: int, path: tuple[int, ...]) -> jax.Array:
        return self.full(hi - lo + 1, jnp.inf)

    def _false(self, node: PlanNode, lo: int, hi: int, path: tuple[int, ...]) -> jax.Array:
        return self.full(hi - lo + 1, -jnp.inf)

    def plane(self, c: int, lo: int, hi: int) -> jax.Array:
        """``(B, hi - lo + 1)`` channel ``c`` at the times ``lo..hi`` (a strided slice)."""
        key = (c, lo, hi)
        if key not in self._planes:
            self._planes[key] = self.signal[:, lo : hi + 1, c]
        return self._planes[key]

    def nan_term(self, lo: int, hi: int, read: frozenset[int]) -> jax.Array | None:
        """``(B, L)``: 0, or NaN at the times ``lo..hi`` where a channel not in ``read`` is NaN.

        A NaN in a channel that a predicate of the subtree reads reaches the subtree's value
        through the predicate's arithmetic and the NaN-propagating min/max, so only the other
        channels need the term (None when there are none). Either way the times ``lo..hi``
        are then covered for every channel.
        """
        self.covered.append((lo, hi))
        rest = tuple(c for c in range(self.n) if c not in read)
        if not rest:
            return None
        key = (lo, hi, rest)
        if key not in self._nan_terms:
            # a NaN-propagating max over the channels, then min(max(x, 0), 0): 0 for every
            # number (inf included), NaN for NaN
            top = functools.reduce(jnp.maximum, [self.plane(c, lo, hi) for c in rest])
            self._nan_terms[key] = jnp.minimum(jnp.maximum(top, 0), 0)
        return self._nan_terms[key]

    def _pred(self, node: PlanNode, lo: int, hi: int, path: tuple[int, ...]) -> jax.Array:
        value = None
        for c in node.channels:
            term = self.plane(c, lo, hi) * self.weights[c, node.index]
            value = term if value is None else value + term
        return value - self.bounds[node.index]

    def _not(self, node: PlanNode, lo: int, hi: int, path: tuple[int, ...]) -> jax.Array:
        return -self.evaluate(node.children[0], lo, hi, path + (0,))

    def _and(self, node: PlanNode, lo: int, hi: int, path: tuple[int, ...]) -> jax.Array:
        return functools.reduce(jnp.minimum, self._children(node, lo, hi, path))

    def _or(self, node: PlanNode, lo: int, hi: int, path: tuple[int, ...]) -> jax.Array:
        return functools.reduce(jnp.maximum, self._children(node, lo, hi, path))

    def _implies(self, node: PlanNode, lo: int, hi: int, path: tuple[int, ...]) -> jax.Array:
        left, right = self._children(node, lo, hi, path)
        return jnp.maximum(-left, right)

    # -- always / eventually ----------------------------------------------------------------

    def _always(self, node: PlanNode, lo: int, hi: int, path: tuple[int, ...]) -> jax.Array:
        return self._unary(node, lo, hi, path, "min")

    def _eventually(self, node: PlanNode, lo: int, hi: int, path: tuple[int, ...]) -> jax.Array:
        return self._unary(node, lo, hi, path, "max")

    def _unary(
        self, node: PlanNode, lo: int, hi: int, path: tuple[int, ...], kind: windows.Kind
    ) -> jax.Array:
        (child,) = node.children
        length = hi - lo + 1
        c_lo = lo + node.start
        c_last = self.last(child)
        c_hi = c_last if node.end is None else min(hi + node.end, c_last)
        if c_lo > c_hi:  # every window is empty (truncated semantics only)
            return self.full(length, windows.identity(kind, self.dtype))
        if length == 1:  # a plain reduction, fused with the child's computation
            return windows.reduce(self.evaluate(child, c_lo, c_hi, path + (0,)), kind,
                                  keepdims=True)
        x = self.evaluate_stored(child, c_lo, c_hi, path + (0,))
        ident = windows.identity(kind, x.dtype)
        if node.end is None:  # suffix min/max, to the last defined time
            head = x[:, :length]
            out = windows.cumulative(head, kind, reverse=True)
            if x.shape[-1] > length:
                tail = windows.reduce(x[:, length:], kind, keepdims=True)
                out = windows.combine(kind)(out, tail)
            return windows.pad_end(out, length, ident)
        width = node.end - node.start + 1
        x = windows.pad_end(x, length + width - 1, ident)
        return windows.sliding(x, width, kind)

    # -- until / release ----------------------------------------------------------------------

    def _until(self, node: PlanNode, lo: int, hi: int, path: tuple[int, ...]) -> jax.Array:
        return self._binary(node, lo, hi, path, negate=False)

    def _release(self, node: PlanNode, lo: int, hi: int, path: tuple[int, ...]) -> jax.Array:
        return -self._binary(node, lo, hi, path, negate=True)

    def _binary(
        self, node: PlanNode, lo: int, hi: int, path: tuple[int, ...], negate: bool
    ) -> jax.Array:
        """Until of the operands (negated first for release, the dual)."""
        left_node, right_node = node.children
        a, b = node.start, node.end
        length = hi - lo + 1
        last = min(self.last(left_node), self.last(right_node))
        e_hi = last if b is None else min(hi + b, last)
        if lo + a > e_hi:  # every window is empty (truncated semantics only)
            return self.full(length, -jnp.inf)
        right = self.evaluate_stored(right_node, lo + a, e_hi, path + (1,))
        right = -right if negate else right
        # strict: left is read up to t' - 1 only, so never at e_hi (+inf, the min's identity,
        # stands there); evaluating exactly what is read keeps `covered` exact for NaN
        left_hi = e_hi - 1 if self.strict else e_hi
        if left_hi < lo:
            left = self.full(e_hi - lo + 1, jnp.inf)
        else:
            left = self.evaluate_stored(left_node, lo, left_hi, path + (0,))
            left = -left if negate else left
            left = windows.pad_end(left, e_hi - lo + 1, jnp.inf)
        return _until_arrays(left, right, a, b, length, self.strict)


@functools.cache
def _read_channels(node: PlanNode) -> frozenset[int]:
    """The channels that the predicates below ``node`` read."""
    if node.kind == "pred":
        return frozenset(node.channels)
    return frozenset().union(*(_read_channels(c) for c in node.children))


def _first_predicate(node: PlanNode) -> int:
    """The index of the first predicate below ``node`` (which reads the signal)."""
    if node.kind == "pred":
        return node.index
    return _first_predicate(next(c for c in node.children if c.reads))


def _until_arrays(
    left: jax.Array, right: jax.Array, a: int, b: int | None, length: int, strict: bool
) -> jax.Array:
    """Until ``U[a, b]`` at ``length`` consecutive times ``lo..``.

    Args:
        left: ``(B, m)`` left operand at times ``lo .. lo + m - 1`` (the last time any window
            reaches).
        right: ``(B, m - a)`` right operand at times ``lo + a .. lo + m - 1``.
        a: window start; b: window end (None: to the last time).
        length: number of evaluation times.
        strict: the strict convention (left on ``[t, t'-1]``).

    Returns:
        ``(B, length)``: ``min(A(t), B(t + a))`` with ``A`` the min of left over ``[t, t+a]``
        (``[t, t+a-1]`` when strict) and ``B`` the until over ``[0, b - a]`` (module doc of
        `stljax.windows`).
    """
    dtype = left.dtype
    pos_inf, neg_inf = windows.identity("min", dtype), windows.identity("max", dtype)
    if length == 1:  # one time: prefix-min of left, then a max over the window
        held = windows.cumulative(left, "min")
        if strict:
            held = windows.shift_right(held, pos_inf)
        return windows.reduce(jnp.minimum(right, held[:, a:]), "max", keepdims=True)
    left_after = left[:, a:]  # left at the times of right
    if b is None:
        until = windows.until_suffix(left_after, right, strict=strict)
        until = windows.pad_end(until, length, neg_inf)
    else:
        width = b - a
        span = length + width
        until = windows.until_window(
            windows.pad_end(left_after, span, pos_inf),
            windows.pad_end(right, span, neg_inf),
            width,
            strict=strict,
        )
    held_width = a if strict else a + 1
    if held_width == 0:
        return until
    held = windows.pad_end(left, length + held_width - 1, pos_inf)
    return jnp.minimum(windows.sliding(held, held_width, "min"), until)


def _evaluate(
    plan: PlanNode,
    signal: jax.Array,
    weights: jax.Array,
    bounds: jax.Array,
    lo: int,
    hi: int,
    *,
    strict: bool,
    truncate: bool,
    record: bool = False,
    nan_check: bool = False,
) -> tuple[jax.Array, dict[tuple[int, ...], tuple[int, jax.Array]] | None]:
    """Robustness of ``plan`` at the times ``lo..hi`` (traceable; no validation).

    Args:
        plan: from `build_plan`.
        signal: ``(B, T, n)`` signals.
        weights: ``(n_formula, P)`` coefficients, ``bounds``: ``(P,)``, in the signal dtype.
        lo, hi: the static time range, inside the root's defined range.
        strict: strict until convention; truncate: truncated semantics.
        record: also return every node's trace.
        nan_check: make the result NaN for a trajectory with a NaN anywhere (see
            `_Evaluator`; samples the formula does not read are checked separately).

    Returns:
        ``(B, hi - lo + 1)`` root trace, and with ``record`` a dict mapping each node's path
        from the root (a tuple of child positions) to ``(first time, (B, L) trace)``.
    """
    ev = _Evaluator(
        signal=signal,
        weights=weights,
        bounds=bounds,
        strict=strict,
        truncate=truncate,
        record={} if record else None,
        nan_check=nan_check,
    )
    out = ev.evaluate(plan, lo, hi)
    if nan_check:
        unread = _unread_nan(signal, ev.covered)
        if unread is not None:
            out = jnp.where(unread[:, None], jnp.asarray(jnp.nan, out.dtype), out)
    return out, ev.record


def _uncovered(covered: Sequence[tuple[int, int]], T: int) -> list[tuple[int, int]]:
    """The maximal time ranges of ``0..T-1`` outside every ``(lo, hi)`` of ``covered``."""
    gaps, start = [], 0
    for lo, hi in sorted(covered):
        if lo > start:
            gaps.append((start, lo - 1))
        start = max(start, hi + 1)
    if start <= T - 1:
        gaps.append((start, T - 1))
    return gaps


def _unread_nan(signal: jax.Array, covered: Sequence[tuple[int, int]]) -> jax.Array | None:
    """``(B,)`` whether a NaN lies at a time outside ``covered``; None when nothing is left."""
    B, T, n = signal.shape
    flat = signal.reshape(B, T * n)
    # a NaN-propagating max is NaN exactly when a NaN is among the values (inf is not NaN)
    flags = [
        jnp.isnan(windows.reduce(flat[:, lo * n : (hi + 1) * n], "max"))
        for lo, hi in _uncovered(covered, T)
    ]
    return functools.reduce(jnp.logical_or, flags) if flags else None


# ---------------------------------------------------------------------------------------------
# Jitted entry points


def _flatten_batch(signal: jax.Array) -> jax.Array:
    T, n = signal.shape[-2:]
    return signal.reshape((math.prod(signal.shape[:-2]), T, n))


def _robustness_at(
    signal: jax.Array,
    weights: jax.Array,
    bounds: jax.Array,
    *,
    plan: PlanNode,
    t: int,
    strict: bool,
    truncate: bool,
) -> jax.Array:
    """Jitted body of `robustness`: ``(..., T, n)`` signals to ``(...)`` robustness at ``t``."""
    _TRACE_COUNTS["robustness"] += 1
    flat = _flatten_batch(signal)
    rho, _ = _evaluate(
        plan, flat, weights, bounds, t, t, strict=strict, truncate=truncate, nan_check=True
    )
    return rho[:, 0].reshape(signal.shape[:-2])


def _robustness_trace(
    signal: jax.Array,
    weights: jax.Array,
    bounds: jax.Array,
    *,
    plan: PlanNode,
    strict: bool,
    truncate: bool,
) -> jax.Array:
    """Jitted body of `robustness_trace`: ``(..., T, n)`` signals to ``(..., L)`` traces."""
    _TRACE_COUNTS["robustness_trace"] += 1
    flat = _flatten_batch(signal)
    T = flat.shape[1]
    hi = T - 1 if truncate else T - 1 - plan.horizon
    rho, _ = _evaluate(plan, flat, weights, bounds, 0, hi, strict=strict, truncate=truncate)
    return rho.reshape(signal.shape[:-2] + (hi + 1,))


#: XLA options for the kernels. XLA:CPU's YNNPACK fusions (jaxlib 0.10) drop NaN in min/max
#: reductions, which the semantics forbid; the kernels are compiled without them.
_XLA_OPTIONS = {"xla_cpu_experimental_ynn_fusion_type": ""}


@functools.cache
def _compiler_options() -> dict[str, str] | None:
    """`_XLA_OPTIONS` where this XLA knows them, else None (probed once)."""
    try:
        jax.jit(lambda x: x + 1, compiler_options=_XLA_OPTIONS).lower(np.float32(0)).compile()
    except Exception:  # an XLA without these options: compile with the defaults
        return None
    return dict(_XLA_OPTIONS)


@functools.cache
def _jitted(name: str):
    """The jitted entry point ``name`` (one `jax.jit` per public function)."""
    if name == "robustness":
        fn, static = _robustness_at, ("plan", "t", "strict", "truncate")
    else:
        fn, static = _robustness_trace, ("plan", "strict", "truncate")
    return jax.jit(fn, static_argnames=static, compiler_options=_compiler_options())


# ---------------------------------------------------------------------------------------------
# Validation and the public functions


def _check_until(until: object) -> bool:
    """True for the strict convention."""
    if until not in UNTIL_CONVENTIONS:
        raise ValueError(f"until must be one of {UNTIL_CONVENTIONS}, got {until!r}")
    return until == "strict"


def _as_signal(signal: ArrayLike) -> jax.Array:
    """The signal as a float JAX array (ints and bools become the default float dtype)."""
    if isinstance(signal, jax.Array | np.ndarray):
        dtype = np.dtype(signal.dtype)
    else:
        try:
            dtype = np.asarray(signal).dtype
        except (ValueError, TypeError) as exc:
            raise SignalError(f"signal is not a numeric array: {exc}") from None
    if dtype.kind not in "biuf" and dtype != jnp.bfloat16:
        raise SignalError(f"signal must be a real numeric array, got dtype {dtype}")
    if dtype.kind in "biu":
        return jnp.asarray(signal, dtype=jnp.result_type(float))
    return jnp.asarray(signal)


def _check_signal(x: jax.Array, preds: Sequence[Predicate]) -> int:
    """The number of channels the predicates need, after checking ``x``'s rank and width."""
    if x.ndim < 2:
        raise SignalError(
            f"signal must have shape (..., T, n) with at least 2 dimensions, got shape {x.shape}"
        )
    needed = max((p.n_channels for p in preds), default=0)
    if x.shape[-1] < needed:
        raise SignalError(
            f"formula reads channel {needed - 1}, so it needs {needed} channels, but the "
            f"signal has {x.shape[-1]} (shape {x.shape})"
        )
    return needed


def _prepare(
    formula: Formula, signal: ArrayLike, until: object
) -> tuple[PlanNode, jax.Array, jax.Array, jax.Array, bool]:
    strict = _check_until(until)
    plan, preds = build_plan(formula)
    x = _as_signal(signal)
    needed = _check_signal(x, preds)
    weights, bounds = _predicate_arrays(preds, needed, np.dtype(x.dtype))
    return plan, x, jnp.asarray(weights), jnp.asarray(bounds), strict


def _check_time(t: object) -> int:
    if isinstance(t, bool) or not isinstance(t, numbers.Integral):
        raise SignalError(f"t must be an integer time step, got {t!r}")
    return int(t)


def _check_time_range(t: int, T: int, plan: PlanNode, truncate: bool) -> None:
    if truncate:
        if not 0 <= t < T:
            raise SignalError(f"t must be in [0, T-1] = [0, {T - 1}], got {t}")
        return
    if t < 0:
        raise SignalError(f"t must be >= 0, got {t}")
    required = t + plan.horizon + 1
    if T < required:
        raise SignalError(
            f"robustness at t={t} needs at least {required} samples (horizon "
            f"{plan.horizon}), but the signal has T={T}; pass truncate=True for the "
            "truncated semantics"
        )


def robustness(
    formula: Formula,
    signal: ArrayLike,
    t: int = 0,
    *,
    until: UntilConvention = "inclusive",
    truncate: bool = False,
) -> Robustness:
    """Robustness of ``formula`` at time step ``t`` of each signal of a batch.

    Args:
        formula: any formula (time in steps).
        signal: ``(..., T, n)`` array: any leading batch dimensions, ``T`` samples of ``n``
            channels, in the unit of the predicates. float32/float64 are kept; integers
            become the default float dtype.
        t: evaluation time step, ``0 <= t``; without ``truncate`` the signal needs
            ``T >= t + horizon(formula) + 1`` samples.
        until: ``"inclusive"`` (left holds on ``[t, t']``, the default) or ``"strict"``
            (left holds on ``[t, t'-1]``, as rtamt and stlpy); release follows the same.
        truncate: use the truncated semantics (module doc) instead of requiring the horizon.

    Returns:
        ``(...)`` robustness, one value per trajectory, in the signal dtype; NaN for a
        trajectory with a NaN sample.

    Raises:
        SignalError: rank below 2, too few channels, too short for the horizon, ``t`` out of
            range, or a non-numeric signal.
        ValueError: ``until`` is not one of `UNTIL_CONVENTIONS`.

    >>> import numpy as np
    >>> from stljax.formula import Predicate, eventually
    >>> spec = eventually(Predicate((0,), (1.0,), 0.5), 0, 2)
    >>> float(robustness(spec, np.array([[0.0], [1.0], [0.25]])))
    0.5
    """
    plan, x, weights, bounds, strict = _prepare(formula, signal, until)
    t = _check_time(t)
    _check_time_range(t, x.shape[-2], plan, truncate)
    return _jitted("robustness")(
        x, weights, bounds, plan=plan, t=t, strict=strict, truncate=bool(truncate)
    )


def robustness_trace(
    formula: Formula,
    signal: ArrayLike,
    *,
    until: UntilConvention = "inclusive",
    truncate: bool = False,
) -> Trace:
    """Robustness of ``formula`` at every time where it is defined.

    Args:
        formula: any formula (time in steps).
        signal: ``(..., T, n)`` array (see `robustness`).
        until: ``"inclusive"`` or ``"strict"`` (see `robustness`).
        truncate: use the truncated semantics: one value per sample.

    Returns:
        ``(..., T - horizon(formula))`` trace (``(..., T)`` with ``truncate``); entry ``i``
        is the robustness at time step ``i``.

    Raises:
        SignalError: as `robustness` (without ``truncate`` the signal needs
            ``T >= horizon(formula) + 1`` samples).
        ValueError: ``until`` is not one of `UNTIL_CONVENTIONS`.
    """
    plan, x, weights, bounds, strict = _prepare(formula, signal, until)
    T = x.shape[-2]
    required = 1 if truncate else plan.horizon + 1
    if T < required:
        raise SignalError(
            f"a robustness trace needs at least {required} samples (horizon {plan.horizon}), "
            f"but the signal has T={T}"
            + ("" if truncate else "; pass truncate=True for the truncated semantics")
        )
    return _jitted("robustness_trace")(
        x, weights, bounds, plan=plan, strict=strict, truncate=bool(truncate)
    )


def robustness_fn(
    formula: Formula,
    *,
    t: int = 0,
    until: UntilConvention = "inclusive",
    truncate: bool = False,
) -> Callable[[ArrayLike], Robustness]:
    """A pure, traceable ``signal -> robustness at t`` for use inside the caller's own jit.

    `robustness` is itself jitted, with XLA options of its own, and so cannot be traced inside
    another `jax.jit`; the function returned here can (and under `jax.vmap`, `jax.grad`,
    `jax.lax.scan`, ...). It computes the same values as `robustness`. The caller's jit
    decides the compiler options: the kernels use only elementwise min/max (never a min/max
    reduction primitive), which XLA:CPU's YNNPACK fusions leave alone in jaxlib 0.10, so NaN
    still propagates under the default options. The formula's structure and numbers are
    fixed when the function is made (its predicates become constants of the caller's
    computation); the signal's shape is checked when the function is traced.

    Args:
        formula: any formula (time in steps).
        t: evaluation time step (see `robustness`).
        until: ``"inclusive"`` or ``"strict"`` (see `robustness`).
        truncate: use the truncated semantics (see `robustness`).

    Returns:
        A function of a ``(..., T, n)`` signal returning the ``(...)`` robustness at ``t``, in
        the signal dtype. It raises `SignalError` (when traced) for a signal of the wrong
        rank, too few channels or samples.

    Raises:
        SignalError: ``t`` is not an integer.
        ValueError: ``until`` is not one of `UNTIL_CONVENTIONS`.
        TypeError: ``formula`` is not a `Formula`.

    >>> import jax, numpy as np
    >>> from stljax.formula import Predicate, eventually
    >>> rho = robustness_fn(eventually(Predicate((0,), (1.0,), 0.5), 0, 2))
    >>> float(jax.jit(lambda s: rho(2 * s))(np.array([[0.0], [0.5], [0.125]])))
    0.5
    """
    strict = _check_until(until)
    t = _check_time(t)
    plan, preds = build_plan(formula)
    truncate = bool(truncate)

    def rho(signal: ArrayLike) -> Robustness:
        x = _as_signal(signal)
        needed = _check_signal(x, preds)
        _check_time_range(t, x.shape[-2], plan, truncate)
        weights, bounds = _predicate_arrays(preds, needed, np.dtype(x.dtype))
        flat = _flatten_batch(x)
        out, _ = _evaluate(
            plan, flat, jnp.asarray(weights), jnp.asarray(bounds), t, t, strict=strict,
            truncate=truncate, nan_check=True,
        )
        return out[:, 0].reshape(x.shape[:-2])

    return rho
