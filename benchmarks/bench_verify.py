"""Benchmark: `stljax.verification.pipeline.verify` end to end from a memory-mapped file vs the
in-memory kernel.

The paper's Go-To-Goal specification ``alw(not(X(1:2,t) in obstacle)) and ev_[15,20](X(1:2,t) in
goal)`` (an unbounded ``alw``: every sample is read) on double-integrator trajectories of
T = 500 samples and 4 float32 channels, written to a ``.npy`` file in a temporary directory.

* ``kernel_in_memory``: `stljax.kernels.robustness.robustness` on chunks already on the device (no
  file, no host work; 8 chunks in turn, so the data come from RAM, not from a cache): the
  throughput the end-to-end run is compared with.
* ``verify_in_memory``: `verify` on those trajectories as one in-memory array (no file).
* ``verify_mmap_end_to_end``: `verify` on the file (memory-mapped, streamed in chunks: file read,
  shape checks, NaN checks, robustness, diagnostics, result assembly), in trajectory-steps per
  second; also without diagnostics.
* ``verify_peak_memory``: the same end-to-end run in a fresh process, reporting its peak
  resident memory (``VmHWM``) and the growth over the same process after a warm-up run.

Each throughput is also given per CPU second of this process (``process_time``, all threads),
fastest round, with its ratio to the kernel's (``..._cpu``): on a machine shared with other
jobs, wall-clock rounds are inflated by whoever else runs, CPU time much less so.

Sizes: N = 1 000 000 (8 GB file) with ``STLKIT_BENCH_FULL=1``; N = 4 096 (33 MB) otherwise, so
CI's ``--benchmark-disable`` run stays quick; ``STLKIT_BENCH_N`` overrides N. Figures go to
``benchmark.extra_info`` and are printed (run with ``-s`` to see them); throughputs use each
benchmark's fastest round (the least disturbed on a shared machine)::

    STLKIT_BENCH_FULL=1 .venv/bin/pytest benchmarks/bench_verify.py -s -p no:cacheprovider
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time

import jax
import numpy as np
import pytest

from stljax.kernels.robustness import robustness
from stljax.language.examples import go_to_goal
from stljax.verification.pipeline import DEFAULT_CHUNK_BYTES
from stljax.verification.pipeline import verify

FULL = os.environ.get("STLKIT_BENCH_FULL") == "1"
N = int(os.environ.get("STLKIT_BENCH_N", 1_000_000 if FULL else 4_096))
T = 500
CHANNELS = 4
BLOCK = 25_000  # trajectories simulated at a time while writing the file
RESULTS: dict[str, float] = {}
CPU_RESULTS: dict[str, float] = {}  # trajectory-steps per CPU second


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """``(path, formula)``: N Go-To-Goal trajectories of T samples, float32, in a .npy file."""
    path = tmp_path_factory.mktemp("bench_verify") / f"go_to_goal_{N}x{T}.npy"
    example = go_to_goal(1, duration=(T - 1) * 0.1)
    formula = example.formula()
    mapped = np.lib.format.open_memmap(path, mode="w+", dtype=np.float32,
                                       shape=(N, T, CHANNELS))
    for lo in range(0, N, BLOCK):
        count = min(BLOCK, N - lo)
        block = go_to_goal(count, seed=lo, duration=(T - 1) * 0.1).trajectories
        mapped[lo : lo + count] = block
    mapped.flush()
    del mapped
    yield path, formula
    path.unlink()


def _chunk() -> int:
    """The chunk `verify` picks by default (see
    `stljax.verification.pipeline.DEFAULT_CHUNK_BYTES`)."""
    scale = 1 if jax.devices()[0].platform == "cpu" else 4
    size = scale * DEFAULT_CHUNK_BYTES // (T * CHANNELS * 4)
    return -(-size // jax.device_count()) * jax.device_count()


class _CpuTimed:
    """``fn`` that also keeps the CPU seconds of each call (this process, all its threads)."""

    def __init__(self, fn) -> None:
        self.fn = fn
        self.seconds: list[float] = []

    def __call__(self):
        start = time.process_time()
        out = self.fn()
        self.seconds.append(time.process_time() - start)
        return out


def _record(benchmark, name: str, steps: int, seconds: float | None, *,
            cpu: _CpuTimed | None = None, **extra) -> None:
    info = dict(extra)
    if seconds:
        info["trajectory_steps_per_second"] = steps / seconds
        RESULTS[name] = steps / seconds
    if seconds and cpu is not None and cpu.seconds:
        rate = steps / min(cpu.seconds)
        CPU_RESULTS[name] = rate
        extra["steps_per_cpu_second"] = f"{rate:.3e}"
        if name != "kernel_in_memory" and "kernel_in_memory" in CPU_RESULTS:
            extra["in_memory_kernel_over_this_cpu"] = round(CPU_RESULTS["kernel_in_memory"]
                                                            / rate, 3)
        info.update(extra)
    benchmark.extra_info.update(info)
    rate = f"{steps / seconds:.3e} steps/s" if seconds else "(timing disabled)"
    print(f"\n[bench_verify] {name}: {rate} {json.dumps(extra)}")


def _best(benchmark) -> float | None:
    """Fastest round in seconds (the least disturbed by other load on a shared machine)."""
    stats = getattr(benchmark, "stats", None)
    return None if stats is None else stats.stats.min


ROTATION = 8  # chunks held in memory by the in-memory runs (128 MiB: more than the caches)


def _in_memory(path) -> np.ndarray:
    return np.load(path, mmap_mode="r")[: min(N, ROTATION * _chunk())].copy()


def test_kernel_in_memory(benchmark, dataset):
    """The exact kernel on chunks already in (device) memory, cycling through 8 of them so the
    data come from RAM as in a streamed run, not from a cache."""
    path, formula = dataset
    chunk = min(_chunk(), N)
    host = _in_memory(path)
    signals = [jax.device_put(host[lo : lo + chunk]) for lo in range(0, len(host) - chunk + 1,
                                                                       chunk)]
    start = time.perf_counter()
    jax.block_until_ready(robustness(formula, signals[0]))  # compile
    compile_s = time.perf_counter() - start

    run = _CpuTimed(lambda: jax.block_until_ready([robustness(formula, s) for s in signals]))
    benchmark.pedantic(run, rounds=10, iterations=1, warmup_rounds=1)
    _record(benchmark, "kernel_in_memory", len(signals) * chunk * T, _best(benchmark), cpu=run,
            chunk=chunk, chunks=len(signals), compile_seconds=round(compile_s, 3),
            device=str(jax.devices()[0]))


def _compare(benchmark, name: str, result, steps: int, cpu: _CpuTimed) -> None:
    seconds = _best(benchmark)
    extra = {"n": len(result), "t": T, "devices": result.devices}
    if seconds and "kernel_in_memory" in RESULTS:
        extra["in_memory_kernel_over_this"] = round(RESULTS["kernel_in_memory"] * seconds
                                                    / steps, 3)
    _record(benchmark, name, steps, seconds, cpu=cpu, **extra)


@pytest.mark.parametrize("diagnostics", [True, False], ids=["diagnostics", "robustness-only"])
def test_verify_in_memory(benchmark, dataset, diagnostics):
    """`verify` on the same in-memory array (no file): its own cost over the bare kernel."""
    path, formula = dataset
    host = _in_memory(path)
    verify(formula, host[: min(_chunk(), N)], diagnostics=diagnostics)  # compile

    run = _CpuTimed(lambda: verify(formula, host, diagnostics=diagnostics))
    result = benchmark.pedantic(run, rounds=3, iterations=1, warmup_rounds=0)
    label = "diagnostics" if diagnostics else "robustness-only"
    _compare(benchmark, f"verify_in_memory[{label}]", result, len(host) * T, run)


@pytest.mark.parametrize("diagnostics", [True, False], ids=["diagnostics", "robustness-only"])
def test_verify_mmap_end_to_end(benchmark, dataset, diagnostics):
    path, formula = dataset
    # Compile for the chunk shape of the run (compilation is reported by kernel_in_memory).
    verify(formula, np.load(path, mmap_mode="r")[: min(_chunk(), N)], diagnostics=diagnostics)

    run = _CpuTimed(lambda: verify(formula, path, diagnostics=diagnostics))
    rounds = 1 if FULL else 3
    result = benchmark.pedantic(run, rounds=rounds, iterations=1, warmup_rounds=0)
    assert len(result) == N and result.summary().invalid == 0
    label = "diagnostics" if diagnostics else "robustness-only"
    _compare(benchmark, f"verify_mmap_end_to_end[{label}]", result, N * T, run)


_PEAK_PROBE = textwrap.dedent(
    """
    import json, resource, sys, time
    import numpy as np
    from stljax.language.examples import go_to_goal
    from stljax.verification.pipeline import verify


    def peak_kib():
        # VmHWM: this process's peak resident set. ru_maxrss is not used: Linux carries it over
        # from the parent through fork and exec, so it would show pytest's own peak.
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


    path, length = sys.argv[1], int(sys.argv[2])
    formula = go_to_goal(1, duration=(length - 1) * 0.1).formula()
    chunk = min(int(sys.argv[3]), int(sys.argv[4]))
    verify(formula, np.load(path, mmap_mode="r")[:chunk])  # imports and compilation
    warm = peak_kib()
    start = time.perf_counter()
    result = verify(formula, path)
    seconds = time.perf_counter() - start
    peak = peak_kib()
    print(json.dumps({"warm_kib": warm, "peak_kib": peak, "seconds": seconds, "n": len(result)}))
    """
)


def test_verify_peak_memory(benchmark, dataset):
    path, _ = dataset

    def probe():
        out = subprocess.run(
            [sys.executable, "-c", _PEAK_PROBE, str(path), str(T), str(_chunk()), str(N)],
            capture_output=True, text=True, check=True, timeout=3600,
        )
        return json.loads(out.stdout.strip().splitlines()[-1])

    report = benchmark.pedantic(probe, rounds=1, iterations=1, warmup_rounds=0)
    assert report["n"] == N
    peak_mib = report["peak_kib"] / 1024
    _record(
        benchmark, "verify_peak_memory", N * T, report["seconds"],
        peak_rss_mib=round(peak_mib, 1),
        growth_over_warm_mib=round((report["peak_kib"] - report["warm_kib"]) / 1024, 1),
        file_mib=round(os.path.getsize(path) / 2**20, 1),
    )
