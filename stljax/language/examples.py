"""A built-in trajectory set for the paper's Go-To-Goal specification (``stljax verify --example``).

A 2-D double integrator (state ``x, y, vx, vy``; input accelerations; exact zero-order hold with
``dt = 0.1`` s) starts at the paper's ``x0 = [-0.6, -0.4, 0, 0]`` in the ``[-1, 1]^2`` m
workspace and is driven to a goal box past an obstacle box by a saturated PD controller
(``|u| <= 0.25 m/s^2``, so bang-bang while far from its target) with random gains and noisy
accelerations. Each trajectory picks one of three routes: over the obstacle, under it through a
waypoint, or straight at the goal through the obstacle. Slow gains can arrive after the goal
window, noisy ones can graze the obstacle: some trajectories satisfy the specification

    alw(not(X(1:2,t) in obstacle)) and ev_[15,20](X(1:2,t) in goal)

and some violate it. Pure NumPy, deterministic for a given seed, nothing read from files.

>>> from stljax.language.examples import go_to_goal
>>> example = go_to_goal(200, seed=1)
>>> example.trajectories.shape
(200, 201, 4)
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from dataclasses import field

import numpy as np

from stljax.language.formula import Formula
from stljax.language.regions import Polytope

__all__ = ["Example", "GO_TO_GOAL_SPEC", "go_to_goal"]

GO_TO_GOAL_SPEC = "alw(not(X(1:2,t) in obstacle)) and ev_[15,20](X(1:2,t) in goal)"
"""The paper's Go-To-Goal specification; interval bounds in seconds."""

X0 = (-0.6, -0.4, 0.0, 0.0)
DT = 0.1
U_MAX = 0.25
OBSTACLE = ((-0.25, -0.3), (0.15, 0.25))  # lower, upper corners (m)
GOAL = ((0.4, 0.3), (0.8, 0.7))
_WAYPOINTS = {  # route -> waypoint before the goal (None: straight to the goal)
    "over": (-0.45, 0.55),
    "under": (0.4, -0.55),
    "straight": None,
}


@dataclass(frozen=True, eq=False)
class Example:
    """A specification with everything needed to parse it, and trajectories to verify.

    Attributes:
        spec: specification text (interval bounds in seconds).
        regions: region name -> polytope, for the parser.
        signals: channel names.
        dt: sampling period, seconds.
        trajectories: ``(N, T, 4)`` float64 states ``x, y`` (m), ``vx, vy`` (m/s).
        routes: ``(N,)`` route of each trajectory (``over``, ``under``, ``straight``).
    """

    spec: str
    regions: Mapping[str, Polytope]
    signals: tuple[str, ...]
    dt: float
    trajectories: np.ndarray
    routes: np.ndarray = field(repr=False)

    def formula(self) -> Formula:
        """The parsed specification (time in steps)."""
        from stljax.language.parser import parse

        return parse(self.spec, signals=self.signals, regions=dict(self.regions), dt=self.dt)


def go_to_goal(n: int = 1000, *, seed: int = 0, duration: float = 20.0) -> Example:
    """Simulate ``n`` Go-To-Goal runs of ``duration`` seconds (``duration / dt + 1`` samples).

    Args:
        n: number of trajectories (>= 1).
        seed: seed of the NumPy generator; equal seeds give equal trajectories.
        duration: simulated time in seconds (>= 20 so the goal window [15, 20] s fits).

    Returns:
        An `Example` for `GO_TO_GOAL_SPEC`.
    """
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        shown = n.item() if isinstance(n, np.generic) else n  # no NumPy repr
        raise ValueError(f"n must be a positive integer, got {shown!r}")
    if not duration >= 20.0:
        raise ValueError(
            f"duration must be >= 20 s (the goal window ends at 20 s), got {float(duration)}"
        )
    rng = np.random.default_rng(seed)
    steps = int(round(duration / DT))
    names = np.array(list(_WAYPOINTS))
    routes = names[rng.choice(len(names), size=n, p=[0.45, 0.35, 0.2])]
    goal_centre = np.mean(GOAL, axis=0)
    final = goal_centre + rng.uniform(-0.12, 0.12, size=(n, 2))
    waypoint = np.array(
        [_WAYPOINTS[r] if _WAYPOINTS[r] is not None else (np.nan, np.nan) for r in routes]
    )
    waypoint = waypoint + rng.normal(scale=0.06, size=(n, 2))
    kp = rng.uniform(0.02, 0.5, size=n)[:, None]
    kd = 2.0 * rng.uniform(0.6, 1.2, size=n)[:, None] * np.sqrt(kp)
    noise = rng.uniform(0.0, 0.08, size=n)[:, None]
    # Exact zero-order hold of the double integrator.
    a = np.array([[1, 0, DT, 0], [0, 1, 0, DT], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)
    b = np.array([[DT**2 / 2, 0], [0, DT**2 / 2], [DT, 0], [0, DT]])
    states = np.empty((n, steps + 1, 4))
    states[:, 0] = X0
    heading_goal = np.isnan(waypoint[:, 0])
    for k in range(steps):  # simulation only: a loop over time is fine here
        x = states[:, k]
        heading_goal |= np.linalg.norm(x[:, :2] - np.where(
            heading_goal[:, None], final, waypoint), axis=1) < 0.15
        target = np.where(heading_goal[:, None], final, waypoint)
        u = kp * (target - x[:, :2]) - kd * x[:, 2:] + noise * rng.normal(size=(n, 2))
        u = np.clip(u, -U_MAX, U_MAX)
        states[:, k + 1] = x @ a.T + u @ b.T
    regions = {
        "obstacle": Polytope.from_box(*OBSTACLE, name="obstacle"),
        "goal": Polytope.from_box(*GOAL, name="goal"),
    }
    return Example(
        spec=GO_TO_GOAL_SPEC,
        regions=regions,
        signals=("x", "y", "vx", "vy"),
        dt=DT,
        trajectories=states,
        routes=routes,
    )
