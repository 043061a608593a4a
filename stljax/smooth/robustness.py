"""Smooth (log-sum-exp) robustness of STL formulas: differentiable, batched, jit-compiled.

The same formulas, shapes, batching, until conventions, truncated semantics and time ranges as
the exact kernels of `stljax.kernels.robustness`, with every min and max replaced by its soft
version
at temperature ``beta`` (`stljax.smooth.windows`):

    smax(x_1..x_k) = (1/beta) log sum_i exp(beta x_i),   smin(x) = -smax(-x).

Two variants:

* plain (``sound=False``): ``|smooth - exact| <= bound``;
* sound (``sound=True``): every soft max is shifted down by ``log(k)/beta`` (``k`` its number
  of terms), and the result by a margin that covers floating-point rounding
  (`stljax.smooth.bound.rounding_margin`, about ``N u |signal|`` for ``N`` rounded operations
  and unit roundoff ``u``), so ``exact - bound - margin <= smooth <= exact`` holds for the
  computed values, where ``exact`` is `stljax.kernels.robustness.robustness` in the same dtype (and
  the real-number robustness): a sound ``rho > 0`` proves the specification holds.

The formula is first put in negation normal form (`stljax.language.formula.nnf`), so every operator
is
monotone; release is evaluated as the dual algebra of until (min and max exchanged), never as
a negation. Error bound (`smooth_error_bound`): every soft operation is 1-Lipschitz in the
sup norm and adds at most ``log(k)/beta``, so

    bound(phi) = C(phi, T) / beta,   C = max over root-to-leaf paths of sum log(k_op),

with ``k_op`` the number of terms of each operation on the path: ``log(n)`` for an n-ary
and/or, ``log(width)`` for always/eventually/once/historically, ``log(b + 2) + log(b - a + 1)``
for until, release, since and trigger over ``[a, b]`` (see `stljax.smooth.bound`). Both
variants converge to the exact robustness as ``beta → ∞``, uniformly at rate ``1/beta``.

Every operator, until and release included, is the log-sum-exp over exactly the terms of its
exact min/max: soft until is ``smax over t' of smin(right(t'), smin left[t..t'])``
(`stljax.smooth.windows`), and the past-time operators are the same windows over
``[t - b, t - a]`` clipped at 0 (since and trigger: soft until and release on the
time-reversed operands, as in the exact kernels), so the value at a time is the same
whichever times are evaluated (``trace[t]`` equals the value at ``t``). Windows cost O(T)
whatever their width; until costs O(L w) for L evaluation times and w witness times (O(w) at
the single time a planner needs).

``beta`` is data (a traced scalar): annealing it does not recompile. It may be any positive
number in the range `beta_range` of the computation dtype (up to its largest finite value):
only differences of values are multiplied by it, inside an ``exp`` of a non-positive number
(`stljax.smooth.windows`), so nothing overflows. `smooth_robustness_fn` returns the traceable
function for use inside a caller's ``jit``/``grad``/``vmap``.

>>> import numpy as np
>>> from stljax.language.formula import Predicate, eventually
>>> spec = eventually(Predicate((0,), (1.0,), 0.5), 0, 2)
>>> x = np.array([[0.0], [1.0], [0.25]])
>>> round(float(smooth_robustness(spec, x, beta=1e3)), 3)
0.5
>>> bool(smooth_robustness(spec, x, beta=10.0, sound=True) <= 0.5)
True
"""

from __future__ import annotations

