"""The built-in Go-To-Goal example set (``stljax verify --example``)."""

from __future__ import annotations

import numpy as np
import pytest

from stljax.language.examples import GO_TO_GOAL_SPEC
from stljax.language.examples import X0
from stljax.language.examples import go_to_goal
from stljax.language.formula import Always
from stljax.language.formula import And
from stljax.language.formula import Eventually
from stljax.verification.pipeline import verify
from stljax.verification.results import Status


@pytest.fixture(scope="module")
def example():
    return go_to_goal(300, seed=3)


def test_shape_start_and_determinism(example):
    assert example.trajectories.shape == (300, 201, 4)
    np.testing.assert_array_equal(example.trajectories[:, 0], np.broadcast_to(X0, (300, 4)))
    again = go_to_goal(300, seed=3)
    np.testing.assert_array_equal(again.trajectories, example.trajectories)
    other = go_to_goal(300, seed=4)
    assert not np.array_equal(other.trajectories, example.trajectories)
    assert np.isfinite(example.trajectories).all()
    assert np.abs(example.trajectories[:, :, 2:]).max() <= 1.0  # |v| <= 1 m/s


def test_follows_the_double_integrator_with_bounded_inputs(example):
    x = example.trajectories
    dt = example.dt
    u = (x[:, 1:, 2:] - x[:, :-1, 2:]) / dt
    assert np.abs(u).max() <= 0.25 + 1e-9
    expected = x[:, :-1, :2] + dt * x[:, :-1, 2:] + 0.5 * dt**2 * u
    np.testing.assert_allclose(x[:, 1:, :2], expected, atol=1e-12)


def test_spec_parses_to_the_paper_structure(example):
    formula = example.formula()
    assert example.spec == GO_TO_GOAL_SPEC
    assert isinstance(formula, And) and len(formula.operands) == 2
    avoid, reach = formula.operands
    assert isinstance(avoid, Always) and avoid.start == 0 and avoid.end is None
    assert isinstance(reach, Eventually) and (reach.start, reach.end) == (150, 200)


def test_some_satisfy_and_some_violate(example):
    formula = example.formula()
    result = verify(formula, example.trajectories, signals=example.signals)
    summary = result.summary()
    assert summary.invalid == 0
    assert summary.satisfied >= 30 and summary.violated >= 30
    straight = example.routes == "straight"
    assert straight.any() and (result.status[straight] == Status.VIOLATED).all()
    avoid = verify(formula.operands[0], example.trajectories[straight])
    assert (avoid.status == Status.VIOLATED).all()  # they go through the obstacle
    labels = {result.critical_label(i) for i in np.flatnonzero(result.violated)}
    assert any("[!obstacle[" in label for label in labels)
    assert any("[goal[" in label for label in labels)
    detours = ~straight
    assert (result.status[detours] == Status.SATISFIED).mean() > 0.5


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"n": 0}, "n must be a positive integer"),
    ({"n": 10, "duration": 10.0}, "duration must be >= 20 s"),
])
def test_bad_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        go_to_goal(**kwargs)
