"""`stljax.Monitor`: the concatenation of what it returns is the offline truncated trace, bit for
bit, on random formulas (past and future operators), chunkings, streams, NaN samples and both
until conventions; bounded state; intervals; time stamps; errors."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest
from helpers import examples
from helpers import formulas
from helpers import reference_trace
from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st

import stljax
from stljax.errors import FormulaError
from stljax.errors import SignalError
from stljax.language.formula import Always
from stljax.language.formula import Eventually
from stljax.language.formula import Formula
from stljax.language.formula import Release
from stljax.language.formula import Until
from stljax.language.horizon import horizon
from stljax.monitoring import Monitor
from stljax.monitoring.program import compile_program


def bounded_future(formula: Formula, extra: int = 3) -> Formula:
    """``formula`` with every unbounded future window given an end (an online monitor needs
    one); past windows stay as drawn, unbounded ones included."""
    if not formula.children:
        return formula
    children = [bounded_future(c, extra) for c in formula.children]
    if isinstance(formula, Always | Eventually):
        end = formula.start + extra if formula.end is None else formula.end
        return type(formula)(children[0], formula.start, end)
    if isinstance(formula, Until | Release):
        end = formula.start + extra if formula.end is None else formula.end
        return type(formula)(children[0], children[1], formula.start, end)
    if hasattr(formula, "operands"):
        return type(formula)(tuple(children))
    if hasattr(formula, "child"):
        return type(formula)(children[0], formula.start, formula.end) if hasattr(
            formula, "start") else type(formula)(children[0])
    if hasattr(formula, "start"):
        return type(formula)(children[0], children[1], formula.start, formula.end)
    return type(formula)(*children)


def run_monitor(monitor: Monitor, signal: np.ndarray, sizes) -> np.ndarray:
    """Feed ``signal`` ((T, n), or (B, T, n) for streams) in chunks of ``sizes`` (cycled);
    the concatenated values, steps checked to be consecutive."""
    parts, steps = [], []
    T = signal.shape[-2]
    k, i = 0, 0
    while k < T:
        c = sizes[i % len(sizes)]
        i += 1
        chunk = signal[..., k : k + c, :]
        if c == 1 and monitor.streams is None:
            chunk = chunk[0]  # one sample as (n,)
        done = monitor.update(chunk)
        parts.append(done.robustness)
        steps.append(done.steps)
        k += c
    done = monitor.finish()
    parts.append(done.robustness)
    steps.append(done.steps)
    steps = np.concatenate(steps)
    np.testing.assert_array_equal(steps, np.arange(T))
    return np.concatenate(parts, axis=-1)


def assert_bitwise(actual: np.ndarray, expected: np.ndarray) -> None:
    """Equal values, NaN where NaN, zeros of the same sign."""
    actual, expected = np.asarray(actual), np.asarray(expected)
    assert actual.dtype == expected.dtype and actual.shape == expected.shape
    np.testing.assert_array_equal(actual, expected)
    same = np.isnan(expected) | (np.signbit(actual) == np.signbit(expected))
    assert same.all(), "zeros of different sign"


# -- against the slow reference ------------------------------------------------------------


@settings(max_examples=examples(150), deadline=None)
@given(formulas(n_channels=2, max_leaves=8, past=True), st.sampled_from(["inclusive", "strict"]),
       st.lists(st.integers(1, 9), min_size=1, max_size=5), st.integers(0, 2**32 - 1),
       st.booleans())
def test_monitor_equals_the_reference_trace(phi, until, sizes, seed, nan):
    phi = bounded_future(phi)
    rng = np.random.default_rng(seed)
    T = int(rng.integers(1, 30))
    signal = np.round(rng.normal(size=(T, 2)), 1)
    if nan and T > 2:
        signal[rng.integers(0, T), rng.integers(0, 2)] = np.nan
    monitor = Monitor(phi, until=until, dtype="float64")
    got = run_monitor(monitor, signal, sizes)
    np.testing.assert_array_equal(got, reference_trace(phi, signal, until=until, truncate=True))


@pytest.mark.parametrize("lead", [1, 2, 3, 7])
@settings(max_examples=examples(40), deadline=None)
@given(formulas(n_channels=2, max_leaves=8, past=True),
       st.lists(st.integers(1, 12), min_size=1, max_size=4), st.integers(0, 2**32 - 1))
def test_small_passes_keep_every_value(lead, phi, sizes, seed):
    """Rings sized for passes of ``lead`` values: a short ``lead`` exercises the wrap-around."""
    phi = bounded_future(phi)
    rng = np.random.default_rng(seed)
    signal = np.round(rng.normal(size=(40, 2)), 1)
    monitor = Monitor(phi)
    monitor.program = compile_program(phi, lead)
    got = run_monitor(monitor, signal, sizes)
    np.testing.assert_array_equal(got, reference_trace(phi, signal, truncate=True))


# -- against the offline kernels, bit for bit ----------------------------------------------------


@pytest.mark.parametrize("dtype", ["float32", "float64"])
@settings(max_examples=examples(20), deadline=None)
@given(formulas(n_channels=3, max_leaves=10, max_end=12, past=True),
       st.lists(st.integers(1, 500), min_size=1, max_size=4), st.integers(0, 2**32 - 1))
def test_monitor_equals_the_offline_kernels_bit_for_bit(dtype, phi, sizes, seed):
    phi = bounded_future(phi, extra=5)
    rng = np.random.default_rng(seed)
    signal = np.round(rng.normal(size=(700, 3)), 1).astype(dtype)
    signal[rng.integers(0, 700, size=3), rng.integers(0, 3, size=3)] = np.nan
    offline = np.asarray(stljax.robustness_trace(phi, signal, truncate=True, engine="jax"))
    got = run_monitor(Monitor(phi), signal, sizes)
    assert_bitwise(got, offline)


@settings(max_examples=examples(20), deadline=None)
@given(formulas(n_channels=2, max_leaves=8, past=True), st.integers(1, 4),
       st.lists(st.integers(1, 20), min_size=1, max_size=3), st.integers(0, 2**32 - 1))
def test_streams_equal_one_monitor_each(phi, B, sizes, seed):
    phi = bounded_future(phi)
    rng = np.random.default_rng(seed)
    signal = np.round(rng.normal(size=(B, 50, 2)), 1)
    together = run_monitor(Monitor(phi, streams=B), signal, sizes)
    for b in range(B):
        assert_bitwise(together[b], run_monitor(Monitor(phi), signal[b], sizes))


def test_one_sample_at_a_time_as_a_plain_list():
    monitor = Monitor("G[0,0.2](v <= 5) & (brake >= 0.5 S[0,1] v <= 1)", signals=["v", "brake"],
                      dt=0.1)
    values = []
    for sample in ([0.5, 1.0], [2.0, 0.0], [6.0, 0.0], [1.0, 1.0]):
        values.extend(monitor.update(sample).robustness.tolist())
    values.extend(monitor.finish().robustness.tolist())
    signal = np.array([[0.5, 1.0], [2.0, 0.0], [6.0, 0.0], [1.0, 1.0]])
    spec = stljax.parse("G[0,0.2](v <= 5) & (brake >= 0.5 S[0,1] v <= 1)", signals=["v", "brake"],
                        dt=0.1)
    np.testing.assert_array_equal(values, reference_trace(spec, signal, truncate=True))


# -- verdict timing, intervals, explanations -------------------------------------------------


def test_a_value_is_final_once_its_horizon_has_arrived():
    monitor = Monitor("F[0,3] x >= 0", signals=["x"])
    assert len(monitor.update([[-1.0], [-1.0], [-1.0]])) == 0
    done = monitor.update([[2.0]])
    assert done.steps.tolist() == [0] and done.robustness.tolist() == [2.0]
    assert monitor.next_final_step == 1


def test_past_time_verdicts_are_final_at_once():
    monitor = Monitor("H[0,2] x >= 0", signals=["x"])
    done = monitor.update([[1.0], [3.0], [-2.0]])
    assert done.steps.tolist() == [0, 1, 2] and done.robustness.tolist() == [1.0, 1.0, -2.0]


def test_robust_satisfaction_intervals():
    """Deshmukh et al.'s intervals: at a pending step, the values still possible."""
    monitor = Monitor("G[0,3](x >= 0) & F[0,3](x >= 1)", signals=["x"])
    done = monitor.update([[2.0], [3.0]], intervals=True)
    assert len(done) == 0 and done.pending_steps.tolist() == [0, 1]
    # G: at most the min so far (no lower bound: the next sample may be -inf)
    np.testing.assert_array_equal(done.lower, [-math.inf, -math.inf])
    np.testing.assert_array_equal(done.upper, [2.0, 3.0])
    later = monitor.update([[5.0], [4.0]], intervals=True)
    assert later.steps.tolist() == [0] and later.robustness.tolist() == [2.0]
    assert later.pending_steps.tolist() == [1, 2, 3]
    np.testing.assert_array_equal(later.upper, [3.0, 4.0, 4.0])
    assert (later.lower <= later.upper).all()


