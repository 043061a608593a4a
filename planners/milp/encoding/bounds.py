"""Bounds used by the encodings: states reachable per time, and robustness intervals.

Tight big-M values come from the bounds of each signal sample. The global state box is valid at
every time, but the states reachable from ``x0`` within ``t`` steps under the input bounds are
often much tighter early in the horizon; `reachable_state_bounds` propagates the box of ``x0``
through the dynamics (interval arithmetic, intersected with the state box at each step).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from stljax.language.formula import Always
from stljax.language.formula import And
from stljax.language.formula import Eventually
from stljax.language.formula import FalseF
from stljax.language.formula import Formula
from stljax.language.formula import Or
from stljax.language.formula import Predicate
from stljax.language.formula import Release
from stljax.language.formula import TrueF
from stljax.language.formula import Until
from stljax.language.horizon import horizon as _horizon


def reachable_state_bounds(
    A: np.ndarray, B: np.ndarray, start_lower: np.ndarray, start_upper: np.ndarray,
    input_lower: np.ndarray, input_upper: np.ndarray,
    state_lower: np.ndarray, state_upper: np.ndarray, steps: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Interval over-approximation of the states reachable at each step.

    Args:
        A: ``(n, n)``; B: ``(n, m)`` discrete dynamics ``x_{t+1} = A x_t + B u_t``.
        start_lower, start_upper: ``(n,)`` box of the first state (equal for a known state).
        input_lower, input_upper: ``(m,)`` input bounds.
        state_lower, state_upper: ``(n,)`` state box, intersected at every step.
        steps: number of steps to propagate.

    Returns:
        ``(lower, upper)``, each ``(steps + 1, n)``; row 0 is the start box.
    """
    u_lo, u_hi = interval_matvec(B, input_lower, input_upper)
    lower = np.empty((steps + 1, A.shape[0]))
    upper = np.empty_like(lower)
    lo = np.maximum(start_lower, state_lower)
    hi = np.minimum(start_upper, state_upper)
    lower[0], upper[0] = lo, hi
    for t in range(steps):  # one small interval step per time; T is at most a few thousand
        nlo, nhi = interval_matvec(A, lo, hi)
        lo = np.maximum(nlo + u_lo, state_lower)
        hi = np.minimum(nhi + u_hi, state_upper)
        lower[t + 1], upper[t + 1] = lo, hi
    return lower, upper


def interval_matvec(
    M: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Range of ``M @ v`` over the box ``lo <= v <= hi`` (zero entries ignore infinite bounds).

    Args:
        M: ``(r, n)``; lo, hi: ``(n,)`` (may hold ``±inf``).

    Returns:
        ``(low, high)``, each ``(r,)``.
    """
    pos, neg = M > 0, M < 0
    with np.errstate(invalid="ignore"):
        low = (np.where(pos, M * lo, 0.0) + np.where(neg, M * hi, 0.0)).sum(axis=1)
        high = (np.where(pos, M * hi, 0.0) + np.where(neg, M * lo, 0.0)).sum(axis=1)
    return low, high


# ---------------------------------------------------------------------------------------------
# Robustness traces of a formula from values of its predicates (monotone evaluator)


def robustness_trace_from(
    formula: Formula, leaf: Callable[[Predicate], np.ndarray], horizon: int, *,
    truncate: bool = False,
) -> np.ndarray:
    """Robustness of ``formula`` at times ``0..horizon`` from its predicates' traces.

    Windows follow `stljax.kernels.robustness`: an unbounded window ends where its operand is last
    defined (the last sample with ``truncate``); bounded windows reaching past ``horizon`` are
    cut there (only times that need them are affected). Robustness is monotone in
    the predicate values, so feeding the lower (upper) bounds of every predicate gives a lower
    (upper) bound of the robustness. Used for bounds and ρ's column bounds, not as the exact
    kernel (that is `stljax.kernels.robustness`).

    Args:
        formula: in negation normal form (no `Not`, no `Implies`).
        leaf: maps a predicate to its ``(horizon + 1,)`` trace.
        horizon: last time index T.

    Returns:
        ``(T + 1,)`` robustness trace.
    """
    cache: dict[int, np.ndarray] = {}
    return _trace(formula, leaf, horizon, cache, truncate)


def _trace(node: Formula, leaf, T: int, cache: dict, truncate: bool) -> np.ndarray:
    key = id(node)
    if key in cache:
        return cache[key]
    n = T + 1
    if isinstance(node, TrueF):
        out = np.full(n, np.inf)
    elif isinstance(node, FalseF):
        out = np.full(n, -np.inf)
    elif isinstance(node, Predicate):
        out = np.asarray(leaf(node), float)
    elif isinstance(node, And):
        out = np.minimum.reduce([_trace(op, leaf, T, cache, truncate) for op in node.operands])
    elif isinstance(node, Or):
        out = np.maximum.reduce([_trace(op, leaf, T, cache, truncate) for op in node.operands])
    elif isinstance(node, Always | Eventually):
        child = _trace(node.child, leaf, T, cache, truncate)
        stop = T if truncate else T - _horizon(node.child)
        vals, valid = _window(child, node.start, node.end, T, stop)
        if isinstance(node, Always):
            out = np.where(valid, vals, np.inf).min(axis=1)
        else:
            out = np.where(valid, vals, -np.inf).max(axis=1)
    elif isinstance(node, Until | Release):
        left = _trace(node.left, leaf, T, cache, truncate)
        right = _trace(node.right, leaf, T, cache, truncate)
        stop = T if truncate else T - max(_horizon(node.left), _horizon(node.right))
        out = _until(left, right, node.start, node.end, T, stop,
                     release=isinstance(node, Release))
    else:
        raise TypeError(f"formula must be in negation normal form, found {type(node).__name__}")
    cache[key] = out
    return out


def _window(values: np.ndarray, start: int, end: int | None, T: int, stop: int):
    """``(T+1, w)`` values over ``[t+start, t+end]`` (cut at T; unbounded: up to ``stop``)
    and their validity mask."""
    width = (T + 1 if end is None else end - start + 1)
    width = max(min(width, T + 1), 1)
    idx = np.arange(T + 1)[:, None] + start + np.arange(width)[None, :]
    last = np.full(T + 1, stop) if end is None else np.minimum(np.arange(T + 1) + end, T)
    valid = idx <= last[:, None]
    return values[np.minimum(idx, T)], valid


def _until(left, right, start, end, T, stop, *, release: bool) -> np.ndarray:
    reach = T + 1 if end is None else end + 1
    reach = min(reach, T + 1)
    idx = np.arange(T + 1)[:, None] + np.arange(reach)[None, :]  # t'' = t + j
    valid = idx <= (stop if end is None else T)
    clipped = np.minimum(idx, T)
    if release:
        run = np.maximum.accumulate(np.where(valid, left[clipped], -np.inf), axis=1)
        inner = np.maximum(right[clipped], run)
        inner = np.where(valid, inner, np.inf)
        inner[:, :start] = np.inf
        return inner.min(axis=1) if inner.shape[1] else np.full(T + 1, np.inf)
    run = np.minimum.accumulate(np.where(valid, left[clipped], np.inf), axis=1)
    inner = np.minimum(right[clipped], run)
    inner = np.where(valid, inner, -np.inf)
    inner[:, :start] = -np.inf
    return inner.max(axis=1) if inner.shape[1] else np.full(T + 1, -np.inf)
