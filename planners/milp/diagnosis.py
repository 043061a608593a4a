"""Why a specification cannot be met: static region checks and the best-robustness witness.

`check_encodable` runs first: the exact big-M encodings (`planners.milp.encoding`) have rows
for the future-time operators only, so a past-time operator (once, historically, since,
trigger, prev) is one clear error that names it.

Two checks back `InfeasibleSpecError`:

* `check_regions` runs before any solve. Every region-membership requirement (a conjunction of
  predicates at one time, such as ``(x, y) in goal``) must stay non-empty when each predicate
  gets the margin ``rho_min``; with unit-norm faces that is "the region's Chebyshev radius is
  at least rho_min". If the specification needs such an empty region (it is not merely one
  option of a disjunction), the error names the region and its radius at once.
* `witness_from_plan` explains a failed solve: given the plan that maximises robustness, it
  finds the root-level conjunct with the lowest robustness (the one that attains the best
  achievable value) and the window or time step where it does.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linprog

from planners.errors import InfeasibleSpecError
from planners.errors import InfeasibleWitness
from planners.errors import ScenarioError
from stljax.language.formula import PAST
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
from stljax.language.formula import walk
from stljax.language.printing import to_string


def region_label(preds: tuple[Predicate, ...]) -> str | None:
    """The region name shared by face predicates named ``name[i]`` (or ``!name[i]``)."""
    names = set()
    for p in preds:
        if p.name is None:
            return None
        base = p.name.lstrip("!").split("[")[0]
        names.add(base)
    return names.pop() if len(names) == 1 else None


def check_encodable(
    formula: Formula, *, signals=None, planner: str = "the MILP planner",
    error: type[ValueError] = ScenarioError,
) -> None:
    """Raise ``error`` naming the first past-time operator of ``formula`` (pre-order), which
    the big-M encodings cannot encode; nothing for a formula without one.

    Args:
        formula: the specification (any form: the check looks at every node).
        signals: channel names, for the message.
        planner: who cannot encode it, for the message.
        error: the exception type (`ScenarioError`; the MPC raises its `MpcSpecError`).
    """
    node = next((n for n in walk(formula) if isinstance(n, PAST)), None)
    if node is None:
        return
    name = type(node).__name__.lower()
    raise error(f"{planner} cannot encode the past-time operator {name} in "
                f"{to_string(node, signals)}: its big-M encoding has rows for future-time "
                "operators only (plan it with the gradient planner)")


def chebyshev_radius(preds: tuple[Predicate, ...]) -> float:
    """Radius of the largest ball inside ``{s : a_i · s >= b_i}`` (in units of the normalised
    rows; negative when empty, capped at 1e6)."""
    channels = sorted({c for p in preds for c in p.channels})
    pos = {c: i for i, c in enumerate(channels)}
    n = len(channels)
    G = np.zeros((len(preds), n))
    h = np.zeros(len(preds))
    for r, p in enumerate(preds):
        a = np.zeros(n)
        for c, v in zip(p.channels, p.coefficients, strict=True):
            a[pos[c]] = v
        norm = np.linalg.norm(a)
        # a·s >= b  <=>  -a/|a| · s + r <= -b/|a|  with the ball radius r
        G[r] = -a / norm
        h[r] = -p.bound / norm
    c = np.zeros(n + 1)
    c[-1] = -1.0
    res = linprog(c, A_ub=np.hstack([G, np.ones((len(preds), 1))]), b_ub=h,
                  bounds=[(None, None)] * n + [(None, 1e6)], method="highs")
    if res.status != 0:  # pragma: no cover - always feasible (r is free below)
        return -np.inf
    return float(res.x[-1])




def check_regions(formula_nnf: Formula, rho_min: float, *, signals=None) -> None:
    """Raise `InfeasibleSpecError` when the specification needs a region that ``rho_min`` empties.

    Args:
        formula_nnf: the specification in negation normal form.
        rho_min: the margin of every predicate.
        signals: channel names, for the message.
    """
    if rho_min <= 0:
        return
    culprit = _impossible(formula_nnf, rho_min, window=None)
    if culprit is None:
        return
    node, preds, radius, window = culprit
    label = region_label(preds)
    what = f"region {label!r}" if label else f"the set {to_string(node, signals)}"
    message = (
        f"{what} has Chebyshev radius {radius:.4g}, so shrunk by rho_min = {rho_min:g} it is "
        f"empty: no trajectory can be inside it with robustness >= rho_min (needed by "
        f"{to_string(node, signals)}"
        + (f" over steps [{window[0]}, {window[1]}])" if window else ")")
        + f"; lower rho_min below {radius:.4g} or enlarge the region"
    )
    raise InfeasibleSpecError(
        message, InfeasibleWitness(subformula=node, window=window, best_rho=-np.inf,
                                   rho_min=rho_min)
    )


def _impossible(node: Formula, margin: float, window):
    """The first impossible region requirement making ``node`` impossible, or None."""
    if isinstance(node, TrueF | Predicate):
        return None  # a single half-space is never empty
    if isinstance(node, FalseF):
        return None  # handled by the encoder (unsatisfiable regardless of the margin)
    if isinstance(node, And):
        preds = tuple(op for op in node.operands if isinstance(op, Predicate))
        if len(preds) >= 2:
            radius = chebyshev_radius(preds)
            if radius < margin:
                return node, preds, radius, window
        for op in node.operands:
            found = _impossible(op, margin, window)
            if found is not None:
                return found
        return None
    if isinstance(node, Or):
        found = [_impossible(op, margin, window) for op in node.operands]
        return found[0] if all(f is not None for f in found) else None
    if isinstance(node, Always | Eventually):
        end = node.end if node.end is not None else node.start
        return _impossible(node.child, margin, window or (node.start, end))
    if isinstance(node, Until):
        return _impossible(node.right, margin, window or (node.start, node.end or node.start))
    if isinstance(node, Release):
        left = _impossible(node.left, margin, window)
        right = _impossible(node.right, margin, window)
        return right if (left is not None and right is not None) else None
    return None


def root_conjuncts(formula: Formula) -> tuple[Formula, ...]:
    """The operands of a root-level conjunction (the formula itself otherwise)."""
    return formula.operands if isinstance(formula, And) else (formula,)


def witness_from_plan(formula: Formula, signal: np.ndarray, horizon: int, *, best_rho: float,
                      rho_min: float, eval_time: int = 0,
                      proven: bool = True) -> InfeasibleWitness:
    """The root-level conjunct of ``formula`` with the lowest robustness on ``signal``.

    Args:
        formula: the specification (as given by the user).
        signal: ``(T+1, p)`` the robustness-maximising plan's signal.
        horizon: T.
        best_rho: the best achievable robustness (the max-rho optimum), or the best found.
        rho_min: what was asked for.
        eval_time: the evaluation time of the specification.
        proven: whether ``best_rho`` is a proven optimum (False: the max-rho search stopped
            at its time limit).
    """
    import jax

    from stljax.kernels.robustness import robustness
    from stljax.kernels.robustness import robustness_trace

    parts = root_conjuncts(formula)
    with jax.enable_x64(True):
        values = [float(robustness(p, signal, eval_time)) for p in parts]
        worst = int(np.argmin(values))
        part = parts[worst]
        window = None
        if isinstance(part, Always | Eventually | Until | Release):
            end = part.end if part.end is not None else horizon
            window = (eval_time + part.start, min(eval_time + end, horizon))
            if isinstance(part, Always) and part.child is not None:
                trace = np.asarray(robustness_trace(part.child, signal, truncate=True))
                lo, hi = window
                t_star = lo + int(np.argmin(trace[lo:hi + 1]))
                window = (t_star, t_star)
    return InfeasibleWitness(subformula=part, window=window, best_rho=best_rho,
                             rho_min=rho_min, best_rho_proven=proven)