import collections
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from stljax.dtypes import needs_local_x64
from stljax.dtypes import x64_for
from stljax.errors import SignalError
from stljax.kernels.evaluation import _predicate_arrays
from stljax.kernels.evaluation import past_span
from stljax.kernels.evaluation import until_reach
from stljax.kernels.robustness import UNTIL_CONVENTIONS
from stljax.kernels.robustness import PlanNode
from stljax.kernels.robustness import UntilConvention
from stljax.kernels.robustness import _as_signal
from stljax.kernels.robustness import _check_time
from stljax.kernels.robustness import _check_time_range
from stljax.kernels.robustness import _computation_dtype
from stljax.kernels.robustness import build_plan
from stljax.kernels.windows import pad_start
from stljax.language.formula import Formula
from stljax.language.formula import Predicate
from stljax.language.formula import check_channels
from stljax.language.formula import nnf
from stljax.language.formula import show_value
from stljax.smooth import windows as sw
from stljax.smooth.bound import rounding_constants
from stljax.smooth.bound import rounding_margin
from stljax.types import ArrayLike
from stljax.types import Robustness
from stljax.types import Trace

#: How many times each jitted entry point was traced (a Python-side counter, for tests).
_TRACE_COUNTS: collections.Counter[str] = collections.Counter()


# ---------------------------------------------------------------------------------------------
# The evaluator


