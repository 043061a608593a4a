"""``planners compare SCENARIO``: the gradient planner against the MILP, side by side."""

from __future__ import annotations

import argparse

from planners.cli.commands._checks import add_solver_argument

NAME = "compare"
HELP = ("Run the gradient planner and the MILP (cold and warm-started from the gradient plan) "
        "on a scenario, or on every built-in one with --all, and cross-check them.")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", metavar="SCENARIO", nargs="?",
                        help="a built-in scenario name (see 'planners list') or a TOML file")
    parser.add_argument("--all", action="store_true",
                        help="compare on every built-in scenario and print one table")
    parser.add_argument("--restarts", type=_positive_int, default=256,
                        help="gradient restarts (default 256)")
    parser.add_argument("--iterations", type=_positive_int,
                        help="gradient iterations (default: the planner's)")
    parser.add_argument("--seed", type=int, default=0, help="gradient seed (default 0)")
    parser.add_argument("--objective", choices=("max-rho", "min-input"), default="max-rho",
                        help="both planners' objective (default max-rho)")
    parser.add_argument("--time-limit", type=_positive_float,
                        help="MILP time limit per solve, seconds (default: the scenario's)")
    parser.add_argument("--threads", type=_positive_int, help="MILP solver threads")
    add_solver_argument(parser)
    parser.add_argument("--out", metavar="FIG",
                        help="write the figure here (.png, .pdf, ...); with --all, a folder")


def run(args: argparse.Namespace) -> int:
    import sys
    from pathlib import Path

    prog = f"planners {NAME}"
    if args.all == (args.scenario is not None):
        print(f"{prog}: give either a SCENARIO or --all", file=sys.stderr)
        return 2
    from planners.cli.commands._checks import solver_problem
    from planners.compare import compare_planners
    from planners.compare import compare_table
    from planners.compare import comparison_summary
    from planners.errors import InfeasibleSpecError
    from planners.errors import ScenarioError
    from planners.errors import SolverError
    from planners.errors import SolverUnavailableError
    from planners.gradient.planner import GradientOptions
    from planners.scenarios.scenario import builtin_scenarios
    from planners.scenarios.scenario import load_scenario

    names = list(builtin_scenarios()) if args.all else [args.scenario]
    problem = solver_problem(args.solver)
    if problem is not None:
        print(f"{prog}: {problem}", file=sys.stderr)
        return 2
    try:
        options = GradientOptions(restarts=args.restarts, seed=args.seed,
                                  **({"iterations": args.iterations} if args.iterations else {}))
        scenarios = [load_scenario(name) for name in names]
    except (ScenarioError, ValueError) as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else None
    if out is not None and not args.all:
        from planners.cli.commands._checks import figure_path_problem

        problem = figure_path_problem(args.out)
        if problem is not None:
            print(f"{prog}: {problem}", file=sys.stderr)
            return 2
    if out is not None and args.all:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            print(f"{prog}: cannot create {out}: {exc.strerror}", file=sys.stderr)
            return 2
    from planners.progress import EXIT_INTERRUPTED
    from planners.progress import monitoring

    done, failure = [], None
    with monitoring(prog) as monitor:
        for scenario in scenarios:
            if monitor.interrupted.is_set():  # Ctrl-C: the rows done so far
                break
            try:
                done.append((scenario, compare_planners(
                    scenario, objective=args.objective, gradient_options=options,
                    time_limit=args.time_limit, threads=args.threads, solver=args.solver)))
            except (InfeasibleSpecError, SolverError, ScenarioError, ValueError) as exc:
                code = 1 if isinstance(exc, InfeasibleSpecError | SolverError) else 2
                if isinstance(exc, SolverUnavailableError):
                    code = 2
                failure = (f"{prog}: {scenario.name}: {exc}", code)
                break
    interrupted = monitor.interrupted.is_set()
    results = []
    for scenario, result in done:
        results.append(result)
        if not args.all:
            print(comparison_summary(result))
        for problem in result.problems:
            print(f"{prog}: BUG: {problem}", file=sys.stderr)
        if out is not None:
            from planners.plots.compare import plot_comparison

            path = out / f"{scenario.name}.png" if args.all else out
            try:
                plot_comparison(scenario, result, path=path)
            except (OSError, ValueError) as exc:
                print(f"{prog}: cannot write {path}: {exc}", file=sys.stderr)
                return 2
    if failure is not None and not interrupted:
        print(failure[0], file=sys.stderr)
        return failure[1]
    if args.all:
        print(compare_table(results))
        judged = [r.within_10_percent for r in results if r.within_10_percent is not None]
        print(f"gradient rho within 10% of the MILP optimum: {sum(judged)} of {len(judged)} "
              "scenarios with a proven positive optimum")
    elif out is not None:
        print(f"figure written to {out}")
    if interrupted:
        print(f"{prog}: interrupted: {len(results)} of {len(scenarios)} scenarios compared "
              "(the last one's solves stopped early)", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0 if all(r.consistent for r in results) else 1
