"""Shared test helpers: random formula strategies, the tolerance policy, the slow reference.

Every kernel test compares against the slow reference written straight from the definitions
(see `reference_robustness` below) on formulas drawn from `formulas()`.
"""

from __future__ import annotations

import functools
import math
import random

import numpy as np
from hypothesis import settings
from hypothesis import strategies as st

from stljax.language.formula import Always
from stljax.language.formula import And
from stljax.language.formula import Eventually
from stljax.language.formula import FalseF
from stljax.language.formula import Formula
from stljax.language.formula import Historically
from stljax.language.formula import Implies
from stljax.language.formula import Not
from stljax.language.formula import Once
from stljax.language.formula import Or
from stljax.language.formula import Predicate
from stljax.language.formula import Release
from stljax.language.formula import Since
from stljax.language.formula import Trigger
from stljax.language.formula import TrueF
from stljax.language.formula import Until
from stljax.language.horizon import horizon

# Tolerance policy: absolute+relative, by dtype.
TOLERANCE = {np.dtype("float64"): 1e-9, np.dtype("float32"): 1e-5}


def tolerance(dtype: np.dtype | type) -> float:
    return TOLERANCE[np.dtype(dtype)]


_coefficient = st.sampled_from([1.0, -1.0, 2.0, -0.5, 0.25, 3.0])
_bound = st.floats(min_value=-2.0, max_value=2.0, allow_nan=False, width=32).map(float)


@st.composite
def predicates_strategy(draw: st.DrawFn, n_channels: int = 3) -> Predicate:
    k = draw(st.integers(min_value=1, max_value=min(2, n_channels)))
    channels = draw(
        st.lists(st.integers(0, n_channels - 1), min_size=k, max_size=k, unique=True)
    )
    coefficients = [draw(_coefficient) for _ in channels]
    return Predicate(tuple(channels), tuple(coefficients), draw(_bound))


@st.composite
def intervals(draw: st.DrawFn, max_end: int = 6, allow_unbounded: bool = True):
    start = draw(st.integers(0, max_end))
    if allow_unbounded and draw(st.integers(0, 7)) == 0:
        return start, None
    end = draw(st.integers(start, max_end))  # zero-width windows when end == start
    return start, end


def formulas(
    n_channels: int = 3,
    max_leaves: int = 12,
    max_end: int = 6,
    allow_unbounded: bool = True,
    constants: bool = True,
    past: bool = False,
) -> st.SearchStrategy[Formula]:
    """Random formulas over every operator, nesting depth >= 4 in most draws (``past``: the
    past-time operators too, mixed with the future-time ones).

    Half the draws come from `formulas_of_depth` (depth 4 or 5 by construction), half from a
    recursive strategy that also yields small formulas (and shrinks to them). While a test of
    the fused engine runs (`ACTIVE_ENGINE`), the structures come from `structure_pool` instead,
    with fresh numbers: that engine compiles code per structure, the others do not.
    """
    deep = formulas_of_depth(
        4, 5, n_channels=n_channels, max_end=max_end, allow_unbounded=allow_unbounded,
        constants=constants, max_leaves=max_leaves, past=past,
    )
    free = st.one_of(
        _recursive_formulas(n_channels, max_leaves, max_end, allow_unbounded, constants, past),
        deep,
    )
    key = (n_channels, max_leaves, max_end, allow_unbounded, constants, past)
    return _engine_aware(free, key)


#: The engine of the running test (its ``engine`` parameter, set by tests/conftest.py).
ACTIVE_ENGINE: list[str | None] = [None]

#: Engines that compile per formula structure: their random formulas share `structure_pool`.
PER_STRUCTURE_ENGINES = ("fused",)


@st.composite
def _engine_aware(draw: st.DrawFn, free: st.SearchStrategy[Formula], key: tuple) -> Formula:
    if ACTIVE_ENGINE[0] not in PER_STRUCTURE_ENGINES:
        return draw(free)
    skeleton = draw(st.sampled_from(structure_pool(*key)))
    return _renumber(draw, skeleton, key[2])