@settings(max_examples=examples(40), deadline=None)
@given(formulas(n_channels=2, max_leaves=6, past=True), st.integers(0, 2**32 - 1),
       st.integers(1, 12))
def test_intervals_contain_every_final_value(phi, seed, split):
    phi = bounded_future(phi)
    rng = np.random.default_rng(seed)
    signal = np.round(rng.normal(size=(16 + horizon(phi), 2)), 1)
    monitor = Monitor(phi)
    first = monitor.update(signal[:split], intervals=True)
    rest = monitor.update(signal[split:])  # the stream goes on until the pending are final
    assert set(first.pending_steps) <= set(rest.steps)
    for step, low, high in zip(first.pending_steps, first.lower, first.upper, strict=True):
        value = rest.robustness[list(rest.steps).index(step)]
        assert math.isnan(value) or low <= value <= high


def test_intervals_assume_the_stream_goes_on():
    # finish() clips the windows at the end: F[1,2] true of the last step reads nothing (-inf),
    # which no sample could give had the stream gone on
    monitor = Monitor("x > 0 & F[1,2] true", signals=["x"])
    pending = monitor.update([[1.0], [2.0]], intervals=True)
    assert pending.pending_steps.tolist() == [0, 1]
    assert pending.lower.tolist() == [1.0, 2.0] and pending.upper.tolist() == [1.0, 2.0]
    assert monitor.finish().robustness.tolist() == [1.0, -math.inf]


