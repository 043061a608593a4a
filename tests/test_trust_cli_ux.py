"""The ``planners`` and ``stljax`` commands as a user meets them: progress on stderr, Ctrl-C,
``--version``, ``python -m``, help texts and figures (issue 18, items 10, 11, 14, 15)."""

from __future__ import annotations

import io
import subprocess
import sys
from importlib.metadata import version
from types import SimpleNamespace

import numpy as np
import pytest
from helpers import double_integrator_toml
from helpers import interrupt_after
from helpers import subprocess_env
from matplotlib.figure import Figure

from planners import progress
from planners.cli.main import main as planners_main
from planners.milp.planner import build_model
from planners.mpc.loop import run_mpc
from planners.mpc.options import MpcOptions
from planners.plan import PlanStatus
from planners.plots.compare import plot_comparison
from planners.plots.mpc import plot_mpc
from planners.plots.scene import movable_label
from planners.plots.scene import place_labels
from planners.plots.scene import plot_plan
from planners.plots.scene import point_candidates
from planners.scenarios.scenario import Scenario
from planners.scenarios.scenario import load_scenario
from stljax.cli.main import main as stljax_main


class _Clock:
    """A fake monotonic clock: seconds advance only when told."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


# -- item 10: progress ------------------------------------------------------------------------

def test_plain_progress_lines_at_each_phase_first_incumbent_and_every_few_seconds():
    clock, stream = _Clock(), io.StringIO()
    monitor = progress.Monitor("planners plan", stream=stream, tty=False, clock=clock,
                               interval=5.0, grace=0.0)
    monitor.phase("MILP (308 binaries)")
    monitor.mip(incumbent=None, bound=1.1, gap=None, nodes=0)
    clock.now += 1.0
    monitor.mip(incumbent=3.21, bound=1.1, gap=0.655, nodes=3)  # the first incumbent: a line
    clock.now += 1.0
    monitor.mip(incumbent=2.5, bound=1.2, gap=0.52, nodes=9)    # 1 s later: no line
    monitor.tick()
    clock.now += 5.0
    monitor.tick()                                              # 5 s later: a line
    monitor.close()
    lines = stream.getvalue().splitlines()
    assert lines == [
        "planners plan: MILP (308 binaries) | 0.0 s",
        "planners plan: MILP (308 binaries) | incumbent 3.21 | bound 1.1 | gap 65.5 % | "
        "3 nodes | 1.0 s",
        "planners plan: MILP (308 binaries) | incumbent 2.5 | bound 1.2 | gap 52 % | 9 nodes | "
        "7.0 s",
    ]
    assert "\r" not in stream.getvalue()


def test_terminal_status_line_is_redrawn_on_one_row(monkeypatch):
    clock, stream = _Clock(), _Tty()
    monitor = progress.Monitor("planners compare", stream=stream, clock=clock, grace=0.0)
    monkeypatch.setattr(monitor, "columns", lambda: 60)
    assert monitor.tty
    monitor.phase("door-puzzle: MILP cold")
    clock.now += 2.0
    monitor.mip(incumbent=-0.5, bound=0.25, gap=3.0, nodes=120)
    clock.now += 1.0
    monitor.tick()
    monitor.close()
    text = stream.getvalue()
    assert text.startswith("\r") and text.endswith("\n") and text.count("\n") == 1
    rows = text[:-1].split("\r")[1:]
    assert len(rows) >= 3 and all(len(row) <= 59 for row in rows)  # never wraps
    assert rows[-1].startswith("planners compare: door-puzzle: MILP cold | incumbent -0.5")


def test_run_progress_ends_at_the_step_where_the_run_stopped():
    scenario = load_scenario("go-to-goal")
    calls = []
    result = run_mpc(scenario, MpcOptions(threads=1),
                     progress=lambda step, total: calls.append((step, total)))
    total = calls[0][1]
    assert result.n_steps < total  # the goal is met long before max_time
    assert calls[-1] == (result.n_steps, total)


def test_no_progress_output_in_the_first_second():
    clock, stream = _Clock(), io.StringIO()
    monitor = progress.Monitor("planners run", stream=stream, tty=False, clock=clock)
    monitor.phase("setting up the MPC")
    clock.now += 0.5
    monitor.tick()
    assert stream.getvalue() == ""  # a quick failure prints only its one-line message
    clock.now += 1.0
    monitor.tick()
    assert stream.getvalue() == "planners run: setting up the MPC | 1.5 s\n"


def test_progress_goes_to_stderr_and_the_results_to_stdout(capsys):
    code = planners_main(["plan", "door-puzzle", "--threads", "1", "--time-limit", "4"])
    captured = capsys.readouterr()
    assert code in (0, 1), captured.err
    err = captured.err.splitlines()
    assert err and all(line.startswith("planners plan: ") for line in err)
    assert any("MILP" in line for line in err)
    assert "planners plan:" not in captured.out
    assert captured.out == "" or captured.out.startswith("scenario    door-puzzle")


def test_library_calls_outside_a_command_report_nothing(capsys):
    progress.phase("nobody listens")
    progress.steps(1, 2)
    assert not progress.stop_requested() and progress.current() is None
    assert capsys.readouterr().err == ""


# -- item 11: Ctrl-C --------------------------------------------------------------------------

def test_highs_solve_stops_at_once_when_interrupted():
    model = build_model(load_scenario("go-to-goal"))
    with progress.monitoring("test", stream=io.StringIO(), handle_sigint=False) as monitor:
        monitor.interrupted.set()
        solution = model.solve(threads=1)
    assert solution.status is PlanStatus.INTERRUPTED


def _has_incumbent(line: str) -> bool:
    return "incumbent " in line and "incumbent -" not in line


@pytest.mark.slow
def test_ctrl_c_in_plan_prints_the_best_plan_writes_the_figure_and_exits_130(tmp_path):
    fig = tmp_path / "plan.png"
    done, seen = interrupt_after(
        ["plan", "go-to-goal", "--threads", "1", "--out", str(fig)], _has_incumbent)
    assert _has_incumbent(seen[-1]), "".join(seen) + done.stderr
    assert done.returncode == 130, done.stderr
    assert "Traceback" not in done.stderr and "interrupted" in done.stderr
    assert "status      interrupted (interrupted: best plan found so far)" in done.stdout
    assert "exact rho" in done.stdout and f"figure written to {fig}" in done.stdout
    assert fig.read_bytes()[:4] == b"\x89PNG"


LONG_RUN = double_integrator_toml(
    "long-run", "alw(not(X(1:2,t) in obstacle)) and ev_[600,610](X(1:2,t) in goal)")


@pytest.mark.slow
def test_ctrl_c_in_run_keeps_the_steps_done_writes_the_figure_and_exits_130(tmp_path):
    path, fig = tmp_path / "long.toml", tmp_path / "run.png"
    path.write_text(LONG_RUN)
    done, seen = interrupt_after(["run", str(path), "--max-time", "1000", "--out", str(fig)],
                                  lambda line: "MPC step" in line)
    assert done.returncode == 130, done.stderr
    assert "Traceback" not in done.stderr
    head = done.stdout.splitlines()
    assert head[0] == ("scenario long-run: interrupted (stopped by the user (Ctrl-C): the steps "
                       "done so far)")
    steps = int(head[1].split()[1])
    # the goal window is at 600-610 s (about 8 s of running): the run had not ended
    assert 0 <= steps < 6000
    assert f"figure written to {fig}" in done.stdout and fig.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_ctrl_c_in_compare_all_keeps_the_rows_done_and_exits_130(tmp_path):
    done, seen = interrupt_after(
        ["compare", "--all", "--restarts", "8", "--iterations", "50", "--threads", "1",
         "--out", str(tmp_path)], lambda line: "gradient planner" in line)
    assert done.returncode == 130, done.stderr
    assert "Traceback" not in done.stderr
    assert "interrupted: 1 of 9 scenarios compared" in done.stderr
    rows = [line for line in done.stdout.splitlines() if line.startswith("door-puzzle ")]
    assert len(rows) == 1 and "either-or" not in done.stdout
    assert (tmp_path / "door-puzzle.png").read_bytes()[:4] == b"\x89PNG"


# -- item 14: --version, python -m, help ------------------------------------------------------

@pytest.mark.parametrize("main, prog", [(planners_main, "planners"), (stljax_main, "stljax")])
def test_version_flag_prints_the_installed_distributions_version(main, prog, capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out == f"{prog} {version('stlkit')}\n"


@pytest.mark.parametrize("package", ["planners", "stljax"])
def test_python_dash_m_runs_the_program(package):
    done = subprocess.run([sys.executable, "-m", package, "--version"], capture_output=True,
                          text=True, env=subprocess_env(), timeout=120)
    assert done.returncode == 0 and done.stdout == f"{package} {version('stlkit')}\n"


def test_help_documents_the_exit_codes_and_names_the_cited_paper(capsys):
    assert planners_main(["--help"]) == 0
    text = capsys.readouterr().out
    for code in ("0 ", "1 ", "2 ", "130 "):
        assert f"\n  {code}" in text
    assert "Parameshwaran" in text and "Signal Temporal Logic Constraints" in text


def test_exit_code_130_on_a_keyboard_interrupt(monkeypatch, capsys):
    def stop(args):
        raise KeyboardInterrupt

    monkeypatch.setattr("planners.cli.commands.list.run", stop)
    assert planners_main(["list"]) == 130
    assert capsys.readouterr().err == "planners: interrupted\n"


# -- item 15: figures -------------------------------------------------------------------------

def _fake_plan(signal: np.ndarray, rho_min: float | None = 0.2) -> SimpleNamespace:
    """What the figures read from a `Plan` (no solve needed)."""
    return SimpleNamespace(signal=np.asarray(signal, float), rho_min=rho_min,
                           status=PlanStatus.OPTIMAL, exact_rho=0.2, input_l1=1.0)


def _legend_texts(ax) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


def _inside(ax, artist) -> bool:
    renderer = ax.figure.canvas.get_renderer()
    box, bb = ax.get_window_extent(renderer), artist.get_window_extent(renderer)
    return bb.x0 >= box.x0 and bb.x1 <= box.x1 and bb.y0 >= box.y0 and bb.y1 <= box.y1


def test_legend_lists_the_shaded_margin_regions():
    scenario = load_scenario("go-to-goal")
    path = np.linspace(scenario.x0, [0.65, 0.65, 0.0, 0.0], 201)
    ax = plot_plan(scenario, _fake_plan(path)).axes[0]
    texts = _legend_texts(ax)
    assert "obstacle grown by rho_min = 0.2 (kept out)" in texts
    assert "goal shrunk by rho_min = 0.2 (reached)" in texts
    assert {"obstacle", "goal", "plan", "start", "end"} <= set(texts)


def test_goal_label_is_not_under_the_goal_marker_and_every_label_is_inside_the_axes():
    scenario = load_scenario("go-to-goal")
    result = run_mpc(scenario, MpcOptions(threads=1))
    plane = plot_mpc(scenario, result).axes[0]
    renderer = plane.figure.canvas.get_renderer()
    star = next(line for line in plane.lines if line.get_label() == "goal met")
    star_px = plane.transData.transform(star.get_xydata()[0])
    region_label = next(t for t in plane.texts if t.get_text() == "goal")
    assert not region_label.get_window_extent(renderer).padded(3).contains(*star_px)
    assert [t.get_text() for t in plane.texts if not _inside(plane, t)] == []
    assert "goal met" in _legend_texts(plane)


def test_label_next_to_a_point_at_the_edge_stays_inside_the_axes():
    fig = Figure()
    ax = fig.subplots()
    ax.plot([0.0, 1.0], [0.0, 1.0])
    ax.set(xlim=(0.0, 1.0), ylim=(0.0, 1.0))
    label = movable_label(ax, "waypoint1 at 15 s", point_candidates((0.98, 0.5)), None)
    place_labels(fig)
    assert _inside(ax, label)


def test_compare_axes_have_units():
    scenario = load_scenario("narrow-passage")
    T = scenario.horizon + 1
    plan = _fake_plan(np.tile(scenario.x0, (T, 1)), rho_min=None)
    comparison = SimpleNamespace(gradient=plan, milp=plan, milp_warm=None, distance_max=0.5,
                                 objective="max-rho")
    ax = plot_comparison(scenario, comparison).axes[0]
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("x [m]", "y [m]")
    assert ax.get_title().endswith("max distance 0.5 m")


LINE = """\
name = "line"
dt = 0.5
signals = ["x", "vx"]
x0 = [0.0, 0.0]
spec = "alw(not(X(1,t) in wall)) and ev_[5,10](X(1,t) in goal)"
[system]
A = [[1.0, 0.5], [0.0, 1.0]]
B = [[0.125], [0.5]]
[bounds]
state_lower = [-5.0, -1.0]
state_upper = [5.0, 1.0]
input_lower = [-0.5]
input_upper = [0.5]
[regions]
wall = { lower = [-2.0], upper = [-1.0], role = "obstacle" }
goal = { lower = [2.0], upper = [3.0], role = "goal" }
[planner]
rho_min = 0.1
"""


def test_one_dimensional_scenario_is_drawn_over_time_with_its_regions():
    scenario = Scenario.from_toml(LINE, source="line")
    signal = np.column_stack([np.linspace(0.0, 2.5, 21), np.full(21, 0.25)])
    ax = plot_plan(scenario, _fake_plan(signal, rho_min=0.1)).axes[0]
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("time [s]", "x [m]")  # not "vx [m]"
    path = next(line for line in ax.lines if line.get_label() == "plan")
    np.testing.assert_allclose(path.get_xydata(),
                               np.column_stack([np.arange(21) * 0.5, signal[:, 0]]))
    texts = _legend_texts(ax)
    assert {"obstacle", "goal", "goal shrunk by rho_min = 0.1 (reached)"} <= set(texts)
    assert {"wall", "goal"} <= {t.get_text() for t in ax.texts}
