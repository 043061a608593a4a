"""The receding-horizon MPC's options (`MpcOptions`), validated when constructed."""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

from planners.milp.solvers import SOLVERS
from planners.mpc.lazy import OBSTACLE_MODES
from planners.mpc.plant import PLANTS
from planners.mpc.strategy import STRATEGIES


@dataclass(frozen=True)
class MpcOptions:
    """Options of `planners.mpc.loop.run_mpc` (the defaults are the paper's and the measured
    best choices, docs/choices.md).

    Attributes:
        horizon: H, predicted steps (the paper's 20), >= 1.
        history: h, known past steps kept in the window (the paper's 20), >= 0.
        rho_min: required robustness (margin of every predicate), metres for regions; None:
            the scenario's ``rho_min`` (0.2 in the paper's scenarios).
        max_time: T_max in seconds (the paper's 100 s).
        obstacles: ``"lazy"`` (the paper's activation of obstacle rows) or ``"full"``.
        warm_start: keep the solver's state (the LP basis) from step to step; False clears
            it before every step (a cold start). A back end whose MIP re-solves are quicker
            from scratch (Gurobi: `Solver.warm_mips`) clears it before MIP steps anyway.
        mip_start: with ``warm_start``, also give MIP solves the previous plan shifted by one
            step as a starting solution (`MilpModel.solve` completes its binaries), on a back
            end whose warm MIP re-solves pay (HiGHS). LP steps never get it: the kept basis
            is the better start for them.
        plant: ``"linear"`` (the prediction model) or ``"unicycle"`` (eq. 1 driven through
            eq. 4; the executed path is the nonlinear one).
        strategy: ``"goal"`` (terminal cost toward the active goal) or ``"none"``
            (`planners.mpc.strategy`).
        terminal_weight, damping_weight: weights (>= 0) of the strategy's soft terminal terms.
        big_m: ``"tight"`` (per row, from the state box) or a positive constant (the paper's
            1e3).
        time_limit: seconds per solve; at the limit the best plan found is used.
        mip_rel_gap: relative MIP gap per solve in [0, 1) (None: HiGHS's 1e-4).
        threads: HiGHS threads (None: HiGHS's default).
        max_lazy_iterations: lazy solves per step at most (>= 1).
        heading0: the unicycle's initial heading (radians); None: see `planners.mpc.plant`.
        verbose: the solver's console output.
        solver: the MILP back end, ``"highs"`` (default) or ``"gurobi"``
            (`planners.milp.solvers`); one model per run on either.
    """

    horizon: int = 20
    history: int = 20
    rho_min: float | None = None
    max_time: float = 100.0
    obstacles: str = "lazy"
    warm_start: bool = True
    mip_start: bool = True
    plant: str = "linear"
    strategy: str = "goal"
    terminal_weight: float = 10.0
    damping_weight: float = 10.0
    big_m: str | float = "tight"
    time_limit: float = 5.0
    mip_rel_gap: float | None = None
    threads: int | None = None
    max_lazy_iterations: int = 25
    heading0: float | None = None
    verbose: bool = False
    solver: str = "highs"

    def __post_init__(self) -> None:
        for name, least in (("horizon", 1), ("history", 0)):
            value = getattr(self, name)
            if not _is_int(value) or value < least:
                raise ValueError(f"{name} must be an integer number of steps >= {least}, got "
                                 f"{value!r}")
        if self.rho_min is not None and not (_is_real(self.rho_min) and self.rho_min >= 0):
            raise ValueError(f"rho_min must be a finite number >= 0, got {self.rho_min!r}")
        if not (_is_real(self.max_time) and self.max_time > 0):
            raise ValueError(f"max_time must be a positive number of seconds, got "
                             f"{self.max_time!r}")
        for name, allowed in (("obstacles", OBSTACLE_MODES), ("plant", PLANTS),
                              ("strategy", STRATEGIES)):
            value = getattr(self, name)
            if value not in allowed:
                raise ValueError(f"{name} must be one of {', '.join(allowed)}, got {value!r}")
        for name in ("warm_start", "mip_start", "verbose"):
            value = getattr(self, name)
            if not isinstance(value, bool):
                raise ValueError(f"{name} must be True or False, got {value!r}")
        for name in ("terminal_weight", "damping_weight"):
            value = getattr(self, name)
            if not (_is_real(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if self.big_m != "tight" and not (_is_real(self.big_m) and self.big_m > 0):
            raise ValueError(f"big_m must be 'tight' or a positive number, got {self.big_m!r}")
        limit = self.time_limit
        if isinstance(limit, bool) or not isinstance(limit, numbers.Real) or not limit > 0:
            raise ValueError(f"time_limit must be a positive number of seconds, got {limit!r}")
        gap = self.mip_rel_gap
        if gap is not None and not (_is_real(gap) and 0 <= gap < 1):
            raise ValueError(f"mip_rel_gap must be at least 0 and below 1, got {gap!r}")
        if self.threads is not None and not (_is_int(self.threads) and self.threads >= 1):
            raise ValueError(f"threads must be a positive integer, got {self.threads!r}")
        if not (_is_int(self.max_lazy_iterations) and self.max_lazy_iterations >= 1):
            raise ValueError(f"max_lazy_iterations must be a positive integer, got "
                             f"{self.max_lazy_iterations!r}")
        if self.solver not in SOLVERS:
            raise ValueError(f"solver must be one of {', '.join(SOLVERS)}, got "
                             f"{self.solver!r}")
        if self.heading0 is not None and not _is_real(self.heading0):
            raise ValueError(f"heading0 must be a finite angle in radians, got "
                             f"{self.heading0!r}")


def _is_int(value: object) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_real(value: object) -> bool:
    return (isinstance(value, numbers.Real) and not isinstance(value, bool)
            and math.isfinite(value))
