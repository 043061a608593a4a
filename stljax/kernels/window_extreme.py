"""Critical values of pointwise formulas: the value, and where it is attained, in one pass.

A pointwise plan node (`stljax.kernels.robustness.PlanNode` with ``pointwise``: no temporal operator
below) at time ``t`` reads the sample ``s[t]`` only. Under ``G[a,b]``/``F[a,b]`` evaluated at
a single (static) time, as the top-level operators of most specifications are, its value is a
min/max over a window of samples, and the diagnostics need the first time that attains it and
the predicate that decides there. These functions compute both from the signal directly,
without materialising any trace:

* `pointwise_value` evaluates a pointwise node on samples of any shape ``(..., n)`` with the
  kernel's arithmetic (`stljax.kernels.robustness`, in its order), so the values are the kernel's.
* `pointwise_critical` follows the arg-min/arg-max chain of a pointwise node at one sample per
  trajectory (ties go to the first operand, as in `stljax.verification.diagnostics`).
* `window_extreme` gives the min/max of a pointwise node over a static window and its first
  position, by a two-level search: the extreme of each block of about ``sqrt(L)`` time steps is
  a plain reduction that XLA fuses with the predicates into one pass over the samples (no
  variadic arg-min, no trace written to memory), then only the samples of the first block that
  holds the extreme are gathered and searched again.

XLA:CPU (jaxlib 0.10): the block extremes go through XLA's reduce, which XLA:CPU hands to
YNNPACK, fast on the block values the predicates' fusion writes; the value-only search
(``locate=False``) is a halving tree of elementwise min/max, as in `stljax.kernels.robustness`,
because one long reduction handed to YNNPACK made it copy the channel planes first, far slower
(docs/performance.md). YNNPACK's min/max reductions may drop NaN, so a trajectory
with a NaN sample can get a number here: `stljax.verify` flags such trajectories separately
(they are invalid whatever their robustness).
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp

from stljax.kernels.evaluation import predicate_value
from stljax.kernels.robustness import PlanNode

__all__ = ["pointwise_critical", "pointwise_value", "window_extreme"]

_SHORT = 32  # windows up to this long are searched in one level


def pointwise_value(
    node: PlanNode, samples: jax.Array, weights: jax.Array, bounds: jax.Array
) -> jax.Array:
    """Robustness of a pointwise node at each sample.

    Args:
        node: a plan node with ``pointwise`` set.
        samples: ``(..., n)`` samples, in the predicates' units.
        weights: ``(n_formula, P)`` predicate coefficients; bounds: ``(P,)``.

    Returns:
        ``(...)`` robustness, in the samples' dtype.
    """
    kind = node.kind
    if kind in ("true", "false"):
        return jnp.full(samples.shape[:-1], jnp.inf if kind == "true" else -jnp.inf,
                        samples.dtype)
    if kind == "pred":
        return predicate_value([samples[..., c] for c in node.channels],  # the kernel's
                               [weights[c, node.index] for c in node.channels], bounds[node.index])
    values = [pointwise_value(child, samples, weights, bounds) for child in node.children]
    if kind == "not":
        return -values[0]
    if kind == "and":
        return functools.reduce(jnp.minimum, values)
    if kind == "or":
        return functools.reduce(jnp.maximum, values)
    if kind == "implies":
        return jnp.maximum(-values[0], values[1])
    raise ValueError(f"not a pointwise node: {kind!r}")


def pointwise_critical(
    node: PlanNode, samples: jax.Array, weights: jax.Array, bounds: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Value of a pointwise node at one sample per trajectory, and the predicate deciding it.

    Args:
        node: a plan node with ``pointwise`` set.
        samples: ``(B, n)`` one sample per trajectory.
        weights, bounds: as in `pointwise_value`.

    Returns:
        ``(B,)`` robustness and ``(B,)`` int32 plan occurrence index of the deciding predicate
        (-1 where a constant decides). Ties go to the first operand.
    """
    kind = node.kind
    batch = samples.shape[0]
    if kind in ("true", "false"):
        return (pointwise_value(node, samples, weights, bounds),
                jnp.full((batch,), -1, jnp.int32))
    if kind == "pred":
        return (pointwise_value(node, samples, weights, bounds),
                jnp.full((batch,), node.index, jnp.int32))
    found = [pointwise_critical(child, samples, weights, bounds) for child in node.children]
    if kind == "not":
        value, occurrence = found[0]
        return -value, occurrence
    values = [value for value, _ in found]
    if kind == "implies":  # max(-left, right)
        values[0] = -values[0]
    if kind not in ("and", "or", "implies"):
        raise ValueError(f"not a pointwise node: {kind!r}")
    smallest = kind == "and"
    stacked = jnp.stack(values)
    pick = jnp.argmin(stacked, axis=0) if smallest else jnp.argmax(stacked, axis=0)
    value = functools.reduce(jnp.minimum if smallest else jnp.maximum, values)
    occurrences = jnp.stack([occurrence for _, occurrence in found])
    return value, jnp.take_along_axis(occurrences, pick[None, :], axis=0)[0]