def pool_size() -> int:
    """Structures per pool: 24 in the thorough ``ci`` hypothesis profile, fewer in ``dev``."""
    return max(6, round(24 * examples_scale()))


def examples_scale() -> float:
    """The running hypothesis profile's ``max_examples`` over the default 100 (1 in ``ci``)."""
    return settings().max_examples / 100


def examples(n: int) -> int:
    """``n`` examples in the ``ci`` profile, scaled down in ``dev`` (at least 2)."""
    return max(2, round(n * examples_scale()))


@functools.cache
def structure_pool(n_channels: int, max_leaves: int, max_end: int, allow_unbounded: bool,
                   constants: bool, past: bool = False) -> tuple[Formula, ...]:
    """A fixed, seeded set of `pool_size` formula structures over every operator: the flat
    ones the fused engine compiles to one kernel (each temporal operator over pointwise
    operands) and deep ones (depth 1-5) for its interpreter."""
    rng = random.Random(20261222 + past)
    pool: list[Formula] = []
    size = pool_size()
    while len(pool) < size:
        d = (0, 1, 2, 3, 4, 5)[len(pool) % 6]
        budget = [max_leaves]
        formula = _seeded_formula(rng, max(d, 1), n_channels, max_end, allow_unbounded,
                                  constants, budget, flat=d == 0, past=past)
        if formula not in pool:
            pool.append(formula)
    return tuple(pool)


def _seeded_formula(rng: random.Random, depth: int, n_channels: int, max_end: int,
                    allow_unbounded: bool, constants: bool, budget: list[int], *,
                    flat: bool = False, past: bool = False) -> Formula:
    """A formula of nesting depth ``depth`` (``flat``: temporal operators over pointwise
    operands only) from ``rng``."""
    def leaf() -> Formula:
        budget[0] -= 1
        if constants and rng.random() < 0.1:
            return rng.choice((TrueF(), FalseF()))
        k = rng.randint(1, min(2, n_channels))
        return Predicate(tuple(rng.sample(range(n_channels), k)),
                         tuple(rng.choice((1.0, -1.0, 2.0, -0.5)) for _ in range(k)), 0.0)

    def pointwise(d: int) -> Formula:
        if d == 0 or budget[0] <= 1:
            return leaf()
        op = rng.choice(("not", "and", "or", "implies"))
        if op == "not":
            return Not(pointwise(d - 1))
        parts = [pointwise(d - 1), leaf()]
        rng.shuffle(parts)
        return {"and": lambda: And(tuple(parts)), "or": lambda: Or(tuple(parts)),
                "implies": lambda: Implies(*parts)}[op]()

    def window() -> tuple[int, int | None]:
        start = rng.randint(0, max_end)
        if allow_unbounded and rng.random() < 0.15:
            return start, None
        return start, rng.randint(start, max_end)

    temporal = _TEMPORAL_OPERATORS + (_PAST_OPERATORS if past else ())
    if flat:
        parts = [_temporal(rng.choice(temporal), pointwise(1), pointwise(1), window())
                 for _ in range(2)]
        return And(tuple(parts)) if rng.random() < 0.5 else Or(tuple(parts))
    if depth == 0 or budget[0] <= 1:
        return leaf()
    op = rng.choice(_OPERATORS + (_PAST_OPERATORS if past else ()))
    main = _seeded_formula(rng, depth - 1, n_channels, max_end, allow_unbounded, constants,
                           budget, past=past)
    other = leaf() if budget[0] <= 2 or rng.random() < 0.5 else pointwise(1)
    pair = [main, other]
    rng.shuffle(pair)
    if op == "not":
        return Not(main)
    if op in ("and", "or"):
        return (And if op == "and" else Or)(tuple(pair))
    if op == "implies":
        return Implies(*pair)
    return _temporal(op, main, pair[0] if pair[1] is main else pair[1], window(),
                     swap=pair[1] is main)


_TEMPORAL_OPERATORS = ("always", "eventually", "until", "release")
_PAST_OPERATORS = ("once", "historically", "since", "trigger")
_TEMPORAL_NODES = {
    "always": Always, "eventually": Eventually, "until": Until, "release": Release,
    "once": Once, "historically": Historically, "since": Since, "trigger": Trigger,
}


