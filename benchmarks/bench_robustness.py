"""Exact robustness kernels against a vectorised NumPy/SciPy implementation of the same formula.

Specs (signals ``[x, y, vx, vy]``, boxes in the plane):

* ``nav``: the paper's ``G(!(in obstacle)) & F[150,200](in goal)`` (horizon 200; with
  ``T = 200`` the truncated semantics is used, the signal being one sample short);
* ``until``: ``G[0,40]((v in box) U[0,60] ((!(in obstacle)) U[5,30] (in goal)))`` (horizon 130).

Each case times robustness at ``t = 0`` or the full trace for ``N`` trajectories of ``T`` steps,
float32 or float64, with one engine (``jax``: the jitted XLA kernels; ``native``: the numba
interpreter of `stljax.kernels.native`; ``fused``: the code generated per formula of
`stljax.kernels.fused`;
``engine="auto"`` picks among them by size, `stljax.kernels.robustness`), and in the same run the
NumPy reference, which must agree with the kernel.
``extra_info`` holds the first-call (trace + compile + run) time, the NumPy time, the ratio and
trajectory-steps per second. Cases above 10**7 steps run only with ``STLKIT_BENCH_FULL=1``::

    STLKIT_BENCH_FULL=1 .venv/bin/pytest benchmarks/bench_robustness.py --benchmark-only \\
        --benchmark-columns=min,median,rounds -k "100000"

(``first_call_s`` of a native case includes loading numba's cached kernel, or compiling it
once per dtype on a fresh install; of a fused case, loading or compiling the code generated for
the formula's structure.)
"""

from __future__ import annotations

import os
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.ndimage import maximum_filter1d
from scipy.ndimage import minimum_filter1d

from stljax.kernels.robustness import robustness
from stljax.kernels.robustness import robustness_trace
from stljax.language.formula import always
from stljax.language.formula import eventually
from stljax.language.formula import until
from stljax.language.horizon import horizon
from stljax.language.regions import Polytope

FULL = os.environ.get("STLKIT_BENCH_FULL") == "1"
MAX_STEPS = 10**7  # larger cases only with STLKIT_BENCH_FULL=1

OBSTACLE = ((-0.3, -0.3), (0.2, 0.2))
GOAL = ((0.5, 0.5), (0.9, 0.9))
SPEED = ((-0.8, -0.8), (0.8, 0.8))


def _box(bounds, name):
    return Polytope.from_box(bounds[0], bounds[1], name=name)


NAV = always(_box(OBSTACLE, "obstacle").outside((0, 1))) & eventually(
    _box(GOAL, "goal").inside((0, 1)), 150, 200
)
UNTIL = always(
    until(
        _box(SPEED, "speed").inside((2, 3)),
        until(_box(OBSTACLE, "obstacle").outside((0, 1)), _box(GOAL, "goal").inside((0, 1)), 5, 30),
        0,
        60,
    ),
    0,
    40,
)
SPECS = {"nav": NAV, "until": UNTIL}


# ---------------------------------------------------------------------------------------------
# The NumPy reference (vectorised over trajectories and times)


def _inside(s: np.ndarray, bounds, channels=(0, 1)) -> np.ndarray:
    (lx, ly), (hx, hy) = bounds
    x, y = s[..., channels[0]], s[..., channels[1]]
    return np.minimum(np.minimum(hx - x, x - lx), np.minimum(hy - y, y - ly))