def window_extreme(
    node: PlanNode,
    signal: jax.Array,
    weights: jax.Array,
    bounds: jax.Array,
    lo: int,
    hi: int,
    *,
    smallest: bool,
    locate: bool = True,
) -> tuple[jax.Array, jax.Array | None, jax.Array | None]:
    """Min (max) of a pointwise node over the times ``lo..hi``, its first time and predicate.

    Args:
        node: a plan node with ``pointwise`` set.
        signal: ``(B, T, n)`` signals, ``0 <= lo <= hi <= T - 1`` (static).
        weights, bounds: as in `pointwise_value`.
        smallest: min (always) or max (eventually).
        locate: also find the time and the predicate; without, only the value.

    Returns:
        ``(B,)`` value, and with ``locate`` the ``(B,)`` int32 first time step attaining it
        and the ``(B,)`` int32 plan occurrence index of the predicate that decides there
        (else None for both).
    """
    reduce = jnp.min if smallest else jnp.max
    arg = jnp.argmin if smallest else jnp.argmax
    batch, _, n = signal.shape
    window = signal[:, lo : hi + 1]
    length = hi - lo + 1
    if not locate:
        values = pointwise_value(node, window, weights, bounds)
        return _halving(values, smallest=smallest), None, None
    if length <= _SHORT:
        values = pointwise_value(node, window, weights, bounds)
        value, position = reduce(values, axis=1), arg(values, axis=1).astype(jnp.int32)
    else:
        block = _block_size(length)
        count = length // block
        main = window[:, : count * block].reshape(batch, count, block, n)
        block_extreme = reduce(pointwise_value(node, main, weights, bounds), axis=2)  # (B, k)
        which = arg(block_extreme, axis=1).astype(jnp.int32)
        value = reduce(block_extreme, axis=1)
        inside = jnp.take_along_axis(main, which[:, None, None, None], axis=1)[:, 0]
        position = which * block + arg(pointwise_value(node, inside, weights, bounds),
                                       axis=1).astype(jnp.int32)
        if count * block < length:  # a tail shorter than a block: searched on its own
            tail = pointwise_value(node, window[:, count * block :], weights, bounds)
            tail_value = reduce(tail, axis=1)
            main_wins = value <= tail_value if smallest else value >= tail_value
            main_wins |= jnp.isnan(value)
            tail_position = count * block + arg(tail, axis=1).astype(jnp.int32)
            position = jnp.where(main_wins, position, tail_position)
            value = jnp.where(main_wins, value, tail_value)
    sample = jnp.take_along_axis(window, position[:, None, None], axis=1)[:, 0]
    _, occurrence = pointwise_critical(node, sample, weights, bounds)
    return value, lo + position, occurrence


def _halving(x: jax.Array, *, smallest: bool) -> jax.Array:
    """Min (max) over the last axis by halving: elementwise min/max of the two (possibly
    overlapping) halves until one value is left. XLA:CPU fuses the whole tree with the
    producer of ``x`` (one pass, vectorised), where its reduce loop is several times slower
    or is handed to a library fusion that copies the producer's inputs first."""
    op = jnp.minimum if smallest else jnp.maximum
    while x.shape[-1] > 1:
        size = x.shape[-1]
        half = (size + 1) // 2
        x = op(x[..., :half], x[..., size - half :])
    return x[..., 0]


def _block_size(length: int) -> int:
    """Time steps per block for a window of ``length > _SHORT``: a divisor of ``length`` near
    ``sqrt(length)`` when there is one (no tail to search apart), else ``sqrt(length)``."""
    root = math.sqrt(length)
    candidates = [d for d in range(max(8, int(root / 2)), int(2 * root) + 1) if length % d == 0]
    if candidates:
        return min(candidates, key=lambda d: (abs(d - root), d))
    return max(8, round(root))