@dataclass
class _SoftEvaluator:
    """Evaluates NNF plan nodes over static time ranges with soft min/max.

    Mirrors the exact evaluator of `stljax.kernels.robustness` (same time ranges, same padding).

    Attributes:
        flat: ``(B, T * n)`` view of the signals.
        T: samples per signal; n: channels per sample.
        weights: ``(n_formula, P)`` predicate coefficients; bounds: ``(P,)``.
        ops: the soft operations of the variant (with the temperature).
        strict: the strict until convention; truncate: the truncated semantics.
    """

    flat: jax.Array
    T: int
    n: int
    weights: jax.Array
    bounds: jax.Array
    ops: sw.SoftOps
    strict: bool
    truncate: bool

    @property
    def batch(self) -> int:
        return self.flat.shape[0]

    def last(self, node: PlanNode) -> int:
        return self.T - 1 if self.truncate else self.T - 1 - node.horizon

    def full(self, length: int, value: float) -> jax.Array:
        return jnp.full((self.batch, length), value, self.flat.dtype)

    def evaluate(self, node: PlanNode, lo: int, hi: int) -> jax.Array:
        """``(B, hi - lo + 1)`` soft robustness of ``node`` at the times ``lo..hi``."""
        return getattr(self, "_" + node.kind)(node, lo, hi)

    def _true(self, node: PlanNode, lo: int, hi: int) -> jax.Array:
        return self.full(hi - lo + 1, jnp.inf)

    def _false(self, node: PlanNode, lo: int, hi: int) -> jax.Array:
        return self.full(hi - lo + 1, -jnp.inf)

    def _pred(self, node: PlanNode, lo: int, hi: int) -> jax.Array:
        n, B = self.n, self.batch
        value = None
        for c in node.channels:
            plane = lax.slice(self.flat, (0, lo * n + c), (B, hi * n + c + 1), (1, n))
            term = plane * self.weights[c, node.index]
            value = term if value is None else value + term
        return value - self.bounds[node.index]

    def _predicates(self, nodes: list[PlanNode], lo: int, hi: int) -> jax.Array:
        """``(B, L, k)`` values of predicates that read the same channels, in one pass."""
        n, B = self.n, self.batch
        index = np.array([node.index for node in nodes])
        value = None
        for c in nodes[0].channels:
            plane = lax.slice(self.flat, (0, lo * n + c), (B, hi * n + c + 1), (1, n))
            term = plane[:, :, None] * self.weights[c, index]
            value = term if value is None else value + term
        return value - self.bounds[index]

    def _boolean(self, node: PlanNode, lo: int, hi: int, kind: sw.Kind) -> jax.Array:
        """Soft min/max of the operands; predicate operands on the same channels are
        evaluated together (fewer, larger operations: much quicker to compile)."""
        groups: dict[tuple[int, ...], list[PlanNode]] = {}
        others: list[PlanNode] = []
        for child in node.children:
            if child.kind == "pred":
                groups.setdefault(child.channels, []).append(child)
            else:
                others.append(child)
        if not groups or (len(node.children) == 2 and not others):
            return self.ops.many([self.evaluate(c, lo, hi) for c in node.children], kind)
        parts = [self._predicates(members, lo, hi) for members in groups.values()]
        parts += [self.evaluate(c, lo, hi)[:, :, None] for c in others]
        return self.ops.reduce(jnp.concatenate(parts, axis=-1), kind)[:, :, 0]

    def _and(self, node: PlanNode, lo: int, hi: int) -> jax.Array:
        return self._boolean(node, lo, hi, "min")

    def _or(self, node: PlanNode, lo: int, hi: int) -> jax.Array:
        return self._boolean(node, lo, hi, "max")

    def _always(self, node: PlanNode, lo: int, hi: int) -> jax.Array:
        return self._unary(node, lo, hi, "min")

    def _eventually(self, node: PlanNode, lo: int, hi: int) -> jax.Array:
        return self._unary(node, lo, hi, "max")

    def _unary(self, node: PlanNode, lo: int, hi: int, kind: sw.Kind) -> jax.Array:
        (child,) = node.children
        ops = self.ops
        length = hi - lo + 1
        c_lo = lo + node.start
        c_last = self.last(child)
        c_hi = c_last if node.end is None else min(hi + node.end, c_last)
        ident = sw.identity(kind, self.flat.dtype)
        if c_lo > c_hi:  # every window is empty (truncated semantics only)
            return self.full(length, ident)
        x = self.evaluate(child, c_lo, c_hi)
        m = x.shape[-1]
        if length == 1:
            return ops.reduce(x, kind)
        if node.end is None:  # suffix soft min/max, to the last defined time
            head = x[:, :length]
            out = sw.lse_cumulative(head, kind, ops.beta, reverse=True)
            if m > length:
                out = sw.lse2(out, sw.lse_reduce(x[:, length:], kind, ops.beta), kind, ops.beta)
            counts = np.maximum(m - np.arange(min(m, length)), 0)
            return sw.pad_end(ops.finish(out, kind, counts), length, ident)
        width = node.end - node.start + 1
        x = sw.pad_end(x, length + width - 1, ident)
        out = sw.lse_sliding(x, width, kind, ops.beta)
        counts = np.clip(m - np.arange(length), 0, width)
        return ops.finish(out, kind, counts)

    def _until(self, node: PlanNode, lo: int, hi: int) -> jax.Array:
        return self._binary(node, lo, hi, "max")

    def _release(self, node: PlanNode, lo: int, hi: int) -> jax.Array:
        return self._binary(node, lo, hi, "min")

    def _binary(self, node: PlanNode, lo: int, hi: int, outer: sw.Kind) -> jax.Array:
        left_node, right_node = node.children
        a, b = node.start, node.end
        length = hi - lo + 1
        e_hi = until_reach(node, lo, hi, min(self.last(left_node), self.last(right_node)))
        if e_hi is None:
            return self.full(length, sw.identity(outer, self.flat.dtype))
        left = self.evaluate(left_node, lo, e_hi)
        right = self.evaluate(right_node, lo + a, e_hi)
        return _soft_until_arrays(left, right, a, b, length, self.strict, self.ops, outer)

    # -- past windows [t - b, t - a] clipped at 0 (the exact evaluator's time ranges) ---------

    def _once(self, node: PlanNode, lo: int, hi: int) -> jax.Array:
        return self._past_unary(node, lo, hi, "max")

    def _historically(self, node: PlanNode, lo: int, hi: int) -> jax.Array:
        return self._past_unary(node, lo, hi, "min")

    def _past_unary(self, node: PlanNode, lo: int, hi: int, kind: sw.Kind) -> jax.Array:
        (child,) = node.children
        ops = self.ops
        length = hi - lo + 1
        ident = sw.identity(kind, self.flat.dtype)
        span = past_span(node, lo, hi)
        if span is None:  # every window is empty
            return self.full(length, ident)
        v_lo, c_lo, c_hi = span
        x = self.evaluate(child, c_lo, c_hi)
        if v_lo == hi:
            return pad_start(ops.reduce(x, kind), length, ident)
        valid = hi - v_lo + 1
        counts = np.arange(v_lo, hi + 1) - node.start + 1  # the samples of [0, t - a]
        if node.end is None:  # prefix soft min/max from time 0
            head = x.shape[-1] - valid
            out = sw.lse_cumulative(x[:, head:], kind, ops.beta)
            if head > 0:
                out = sw.lse2(sw.lse_reduce(x[:, :head], kind, ops.beta), out, kind, ops.beta)
        else:
            width = node.end - node.start + 1
            counts = np.minimum(counts, width)
            x = pad_start(x, valid + width - 1, ident)  # the times before 0
            out = sw.lse_sliding(x, width, kind, ops.beta)
        return pad_start(ops.finish(out, kind, counts), length, ident)

    def _since(self, node: PlanNode, lo: int, hi: int) -> jax.Array:
        return self._past_binary(node, lo, hi, "max")

    def _trigger(self, node: PlanNode, lo: int, hi: int) -> jax.Array:
        return self._past_binary(node, lo, hi, "min")

    def _past_binary(self, node: PlanNode, lo: int, hi: int, outer: sw.Kind) -> jax.Array:
        """Soft since (trigger): soft until (release) on the time-reversed operands, as in
        the exact evaluator (the same terms in each log-sum-exp)."""
        left_node, right_node = node.children
        length = hi - lo + 1
        ident = sw.identity(outer, self.flat.dtype)
        span = past_span(node, lo, hi)
        if span is None:
            return self.full(length, ident)
        v_lo, e_lo, r_hi = span
        # left at e_lo is never read when strict (the reversed until never reaches it)
        left = jnp.flip(self.evaluate(left_node, e_lo, hi), -1)
        right = jnp.flip(self.evaluate(right_node, e_lo, r_hi), -1)
        out = _soft_until_arrays(left, right, node.start, node.end, hi - v_lo + 1, self.strict,
                                 self.ops, outer)
        return pad_start(jnp.flip(out, -1), length, ident)


