"""Exception types of `planners`: one per kind of problem, with the bad value in the message."""

from __future__ import annotations

from dataclasses import dataclass

from stljax.language.formula import Formula


class ScenarioError(ValueError):
    """A scenario file or `Scenario` is malformed: missing fields, unknown keys or regions, wrong
    shapes, an initial state outside the bounds, a spec that does not parse."""


class ModelError(ValueError):
    """A vehicle model, or a state/input array given to one, is malformed (bad shape, NaN...)."""


class SolverError(RuntimeError):
    """The solver failed, or stopped (time limit, interrupt) before it found any feasible plan."""


class SolverUnavailableError(SolverError):
    """The chosen solver cannot run here: its package or licence is missing, or the model is
    larger than its licence allows. The message says what to install or choose instead."""


@dataclass(frozen=True)
class InfeasibleWitness:
    """The part of a specification that cannot be met.

    Attributes:
        subformula: the sub-specification that attains the best achievable robustness (a
            top-level conjunct of the negation normal form, or a region-membership formula).
        window: ``(first, last)`` steps over which it is evaluated, or ``None``.
        best_rho: the best robustness achievable for the whole specification (metres for
            region predicates), ``-inf`` when nothing can satisfy it; when not
            ``best_rho_proven``, only the best found (a search stopped at its time limit: the
            best achievable may be higher).
        rho_min: the robustness that was asked for.
        best_rho_proven: whether ``best_rho`` is proven the best achievable.
    """

    subformula: Formula
    window: tuple[int, int] | None
    best_rho: float
    rho_min: float
    best_rho_proven: bool = True


class InfeasibleSpecError(ValueError):
    """No trajectory within the dynamics and bounds meets the specification with ``rho >= rho_min``.

    Attributes:
        witness: an `InfeasibleWitness` naming the failing sub-specification and its window.
    """

    def __init__(self, message: str, witness: InfeasibleWitness) -> None:
        super().__init__(message)
        self.witness = witness

    @property
    def subformula(self) -> Formula:
        return self.witness.subformula

    @property
    def window(self) -> tuple[int, int] | None:
        return self.witness.window

    @property
    def best_rho(self) -> float:
        return self.witness.best_rho
