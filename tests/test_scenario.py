"""Scenarios: the built-ins, TOML validation with clear errors, and the planners CLI."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from planners.cli.main import main
from planners.errors import ScenarioError
from planners.scenarios.scenario import PlannerOptions
from planners.scenarios.scenario import Scenario
from planners.scenarios.scenario import builtin_scenarios
from planners.scenarios.scenario import load_scenario
from stljax.language.horizon import horizon

BUILTINS = ("door-puzzle", "either-or", "go-to-goal", "multi-target", "multi-waypoint",
            "narrow-passage", "random-multitarget", "reach-avoid", "stepping-stones")

MINIMAL = """
system = "double-integrator-2d"
dt = 0.1
x0 = [0.0, 0.0, 0.0, 0.0]
spec = "F[0,1] (x, y) in goal"

[bounds]
state_lower = [-1, -1, -1, -1]
state_upper = [1, 1, 1, 1]
input_lower = [-1, -1]
input_upper = [1, 1]

[regions]
goal = { lower = [0.0, 0.0], upper = [0.5, 0.5] }
"""


def test_builtin_names():
    assert builtin_scenarios() == BUILTINS


@pytest.mark.parametrize("name", BUILTINS)
def test_builtins_load_and_are_consistent(name):
    sc = load_scenario(name)
    assert sc.name == name and sc.description
    assert np.all(sc.x0 >= sc.state_lower) and np.all(sc.x0 <= sc.state_upper)
    assert sc.horizon >= horizon(sc.formula) >= 1
    assert sc.signals[:2] == ("x", "y")
    for region in sc.regions.values():
        assert region.chebyshev_radius() > 0


def test_paper_scenarios_match_design():
    gtg = load_scenario("go-to-goal")
    np.testing.assert_array_equal(gtg.x0, [-0.6, -0.4, 0.0, 0.0])
    assert gtg.dt == 0.1 and gtg.horizon == 200
    assert gtg.options.rho_min == 0.2 and gtg.options.objective == "min-input"
    np.testing.assert_array_equal(gtg.input_upper, [0.25, 0.25])
    np.testing.assert_array_equal(gtg.state_upper, [1.0, 1.0, 1.0, 1.0])
    # rho_min = 0.2 is achievable: every goal is wider than 0.4 m.
    assert gtg.regions["goal"].shrink(0.2).chebyshev_radius() > 0
    mw = load_scenario("multi-waypoint")
    np.testing.assert_array_equal(mw.x0, [0.0, -0.4, 0.0, 0.0])
    assert mw.horizon == 300
    for key in ("waypoint1", "waypoint2"):
        assert mw.regions[key].shrink(0.2).chebyshev_radius() > 0


def test_random_multitarget_uses_stlpys_draws():
    sc = load_scenario("random-multitarget")
    rng = np.random.RandomState(3)
    x, y = rng.uniform(0, 9), rng.uniform(0, 9)
    np.testing.assert_allclose(sc.regions["obstacle1"].l, [x + 2, y + 2, -x, -y])
    assert sc.constants["T"] == 25


def test_constants_override_the_horizon():
    sc = load_scenario("reach-avoid")
    assert sc.horizon == 10
    assert sc.with_constants(T=6).horizon == 6
    with pytest.raises(ScenarioError, match="no constant"):
        sc.with_constants(N=3)


def test_with_options():
    sc = load_scenario("go-to-goal").with_options(rho_min=0.1, time_limit=5.0)
    assert sc.options.rho_min == 0.1 and sc.options.time_limit == 5.0
    with pytest.raises(ScenarioError, match="unknown planner options"):
        sc.with_options(speed=3)


def test_minimal_toml_and_file(tmp_path):
    sc = Scenario.from_toml(MINIMAL, source="mini.toml")
    assert sc.name == "mini" and sc.horizon == 10
    path = tmp_path / "custom.toml"
    path.write_text(MINIMAL)
    assert load_scenario(path).name == "custom"


def test_matrix_system_and_vertices_regions():
    text = MINIMAL.replace('system = "double-integrator-2d"\n', "").replace(
        "[bounds]", 'signals = ["p", "v"]\n[bounds]'
    ).replace("[-1, -1, -1, -1]", "[-1, -1]").replace("[1, 1, 1, 1]", "[1, 1]").replace(
        "[-1, -1]\ninput_upper = [1, 1]", "[-1]\ninput_upper = [1]").replace(
        "x0 = [0.0, 0.0, 0.0, 0.0]", "x0 = [0.0, 0.0]").replace(
        '(x, y) in goal', 'p in lane').replace(
        "goal = { lower = [0.0, 0.0], upper = [0.5, 0.5] }",
        "lane = { lower = [0.2], upper = [0.5] }")
    text += '\n[system]\nA = [[1.0, 0.1], [0.0, 1.0]]\nB = [[0.005], [0.1]]\n'
    sc = Scenario.from_toml(text)
    assert sc.system.n_states == 2 and sc.signals == ("p", "v")
    tri = MINIMAL.replace("goal = { lower = [0.0, 0.0], upper = [0.5, 0.5] }",
                          "goal = { xs = [0.0, 0.5, 0.0], ys = [0.0, 0.0, 0.5] }")
    assert Scenario.from_toml(tri).regions["goal"].n_faces == 3


BAD = [
    ("unknown top key", "colour = 'red'\n" + MINIMAL, r"unknown key\(s\) 'colour'"),
    ("missing x0", MINIMAL.replace("x0 = [0.0, 0.0, 0.0, 0.0]\n", ""),
     "missing required field 'x0'"),
    ("wrong x0 shape", MINIMAL.replace("x0 = [0.0, 0.0, 0.0, 0.0]", "x0 = [0.0, 0.0]"),
     "x0 must have 4 entries"),
    ("x0 outside bounds", MINIMAL.replace("x0 = [0.0, 0.0, 0.0, 0.0]", "x0 = [2.0, 0.0, 0.0, 0.0]"),
     r"x0\[0\] = 2.0 is outside the state bounds \[-1.0, 1.0\]"),
    ("unknown region", MINIMAL.replace("in goal", "in target"), "unknown region 'target'"),
    ("degenerate box", MINIMAL.replace("upper = [0.5, 0.5]", "upper = [0.0, 0.5]"),
     "empty or flat"),
    ("box and vertices", MINIMAL.replace("upper = [0.5, 0.5] }", "upper = [0.5, 0.5], xs = [1] }"),
     "either lower/upper"),
    ("unknown region key", MINIMAL.replace("upper = [0.5, 0.5] }", "upper = [0.5, 0.5], r = 1 }"),
     r"unknown key\(s\) 'r'"),
    ("unknown system", MINIMAL.replace("double-integrator-2d", "bicycle"),
     "unknown system 'bicycle'"),
    ("bad dt", MINIMAL.replace("dt = 0.1", "dt = -1"), "dt must be a positive number"),
    ("bad objective", MINIMAL + '\n[planner]\nobjective = "fast"\n', "objective must be one of"),
    ("bad planner key", MINIMAL + '\n[planner]\nspeed = 1\n', r"unknown key\(s\) 'speed'"),
    ("negative rho_min", MINIMAL + '\n[planner]\nrho_min = -0.1\n', "rho_min must be"),
    ("bad big_m", MINIMAL + '\n[planner]\nbig_m = "huge"\n', "big_m must be 'tight'"),
    ("not toml", MINIMAL + "\n[[[", "not valid TOML"),
    ("spec syntax", MINIMAL.replace("F[0,1] (x, y) in goal", "F[0,1] (x, y) inn goal"),
     "spec:"),
    ("interval not multiple of dt", MINIMAL.replace("F[0,1]", "F[0,0.15]"), "spec:"),
    ("signals mismatch", MINIMAL.replace('spec =', 'signals = ["x", "y"]\nspec ='),
     "2 signal names"),
    ("bounds inverted", MINIMAL.replace("input_lower = [-1, -1]", "input_lower = [2, -1]"),
     r"input_lower\[0\] = 2.0 > input_upper\[0\] = 1.0"),
    ("unknown generator", MINIMAL.replace('spec = "F[0,1] (x, y) in goal"\n', "").split(
        "[regions]")[0] + '[generate]\nkind = "maze"\n', "unknown kind 'maze'"),
]


@pytest.mark.parametrize(("name", "text", "message"), BAD, ids=[b[0] for b in BAD])
def test_invalid_scenarios_are_clear(name, text, message):
    with pytest.raises(ScenarioError, match=message) as info:
        Scenario.from_toml(text, source="bad.toml")
    assert "bad.toml" in str(info.value)


def test_unknown_scenario_name():
    with pytest.raises(ScenarioError, match="unknown scenario 'nowhere'"):
        load_scenario("nowhere")


def test_scenario_in_code_validates():
    sc = load_scenario("reach-avoid")
    with pytest.raises(ScenarioError, match="x0 must have 4 entries"):
        dataclasses.replace(sc, x0=[1.0])
    with pytest.raises(ScenarioError, match="objective must be one of"):
        PlannerOptions(objective="min")


# ---------------------------------------------------------------------------------------------
# CLI


def test_cli_list(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in BUILTINS:
        assert name in out


def test_cli_plan_writes_a_figure(tmp_path, capsys):
    fig = tmp_path / "plan.png"
    assert main(["plan", "reach-avoid", "--out", str(fig)]) == 0
    out = capsys.readouterr().out
    for label in ("status", "exact rho", "solver rho", "model", "solve time", "build time"):
        assert label in out
    assert fig.stat().st_size > 1000


def test_cli_plan_bad_input_exit_2(capsys):
    assert main(["plan", "nowhere"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown scenario" in err and "Traceback" not in err


def test_cli_plan_bad_option_exit_2(capsys):
    assert main(["plan", "reach-avoid", "--big-m", "huge"]) == 2
    assert "--big-m" in capsys.readouterr().err


def test_cli_plan_infeasible_exit_1(capsys):
    assert main(["plan", "go-to-goal", "--rho-min", "0.3"]) == 1
    err = capsys.readouterr().err
    assert "Chebyshev radius" in err and err.count("\n") == 1


def test_cli_plan_file_with_options(tmp_path, capsys):
    path = tmp_path / "mini.toml"
    path.write_text(MINIMAL)
    assert main(["plan", str(path), "--objective", "max-rho", "--encoding", "standard"]) == 0
    assert "max-rho" in capsys.readouterr().out
