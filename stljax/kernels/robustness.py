"""Exact quantitative robustness of STL formulas over batches of signals, jit-compiled.

Semantics (the standard quantitative semantics; see `stljax.language.formula` and DESIGN.md):

    rho(mu, t)          = a · s[t] - b for a predicate ``a · s - b >= 0``
    rho(!phi, t)        = -rho(phi, t);   rho(l -> r) = max(-rho(l), rho(r))
    rho(& / |, t)       = min / max over the operands;  TrueF = +inf, FalseF = -inf
    rho(G[a,b] phi, t)  = min over t' in [t+a, t+b] of rho(phi, t')     (F: max)
    rho(l U[a,b] r, t)  = max over t' in [t+a, t+b] of
                              min(rho(r, t'), min over t'' in I of rho(l, t''))
    rho(l R[a,b] r, t)  = min over t' in [t+a, t+b] of
                              max(rho(r, t'), max over t'' in I of rho(l, t''))

    rho(O[a,b] phi, t)  = max over t' in [max(0, t-b), t-a] of rho(phi, t')  (H: min)
    rho(l S[a,b] r, t)  = max over t' in [max(0, t-b), t-a] of
                              min(rho(r, t'), min over t'' in J of rho(l, t''))
    rho(l trigger[a,b] r, t) = min over t' in [max(0, t-b), t-a] of
                              max(rho(r, t'), max over t'' in J of rho(l, t''))

with ``I = [t, t']``, ``J = [t', t]`` for ``until="inclusive"`` (stlcg; the default,
DESIGN.md) and ``I = [t, t'-1]``, ``J = [t'+1, t]`` for ``until="strict"`` (rtamt, stlpy).
Release is the dual of until, ``!(!l U !r)``, and trigger the dual of since, under the same
convention. A past window with ``end=None`` reaches back to time 0; an empty one (``t < a``)
gives the identity of its min/max (-inf for once and since, +inf for historically and
trigger), and reads nothing.

Signal length. ``phi`` at time ``t`` reads samples up to ``t + horizon(phi)`` (past operators
add no horizon: they read back to time 0 at most); without ``truncate`` a shorter signal is an
error, and the trace holds the ``T - horizon(phi)`` times where robustness is defined. An
unbounded future operator (``end=None``) looks to the last time at which its operand is
defined, ``T - 1 - horizon(operand)`` (for until: of both operands). With ``truncate=True``
every node is defined at every time ``0..T-1``: windows are clipped at the last sample, and an
empty window gives the identity of its min/max (+inf for always and release, -inf for
eventually and until).

NaN. `robustness` is NaN for a trajectory with a NaN anywhere in it, also where no operator
would propagate it: a NaN in a channel that a predicate reads makes the predicate NaN, and the
value of every maximal pointwise subtree (no temporal operator below) gets a term that is 0,
or NaN when one of the channels its predicates do not read is NaN at that sample (nearly
free: it reads the cache lines the predicates read anyway); the times no predicate reads are
checked separately. Every evaluated value reaches the root through NaN-propagating min/max,
which is why a strict until (since) does not evaluate its left operand at the last (first)
``t'``, nor at all for a window ``[0, 0]``. In traces, NaN
propagates the same way, so a time whose evaluation reads a NaN sample is NaN. Infinite
samples follow IEEE arithmetic. XLA:CPU's YNNPACK fusions drop NaN in min/max reductions
(jaxlib 0.10), so the kernels are compiled without them (`_XLA_OPTIONS`), and reductions are
written as halving trees of elementwise min/max (`stljax.kernels.windows.reduce`).

dtype. The computation's dtype is the signal's, on every engine and whatever JAX's x64
setting: float32 and float64 are kept, float16 and bfloat16 become float32, integers and bools
float64 (exact for ``|v| < 2**53``); ``dtype="float32"`` or ``"float64"`` overrides it (float32
speed on float64 data). The predicates' coefficients and bounds are cast to the same dtype.
While x64 is off, float64 JAX work runs in a local ``jax.enable_x64(True)`` (the caller's
configuration is left as it was) and float64 results are returned as NumPy float64 arrays, as
the next ``jnp`` operation would truncate a float64 JAX array; other results are JAX arrays.
`robustness_fn`, traced by the caller, runs in the caller's configuration instead.

Engines. ``engine="jax"`` runs the jitted kernels below. The CPU engines run the same plan,
with the same time ranges and NaN rules, as compiled loops: ``engine="native"`` interprets it
(`stljax.kernels.program`, `stljax.kernels.native`: one kernel for every formula, compiled once
per dtype), and ``engine="fused"`` generates code per formula structure
(`stljax.kernels.codegen`, `stljax.kernels.fused`: each pointwise sub-formula one loop, and
robustness at one time of a flat formula one kernel; compiled once per new structure, then
cached on disk). ``engine="auto"`` (the default) takes the fastest as measured
(docs/performance.md, `benchmarks/bench_robustness.py`): the fused engine for concrete
float32/float64 CPU arrays of at least `AUTO_FUSED_MIN_STEPS` trajectory-steps, the native
engine for traces of at least `AUTO_NATIVE_MIN_STEPS`, JAX otherwise.

How the JAX kernels are fast (DESIGN.md, "Exact kernels"):

* Compile once per structure. A formula becomes a `PlanNode` tree in which each predicate is
  replaced by its index ``p`` into a stacked ``(n, P)`` coefficient matrix and ``(P,)`` bounds,
  which are traced arguments: changing a predicate's numbers does not recompile. The plan (with
  each predicate's channel set, so that a predicate reads only its own channels and ``0 * inf``
  never appears) and the static options are the `jax.jit` cache key.
* Demand-driven time ranges. Each node is evaluated only over the times its parents read,
  computed statically at trace time: at a single ``t`` a top-level always/eventually is a
  plain reduction over its window, and a predicate under ``F[150,200]`` is computed only on
  ``[150, 200]``; under ``O[2,5]`` at times ``lo..hi`` on ``[max(0, lo-5), hi-2]``.
* Predicates as a fused product: each predicate slices the few channels it reads over its
  time range (strided slices that XLA fuses into the consumer, no copy of the signal) and
  combines them with its coefficients; this fuses with the min/max that follow into one pass
  over the signal. A ``(..., T, n) @ (n, P)`` matrix product is slower on XLA:CPU for small
  ``n`` (a dot with a short contraction, its output written to memory; docs/performance.md),
  and it would form ``0 * inf`` for infinite samples on channels a predicate does not read.
* Operands stored once. A window or until reads its operand several times, and XLA:CPU
  fuses a cheap elementwise producer into each consumer, so every consumer would read the
  whole interleaved ``(B, T, n)`` signal again (5 reads of it for the nav spec's trace). The
  operand of every temporal operator (but a plain reduction at a single time, which stays
  fused) is computed in a `jax.lax.cond` whose two branches are the same function: a
  branch's result is a buffer that the consumers read, which makes traces faster on XLA:CPU
  (docs/performance.md; `jax.lax.optimization_barrier` does not do this: XLA:CPU removes it
  before fusion). A `(B, L)` plane is 4x smaller than the signal it is computed from.
* Windows and until in O(T) whatever the width (`stljax.kernels.windows`). A past window is
  the same sliding window over its operand padded at the front with the identity (the times
  before 0), or a prefix min/max when unbounded; since and trigger are until and release on
  the time-reversed operands (reversal maps ``[t-b, t-a]`` to ``[s+a, s+b]`` and ``[t', t]``
  to ``[s, s']``: until's windows and conventions).

`robustness_fn` returns the kernel as a pure function of the signal, to be traced inside a
caller's own `jax.jit` (which then decides the compiler options).

Internals for reuse (e.g. by diagnostics that follow the arg-min/arg-max chain), in
`stljax.kernels.evaluation` and importable from here: `build_plan` turns a formula into its plan and
predicates, and `_evaluate` returns the root trace and, on request, every node's trace keyed
by its path from the root.
"""

