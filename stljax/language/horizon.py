"""Formula horizon (the paper's eq. 10, after Dokhanchi et al.), in steps.

Robustness at time t needs samples up to ``t + horizon(phi)``:

    h(mu) = 0,  h(!phi) = h(phi),  h(F[a,b] phi) = h(G[a,b] phi) = b + h(phi),
    h(phi & psi) = h(phi | psi) = max(h(phi), h(psi)),  h(phi U[a,b] psi) = b + max(...).

An unbounded operator (``end=None``, e.g. the paper's plain ``alw``) looks to the end of the
signal whatever its length, so it adds only its ``start`` to the horizon: a signal is long
enough for it as soon as its window is not empty.
"""

from __future__ import annotations

from stljax.language.formula import TEMPORAL_BINARY
from stljax.language.formula import TEMPORAL_UNARY
from stljax.language.formula import FalseF
from stljax.language.formula import Formula
from stljax.language.formula import Predicate
from stljax.language.formula import TrueF


def horizon(formula: Formula) -> int:
    """Number of steps after the evaluation time that ``formula`` reads (see module doc)."""
    if isinstance(formula, TrueF | FalseF | Predicate):
        return 0
    inner = max((horizon(child) for child in formula.children), default=0)
    if isinstance(formula, TEMPORAL_UNARY + TEMPORAL_BINARY):
        reach = formula.start if formula.end is None else formula.end
        return reach + inner
    return inner


def is_bounded(formula: Formula) -> bool:
    """True when no temporal operator of the formula is unbounded."""
    if isinstance(formula, TEMPORAL_UNARY + TEMPORAL_BINARY) and formula.end is None:
        return False
    return all(is_bounded(child) for child in formula.children)
