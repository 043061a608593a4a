"""The ``planners`` command: one sub-command per module in `planners.cli.commands`.

Exit codes (`EXIT_CODES`, also in ``planners --help``): 0 the result meets its requirement,
1 it does not (a plan or run that misses the specification, an infeasible specification, a
failed cross-check, a solver failure), 2 bad usage or unreadable input (one line on stderr),
130 interrupted by Ctrl-C (the best result so far is printed, `planners.progress`). How
sub-commands are found: `stljax.cli.subcommands`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import planners.cli.commands
from stljax.cli.main import version_text
from stljax.cli.subcommands import build_command_parser
from stljax.cli.subcommands import run_command

#: The paper whose equations and figures the sub-commands' help texts cite.
PAPER_NOTE = """\
"the paper" ("eq. 4", "Fig. 2") in the sub-commands' help is
A. Parameshwaran and Y. Wang, "Safety Verification and Navigation for
Autonomous Vehicles based on Signal Temporal Logic Constraints", SAE 2022."""

EXIT_CODES = """\
exit codes:
  0    the result meets its requirement (plan, run: the specification is met with
       robustness >= rho_min; compare: every cross-check passed)
  1    it does not: the specification is not met or cannot be, a run failed, a
       cross-check failed, or the solver failed
  2    bad usage or unreadable input (one line on stderr, nothing written)
  130  interrupted by Ctrl-C: the best result so far is printed (status
       "interrupted") and the requested figure written"""


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every sub-command."""
    parser = build_command_parser(
        "planners", "STL planning for autonomous vehicles (MILP, MPC, gradient).",
        planners.cli.commands)
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = f"{EXIT_CODES}\n\n{PAPER_NOTE}"
    parser.add_argument("--version", action="version", version=version_text("planners"))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code (see the module docstring)."""
    try:
        return run_command(build_parser(), argv)
    except KeyboardInterrupt:  # a second Ctrl-C, or one where nothing can be kept
        print("planners: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