from __future__ import annotations

import collections
import functools
import importlib
import math
import numbers
from collections.abc import Callable
from collections.abc import Sequence
from types import ModuleType
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from stljax.dtypes import computation_dtype
from stljax.dtypes import needs_local_x64
from stljax.dtypes import x64_for
from stljax.errors import SignalError
from stljax.kernels.evaluation import PlanNode
from stljax.kernels.evaluation import _evaluate
from stljax.kernels.evaluation import _predicate_arrays
from stljax.kernels.evaluation import build_plan
from stljax.language.formula import Formula
from stljax.language.formula import Predicate
from stljax.language.formula import check_channels
from stljax.types import ArrayLike
from stljax.types import DTypeLike
from stljax.types import Robustness
from stljax.types import Trace

UntilConvention = Literal["inclusive", "strict"]
Engine = Literal["auto", "jax", "native", "fused"]

#: The two until conventions: ``left`` holds on ``[t, t']`` or on ``[t, t'-1]``.
UNTIL_CONVENTIONS: tuple[str, ...] = ("inclusive", "strict")

#: The engines of `robustness` and `robustness_trace`: ``"jax"`` (the jitted XLA kernels),
#: ``"native"`` (`stljax.kernels.native`, compiled CPU loops, same values), ``"fused"``
#: (`stljax.kernels.fused`, CPU code generated per formula structure, same values) and ``"auto"``
#: (the
#: fastest as measured, module doc).
ENGINES: tuple[str, ...] = ("auto", "jax", "native", "fused")

