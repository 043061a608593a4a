"""``planners plan SCENARIO``: open-loop MILP plan, a summary table and a figure."""

from __future__ import annotations

import argparse
import math

from planners.cli.commands._checks import add_solver_argument
from planners.milp.planner import SEED_SOURCES

NAME = "plan"
HELP = ("Plan a scenario open loop with the exact MILP planner (HiGHS, or Gurobi with "
        "--solver gurobi): print a summary table and optionally write a figure.")


def _big_m(text: str) -> str | float:
    if text == "tight":
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--big-m must be 'tight' or a number, got {text!r}"
                                         ) from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"--big-m must be positive, got {text!r}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", metavar="SCENARIO",
                        help="a built-in scenario name (see 'planners list') or a TOML file")
    parser.add_argument("--objective", choices=("min-input", "max-rho"),
                        help="min sum|u| s.t. rho >= rho_min, or max rho - lambda sum|u| "
                             "(default: the scenario's)")
    parser.add_argument("--rho-min", type=float, help="required robustness (min-input)")
    parser.add_argument("--big-m", type=_big_m, help="'tight' (per row) or a constant such as "
                                                     "1000")
    parser.add_argument("--horizon", type=int, help="planning horizon in steps")
    parser.add_argument("--time-limit", type=float, help="solver time limit in seconds")
    parser.add_argument("--threads", type=int, help="solver threads")
    parser.add_argument("--mip-gap", type=float,
                        help="relative MIP gap, 0 <= gap < 1: stop once |objective - bound| <= "
                             "gap * |objective| (the solver's bound on the best possible "
                             "objective)")
    parser.add_argument("--input-weight", type=float, help="lambda of the max-rho objective")
    parser.add_argument("--encoding", choices=("strong", "standard"), default="strong",
                        help="our encoding (default) or stlpy's standard one (baseline)")
    parser.add_argument("--warm-start", choices=tuple(SEED_SOURCES),
                        help="start the solver from a plan of the gradient planner (stopped at its "
                             "first plan that meets the spec; JAX compiles it on first use) or "
                             "of the closed-loop MPC")
    parser.add_argument("--tighten", action="store_true",
                        help="min-input with a warm start (strong encoding): tighten every "
                             "step's state bounds with its cost as a cutoff, then solve the full "
                             "model; an error elsewhere, a note on stderr when the warm start "
                             "misses the spec")
    parser.add_argument("--out", metavar="FIG", help="write the figure here (.png, .pdf, ...)")
    parser.add_argument("--verbose", action="store_true", help="show the solver's log")
    add_solver_argument(parser)


def run(args: argparse.Namespace) -> int:
    import sys

    from planners.cli.commands._checks import solver_problem
    from planners.errors import InfeasibleSpecError
    from planners.errors import ScenarioError
    from planners.errors import SolverError
    from planners.errors import SolverUnavailableError
    from planners.milp.options import MilpOptions
    from planners.milp.planner import plan_milp
    from planners.scenarios.scenario import load_scenario

    prog = f"planners {NAME}"
    if args.mip_gap is not None and not 0 <= args.mip_gap < 1:
        # a relative gap of 1 or more proves nothing: any bound of the objective's sign passes
        print(f"{prog}: --mip-gap must be at least 0 and below 1, got {args.mip_gap:g}",
              file=sys.stderr)
        return 2
    try:
        scenario = load_scenario(args.scenario)
        scenario = scenario.with_options(
            objective=args.objective, rho_min=args.rho_min, big_m=args.big_m,
            horizon=args.horizon, time_limit=args.time_limit, threads=args.threads,
            mip_rel_gap=args.mip_gap, input_weight=args.input_weight)
    except ScenarioError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    problem = _option_problem(args, scenario) or solver_problem(args.solver)
    if problem is not None:
        print(f"{prog}: {problem}", file=sys.stderr)
        return 2
    from planners.progress import EXIT_INTERRUPTED
    from planners.progress import monitoring

    failure = None
    with monitoring(prog) as monitor:
        try:
            options = MilpOptions(encoding=args.encoding, verbose=args.verbose,
                                  tighten=args.tighten, solver=args.solver)
            plan = plan_milp(scenario, options, warm_start=args.warm_start)
        except (InfeasibleSpecError, SolverError, ScenarioError, ValueError) as exc:
            failure = exc
    interrupted = monitor.interrupted.is_set()
    if failure is not None and interrupted:
        print(f"{prog}: interrupted before the solver found a plan", file=sys.stderr)
        return EXIT_INTERRUPTED
    if isinstance(failure, SolverUnavailableError):  # e.g. too large for the licence
        print(f"{prog}: {failure}", file=sys.stderr)
        return 2
    if isinstance(failure, InfeasibleSpecError):
        print(f"{prog}: infeasible: {failure}", file=sys.stderr)
        return 1
    if isinstance(failure, SolverError):
        print(f"{prog}: {failure}", file=sys.stderr)
        return 1
    if failure is not None:
        print(f"{prog}: {failure}", file=sys.stderr)
        return 2
    print(summary_table(scenario, plan))
    if args.tighten and not plan.info.get("tighten"):
        print(f"{prog}: note: --tighten did nothing: the {args.warm_start} warm start does not "
              "meet the specification", file=sys.stderr)
    if args.out:
        from planners.plots.scene import plot_plan

        try:
            plot_plan(scenario, plan, path=args.out)
        except (OSError, ValueError) as exc:
            print(f"{prog}: cannot write {args.out}: {exc}", file=sys.stderr)
            return 2
        print(f"figure written to {args.out}")
    if interrupted:
        return EXIT_INTERRUPTED
    return 0 if plan.meets else 1


