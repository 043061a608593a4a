"""How the receding-horizon MPC reads a specification: invariants and ordered goals.

The specification ``phi`` is evaluated at time 0 on the whole closed-loop run. The MPC splits
its negation normal form at the root conjunction into *parts* that it can impose step by step
on a window of absolute times ``t - h .. t + H``:

* ``G[a,b] psi`` (``b = None``: the paper's unbounded ``alw``) becomes one *invariant* per
  conjunct of ``psi``: ``psi_j`` must hold (with the margin ``rho_min``) at every absolute time
  ``tau`` in ``[a, b]``. Splitting ``G (psi_1 & psi_2)`` into ``G psi_1 & G psi_2`` changes
  nothing in the semantics and lets each obstacle be switched on separately (lazy mode).
  An invariant that needs binaries (a disjunction, e.g. ``x not in P``) is an *obstacle*-like
  part: the lazy mode leaves it out until the prediction violates it.
* ``F[a,b] psi`` becomes a *goal*: ``psi`` must hold at some absolute time in ``[a, b]``
  (``b = None``: up to the run's end). Goals are visited in the order of their windows (the
  paper's ``alpha(g, k)`` selection): only the first goal not yet met has live rows, and a goal
  is discarded once the executed trajectory meets it (the paper's parser rule).
* Any other conjunct (a predicate, an until, a disjunction...) must hold at time 0 only; it is
  imposed as an invariant with the window ``[0, 0]``, which needs its horizon to fit in the
  prediction horizon ``H``.

>>> from stljax.language.parser import parse
>>> from stljax.language.regions import Polytope
>>> regions = {"obs": Polytope.from_box([-0.2, -0.2], [0.2, 0.2], name="obs"),
...            "goal": Polytope.from_box([0.5, 0.5], [0.9, 0.9], name="goal")}
>>> phi = parse("alw(not((x, y) in obs)) & F[15,20]((x, y) in goal)",
...             signals=["x", "y", "vx", "vy"], regions=regions)
>>> spec = split_spec(phi, signals=("x", "y", "vx", "vy"), max_steps=1000, horizon=20)
>>> [p.name for p in spec.invariants], [g.name for g in spec.goals]
(['obs'], ['goal'])
"""

from __future__ import annotations

from dataclasses import dataclass

from planners.milp.diagnosis import check_encodable
from planners.milp.diagnosis import region_label
from stljax.language.formula import Always
from stljax.language.formula import And
from stljax.language.formula import Eventually
from stljax.language.formula import FalseF
from stljax.language.formula import Formula
from stljax.language.formula import Or
from stljax.language.formula import Predicate
from stljax.language.formula import Release
from stljax.language.formula import TrueF
from stljax.language.formula import Until
from stljax.language.formula import nnf
from stljax.language.formula import predicates
from stljax.language.formula import spec_context
from stljax.language.formula import steps_to_seconds_text
from stljax.language.formula import walk
from stljax.language.horizon import horizon as formula_horizon
from stljax.language.printing import to_string


class MpcSpecError(ValueError):
    """The specification has a root conjunct the receding-horizon MPC cannot impose."""


@dataclass(frozen=True)
class Part:
    """One requirement the MPC imposes at every absolute time of a window.

    Attributes:
        name: label for reports (the region name when the part is a region membership).
        body: the NNF formula that must hold at each time of ``window``.
        window: ``(first, last)`` absolute steps (``last`` is None: unbounded).
        depth: ``horizon(body)``, how many steps after a time its evaluation reads.
        lazy: True when the body needs binaries (a disjunction: an obstacle); the lazy mode
            only activates such parts where the prediction violates them.
        conjunct: index of the root conjunct it comes from.
        text: the body printed with the signal names.
    """

    name: str
    body: Formula
    window: tuple[int, int | None]
    depth: int
    lazy: bool
    conjunct: int
    text: str

    def covers(self, tau: int) -> bool:
        """Whether absolute time ``tau`` is in the window."""
        first, last = self.window
        return tau >= first and (last is None or tau <= last)


@dataclass(frozen=True)
class Goal:
    """A root-level ``F[a,b] body``: body must hold at some absolute time of the window.

    Attributes:
        name: label (the region name for ``x in goal``).
        body: NNF formula.
        window: ``(first, last)`` absolute steps, ``last`` clipped to the run's length.
        depth: ``horizon(body)``.
        conjunct: index of the root conjunct.
        text: the root conjunct printed with the signal names.
    """

    name: str
    body: Formula
    window: tuple[int, int]
    depth: int
    conjunct: int
    text: str