def _temporal(op: str, a: Formula, b: Formula, window: tuple[int, int | None], *,
              swap: bool = False) -> Formula:
    kind = _TEMPORAL_NODES[op]
    if kind in (Always, Eventually, Once, Historically):
        return kind(a, *window)
    return kind(b, a, *window) if swap else kind(a, b, *window)


def _renumber(draw: st.DrawFn, formula: Formula, max_end: int) -> Formula:
    """``formula`` with fresh predicate coefficients and bounds and fresh finite windows
    (zero-width ones stay zero-width, unbounded ones unbounded): the same structure."""
    if isinstance(formula, Predicate):
        return Predicate(formula.channels, tuple(draw(_coefficient) for _ in formula.channels),
                         draw(_bound))
    if isinstance(formula, (TrueF, FalseF)):
        return formula
    if isinstance(formula, Not):
        return Not(_renumber(draw, formula.child, max_end))
    if isinstance(formula, (And, Or)):
        return type(formula)(tuple(_renumber(draw, op, max_end) for op in formula.operands))
    if isinstance(formula, Implies):
        return Implies(_renumber(draw, formula.left, max_end),
                       _renumber(draw, formula.right, max_end))
    start = draw(st.integers(0, max_end))
    if formula.end is None:
        end = None
    elif formula.end == formula.start:
        end = start
    else:
        start = min(start, max_end - 1)
        end = draw(st.integers(start + 1, max_end))
    if isinstance(formula, (Always, Eventually, Once, Historically)):
        return type(formula)(_renumber(draw, formula.child, max_end), start, end)
    return type(formula)(_renumber(draw, formula.left, max_end),
                         _renumber(draw, formula.right, max_end), start, end)


def _recursive_formulas(
    n_channels: int, max_leaves: int, max_end: int, allow_unbounded: bool, constants: bool,
    past: bool = False,
) -> st.SearchStrategy[Formula]:
    leaves = predicates_strategy(n_channels)
    if constants:
        leaves = st.one_of(leaves, leaves, leaves, leaves, st.just(TrueF()), st.just(FalseF()))

    def extend(children: st.SearchStrategy[Formula]) -> st.SearchStrategy[Formula]:
        interval = intervals(max_end=max_end, allow_unbounded=allow_unbounded)
        pair = st.tuples(children, children)
        return st.one_of(
            children.map(Not),
            st.lists(children, min_size=2, max_size=3).map(lambda ops: And(tuple(ops))),
            st.lists(children, min_size=2, max_size=3).map(lambda ops: Or(tuple(ops))),
            pair.map(lambda p: Implies(*p)),
            st.tuples(children, interval).map(lambda c: Always(c[0], *c[1])),
            st.tuples(children, interval).map(lambda c: Eventually(c[0], *c[1])),
            st.tuples(pair, interval).map(lambda c: Until(*c[0], *c[1])),
            st.tuples(pair, interval).map(lambda c: Release(*c[0], *c[1])),
            *(() if not past else (
                st.tuples(children, interval).map(lambda c: Once(c[0], *c[1])),
                st.tuples(children, interval).map(lambda c: Historically(c[0], *c[1])),
                st.tuples(pair, interval).map(lambda c: Since(*c[0], *c[1])),
                st.tuples(pair, interval).map(lambda c: Trigger(*c[0], *c[1])),
            )),
        )

    return st.recursive(leaves, extend, max_leaves=max_leaves)


# ---------------------------------------------------------------------------------------------
# Formulas of a chosen nesting depth

_UNARY_TEMPORAL = (Always, Eventually)
_BINARY_TEMPORAL = (Until, Release)
_OPERATORS = ("not", "and", "or", "implies", "always", "eventually", "until", "release")


