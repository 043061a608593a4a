"""Wrong answers found by differential testing (issue 18, items 16-19), one test per defect.

* Buffer reads: with `stljax.kernels.native.nan_filled_buffers` every work buffer of both CPU
engines
  is NaN before each trajectory, so a read of a sample that no instruction wrote shows as NaN;
  random formulas on NaN-free signals must then still match the reference exactly.
* Truncated semantics: an empty window reads nothing (the identity), not even the left operand
  an until would hold over it.
* One evaluation order: every engine (and `robustness_fn` under a caller's jit) gives the same
  bits on the same input, whatever the batch: no fused multiply-add, and XLA:CPU's flush of
  subnormals to zero in the CPU engines too (`stljax.kernels.robustness`, module doc).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import numpy as np
import pytest
from helpers import UNTIL_CONVENTIONS
from helpers import assert_close
from helpers import examples
from helpers import formulas
from helpers import reference_robustness
from helpers import reference_trace
from hypothesis import HealthCheck
from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st

from stljax import parse
from stljax.kernels import native
from stljax.kernels.robustness import robustness
from stljax.kernels.robustness import robustness_fn
from stljax.kernels.robustness import robustness_trace
from stljax.language.formula import Formula
from stljax.language.formula import Predicate
from stljax.language.formula import Release
from stljax.language.formula import Until
from stljax.language.horizon import horizon

INF = math.inf
CPU_ENGINES = ("native", "fused")
ALL_ENGINES = ("jax", "native", "fused")


def _ge0(channel: int) -> Predicate:
    return Predicate((channel,), (1.0,), 0.0)


# ---------------------------------------------------------------------------------------------
# Item 16: reads of buffer rows that no instruction wrote


_UNBOUNDED_STRICT = [
    "F[0,2]((x >= 0) U (y >= 0))",  # the example
    "G[0,2]((x >= 0) R (y >= 0))",
    "G[1,3]((x >= 0) U (y >= 0)) & F((x >= 0) U[0,4] (y >= 0))",
]


@pytest.mark.parametrize("engine", CPU_ENGINES)
@pytest.mark.parametrize("spec", _UNBOUNDED_STRICT)
def test_strict_until_under_unbounded_operator_reads_only_written_rows(engine, spec):
    formula = parse(spec, signals=["x", "y"])
    signal = np.ones((2, 20, 2))
    expected = reference_trace(formula, signal[0], until="strict")
    with native.nan_filled_buffers():
        trace = np.asarray(robustness_trace(formula, signal, until="strict", engine=engine))
        value = np.asarray(robustness(formula, signal, until="strict", engine=engine))
    np.testing.assert_array_equal(trace, np.broadcast_to(expected, trace.shape))
    np.testing.assert_array_equal(value, expected[0])


def _integer_signal(rng: np.random.Generator, shape, kind: int) -> np.ndarray:
    """Ties on purpose: integers in [-2, 2], or one constant per channel."""
    if kind == 0:
        return rng.integers(-2, 3, size=shape).astype(np.float64)
    return np.broadcast_to(rng.integers(-2, 3, size=shape[-1:]), shape).astype(np.float64)


@pytest.mark.parametrize("engine", CPU_ENGINES)
@settings(max_examples=examples(16), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    formula=formulas(n_channels=3, max_leaves=10, max_end=6),
    extra=st.integers(0, 4),
    t=st.integers(0, 3),
    seed=st.integers(0, 2**32 - 1),
    until_convention=st.sampled_from(UNTIL_CONVENTIONS),
    truncate=st.booleans(),
    kind=st.integers(0, 1),
    dtype=st.sampled_from([np.float64, np.float32]),
)
def test_nan_filled_buffers_change_no_result(
    engine, formula, extra, t, seed, until_convention, truncate, kind, dtype
):
    _check_nan_filled(engine, formula, extra, t, seed, until_convention, truncate, kind, dtype)


def _check_nan_filled(engine, formula, extra, t, seed, until_convention, truncate, kind, dtype):
    """With NaN-filled buffers, the trace and the value at ``t`` are the reference's."""
    rng = np.random.default_rng(seed)
    h = horizon(formula)
    length = t + 1 + (int(rng.integers(0, h + 2)) if truncate else h + extra)
    signal = _integer_signal(rng, (2, length, 3), kind).astype(dtype)
    options = {"until": until_convention, "truncate": truncate, "engine": engine}
    with native.nan_filled_buffers():
        trace = np.asarray(robustness_trace(formula, signal, **options))
        value = np.asarray(robustness(formula, signal, t, **options))
    for i in range(signal.shape[0]):
        s = signal[i].astype(np.float64)
        expected = reference_trace(formula, s, until=until_convention, truncate=truncate)
        assert_close(trace[i], expected, dtype)
        at_t = reference_robustness(formula, s, t, until=until_convention, truncate=truncate)
        assert_close(value[i], at_t, dtype)


