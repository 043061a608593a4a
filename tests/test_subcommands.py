"""The shared sub-command machinery of the ``stljax`` and ``planners`` commands."""

from __future__ import annotations

import pytest

import planners.commands
import stljax.commands
from planners.cli import main as planners_main
from stljax.cli import main as stljax_main
from stljax.subcommands import command_modules


@pytest.mark.parametrize("main", [planners_main, stljax_main])
def test_no_command_prints_help_and_exits_2(main, capsys):
    assert main([]) == 2
    assert "COMMAND" in capsys.readouterr().err


@pytest.mark.parametrize("main", [planners_main, stljax_main])
def test_help_exits_0(main, capsys):
    assert main(["--help"]) == 0
    assert "usage:" in capsys.readouterr().out


@pytest.mark.parametrize("main", [planners_main, stljax_main])
def test_unknown_command_exits_2(main, capsys):
    assert main(["no-such-command"]) == 2
    assert "invalid choice" in capsys.readouterr().err


def test_every_module_is_a_command():
    names = {m.NAME for m in command_modules(planners.commands)}
    assert {"list", "plan", "run", "compare", "linear-vs-nonlinear"} <= names
    assert {m.NAME for m in command_modules(stljax.commands)} == {"verify"}
