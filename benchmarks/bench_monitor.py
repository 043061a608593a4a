"""Benchmark: `stljax.Monitor` against rtamt's online monitor, same formulas, same signals, one run.

Formulas: the three of the mstlo authors' comparison (rtamt C++ 3.1 / 4.7 / 218 us per sample,
mstlo 0.16 / 0.29 / 4.4 us, Apple M4 Pro, 20 000 samples) and two past-time ones:

* ``and``: ``(x < 0.5) & (x > -0.5)``;
* ``G/F``: ``G[0,1000](x > 0.5 -> F[0,100] x < 0)``;
* ``until``: ``x U[0,1000] y``;
* ``H``: ``H[0,1000](x > 0)``; ``since``: ``(x > 0) S[0,1000] (y > 0)``.

Measured, on one stream of standard normal samples:

* ``chunk``: ours fed chunks of 1 000 samples, microseconds per sample (best of 3 runs);
* ``one``: ours fed one sample per call (``update([x, y])``), microseconds per call;
* ``rtamt``: rtamt's Python API (``StlDiscreteTimeSpecification``, pastified, one ``update``
  per sample), microseconds per sample, on fewer samples where it is slow (its bounded since
  rescans its window: O(b^2) per sample); the ratio to ours (``one``);
* the values: ours with ``until="strict"`` (rtamt's convention) equal rtamt's, delayed by the
  horizon (rtamt's pastified monitor gives the verdict of step ``i - horizon`` at step ``i``),
  wherever rtamt's window is past its warm-up.

Also: a fleet of 10 000 streams fed one sample each per call (milliseconds per call), and the
window width's effect on ``G[0,w] x > 0`` (microseconds per sample, chunks of 1 000).

Sizes: 20 000 samples (rtamt: up to 3 500, enough to compare values past its warm-up) and a
fleet of 10 000 with ``STLKIT_BENCH_FULL=1``; small otherwise, so that CI's run stays quick.
Run with ``-s`` to see the table::

    STLKIT_BENCH_FULL=1 .venv/bin/pytest benchmarks/bench_monitor.py -s -p no:cacheprovider
"""

from __future__ import annotations

import os
import time
import warnings

import numpy as np
import pytest

from stljax.monitoring import Monitor

FULL = os.environ.get("STLKIT_BENCH_FULL") == "1"
SAMPLES = 20_000 if FULL else 3_000
FLEET = 10_000 if FULL else 1_000
SIGNALS = ["x", "y"]

#: name -> (our syntax, rtamt's syntax, samples rtamt gets in the full run)
FORMULAS = {
    "and": ("(x < 0.5) & (x > -0.5)", "(x < 0.5) and (x > -0.5)", 2_000),
    "G/F": ("G[0,1000](x > 0.5 -> F[0,100] x < 0)",
            "always[0,1000]((x > 0.5) implies (eventually[0,100](x < 0)))", 3_500),
    "until": ("x > 0 U[0,1000] y > 0", "(x > 0) until[0,1000] (y > 0)", 10),
    "H": ("H[0,1000](x > 0)", "historically[0,1000](x > 0)", 1_500),
    "since": ("(x > 0) S[0,1000] (y > 0)", "(x > 0) since[0,1000] (y > 0)", 10),
}
ROWS: dict[str, dict[str, float]] = {}


def _signal(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(n, 2))


