"""Exact robustness traces of the MPC's sub-specifications on short windows, compiled once.

Inside the loop the MPC evaluates the same few bodies (one per invariant and goal) on signals
of the same length at every step: the predicted window (lazy obstacle checks) and the newest
executed samples (goal checks). `stljax.kernels.robustness.robustness_trace` re-derives the
formula's plan and predicate arrays on every call; `TraceChecker` derives them once per body
and calls one jitted function built on the same evaluator (`stljax.kernels.robustness._evaluate`,
documented there for reuse), so a check is several times cheaper (docs/choices.md) and gives
the same numbers as the public kernels.
"""

from __future__ import annotations

import functools

import jax
import numpy as np

from stljax.kernels.robustness import _evaluate
from stljax.kernels.robustness import build_plan
from stljax.language.formula import Formula


@functools.partial(jax.jit, static_argnames=("plan",))
def _trace(signal: jax.Array, weights: jax.Array, bounds: jax.Array, *, plan) -> jax.Array:
    """``(T, n)`` signal -> ``(T - horizon,)`` robustness trace (inclusive until, exact)."""
    T = signal.shape[0]
    rho, _ = _evaluate(plan, signal[None], weights, bounds, 0, T - 1 - plan.horizon,
                       strict=False, truncate=False)
    return rho[0]


class TraceChecker:
    """Exact traces of a fixed list of formulas, in float64.

    Args:
        formulas: the bodies to check.
        n_channels: channels of the signals that will be passed.
    """

    def __init__(self, formulas: tuple[Formula, ...], n_channels: int) -> None:
        self._compiled = []
        for formula in formulas:
            plan, preds = build_plan(formula)
            weights = np.zeros((n_channels, len(preds)))
            bounds = np.zeros(len(preds))
            for p, pred in enumerate(preds):
                weights[list(pred.channels), p] = pred.coefficients
                bounds[p] = pred.bound
            self._compiled.append((plan, weights, bounds))

    def compile(self, index: int, length: int) -> None:
        """Compile formula ``index`` for signals of ``length`` samples (done before the loop)."""
        plan = self._compiled[index][0]
        if length > plan.horizon:
            self.trace(index, np.zeros((length, self._compiled[index][1].shape[0])))

    def trace(self, index: int, signal: np.ndarray) -> np.ndarray:
        """Trace of formula ``index`` on ``signal`` ``(T, n)``: ``(T - horizon,)`` values."""
        plan, weights, bounds = self._compiled[index]
        with jax.enable_x64(True):
            out = _trace(np.asarray(signal, np.float64), weights, bounds, plan=plan)
            return np.asarray(out)
