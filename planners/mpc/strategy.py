"""Goal windows beyond the prediction horizon: the MPC's terminal strategy.

The paper's windows lie far beyond its horizon: ``F[15,20] s`` is steps 150-200, while the
MPC predicts 20 steps. Until a window enters the horizon its rows cannot be imposed, and the
objective ``min sum |u|`` alone keeps the vehicle at rest until it is too late to arrive (from
rest, 2 s of the input bound 0.25 m/s^2 cover 0.5 m; ``strategy="none"`` misses the Go-To-Goal
window, tested). Solving the whole window open loop first and tracking that plan is not
affordable at every step (docs/choices.md).

Strategy ``"goal"`` (the default): a terminal cost toward the *active* goal (the first goal not
met yet, the paper's ``alpha(g, k)`` order). With ``c`` a target point the objective becomes

    sum_k |u_{t+k}|  +  w_term |y_{t+H} - c|_1  +  w_damp |y_{t+H} - y_{t+H-1}|_1

(soft rows with L1 slacks, so a step is never infeasible because of them). The first term is
the paper's minimum-input objective; the second pulls the end of every prediction toward
``c``, so the vehicle travels to the goal at once and waits inside it with margin; the third
makes it arrive at rest. When the window enters the horizon its own rows (the goal at some
time of the window, with margin rho_min) take over, and the goal is met at the window's first
step. The target ``c`` is the goal region's Chebyshev centre when it is in sight; when an
obstacle (a region the specification avoids) lies in the way, it is the next corner of the
shortest path around the obstacles grown by rho_min (`planners.mpc.guide`), without damping.
A straight pull alone gets trapped at an obstacle face whose far side holds the goal (the
pull's gradient along the face vanishes: seen on a corner geometry, where the vehicle crept up
the face and missed the window). The obstacle rows stay hard, so the pull never trades safety.
Both paper scenarios meet every window with it, on the double integrator and on the unicycle
(tested; the goal times are in docs/choices.md).

Strategy ``"none"``: no terminal rows, the paper's loop as printed; a goal is pursued only once
its window is inside the horizon (kept to show why a strategy is needed).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

from planners.mpc.guide import VisibilityGuide
from planners.mpc.spec import MpcSpec
from stljax.language.formula import Always
from stljax.language.formula import And
from stljax.language.formula import Eventually
from stljax.language.formula import Formula
from stljax.language.formula import Or
from stljax.language.formula import Predicate
from stljax.language.regions import Polytope

STRATEGIES = ("goal", "none")


@dataclass(frozen=True)
class TerminalStrategy:
    """Terminal targets per goal.

    Attributes:
        kind: ``"goal"`` or ``"none"``.
        channels: signal channels of the terminal rows (union over the goals).
        targets: per goal, ``(len(channels),)`` target values, NaN where that goal sets none
            (a goal without a region body has all NaN: no pull).
        guide: obstacle-avoiding guide in the plane of ``channels`` (two channels, obstacles
            given as ``not in P`` on them), or None.
    """

    kind: str
    channels: tuple[int, ...]
    targets: tuple[np.ndarray, ...]
    guide: VisibilityGuide | None = None

    def target(self, goal: int | None, signal: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Terminal target and damping flags while ``goal`` is active, from ``signal`` ``(p,)``.

        Returns None when the terminal rows are off. Around obstacles the target is the guide's
        next corner, without damping (the vehicle passes it); at the goal it is the centre,
        with damping (the vehicle arrives at rest).
        """
        if self.kind == "none" or goal is None or not self.channels:
            return None
        target = self.targets[goal]
        if np.isnan(target).all():
            return None
        damping = ~np.isnan(target)
        if self.guide is not None and damping.all():
            here = np.asarray(signal, float)[list(self.channels)]
            point, at_goal = self.guide.waypoint(here, target)
            if not at_goal:
                return point, np.zeros(len(self.channels), bool)
        return target, damping


def region_predicates(body: Formula) -> tuple[Predicate, ...]:
    """The predicates of the conjunction that ``body`` requires (through G/F), or ()."""
    node = body
    while isinstance(node, Always | Eventually):
        node = node.child
    if isinstance(node, Predicate):
        return (node,)
    if isinstance(node, And):
        found = []
        for op in node.operands:
            if isinstance(op, Predicate):
                found.append(op)
        return tuple(found)
    return ()