# the past-time operators on the CPU engines (the fused engine from the past structure pool)
@pytest.mark.parametrize("engine", CPU_ENGINES)
@settings(max_examples=examples(8), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    formula=formulas(n_channels=3, max_leaves=8, max_end=6, past=True),
    extra=st.integers(0, 4),
    t=st.integers(0, 4),
    seed=st.integers(0, 2**32 - 1),
    until_convention=st.sampled_from(UNTIL_CONVENTIONS),
    truncate=st.booleans(),
    kind=st.integers(0, 1),
    dtype=st.sampled_from([np.float64, np.float32]),
)
def test_nan_filled_buffers_change_no_past_result(
    engine, formula, extra, t, seed, until_convention, truncate, kind, dtype
):
    _check_nan_filled(engine, formula, extra, t, seed, until_convention, truncate, kind, dtype)


_PAST_STRICT = [
    "O[0,2]((x >= 0) S (y >= 0))",
    "H[0,2]((x >= 0) trigger (y >= 0))",
    "H[1,3]((x >= 0) S (y >= 0)) & O((x >= 0) S[0,4] (y >= 0))",
    "(x >= 0) S[0,0] (y >= 0)",  # strict: the left operand is never read
]


@pytest.mark.parametrize("engine", CPU_ENGINES)
@pytest.mark.parametrize("spec", _PAST_STRICT)
@pytest.mark.parametrize("until_convention", UNTIL_CONVENTIONS)
def test_since_reads_only_written_rows(engine, spec, until_convention):
    formula = parse(spec, signals=["x", "y"])
    signal = np.ones((2, 20, 2))
    signal[:, ::3, 1] = -1.0
    expected = reference_trace(formula, signal[0], until=until_convention)
    with native.nan_filled_buffers():
        trace = np.asarray(robustness_trace(formula, signal, until=until_convention,
                                            engine=engine))
        value = np.asarray(robustness(formula, signal, 9, until=until_convention,
                                      engine=engine))
    np.testing.assert_array_equal(trace, np.broadcast_to(expected, trace.shape))
    np.testing.assert_array_equal(value, expected[9])


# ---------------------------------------------------------------------------------------------
# Item 17: truncated semantics, NaN in the left operand over an empty window


def _nan_at_3() -> np.ndarray:
    signal = np.ones((1, 5, 2))
    signal[0, 3, 0] = np.nan
    signal[0, :, 1] = -1.0  # y >= 0 never holds: the until's value is its held part or -inf
    return signal


@pytest.mark.parametrize("engine", ALL_ENGINES)
def test_truncated_until_empty_window_reads_no_left_operand(engine):
    spec = Until(_ge0(0), _ge0(1), 3, 3)
    trace = robustness_trace(spec, _nan_at_3(), truncate=True, engine=engine)
    np.testing.assert_array_equal(np.asarray(trace)[0], [np.nan, np.nan, -INF, -INF, -INF])


@pytest.mark.parametrize("engine", ALL_ENGINES)
def test_truncated_release_empty_window_reads_no_left_operand(engine):
    signal = -_nan_at_3()  # !x >= 0 fails, !y ... : release of the negations, the dual
    spec = Release(_ge0(0), _ge0(1), 3, 3)
    trace = robustness_trace(spec, signal, truncate=True, engine=engine)
    np.testing.assert_array_equal(np.asarray(trace)[0], [np.nan, np.nan, INF, INF, INF])


@pytest.mark.parametrize("engine", ALL_ENGINES)
@settings(max_examples=examples(14), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    formula=formulas(n_channels=2, max_leaves=8, max_end=5, constants=False),
    seed=st.integers(0, 2**32 - 1),
    until_convention=st.sampled_from(UNTIL_CONVENTIONS),
    tail=st.integers(1, 4),
)
def test_truncated_nan_in_the_tail_only_where_the_reference_reads_it(
    engine, formula, seed, until_convention, tail
):
    _check_truncated_tail(engine, formula, seed, until_convention, tail)


