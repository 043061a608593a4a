"""The dtype rule of `robustness` and `robustness_trace` (issue 18, item 1), in JAX's default
configuration (x64 off): the input's dtype is the computation's on every engine; float16 and
bfloat16 become float32, ints, uints and bools float64; ``dtype=`` overrides it."""

from __future__ import annotations

import importlib

import jax
import jax.numpy as jnp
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

from stljax.kernels.robustness import robustness
from stljax.kernels.robustness import robustness_fn
from stljax.kernels.robustness import robustness_trace
from stljax.language.formula import Predicate
from stljax.language.formula import always
from stljax.language.formula import eventually
from stljax.language.horizon import horizon
from stljax.language.parser import parse

robustness_module = importlib.import_module("stljax.kernels.robustness")

ENGINES = ("auto", "jax", "native", "fused")


def _x64() -> bool:
    return bool(jax.config.read("jax_enable_x64"))


@pytest.fixture(autouse=True)
def default_configuration():
    """Every test here starts, and must end, in JAX's default configuration."""
    assert not _x64()
    yield
    assert not _x64(), "the test (or the library) left jax_enable_x64 switched on"


# ---------------------------------------------------------------------------------------------
# Golden values


@pytest.mark.parametrize("engine", ENGINES)
def test_float64_input_is_computed_in_float64(engine):
    # the example: float32 rounds 5000000.3 to 5000000.5
    spec = parse("G(x >= 5000000)", signals=["x"])
    signal = np.full((1, 10, 1), 5000000.3)
    rho = robustness(spec, signal, engine=engine)
    trace = robustness_trace(spec, signal, engine=engine)
    assert isinstance(rho, np.ndarray) and rho.dtype == np.float64
    assert isinstance(trace, np.ndarray) and trace.dtype == np.float64
    np.testing.assert_array_equal(rho, [5000000.3 - 5000000.0])
    np.testing.assert_array_equal(trace, np.full((1, 10), 5000000.3 - 5000000.0))
    assert abs(float(rho[0]) - 0.3) < 1e-9
    assert not _x64()


@pytest.mark.parametrize("engine", ENGINES)
def test_float32_input_stays_float32(engine):
    spec = parse("G(x >= 5000000)", signals=["x"])
    signal = np.full((1, 10, 1), 5000000.3, np.float32)
    rho = robustness(spec, signal, engine=engine)
    trace = robustness_trace(spec, signal, engine=engine)
    assert isinstance(rho, jax.Array) and rho.dtype == np.float32
    assert isinstance(trace, jax.Array) and trace.dtype == np.float32
    np.testing.assert_array_equal(np.asarray(rho), [0.5])  # float32(5000000.3) = 5000000.5


@pytest.mark.parametrize("engine", ENGINES)
def test_float64_predicate_coefficients_are_not_rounded_to_float32(engine):
    # a = 1 + 2**-40 and b = 0.1 round to 1 and 0.1f in float32; a * 2**20 - b is exact here
    spec = always(Predicate((0,), (1.0 + 2.0**-40,), 0.1), 0, 2)
    rho = robustness(spec, np.full((2, 4, 1), 2.0**20), engine=engine)
    np.testing.assert_array_equal(rho, np.full(2, (2.0**20 + 2.0**-20) - 0.1))


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("dtype", [np.int8, np.int64, np.uint16, np.uint64, np.bool_])
def test_ints_uints_and_bools_are_computed_in_float64(engine, dtype):
    big = {np.int64: 2**52 + 1, np.uint64: 2**52 + 3}.get(dtype, 1)
    signal = np.full((3, 5, 1), big, dtype)
    rho = robustness(always(Predicate((0,), (1.0,), 0.0), 0, 2), signal, engine=engine)
    assert rho.dtype == np.float64
    np.testing.assert_array_equal(rho, np.full(3, float(big)))  # exact below 2**53


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("dtype", [np.float16, jnp.bfloat16])
def test_float16_and_bfloat16_are_computed_in_float32(engine, dtype):
    signal = np.full((2, 5, 1), 1.5, dtype)
    trace = robustness_trace(eventually(Predicate((0,), (2.0,), 0.25), 0, 1), signal,
                             engine=engine)
    assert isinstance(trace, jax.Array) and trace.dtype == np.float32
    np.testing.assert_array_equal(np.asarray(trace), np.full((2, 4), 2.75))


@pytest.mark.parametrize("engine", ENGINES)
def test_dtype_option_overrides_the_signal_dtype(engine):
    spec = parse("G(x >= 5000000)", signals=["x"])
    data = np.full((1, 10, 1), 5000000.3)
    for dtype in ("float32", np.float32, np.dtype(np.float32)):
        fast = robustness(spec, data, engine=engine, dtype=dtype)
        assert isinstance(fast, jax.Array) and fast.dtype == np.float32
        np.testing.assert_array_equal(np.asarray(fast), [0.5])
    exact = robustness_trace(spec, data.astype(np.float32), engine=engine, dtype="float64")
    assert exact.dtype == np.float64  # float32 data evaluated in float64
    np.testing.assert_array_equal(exact, np.full((1, 10), 0.5))
    ints = robustness(spec, np.full((1, 10, 1), 5000001), engine=engine, dtype=np.float64)
    np.testing.assert_array_equal(ints, [1.0])


