"""`MpcOptions`: every invalid field is a clear error and the defaults are the paper's loop."""

from __future__ import annotations

import dataclasses

import pytest

from planners import MpcOptions


def test_defaults_are_the_previous_run_mpc_defaults():
    assert MpcOptions() == MpcOptions(
        horizon=20, history=20, rho_min=None, max_time=100.0, obstacles="lazy",
        warm_start=True, mip_start=True, plant="linear", strategy="goal",
        terminal_weight=10.0, damping_weight=10.0, big_m="tight", time_limit=5.0,
        mip_rel_gap=None, threads=None, max_lazy_iterations=25, heading0=None, verbose=False)


@pytest.mark.parametrize("field, value, match", [
    ("horizon", 0, "horizon must be an integer number of steps >= 1, got 0"),
    ("horizon", 2.0, "horizon must be an integer number of steps >= 1, got 2.0"),
    ("horizon", True, "horizon must be an integer number of steps >= 1, got True"),
    ("history", -1, "history must be an integer number of steps >= 0, got -1"),
    ("rho_min", -0.1, "rho_min must be a finite number >= 0, got -0.1"),
    ("rho_min", float("inf"), "rho_min must be a finite number >= 0, got inf"),
    ("max_time", 0, "max_time must be a positive number of seconds, got 0"),
    ("max_time", float("nan"), "max_time must be a positive number of seconds, got nan"),
    ("obstacles", "some", "obstacles must be one of lazy, full, got 'some'"),
    ("warm_start", "yes", "warm_start must be True or False, got 'yes'"),
    ("mip_start", 1, "mip_start must be True or False, got 1"),
    ("plant", "car", "plant must be one of linear, unicycle, got 'car'"),
    ("strategy", "plan", "strategy must be one of goal, none, got 'plan'"),
    ("terminal_weight", -1.0, "terminal_weight must be a finite number >= 0, got -1.0"),
    ("damping_weight", float("nan"), "damping_weight must be a finite number >= 0, got nan"),
    ("big_m", 0.0, "big_m must be 'tight' or a positive number, got 0.0"),
    ("big_m", "loose", "big_m must be 'tight' or a positive number, got 'loose'"),
    ("time_limit", 0, "time_limit must be a positive number of seconds, got 0"),
    ("time_limit", float("nan"), "time_limit must be a positive number of seconds, got nan"),
    ("mip_rel_gap", 1.0, "mip_rel_gap must be at least 0 and below 1, got 1.0"),
    ("mip_rel_gap", -1e-3, "mip_rel_gap must be at least 0 and below 1, got -0.001"),
    ("threads", 0, "threads must be a positive integer, got 0"),
    ("max_lazy_iterations", 0, "max_lazy_iterations must be a positive integer, got 0"),
    ("heading0", float("nan"), "heading0 must be a finite angle in radians, got nan"),
    ("verbose", None, "verbose must be True or False, got None"),
])
def test_every_invalid_field_is_a_clear_error(field, value, match):
    with pytest.raises(ValueError, match=match):
        MpcOptions(**{field: value})


def test_options_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        MpcOptions().horizon = 10  # type: ignore[misc]


def test_valid_values_pass():
    MpcOptions(horizon=1, history=0, rho_min=0.0, max_time=0.1, obstacles="full",
               plant="unicycle", strategy="none", terminal_weight=0.0, big_m=1e3,
               time_limit=float("inf"), mip_rel_gap=0.0, threads=2, heading0=-1.5)
