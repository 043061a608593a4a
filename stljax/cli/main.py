"""The ``stljax`` command: one sub-command per module in `stljax.cli.commands`.

Exit codes: 0 success (``verify``: every trajectory satisfies the specification; ``monitor``:
every verdict), 1 a result that is not a success (some trajectory or verdict is violated, on the
boundary or invalid), 2 bad usage or unreadable input (a one-line message on stderr, no
traceback), 130 interrupted by Ctrl-C, 141 (``monitor``) standard output closed by its reader.
How sub-commands are found: `stljax.cli.subcommands`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import stljax.cli.commands
from stljax.cli.subcommands import build_command_parser
from stljax.cli.subcommands import run_command

#: The distribution that installs both programs.
DISTRIBUTION = "stlkit"


def version_text(prog: str) -> str:
    """``"PROG VERSION"`` from the installed distribution's metadata (``--version``)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version

    try:
        number = version(DISTRIBUTION)
    except PackageNotFoundError:
        number = f"unknown ({DISTRIBUTION} is not installed)"
    return f"{prog} {number}"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every sub-command."""
    parser = build_command_parser(
        "stljax", "Signal Temporal Logic verification of trajectories.", stljax.cli.commands)
    parser.add_argument("--version", action="version", version=version_text("stljax"))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code (0 success, 1 failed result, 2 bad usage or input,
    130 interrupted)."""
    try:
        return run_command(build_parser(), argv)
    except KeyboardInterrupt:
        print("stljax: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