def test_explain_names_the_deciding_predicate():
    monitor = Monitor("G[0,0.2](v <= 5) & (brake >= 0.5 S[0,1] v <= 1)", signals=["v", "brake"],
                      dt=0.1, explain=True)
    done = monitor.update(np.array([[0.5, 1.0], [2.0, 0.0], [6.0, 0.0], [1.0, 1.0]]))
    assert done.steps.tolist() == [0, 1]
    # step 0: G's min over v <= 5 at steps 0..2 is -1 at step 2 (v = 6)
    assert done.robustness[0] == -1.0 and done.critical_steps[0] == 2
    assert monitor.label(int(done.critical_predicates[0]), ["v", "brake"]) == "v <= 5.0 [v <= 5]"


@settings(max_examples=examples(60), deadline=None)
@given(formulas(n_channels=2, max_leaves=8, past=True), st.integers(0, 2**32 - 1))
def test_the_witness_equals_the_value(phi, seed):
    phi = bounded_future(phi)
    rng = np.random.default_rng(seed)
    signal = np.round(rng.normal(size=(20, 2)), 1)
    monitor = Monitor(phi, explain=True)
    parts = [monitor.update(signal[:7]), monitor.update(signal[7:]), monitor.finish()]
    preds = monitor.critical_predicates
    for part in parts:
        for value, step, k in zip(part.robustness, part.critical_steps,
                                  part.critical_predicates, strict=True):
            if step < 0:
                assert math.isnan(value) or math.isinf(value)
                continue
            p = preds[k]
            sample = signal[step]
            total = 0.0
            for ch, c in zip(p.channels, p.coefficients, strict=True):
                total += c * sample[ch]
            assert abs(value) == abs(total - p.bound) or value == total - p.bound