#: Below this many trajectory-steps ``engine="auto"`` keeps the JAX kernels for traces: their
#: per-call cost is small there too, and the native engine's first use on a machine compiles it
#: (then cached on disk; docs/performance.md), which a planner's one-trajectory check should
#: not pay.
AUTO_NATIVE_MIN_STEPS = 2**15

#: From this many trajectory-steps ``engine="auto"`` runs the fused engine, for traces and at
#: one time: there its run time is well above a new structure's compile time, which it pays
#: once per machine (numba's disk cache), as JAX pays its own jit once per process.
AUTO_FUSED_MIN_STEPS = 2**20

#: How many times each jitted entry point was traced (a Python-side counter, for tests).
_TRACE_COUNTS: collections.Counter[str] = collections.Counter()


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
    """The signal as a float JAX array in the caller's JAX configuration (for code traced
    there, as `robustness_fn`): floats kept where JAX can hold them, ints and bools the
    default float dtype."""
    dtype = _signal_dtype(signal)
    if dtype.kind not in "biuf" and dtype != jnp.bfloat16:
        raise SignalError(f"signal must be a real numeric array, got dtype {dtype}")
    target = np.dtype(jnp.result_type(float)) if dtype.kind in "biu" else dtype
    # floats go without a dtype: with x64 off, JAX warns on an explicit float64
    return jnp.asarray(signal) if target == dtype else jnp.asarray(signal, dtype=target)


def _signal_dtype(signal: ArrayLike) -> np.dtype:
    """The dtype of ``signal`` as given (without converting a JAX or NumPy array)."""
    if isinstance(signal, jax.Array | np.ndarray | np.generic):
        return np.dtype(signal.dtype)
    try:
        return np.asarray(signal).dtype
    except (ValueError, TypeError) as exc:
        raise SignalError(f"signal is not a numeric array: {exc}") from None


def _computation_dtype(signal: ArrayLike, dtype: object) -> np.dtype:
    """The dtype `robustness` computes ``signal`` in: ``dtype`` if given, else the signal's
    by the dtype rule (`stljax.dtypes`)."""
    try:
        return computation_dtype(dtype, _signal_dtype(signal))
    except TypeError as exc:
        raise SignalError(str(exc)) from None


def _check_signal(x: jax.Array, preds: Sequence[Predicate]) -> int:
    """The number of channels the predicates need, after checking ``x``'s rank and width
    (`check_channels`)."""
    if x.ndim < 2:
        raise SignalError(
            f"signal must have shape (..., T, n) with at least 2 dimensions, got shape {x.shape}"
        )
    return check_channels(x.shape[-1], preds, f" (shape {x.shape})")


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


def _check_engine(engine: object) -> str:
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    return str(engine)


def _run_jax(
    name: str,
    formula: Formula,
    signal: ArrayLike,
    dtype: np.dtype,
    until: object,
    truncate: bool,
    t: object = None,
) -> Robustness | Trace:
    """The jitted entry point ``name`` on ``signal`` in ``dtype`` (at time ``t`` for
    `robustness`), float64 in a local ``jax.enable_x64(True)`` while x64 is off."""
    strict = _check_until(until)
    plan, preds = build_plan(formula)
    local = needs_local_x64(dtype)
    with x64_for(dtype):
        x = jnp.asarray(signal, dtype=dtype)
        needed = _check_signal(x, preds)
        weights, bounds = _predicate_arrays(preds, needed, dtype)
        if name == "robustness":
            t = _check_time(t)
            _check_time_range(t, x.shape[-2], plan, truncate)
            static = {"t": t}
        else:
            _check_trace_length(x.shape[-2], plan, truncate)
            static = {}
        out = _jitted(name)(x, jnp.asarray(weights), jnp.asarray(bounds), plan=plan,
                            strict=strict, truncate=truncate, **static)
        return np.asarray(out) if local else out


