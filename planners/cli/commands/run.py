"""``planners run``: the paper's STL receding-horizon MPC, closed loop, on a scenario."""

from __future__ import annotations

import argparse
import sys

from planners.cli.commands._checks import add_solver_argument

NAME = "run"
HELP = (
    "Run the STL receding-horizon MPC closed loop on a scenario (a built-in name such as "
    "go-to-goal or multi-waypoint, or a TOML file): progress, a summary table, and with --out "
    "a figure of the executed path over the regions, each sub-specification's robustness over "
    "time and the solver time per step (like the paper's Fig. 2 and 3)."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="built-in scenario name or path to a scenario TOML file")
    parser.add_argument("--out", metavar="FIG", help="write the figure here (.png, .pdf, ...)")
    parser.add_argument("--horizon", type=int, default=20, metavar="H",
                        help="prediction horizon in steps (20)")
    parser.add_argument("--history", type=int, default=20, metavar="h",
                        help="past steps kept in the window (20)")
    parser.add_argument("--rho-min", type=float, default=None,
                        help="required robustness in metres (default: the scenario's)")
    parser.add_argument("--max-time", type=float, default=100.0, metavar="SECONDS",
                        help="stop after this long if the goals are not met (100)")
    parser.add_argument("--obstacles", choices=("lazy", "full"), default="lazy",
                        help="obstacle rows: the paper's lazy activation (default) or all")
    parser.add_argument("--plant", choices=("linear", "unicycle"), default="linear",
                        help="what the inputs drive: the double integrator (default) or the "
                             "unicycle through feedback linearisation")
    parser.add_argument("--strategy", choices=("goal", "none"), default="goal",
                        help="windows beyond the horizon: terminal cost toward the active goal "
                             "(default) or nothing")
    parser.add_argument("--no-warm-start", action="store_true",
                        help="clear the solver's state before every step")
    parser.add_argument("--threads", type=int, default=1, help="solver threads (1)")
    parser.add_argument("--time-limit", type=float, default=5.0, metavar="SECONDS",
                        help="solver time limit per solve (5)")
    add_solver_argument(parser)


def _fail(message: str, code: int) -> int:
    print(f"planners {NAME}: {message}", file=sys.stderr)
    return code


def run(args: argparse.Namespace) -> int:
    from planners.cli.commands._checks import figure_path_problem
    from planners.cli.commands._checks import solver_problem
    from planners.cli.commands._checks import threads_problem
    from planners.errors import InfeasibleSpecError
    from planners.errors import ScenarioError
    from planners.errors import SolverError
    from planners.errors import SolverUnavailableError
    from planners.mpc.loop import run_mpc
    from planners.mpc.options import MpcOptions
    from planners.mpc.result import MpcStatus
    from planners.mpc.spec import MpcSpecError
    from planners.scenarios.scenario import load_scenario

    problem = threads_problem(args.threads) or (figure_path_problem(args.out) if args.out
                                                else None) or solver_problem(args.solver)
    if problem is not None:
        return _fail(problem, 2)
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        return _fail(str(exc).splitlines()[0], 2)
    try:
        options = MpcOptions(
            horizon=args.horizon, history=args.history, rho_min=args.rho_min,
            max_time=args.max_time, obstacles=args.obstacles, plant=args.plant,
            strategy=args.strategy, warm_start=not args.no_warm_start, threads=args.threads,
            time_limit=args.time_limit, solver=args.solver)
    except ValueError as exc:
        return _fail(str(exc), 2)
    from planners.progress import EXIT_INTERRUPTED
    from planners.progress import monitoring

    failure = None
    with monitoring(f"planners {NAME}", track_solver=False) as monitor:
        monitor.phase("setting up the MPC (window model, exact checks)")
        try:
            result = run_mpc(
                scenario, options,
                progress=lambda step, total: monitor.steps(step, total, dt=scenario.dt,
                                                           label="MPC step"))
        except (ScenarioError, MpcSpecError, InfeasibleSpecError, SolverError) as exc:
            failure = exc
    if failure is not None:
        code = 2 if isinstance(failure, ScenarioError | MpcSpecError
                               | SolverUnavailableError) else 1
        return _fail(str(failure).splitlines()[0], code)
    print(result.summary())
    if args.out:
        from planners.plots.mpc import plot_mpc

        try:
            plot_mpc(scenario, result, args.out)
        except (OSError, ValueError) as exc:
            return _fail(f"cannot write {args.out}: {exc}", 2)
        print(f"figure written to {args.out}")
    if result.status is MpcStatus.INTERRUPTED:
        return EXIT_INTERRUPTED
    return 0 if result.success else 1
