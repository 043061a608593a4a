"""``planners run``: the paper's STL receding-horizon MPC, closed loop, on a scenario."""

from __future__ import annotations

import argparse
import sys

NAME = "run"
HELP = (
    "Run the STL receding-horizon MPC closed loop on a scenario (a built-in name such as "
    "go-to-goal or multi-waypoint, or a TOML file): progress, a summary table, and with --out "
    "a figure like the paper's Fig. 2/3 with robustness over time."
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
    parser.add_argument("--threads", type=int, default=1, help="HiGHS threads (1)")
    parser.add_argument("--time-limit", type=float, default=5.0, metavar="SECONDS",
                        help="solver time limit per solve (5)")


class _Progress:
    """A one-line progress bar on stderr, drawn only when stderr is a terminal."""

    def __init__(self, dt: float, stream=None) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.dt = dt
        self.active = bool(getattr(self.stream, "isatty", lambda: False)())

    def __call__(self, step: int, total: int) -> None:
        if not self.active or (step % 5 and step != total):
            return
        width = 30
        done = int(width * step / max(total, 1))
        self.stream.write(f"\r[{'#' * done}{'.' * (width - done)}] step {step}/{total} "
                          f"({step * self.dt:.1f} s)")
        self.stream.flush()

    def close(self) -> None:
        if self.active:
            self.stream.write("\n")
            self.stream.flush()


def _fail(message: str, code: int) -> int:
    print(f"planners {NAME}: {message}", file=sys.stderr)
    return code


def run(args: argparse.Namespace) -> int:
    from planners.errors import InfeasibleSpecError
    from planners.errors import ScenarioError
    from planners.errors import SolverError
    from planners.mpc import run_mpc
    from planners.mpc_spec import MpcSpecError
    from planners.scenario import load_scenario

    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        return _fail(str(exc).splitlines()[0], 2)
    progress = _Progress(scenario.dt)
    try:
        result = run_mpc(
            scenario, horizon=args.horizon, history=args.history, rho_min=args.rho_min,
            max_time=args.max_time, obstacles=args.obstacles, plant=args.plant,
            strategy=args.strategy, warm_start=not args.no_warm_start, threads=args.threads,
            time_limit=args.time_limit, progress=progress)
    except (ScenarioError, MpcSpecError) as exc:
        progress.close()
        return _fail(str(exc).splitlines()[0], 2)
    except InfeasibleSpecError as exc:
        progress.close()
        return _fail(str(exc).splitlines()[0], 1)
    except SolverError as exc:
        progress.close()
        return _fail(str(exc).splitlines()[0], 1)
    progress.close()
    print(result.summary())
    if args.out:
        from planners.plot_mpc import plot_mpc

        try:
            plot_mpc(scenario, result, args.out)
        except (OSError, ValueError) as exc:
            return _fail(f"cannot write {args.out}: {exc}", 2)
        print(f"figure written to {args.out}")
    return 0 if result.success else 1
