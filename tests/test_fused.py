"""The fused engine (`stljax.kernels.fused`, `stljax.kernels.codegen`): its flat kernels, code
generation, cache,
fast-path limit, channel copy and engine choice.

`test_robustness.py` runs every reference test under this engine too, and `test_native.py`
compares it value for value with the JAX kernels on random formulas and signals with NaN,
infinite and huge samples (which take the native engine's exact path).
"""

from __future__ import annotations

import os
import sys

import jax
import numpy as np
import pytest
from helpers import assert_same_values
from helpers import engine_outputs

from stljax.errors import SignalError
from stljax.kernels import codegen
from stljax.kernels import fused
from stljax.kernels import native
from stljax.kernels import program
from stljax.kernels.evaluation import build_plan
from stljax.kernels.robustness import AUTO_FUSED_MIN_STEPS
from stljax.kernels.robustness import ENGINES
from stljax.kernels.robustness import robustness
from stljax.kernels.robustness import robustness_trace
from stljax.language.formula import Historically
from stljax.language.formula import Once
from stljax.language.formula import Predicate
from stljax.language.formula import Release
from stljax.language.formula import Since
from stljax.language.formula import Trigger
from stljax.language.formula import TrueF
from stljax.language.formula import always
from stljax.language.formula import eventually
from stljax.language.formula import until
from stljax.language.horizon import horizon
from stljax.language.regions import Polytope


def pred(channel: int, coefficient: float = 1.0, bound: float = 0.0) -> Predicate:
    return Predicate((channel,), (coefficient,), bound)


FLAT = [
    always(pred(0), 3, 80) & eventually(pred(1, -1.0, 0.5), 2, 40),
    always(pred(0)) | ~eventually(pred(1), 0, 5),
    until(pred(0, 1.0, -1.0), pred(1), 2, 75),
    until(pred(0, 1.0, -1.0), pred(1) & pred(0, -1.0, -2.0), 0, None),
    Release(pred(1), pred(0, 1.0, -0.5), 0, 66),
    pred(0).implies(eventually(pred(1), 1, 9)),
]
FLAT_PAST = [  # one generated kernel too: the past window or since over pointwise operands
    Once(pred(0), 3, 80) & Historically(pred(1, -1.0, 0.5), 2, 40),
    Historically(pred(0)) | ~Once(pred(1), 0, 5),
    Since(pred(0, 1.0, -1.0), pred(1), 2, 75),
    Trigger(pred(1), pred(0, 1.0, -0.5) & pred(1, -1.0, -2.0), 0, None),
    always(pred(0), 0, 9) & Since(pred(0, 1.0, -1.0), pred(1), 0, 4),
]
NESTED = [
    eventually(always(pred(0), 0, 65) | pred(1), 5, 70),
    always(until(pred(0), pred(1), 0, 20), 0, 30),
]


def _program(formula, T, lo, hi):
    plan, _ = build_plan(formula)
    return program.compile_program(plan, T, lo, hi, strict=False, truncate=False,
                                   fuse_pointwise=True)


def test_flat_programs_are_recognised():
    for formula in FLAT:
        T = horizon(formula) + 20
        assert codegen.is_flat(_program(formula, T, 0, 0)), formula
        assert not codegen.is_flat(_program(formula, T, 0, 5)), formula  # a trace
    for formula in FLAT_PAST:  # at a time whose windows are not empty
        T = horizon(formula) + 100
        assert codegen.is_flat(_program(formula, T, 90, 90)), formula
        assert not codegen.is_flat(_program(formula, T, 0, 5)), formula
    for formula in NESTED + [Once(always(pred(0), 0, 3), 0, 2)]:
        assert not codegen.is_flat(_program(formula, horizon(formula) + 20, 0, 0)), formula
    prog = _program(always(pred(0) & pred(1), 0, 3), 10, 0, 0)
    assert prog.ops[:, 0].tolist() == [program.EXPR, program.WMIN]  # the and is one EXPR


def test_the_same_bits_as_the_native_engine_on_finite_samples():
    # (up to the sign of a zero, which fastmath's nsz leaves free)
    obstacle = Polytope.from_box([-0.3, -0.3], [0.2, 0.2])
    goal = Polytope.from_vertices([(0.5, 0.5), (0.9, 0.6), (0.7, 0.95)])  # 2-channel rows
    spec = always(obstacle.outside((0, 1))) & eventually(goal.inside((0, 1)), 50, 80)
    for dtype in (np.float32, np.float64):
        signal = np.random.default_rng(3).uniform(-1, 1, (64, 200, 4)).astype(dtype)
        for entry in (robustness, robustness_trace):
            np.testing.assert_array_equal(np.asarray(entry(spec, signal, engine="fused")),
                                          np.asarray(entry(spec, signal, engine="native")))


