"""The ``stljax`` command: one sub-command per module in `stljax.commands`.

Each module there defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``
and keeps its heavy imports (JAX) inside ``run`` so that ``stljax --help`` stays fast. Adding a
sub-command is adding a module.

Exit codes: 0 success (``verify``: every trajectory satisfies the specification), 1 a result that
is not a success (``verify``: some trajectory is violated, on the boundary or invalid), 2 bad
usage or unreadable input (a one-line message on stderr, no traceback).
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence
from types import ModuleType

import stljax.commands


def _command_modules() -> list[ModuleType]:
    names = sorted(m.name for m in pkgutil.iter_modules(stljax.commands.__path__))
    return [importlib.import_module(f"stljax.commands.{name}") for name in names
            if not name.startswith("_")]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every sub-command."""
    parser = argparse.ArgumentParser(
        prog="stljax", description="Signal Temporal Logic verification of trajectories."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in _command_modules():
        cmd = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(cmd)
        cmd.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code (0 success, 1 failed result, 2 bad usage or input)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2, message printed)
        return 0 if exc.code in (0, None) else 2
    if getattr(args, "_run", None) is None:
        parser.print_help(sys.stderr)
        return 2
    return int(args._run(args))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