def _soft_until_arrays(
    left: jax.Array, right: jax.Array, a: int, b: int | None, length: int, strict: bool,
    ops: sw.SoftOps, outer: sw.Kind,
) -> jax.Array:
    """Soft until (``outer="max"``) or release (``"min"``) ``[a, b]`` at ``length`` times.

    Same arguments and layout as the exact ``_until_arrays`` of `stljax.kernels.robustness`:
    ``left`` ``(B, m)`` at times ``lo..``, ``right`` ``(B, m - a)`` at times ``lo + a..``.
    """
    width = right.shape[-1] - 1 if b is None else b - a
    return sw.soft_until(left, right, a, width, length, ops, strict=strict, outer=outer)


# ---------------------------------------------------------------------------------------------
# Traceable core and jitted entry points


def _soft_evaluate(
    plan: PlanNode, signal: jax.Array, weights: jax.Array, bounds: jax.Array, beta: jax.Array,
    lo: int, hi: int, *, sound: bool, strict: bool, truncate: bool,
) -> jax.Array:
    """``(B, hi - lo + 1)`` soft robustness of an NNF ``plan`` on ``(B, T, n)`` signals
    (``sound``: less the rounding margin, module doc)."""
    B, T, n = signal.shape
    ev = _SoftEvaluator(
        flat=signal.reshape(B, T * n), T=T, n=n, weights=weights, bounds=bounds,
        ops=sw.SoftOps(sound, beta), strict=strict, truncate=truncate,
    )
    out = ev.evaluate(plan, lo, hi)
    if not sound:
        return out
    constants = rounding_constants(plan, T, strict)
    margin = rounding_margin(_scale(signal, weights, bounds), beta, constants, signal.dtype)
    return out - margin[:, None]


