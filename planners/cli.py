"""The ``planners`` command: one sub-command per module in `planners.commands`.

Exit codes: 0 success, 1 a result that is not a success (an infeasible specification, a failed
run), 2 bad usage or unreadable input. How sub-commands are found: `stljax.subcommands`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import planners.commands
from stljax.subcommands import build_command_parser
from stljax.subcommands import run_command


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every sub-command."""
    return build_command_parser(
        "planners", "STL planning for autonomous vehicles (MILP, MPC, gradient).",
        planners.commands)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code (0 success, 1 failed result, 2 bad usage or input)."""
    return run_command(build_parser(), argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