@st.composite
def _formula_of_depth(
    draw: st.DrawFn,
    depth: int,
    leaves: st.SearchStrategy[Formula],
    interval: st.SearchStrategy,
    budget: list[int],
    past: bool = False,
) -> Formula:
    """A formula whose longest root-to-leaf path has exactly ``depth`` operators.

    One operand of each operator carries the depth; the others are shallow (a leaf, or one
    operator over leaves) while ``budget`` (leaves left) allows.
    """
    if depth == 0:
        budget[0] -= 1
        return draw(leaves)
    op = draw(st.sampled_from(_OPERATORS + (_PAST_OPERATORS if past else ())))
    arity = {"not": 1, "always": 1, "eventually": 1, "once": 1, "historically": 1}.get(op, 2)
    if op in ("and", "or"):
        arity = draw(st.integers(2, 3))
    main = draw(_formula_of_depth(depth - 1, leaves, interval, budget, past))
    others = []
    for _ in range(arity - 1):
        side_depth = draw(st.integers(0, min(1, depth - 1))) if budget[0] > 2 else 0
        others.append(draw(_formula_of_depth(side_depth, leaves, interval, budget, past)))
    position = draw(st.integers(0, arity - 1))
    operands = others[:position] + [main] + others[position:]
    if op == "not":
        return Not(main)
    if op == "and":
        return And(tuple(operands))
    if op == "or":
        return Or(tuple(operands))
    if op == "implies":
        return Implies(*operands)
    start, end = draw(interval)
    kind = _TEMPORAL_NODES[op]
    if kind in (Always, Eventually, Once, Historically):
        return kind(main, start, end)
    return kind(*operands, start, end)


def formulas_of_depth(
    min_depth: int = 4,
    max_depth: int = 5,
    n_channels: int = 3,
    max_end: int = 6,
    allow_unbounded: bool = True,
    constants: bool = True,
    max_leaves: int = 12,
    past: bool = False,
) -> st.SearchStrategy[Formula]:
    """Random formulas over every operator with nesting depth in ``[min_depth, max_depth]``
    (``past``: the past-time operators too).

    Windows include zero-width ones (``end == start``) and, with ``allow_unbounded``, windows
    reaching the end of the signal (``end=None``).
    """
    leaves = predicates_strategy(n_channels)
    if constants:  # about one leaf in ten is a constant
        preds = leaves
        leaves = st.integers(0, 19).flatmap(
            lambda k: st.just(TrueF()) if k == 0 else st.just(FalseF()) if k == 1 else preds
        )
    interval = intervals(max_end=max_end, allow_unbounded=allow_unbounded)
    return st.integers(min_depth, max_depth).flatmap(
        lambda depth: _formula_of_depth(depth, leaves, interval, [max_leaves], past)
    )


def depth(formula: Formula) -> int:
    """Nesting depth: operators on the longest root-to-leaf path (0 for a leaf)."""
    return max((1 + depth(child) for child in formula.children), default=0)


# ---------------------------------------------------------------------------------------------
# The slow reference: straight from the definitions, plain loops over one trajectory

UNTIL_CONVENTIONS = ("inclusive", "strict")


def conventions(formula: Formula) -> tuple[str, ...]:
    """The until conventions that can change ``formula``'s values: both where it has an
    until, release, since or trigger, else one (a parametrization need not run it twice)."""
    binary = (Until, Release, Since, Trigger)

    def has_binary(node: Formula) -> bool:
        return isinstance(node, binary) or any(has_binary(c) for c in node.children)

    return UNTIL_CONVENTIONS if has_binary(formula) else UNTIL_CONVENTIONS[:1]


def with_conventions(formulas_: list[Formula]) -> list[tuple[Formula, str]]:
    """``(formula, until)`` pairs over the conventions that matter (`conventions`)."""
    return [(f, c) for f in formulas_ for c in conventions(f)]


def _nanmin(values) -> float:
    """min with NaN propagation and +inf for no values."""
    out = math.inf
    for v in values:
        if math.isnan(v):
            return math.nan
        out = min(out, v)
    return out


def _nanmax(values) -> float:
    """max with NaN propagation and -inf for no values."""
    out = -math.inf
    for v in values:
        if math.isnan(v):
            return math.nan
        out = max(out, v)
    return out


