"""``planners run`` and the MPC figures."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import double_integrator_toml

from planners.cli.main import main
from planners.mpc.loop import run_mpc
from planners.mpc.options import MpcOptions
from planners.plots.mpc import plot_mpc
from planners.scenarios.scenario import Scenario

IMPOSSIBLE = double_integrator_toml(
    "impossible-window", "alw(not(X(1:2,t) in obstacle)) and ev_[1,2](X(1:2,t) in goal)")


def test_run_go_to_goal_prints_summary_and_writes_figure(tmp_path, capsys):
    out = tmp_path / "fig.png"
    code = main(["run", "go-to-goal", "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "go-to-goal: success" in captured.out
    assert "solver time (HiGHS): total" in captured.out and "python time" in captured.out
    assert "goal" in captured.out and f"figure written to {out}" in captured.out
    assert out.stat().st_size > 10_000 and out.read_bytes()[:4] == b"\x89PNG"
    # stderr is not a terminal here: plain progress lines only, none on stdout
    assert all(line.startswith("planners run: ") for line in captured.err.splitlines())
    assert "planners run: " not in captured.out


def test_run_failed_scenario_exits_1(tmp_path, capsys):
    path = tmp_path / "impossible.toml"
    path.write_text(IMPOSSIBLE)
    code = main(["run", str(path)])
    captured = capsys.readouterr()
    assert code == 1
    assert "impossible-window: failed" in captured.out
    assert "failure at step 0" in captured.out


@pytest.mark.parametrize("argv, message", [
    (["run", "no-such-scenario"], "unknown scenario 'no-such-scenario'"),
    (["run", "go-to-goal", "--horizon", "0"], "horizon must be an integer"),
    (["run", "go-to-goal", "--max-time", "5"], "after the end of the run"),
])
def test_bad_input_exits_2_with_one_line(argv, message, capsys):
    code = main(argv)
    captured = capsys.readouterr()
    assert code == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("planners run: ") and message in lines[0]


def test_bad_usage_exits_2(capsys):
    assert main(["run", "go-to-goal", "--obstacles", "sometimes"]) == 2
    assert "--obstacles" in capsys.readouterr().err


def test_plot_mpc_draws_plane_robustness_and_times():
    scenario = Scenario.from_toml(IMPOSSIBLE, source="impossible")
    result = run_mpc(scenario, MpcOptions(threads=1, max_time=2.0))
    figure = plot_mpc(scenario, result)
    plane, rho_ax, time_ax = figure.axes
    assert plane.get_xlabel() == "x [m]" and rho_ax.get_ylabel() == "exact robustness [m]"
    # The path, the vehicle drawn along it, and the rho_min margin boxes.
    xy = plane.lines[0].get_xydata()
    np.testing.assert_allclose(xy, result.signal[:, :2])
    assert len(plane.patches) >= 4
    assert len(rho_ax.lines) >= len(result.subspecs) + 1
    assert "failed" in figure._suptitle.get_text()