def _scale(signal: jax.Array, weights: jax.Array, bounds: jax.Array) -> jax.Array:
    """``(B,)`` upper bound on ``sum_i |a_i s_i| + |b|`` over the predicates and the (finite)
    samples of each ``(T, n)`` signal: ``max_t sum_c max_p |a_pc| |s_tc| + max_p |b_p|``."""
    magnitude = jnp.abs(signal[..., : weights.shape[0]])  # the channels predicates read
    magnitude = jnp.where(jnp.isfinite(magnitude), magnitude, 0.0)
    per_channel = jnp.max(jnp.abs(weights), axis=1, initial=0.0)
    bound = jnp.max(jnp.abs(bounds), initial=0.0)
    return jnp.max(jnp.sum(magnitude * per_channel, axis=-1), axis=-1, initial=0.0) + bound


def _flatten_batch(signal: jax.Array) -> jax.Array:
    T, n = signal.shape[-2:]
    return signal.reshape((math.prod(signal.shape[:-2]), T, n))


def _at(signal, weights, bounds, beta, *, plan, t, sound, strict, truncate) -> jax.Array:
    flat = _flatten_batch(signal)
    beta = jnp.asarray(beta, flat.dtype)
    rho = _soft_evaluate(plan, flat, weights, bounds, beta, t, t, sound=sound, strict=strict,
                         truncate=truncate)
    has_nan = jnp.isnan(flat).any(axis=(1, 2))
    rho = jnp.where(has_nan, jnp.asarray(jnp.nan, rho.dtype), rho[:, 0])
    return rho.reshape(signal.shape[:-2])


@functools.partial(jax.jit, static_argnames=("plan", "t", "sound", "strict", "truncate"))
def _smooth_at(signal, weights, bounds, beta, *, plan, t, sound, strict, truncate):
    _TRACE_COUNTS["smooth_robustness"] += 1
    return _at(signal, weights, bounds, beta, plan=plan, t=t, sound=sound, strict=strict,
               truncate=truncate)


@functools.partial(jax.jit, static_argnames=("plan", "sound", "strict", "truncate"))
def _smooth_trace(signal, weights, bounds, beta, *, plan, sound, strict, truncate):
    _TRACE_COUNTS["smooth_robustness_trace"] += 1
    flat = _flatten_batch(signal)
    T = flat.shape[1]
    hi = T - 1 if truncate else T - 1 - plan.horizon
    beta = jnp.asarray(beta, flat.dtype)
    rho = _soft_evaluate(plan, flat, weights, bounds, beta, 0, hi, sound=sound, strict=strict,
                         truncate=truncate)
    return rho.reshape(signal.shape[:-2] + (hi + 1,))


# ---------------------------------------------------------------------------------------------
# Validation and the public functions


def _check_until(until: object) -> bool:
    if until not in UNTIL_CONVENTIONS:
        raise ValueError(f"until must be one of {UNTIL_CONVENTIONS}, got {until!r}")
    return until == "strict"


def beta_range(dtype: object) -> tuple[float, float]:
    """The temperatures the smooth kernels accept in ``dtype``: ``[sqrt(tiny), max]``.

    Up to the largest finite value nothing overflows (module doc); from the square root of
    the smallest normal number ``log(k) / beta`` stays far from overflow.
    """
    info = np.finfo(np.dtype(dtype))
    return float(np.sqrt(info.tiny)), float(info.max)


def _check_beta(beta: object, dtype: object) -> None:
    """Reject a concrete temperature that is not a scalar in `beta_range` of ``dtype``
    (traced values pass)."""
    if isinstance(beta, jax.core.Tracer):
        return
    try:
        value = np.asarray(beta, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"beta must be a positive number, got {show_value(beta)}") from None
    if value.shape != ():
        raise ValueError(f"beta must be a scalar, got shape {value.shape}")
    low, high = beta_range(dtype)
    if not (np.isfinite(value) and low <= value <= high):
        raise ValueError(
            f"beta must be a positive number in [{low:.3g}, {high:.3g}] for "
            f"{np.dtype(dtype).name} signals (finite in the computation dtype), got "
            f"{show_value(beta)}"
        )