@pytest.mark.parametrize("dtype", ["float16", np.int32, "f8", "double", "complex64", 3])
def test_an_unsupported_dtype_option_is_a_clear_error(dtype):
    spec = parse("G(x >= 0)", signals=["x"])
    with pytest.raises(ValueError, match=r"dtype must be one of \('float32', 'float64'\)"):
        robustness(spec, np.zeros((1, 3, 1)), dtype=dtype)
    with pytest.raises(ValueError, match=r"dtype must be one of \('float32', 'float64'\)"):
        robustness_trace(spec, np.zeros((1, 3, 1)), dtype=dtype)


# ---------------------------------------------------------------------------------------------
# The user's configuration


@pytest.mark.parametrize("engine", ENGINES)
def test_the_users_x64_configuration_is_unchanged(engine):
    spec = parse("F[0,2](x >= 1)", signals=["x"])
    robustness(spec, np.full((2, 5, 1), 1.25), engine=engine)
    robustness_trace(spec, np.full((2, 5, 1), 1.25), engine=engine)
    assert not _x64()
    assert jnp.asarray(np.float64(1.0)).dtype == np.float32  # still JAX's default
    with jax.enable_x64(True):  # a caller with x64 on gets JAX arrays and keeps x64
        rho = robustness(spec, np.full((2, 5, 1), 1.25), engine=engine)
        assert isinstance(rho, jax.Array) and rho.dtype == np.float64
        assert _x64()
    assert not _x64()


def test_a_float64_jax_array_made_under_x64_is_kept_float64():
    with jax.enable_x64(True):
        signal = jax.device_put(np.full((1, 4, 1), 5000000.3))
    rho = robustness(parse("G(x >= 5000000)", signals=["x"]), signal, engine="jax")
    assert rho.dtype == np.float64 and abs(float(rho[0]) - 0.3) < 1e-9


def test_robustness_fn_follows_the_callers_configuration():
    # documented: robustness_fn is traced by the caller, in the caller's configuration
    rho = robustness_fn(parse("G(x >= 5000000)", signals=["x"]))
    signal = np.full((1, 4, 1), 5000000.3)
    assert jax.jit(rho)(signal).dtype == np.float32
    with jax.enable_x64(True):
        got = jax.jit(rho)(signal)
        assert got.dtype == np.float64 and abs(float(got[0]) - 0.3) < 1e-9


# ---------------------------------------------------------------------------------------------
# Compile once per structure, in both dtypes


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_second_identical_call_does_not_retrace_in_either_dtype(dtype):
    signal = np.random.default_rng(3).normal(size=(4, 20, 2)).astype(dtype)
    spec = always(Predicate((0,), (1.0,), 0.5) | Predicate((1,), (-1.0,), 0.5), 0, 4)
    counts = robustness_module._TRACE_COUNTS
    robustness(spec, signal, engine="jax")
    robustness_trace(spec, signal, engine="jax")
    before = dict(counts)
    robustness(spec, signal, engine="jax")
    robustness_trace(spec, signal, engine="jax")
    robustness(spec, signal + dtype(1.0), engine="jax")
    assert dict(counts) == before


# ---------------------------------------------------------------------------------------------
# Random formulas against the reference, float64 with x64 off


@settings(max_examples=examples(12), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    formula=formulas(n_channels=2, max_leaves=8, max_end=4),
    t=st.integers(0, 2),
    seed=st.integers(0, 2**32 - 1),
    until_convention=st.sampled_from(UNTIL_CONVENTIONS),
    truncate=st.booleans(),
)
@pytest.mark.parametrize("engine", ENGINES)
def test_float64_matches_reference_at_float64_tolerance(engine, formula, t, seed,
                                                        until_convention, truncate):
    # unrounded normal samples: float32 is off by ~1e-8, well above the float64 tolerance
    rng = np.random.default_rng(seed)
    length = t + 1 + (int(rng.integers(0, 3)) if truncate else horizon(formula))
    signal = rng.normal(size=(3, length, 2))
    options = {"until": until_convention, "truncate": truncate, "engine": engine}
    rho = robustness(formula, signal, t, **options)
    trace = robustness_trace(formula, signal, **options)
    assert rho.dtype == np.float64 and trace.dtype == np.float64
    opts = {"until": until_convention, "truncate": truncate}
    assert_close(rho, [reference_robustness(formula, s, t, **opts) for s in signal],
                 np.float64)
    assert_close(trace, [reference_trace(formula, s, **opts) for s in signal], np.float64)