@pytest.mark.parametrize("formula", FLAT_PAST, ids=str)
@pytest.mark.parametrize("strict", [False, True])
def test_flat_past_kernels_give_the_native_bits(formula, strict):
    until_convention = "strict" if strict else "inclusive"
    signal = np.round(np.random.default_rng(7).normal(size=(8, horizon(formula) + 120, 2)), 1)
    for t in (0, 1, 3, 50, 119):  # empty windows, windows from time 0, full windows
        with native.nan_filled_buffers():
            got = robustness(formula, signal, t, until=until_convention, engine="fused")
        np.testing.assert_array_equal(
            got, robustness(formula, signal, t, until=until_convention, engine="native"))


def test_the_source_depends_on_the_structure_only():
    def source(formula, T, t):
        plan, preds = build_plan(formula)
        prog = program.compile_program(plan, T, t, t, strict=False, truncate=False,
                                       fuse_pointwise=True)
        return codegen.flat_source(codegen.structure(prog), [p.channels for p in preds],
                                   "float64")

    base = source(always(pred(0, 1.0, 0.3), 0, 5) & eventually(pred(1), 2, 4), 30, 0)
    # other numbers, windows, signal length and time: the same kernel
    assert source(always(pred(0, -2.0, 1.0), 3, 9) & eventually(pred(1, 0.5), 0, 8), 60, 4) \
        == base
    assert source(always(pred(1, 1.0, 0.3), 0, 5) & eventually(pred(1), 2, 4), 30, 0) != base
    assert source(eventually(pred(0, 1.0, 0.3), 0, 5) & eventually(pred(1), 2, 4), 30, 0) \
        != base


