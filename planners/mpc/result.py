"""What a closed-loop MPC run returns: a frozen `MpcResult` and its parts.

Every number about the executed trajectory is recomputed with the exact kernels of
`stljax.kernels.robustness`, for the whole specification and for each sub-specification; nothing is
reported on the solver's word.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from dataclasses import field

import numpy as np

from planners.milp.solvers import SOLVER_LABELS
from planners.plan import meets_requirement
from stljax.language.formula import Formula


class MpcStatus(enum.Enum):
    """Outcome of a run. Each member carries a ``message`` and ``ok``."""

    SUCCESS = ("success", "the executed trajectory meets the specification with rho >= rho_min "
               "(exact robustness, to 1e-6); no step failed", True)
    NOT_MET = ("not met", "the executed trajectory's exact robustness is below rho_min: see "
               "the table", False)
    FAILED = ("failed", "a step failed or a goal window was missed: see failures", False)
    INTERRUPTED = ("interrupted", "stopped by the user (Ctrl-C): the steps done so far", False)

    def __init__(self, code: str, message: str, ok: bool) -> None:
        self.code = code
        self.message = message
        self.ok = ok

    def __str__(self) -> str:
        return self.code


def _frozen(array, dtype=float) -> np.ndarray:
    out = np.array(array, dtype=dtype, copy=True)
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class StepFailure:
    """A step at which the MPC could not do what the specification asks.

    Attributes:
        step: the step (time index) at which it happened.
        kind: ``"infeasible"`` (no input meets every live row), ``"solver"`` (the solver stopped
            without a solution), ``"deadline"`` (a goal window passed unmet), ``"violation"``
            (the executed trajectory broke an invariant, e.g. after a fallback) or
            ``"bounds"`` (a measured state left the state bounds).
        name: the sub-specification's label (region name); text: it printed.
        subformula: the root conjunct (goals) or invariant body that failed, or None.
        window: ``(first, last)`` absolute steps of that sub-specification's window involved.
        action: the fallback applied at this step (see `planners.mpc.loop`), or ``"stop"``.
        message: one line for people.
    """

    step: int
    kind: str
    name: str
    text: str
    subformula: Formula | None
    window: tuple[int, int] | None
    action: str
    message: str


@dataclass(frozen=True)
class SubSpecResult:
    """Exact robustness of one sub-specification on the executed trajectory.

    Attributes:
        name: label; kind: ``"invariant"`` or ``"goal"``; text: the formula printed.
        body: the body evaluated at each time (NNF).
        window: ``(first, last)`` absolute steps where it is required (last clipped to the
            run; for goals: where it may be met).
        trace: ``(T+1,)`` robustness of the body at each executed step (NaN where the run is
            too short to evaluate it).
        rho: the sub-specification's robustness: the min of ``trace`` over the window
            (invariants) or its max (goals); NaN when the window holds no executed step.
        met_step: goals: the step at which the MPC saw it met (None if never).
        satisfied: invariants: ``rho >= rho_min`` (`planners.plan.meets_requirement`) over the
            executed part of the window; goals: met inside the window with ``trace >= rho_min``
            there (same rule).
    """

    name: str
    kind: str
    text: str
    body: Formula
    window: tuple[int, int]
    trace: np.ndarray
    rho: float
    met_step: int | None
    satisfied: bool

    def __post_init__(self) -> None:
        object.__setattr__(self, "trace", _frozen(self.trace))


@dataclass(frozen=True)
class StepTimes:
    """Per-step figures of a run, each an ``(T,)`` array over the executed steps.

    Attributes:
        solve: seconds inside the solver (every solve of the step: lazy iterations, polish LP,
            fallback re-solves).
        python: seconds of the MPC's own work in the step (bounds, checks, warm start,
            bookkeeping), excluding the plant simulation.
        plant: seconds simulating the plant.
        lazy_iterations: solves needed until the prediction was clean (1 in full mode).
        live_binaries: binaries left integral in the step's last solve (0: an LP).
        nodes: branch-and-bound nodes of the step's last solve.
        objective: objective of the applied solution (NaN for a fallback).
    """

    solve: np.ndarray
    python: np.ndarray
    plant: np.ndarray
    lazy_iterations: np.ndarray
    live_binaries: np.ndarray
    nodes: np.ndarray
    objective: np.ndarray

    def __post_init__(self) -> None:
        for name in ("solve", "python", "plant", "objective"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))
        for name in ("lazy_iterations", "live_binaries", "nodes"):
            object.__setattr__(self, name, _frozen(getattr(self, name), np.int64))

    def percentile(self, name: str, q: float) -> float:
        """Percentile ``q`` (0-100) of the per-step array ``name`` (0.0 for an empty run)."""
        values = getattr(self, name)
        return float(np.percentile(values, q)) if values.size else 0.0


@dataclass(frozen=True)
class MpcResult:
    """A closed-loop run of the receding-horizon MPC.

    Attributes:
        scenario: scenario name.
        states: ``(T+1, n)`` measured states (the plant's state in model coordinates).
        inputs: ``(T, m)`` applied inputs.
        signal: ``(T+1, p)`` the signal ``C x (+ D u)`` the specification reads.
        poses: ``(T+1, 3)`` unicycle poses ``[x, y, theta]`` (unicycle plant), else None.
        dt: sample time in seconds.
        spec: the specification; rho_min: its required margin.
        spec_rho: exact robustness of the whole specification at time 0 on the executed
            trajectory (truncated semantics: windows past the run's end are cut at it).
        spec_trace: ``(T+1,)`` the whole specification's exact robustness at every step
            (truncated semantics), as `stljax.kernels.robustness.robustness_trace` gives it.
        subspecs: per invariant and goal, a `SubSpecResult`.
        status: `MpcStatus`: SUCCESS exactly when no step failed and ``spec_rho`` and every
            sub-specification meet rho_min (`planners.plan.meets_requirement`); failures:
            every `StepFailure`, in order.
        times: per-step `StepTimes`.
        build_time: seconds to build the window model (once).
        setup_time: seconds of the whole set-up before the first step (splitting the spec,
            building the model, compiling the exact checks), build_time included.
        options: the run's options (horizon, history, obstacles, warm_start, plant, strategy...).
        model_size: the window model's size.
    """

    scenario: str
    states: np.ndarray
    inputs: np.ndarray
    signal: np.ndarray
    poses: np.ndarray | None
    dt: float
    spec: Formula
    rho_min: float
    spec_rho: float
    spec_trace: np.ndarray
    subspecs: tuple[SubSpecResult, ...]
    status: MpcStatus
    failures: tuple[StepFailure, ...]
    times: StepTimes
    build_time: float
    setup_time: float = 0.0
    options: dict = field(default_factory=dict, compare=False)
    model_size: object = None

    def __post_init__(self) -> None:
        for name in ("states", "inputs", "signal", "spec_trace"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))
        if self.poses is not None:
            object.__setattr__(self, "poses", _frozen(self.poses))

    @property
    def n_steps(self) -> int:
        """Number of executed steps T."""
        return self.inputs.shape[0]

    @property
    def success(self) -> bool:
        return self.status.ok

    @property
    def spec_met(self) -> bool:
        """Whether ``spec_rho`` meets rho_min (`planners.plan.meets_requirement`)."""
        return meets_requirement(self.spec_rho, self.rho_min)

    @property
    def total_solve_time(self) -> float:
        """Seconds inside the solver over the run."""
        return float(self.times.solve.sum())

    @property
    def total_python_time(self) -> float:
        """Seconds of the MPC's own per-step work over the run (plant excluded)."""
        return float(self.times.python.sum())

    @property
    def goals(self) -> tuple[SubSpecResult, ...]:
        return tuple(s for s in self.subspecs if s.kind == "goal")

    @property
    def invariants(self) -> tuple[SubSpecResult, ...]:
        return tuple(s for s in self.subspecs if s.kind == "invariant")

    def summary(self) -> str:
        """A plain-text table of the run (what the ``planners run`` command prints)."""
        t = self.times
        o = self.options
        lines = [
            f"scenario {self.scenario}: {self.status} ({self.status.message})",
            f"  steps {self.n_steps} ({self.n_steps * self.dt:g} s), H = {o.get('horizon')}, "
            f"h = {o.get('history')}, rho_min = {self.rho_min:g}, obstacles {o.get('obstacles')}"
            f", warm start {'on' if o.get('warm_start') else 'off'}, plant {o.get('plant')}, "
            f"strategy {o.get('strategy')}",
            f"  model: {self.model_size}, built in {self.build_time * 1e3:.1f} ms (set-up "
            f"{self.setup_time * 1e3:.1f} ms)",
            f"  solver time ({SOLVER_LABELS[o.get('solver', 'highs')]}): total "
            f"{self.total_solve_time:.3f} s, per step median "
            f"{t.percentile('solve', 50) * 1e3:.2f} ms, p95 {t.percentile('solve', 95) * 1e3:.2f}"
            f" ms, max {t.percentile('solve', 100) * 1e3:.2f} ms",
            f"  python time: total {self.total_python_time:.3f} s, per step median "
            f"{t.percentile('python', 50) * 1e3:.2f} ms; plant {float(t.plant.sum()):.3f} s",
            f"  MIP steps {int((t.live_binaries > 0).sum())} / {self.n_steps}, lazy solves "
            f"{int(t.lazy_iterations.sum())}, max per step {int(t.lazy_iterations.max(initial=0))}",
            f"  exact robustness of the whole spec: {self.spec_rho:.5f} (rho_min "
            f"{self.rho_min:g}: {'met' if self.spec_met else 'NOT met'})",
            "",
            f"  {'sub-spec':<18} {'kind':<10} {'window [s]':<14} {'rho':>9} {'met at':>9}  "
            "rho >= rho_min",
        ]
        for s in self.subspecs:
            a, b = s.window
            window = f"[{a * self.dt:g}, {b * self.dt:g}]"
            met = "" if s.met_step is None else f"{s.met_step * self.dt:g} s"
            rho = "nan" if np.isnan(s.rho) else f"{s.rho:.5f}"
            lines.append(f"  {s.name:<18} {s.kind:<10} {window:<14} {rho:>9} {met:>9}  "
                         f"{'yes' if s.satisfied else 'NO'}")
        shown = 5
        for f in self.failures[:shown]:
            lines.append(f"  failure at step {f.step} ({f.step * self.dt:g} s): {f.message}")
        if len(self.failures) > shown:
            kinds = sorted({f.kind for f in self.failures[shown:]})
            lines.append(f"  ... and {len(self.failures) - shown} more failures "
                         f"({', '.join(kinds)})")
        return "\n".join(lines)
