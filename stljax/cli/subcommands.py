"""Command-line programs made of sub-commands, one module each (``stljax``, ``planners``).

A command package holds one module per sub-command defining ``NAME``, ``HELP``,
``add_arguments(parser)`` and ``run(args) -> int``; modules whose name starts with ``_`` are
skipped. Modules keep their heavy imports (JAX, HiGHS) inside ``run`` so that ``--help`` stays
fast. Adding a sub-command is adding a module.

Exit codes: whatever ``run`` returns (0 success, 1 a result that is not a success), 2 for bad
usage (argparse's message on stderr) or no sub-command (the help on stderr).

The programs keep JAX's compiled kernels between runs (`use_jax_cache`), so that a later run
does not compile the gradient planner again (docs/performance.md).
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

#: Environment variable: the directory of JAX's persistent compilation cache used by the
#: command-line programs (default ``$XDG_CACHE_HOME/stlkit/jax`` or ``~/.cache/stlkit/jax``);
#: ``off`` disables it. Library calls leave JAX's configuration alone.
JAX_CACHE_ENV = "STLKIT_JAX_CACHE_DIR"
#: Compilations shorter than this (seconds) are not written to the cache.
JAX_CACHE_MIN_SECONDS = 0.5


def command_modules(package: ModuleType) -> list[ModuleType]:
    """The sub-command modules of ``package``, sorted by module name."""
    names = sorted(m.name for m in pkgutil.iter_modules(package.__path__))
    return [importlib.import_module(f"{package.__name__}.{name}") for name in names
            if not name.startswith("_")]


def build_command_parser(prog: str, description: str,
                         package: ModuleType) -> argparse.ArgumentParser:
    """An argument parser with one sub-parser per module of ``package``."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in command_modules(package):
        cmd = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(cmd)
        cmd.set_defaults(_run=module.run)
    return parser


def run_command(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> int:
    """Parse ``argv`` and run the chosen sub-command; returns the exit code."""
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2, message printed)
        return 0 if exc.code in (0, None) else 2
    if getattr(args, "_run", None) is None:
        parser.print_help(sys.stderr)
        return 2
    use_jax_cache()
    return int(args._run(args))


def use_jax_cache() -> Path | None:
    """Point JAX's persistent compilation cache at `JAX_CACHE_ENV`'s directory (created);
    returns it, or None when the cache is off or the directory cannot be written (then JAX
    compiles as usual)."""
    value = os.environ.get(JAX_CACHE_ENV, "")
    if value.lower() == "off":
        return None
    if value:
        path = Path(value)
    else:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"),
                                                                ".cache")
        path = Path(base) / "stlkit" / "jax"
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    if not os.access(path, os.W_OK):
        return None
    import jax  # already imported by the packages

    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", JAX_CACHE_MIN_SECONDS)
    return path