def reference_robustness(
    formula: Formula,
    signal: np.ndarray,
    t: int = 0,
    *,
    until: str = "inclusive",
    truncate: bool = False,
) -> float:
    """Robustness of ``formula`` at step ``t`` of one trajectory ``(T, n)``, in float64.

    Straight from the quantitative semantics (stljax/language/formula.py,
    stljax/kernels/robustness.py):
    ``I = [t, t']`` (inclusive) or ``[t, t'-1]`` (strict) for until and release, ``[t', t]``
    or ``[t'+1, t]`` for since and trigger over ``t' in [t-b, t-a]`` clipped at 0 (an unbounded
    past window starts at 0; an empty one gives the identity); an unbounded
    window ends at the last time its operand is defined (``T - 1 - horizon(operand)``, or
    ``T - 1`` with ``truncate``); with ``truncate`` windows are clipped at ``T - 1`` and an empty
    one gives the identity (+inf for min, -inf for max). NaN propagates through min and max.
    """
    if until not in UNTIL_CONVENTIONS:
        raise ValueError(until)
    strict = until == "strict"
    s = np.asarray(signal, dtype=np.float64)
    T = s.shape[0]
    memo: dict[tuple[int, int], float] = {}

    def last(node: Formula) -> int:
        return T - 1 if truncate else T - 1 - horizon(node)

    def window(node: Formula, t: int, end_of_signal: int) -> range:
        hi = end_of_signal if node.end is None else min(t + node.end, end_of_signal)
        return range(t + node.start, hi + 1)

    def past_window(node: Formula, t: int) -> range:
        lo = 0 if node.end is None else max(0, t - node.end)
        return range(lo, t - node.start + 1)

    def rho(node: Formula, t: int) -> float:
        key = (id(node), t)
        if key not in memo:
            memo[key] = evaluate(node, t)
        return memo[key]

    def evaluate(node: Formula, t: int) -> float:
        if not 0 <= t <= last(node):
            raise ValueError(f"{node} is not defined at t={t} (T={T})")
        if isinstance(node, TrueF):
            return math.inf
        if isinstance(node, FalseF):
            return -math.inf
        if isinstance(node, Predicate):
            total = 0.0
            for ch, c in zip(node.channels, node.coefficients, strict=True):
                total += c * float(s[t, ch])
            return total - node.bound
        if isinstance(node, Not):
            return -rho(node.child, t)
        if isinstance(node, And):
            return _nanmin(rho(op, t) for op in node.operands)
        if isinstance(node, Or):
            return _nanmax(rho(op, t) for op in node.operands)
        if isinstance(node, Implies):
            return _nanmax([-rho(node.left, t), rho(node.right, t)])
        if isinstance(node, Always):
            return _nanmin(rho(node.child, u) for u in window(node, t, last(node.child)))
        if isinstance(node, Eventually):
            return _nanmax(rho(node.child, u) for u in window(node, t, last(node.child)))
        if isinstance(node, Until | Release):
            end_of_signal = min(last(node.left), last(node.right))
            values = []
            for u in window(node, t, end_of_signal):
                held = range(t, u) if strict else range(t, u + 1)
                if isinstance(node, Until):
                    values.append(_nanmin([rho(node.right, u), _nanmin(rho(node.left, v)
                                                                      for v in held)]))
                else:
                    values.append(_nanmax([rho(node.right, u), _nanmax(rho(node.left, v)
                                                                      for v in held)]))
            return _nanmax(values) if isinstance(node, Until) else _nanmin(values)
        if isinstance(node, Historically):
            return _nanmin(rho(node.child, u) for u in past_window(node, t))
        if isinstance(node, Once):
            return _nanmax(rho(node.child, u) for u in past_window(node, t))
        if isinstance(node, Since | Trigger):
            values = []
            for u in past_window(node, t):
                held = range(u + 1, t + 1) if strict else range(u, t + 1)
                if isinstance(node, Since):
                    values.append(_nanmin([rho(node.right, u), _nanmin(rho(node.left, v)
                                                                      for v in held)]))
                else:
                    values.append(_nanmax([rho(node.right, u), _nanmax(rho(node.left, v)
                                                                      for v in held)]))
            return _nanmax(values) if isinstance(node, Since) else _nanmin(values)
        raise TypeError(f"unknown node {type(node).__name__}")

    return rho(formula, t)


