"""The shared sub-command machinery of the ``stljax`` and ``planners`` commands."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

import planners.cli.commands
import stljax.cli.commands
from planners.cli.main import main as planners_main
from stljax.cli.main import main as stljax_main
from stljax.cli.subcommands import command_modules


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
    names = {m.NAME for m in command_modules(planners.cli.commands)}
    assert {"list", "plan", "run", "compare", "linear-vs-nonlinear"} <= names
    assert {m.NAME for m in command_modules(stljax.cli.commands)} == {"monitor", "verify"}


def test_the_programs_keep_jax_kernels_in_a_cache(tmp_path):
    # in a subprocess: the setting is global to JAX (the test session keeps it off)
    code = (
        "import sys, jax\n"
        "from stljax.cli.subcommands import use_jax_cache\n"
        "path = use_jax_cache()\n"
        "print(path, jax.config.jax_compilation_cache_dir,"
        " jax.config.jax_persistent_cache_min_compile_time_secs)\n"
    )
    target = tmp_path / "jax-cache"
    env = dict(os.environ, STLKIT_JAX_CACHE_DIR=str(target))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == [str(target), str(target), "0.5"] and target.is_dir()


def test_the_jax_cache_can_be_off_or_unwritable(tmp_path, monkeypatch):
    from stljax.cli.subcommands import use_jax_cache

    monkeypatch.setenv("STLKIT_JAX_CACHE_DIR", "off")
    assert use_jax_cache() is None
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv("STLKIT_JAX_CACHE_DIR", str(blocker / "cache"))  # under a file
    assert use_jax_cache() is None
