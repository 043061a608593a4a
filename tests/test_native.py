"""The CPU engines (`stljax.kernels.native`, `stljax.kernels.fused`) against the JAX kernels and
the slow reference, and the native engine's selection.

`test_robustness.py` runs every reference test under every engine; here the CPU engines are
compared with the JAX kernels value for value (NaN, infinities and huge samples included) on
random formulas and signals, with the slow reference on random formulas with past-time
operators (NaN and infinite samples included) and on windows that take every path of the
loops (doubling, van Herk blocks, block until, suffix scans, flat kernels; every work buffer
NaN-filled), and the choice that ``engine="auto"`` makes is checked.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import UNTIL_CONVENTIONS
from helpers import assert_close
from helpers import assert_same_values
from helpers import engine_outputs
from helpers import examples
from helpers import formulas
from helpers import reference_robustness
from helpers import reference_trace
from helpers import special_signal
from helpers import with_conventions
from hypothesis import HealthCheck
from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st

from stljax.errors import SignalError
from stljax.kernels import native
from stljax.kernels import program
from stljax.kernels.evaluation import build_plan
from stljax.kernels.robustness import AUTO_NATIVE_MIN_STEPS
from stljax.kernels.robustness import ENGINES
from stljax.kernels.robustness import robustness
from stljax.kernels.robustness import robustness_trace
from stljax.language.formula import Historically
from stljax.language.formula import Once
from stljax.language.formula import Predicate
from stljax.language.formula import Release
from stljax.language.formula import Since
from stljax.language.formula import Trigger
from stljax.language.formula import always
from stljax.language.formula import eventually
from stljax.language.formula import until
from stljax.language.horizon import horizon
from stljax.language.regions import Polytope


def pred(channel: int, coefficient: float = 1.0, bound: float = 0.0) -> Predicate:
    return Predicate((channel,), (coefficient,), bound)


#: The CPU engines compared with the JAX kernels here (`test_fused.py` has the fused engine's own
#: checks).
CPU_ENGINES = ("native", "fused")


@pytest.mark.parametrize("engine", CPU_ENGINES)
@settings(max_examples=examples(20), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    formula=formulas(n_channels=3, max_leaves=8, max_end=6, past=True),
    extra=st.integers(0, 5),
    t=st.integers(0, 3),
    seed=st.integers(0, 2**32 - 1),
    until_convention=st.sampled_from(UNTIL_CONVENTIONS),
    truncate=st.booleans(),
    specials=st.booleans(),
    dtype=st.sampled_from([np.float64, np.float32]),
)
def test_same_values_as_the_jax_kernels(
    engine, formula, extra, t, seed, until_convention, truncate, specials, dtype
):
    rng = np.random.default_rng(seed)
    length = t + horizon(formula) + 1 + extra
    if truncate:
        length = t + 1 + int(rng.integers(0, horizon(formula) + 2))
    signal = special_signal(rng, (3, length, 3), dtype, specials)
    options = {"until": until_convention, "truncate": truncate, "engine": engine}
    assert_same_values(*engine_outputs(robustness_trace, formula, signal, **options))
    assert_same_values(*engine_outputs(robustness, formula, signal, t=t, **options))


def check_against_the_reference(engine, formula, extra, t, seed, until_convention, truncate,
                                specials, dtype):
    """The trace and the robustness at ``t`` of ``engine`` against the slow reference (at one
    time a NaN sample anywhere makes the value NaN), with every work buffer NaN-filled."""
    rng = np.random.default_rng(seed)
    length = t + horizon(formula) + 1 + extra
    if truncate:
        length = t + 1 + int(rng.integers(0, horizon(formula) + 2))
    signal = special_signal(rng, (2, length, 3), dtype, specials)
    options = {"until": until_convention, "truncate": truncate, "engine": engine}
    with native.nan_filled_buffers():
        trace = np.asarray(robustness_trace(formula, signal, **options))
        value = np.asarray(robustness(formula, signal, t=t, **options))
    assert trace.dtype == value.dtype == dtype
    reference = {"until": until_convention, "truncate": truncate}
    for i, trajectory in enumerate(signal):
        assert_close(trace[i], reference_trace(formula, trajectory, **reference), dtype)
        at_t = (np.nan if np.isnan(trajectory).any()
                else reference_robustness(formula, trajectory, t, **reference))
        assert_close(value[i], at_t, dtype)


_PAST_DRAWS = {
    "formula": formulas(n_channels=3, max_leaves=8, max_end=6, past=True),
    "extra": st.integers(0, 5),
    "t": st.integers(0, 4),
    "seed": st.integers(0, 2**32 - 1),
    "until_convention": st.sampled_from(UNTIL_CONVENTIONS),
    "truncate": st.booleans(),
    "specials": st.booleans(),
    "dtype": st.sampled_from([np.float64, np.float32]),
}


@settings(max_examples=examples(30), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(**_PAST_DRAWS)
def test_past_operators_match_the_reference_native(
    formula, extra, t, seed, until_convention, truncate, specials, dtype
):
    check_against_the_reference("native", formula, extra, t, seed, until_convention, truncate,
                                specials, dtype)


# the fused engine draws from the past structure pool; each new structure compiles (seconds)
@pytest.mark.structure_pool
@settings(max_examples=examples(10), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(**_PAST_DRAWS)
def test_past_operators_match_the_reference_fused(
    formula, extra, t, seed, until_convention, truncate, specials, dtype
):
    check_against_the_reference("fused", formula, extra, t, seed, until_convention, truncate,
                                specials, dtype)


WIDE = [
    always(pred(0), 3, 80),  # van Herk blocks
    eventually(pred(0), 2, 40),  # doubling
    always(pred(0)),  # suffix scan
    until(pred(0, 1.0, -1.0), pred(1), 2, 75),  # block until
    until(pred(0, 1.0, -1.0), pred(1), 4, 30),  # until by doubling
    until(pred(0, 1.0, -1.0), pred(1), 3, None),  # until to the end
    Release(pred(1), pred(0, 1.0, -0.5), 0, 66),
    eventually(always(pred(0), 0, 65) | pred(1), 5, 70),
    always(until(pred(0), pred(1), 0, 20), 0, 30),
    always(pred(0), 3, 80) & eventually(pred(1, -1.0, 0.5), 2, 40),  # flat (fused: one kernel)
    until(pred(0, 1.0, -1.0), pred(1) & pred(0, -1.0, -2.0), 0, None),
    pred(0).implies(eventually(pred(1), 1, 9)),
]


PAST_WIDE = [
    Once(pred(0), 3, 80),  # van Herk blocks after the times whose window starts at 0
    Historically(pred(0), 2, 40),  # doubling
    Historically(pred(0, -1.0)),  # running min from 0
    Since(pred(0, 1.0, -1.0), pred(1), 2, 75),  # block until, reversed
    Since(pred(0, 1.0, -1.0), pred(1), 4, 30),  # until by doubling, reversed
    Since(pred(0, 1.0, -1.0), pred(1), 3, None),  # from time 0
    Trigger(pred(1), pred(0, 1.0, -0.5), 0, 66),
    Once(Historically(pred(0), 0, 65) | pred(1), 5, 70),
    always(Since(pred(0), pred(1), 0, 20), 0, 30),  # a past operator under a future one
    Since(eventually(pred(0), 1, 9), pred(1, -1.0), 1, 12),  # and the other way round
    Once(pred(0), 3, 80) & Historically(pred(1, -1.0, 0.5), 2, 40),  # flat (fused: one kernel)
    Since(pred(0, 1.0, -1.0), pred(1) & pred(0, -1.0, -2.0), 0, 500),  # wider than the signal
]


@functools.cache
def _wide_reference(formula, until_convention, truncate):
    rng = np.random.default_rng(len(str(formula)))
    signal = special_signal(rng, (2, horizon(formula) + 100, 2), np.float64, False)
    options = {"until": until_convention, "truncate": truncate}
    traces = [reference_trace(formula, x, **options) for x in signal]
    return signal, np.array(traces)


@pytest.mark.parametrize("engine", CPU_ENGINES)
@pytest.mark.parametrize(("formula", "until_convention", "truncate"), [
    # the convention changes nothing without until/since, truncation nothing at horizon 0
    (f, c, truncate) for f, c in with_conventions(WIDE + PAST_WIDE)
    for truncate in ((False, True) if horizon(f) or f in WIDE else (False,))
], ids=str)
def test_every_window_path_matches_the_reference(engine, formula, until_convention, truncate):
    signal, expected = _wide_reference(formula, until_convention, truncate)
    options = {"until": until_convention, "truncate": truncate, "engine": engine}
    with native.nan_filled_buffers():
        trace = np.asarray(robustness_trace(formula, signal, **options))
        assert_close(trace, expected, np.float64)
        for t in (0, 7, 90):
            value = np.asarray(robustness(formula, signal, t=t, **options))
            assert_close(value, expected[:, t], np.float64)


@pytest.mark.parametrize("engine", CPU_ENGINES)
def test_region_specs_on_a_batch_in_float32(engine):
    obstacle = Polytope.from_box([-0.3, -0.3], [0.2, 0.2])
    goal = Polytope.from_vertices([(0.5, 0.5), (0.9, 0.6), (0.7, 0.95)])  # 2-channel rows
    spec = always(obstacle.outside((0, 1))) & eventually(goal.inside((0, 1)), 50, 80)
    signal = np.random.default_rng(3).uniform(-1, 1, (64, 200, 4)).astype(np.float32)
    signal[5, 17, 3] = np.nan  # a channel no predicate reads
    signal[9, 60, 0] = np.inf
    jax_rho, cpu_rho = engine_outputs(robustness, spec, signal, engine=engine)
    assert_same_values(jax_rho, cpu_rho)
    assert np.isnan(cpu_rho[5]) and np.isnan(cpu_rho).sum() == 1
    assert_same_values(*engine_outputs(robustness_trace, spec, signal, engine=engine))


_run = native.run


def test_auto_runs_native_for_large_traces_on_the_cpu(monkeypatch):
    spec = eventually(pred(0), 0, 2)
    T = 4
    big = np.tile(np.arange(T, dtype=float)[:, None], (AUTO_NATIVE_MIN_STEPS // T, 1, 1))
    small = big[:2]
    calls = []
    monkeypatch.setattr(native, "run", lambda *a, **k: calls.append(1) or _run(*a, **k))
    assert (np.asarray(robustness_trace(spec, big)) == [2.0, 3.0]).all()
    assert (np.asarray(robustness_trace(spec, jnp.asarray(big))) == [2.0, 3.0]).all()
    assert len(calls) == 2
    np.testing.assert_array_equal(np.asarray(robustness_trace(spec, small)), [[2, 3], [2, 3]])
    assert (np.asarray(robustness(spec, big)) == 2.0).all()  # one time step: JAX
    assert len(calls) == 2
    np.testing.assert_array_equal(np.asarray(robustness(spec, small, engine="native")), [2, 2])
    assert len(calls) == 3


def test_auto_runs_a_cpu_engine_for_large_past_batches(monkeypatch):
    from stljax.kernels import fused
    from stljax.kernels.robustness import AUTO_FUSED_MIN_STEPS

    spec = Once(pred(0), 1, 2)  # x = 0, 1, 2, 3: -inf at t = 0, then x(t - 1)
    T = 4
    big = np.tile(np.arange(T, dtype=float)[:, None], (AUTO_FUSED_MIN_STEPS // T, 1, 1))
    calls = []
    for module in (native, fused):
        run = module.run
        monkeypatch.setattr(module, "run", lambda *a, _run=run, _name=module.__name__, **k:
                            calls.append(_name.rsplit(".", 1)[1]) or _run(*a, **k))
    trace = np.asarray(robustness_trace(spec, big[: AUTO_NATIVE_MIN_STEPS // T]))
    assert calls == ["native"] and (trace == [-np.inf, 0.0, 1.0, 2.0]).all()
    assert (np.asarray(robustness(spec, big, 3)) == 2.0).all()
    assert calls == ["native", "fused"]


def test_engine_errors():
    spec = pred(0)
    with pytest.raises(ValueError,
                       match=r"engine must be one of \('auto', 'jax', 'native', 'fused'\)"):
        robustness(spec, np.zeros((2, 1)), engine="numba")
    with pytest.raises(SignalError, match=r"engine='native' .*traced .*use robustness_fn"):
        jax.jit(lambda s: robustness(spec, s, engine="native"))(np.zeros((2, 1)))
    # float16 is computed in float32 on every engine (test_robustness_dtype.py)
    assert robustness_trace(spec, np.zeros((2, 1), np.float16), engine="native").dtype == (
        np.float32)
    assert "native" in ENGINES


def test_one_compiled_kernel_serves_every_formula():
    signal = np.random.default_rng(0).normal(size=(3, 40, 2))
    specs = [always(pred(0), 0, k) | until(pred(1), pred(0), 1, k + 2) for k in range(1, 6)]
    specs += [Once(pred(0), 0, k) | Trigger(pred(1), pred(0), 1, k + 2) for k in range(1, 3)]
    robustness(specs[0], signal, engine="native")
    before = len(native.evaluate_batch.signatures)
    readonly = signal.copy()
    readonly.flags.writeable = False  # as JAX's buffers and np.load's memory maps are
    for spec in specs:
        robustness(spec, signal, engine="native")
        robustness_trace(spec, signal, engine="native")
        robustness_trace(spec, readonly, engine="native")
        robustness(spec, signal[:, ::2], engine="native")  # not contiguous
    assert len(native.evaluate_batch.signatures) == before


def test_program_ranges_follow_the_evaluator():
    spec = always(pred(0), 0, 4) & eventually(pred(1), 2, 3)
    plan, _ = build_plan(spec)
    prog = program.compile_program(plan, 20, 0, 0, strict=False, truncate=False)
    kinds = prog.ops[:, 0].tolist()
    assert kinds == [program.PRED, program.WMIN, program.PRED, program.WMAX, program.MIN]
    # the predicates are evaluated only where their windows read them
    assert prog.ops[0, 1:3].tolist() == [0, 4] and prog.ops[2, 1:3].tolist() == [2, 3]
    assert prog.n_out == 1 and prog.row_length == 20 + horizon(spec) + 1


def test_past_program_ranges_read_back_to_time_zero_only():
    spec = Once(pred(0), 2, 5) & Since(pred(1), pred(0), 1, 30)
    plan, _ = build_plan(spec)
    prog = program.compile_program(plan, 20, 7, 7, strict=True, truncate=False)
    kinds = prog.ops[:, 0].tolist()
    assert kinds == [program.PRED, program.PMAX, program.PRED, program.PRED, program.SINCE,
                     program.MIN]
    # once: [7 - 5, 7 - 2]; since: right on [0, 7 - 1], left (strict) on (0, 7]
    assert prog.ops[0, 1:3].tolist() == [2, 5]
    assert prog.ops[2, 1:3].tolist() == [0, 6] and prog.ops[3, 1:3].tolist() == [1, 7]
    assert horizon(spec) == 0
    assert prog.row_length == 20 + 1  # every window of width 30 reaches time 0: unbounded
    # a trace: the since's time-reversed rows reach back past time 0 by the window's width
    trace = program.compile_program(build_plan(Since(pred(1), pred(0), 1, 5))[0], 20, 0, 19,
                                    strict=False, truncate=False)
    assert trace.row_length == (19 - 1) + 5 + 1
    # before t = a every window is empty: no instruction reads the operand
    early = program.compile_program(plan, 20, 0, 1, strict=False, truncate=False)
    assert early.ops[:, 0].tolist() == [program.FILL, program.PRED, program.PRED,
                                        program.SINCE, program.MIN]


def test_outputs_are_aligned_and_empty_batches_work():
    spec = always(pred(0), 0, 2)
    plan, preds = build_plan(spec)
    out = native.run(plan, preds, np.zeros((5, 9, 1)), 0, 6, strict=False, truncate=False,
                     nan_anywhere=False)
    assert out.ctypes.data % 64 == 0 and out.shape == (5, 7)
    assert robustness(spec, np.zeros((0, 9, 1)), engine="native").shape == (0,)
    assert robustness_trace(spec, np.zeros((2, 0, 9, 1)), engine="native").shape == (2, 0, 7)