# -- state, time stamps, dtypes, errors ------------------------------------------------------


def test_state_is_bounded_by_the_formula_over_a_million_samples():
    monitor = Monitor("G[0,100](x >= 0 -> O[0,50] y >= 0) & H(x <= 10) & (x >= 0 S y >= 1)",
                      signals=["x", "y"])
    chunk = np.random.default_rng(0).normal(size=(100_000, 2))
    monitor.update(chunk[:10])
    sizes = [a.nbytes for a in monitor._state[:5]]
    total = 0
    for _ in range(10):
        total += len(monitor.update(chunk))
    assert monitor.samples_seen == 1_000_010 and total == 1_000_010 - monitor.horizon
    assert [a.nbytes for a in monitor._state[:5]] == sizes
    assert sum(sizes) < 256 * 1024  # a ring of about horizon + 2 passes per node


def test_time_stamps_are_checked_and_a_bad_chunk_is_not_taken():
    monitor = Monitor("F[0,0.2] x >= 0", signals=["x"], dt=0.1)
    monitor.update([[1.0], [2.0]], times=[5.0, 5.1])  # the first stamp sets the origin
    with pytest.raises(SignalError, match=r"sample 3: time stamp 5.35 s, expected 5.3 s"):
        monitor.update([[1.0], [1.0]], times=[5.2, 5.35])
    with pytest.raises(SignalError, match=r"sample 2: time stamp 5.1 s is not after"):
        monitor.update([[1.0]], times=[5.1])
    assert monitor.samples_seen == 2
    done = monitor.update([[3.0]], times=[5.2])
    np.testing.assert_allclose(done.times, [5.0])
    assert monitor.finish().steps.tolist() == [1, 2]


def test_dtype_rule_and_no_silent_downcast():
    monitor = Monitor("x >= 0.1", signals=["x"])
    out = monitor.update(np.array([[0.3]], dtype=np.float32))
    assert out.robustness.dtype == np.float32
    with pytest.raises(SignalError, match=r"float64 but the monitor computes in float32"):
        monitor.update([[0.3]])
    wide = Monitor("x >= 0.1", signals=["x"])
    assert wide.update([0.3]).robustness.dtype == np.float64
    assert wide.update(np.array([3], dtype=np.int64)).robustness.tolist() == [2.9]


@pytest.mark.parametrize(
    ("kwargs", "samples", "error", "message"),
    [
        ({}, [[1.0, 2.0, 3.0]], SignalError, r"parsed with 2 declared"),
        ({}, np.zeros((2, 2, 2)), SignalError, r"shape \(n,\) or \(k, n\)"),
        ({"streams": 3}, np.zeros((2, 4, 2)), SignalError, r"for 2 streams, the monitor has 3"),
        ({}, [["a", "b"]], SignalError, r"must hold real numbers"),
    ],
)
def test_bad_samples(kwargs, samples, error, message):
    monitor = Monitor("x >= 0 & O y >= 0", signals=["x", "y"], **kwargs)
    with pytest.raises(error, match=message):
        monitor.update(samples)


def test_unbounded_future_is_refused_with_the_reason():
    with pytest.raises(FormulaError, match=r"bounded future-time operators: always from 0"):
        Monitor("G x >= 0", signals=["x"])