def _window(x: np.ndarray, a: int, b: int, n_out: int, kind: str) -> np.ndarray:
    """``op`` of ``x`` over ``[t + a, t + b]`` for ``t < n_out``, clipped at the end."""
    width = b - a + 1
    fill = np.inf if kind == "min" else -np.inf
    need = n_out + b
    if x.shape[-1] < need:
        x = np.concatenate([x, np.full(x.shape[:-1] + (need - x.shape[-1],), fill, x.dtype)], -1)
    filt = minimum_filter1d if kind == "min" else maximum_filter1d
    out = filt(x, width, axis=-1, origin=-(width // 2), mode="constant", cval=fill)
    return out[..., a : a + n_out]


def _until(left: np.ndarray, right: np.ndarray, a: int, b: int, n_out: int) -> np.ndarray:
    """Inclusive until over ``[t + a, t + b]``: ``b + 1`` vectorised passes."""
    held = left[..., :n_out].copy()
    best = np.full_like(held, -np.inf)
    for k in range(b + 1):
        if k:
            np.minimum(held, left[..., k : k + n_out], out=held)
        if k >= a:
            np.maximum(best, np.minimum(right[..., k : k + n_out], held), out=best)
    return best


def numpy_nav(s: np.ndarray, mode: str, truncate: bool) -> np.ndarray:
    T = s.shape[-2]
    if mode == "t0":
        clear = -_inside(s, OBSTACLE)
        goal = _inside(s[..., 150 : min(201, T), :], GOAL)
        return np.minimum(clear.min(axis=-1), goal.max(axis=-1))
    n_out = T if truncate else T - 200
    clear = -_inside(s, OBSTACLE)
    suffix = np.minimum.accumulate(clear[..., ::-1], axis=-1)[..., ::-1][..., :n_out]
    goal = _window(_inside(s, GOAL), 150, 200, n_out, "max")
    return np.minimum(suffix, goal)


def numpy_until(s: np.ndarray, mode: str, truncate: bool) -> np.ndarray:
    assert not truncate
    n_out = 1 if mode == "t0" else s.shape[-2] - 130
    leaves = s[..., : n_out + 130, :]
    inner = _until(-_inside(leaves, OBSTACLE), _inside(leaves, GOAL), 5, 30, n_out + 100)
    speed = _inside(leaves, SPEED, channels=(2, 3))
    middle = _until(speed, inner, 0, 60, n_out + 40)
    outer = _window(middle, 0, 40, n_out, "min")
    return outer[..., 0] if mode == "t0" else outer


NUMPY = {"nav": numpy_nav, "until": numpy_until}


# ---------------------------------------------------------------------------------------------
# Cases


def _cases():
    for engine in ("jax", "native", "fused"):
        for spec in SPECS:
            for mode in ("t0", "trace"):
                for dtype in ("float32", "float64"):
                    for n in (1, 1_000, 100_000):
                        for T in (200, 1_000):
                            # quick mode (CI's one run): the smallest and the largest
                            # size below MAX_STEPS (each shape compiles the JAX kernels)
                            big = n * T > MAX_STEPS or (n, T) in ((1, 1_000), (1_000, 200))
                            skip = pytest.mark.skipif(big and not FULL, reason="STLKIT_BENCH_FULL")
                            yield pytest.param(engine, spec, mode, dtype, n, T, marks=[skip],
                                               id=f"{engine}-{spec}-{mode}-{dtype}-N{n}-T{T}")


def _signal(n: int, T: int, dtype: str) -> np.ndarray:
    rng = np.random.default_rng(0)
    return rng.uniform(-1.0, 1.0, size=(n, T, 4)).astype(dtype)


def _best_of(fn, rounds: int) -> float:
    best = np.inf
    for _ in range(rounds):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


@pytest.mark.parametrize(("engine", "spec_name", "mode", "dtype", "n", "T"), list(_cases()))
def test_robustness_kernels(benchmark, engine, spec_name, mode, dtype, n, T):
    spec = SPECS[spec_name]
    truncate = T <= horizon(spec)
    host = _signal(n, T, dtype)
    with jax.enable_x64(dtype == "float64"):  # a float64 device array, whatever x64 is
        signal = jax.device_put(host)
    if mode == "t0":
        def kernel():
            return jax.block_until_ready(
                robustness(spec, signal, truncate=truncate, engine=engine))
    else:
        def kernel():
            return jax.block_until_ready(
                robustness_trace(spec, signal, truncate=truncate, engine=engine))

    start = time.perf_counter()
    first = kernel()  # trace + compile + one run
    first_call_s = time.perf_counter() - start

    reference = NUMPY[spec_name](host, mode, truncate)
    assert first.dtype == dtype  # computed in the signal's dtype, whatever x64 is
    got = np.asarray(first, dtype=np.float64)
    tol = 1e-5 if dtype == "float32" else 1e-9
    assert got.shape == reference.shape
    finite = np.isfinite(reference)
    assert (got[~finite] == reference[~finite]).all()
    error = np.abs(got[finite] - reference[finite])
    assert (error <= tol * (1 + np.abs(reference[finite]))).all(), error.max()

    steps = n * T
    rounds = 3 if steps >= 10**7 else 10
    benchmark.pedantic(kernel, rounds=rounds, iterations=1, warmup_rounds=1)
    if benchmark.disabled:
        return
    kernel_s = benchmark.stats.stats.min
    numpy_s = _best_of(lambda: NUMPY[spec_name](host, mode, truncate), 2 if steps >= 10**7 else 5)
    benchmark.extra_info.update(
        first_call_s=round(first_call_s, 4),
        compile_s=round(max(first_call_s - kernel_s, 0.0), 4),
        numpy_s=round(numpy_s, 6),
        speedup_vs_numpy=round(numpy_s / kernel_s, 2),
        steps_per_s=float(f"{steps / kernel_s:.3g}"),
        numpy_steps_per_s=float(f"{steps / numpy_s:.3g}"),
        truncate=truncate,
        device=str(jnp.zeros(()).devices().pop()),
    )