def reference_trace(
    formula: Formula, signal: np.ndarray, *, until: str = "inclusive", truncate: bool = False
) -> np.ndarray:
    """`reference_robustness` at every time where it is defined (``T - horizon`` or ``T``)."""
    T = np.asarray(signal).shape[0]
    n_times = T if truncate else T - horizon(formula)
    return np.array(
        [reference_robustness(formula, signal, t, until=until, truncate=truncate)
         for t in range(n_times)],
        dtype=np.float64,
    )


def assert_close(actual, expected, dtype) -> None:
    """Elementwise ``|a - e| <= tol * (1 + |e|)``, with equal infinities and NaN equal to NaN."""
    actual = np.asarray(actual, dtype=np.float64)
    expected = np.asarray(expected, dtype=np.float64)
    assert actual.shape == expected.shape, (actual.shape, expected.shape)
    tol = tolerance(dtype)
    same = (actual == expected) | (np.isnan(actual) & np.isnan(expected))
    finite = np.isfinite(actual) & np.isfinite(expected)
    diff = np.abs(np.where(finite, actual, 0.0) - np.where(finite, expected, 0.0))
    close = finite & (diff <= tol * (1.0 + np.abs(np.where(finite, expected, 0.0))))
    bad = ~(same | close)
    assert not bad.any(), (
        f"{int(bad.sum())} mismatches, first at {np.argwhere(bad)[0].tolist()}: "
        f"{actual[bad][:5]} vs {expected[bad][:5]}"
    )


# ---------------------------------------------------------------------------------------------
# Scenario files for the planner tests

#: The corner geometry of the MPC tests: the straight pull toward the goal passes the
#: obstacle's corner, so lazy obstacle rows have to switch on.
CORNER_REGIONS = {
    "obstacle": "{ lower = [-0.3, -0.5], upper = [0.2, 0.3], role = \"obstacle\" }",
    "goal": "{ lower = [0.3, 0.2], upper = [0.9, 0.8], role = \"goal\" }",
}


def double_integrator_toml(
    name: str, spec: str, *, x0=(-0.6, -0.4, 0.0, 0.0), regions=None, rho_min: float = 0.2,
    input_limit: float = 0.25,
) -> str:
    """A scenario file on the 2-D double integrator (dt 0.1 s, unit state box).

    Args:
        name: the scenario's name; spec: its specification.
        x0: the initial state ``[x, y, vx, vy]``.
        regions: name -> TOML inline table (default `CORNER_REGIONS`).
        rho_min: the planner's robustness margin; input_limit: ``|u| <=`` this per axis.
    """
    regions = CORNER_REGIONS if regions is None else regions
    lines = [
        f'name = "{name}"', 'system = "double-integrator-2d"', "dt = 0.1",
        f"x0 = [{', '.join(str(float(v)) for v in x0)}]", f'spec = "{spec}"',
        "[bounds]", "state_lower = [-1, -1, -1, -1]", "state_upper = [1, 1, 1, 1]",
        f"input_lower = [{-input_limit}, {-input_limit}]",
        f"input_upper = [{input_limit}, {input_limit}]", "[regions]",
        *(f"{key} = {value}" for key, value in regions.items()),
        "[planner]", f"rho_min = {rho_min}",
    ]
    return "\n".join(lines) + "\n"


def engine_outputs(entry, formula, signal, *, engine: str, **options):
    """``entry``'s results (`robustness` or `robustness_trace`) from the JAX kernels and from
    the CPU ``engine``, as NumPy arrays; both engines return the same array type (NumPy for
    float64 while x64 is off, else JAX), dtype and shape."""
    import jax  # here: most tests that import helpers do not need it

    jax_raw = entry(formula, signal, engine="jax", **options)
    cpu_out = entry(formula, signal, engine=engine, **options)
    numpy_result = cpu_out.dtype == np.float64 and not jax.config.read("jax_enable_x64")
    assert isinstance(cpu_out, np.ndarray if numpy_result else jax.Array)
    assert isinstance(jax_raw, np.ndarray if numpy_result else jax.Array)
    jax_out = np.asarray(jax_raw)
    assert cpu_out.dtype == jax_out.dtype and cpu_out.shape == jax_out.shape
    return jax_out, np.asarray(cpu_out)


