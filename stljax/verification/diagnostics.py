"""Why a trajectory gets its robustness: the critical time and predicate (arg-min/arg-max chain).

Robustness is built from min, max and negation only, so its value is always plus or minus the
value of one predicate at one time step. Starting at the root at the evaluation time, each node
passes the decision down to the operand (``&``, ``|``, ``->``) or the time step in its window
(``G``, ``F``, ``U``, ``R`` and the past ``O``, ``H``, ``S``, ``trigger``) that attains its min
or max, until a predicate is reached. A negation changes the sign, not the choice. The
predicate found, with the negations on its path folded in, is a predicate of the negation
normal form (`stljax.language.formula.nnf`), so that

    rho(phi, s, t) == critical_predicates(phi)[k](s[critical_time])

exactly, where ``critical_predicates(phi)`` are the predicates of ``nnf(phi)``: a predicate
under a negation appears negated, i.e. as the inequality that is violated or satisfied.

`critical_at` computes the robustness and the chain in one pass. From the root at the static
evaluation time, boolean nodes combine their operands; an always/eventually (or a
once/historically) over a pointwise operand (no temporal operator below: the common top-level
case) is searched on the samples of its window directly (`stljax.kernels.window_extreme`: its
min/max and first arg-min/arg-max fused with the predicates, no trace written); any other
subtree (until, release, since, trigger, nested temporal operators) reuses the kernel's own
evaluation (`stljax.kernels.robustness`: `build_plan` and ``_evaluate(..., record=True)``,
which returns the trace of every node over the times its parent reads), and `critical_chain`
walks it once, vectorised over the batch, with masks, arg-min/arg-max and gathers. No Python
loop runs over trajectories or time steps. Ties go to the first operand and the earliest time
step. A constant ``true``/``false`` that decides the value, or an empty window (a past window
before time 0) whose identity does, gives index -1.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from stljax.dtypes import float_dtype
from stljax.dtypes import x64_for
from stljax.errors import SignalError
from stljax.kernels.evaluation import predicate_value
from stljax.kernels.robustness import UNTIL_CONVENTIONS
from stljax.kernels.robustness import PlanNode
from stljax.kernels.robustness import _evaluate
from stljax.kernels.robustness import _predicate_arrays
from stljax.kernels.robustness import build_plan
from stljax.kernels.window_extreme import pointwise_critical
from stljax.kernels.window_extreme import window_extreme
from stljax.language.formula import Formula
from stljax.language.formula import Implies
from stljax.language.formula import Not
from stljax.language.formula import Predicate
from stljax.language.formula import nnf
from stljax.language.formula import predicates
from stljax.language.printing import predicate_to_string

__all__ = [
    "Critical",
    "critical",
    "critical_at",
    "critical_chain",
    "critical_predicates",
    "occurrence_index",
    "predicate_label",
]

Record = dict[tuple[int, ...], tuple[int, jax.Array]]


class Critical(NamedTuple):
    """The end of the decision chain, per trajectory.

    Attributes:
        robustness: ``(B,)`` robustness at the evaluation time (the kernel's value).
        time: ``(B,)`` int32 critical time step.
        predicate: ``(B,)`` int32 index into `critical_predicates` (-1: a constant decided).
    """

    robustness: jax.Array
    time: jax.Array
    predicate: jax.Array


def critical_predicates(formula: Formula) -> tuple[Predicate, ...]:
    """The predicates diagnostics refer to: those of ``nnf(formula)``, in order of appearance."""
    return predicates(nnf(formula))


def occurrence_index(formula: Formula) -> np.ndarray:
    """``(P,)`` int32: for each predicate occurrence of `build_plan` (in its order), its index
    in `critical_predicates` (the occurrence, negated if an odd number of negations is above
    it)."""
    index = {p: k for k, p in enumerate(critical_predicates(formula))}
    out: list[int] = []

    def walk(node: Formula, negated: bool) -> None:  # the traversal order of build_plan
        if isinstance(node, Predicate):
            out.append(index[node.negated() if negated else node])
            return
        for position, child in enumerate(node.children):
            flip = isinstance(node, Not) or (isinstance(node, Implies) and position == 0)
            walk(child, negated != flip)

    walk(formula, False)
    return np.asarray(out, dtype=np.int32)


def predicate_label(predicate: Predicate, signals: Sequence[str] | None = None) -> str:
    """Printable text of a critical predicate, e.g. ``x >= 0.2 [!obstacle[0]]``."""
    text = predicate_to_string(predicate, signals)
    if predicate.name is None or predicate.name == text:
        return text
    return f"{text} [{predicate.name}]"


def critical(
    formula: Formula, signal: jax.Array, *, t: int = 0, until: str = "inclusive"
) -> Critical:
    """Robustness, critical time and critical predicate of each trajectory of a batch.

    Args:
        formula: any formula.
        signal: ``(B, T, n)`` batch, ``T >= t + horizon(formula) + 1``, ``n`` at least the
            channels the formula reads. Computed in its dtype (float32 and float64 kept,
            float16 becomes float32, integers and booleans float64) whatever JAX's x64
            setting.
        t: evaluation time step.
        until: ``"inclusive"`` or ``"strict"``, as in `stljax.kernels.robustness.robustness`.

    Returns:
        `Critical` with ``(B,)`` arrays (NumPy arrays for a float64 computation, so that no
        later JAX operation truncates them while x64 is off).

    Raises:
        SignalError: misshaped or too short signal, bad ``t``; ValueError: bad ``until``.
    """
    if until not in UNTIL_CONVENTIONS:
        raise ValueError(f"until must be one of {UNTIL_CONVENTIONS}, got {until!r}")
    plan, preds = build_plan(formula)
    if not hasattr(signal, "dtype"):
        signal = np.asarray(signal)
    try:
        dtype = float_dtype(signal.dtype, "signal")
    except TypeError as exc:
        raise SignalError(str(exc)) from None
    with x64_for(dtype):
        found = _critical(formula, plan, preds, signal, dtype, t, until)
    if dtype == np.float64:
        return Critical(*(np.asarray(a) for a in found))
    return found


def _critical(formula, plan, preds, signal, dtype, t, until) -> Critical:
    signal = jnp.asarray(signal, dtype)
    needed = max((p.n_channels for p in preds), default=0)
    if signal.ndim != 3 or signal.shape[2] < needed:
        raise SignalError(
            f"signal must have shape (B, T, n) with n >= {needed}, got shape {signal.shape}"
        )
    if isinstance(t, bool) or not isinstance(t, int) or t < 0:
        shown = t.item() if isinstance(t, np.generic) else t  # no NumPy repr
        raise SignalError(f"t must be an integer time step >= 0, got {shown!r}")
    if signal.shape[1] < t + plan.horizon + 1:
        raise SignalError(
            f"at t={t} the formula needs {t + plan.horizon + 1} samples (horizon "
            f"{plan.horizon}), but the signal has T={signal.shape[1]}"
        )
    weights, bounds = _predicate_arrays(preds, needed, np.dtype(signal.dtype))
    rho, time, occurrence = _critical_jit(
        signal, weights, bounds, plan=plan, t=t, strict=until == "strict"
    )
    mapping = jnp.asarray(np.append(occurrence_index(formula), -1).astype(np.int32))
    return Critical(rho, time, mapping[occurrence])  # -1 indexes the appended -1


@functools.partial(jax.jit, static_argnames=("plan", "t", "strict"))
def _critical_jit(signal, weights, bounds, *, plan: PlanNode, t: int, strict: bool):
    return critical_at(plan, signal, weights, bounds, t, strict=strict)


def critical_at(
    plan: PlanNode,
    signal: jax.Array,
    weights: jax.Array,
    bounds: jax.Array,
    t: int,
    *,
    strict: bool,
    locate: bool = True,
) -> tuple[jax.Array, jax.Array | None, jax.Array | None]:
    """Robustness at ``t`` and, with ``locate``, the critical time and occurrence (traceable).

    One pass computes both. From the root at the static time ``t``, boolean nodes combine
    their operands at ``t``; an always/eventually over a pointwise operand is searched on the
    samples of its window directly (`stljax.kernels.window_extreme`: fused with the predicates, no
    trace); a pointwise node is evaluated at the sample ``t``. Any other node (until, release,
    nested temporal operators) is evaluated by the kernel with its traces recorded, and the
    chain follows them (`critical_chain`).

    Args:
        plan: the formula's plan; signal: ``(B, T, n)``, ``T >= t + plan.horizon + 1``.
        weights: ``(n_formula, P)`` coefficients; bounds: ``(P,)``, in the signal dtype.
        t: evaluation time step (static).
        strict: the strict until convention.
        locate: compute the critical time and occurrence; without, only the robustness.

    Returns:
        ``(B,)`` robustness, and with ``locate`` the ``(B,)`` int32 critical time and the
        ``(B,)`` int32 plan occurrence index (-1: a constant decided; map it with
        `occurrence_index`), else None for both.
    """
    return _visit_at(plan, signal, weights, bounds, t, strict, locate)


def _visit_at(node: PlanNode, signal, weights, bounds, tau: int, strict: bool, locate: bool):
    batch = signal.shape[0]
    kind = node.kind
    if node.pointwise:
        value, occurrence = pointwise_critical(node, signal[:, tau, :], weights, bounds)
        if not locate:
            return value, None, None
        return value, jnp.full((batch,), tau, jnp.int32), occurrence
    if kind == "not":
        value, time, occurrence = _visit_at(node.children[0], signal, weights, bounds, tau,
                                            strict, locate)
        return -value, time, occurrence
    if kind in ("and", "or", "implies"):
        found = [_visit_at(child, signal, weights, bounds, tau, strict, locate)
                 for child in node.children]
        values = [value for value, _, _ in found]
        if kind == "implies":  # max(-left, right)
            values[0] = -values[0]
        smallest = kind == "and"
        value = functools.reduce(jnp.minimum if smallest else jnp.maximum, values)
        if not locate:
            return value, None, None
        stacked = jnp.stack(values)
        pick = jnp.argmin(stacked, axis=0) if smallest else jnp.argmax(stacked, axis=0)
        time, occurrence = _select([(f[1], f[2]) for f in found], pick)
        return value, time, occurrence
    child = node.children[0]
    if kind in ("always", "eventually") and child.pointwise:
        hi = signal.shape[1] - 1 if node.end is None else tau + node.end
        return window_extreme(child, signal, weights, bounds, tau + node.start, hi,
                              smallest=kind == "always", locate=locate)
    if kind in ("once", "historically") and child.pointwise:
        smallest = kind == "historically"
        if tau < node.start:  # an empty window: the identity decides
            value = jnp.full((batch,), jnp.inf if smallest else -jnp.inf, signal.dtype)
            if not locate:
                return value, None, None
            return value, jnp.full((batch,), tau, jnp.int32), jnp.full((batch,), -1, jnp.int32)
        lo = 0 if node.end is None else max(0, tau - node.end)
        return window_extreme(child, signal, weights, bounds, lo, tau - node.start,
                              smallest=smallest, locate=locate)
    # The general case: the kernel's traces of this subtree, and the chain through them.
    root, record = _evaluate(node, signal, weights, bounds, tau, tau, strict=strict,
                             truncate=False, record=locate)
    if not locate:
        return root[:, 0], None, None
    time, occurrence = critical_chain(node, record, tau, batch, strict=strict, signal=signal,
                                      weights=weights, bounds=bounds)
    return root[:, 0], time, occurrence


def critical_chain(
    plan: PlanNode,
    record: Record,
    t: int,
    batch: int,
    *,
    strict: bool,
    signal: jax.Array | None = None,
    weights: jax.Array | None = None,
    bounds: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array]:
    """Follow the arg-min/arg-max chain through recorded traces (traceable).

    Args:
        plan: the formula's plan (`stljax.kernels.robustness.build_plan`).
        record: ``path -> (first time, (B, L) trace)`` from ``_evaluate(..., record=True)``
            evaluated at ``t`` without truncation.
        t: evaluation time step of the root.
        batch: ``B``.
        strict: the strict until convention.
        signal, weights, bounds: the evaluation's inputs; when given, a predicate's value at
            one time per trajectory is computed from the sample (as the kernel does) instead of
            being gathered from its trace, so the trace need not be kept.

    Returns:
        ``(B,)`` int32 critical time and ``(B,)`` int32 predicate occurrence index of the plan
        (-1 where a constant decided; map it with `occurrence_index`).
    """
    chain = _Chain(record, strict, batch, signal, weights, bounds)
    return chain.visit(plan, (), t)  # the root's time is static: the same for every trajectory


Time = int | jax.Array  # a static time (the root's, before any window) or one per trajectory


class _Chain:
    def __init__(self, record: Record, strict: bool, batch: int, signal, weights, bounds) -> None:
        self.record = record
        self.strict = strict
        self.batch = batch
        self.signal = signal
        self.weights = weights
        self.bounds = bounds

    def times(self, tau: Time) -> jax.Array:
        return jnp.full((self.batch,), tau, jnp.int32) if isinstance(tau, int) else tau

    def trace(self, path: tuple[int, ...]) -> tuple[int, jax.Array, jax.Array]:
        """First time, ``(B, L)`` trace and ``(1, L)`` absolute times of a recorded node."""
        lo, trace = self.record[path]
        times = lo + jnp.arange(trace.shape[1], dtype=jnp.int32)[None, :]
        return lo, trace, times

    def value(self, node: PlanNode, path: tuple[int, ...], tau: Time) -> jax.Array:
        """``(B,)`` robustness of a node at ``tau``."""
        if node.kind == "pred" and self.signal is not None:
            if isinstance(tau, int):
                sample = self.signal[:, tau, :]
            else:
                sample = jnp.take_along_axis(self.signal, tau[:, None, None], axis=1)[:, 0, :]
            return predicate_value([sample[:, c] for c in node.channels],  # the kernel's
                                   [self.weights[c, node.index] for c in node.channels],
                                   self.bounds[node.index])
        lo, trace = self.record[path]
        if isinstance(tau, int):
            return trace[:, tau - lo]
        return jnp.take_along_axis(trace, (tau - lo)[:, None], axis=1)[:, 0]

    def visit(self, node: PlanNode, path: tuple[int, ...], tau: Time):
        kind = node.kind
        if kind in ("true", "false"):
            return self.times(tau), jnp.full((self.batch,), -1, jnp.int32)
        if kind == "pred":
            return self.times(tau), jnp.full((self.batch,), node.index, jnp.int32)
        children = [path + (i,) for i in range(len(node.children))]
        binary = kind in ("until", "release", "since", "trigger")
        needed = children[1:] if binary else children
        if any(child not in self.record for child in needed):
            # Every window empty (truncated semantics, or a past window before time 0):
            # the identity decided.
            return self.times(tau), jnp.full((self.batch,), -1, jnp.int32)
        if kind == "not":
            return self.visit(node.children[0], children[0], tau)
        if kind in ("and", "or", "implies"):
            values = [self.value(c, p, tau) for c, p in zip(node.children, children, strict=True)]
            if kind == "implies":  # max(-left, right)
                values[0] = -values[0]
            stacked = jnp.stack(values)
            pick = jnp.argmin(stacked, axis=0) if kind == "and" else jnp.argmax(stacked, axis=0)
            found = [self.visit(c, p, tau) for c, p in zip(node.children, children, strict=True)]
            return _select(found, pick)
        if kind in ("always", "eventually"):
            return self.unary(node, children[0], tau)
        if kind in ("once", "historically"):
            return self.past_unary(node, children[0], tau)
        if kind in ("since", "trigger"):
            return self.past_binary(node, path, self.times(tau))
        return self.binary(node, path, self.times(tau))

    @staticmethod
    def window(node: PlanNode, times: jax.Array, tau: jax.Array) -> jax.Array:
        """``(B, L)`` mask of ``[tau + start, tau + end]`` (to the last recorded time if
        unbounded: the operand's last defined time)."""
        after = times >= (tau + node.start)[:, None]
        if node.end is None:
            return after
        return after & (times <= (tau + node.end)[:, None])

    def unary(self, node: PlanNode, child: tuple[int, ...], tau: Time):
        smallest = node.kind == "always"
        lo, trace, times = self.trace(child)
        if isinstance(tau, int):  # one window for every trajectory: a static slice
            start = tau + node.start - lo
            stop = trace.shape[1] if node.end is None else min(tau + node.end - lo + 1,
                                                               trace.shape[1])
            position = _arg_extreme(trace[:, start:stop], smallest=smallest)
            return self.visit(node.children[0], child, lo + start + position)
        identity = jnp.asarray(jnp.inf if smallest else -jnp.inf, trace.dtype)
        window = self.window(node, times, tau)
        masked = jnp.where(window, trace, identity)
        position = _first_extreme(masked, window, tau + node.start - lo, smallest=smallest)
        return self.visit(node.children[0], child, lo + position)

    @staticmethod
    def past_window(node: PlanNode, times: jax.Array, tau: jax.Array) -> jax.Array:
        """``(B, L)`` mask of ``[tau - end, tau - start]`` (from 0 if unbounded; the recorded
        times are never negative)."""
        before = times <= (tau - node.start)[:, None]
        if node.end is None:
            return before
        return before & (times >= (tau - node.end)[:, None])

    def past_unary(self, node: PlanNode, child: tuple[int, ...], tau: Time):
        """Once / historically: the first time of the window's max / min."""
        smallest = node.kind == "historically"
        lo, trace, times = self.trace(child)
        a, b = node.start, node.end
        if isinstance(tau, int):  # one window for every trajectory: a static slice
            if tau < a:  # empty: the identity decided
                return self.times(tau), jnp.full((self.batch,), -1, jnp.int32)
            start = (0 if b is None else max(0, tau - b)) - lo
            position = _arg_extreme(trace[:, start : tau - a - lo + 1], smallest=smallest)
            return self.visit(node.children[0], child, lo + start + position)
        identity = jnp.asarray(jnp.inf if smallest else -jnp.inf, trace.dtype)
        window = self.past_window(node, times, tau)
        masked = jnp.where(window, trace, identity)
        first = jnp.zeros_like(tau) if b is None else jnp.maximum(tau - b, 0)
        position = _first_extreme(masked, window, first - lo, smallest=smallest)
        position = jnp.clip(position, 0, trace.shape[1] - 1)  # an empty window's stand-in
        time, occurrence = self.visit(node.children[0], child, lo + position)
        return _unless_empty(tau < a, tau, time, occurrence)

    def past_binary(self, node: PlanNode, path: tuple[int, ...], tau: jax.Array):
        """Since: max over t' of min(right(t'), min of left over [t', tau]); trigger: dual."""
        is_since = node.kind == "since"
        left_path, right_path = path + (0,), path + (1,)
        lo, trace = self.record[path]
        grid_lo, right = self.record[right_path]  # the first time any window reaches
        grid_hi = lo + trace.shape[1] - 1  # the node's last time: left is read up to it
        dtype = right.dtype
        outer = jnp.asarray(-jnp.inf if is_since else jnp.inf, dtype)  # the max's (min's) identity
        inner = -outer
        # Both operands on the grid grid_lo..grid_hi. The kernel may evaluate left over a
        # shorter range (strict: never at grid_lo) or not at all: the missing times are never
        # read.
        right = _on_grid(right, grid_lo, grid_lo, grid_hi, outer)
        has_left = left_path in self.record
        if has_left:
            left_lo, left = self.record[left_path]
            left = _on_grid(left, left_lo, grid_lo, grid_hi, inner)
        else:
            left = jnp.full(right.shape, inner, dtype)
        times = grid_lo + jnp.arange(grid_hi - grid_lo + 1, dtype=jnp.int32)[None, :]
        until_tau = times <= tau[:, None]
        held = jnp.where(until_tau, left, inner)
        held = (lax.cummin(held, axis=1, reverse=True) if is_since
                else lax.cummax(held, axis=1, reverse=True))
        if self.strict:  # left over [t' + 1, tau]
            held = jnp.concatenate([held[:, 1:], jnp.full((held.shape[0], 1), inner, dtype)],
                                   axis=1)
        combined = jnp.minimum(right, held) if is_since else jnp.maximum(right, held)
        window = self.past_window(node, times, tau)
        masked = jnp.where(window, combined, outer)
        first = jnp.zeros_like(tau) if node.end is None else jnp.maximum(tau - node.end, 0)
        first = jnp.clip(first - grid_lo, 0, times.shape[1] - 1)
        position = _first_extreme(masked, window, first, smallest=not is_since)
        right_at = jnp.take_along_axis(right, position[:, None], axis=1)[:, 0]
        held_at = jnp.take_along_axis(held, position[:, None], axis=1)[:, 0]
        right_decides = right_at <= held_at if is_since else right_at >= held_at
        best = grid_lo + position
        empty = tau < node.start
        time, occurrence = self.visit(node.children[1], right_path, best)
        if has_left:
            first_held = best + 1 if self.strict else best
            span = (times >= first_held[:, None]) & until_tau
            left_masked = jnp.where(span, left, inner)
            start = jnp.clip(first_held - grid_lo, 0, times.shape[1] - 1)
            left_position = _first_extreme(left_masked, span, start, smallest=is_since)
            left_lo = self.record[left_path][0]
            left_best = jnp.where(right_decides, tau, grid_lo + left_position)
            left_best = jnp.clip(left_best, left_lo, grid_hi)  # a stand-in where not chosen
            from_left = self.visit(node.children[0], left_path, left_best)
            time, occurrence = _select([from_left, (time, occurrence)],
                                       right_decides.astype(jnp.int32))
        return _unless_empty(empty, tau, time, occurrence)

    def binary(self, node: PlanNode, path: tuple[int, ...], tau: jax.Array):
        """Until: max over t' of min(right(t'), min of left over [tau, t']); release: dual."""
        is_until = node.kind == "until"
        left_path, right_path = path + (0,), path + (1,)
        lo, _ = self.record[path]
        right_lo, right = self.record[right_path]
        hi = right_lo + right.shape[1] - 1  # the last time any window reaches
        dtype = right.dtype
        outer = jnp.asarray(-jnp.inf if is_until else jnp.inf, dtype)  # the max's (min's) identity
        inner = -outer
        # Both operands on the grid lo..hi. The kernel may evaluate left over a shorter range
        # (strict: never at hi) or not at all: the missing times are never read.
        right = _on_grid(right, right_lo, lo, hi, outer)
        has_left = left_path in self.record
        if has_left:
            left_lo, left = self.record[left_path]
            left = _on_grid(left, left_lo, lo, hi, inner)
        else:
            left = jnp.full(right.shape, inner, dtype)
        times = lo + jnp.arange(hi - lo + 1, dtype=jnp.int32)[None, :]
        after = times >= tau[:, None]
        held = jnp.where(after, left, inner)
        held = lax.cummin(held, axis=1) if is_until else lax.cummax(held, axis=1)
        if self.strict:  # left over [tau, t' - 1]
            held = jnp.concatenate([jnp.full((held.shape[0], 1), inner, dtype), held[:, :-1]],
                                   axis=1)
        combined = jnp.minimum(right, held) if is_until else jnp.maximum(right, held)
        window = self.window(node, times, tau)
        masked = jnp.where(window, combined, outer)
        position = _first_extreme(masked, window, tau + node.start - lo, smallest=not is_until)
        right_at = jnp.take_along_axis(right, position[:, None], axis=1)[:, 0]
        held_at = jnp.take_along_axis(held, position[:, None], axis=1)[:, 0]
        right_decides = right_at <= held_at if is_until else right_at >= held_at
        best = lo + position
        from_right = self.visit(node.children[1], right_path, best)
        if not has_left:
            return from_right
        last_held = best - 1 if self.strict else best
        span = after & (times <= last_held[:, None])
        left_masked = jnp.where(span, left, inner)
        left_position = _first_extreme(left_masked, span, tau - lo, smallest=is_until)
        left_best = jnp.where(right_decides, tau, lo + left_position)
        from_left = self.visit(node.children[0], left_path, left_best)
        return _select([from_left, from_right], right_decides.astype(jnp.int32))


def _unless_empty(empty: jax.Array, tau: jax.Array, time: jax.Array, occurrence: jax.Array
                  ) -> tuple[jax.Array, jax.Array]:
    """``(time, occurrence)``, but ``(tau, -1)`` where the window is empty (the identity
    decided)."""
    return jnp.where(empty, tau, time), jnp.where(empty, -1, occurrence)


def _on_grid(trace: jax.Array, lo: int, grid_lo: int, grid_hi: int, fill: jax.Array) -> jax.Array:
    """``(B, L)`` trace of the times ``lo..`` placed on the times ``grid_lo..grid_hi``."""
    trace = trace[:, : grid_hi - lo + 1]
    front = lo - grid_lo
    back = grid_hi - (lo + trace.shape[1] - 1)
    pieces = [trace]
    if front > 0:
        pieces.insert(0, jnp.full((trace.shape[0], front), fill, trace.dtype))
    if back > 0:
        pieces.append(jnp.full((trace.shape[0], back), fill, trace.dtype))
    return jnp.concatenate(pieces, axis=1) if len(pieces) > 1 else trace


def _first_extreme(
    masked: jax.Array, window: jax.Array, first: jax.Array, *, smallest: bool
) -> jax.Array:
    """``(B,)`` int32 position of the first min (max) of ``masked`` inside ``window``.

    Outside the window ``masked`` holds the identity (+inf for min, -inf for max); when the
    extreme is the identity itself, the arg-min could land outside, so it falls back to
    ``first``, the window's first position (every value inside equals the identity then).
    """
    position = _arg_extreme(masked, smallest=smallest)
    inside = jnp.take_along_axis(window, position[:, None], axis=1)[:, 0]
    return jnp.where(inside, position, first.astype(jnp.int32))


_BLOCKED_ABOVE = 128  # rows longer than this use the two-level arg-min


def _arg_extreme(x: jax.Array, *, smallest: bool) -> jax.Array:
    """``(B,)`` int32 first position of the min (max) of each row of ``(B, L)`` ``x``.

    For long rows, a two-level search: the min of each block of about ``2 sqrt(L)`` values
    (a plain, vectorised reduction), the first block holding the row's extreme, then the
    first position in that block; a tail shorter than a block is compared separately. Same
    result as `jnp.argmin` (first occurrence), but XLA's CPU arg-min (a variadic reduction)
    then only runs over ``L / block + block`` values instead of ``L``.
    """
    arg = jnp.argmin if smallest else jnp.argmax
    extreme = jnp.min if smallest else jnp.max
    batch, length = x.shape
    if length <= _BLOCKED_ABOVE:
        return arg(x, axis=1).astype(jnp.int32)
    block = min(256, max(16, int(2 * length**0.5)))
    count = length // block
    main = x[:, : count * block].reshape(batch, count, block)
    block_extreme = extreme(main, axis=2)
    which = arg(block_extreme, axis=1)
    inner = jnp.take_along_axis(main, which[:, None, None], axis=1)[:, 0, :]
    position = (which * block + arg(inner, axis=1)).astype(jnp.int32)
    if count * block == length:
        return position
    tail = x[:, count * block :]
    best = jnp.take_along_axis(block_extreme, which[:, None], axis=1)[:, 0]
    tail_best = extreme(tail, axis=1)
    main_wins = best <= tail_best if smallest else best >= tail_best
    tail_position = (count * block + arg(tail, axis=1)).astype(jnp.int32)
    return jnp.where(main_wins | jnp.isnan(best), position, tail_position)


def _select(found: list[tuple[jax.Array, jax.Array]], pick: jax.Array):
    times = jnp.stack([f[0] for f in found])
    occurrences = jnp.stack([f[1] for f in found])
    return (
        jnp.take_along_axis(times, pick[None, :], axis=0)[0],
        jnp.take_along_axis(occurrences, pick[None, :], axis=0)[0],
    )