@dataclass(frozen=True)
class _Prepared:
    plan: PlanNode
    preds: tuple[Predicate, ...]
    weights: np.ndarray
    bounds: np.ndarray
    strict: bool


def _prepare_formula(formula: Formula, until: object, n_channels: int | None, dtype
                     ) -> _Prepared:
    strict = _check_until(until)
    if not isinstance(formula, Formula):
        raise TypeError(f"expected a Formula, got {type(formula).__name__}")
    plan, preds = build_plan(nnf(formula))
    needed = max((p.n_channels for p in preds), default=0)
    if n_channels is not None:
        check_channels(n_channels, preds)
    weights, bounds = _predicate_arrays(preds, needed, np.dtype(dtype))
    return _Prepared(plan, preds, weights, bounds, strict)


def _in_computation_dtype(signal: ArrayLike, dtype: object, body):
    """``body(x)`` with ``x`` the signal in its computation dtype (the dtype rule of
    `stljax.kernels.robustness`): float64 in a local ``jax.enable_x64(True)`` while x64 is off, its
    result then a NumPy float64 array."""
    dtype = _computation_dtype(signal, dtype)
    local = needs_local_x64(dtype)
    with x64_for(dtype):
        out = body(jnp.asarray(signal, dtype=dtype))
        return np.asarray(out) if local else out


def _prepare(formula: Formula, signal: ArrayLike, until: object, beta: object
             ) -> tuple[_Prepared, jax.Array, jax.Array]:
    x = _as_signal(signal)
    if x.ndim < 2:
        raise SignalError(
            f"signal must have shape (..., T, n) with at least 2 dimensions, got shape {x.shape}"
        )
    _check_beta(beta, x.dtype)
    prep = _prepare_formula(formula, until, x.shape[-1], x.dtype)
    return prep, x, jnp.asarray(beta, dtype=x.dtype)  # one jit signature per signal dtype


def smooth_robustness(
    formula: Formula,
    signal: ArrayLike,
    t: int = 0,
    *,
    beta: float | jax.Array = 10.0,
    sound: bool = False,
    until: UntilConvention = "inclusive",
    truncate: bool = False,
    dtype: str | np.dtype | type | None = None,
) -> Robustness:
    """Smooth robustness of ``formula`` at time step ``t`` of each signal of a batch.

    Args:
        formula: any formula (time in steps).
        signal: ``(..., T, n)`` array, in the unit of the predicates (see
            `stljax.kernels.robustness.robustness`).
        t: evaluation time step; without ``truncate`` the signal needs
            ``T >= t + horizon(formula) + 1`` samples.
        beta: temperature, a positive scalar in 1/(signal unit) (data: a new value does not
            recompile), within `beta_range` of the signal dtype. Larger is closer to the
            exact robustness.
        sound: the sound variant (never above the exact robustness, rounding included).
        until: ``"inclusive"`` or ``"strict"``, as for the exact kernels.
        truncate: the truncated semantics of the exact kernels.
        dtype: ``"float32"`` or ``"float64"``; default: the signal's, by the dtype rule of
            `stljax.kernels.robustness.robustness` (float64 kept whatever JAX's x64 setting, its
            result then a NumPy array while x64 is off).

    Returns:
        ``(...)`` smooth robustness in the computation dtype; NaN for a trajectory with a NaN.
        ``|result - exact| <= smooth_error_bound(formula, beta, T)`` up to rounding
        (``sound``: ``exact - bound - margin <= result <= exact``, module doc).

    Raises:
        SignalError: as `stljax.kernels.robustness.robustness` (a formula parsed with declared
            signals needs exactly that many channels).
        ValueError: ``beta`` not a scalar in `beta_range`, or an unknown ``until``.
    """
    def body(signal: jax.Array) -> Robustness:
        prep, x, beta_x = _prepare(formula, signal, until, beta)
        at = _check_time(t)
        _check_time_range(at, x.shape[-2], prep.plan, truncate)
        return _smooth_at(x, jnp.asarray(prep.weights), jnp.asarray(prep.bounds), beta_x,
                          plan=prep.plan, t=int(at), sound=bool(sound), strict=prep.strict,
                          truncate=bool(truncate))

    return _in_computation_dtype(signal, dtype, body)