def _check_truncated_tail(engine, formula, seed, until_convention, tail):
    """A NaN in the truncated tail is NaN in the trace exactly where the reference reads it."""
    rng = np.random.default_rng(seed)
    length = int(rng.integers(2, horizon(formula) + 4))
    signal = np.round(rng.normal(size=(length, 2)), 1)
    where = length - 1 - int(rng.integers(0, min(tail, length)))  # in the truncated tail
    signal[where, int(rng.integers(0, 2))] = np.nan
    got = np.asarray(robustness_trace(formula, signal, until=until_convention, truncate=True,
                                      engine=engine))
    expected = reference_trace(formula, signal, until=until_convention, truncate=True)
    assert_close(got, expected, np.float64)  # NaN exactly where the reference has it


@pytest.mark.parametrize("engine", CPU_ENGINES)
@settings(max_examples=examples(8), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    formula=formulas(n_channels=2, max_leaves=8, max_end=5, constants=False, past=True),
    seed=st.integers(0, 2**32 - 1),
    until_convention=st.sampled_from(UNTIL_CONVENTIONS),
    tail=st.integers(1, 4),
)
def test_truncated_past_nan_only_where_the_reference_reads_it(
    engine, formula, seed, until_convention, tail
):
    _check_truncated_tail(engine, formula, seed, until_convention, tail)


@pytest.mark.parametrize("spec", ["O[1,2](x >= 0)", "(x >= 0) S[2,3] (y >= 0)",
                                  "H[2,4](x >= 0)", "(x >= 0) trigger[3,3] (y >= 0)"])
@pytest.mark.parametrize("engine", CPU_ENGINES)
def test_past_empty_window_reads_nothing(engine, spec):
    # before t = a the window is empty: the identity, not the NaN at time 0
    formula = parse(spec, signals=["x", "y"])
    signal = np.ones((1, 6, 2))
    signal[0, 0] = np.nan
    trace = np.asarray(robustness_trace(formula, signal, engine=engine))[0]
    expected = reference_trace(formula, signal[0])
    assert np.isinf(expected[: formula.start]).all()
    assert_close(trace, expected, np.float64)


# ---------------------------------------------------------------------------------------------
# Items 18 and 19: one evaluation order (no contraction) and XLA:CPU's flush-to-zero everywhere


def _engine_values(formula, signal, t=None, **options):
    """Every engine's result (NumPy), robustness_fn's under a jit too when ``t`` is given."""
    if t is None:
        return {engine: np.asarray(robustness_trace(formula, signal, engine=engine, **options))
                for engine in ALL_ENGINES}
    out = {engine: np.asarray(robustness(formula, signal, t, engine=engine, **options))
           for engine in ALL_ENGINES}
    fn = robustness_fn(formula, t=t, **options)
    out["robustness_fn"] = np.asarray(jax.jit(fn)(signal))
    return out


def _assert_all_equal(values: dict) -> None:
    """Equal values (NaN equal to NaN, infinities exact; a zero's sign is free: ``nsz``)."""
    first, *rest = values
    for name in rest:
        a, b = values[first], values[name]
        assert a.dtype == b.dtype and a.shape == b.shape, name
        same = (a == b) | (np.isnan(a) & np.isnan(b))
        assert same.all(), (f"{name} != {first} at {np.argwhere(~same)[:3].tolist()}: "
                            f"{b[~same][:3]} vs {a[~same][:3]}")


# the three examples: batch of one (auto: JAX) against the same trajectory in a batch
# large enough for the fused engine
_FTZ_BOUNDARY = [
    ("G[0,2](3*x - 3*y >= 0)", [0.1, 0.1], 0.0),
    ("2*x - 2*y >= 0", [3e38, 3e38], np.nan),
    ("3*x - 0.5*y >= 0", [-3e38, -np.inf], np.nan),
    ("G(x >= 1e-38)", [1.1e-38, 0.0], 0.0),
]


@pytest.mark.parametrize(("spec", "sample", "expected"), _FTZ_BOUNDARY)
def test_verdict_does_not_depend_on_the_batch_size(spec, sample, expected):
    formula = parse(spec, signals=["x", "y"])
    one = np.tile(np.asarray(sample, np.float32), (1, 3, 1))
    many = np.broadcast_to(one, (2**19, 3, 2))  # 1.5e6 trajectory-steps: "auto" runs fused
    small = np.asarray(robustness(formula, one))
    large = np.asarray(robustness(formula, np.ascontiguousarray(many)))
    np.testing.assert_array_equal(small, [expected])
    np.testing.assert_array_equal(large, np.full(2**19, expected, np.float32))
    _assert_all_equal(_engine_values(formula, one, t=0))