def region_centre(preds: tuple[Predicate, ...]) -> tuple[tuple[int, ...], np.ndarray] | None:
    """Chebyshev centre of ``{y : every predicate >= 0}`` on the channels they read.

    Returns ``(channels, centre)``, or None for an empty or unbounded set.
    """
    if not preds:
        return None
    channels = tuple(sorted({c for p in preds for c in p.channels}))
    pos = {c: i for i, c in enumerate(channels)}
    G = np.zeros((len(preds), len(channels)))
    h = np.zeros(len(preds))
    for r, pred in enumerate(preds):
        a = np.zeros(len(channels))
        for c, v in zip(pred.channels, pred.coefficients, strict=True):
            a[pos[c]] = v
        norm = np.linalg.norm(a)
        G[r], h[r] = -a / norm, -pred.bound / norm  # a.y >= b  <=>  -a/|a| . y <= -b/|a|
    cost = np.zeros(len(channels) + 1)
    cost[-1] = -1.0
    cap = 1e6
    res = linprog(cost, A_ub=np.hstack([G, np.ones((len(preds), 1))]), b_ub=h,
                  bounds=[(None, None)] * len(channels) + [(None, cap)], method="highs")
    if res.status != 0 or res.x[-1] <= 0 or res.x[-1] >= cap - 1:
        return None
    return channels, res.x[:-1]


def obstacle_polytope(body: Formula, channels: tuple[int, ...]) -> Polytope | None:
    """The polytope P of a body ``y not in P`` (NNF: a disjunction of face predicates) on
    ``channels``, or None when ``body`` is not of that form."""
    ops = body.operands if isinstance(body, Or) else (body,)
    if not all(isinstance(op, Predicate) and set(op.channels) <= set(channels) for op in ops):
        return None
    G = np.zeros((len(ops), len(channels)))
    offsets = np.zeros(len(ops))
    for r, op in enumerate(ops):  # robustness g.y - l >= 0: outside face {g.y <= l}
        for c, v in zip(op.channels, op.coefficients, strict=True):
            G[r, channels.index(c)] = v
        offsets[r] = op.bound
    try:
        polytope = Polytope.from_halfspaces(G, offsets)
        if polytope.chebyshev_radius() <= 0 or polytope.chebyshev_radius() >= 1e6 - 1:
            return None
    except ValueError:
        return None
    return polytope


def make_strategy(kind: str, spec: MpcSpec, *, rho_min: float, signal_lower: np.ndarray,
                  signal_upper: np.ndarray) -> TerminalStrategy:
    """The terminal strategy ``kind`` for the ordered goals (see the module docstring).

    Args:
        kind: one of `STRATEGIES`.
        spec: the split specification.
        rho_min: the margin (the guide keeps it from obstacles).
        signal_lower, signal_upper: ``(p,)`` bounds of each signal channel (for the guide).
    """
    if kind not in STRATEGIES:
        raise ValueError(f"strategy must be one of {STRATEGIES}, got {kind!r}")
    goals = spec.goals
    if kind == "none":
        return TerminalStrategy(kind, (), tuple(np.zeros(0) for _ in goals))
    centres = [region_centre(region_predicates(g.body)) for g in goals]
    channels = tuple(sorted({c for found in centres if found for c in found[0]}))
    targets = []
    for found in centres:
        target = np.full(len(channels), np.nan)
        if found is not None:
            for c, v in zip(found[0], found[1], strict=True):
                target[channels.index(c)] = v
        targets.append(target)
    guide = None
    if len(channels) == 2:
        obstacles = [obstacle_polytope(p.body, channels) for p in spec.invariants if p.lazy]
        obstacles = tuple(o for o in obstacles if o is not None)
        if obstacles:
            idx = list(channels)
            guide = VisibilityGuide(obstacles, rho_min, np.asarray(signal_lower)[idx],
                                    np.asarray(signal_upper)[idx])
    return TerminalStrategy(kind, channels, tuple(targets), guide)