def test_kernels_are_written_to_the_cache_directory(monkeypatch, tmp_path):
    monkeypatch.setenv(fused.CACHE_ENV, str(tmp_path))
    assert fused.cache_directory() == tmp_path
    spec = always(pred(0, 1.0, 0.125), 0, 3)
    source = codegen.flat_source(codegen.structure(_program(spec, 9, 0, 0)), [(0,)], "float32")
    path = fused._write("stljax_fused_test.py", source)
    assert path.parent == tmp_path and path.read_text() == source
    stamp = path.stat().st_mtime_ns
    assert fused._write("stljax_fused_test.py", source) == path  # left alone: numba's cache
    assert path.stat().st_mtime_ns == stamp
    # an unwritable directory falls back to a private temporary one
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv(fused.CACHE_ENV, str(blocker / "sub"))
    elsewhere = fused._write("stljax_fused_test.py", source)
    assert elsewhere.read_text() == source and blocker not in elsewhere.parents
    monkeypatch.delenv(fused.CACHE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert fused.cache_directory() == tmp_path / "xdg" / "stlkit" / "fused"


def test_fast_limit_leaves_no_room_for_overflow():
    tables = native.tables((Predicate((0, 1), (1.0, -2.0), 3.0),), np.dtype(np.float32))
    limit = fused.fast_limit(tables, np.dtype(np.float32))
    assert limit.dtype == np.float32
    top = float(np.finfo(np.float32).max) / 2
    assert 3 * float(limit) + 3 <= top and 3 * float(np.nextafter(limit, np.inf)) + 3 > top
    huge_bound = native.tables((Predicate((0,), (1.0,), 3e38),), np.dtype(np.float32))
    assert fused.fast_limit(huge_bound, np.dtype(np.float32)) == -1
    tiny = native.tables((Predicate((0,), (1e-300,), 0.0),), np.dtype(np.float64))
    assert fused.fast_limit(tiny, np.dtype(np.float64)) == np.finfo(np.float64).max / 2
    # a huge sample takes the exact path: the sum overflows as in the JAX kernels
    spec = always(Predicate((0, 1), (1.0, 1.0), 0.0), 0, 2)
    signal = np.array([[[3e38, 3e38]] * 3, [[1.0, 2.0]] * 3], np.float32)
    assert_same_values(*engine_outputs(robustness, spec, signal, engine="fused"))
    assert np.isinf(np.asarray(robustness(spec, signal, engine="fused"))[0])


def test_samples_beyond_the_limit_take_the_exact_path(monkeypatch):
    spec = always(pred(0), 0, 2)  # limit max / 2: 2.5e38 is beyond it, and still exact
    signal = np.array([[[2.5e38]] * 3, [[1.0]] * 3, [[np.nan]] * 3], np.float32)
    exact = []
    run = native.run
    monkeypatch.setattr(native, "run", lambda p, q, s, *a, **k: exact.append(len(s)) or
                        run(p, q, s, *a, **k))
    got = np.asarray(robustness(spec, signal, engine="fused"))
    np.testing.assert_array_equal(got, np.array([2.5e38, 1.0, np.nan], np.float32))
    assert exact == [2]  # the huge and the NaN trajectory, not the plain one


_run = fused.run


def test_auto_runs_fused_for_large_batches(monkeypatch):
    spec = eventually(pred(0), 0, 2)
    T = 4
    big = np.tile(np.arange(T, dtype=float)[:, None], (AUTO_FUSED_MIN_STEPS // T, 1, 1))
    calls = []
    monkeypatch.setattr(fused, "run", lambda *a, **k: calls.append(1) or _run(*a, **k))
    assert (np.asarray(robustness(spec, big)) == 2.0).all()
    assert (np.asarray(robustness_trace(spec, big)) == [2.0, 3.0]).all()
    assert len(calls) == 2
    np.testing.assert_array_equal(np.asarray(robustness(spec, big[:2])), [2.0, 2.0])  # JAX
    assert len(calls) == 2
    assert "fused" in ENGINES


def test_engine_errors():
    spec = always(pred(0), 0, 1)
    with pytest.raises(SignalError, match=r"engine='fused' .*traced .*use robustness_fn"):
        jax.jit(lambda s: robustness_trace(spec, s, engine="fused"))(np.zeros((2, 1)))
    # float16 is computed in float32 on every engine (test_robustness_dtype.py)
    assert robustness(spec, np.zeros((2, 1), np.float16), engine="fused").dtype == np.float32


def test_empty_batches_and_formulas_without_predicates():
    spec = always(pred(0), 0, 2)
    assert robustness(spec, np.zeros((0, 9, 1)), engine="fused").shape == (0,)
    assert robustness_trace(spec, np.zeros((2, 0, 9, 1)), engine="fused").shape == (2, 0, 7)
    signal = np.zeros((3, 5, 1))
    assert (np.asarray(robustness(always(TrueF(), 0, 2), signal, engine="fused")) == np.inf).all()
    out = np.asarray(robustness_trace(~TrueF() | eventually(TrueF(), 0, 1), signal,
                                      engine="fused"))
    assert out.shape == (3, 4) and (out == np.inf).all()


def test_generated_files_are_importable_by_name():
    # numba's cache finds a cached function's module by its name on loading
    spec = always(pred(0, 1.0, 0.5), 0, 1) | pred(0)
    signal = np.zeros((2, 4, 1))
    robustness(spec, signal, engine="fused")
    names = [name for name in sys.modules if name.startswith("stljax_fused_")]
    assert names and all(os.path.exists(sys.modules[name].__file__) for name in names)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("n", [1, 2, 4])
@pytest.mark.parametrize("T", [1, 7, 8, 9, 31, 100])
def test_channel_copy_and_range_check(dtype, n, T):
    # four float32 channels take the vector transpose (whole blocks of eight steps), which
    # checks the samples it loads; the rest, and other layouts, the scalar loops
    rng = np.random.default_rng(T * n)
    x = rng.random((T, n)).astype(dtype)
    used = np.array(sorted({0, n - 1}), np.int64)
    limit = native.limit_bits(dtype(1e30))
    for steps in sorted({0, T // 2, T}):
        planes = np.full((used.size, T + 3), -7, dtype)
        assert native.copy_checked(x, used, planes, steps, limit)
        np.testing.assert_array_equal(planes[:, :steps], x[:steps, used].T)
        assert (planes[:, steps:] == -7).all()
        for bad in (np.nan, np.inf, -np.inf, dtype(2e30), -dtype(2e30)):
            for at in ((0, 0), (T - 1, n - 1), (T // 2, n // 2), (min(T - 1, 9), 0)):
                y = x.copy()
                y[at] = bad
                assert not native.copy_checked(y, used, planes, steps, limit), (bad, at, steps)
        assert not native.copy_checked(x, used, planes, steps, -1)  # no sample passes