def test_finish_twice_and_update_after_finish():
    monitor = Monitor("x >= 0", signals=["x"])
    monitor.update([1.0])
    monitor.finish()
    with pytest.raises(SignalError, match="finished"):
        monitor.update([1.0])
    with pytest.raises(SignalError, match="already finished"):
        monitor.finish()


def test_bad_options():
    with pytest.raises(ValueError, match="until must be one of"):
        Monitor("x >= 0", signals=["x"], until="weak")
    with pytest.raises(ValueError, match="streams must be a positive integer"):
        Monitor("x >= 0", signals=["x"], streams=0)
    with pytest.raises(ValueError, match="dt must be"):
        Monitor("x >= 0", signals=["x"], dt=-1)
    with pytest.raises(SignalError, match="time stamps need the monitor's dt"):
        Monitor("x >= 0", signals=["x"]).update([1.0], times=[0.0])


def test_doctests_of_the_monitor_module():
    import doctest

    import stljax.monitoring.monitor

    result = doctest.testmod(stljax.monitoring.monitor)
    assert result.attempted and not result.failed



def test_a_past_window_gives_back_its_start_in_waiting():
    monitor = Monitor("O[2,5] F[0,3] x >= 0", signals=["x"])
    assert monitor.horizon == 1 and stljax.horizon(monitor.formula) == 3
    assert monitor.update([[0.0], [1.0]]).steps.tolist() == [0, 1]  # empty windows: -inf
    assert monitor.update([[0.0], [1.0]]).steps.tolist() == [2]  # F[0,3] at 0 needs step 3


def test_read_only_and_writable_samples_share_one_compiled_step():
    from stljax.monitoring import engine

    signal = np.round(np.random.default_rng(5).normal(size=(30, 2)), 1)
    readonly = signal.copy()
    readonly.flags.writeable = False
    spec = "G[0,3](x > 0) & ((x > 0) S[0,2] (y > 0))"
    got = []
    for first, then in ((signal, readonly), (readonly, signal)):
        monitor = Monitor(spec, signals=["x", "y"])
        values = [monitor.update(first[:10]).robustness, monitor.update(then[10:]).robustness,
                  monitor.finish().robustness]
        got.append(np.concatenate(values))
    offline = stljax.robustness_trace(stljax.parse(spec, signals=["x", "y"]), signal,
                                      truncate=True, engine="jax")
    for values in got:
        assert_bitwise(values, np.asarray(offline))
    # one signature per dtype (each compiles for ~20 s): read-only samples
    float64 = [s for s in engine.advance.signatures if s[10].dtype == numba.float64]
    assert len(float64) == 1 and float64[0][10].mutable is False


@pytest.mark.parametrize("spec", [
    "!(x > 0) U[0,3] false", "(x > 0) U[0,3] (y > 0)", "(x > 0) U[1,3] false",
    "(x > 0) S[0,3] false", "(x > 0) S[0,3] (y > 0)", "(x > 0) S[1,3] false", "(x > 0) S false",
    "(x > 0) trigger[0,3] true", "(x > 0) R[0,3] true", "O[0,2]((x > 0) S[0,2] (y > 0))",
])
@pytest.mark.parametrize("until", ["inclusive", "strict"])
def test_a_nan_no_time_reads_is_not_in_the_value(spec, until):
    # a left operand's sample right before the window's start (strict since) or at its end
    # (until, where finish clips the window) is read by no time of the window
    phi = stljax.parse(spec, signals=["x", "y"])
    base = np.round(np.random.default_rng(9).normal(size=(8, 2)), 1)
    for row in range(8):
        for channel in range(2):
            signal = base.copy()
            signal[row, channel] = np.nan
            expected = reference_trace(phi, signal, until=until, truncate=True)
            for sizes in ([1], [8], [3, 5]):
                got = run_monitor(Monitor(phi, until=until), signal, sizes)
                np.testing.assert_array_equal(got, expected, err_msg=f"{row} {channel} {sizes}")