def _option_problem(args: argparse.Namespace, scenario) -> str | None:
    """What is wrong with the options (checked before solving), or None."""
    from planners.cli.commands._checks import figure_path_problem

    if args.tighten:
        why = []
        if scenario.options.objective != "min-input":
            why.append(f"the objective is {scenario.options.objective}")
        if args.warm_start is None:
            why.append("no --warm-start is given")
        if args.encoding != "strong":
            why.append(f"the encoding is {args.encoding}")
        if why:
            return ("--tighten needs the min-input objective, a --warm-start and the strong "
                    f"encoding; here {' and '.join(why)}")
    if args.out:
        return figure_path_problem(args.out)
    return None


def status_text(plan) -> str:
    """The plan's status in words; for a proven optimum, the bound that proves it."""
    from planners.milp.solvers import SOLVER_LABELS
    from planners.plan import PlanStatus

    bound = plan.info.get("dual_bound")
    if plan.status is not PlanStatus.OPTIMAL or bound is None or not math.isfinite(bound):
        return plan.status.message
    label = SOLVER_LABELS[plan.info.get("solver", "highs")]
    if plan.objective_kind == "max-rho":  # the model minimised -(rho - lambda sum|u|)
        return (f"proven optimal to the MIP gap: no plan has rho - lambda sum|u| above "
                f"{-bound:.6g} ({label}'s bound)")
    return (f"proven optimal to the MIP gap: no plan with rho >= rho_min has sum |u| below "
            f"{bound:.6g} ({label}'s bound)")


def requirement_text(plan) -> str:
    """``met`` / ``NOT met`` by `planners.plan.meets_requirement`, with the numbers."""
    from planners.plan import RHO_TOLERANCE

    required = 0.0 if plan.rho_min is None else plan.rho_min
    if plan.meets:
        return f"met (exact rho {plan.exact_rho:.6g} >= {required:g} - {RHO_TOLERANCE:g})"
    return f"NOT met (exact rho {plan.exact_rho:.6g} < {required:g} - {RHO_TOLERANCE:g})"


def summary_table(scenario, plan) -> str:
    """The table printed by ``planners plan``."""
    from planners.milp.solvers import SOLVER_LABELS
    from planners.plan import PlanStatus

    size = plan.model_size
    if plan.mip_gap is None:
        gap = "-"
    elif not math.isfinite(plan.mip_gap):  # no dual bound yet: stopped in the root node
        gap = "unknown (no lower bound yet: the time limit ran out in the root node)"
    else:
        gap = f"{100 * plan.mip_gap:.3g} %"
    rows = [
        ("scenario", f"{scenario.name} (T = {plan.horizon} steps, dt = {plan.dt:g} s)"),
        ("status", f"{plan.status} ({status_text(plan)})"),
        ("verdict", requirement_text(plan)),
        ("objective", f"{plan.objective_kind}: {plan.objective:.6g}"),
        ("sum |u|", f"{plan.input_l1:.6g}"),
        ("solver rho", f"{plan.solver_rho:.6g}"
         + (" (= rho_min, the margin)" if plan.rho_min is not None else
            "" if plan.status is PlanStatus.OPTIMAL else
            " (not proven optimal: a lower bound of the exact rho)")),
        ("exact rho", f"{plan.exact_rho:.6g} (stljax)"),
        ("MIP gap", gap),
        ("model", f"{size.n_continuous} continuous, {size.n_binary} binary, {size.n_rows} "
                  f"rows, {size.n_nonzeros} nonzeros" if size else "-"),
        ("encoding", f"{plan.info.get('encoding')} (big-M {plan.info.get('big_m')}, "
                     f"{plan.info.get('node_count')} B&B nodes)"),
        ("solver", SOLVER_LABELS[plan.info.get("solver", "highs")]),
        ("build time", f"{plan.build_time:.3f} s"),
        ("solve time", f"{plan.solve_time:.3f} s"),
    ]
    lazy = plan.info.get("lazy")
    if lazy:
        active = ", ".join(f"{a} of {n}" for a, n in zip(lazy["active_instances"],
                                                         lazy["instances"], strict=True))
        text = (f"{lazy['rounds']} rounds; always-instances encoded: {active} (the rest "
                "checked exactly)")
        if lazy.get("fallback"):
            bound = "-" if lazy.get("bound") is None else f"{lazy['bound']:.6g}"
            text = (f"{lazy['rounds']} rounds, then out of time: {lazy['fallback']} (last "
                    f"round's bound {bound})")
        rows.insert(9, ("lazy rows", text))
    tighten = plan.info.get("tighten")
    if tighten:
        text = "; ".join(f"cost <= {r['cutoff']:.6g}: {r['binaries']} binaries "
                         f"({r['bounds_seconds']:.2f} s of LPs, solve {r['solve_seconds']:.2f} s)"
                         for r in tighten["rounds"])
        rows.insert(9, ("bounds", text))
    waiting = plan.info.get("waiting")
    if waiting:
        rows.insert(9, ("goal", f"{waiting['goal']} required at step {waiting['goal_time']} "
                                "(waiting at rest is free: the same optimum)"))
    seed = plan.info.get("warm_start")
    if seed:
        used = plan.info.get("warm_start_used")
        compiled = (f" (compilation {seed['compile_time']:.3f} s)" if seed["compile_time"]
                    else "")
        start = plan.info.get("warm_start_objective")
        given = ("used" if start is None else
                 f"{SOLVER_LABELS[plan.info.get('solver', 'highs')]} started from the best "
                 f"plan with its choices, objective {start:.6g}")
        rows.append(("warm start", f"{seed['source']} plan, exact rho {seed['exact_rho']:.6g}, "
                                   f"{seed['seconds']:.3f} s{compiled}; "
                                   + (given if used else "not a feasible MILP point: unused")))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:{width}}  {v}" for k, v in rows)