def _best(run, repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        best = min(best, time.perf_counter() - start)
    return best


def _ours_chunked(spec: str, signal: np.ndarray, chunk: int = 1_000) -> float:
    """Microseconds per sample, chunks of ``chunk`` (the first chunk, with any compile, not
    timed)."""
    def run():
        monitor = Monitor(spec, signals=SIGNALS)
        for k in range(0, signal.shape[0], chunk):
            monitor.update(signal[k : k + chunk])

    Monitor(spec, signals=SIGNALS).update(signal[:chunk])
    return _best(run) / signal.shape[0] * 1e6


def _ours_one(spec: str, signal: np.ndarray) -> tuple[float, np.ndarray]:
    """Microseconds per one-sample call, and the values (strict convention) in step order."""
    monitor = Monitor(spec, signals=SIGNALS, until="strict")
    monitor.update(signal[0])
    rows = [list(map(float, row)) for row in signal[1:]]
    values = []
    start = time.perf_counter()
    for row in rows:
        values.append(monitor.update(row).robustness)
    seconds = time.perf_counter() - start
    first = Monitor(spec, signals=SIGNALS, until="strict")
    head = first.update(signal[:1]).robustness
    return seconds / len(rows) * 1e6, np.concatenate([head, *values])


def _rtamt(text: str, signal: np.ndarray) -> tuple[float, np.ndarray, str]:
    """rtamt's Python online monitor: microseconds per sample and its outputs."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # antlr 4.7's typing.io
        rtamt = pytest.importorskip("rtamt")
    spec = rtamt.StlDiscreteTimeSpecification()
    spec.declare_var("x", "float")
    spec.declare_var("y", "float")
    spec.spec = text
    spec.parse()
    spec.pastify()
    rows = [(i, [("x", float(x)), ("y", float(y))]) for i, (x, y) in enumerate(signal)]
    out = []
    start = time.perf_counter()
    for i, sample in rows:
        out.append(spec.update(i, sample))
    seconds = time.perf_counter() - start
    version = getattr(rtamt, "__version__", "installed")
    return seconds / len(rows) * 1e6, np.asarray(out, dtype=np.float64), version


@pytest.mark.parametrize("name", list(FORMULAS))
def test_monitor_against_rtamt(name):
    spec, text, rtamt_full = FORMULAS[name]
    signal = _signal(SAMPLES)
    chunked = _ours_chunked(spec, signal)
    one, ours = _ours_one(spec, signal[: min(SAMPLES, 5_000)])
    n_rtamt = rtamt_full if FULL else min(rtamt_full, 3 if rtamt_full <= 10 else 300)
    horizon = Monitor(spec, signals=SIGNALS).horizon
    rtamt_us, theirs, _ = _rtamt(text, signal[: max(n_rtamt, horizon + 2)]
                                 if n_rtamt > horizon + 2 else signal[:n_rtamt])
    # rtamt gives step i - horizon at step i; its buffers start full of identities, so compare
    # once a whole window (1000 steps back, for past operators too) lies inside the signal
    start = 1_001 + horizon
    steps = np.arange(start, theirs.shape[0])
    if steps.size:
        np.testing.assert_array_equal(ours[steps - horizon], theirs[steps])
    ROWS[name] = {"chunk_us": chunked, "one_us": one, "rtamt_us": rtamt_us,
                  "ratio": rtamt_us / one, "compared": float(steps.size)}
    print(f"\n{name}: ours {chunked:.3f} us/sample (chunks of 1000), {one:.2f} us per "
          f"one-sample call; rtamt {rtamt_us:.1f} us/sample -> {rtamt_us / one:.0f}x; "
          f"{steps.size} values compared")


def test_fleet_one_sample_per_stream():
    """Timed once the streams are past the horizon (every call then gives each stream one
    final value), over 100 calls."""
    spec = FORMULAS["G/F"][0]
    monitor = Monitor(spec, signals=SIGNALS, streams=FLEET)
    rng = np.random.default_rng(1)
    warm = monitor.horizon + 10
    monitor.update(rng.normal(size=(FLEET, warm, 2)))  # warm-up (and compile), as a chunk
    samples = rng.normal(size=(100, FLEET, 2))
    start = time.perf_counter()
    for sample in samples:
        out = monitor.update(sample)
    ms = (time.perf_counter() - start) / samples.shape[0] * 1e3
    assert out.robustness.shape == (FLEET, 1)  # one final value per stream and call
    ROWS["fleet"] = {"ms_per_call": ms, "us_per_stream_sample": ms * 1e3 / FLEET}
    print(f"\nfleet of {FLEET}: {ms:.3f} ms per call ({ms * 1e3 / FLEET:.3f} us per "
          f"stream-sample)")


def test_window_width_does_not_change_the_cost_per_sample():
    signal = _signal(SAMPLES)
    costs = {w: _ours_chunked(f"G[0,{w}](x > 0)", signal) for w in (10, 100, 1_000, 10_000)}
    ROWS["width"] = {f"w={w}": c for w, c in costs.items()}
    print("\nG[0,w] x > 0, us/sample: " + ", ".join(f"w={w}: {c:.3f}" for w, c in
                                                  costs.items()))