def smooth_robustness_trace(
    formula: Formula,
    signal: ArrayLike,
    *,
    beta: float | jax.Array = 10.0,
    sound: bool = False,
    until: UntilConvention = "inclusive",
    truncate: bool = False,
    dtype: str | np.dtype | type | None = None,
) -> Trace:
    """Smooth robustness at every time where it is defined.

    Args:
        formula, signal, beta, sound, until, truncate, dtype: as `smooth_robustness`.

    Returns:
        ``(..., T - horizon(formula))`` trace (``(..., T)`` with ``truncate``).

    Raises:
        SignalError, ValueError: as `smooth_robustness`.
    """
    def body(signal: jax.Array) -> Trace:
        prep, x, beta_x = _prepare(formula, signal, until, beta)
        T = x.shape[-2]
        required = 1 if truncate else prep.plan.horizon + 1
        if T < required:
            raise SignalError(
                f"a robustness trace needs at least {required} samples (horizon "
                f"{prep.plan.horizon}), but the signal has T={T}"
                + ("" if truncate else "; pass truncate=True for the truncated semantics")
            )
        return _smooth_trace(x, jnp.asarray(prep.weights), jnp.asarray(prep.bounds), beta_x,
                             plan=prep.plan, sound=bool(sound), strict=prep.strict,
                             truncate=bool(truncate))

    return _in_computation_dtype(signal, dtype, body)


def smooth_robustness_fn(
    formula: Formula,
    *,
    t: int = 0,
    sound: bool = False,
    until: UntilConvention = "inclusive",
    truncate: bool = False,
    dtype: object = None,
) -> Callable[[jax.Array, jax.Array], jax.Array]:
    """The traceable function ``(signal (..., T, n), beta) -> (...)`` of `smooth_robustness`.

    For use inside a caller's ``jax.jit`` / ``jax.grad`` / ``jax.vmap`` (a planner's loss):
    the formula's structure is fixed here, the predicate numbers are constants of the
    function, and nothing is validated at call time except the signal's shape (and a
    concrete ``beta``).

    Args:
        formula: the specification.
        t: evaluation time step.
        sound, until, truncate: as `smooth_robustness`.
        dtype: dtype of the predicate coefficients (default: float64 if x64 is on).
    """
    dtype = jnp.result_type(float) if dtype is None else dtype
    prep = _prepare_formula(formula, until, None, dtype)
    weights, bounds = prep.weights, prep.bounds

    def rho(signal: jax.Array, beta: jax.Array) -> jax.Array:
        signal = jnp.asarray(signal)
        if signal.ndim < 2:
            raise SignalError(
                f"signal must have shape (..., T, n), got {tuple(signal.shape)}"
            )
        check_channels(signal.shape[-1], prep.preds, f" (shape {tuple(signal.shape)})")
        _check_beta(beta, signal.dtype)
        _check_time_range(_check_time(t), signal.shape[-2], prep.plan, truncate)
        w = jnp.asarray(weights, signal.dtype)
        b = jnp.asarray(bounds, signal.dtype)
        return _at(signal, w, b, beta, plan=prep.plan, t=int(t), sound=bool(sound),
                   strict=prep.strict, truncate=bool(truncate))

    return rho
