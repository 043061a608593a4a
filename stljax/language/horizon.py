"""Formula horizon (the paper's eq. 10, after Dokhanchi et al.) and history, in steps.

Robustness at time t needs samples up to ``t + horizon(phi)``:

    h(mu) = 0,  h(!phi) = h(phi),  h(F[a,b] phi) = h(G[a,b] phi) = b + h(phi),
    h(phi & psi) = h(phi | psi) = max(h(phi), h(psi)),  h(phi U[a,b] psi) = b + max(...).

An unbounded operator (``end=None``, e.g. the paper's plain ``alw``) looks to the end of the
signal whatever its length, so it adds only its ``start`` to the horizon: a signal is long
enough for it as soon as its window is not empty. Past-time operators (once, historically,
since, trigger) add nothing: ``h(O[a,b] phi) = h(phi)``.

Symmetrically, robustness at time t reads samples back to ``t - history(phi)``: a past-time
operator adds its ``end`` (``None``: back to the first sample, whatever t), the others add
nothing. Both are upper bounds (``O[2,5] F[0,3] x`` reads at most ``t + 1``; its horizon is 3).
"""

from __future__ import annotations

from stljax.language.formula import FUTURE
from stljax.language.formula import PAST
from stljax.language.formula import FalseF
from stljax.language.formula import Formula
from stljax.language.formula import Predicate
from stljax.language.formula import TrueF


def horizon(formula: Formula) -> int:
    """Number of steps after the evaluation time that ``formula`` reads (see module doc)."""
    if isinstance(formula, TrueF | FalseF | Predicate):
        return 0
    inner = max((horizon(child) for child in formula.children), default=0)
    if isinstance(formula, FUTURE):
        reach = formula.start if formula.end is None else formula.end
        return reach + inner
    return inner


def history(formula: Formula) -> int | None:
    """Number of steps before the evaluation time that ``formula`` reads, ``None`` when an
    unbounded past-time operator reads back to the first sample (see module doc)."""
    if isinstance(formula, TrueF | FalseF | Predicate):
        return 0
    inner = [history(child) for child in formula.children]
    if any(h is None for h in inner):
        return None
    deepest = max(inner, default=0)
    if isinstance(formula, PAST):
        return None if formula.end is None else formula.end + deepest
    return deepest


def is_bounded(formula: Formula) -> bool:
    """True when no future-time operator of the formula is unbounded (an online monitor
    gives every verdict a bounded number of samples after its time)."""
    if isinstance(formula, FUTURE) and formula.end is None:
        return False
    return all(is_bounded(child) for child in formula.children)
