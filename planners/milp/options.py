"""The MILP planner's own options (`MilpOptions`), validated when constructed.

The problem itself -- objective, rho_min, big-M, horizon, time limit, threads, relative gap,
input weight -- is the scenario's `planners.scenarios.scenario.PlannerOptions` (change it with
``scenario.with_options(...)``); `MilpOptions` says how the MILP is built and solved.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

from planners.milp.lazy import LazyOptions
from planners.milp.model import ENCODINGS
from planners.milp.solvers import SOLVERS


@dataclass(frozen=True)
class MilpOptions:
    """How `planners.milp.planner.plan_milp` builds and solves the MILP.

    The defaults are the measured best choices (docs/choices.md).

    Attributes:
        encoding: ``"strong"`` (`planners.milp.encoding.strong`) or ``"standard"`` (stlpy's
            encoding with a constant M, the benchmark baseline).
        reachability: tighten the big-M values with the states reachable from x0 per step.
        choice_cuts: value cuts on root-level eventually windows (one LP per option at build
            time); on by default, warm starts included (docs/choices.md).
        polish: after the MIP, fix the binaries and re-solve the LP (exact 0/1 binaries).
        diagnose: on infeasibility, re-solve max-rho to name the failing sub-specification.
        lazy: lazy row generation for root conjuncts ``G[a,b] psi`` with a branching body
            (`planners.milp.lazy`, strong encoding) with these options; None encodes every
            instance.
        tighten: min-input with a warm start that meets the spec: use its cost as a cutoff to
            tighten the state bounds of every step (`planners.milp.tighten`) and solve the
            full model; pays off on long horizons and from nearly optimal warm starts.
        waiting: from rest, require a reach-avoid goal at the end of its window only
            (`planners.milp.waiting`: the same optimum, fewer binaries).
        mip_abs_gap: absolute stopping gap; None: 1e-6 for min-input, 1e-7 for max-rho (so
            that the solver's rho matches the exact one to 1e-6).
        verbose: the solver's console output.
        solver: the back end that solves the MIP (`planners.milp.solvers`): ``"highs"``
            (the default, always installed) or ``"gurobi"`` (``pip install
            'stlkit[gurobi]'`` and a Gurobi licence; pip's own is size-limited). The model,
            its value cuts and bound tightening (HiGHS LPs) are the same on every back end.
    """

    encoding: str = "strong"
    reachability: bool = True
    choice_cuts: bool = True
    polish: bool = True
    diagnose: bool = True
    lazy: LazyOptions | None = LazyOptions()
    tighten: bool = False
    waiting: bool = True
    mip_abs_gap: float | None = None
    verbose: bool = False
    solver: str = "highs"

    def __post_init__(self) -> None:
        if self.encoding not in ENCODINGS:
            raise ValueError(f"encoding must be one of {ENCODINGS}, got {self.encoding!r}")
        if self.solver not in SOLVERS:
            raise ValueError(f"solver must be one of {', '.join(SOLVERS)}, got "
                             f"{self.solver!r}")
        for name in ("reachability", "choice_cuts", "polish", "diagnose", "tighten", "waiting",
                     "verbose"):
            value = getattr(self, name)
            if not isinstance(value, bool):
                raise ValueError(f"{name} must be True or False, got {value!r}")
        if self.lazy is not None and not isinstance(self.lazy, LazyOptions):
            raise ValueError(f"lazy must be a LazyOptions or None (every instance encoded), "
                             f"got {self.lazy!r}")
        gap = self.mip_abs_gap
        if gap is not None and (isinstance(gap, bool) or not isinstance(gap, numbers.Real)
                                or not math.isfinite(gap) or gap < 0):
            raise ValueError(f"mip_abs_gap must be a finite number >= 0 or None, got {gap!r}")