def _cpu_engine(
    signal: ArrayLike, engine: str, dtype: np.dtype, *, trace: bool
) -> tuple[np.ndarray, ModuleType] | None:
    """The signal as a NumPy array in ``dtype`` (float32/float64) and the CPU engine module
    that runs it, or None for the JAX kernels.

    ``"auto"`` takes a CPU engine for concrete arrays on the CPU: the fused engine from
    `AUTO_FUSED_MIN_STEPS` trajectory-steps, the native engine for traces from
    `AUTO_NATIVE_MIN_STEPS`. ``"native"`` and ``"fused"`` insist and say why they cannot.
    """
    if engine == "jax":
        return None
    reason = None
    if isinstance(signal, jax.core.Tracer):
        reason = "the signal is traced (inside jax.jit, vmap or grad use robustness_fn)"
    elif isinstance(signal, jax.Array) and any(d.platform != "cpu" for d in signal.devices()):
        reason = f"the signal lives on {signal.devices()}, not the CPU"
    elif not _cpu_engines_available():
        reason = "numba cannot be imported"
    if reason is None:
        try:
            host = np.asarray(signal)
        except (ValueError, TypeError) as exc:
            raise SignalError(f"signal is not a numeric array: {exc}") from None
        if engine == "auto":
            steps = math.prod(host.shape[:-1]) if host.ndim >= 2 else 0
            if steps >= AUTO_FUSED_MIN_STEPS:
                engine = "fused"
            elif trace and steps >= AUTO_NATIVE_MIN_STEPS:
                engine = "native"
            else:
                return None
        return host.astype(dtype, copy=False), importlib.import_module(f"stljax.kernels.{engine}")
    if engine != "auto":
        raise SignalError(f"engine={engine!r} cannot run this signal: {reason}")
    return None


@functools.cache
def _cpu_engines_available() -> bool:
    """Whether the CPU engines (numba) can be imported here."""
    try:
        import stljax.kernels.fused  # noqa: F401
        import stljax.kernels.native  # noqa: F401
    except ImportError:
        return False
    return True


def _prepare_cpu(
    formula: Formula, host: np.ndarray, until: object
) -> tuple[PlanNode, tuple[Predicate, ...], bool]:
    """`_prepare` for the CPU engines: the plan, its predicates and the until convention,
    after checking the signal's shape (the predicates' numbers go in `stljax.kernels.native`)."""
    strict = _check_until(until)
    plan, preds = build_plan(formula)
    _check_signal(host, preds)
    return plan, preds, strict


def _run_cpu(
    engine: ModuleType,
    plan: PlanNode,
    preds: tuple[Predicate, ...],
    host: np.ndarray,
    lo: int,
    hi: int,
    *,
    strict: bool,
    truncate: bool,
    nan_anywhere: bool,
) -> jax.Array | np.ndarray:
    """``(..., hi - lo + 1)`` robustness from a CPU engine, as a JAX array (no copy), or the
    NumPy float64 array itself while x64 is off."""
    flat = _flatten_batch(host)
    out = engine.run(plan, preds, flat, lo, hi, strict=strict, truncate=truncate,
                     nan_anywhere=nan_anywhere)
    out = out.reshape(host.shape[:-2] + (hi - lo + 1,))
    return out if needs_local_x64(out.dtype) else jax.device_put(out)


def _check_trace_length(T: int, plan: PlanNode, truncate: bool) -> int:
    """The last time of the trace of a signal of ``T`` samples, after checking ``T``."""
    required = 1 if truncate else plan.horizon + 1
    if T < required:
        raise SignalError(
            f"a robustness trace needs at least {required} samples (horizon {plan.horizon}), "
            f"but the signal has T={T}"
            + ("" if truncate else "; pass truncate=True for the truncated semantics")
        )
    return T - 1 if truncate else T - 1 - plan.horizon


