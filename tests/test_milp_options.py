"""`MilpOptions`: every invalid field is a clear error, the defaults are the planner's, and
`plan_milp` / `build_model` take nothing else (the problem is the scenario's options)."""

from __future__ import annotations

import dataclasses

import pytest

from planners import LazyOptions
from planners import MilpOptions
from planners.milp.planner import build_model
from planners.milp.planner import plan_milp
from planners.scenarios.scenario import load_scenario


def test_defaults_are_the_planner_defaults():
    assert MilpOptions() == MilpOptions(
        encoding="strong", reachability=True, choice_cuts=True, polish=True, diagnose=True,
        lazy=LazyOptions(), tighten=False, waiting=True, mip_abs_gap=None, verbose=False)


@pytest.mark.parametrize("field, value, match", [
    ("encoding", "stlpy", r"encoding must be one of \('strong', 'standard'\), got 'stlpy'"),
    ("reachability", 1, "reachability must be True or False, got 1"),
    ("choice_cuts", "auto", "choice_cuts must be True or False, got 'auto'"),
    ("choice_cuts", None, "choice_cuts must be True or False, got None"),
    ("polish", None, "polish must be True or False, got None"),
    ("diagnose", "yes", "diagnose must be True or False, got 'yes'"),
    ("lazy", True, r"lazy must be a LazyOptions or None \(every instance encoded\), got True"),
    ("lazy", False, "lazy must be a LazyOptions or None"),
    ("tighten", 0, "tighten must be True or False, got 0"),
    ("waiting", "no", "waiting must be True or False, got 'no'"),
    ("mip_abs_gap", -1e-6, r"mip_abs_gap must be a finite number >= 0 or None, got -1e-06"),
    ("mip_abs_gap", float("nan"), "mip_abs_gap must be a finite number >= 0 or None, got nan"),
    ("mip_abs_gap", True, "mip_abs_gap must be a finite number >= 0 or None, got True"),
    ("verbose", 1.0, "verbose must be True or False, got 1.0"),
])
def test_every_invalid_field_is_a_clear_error(field, value, match):
    with pytest.raises(ValueError, match=match):
        MilpOptions(**{field: value})


def test_options_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        MilpOptions().tighten = True  # type: ignore[misc]


def test_scenario_settings_are_not_options():
    sc = load_scenario("reach-avoid")
    with pytest.raises(TypeError, match="unexpected keyword argument 'time_limit'"):
        plan_milp(sc, time_limit=1.0)  # type: ignore[call-arg]
    with pytest.raises(TypeError, match=r"options must be a MilpOptions, got dict .*"
                       r"scenario\.with_options"):
        plan_milp(sc, {"encoding": "standard"})  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="options must be a MilpOptions, got str"):
        build_model(sc, "standard")  # type: ignore[arg-type]


def test_build_model_uses_the_options_and_the_scenario():
    sc = load_scenario("reach-avoid")
    strong = build_model(sc)
    standard = build_model(sc, MilpOptions(encoding="standard"))
    assert (strong.info.encoding, standard.info.encoding) == ("strong", "standard")
    assert standard.size.n_binary > strong.size.n_binary
    assert build_model(sc, MilpOptions(reachability=False)).info.reachability is False
    assert strong.info.extra["choice_cuts"]["options"] > 0  # None: on in build_model
    assert "choice_cuts" not in build_model(sc, MilpOptions(choice_cuts=False)).info.extra
    paper = build_model(sc.with_options(big_m=1000.0))
    assert paper.info.big_m == 1000.0
    assert build_model(sc.with_options(objective="min-input")).info.objective == "min-input"
