"""The evaluator behind the exact kernels: formula plans and their evaluation over a batch.

`build_plan` turns a formula into a `PlanNode` tree in which each predicate is replaced by its
index into a stacked ``(n, P)`` coefficient matrix and ``(P,)`` bounds (traced arguments, so
changing a predicate's numbers does not recompile); `_evaluate` evaluates a plan over static
time ranges inside a trace, returning the root trace and, on request, every node's trace keyed
by its path from the root (for the diagnostics). The semantics, the NaN rules and why this is
fast are in `stljax.kernels.robustness`, whose jitted entry points call `_evaluate`.

One evaluation order on every engine. The only arithmetic is in the predicates (the rest is
min, max and negation, which round nothing), and every engine computes a predicate the same
way (`predicate_value`): the products in channel order, each rounded on its own, then their
sum, then ``- b``, so the same input gives the same bits on every engine and batch size (up to
the sign of a zero). Two things could move those bits, and neither does:

* Fused multiply-adds. XLA:CPU's LLVM backend contracts a product feeding an addition into an
  FMA wherever a fusion puts them in one loop (``3*x - 3*y`` at ``x = y = 0.1`` gave -7.45e-09
  instead of 0, and ``2*x - 2*y`` at ``x = y = 3e38`` -inf instead of IEEE NaN); no XLA option
  turns this off. Each product goes through a select on its own value (`_kept`), which no
  compiler folds and which is not a multiplication, so nothing is contracted, inside
  `robustness_fn` under a caller's jit too. The CPU engines never contract (numba's default).
* Subnormals. XLA:CPU runs its kernels with FTZ and DAZ set (results below the smallest
  normal are flushed to zero, such inputs read as zero), and ``xla_cpu_ftz`` does not change
  that. The CPU engines run in the same mode (`stljax.kernels.intrinsics.flush_denormals`, set by
  `stljax.kernels.native.run_in_slices` around every kernel): ``G(x >= 1e-38)`` at ``x = 1.1e-38``
  (float32) is 0 (boundary) on every engine. `_kept` flushes as FTZ does, so a backend that
  does not flush (a GPU) flushes the products too.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from dataclasses import field
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from stljax.kernels import windows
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

# ---------------------------------------------------------------------------------------------
# Plans: the static structure of a formula


class PlanNode(NamedTuple):
    """One node of a formula's static structure (hashable: part of the jit cache key).

    Attributes:
        kind: ``"true"``, ``"false"``, ``"pred"``, ``"not"``, ``"and"``, ``"or"``,
            ``"implies"``, ``"always"``, ``"eventually"``, ``"until"``, ``"release"``, or the
            past-time ``"once"``, ``"historically"``, ``"since"``, ``"trigger"``.
        children: operand plans (``(left, right)`` for implies, until, release, since and
            trigger).
        start: window start in steps (temporal nodes).
        end: window end in steps, ``None`` for unbounded (temporal nodes).
        index: column of the predicate in the stacked coefficient matrix (``"pred"``).
        channels: channels the predicate reads, sorted (``"pred"``).
        horizon: the node's horizon in steps (`stljax.language.horizon.horizon`).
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
_PAST_KINDS = {Once: "once", Historically: "historically", Since: "since", Trigger: "trigger"}
PAST_KINDS = frozenset(_PAST_KINDS.values())
"""Plan kinds of the past-time operators (windows ``[t-end, t-start]``, no horizon)."""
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
        kind = _PAST_KINDS.get(type(node))
        if kind is not None:  # a past window adds no horizon
            return PlanNode(kind, children, node.start, node.end, horizon=inner,
                            pointwise=False, reads=reads)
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
# Predicates: one evaluation order on every engine


def predicate_value(
    channels: Sequence[jax.Array], weights: Sequence[jax.Array], bound: jax.Array
) -> jax.Array:
    """``a . s - b``: ``((s_0 * a_0 + s_1 * a_1) + ...) - b``, every product rounded on its own.

    The order every engine computes (`stljax.kernels.native`, `stljax.kernels.codegen` write the
    same sum).
    XLA:CPU's backend contracts a product feeding an addition into a fused multiply-add
    wherever its fusion puts them in one loop, so each product goes through `_kept` first: a
    select on its own value (which flushes nothing XLA:CPU has not already flushed: module
    doc), which no compiler folds and which keeps the product from fusing.

    Args:
        channels: the predicate's channels, each ``(...)`` (same shape).
        weights: one scalar coefficient per channel; bound: the scalar ``b``.
    """
    value = None
    for x, w in zip(channels, weights, strict=True):
        term = _kept(x * w)
        value = term if value is None else value + term
    return value - bound