def assert_same_values(jax_out: np.ndarray, cpu_out: np.ndarray) -> None:
    """NaN and infinities exactly where the JAX kernels have them; numbers within the
    tolerance policy (XLA's algebraic rewrites, e.g. of negations around a sum, move the last
    bits where a predicate cancels)."""
    np.testing.assert_array_equal(np.isnan(cpu_out), np.isnan(jax_out))
    finite = np.isfinite(jax_out)
    np.testing.assert_array_equal(cpu_out[~finite], jax_out[~finite])
    assert_close(cpu_out[finite], jax_out[finite], jax_out.dtype)


def special_signal(rng: np.random.Generator, shape, dtype, specials: bool) -> np.ndarray:
    """Samples rounded to 0.1 (ties on purpose); with ``specials`` three of them NaN or +-inf
    (which also take the fused engine's exact path). Not huge finite samples: where a
    predicate's sum overflows, XLA's contractions and the CPU engines' plain sums may round
    to ``max`` and to ``inf`` (test_fused.py checks that path on its own)."""
    x = np.round(rng.normal(size=shape), 1).astype(dtype)
    if specials:
        flat = x.reshape(-1)
        picks = rng.integers(0, flat.size, size=3)
        flat[picks] = rng.choice([np.nan, np.inf, -np.inf], size=3)
    return x


# Reduced instances of the built-in scenarios: stlpy horizons through their constants, the
# paper's windows shortened (the MILP tests' sizes).
SMALL = {
    "reach-avoid": {"T": 8},
    "either-or": {"T": 10, "dwell": 2, "latest": 8},
    "narrow-passage": {"T": 9},
    "multi-target": {"T": 7},
    "random-multitarget": {"T": 7},
    "stepping-stones": {"T": 6},
    "door-puzzle": {"T": 9},
    "go-to-goal": "alw(not(X(1:2,t) in obstacle)) and ev_[3,4](X(1:2,t) in goal)",
    "multi-waypoint": ("alw(not(X(1:2,t) in obstacle)) and ev_[1.5,2](X(1:2,t) in waypoint1)"
                       " and ev_[3.5,4](X(1:2,t) in waypoint2)"),
}


def small(name: str):
    """The built-in scenario ``name`` at its reduced size (`SMALL`)."""
    import dataclasses

    from planners.scenarios.scenario import load_scenario

    sc = load_scenario(name)
    value = SMALL[name]
    if isinstance(value, str):
        sc = dataclasses.replace(sc, spec=value)
        if name == "multi-waypoint":  # these short windows cannot be met: maximise rho
            sc = sc.with_options(objective="max-rho")
        return sc
    return sc.with_constants(**value)


def subprocess_env() -> dict[str, str]:
    """The environment of a command run in a child process: CPU JAX, no JAX cache, this
    checkout first on the path."""
    import os
    from pathlib import Path

    root = str(Path(__file__).resolve().parents[1])
    path = os.environ.get("PYTHONPATH")
    return dict(os.environ, JAX_PLATFORMS="cpu", STLKIT_JAX_CACHE_DIR="off",
                PYTHONPATH=root if not path else f"{root}{os.pathsep}{path}")


def interrupt_after(argv: list[str], wanted):
    """Run ``python -m planners ARGV``, read stderr until a line for which ``wanted(line)``
    holds, send SIGINT, and wait; returns the finished process and the lines read first."""
    import signal
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "planners", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=subprocess_env())
    seen = []
    try:
        for line in proc.stderr:
            seen.append(line)
            if wanted(line):
                proc.send_signal(signal.SIGINT)
                break
        out, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:  # pragma: no cover - only if the command hangs
            proc.kill()
            proc.communicate()
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err), seen