def robustness(
    formula: Formula,
    signal: ArrayLike,
    t: int = 0,
    *,
    until: UntilConvention = "inclusive",
    truncate: bool = False,
    engine: Engine = "auto",
    dtype: DTypeLike | None = None,
) -> Robustness:
    """Robustness of ``formula`` at time step ``t`` of each signal of a batch.

    Args:
        formula: any formula (time in steps).
        signal: ``(..., T, n)`` array: any leading batch dimensions, ``T`` samples of ``n``
            channels, in the unit of the predicates. Computed in its dtype (module doc):
            float32/float64 kept, float16/bfloat16 as float32, ints/uints/bools as float64.
        t: evaluation time step, ``0 <= t``; without ``truncate`` the signal needs
            ``T >= t + horizon(formula) + 1`` samples.
        until: ``"inclusive"`` (left holds on ``[t, t']``, the default) or ``"strict"``
            (left holds on ``[t, t'-1]``, as rtamt and stlpy); release follows the same,
            since and trigger too (left on ``[t', t]`` or ``[t'+1, t]``).
        truncate: use the truncated semantics (module doc) instead of requiring the horizon.
        engine: ``"auto"`` (default), ``"jax"``, ``"native"`` or ``"fused"`` (`ENGINES`,
            module doc); the values are the same.
        dtype: ``None`` (default: the signal's, as above), ``"float32"`` or ``"float64"``
            (or the NumPy dtypes): the dtype to compute in.

    Returns:
        ``(...)`` robustness, one value per trajectory, in the computation dtype (a NumPy
        array for float64 while JAX's x64 is off, else a JAX array); NaN for a trajectory
        with a NaN sample.

    Raises:
        SignalError: rank below 2, too few channels, too short for the horizon, ``t`` out of
            range, or a non-numeric signal.
        ValueError: ``until`` is not one of `UNTIL_CONVENTIONS`, ``engine`` not one of
            `ENGINES`, or ``dtype`` not one of `DTYPES`.

    >>> import numpy as np
    >>> from stljax.language.formula import Predicate, eventually
    >>> spec = eventually(Predicate((0,), (1.0,), 0.5), 0, 2)
    >>> float(robustness(spec, np.array([[0.0], [1.0], [0.25]])))
    0.5
    """
    engine = _check_engine(engine)
    dtype = _computation_dtype(signal, dtype)
    cpu = _cpu_engine(signal, engine, dtype, trace=False)
    if cpu is not None:
        host, module = cpu
        plan, preds, strict = _prepare_cpu(formula, host, until)
        t = _check_time(t)
        _check_time_range(t, host.shape[-2], plan, truncate)
        out = _run_cpu(module, plan, preds, host, t, t, strict=strict, truncate=bool(truncate),
                       nan_anywhere=True)
        return out.reshape(host.shape[:-2])
    return _run_jax("robustness", formula, signal, dtype, until, bool(truncate), t)


def robustness_trace(
    formula: Formula,
    signal: ArrayLike,
    *,
    until: UntilConvention = "inclusive",
    truncate: bool = False,
    engine: Engine = "auto",
    dtype: DTypeLike | None = None,
) -> Trace:
    """Robustness of ``formula`` at every time where it is defined.

    Args:
        formula: any formula (time in steps).
        signal: ``(..., T, n)`` array (see `robustness`).
        until: ``"inclusive"`` or ``"strict"`` (see `robustness`).
        truncate: use the truncated semantics: one value per sample.
        engine: ``"auto"`` (default), ``"jax"``, ``"native"`` or ``"fused"`` (`ENGINES`).
        dtype: ``None`` (the signal's), ``"float32"`` or ``"float64"`` (see `robustness`).

    Returns:
        ``(..., T - horizon(formula))`` trace (``(..., T)`` with ``truncate``); entry ``i``
        is the robustness at time step ``i``; dtype and array type as `robustness`.

    Raises:
        SignalError: as `robustness` (without ``truncate`` the signal needs
            ``T >= horizon(formula) + 1`` samples).
        ValueError: as `robustness`.
    """
    engine = _check_engine(engine)
    dtype = _computation_dtype(signal, dtype)
    cpu = _cpu_engine(signal, engine, dtype, trace=True)
    if cpu is not None:
        host, module = cpu
        plan, preds, strict = _prepare_cpu(formula, host, until)
        hi = _check_trace_length(host.shape[-2], plan, truncate)
        return _run_cpu(module, plan, preds, host, 0, hi, strict=strict,
                        truncate=bool(truncate), nan_anywhere=False)
    return _run_jax("robustness_trace", formula, signal, dtype, until, bool(truncate))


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

    dtype. Unlike `robustness`, the function runs in the caller's JAX configuration: with x64
    off (JAX's default) JAX itself turns a float64 signal into float32 (a jit argument or
    ``jnp.asarray``), and integers become float32, so the result is float32. For float64,
    trace and call the caller's function inside ``with jax.enable_x64(True):``, or use
    `robustness`.

    Args:
        formula: any formula (time in steps).
        t: evaluation time step (see `robustness`).
        until: ``"inclusive"`` or ``"strict"`` (see `robustness`).
        truncate: use the truncated semantics (see `robustness`).

    Returns:
        A function of a ``(..., T, n)`` signal returning the ``(...)`` robustness at ``t``, in
        the signal dtype as JAX holds it (above). It raises `SignalError` (when traced) for
        a signal of the wrong rank, too few channels or samples.

    Raises:
        SignalError: ``t`` is not an integer.
        ValueError: ``until`` is not one of `UNTIL_CONVENTIONS`.
        TypeError: ``formula`` is not a `Formula`.

    >>> import jax, numpy as np
    >>> from stljax.language.formula import Predicate, eventually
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
