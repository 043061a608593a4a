"""``planners linear-vs-nonlinear``: the paper's linear-vs-nonlinear model comparison."""

from __future__ import annotations

import argparse
import sys

NAME = "linear-vs-nonlinear"
HELP = (
    "Track a 6-waypoint reference with a linear MPC (a double integrator driving the unicycle "
    "through the paper's feedback linearisation, eq. 4) and a nonlinear MPC (the unicycle); "
    "report path deviations and controller times; with --out, a figure of the paths and their "
    "deviations over time (the paper's Fig. 1)."
)


def _waypoints(text: str) -> tuple[tuple[float, float], ...]:
    try:
        points = tuple(tuple(float(c) for c in pair.split(",")) for pair in text.split(";"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"waypoints must read 'x,y;x,y;...', got {text!r}"
        ) from None
    if any(len(p) != 2 for p in points):
        raise argparse.ArgumentTypeError(f"each waypoint needs exactly 2 coordinates: {text!r}")
    return points


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", metavar="FIG", help="write the figure here (.png, .pdf, ...)")
    parser.add_argument("--horizon", type=int, default=20, help="MPC horizon H in steps (20)")
    parser.add_argument("--speed", type=float, default=0.2,
                        help="reference speed along the path in m/s (0.2)")
    parser.add_argument("--input-weight", type=float, default=0.01,
                        help="weight lambda of the input term of the cost (0.01)")
    parser.add_argument("--turn-rate-bound", type=float, default=2.0,
                        help="|omega| limit of the unicycle in rad/s (2)")
    parser.add_argument("--waypoints", type=_waypoints, default=None, metavar="X,Y;X,Y;...",
                        help="waypoints inside the +-1 m box (default: the built-in six); write "
                             "--waypoints=-0.5,... when the first coordinate is negative")


def run(args: argparse.Namespace) -> int:
    from planners.models.dynamics import ModelError
    from planners.tracking.controllers import TrackingError
    from planners.tracking.study import DEFAULT_WAYPOINTS
    from planners.tracking.study import TrackingSetup
    from planners.tracking.study import compare_linear_nonlinear

    try:
        setup = TrackingSetup(
            waypoints=DEFAULT_WAYPOINTS if args.waypoints is None else args.waypoints,
            horizon=args.horizon,
            speed=args.speed,
            input_weight=args.input_weight,
            turn_rate_bound=args.turn_rate_bound,
        )
    except ModelError as exc:
        print(f"planners {NAME}: {exc}", file=sys.stderr)
        return 2
    from planners.progress import monitoring

    failure = None
    # Ctrl-C: KeyboardInterrupt at once (exit 130, `planners.cli.main`): nothing worth keeping
    with monitoring(f"planners {NAME}", handle_sigint=False):
        try:
            result = compare_linear_nonlinear(setup)
        except TrackingError as exc:
            failure = exc
    if failure is not None:
        print(f"planners {NAME}: {failure}", file=sys.stderr)
        return 1
    print(result.summary())
    if args.out:
        from planners.plots.tracking import plot_linear_vs_nonlinear

        try:
            plot_linear_vs_nonlinear(result, args.out)
        except (OSError, ValueError) as exc:
            print(f"planners {NAME}: cannot write {args.out}: {exc}", file=sys.stderr)
            return 2
        print(f"figure written to {args.out}")
    return 0
