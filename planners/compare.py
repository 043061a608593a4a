"""Cross-check of the gradient planner against the exact MILP planner on one scenario.

`compare_planners` runs, on the same model (dynamics, bounds, horizon, objective):

1. the gradient planner (`planners.gradient.planner`);
2. the MILP cold (`planners.milp.planner.build_model` + `planners.milp.warmstart.solve_timed`);
3. the MILP warm-started from the gradient plan (`planners.milp.warmstart.warm_start_solution`).

and reports side by side the exact robustness of each plan, whether it meets the
specification (`planners.plan.meets_requirement`), its objective and input cost, times
(gradient compile and run; MILP time to the first incumbent and to the end, cold and warm),
and the distance between the two trajectories. It also checks what must hold:

* any MILP plan of max-rho: the solver's rho is a lower bound of the exact robustness of its
  trajectory (the encoding is sound); for a proven optimum they agree (the optimum raises
  rho to the trajectory's value). A plan stopped at the time limit may keep its rho below
  the trajectory's: that is a bound, not a disagreement;
* when the gradient plan is a feasible point of the MILP (its warm start is feasible) and the
  MILP reports optimality, the MILP's objective is at least the gradient plan's (``max rho -
  lambda sum|u|``; for min-input, the MILP's input cost is at most the gradient plan's);
* two proven optima (cold and warm) agree.

A violation is a bug of one of the planners or of the kernels, listed in
`Comparison.problems`, which the ``planners compare`` command prints loudly and turns into
exit code 1; nothing else changes the exit code.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from dataclasses import field

import numpy as np

from planners.gradient.planner import GradientOptions
from planners.gradient.planner import plan_gradient
from planners.milp.diagnosis import check_encodable
from planners.milp.options import MilpOptions
from planners.milp.planner import build_model
from planners.milp.planner import plan_from_solution
from planners.milp.warmstart import TimedSolve
from planners.milp.warmstart import WarmStart
from planners.milp.warmstart import solve_timed
from planners.milp.warmstart import warm_start_solution
from planners.plan import Plan
from planners.plan import PlanStatus
from planners.progress import phase
from planners.scenarios.scenario import Scenario

#: Tolerance of the dominance check, relative to ``1 + |objective|``: the MILP's gaps
#: (1e-6 relative, 1e-7 absolute for max-rho) and float32 in the gradient planner.
DOMINANCE_TOL = 1e-5


@dataclass(frozen=True)
class Comparison:
    """Both planners on one scenario.

    Attributes:
        scenario: the scenario's name; objective: ``"max-rho"`` or ``"min-input"``;
            input_weight: lambda of max-rho.
        gradient: the gradient `Plan`; milp: the cold MILP `Plan` (None if it found none).
        milp_warm: the warm-started MILP `Plan` (None without a feasible warm start).
        cold, warm: the timed MILP solves (``warm`` None without a feasible warm start).
        warm_start: the `WarmStart` built from the gradient plan.
        distance_max, distance_mean: largest and mean Euclidean distance (signal unit)
            between the two plans' positions (the first two signal channels) per time step.
        problems: failed checks (empty when consistent).
    """

    scenario: str
    objective: str
    input_weight: float
    gradient: Plan
    milp: Plan | None
    milp_warm: Plan | None
    cold: TimedSolve
    warm: TimedSolve | None
    warm_start: WarmStart
    distance_max: float
    distance_mean: float
    problems: tuple[str, ...] = field(default=())

    @property
    def consistent(self) -> bool:
        return not self.problems

    @property
    def milp_optimal(self) -> bool:
        return self.milp is not None and self.milp.status is PlanStatus.OPTIMAL

    @property
    def rho_ratio(self) -> float | None:
        """Gradient exact rho / MILP exact rho (None unless the MILP's rho is positive)."""
        if self.milp is None or not self.milp.exact_rho > 0:
            return None
        return self.gradient.exact_rho / self.milp.exact_rho

    @property
    def within_10_percent(self) -> bool | None:
        """Whether the gradient plan's rho is within 10% of the MILP optimum (None: the MILP
        did not prove optimality or its rho is not positive)."""
        if not self.milp_optimal or self.rho_ratio is None:
            return None
        return self.rho_ratio >= 0.9

    @property
    def warm_speedup(self) -> float | None:
        """Cold / warm MILP total time (warm includes building the warm start)."""
        if self.warm is None:
            return None
        warm_total = self.warm.total_time + self.warm_start.build_time
        return self.cold.total_time / max(warm_total, 1e-9)


def _positions(plan: Plan) -> np.ndarray:
    sig = np.asarray(plan.signal, float)
    return sig[:, :2] if sig.shape[1] >= 2 else sig


def _plan(model, scenario: Scenario, timed: TimedSolve) -> Plan | None:
    if timed.solution is None or timed.solution.values is None:
        return None
    return plan_from_solution(model, scenario, timed.solution)


def compare_planners(
    scenario: Scenario, *, objective: str | None = "max-rho", input_weight: float | None = None,
    gradient_options: GradientOptions | None = None, time_limit: float | None = None,
    threads: int | None = None, solver: str = "highs",
) -> Comparison:
    """Run both planners on ``scenario`` and cross-check them (see the module docstring).

    Args:
        scenario: the problem.
        objective: ``"max-rho"`` (default: both maximise robustness, the cross-check of the
            issue) or ``"min-input"``; None: the scenario's.
        input_weight: lambda of max-rho (default: the scenario's).
        gradient_options: `GradientOptions` of the gradient planner.
        time_limit: MILP time limit per solve in seconds (default: the scenario's).
        threads: MILP solver threads.
        solver: the MILP back end (`planners.milp.solvers`: ``"highs"``, ``"gurobi"``).

    Returns:
        The `Comparison`.

    Raises:
        ScenarioError: the specification has a past-time operator, which the MILP cannot
            encode (`planners.milp.diagnosis.check_encodable`).
    """
    sc = scenario.with_options(objective=objective, input_weight=input_weight,
                               time_limit=time_limit, threads=threads)
    opts = sc.options
    # the MILP is the reference: refuse what it cannot encode before the gradient planner runs
    check_encodable(sc.formula, signals=sc.signals, planner="the MILP planner")
    phase(f"{sc.name}: gradient planner")
    gradient = plan_gradient(sc, options=gradient_options)
    gaps = {"mip_rel_gap": opts.mip_rel_gap if opts.mip_rel_gap is not None else
            (1e-6 if opts.objective == "max-rho" else 1e-4),
            "mip_abs_gap": 1e-7 if opts.objective == "max-rho" else 1e-6}
    phase(f"{sc.name}: MILP cold")
    milp_options = MilpOptions(solver=solver)
    cold_model = build_model(sc, milp_options)
    cold = solve_timed(cold_model, time_limit=opts.time_limit, threads=opts.threads, **gaps)
    milp = _plan(cold_model, sc, cold)
    phase(f"{sc.name}: MILP warm-started from the gradient plan")
    warm_model = build_model(sc, milp_options)
    warm_start = warm_start_solution(warm_model, gradient)
    warm = milp_warm = None
    if warm_start.feasible:
        warm = solve_timed(warm_model, warm=warm_start, time_limit=opts.time_limit,
                           threads=opts.threads, **gaps)
        milp_warm = _plan(warm_model, sc, warm)
    distance_max = distance_mean = float("nan")
    if milp is not None:
        d = np.linalg.norm(_positions(gradient) - _positions(milp), axis=1)
        distance_max, distance_mean = float(d.max()), float(d.mean())
    problems = _checks(sc, gradient, milp, milp_warm, cold, warm_start)
    return Comparison(
        scenario=sc.name, objective=opts.objective, input_weight=float(opts.input_weight),
        gradient=gradient, milp=milp,
        milp_warm=milp_warm, cold=cold, warm=warm, warm_start=warm_start,
        distance_max=distance_max, distance_mean=distance_mean, problems=tuple(problems),
    )


def plan_value(plan: Plan, objective: str, input_weight: float) -> float:
    """The objective of a plan from its trajectory: ``exact rho - lambda sum|u|`` for
    max-rho (to maximise), ``sum|u|`` for min-input (to minimise). Computed the same way for
    both planners."""
    if objective == "max-rho":
        return float(plan.exact_rho - input_weight * plan.input_l1)
    return float(plan.input_l1)


def _checks(sc: Scenario, gradient: Plan, milp: Plan | None, milp_warm: Plan | None,
            cold: TimedSolve, warm_start: WarmStart) -> list[str]:
    problems = []
    name = sc.name
    kind, weight = sc.options.objective, sc.options.input_weight
    optimal = milp is not None and milp.status is PlanStatus.OPTIMAL
    for label, plan in (("MILP", milp), ("warm-started MILP", milp_warm)):
        if plan is None or kind != "max-rho":
            continue
        tol = 1e-5 * (1 + abs(plan.exact_rho))
        if plan.solver_rho > plan.exact_rho + tol:  # unsound, whatever the status
            problems.append(f"{name}: {label} solver rho {plan.solver_rho:.6g} is above the "
                            f"exact rho of its trajectory {plan.exact_rho:.6g}")
        elif plan.status is PlanStatus.OPTIMAL and plan.solver_rho < plan.exact_rho - tol:
            problems.append(f"{name}: {label} proven optimal with solver rho "
                            f"{plan.solver_rho:.6g} below the exact rho of its trajectory "
                            f"{plan.exact_rho:.6g}")
    if optimal and warm_start.feasible:  # the gradient plan is a feasible point of the model
        best, grad = plan_value(milp, kind, weight), plan_value(gradient, kind, weight)
        tol = DOMINANCE_TOL * (1.0 + abs(best))
        if kind == "max-rho" and best < grad - tol:
            problems.append(
                f"{name}: the MILP optimum {best:.6g} (rho - lambda sum|u|) is below the "
                f"gradient plan's {grad:.6g}, a feasible point of the same model: a bug in a "
                "planner or a kernel")
        if kind == "min-input" and best > grad + tol:
            problems.append(
                f"{name}: the MILP's least input cost {best:.6g} exceeds the gradient plan's "
                f"{grad:.6g}, which meets rho >= rho_min in the same model: a bug in a planner "
                "or a kernel")
        milp_minimised = milp.objective if kind == "min-input" else -milp.objective
        if warm_start.objective is not None and (
                warm_start.objective < milp_minimised - tol):
            problems.append(
                f"{name}: the polished warm start's objective {warm_start.objective:.6g} beats "
                f"the MILP optimum {milp_minimised:.6g} (the solver's minimised values)")
    if optimal and milp_warm is not None and milp_warm.status is PlanStatus.OPTIMAL:
        a, b = plan_value(milp, kind, weight), plan_value(milp_warm, kind, weight)
        if abs(a - b) > 1e-4 * (1.0 + abs(a)):
            problems.append(f"{name}: warm and cold MILP optima differ: {b:.6g} vs {a:.6g}")
    return problems


def compare_table(results: list[Comparison]) -> str:
    """One row per scenario: both planners' rho, times and the checks."""
    head = ("scenario", "obj", "rho grad", "rho milp", "ratio", "grad s", "compile s",
            "milp s", "1st inc s", "warm s", "warm 1st s", "dist max", "check")
    rows = [head]
    for c in results:
        milp = c.milp
        ratio = c.rho_ratio
        status = "" if milp is None else (" *" if not c.milp_optimal else "")
        warm_total = (c.warm.total_time + c.warm_start.build_time) if c.warm else None
        rows.append((
            c.scenario, c.objective, f"{c.gradient.exact_rho:.4g}",
            "-" if milp is None else f"{milp.exact_rho:.4g}{status}",
            "-" if ratio is None else f"{ratio:.3f}",
            f"{c.gradient.solve_time:.3f}", f"{c.gradient.build_time:.2f}",
            f"{c.cold.total_time:.3f}", _fmt(c.cold.first_incumbent_time),
            _fmt(warm_total), _fmt(c.warm.first_incumbent_time if c.warm else None),
            "-" if not np.isfinite(c.distance_max) else f"{c.distance_max:.3g}",
            "ok" if c.consistent else "BUG",
        ))
    widths = [max(len(str(r[i])) for r in rows) for i in range(len(head))]
    lines = ["  ".join(str(v).rjust(w) if i else str(v).ljust(w)
                       for i, (v, w) in enumerate(zip(r, widths, strict=True))) for r in rows]
    lines.insert(1, "-" * len(lines[0]))
    notes = ["* the MILP stopped before proving optimality (time limit): its rho is a lower "
             "bound of the optimum"] if any(c.milp is not None and not c.milp_optimal
                                            for c in results) else []
    return "\n".join(lines + notes)


def status_word(plan: Plan) -> str:
    """A plan's status for the tables: ``optimal`` only for a proof, else what was found."""
    if plan.status is PlanStatus.OPTIMAL:
        return "optimal"
    if plan.planner == "gradient":  # never a proof; FEASIBLE only means within the bounds
        return "best found" if plan.status is PlanStatus.FEASIBLE else "best found, off bounds"
    if plan.status is PlanStatus.TIME_LIMIT:
        return "time limit: best found"
    return f"{plan.status}: best found"


def met_word(plan: Plan) -> str:
    """``yes`` / ``NO``: whether the plan meets the spec (`planners.plan.meets_requirement`)."""
    return "yes" if plan.meets else "NO"


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def comparison_summary(c: Comparison) -> str:
    """A detailed side-by-side table of one comparison."""
    g, m, mw = c.gradient, c.milp, c.milp_warm

    def value(plan: Plan) -> float:
        return plan_value(plan, c.objective, c.input_weight)

    def col(plan: Plan | None, fmt) -> str:
        return "-" if plan is None else fmt(plan)

    milps = [p for p in (m, mw) if p is not None]
    proven = bool(milps) and all(p.status is PlanStatus.OPTIMAL for p in milps)
    rows = [
        ("", "gradient", "MILP cold", "MILP warm"),
        ("status", status_word(g), col(m, status_word), col(mw, status_word)),
        ("exact rho", f"{g.exact_rho:.6g}", col(m, lambda p: f"{p.exact_rho:.6g}"),
         col(mw, lambda p: f"{p.exact_rho:.6g}")),
        ("spec met", met_word(g), col(m, met_word), col(mw, met_word)),
        ("objective", f"{value(g):.6g}", col(m, lambda p: f"{value(p):.6g}"),
         col(mw, lambda p: f"{value(p):.6g}")),
        ("sum |u|", f"{g.input_l1:.6g}", col(m, lambda p: f"{p.input_l1:.6g}"),
         col(mw, lambda p: f"{p.input_l1:.6g}")),
        ("time s", f"{g.solve_time:.3f} (+{g.build_time:.2f} compile)",
         f"{c.cold.total_time:.3f}",
         "-" if c.warm is None else
         f"{c.warm.total_time:.3f} (+{c.warm_start.build_time:.3f} warm start)"),
        ("1st incumbent s", "-", _fmt(c.cold.first_incumbent_time),
         _fmt(c.warm.first_incumbent_time if c.warm else None)),
        ("optimum found s" if proven else "best plan found s", "-",
         _fmt(c.cold.best_incumbent_time),
         _fmt(c.warm.best_incumbent_time if c.warm else None)),
        ("B&B nodes", "-", str(c.cold.node_count),
         "-" if c.warm is None else str(c.warm.node_count)),
    ]
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = ["  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)) for r in rows]
    ws = c.warm_start
    lines.append(f"warm start: {'feasible' if ws.feasible else 'infeasible: ' + ws.message}"
                 + (f", rho {ws.rho:.6g} after the LP polish" if ws.feasible and ws.polished
                    and ws.rho is not None else ""))
    if np.isfinite(c.distance_max):
        lines.append(f"trajectory distance: max {c.distance_max:.4g}, mean "
                     f"{c.distance_mean:.4g} (signal units)")
    if c.rho_ratio is not None:
        lines.append(f"gradient rho / MILP rho = {c.rho_ratio:.4f}"
                     + ("" if c.milp_optimal else " (MILP not proven optimal)"))
    lines.append("checks: " + ("ok" if c.consistent else "FAILED"))
    return "\n".join(lines)


def timed(fn, *args, **kwargs):
    """``(result, seconds)`` of one call (for scripts and benchmarks)."""
    start = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - start
