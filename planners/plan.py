"""The result of every planner: a frozen `Plan` and its `PlanStatus`.

The MILP planner (`planners.milp.planner`) and the gradient planner return the same type, so a
caller
can compare or re-check plans without knowing which planner made them. A plan's robustness is
never reported on the solver's word alone: `Plan.exact_rho` is recomputed from the trajectory
with the exact kernels of `stljax.kernels.robustness`.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from dataclasses import field

import numpy as np

from stljax.language.formula import Formula

#: Tolerance of every planner's "requirement met" verdict: a plan (or an executed trajectory)
#: meets ``rho >= rho_min`` when its exact robustness is at least ``rho_min - RHO_TOLERANCE``.
#: It is HiGHS's primal feasibility tolerance (1e-6): an optimal MILP plan built with margin
#: rho_min may miss it by that much, e.g. an obstacle face touched at -1e-9.
RHO_TOLERANCE = 1e-6


def meets_requirement(exact_rho: float, rho_min: float | None) -> bool:
    """Whether an exact robustness meets ``rho_min`` (None: 0) to `RHO_TOLERANCE`.

    The one rule behind the verdict, the table and the exit code of ``planners plan``,
    ``run`` and ``compare``; NaN never meets it.
    """
    required = 0.0 if rho_min is None else float(rho_min)
    return bool(float(exact_rho) >= required - RHO_TOLERANCE)


class PlanStatus(enum.Enum):
    """Outcome of a planner run. Each member carries a ``message`` and ``has_plan``."""

    OPTIMAL = ("optimal", "proven optimal to the requested MIP gap (|objective - bound| <= "
               "gap * |objective|, with the solver's bound on the best possible objective)",
               True)
    FEASIBLE = ("feasible", "a plan that meets every constraint, without a proof of optimality",
                True)
    TIME_LIMIT = ("time-limit", "time limit reached: best plan found so far, see mip_gap", True)
    ITERATION_LIMIT = ("iteration-limit", "iteration or node limit reached: best plan so far",
                       True)
    SOLUTION_LIMIT = ("solution-limit", "solution limit reached: best plan so far", True)
    INTERRUPTED = ("interrupted", "interrupted: best plan found so far", True)
    INFEASIBLE = ("infeasible", "no trajectory meets the specification and the bounds", False)
    UNBOUNDED = ("unbounded", "the objective is unbounded (missing state or input bounds?)",
                 False)
    MEMORY_LIMIT = ("memory-limit", "the solver ran out of memory", False)
    ERROR = ("error", "the solver failed (model, presolve or numerical error)", False)

    def __init__(self, code: str, message: str, has_plan: bool) -> None:
        self.code = code
        self.message = message
        self.has_plan = has_plan

    def __str__(self) -> str:
        return self.code


@dataclass(frozen=True)
class ModelSize:
    """Size of an optimisation model (after our encoding, before the solver's presolve)."""

    n_continuous: int
    n_binary: int
    n_rows: int
    n_nonzeros: int

    @property
    def n_columns(self) -> int:
        return self.n_continuous + self.n_binary

    def __str__(self) -> str:
        return (f"{self.n_continuous} continuous + {self.n_binary} binary columns, "
                f"{self.n_rows} rows, {self.n_nonzeros} nonzeros")


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.array(array, dtype=float, copy=True)
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
class Plan:
    """An open-loop plan and how it was obtained.

    Attributes:
        states: ``(T+1, n)`` states ``x_0..x_T``.
        inputs: ``(T_u, m)`` inputs (``T_u = T``, or ``T + 1`` when the signal reads ``u_T``).
        signal: ``(T+1, p)`` the signal the specification is evaluated on (``C x_t + D u_t``).
        dt: sampling period in seconds.
        spec: the specification (as given, before negation normal form).
        objective_kind: ``"min-input"`` (min sum |u| s.t. rho >= rho_min) or ``"max-rho"``
            (max rho - lambda sum |u|).
        objective: the objective value of the returned plan, in the problem's own sense:
            ``sum |u|`` (min-input, minimised) or ``rho - lambda sum |u|`` (max-rho, maximised).
        solver_rho: the robustness the solver certifies: its rho variable for ``"max-rho"``,
            ``rho_min`` for ``"min-input"`` (the margin every predicate was given).
        exact_rho: the robustness of ``signal`` recomputed with `stljax.kernels.robustness` (the min
            over the evaluation times).
        rho_min: the requested minimum robustness (``None`` for ``"max-rho"``).
        status: the `PlanStatus`.
        mip_gap: relative gap between the plan and the solver's bound (``None`` if not a MIP).
        build_time: seconds spent building the model (encoding and passing it to the solver).
        solve_time: seconds spent in the solver (including our final LP polish, if any).
        model_size: size of the model, or ``None``.
        planner: name of the planner (``"milp"``, ``"gradient"``, ...).
        info: planner-specific extras (solver options, node counts, encoding options).
    """

    states: np.ndarray
    inputs: np.ndarray
    signal: np.ndarray
    dt: float
    spec: Formula
    objective_kind: str
    objective: float
    solver_rho: float
    exact_rho: float
    rho_min: float | None
    status: PlanStatus
    mip_gap: float | None
    build_time: float
    solve_time: float
    model_size: ModelSize | None
    planner: str
    info: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        for name in ("states", "inputs", "signal"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))

    @property
    def horizon(self) -> int:
        """Number of steps T (the plan has T + 1 samples)."""
        return self.states.shape[0] - 1

    @property
    def times(self) -> np.ndarray:
        """``(T+1,)`` sample times in seconds."""
        return np.arange(self.states.shape[0]) * self.dt

    @property
    def input_l1(self) -> float:
        """``sum_t ||u_t||_1`` of the plan."""
        return float(np.abs(self.inputs).sum())

    @property
    def meets(self) -> bool:
        """Whether the exact robustness meets ``rho_min`` (0 for max-rho) to `RHO_TOLERANCE`
        (`meets_requirement`)."""
        return meets_requirement(self.exact_rho, self.rho_min)

    @property
    def satisfied(self) -> bool:
        """Whether the exact robustness is positive (the specification holds)."""
        return bool(self.exact_rho > 0)
