"""Waiting dominance: from rest, a reach-avoid goal may be met at the end of its window.

For a problem whose specification (negation normal form, at ``t = 0``) is a conjunction of

- state formulas ``psi`` (no temporal operator) and invariants ``G[0,b'] psi``, and
- exactly one goal ``F[a,b] gamma`` with a state formula ``gamma``,

started at an equilibrium ``x0 = A x0`` that zero input (costing nothing, inside the input
box) keeps, waiting is free. Any plan that meets the goal at ``tau in [a, b]`` may wait
``k = b - tau`` steps at ``x0`` and then play its first inputs: every invariant holds at the
waiting states (they equal ``x_0 = x0``, where the invariants already held) and at the shifted
ones (each ``x'_t = x_{t-k}`` with ``t - k`` inside the window), the goal holds at ``b``, and
the input cost can only drop (the last ``k`` inputs are cut). In robustness terms the
invariants' robustness cannot drop either (a minimum over a subset of the same values), and
the goal's robustness at ``b`` is the original one at ``tau``. So with the goal required at
``b`` alone, ``F[b,b] gamma``:

- min-input ``min sum_t |u_t|_1`` s.t. ``rho >= rho_min`` has the same optimal cost;
- max-rho ``max rho - lambda sum_t |u_t|_1`` has the same optimal value (the reduced rho is
  never above the original one, and the delayed optimum attains the original optimum).

The reduced problem's optima are optima of the original one, and its MILP has no window
binaries: branch and bound no longer multiplies the obstacle proof by the window's witness
times (docs/choices.md). The reduced rho of a plan is a lower bound of its exact
rho (equal at the optimum, to the solver's gaps).

Nothing else is assumed, so the reduction is exact; `waiting_reduction` returns None whenever a
condition fails (fixed past states, an input term in the signal, a second eventually, a nested
temporal operator, ...).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planners.models.dynamics import LinearSystem
from planners.models.dynamics import rollout
from stljax.language.formula import Always
from stljax.language.formula import And
from stljax.language.formula import Eventually
from stljax.language.formula import Formula
from stljax.language.formula import Release
from stljax.language.formula import Until
from stljax.language.formula import conj
from stljax.language.formula import walk

_TEMPORAL = (Always, Eventually, Until, Release)

#: ``|A x0 - x0|`` below this (relative to ``1 + |x0|``) counts as an equilibrium.
EQUILIBRIUM_TOLERANCE = 1e-12


@dataclass(frozen=True)
class WaitingReduction:
    """The specification with its goal required at the window's last step only.

    Attributes:
        formula: the reduced specification (NNF): the goal conjunct ``F[a,b] gamma`` replaced
            by ``F[b,b] gamma``.
        goal: the original goal conjunct.
        goal_time: ``b``, the step at which the reduced specification requires ``gamma``.
    """

    formula: Formula
    goal: Eventually
    goal_time: int

    def summary(self) -> dict:
        """A JSON-friendly digest for `Plan.info`."""
        return {"goal": str(self.goal), "goal_time": self.goal_time}

    def shift(self, inputs: np.ndarray, system: LinearSystem, x0: np.ndarray,
              threshold: float | None) -> np.ndarray:
        """A plan's inputs delayed so that its goal visit falls on `goal_time`.

        Args:
            inputs: ``(N_u, m)`` inputs of a plan from ``x0``.
            system: the dynamics (its signal map reads no input: ``y = C x``).
            x0: ``(n,)`` the initial state.
            threshold: the goal's required robustness (rho_min), or None (max-rho): the
                plan's best goal robustness in the window.

        Returns:
            ``(N_u, m)``: ``k`` zero inputs, then the first ``N_u - k`` of ``inputs``, where
            ``tau = b - k`` is the plan's last goal visit in the window (its last best one for
            max-rho); ``inputs`` unchanged when it never visits the goal there (it then misses
            the specification anyway).
        """
        import jax

        from stljax.kernels.robustness import robustness_trace

        inputs = np.asarray(inputs, float)
        states = rollout(system, x0, inputs)
        with jax.enable_x64(True):
            trace = np.asarray(robustness_trace(self.goal.child, states @ system.C.T))
        last = min(self.goal_time, states.shape[0] - 1)
        first = self.goal.start
        window = trace[first:last + 1]
        if threshold is None:  # the best visit, the last one of ties
            threshold = float(np.max(window, initial=-np.inf))
        visits = np.flatnonzero(window >= threshold - 1e-9)
        if visits.size == 0:
            return inputs
        k = self.goal_time - (first + int(visits[-1]))
        if k == 0:
            return inputs
        shifted = np.zeros_like(inputs)
        shifted[k:] = inputs[: inputs.shape[0] - k]
        return shifted


def is_state_formula(formula: Formula) -> bool:
    """True when ``formula`` has no temporal operator (it reads one sample)."""
    return not any(isinstance(node, _TEMPORAL) for node in walk(formula))


def waiting_reduction(
    formula_nnf: Formula, *, objective: str, A: np.ndarray, D: np.ndarray,
    x0: np.ndarray, input_lower: np.ndarray, input_upper: np.ndarray, n_fixed: int,
    horizon: int,
) -> WaitingReduction | None:
    """The waiting reduction of a planning problem (module docstring), or None.

    Args:
        formula_nnf: the specification in negation normal form, required at ``t = 0``.
        objective: ``"min-input"`` or ``"max-rho"``.
        A, D: the state matrix of ``x_{t+1} = A x_t + B u_t`` and the input term of
            ``y = C x + D u``.
        x0: ``(n,)`` the initial state.
        input_lower, input_upper: ``(m,)`` the input box.
        n_fixed: fixed leading states (1: just x0).
        horizon: the model's last step N.
    """
    if objective not in ("min-input", "max-rho") or n_fixed != 1 or np.any(
            np.asarray(D) != 0.0):
        return None
    x0 = np.asarray(x0, float)
    if np.max(np.abs(A @ x0 - x0), initial=0.0) > EQUILIBRIUM_TOLERANCE * (
            1.0 + np.max(np.abs(x0), initial=0.0)):
        return None
    if np.any(np.asarray(input_lower) > 0.0) or np.any(np.asarray(input_upper) < 0.0):
        return None
    conjuncts = formula_nnf.operands if isinstance(formula_nnf, And) else (formula_nnf,)
    goals = [i for i, c in enumerate(conjuncts) if isinstance(c, Eventually)]
    if len(goals) != 1:
        return None
    goal = conjuncts[goals[0]]
    if goal.end is None or goal.end > horizon or goal.start == goal.end:
        return None
    if not is_state_formula(goal.child):
        return None
    for i, c in enumerate(conjuncts):
        if i == goals[0]:
            continue
        if isinstance(c, Always) and c.start == 0 and is_state_formula(c.child):
            continue
        if not is_state_formula(c):
            return None
    reduced = list(conjuncts)
    reduced[goals[0]] = Eventually(child=goal.child, start=goal.end, end=goal.end)
    return WaitingReduction(formula=conj(*reduced), goal=goal, goal_time=int(goal.end))