@dataclass(frozen=True)
class MpcSpec:
    """A specification split for the MPC (see the module docstring).

    Attributes:
        formula: the specification as given.
        conjuncts: the root conjuncts of its negation normal form.
        invariants: the parts, in order of appearance.
        goals: the goals in visiting order (window start, then window end, then position).
    """

    formula: Formula
    conjuncts: tuple[Formula, ...]
    invariants: tuple[Part, ...]
    goals: tuple[Goal, ...]


def _label(body: Formula, fallback: str) -> str:
    preds = predicates(body)
    if preds:
        label = region_label(preds)
        if label:
            return label
    return fallback


def _needs_binaries(body: Formula) -> bool:
    return any(isinstance(node, Or | Eventually | Until | Release) for node in walk(body))


def split_spec(
    formula: Formula, *, signals: tuple[str, ...] | None = None, max_steps: int, horizon: int
) -> MpcSpec:
    """Split ``formula`` into invariants and ordered goals (see the module docstring).

    Args:
        formula: the specification (time in steps), evaluated at time 0.
        signals: channel names, for messages and labels.
        max_steps: length of the run in steps (unbounded goal windows end there).
        horizon: the prediction horizon H in steps.

    Raises:
        MpcSpecError: a goal window starts after the run's end, a body reads more steps than
            the prediction horizon can hold, the specification is constantly false, or it has
            a past-time operator (the MPC's rows are the MILP's big-M encoding).
    """
    check_encodable(formula, signals=signals, planner="the MPC", error=MpcSpecError)
    root = nnf(formula)
    conjuncts = root.operands if isinstance(root, And) else (root,)
    invariants: list[Part] = []
    goals: list[tuple[tuple[int, int, int], Goal]] = []
    for index, conjunct in enumerate(conjuncts):
        text = to_string(conjunct, signals)
        if isinstance(conjunct, TrueF):
            continue
        if isinstance(conjunct, FalseF):
            raise MpcSpecError("the specification is constantly false: nothing can satisfy it")
        if isinstance(conjunct, Eventually):
            body = conjunct.child
            last = max_steps if conjunct.end is None else min(conjunct.end, max_steps)
            if conjunct.start > max_steps:
                raise MpcSpecError(
                    f"{text}: its window starts at {_when(formula, conjunct.start)}, after the "
                    f"end of the run at {_when(formula, max_steps)}; raise max_time"
                )
            depth = formula_horizon(body)
            _check_depth(text, depth, horizon)
            goal = Goal(name=_label(body, f"goal {len(goals) + 1}"), body=body,
                        window=(conjunct.start, last), depth=depth, conjunct=index, text=text)
            goals.append(((conjunct.start, last, index), goal))
            continue
        if isinstance(conjunct, Always):
            bodies = conjunct.child.operands if isinstance(conjunct.child, And) else (
                conjunct.child,)
            window = (conjunct.start, conjunct.end)
        else:
            bodies, window = (conjunct,), (0, 0)
        for body in bodies:
            depth = formula_horizon(body)
            _check_depth(to_string(body, signals), depth, horizon)
            invariants.append(Part(
                name=_label(body, f"part {len(invariants) + 1}"), body=body, window=window,
                depth=depth, lazy=_needs_binaries(body), conjunct=index,
                text=to_string(body, signals),
            ))
    ordered = tuple(goal for _, goal in sorted(goals, key=lambda item: item[0]))
    return MpcSpec(formula=formula, conjuncts=tuple(conjuncts), invariants=tuple(invariants),
                   goals=ordered)


def _when(formula: Formula, steps: int) -> str:
    """``15 s (step 150)`` for a spec written in seconds, else ``step 150``."""
    context = spec_context(formula)
    if context is None or context.dt is None:
        return f"step {steps}"
    return f"{steps_to_seconds_text(steps, context.dt)} s (step {steps})"


def _check_depth(text: str, depth: int, horizon: int) -> None:
    if depth > horizon:
        raise MpcSpecError(
            f"{text} reads {depth} steps ahead, more than the prediction horizon H = {horizon}: "
            "the MPC imposes root conjuncts G[a,b] psi and F[a,b] psi whose psi fits in the "
            "horizon (raise H)"
        )


def is_region_body(body: Formula) -> bool:
    """True when ``body`` is a conjunction of predicates (a region membership)."""
    if isinstance(body, Predicate):
        return True
    return isinstance(body, And) and all(isinstance(op, Predicate) for op in body.operands)