def _with_coefficients(formula, coefficients: list[float]):
    """``formula`` with its predicates' coefficients and bounds drawn from ``coefficients``
    (inexact products, huge and tiny ones), in order."""
    if isinstance(formula, Predicate):
        pick = [coefficients.pop() for _ in range(len(formula.channels) + 1)]
        return Predicate(formula.channels, tuple(pick[:-1]), pick[-1])
    changes = {}
    for f in dataclasses.fields(formula):
        value = getattr(formula, f.name)
        if isinstance(value, Formula):
            changes[f.name] = _with_coefficients(value, coefficients)
        elif isinstance(value, tuple) and value and isinstance(value[0], Formula):
            changes[f.name] = tuple(_with_coefficients(v, coefficients) for v in value)
    return dataclasses.replace(formula, **changes)


_COEFFICIENTS = [0.1, -0.1, 1.7, -3.3, 3.0, 1.0, -1.0, 0.388, 1e-30, -2e30, 1e-38, 0.5]


def _hard_signal(rng: np.random.Generator, shape, dtype) -> np.ndarray:
    """Ties, subnormals, values at the smallest normal, huge values, infinities and NaN."""
    info = np.finfo(dtype)
    specials = np.array([0.0, -0.0, info.tiny, 1.1 * info.tiny, info.tiny / 10,
                         -info.tiny / 3, info.smallest_subnormal, info.max / 3, -info.max / 2,
                         np.inf, -np.inf, np.nan, 0.1, -0.1, 1.0], dtype)
    x = np.round(rng.normal(size=shape), 1).astype(dtype)
    mask = rng.random(size=shape) < 0.3
    x[mask] = rng.choice(specials, size=int(mask.sum()))
    return x


@pytest.mark.structure_pool
@settings(max_examples=examples(14), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    formula=formulas(n_channels=3, max_leaves=8, max_end=5),
    t=st.integers(0, 2),
    seed=st.integers(0, 2**32 - 1),
    until_convention=st.sampled_from(UNTIL_CONVENTIONS),
    truncate=st.booleans(),
    dtype=st.sampled_from([np.float32, np.float64]),
)
def test_every_engine_gives_the_same_bits(formula, t, seed, until_convention, truncate, dtype):
    rng = np.random.default_rng(seed)
    formula = _with_coefficients(formula, list(rng.choice(_COEFFICIENTS, size=200)))
    h = horizon(formula)
    length = t + 1 + (int(rng.integers(0, h + 2)) if truncate else h + int(rng.integers(0, 3)))
    signal = _hard_signal(rng, (4, length, 3), dtype)
    options = {"until": until_convention, "truncate": truncate}
    with jax.enable_x64(dtype == np.float64):
        _assert_all_equal(_engine_values(formula, signal, **options))
        _assert_all_equal(_engine_values(formula, signal, t, **options))
        # one trajectory at a time: the batch's other rows change nothing
        alone = np.asarray(robustness(formula, signal[1:2], t, engine="fused", **options))
        batch = np.asarray(robustness(formula, signal, t, engine="jax", **options))
    np.testing.assert_array_equal(alone, batch[1:2])


@pytest.mark.structure_pool
@settings(max_examples=examples(8), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    formula=formulas(n_channels=3, max_leaves=8, max_end=5, past=True),
    t=st.integers(0, 4),
    seed=st.integers(0, 2**32 - 1),
    until_convention=st.sampled_from(UNTIL_CONVENTIONS),
    truncate=st.booleans(),
    dtype=st.sampled_from([np.float32, np.float64]),
)
def test_the_cpu_engines_give_the_same_bits_on_past_formulas(
    formula, t, seed, until_convention, truncate, dtype
):
    rng = np.random.default_rng(seed)
    formula = _with_coefficients(formula, list(rng.choice(_COEFFICIENTS, size=200)))
    h = horizon(formula)
    length = t + 1 + (int(rng.integers(0, h + 2)) if truncate else h + int(rng.integers(0, 3)))
    signal = _hard_signal(rng, (4, length, 3), dtype)
    options = {"until": until_convention, "truncate": truncate}
    for entry, at in ((robustness_trace, {}), (robustness, {"t": t})):
        _assert_all_equal({engine: np.asarray(entry(formula, signal, engine=engine, **at,
                                                    **options))
                           for engine in CPU_ENGINES})