def _kept(x: jax.Array) -> jax.Array:
    """``x`` (flushed to zero below the smallest normal, as FTZ does), through a select that
    stops XLA from contracting it into the addition that reads it."""
    tiny = jnp.finfo(x.dtype).tiny
    return jnp.where(jnp.abs(x) < tiny, x * 0, x)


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
        return predicate_value([self.plane(c, lo, hi) for c in node.channels],
                               [self.weights[c, node.index] for c in node.channels],
                               self.bounds[node.index])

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
        e_hi = until_reach(node, lo, hi, min(self.last(left_node), self.last(right_node)))
        if e_hi is None:
            return self.full(length, -jnp.inf)
        right = self.evaluate_stored(right_node, lo + a, e_hi, path + (1,))
        right = -right if negate else right
        # strict: left is read up to t' - 1 only, so never at e_hi (+inf, the min's identity,
        # stands there), and not at all for b = 0; evaluating exactly what is read keeps
        # `covered` exact for NaN
        left_hi = e_hi - 1 if self.strict else e_hi
        if left_hi < lo or (self.strict and b == 0):
            left = self.full(e_hi - lo + 1, jnp.inf)
        else:
            left = self.evaluate_stored(left_node, lo, left_hi, path + (0,))
            left = -left if negate else left
            left = windows.pad_end(left, e_hi - lo + 1, jnp.inf)
        out = _until_arrays(left, right, a, b, length, self.strict)
        # a time whose window [t + a, ...] is empty (t + a > e_hi: truncated semantics only)
        # reads nothing, not even the left operand it would hold: -inf, the max's identity
        valid = min(hi, e_hi - a) - lo + 1
        if valid < length:
            out = jnp.concatenate([out[:, :valid], self.full(length - valid, -jnp.inf)], axis=1)
        return out

    # -- once / historically / since / trigger: windows [t - b, t - a] clipped at 0 -----------

    def _once(self, node: PlanNode, lo: int, hi: int, path: tuple[int, ...]) -> jax.Array:
        return self._past_unary(node, lo, hi, path, "max")

    def _historically(self, node: PlanNode, lo: int, hi: int, path: tuple[int, ...]
                      ) -> jax.Array:
        return self._past_unary(node, lo, hi, path, "min")

    def _past_unary(
        self, node: PlanNode, lo: int, hi: int, path: tuple[int, ...], kind: windows.Kind
    ) -> jax.Array:
        """Once (max) / historically (min) over ``[max(0, t - b), t - a]`` (from 0 when
        unbounded); the times ``t < a`` read nothing and give the identity."""
        (child,) = node.children
        length = hi - lo + 1
        ident = windows.identity(kind, self.dtype)
        span = past_span(node, lo, hi)
        if span is None:  # every window is empty
            return self.full(length, ident)
        v_lo, c_lo, c_hi = span
        if v_lo == hi:  # one window: a plain reduction, fused with the child's computation
            out = windows.reduce(self.evaluate(child, c_lo, c_hi, path + (0,)), kind,
                                 keepdims=True)
            return windows.pad_start(out, length, ident)
        x = self.evaluate_stored(child, c_lo, c_hi, path + (0,))
        valid = hi - v_lo + 1
        if node.end is None:  # prefix min/max from time 0
            head = x.shape[-1] - valid  # the times 0 .. v_lo - a - 1, in every window
            out = windows.cumulative(x[:, head:], kind)
            if head > 0:
                out = windows.combine(kind)(windows.reduce(x[:, :head], kind, keepdims=True),
                                            out)
        else:
            width = node.end - node.start + 1
            x = windows.pad_start(x, valid + width - 1, ident)  # the times before 0
            out = windows.sliding(x, width, kind)
        return windows.pad_start(out, length, ident)

    def _since(self, node: PlanNode, lo: int, hi: int, path: tuple[int, ...]) -> jax.Array:
        return self._past_binary(node, lo, hi, path, negate=False)

    def _trigger(self, node: PlanNode, lo: int, hi: int, path: tuple[int, ...]) -> jax.Array:
        return -self._past_binary(node, lo, hi, path, negate=True)

    def _past_binary(
        self, node: PlanNode, lo: int, hi: int, path: tuple[int, ...], negate: bool
    ) -> jax.Array:
        """Since of the operands (negated first for trigger, the dual): until on the
        time-reversed operands. Reversed about ``hi``, ``t' in [t - b, t - a]`` becomes
        ``[s + a, s + b]`` and ``[t', t]`` (strict ``(t', t]``) becomes ``[s, s']``
        (``[s, s' - 1]``), until's windows and conventions."""
        left_node, right_node = node.children
        length = hi - lo + 1
        span = past_span(node, lo, hi)
        if span is None:
            return self.full(length, -jnp.inf)
        v_lo, e_lo, r_hi = span
        right = self.evaluate_stored(right_node, e_lo, r_hi, path + (1,))
        right = -right if negate else right
        # strict: left is read on (t', t] only, so never at e_lo, and not at all for b = 0;
        # evaluating exactly what is read keeps `covered` exact for NaN
        left_lo = e_lo + 1 if self.strict else e_lo
        if left_lo > hi or (self.strict and node.end == 0):
            left = self.full(hi - e_lo + 1, jnp.inf)
        else:
            left = self.evaluate_stored(left_node, left_lo, hi, path + (0,))
            left = -left if negate else left
            left = windows.pad_start(left, hi - e_lo + 1, jnp.inf)
        out = _until_arrays(jnp.flip(left, -1), jnp.flip(right, -1), node.start, node.end,
                            hi - v_lo + 1, self.strict)
        # the times t < a read nothing, not even the left operand they would hold: -inf
        return windows.pad_start(jnp.flip(out, -1), length, -jnp.inf)


def past_span(node: PlanNode, lo: int, hi: int) -> tuple[int, int, int] | None:
    """``(v_lo, c_lo, c_hi)`` of a past ``node`` evaluated at the times ``lo..hi``: the first
    time whose window ``[t - b, t - a]`` (clipped at 0) holds a sample, and the samples all
    those windows read (of the operand; of the right operand of since/trigger, whose left
    operand is read on ``[c_lo, hi]``); None when every window is empty (``hi < a``)."""
    v_lo = max(lo, node.start)
    if v_lo > hi:
        return None
    c_lo = 0 if node.end is None else max(0, v_lo - node.end)
    return v_lo, c_lo, hi - node.start


def until_reach(node: PlanNode, lo: int, hi: int, last: int) -> int | None:
    """The last sample the windows ``[t + a, t + b]`` of an until/release ``node`` read for
    the times ``lo..hi`` (cut at ``last``, where both operands are defined), or None when every
    window is empty (truncated semantics only)."""
    e_hi = last if node.end is None else min(hi + node.end, last)
    return None if lo + node.start > e_hi else e_hi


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
        `stljax.kernels.windows`).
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
