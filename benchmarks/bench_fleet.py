"""Benchmark: fleet verification from Parquet files, in one process and on a Dask LocalCluster
of 1 and 2 worker processes, against the in-memory pipeline on the same data.

The fleet: ``FILES`` Parquet files, each ``PER_FILE`` Go-To-Goal trajectories of ``T`` samples
and 4 float64 channels (x, y, vx, vy) in long form (columns id, time, x, y, vx, vy; one row
group per file), verified against the paper's Go-To-Goal specification (an unbounded ``G``:
every sample is read). Every run is checked against the in-memory result, bit for bit.

Rows of the table (trajectories per second, end to end, fastest of ``ROUNDS``):

* ``read only``: `pyarrow.parquet.read_table` of every file and its channels as a NumPy
  array, nothing verified: the floor the file runs cannot beat on one process.
* ``in-memory pipeline``: `stljax.verification.pipeline.verify` on one ``(N, T, 4)`` array
  already in memory (no file): what the file runs are compared with.
* ``plain loop``: what a user writes by hand: for each file, read it, reshape, verify.
* ``stljax.verify(dir)``: our tasks, one after the other in this process.
* ``cluster, W workers``: the same tasks on a LocalCluster of W processes (started, and its
  workers' kernels compiled, before the timing).

And the scheduler overhead at several task sizes on the 2-worker cluster: one minus the
workers' busy time (the tasks' own wall time, summed) over ``W x`` the run's wall time.

Sizes: ``STLKIT_BENCH_FULL=1`` 200 files x 500 x 500 (10**5 trajectories, 1.7 GiB of
Parquet); else 8 x 50 x 201 and no cluster, so CI's plain run stays quick::

    STLKIT_BENCH_FULL=1 .venv/bin/pytest benchmarks/bench_fleet.py -s -p no:cacheprovider
"""

from __future__ import annotations

import os
import time

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import stljax
from stljax.language.examples import go_to_goal
from stljax.verification.pipeline import verify as verify_arrays

FULL = os.environ.get("STLKIT_BENCH_FULL") == "1"
FILES, PER_FILE, T = (200, 500, 500) if FULL else (8, 50, 201)
ROUNDS = 3 if FULL else 1
TASK_MIB = (1, 8, 32)
FIELDS = ("robustness", "status", "critical_time", "critical_predicate", "invalid")


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    """``(directory, formula, signals, (N, T, 4) array)``."""
    directory = tmp_path_factory.mktemp("fleet")
    example = go_to_goal(1, duration=(T - 1) * 0.1)
    arrays = []
    for f in range(FILES):
        batch = go_to_goal(PER_FILE, seed=f, duration=(T - 1) * 0.1).trajectories
        arrays.append(batch)
        names = np.repeat(np.array([f"drive-{f}-{k}" for k in range(PER_FILE)]), T)
        columns = {"id": names, "time": np.tile(np.arange(T) * 0.1, PER_FILE)}
        flat = batch.reshape(-1, batch.shape[-1])
        columns.update({name: flat[:, j] for j, name in enumerate(example.signals)})
        pq.write_table(pa.table(columns), directory / f"log{f:04}.parquet",
                       row_group_size=PER_FILE * T)
    return directory, example.formula(), example.signals, np.concatenate(arrays)


def _best(run, rounds=ROUNDS):
    """Fastest of ``rounds`` timed calls, after one untimed call (compilations, page cache)."""
    run()
    times, value = [], None
    for _ in range(rounds):
        start = time.perf_counter()
        value = run()
        times.append(time.perf_counter() - start)
    return min(times), value


def _warm(formula, path: str) -> None:
    """Run on every worker: compile the kernels for a file's chunk shape."""
    stljax.verify(formula, path)


def _check(result, reference):
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(result, name), getattr(reference, name),
                                      err_msg=name)


def test_fleet_throughput(fleet):
    from distributed import Client
    from distributed import LocalCluster

    directory, formula, signals, data = fleet
    n = data.shape[0]
    files = sorted(directory.glob("*.parquet"))
    mib = sum(f.stat().st_size for f in files) / 2**20
    rows = {}

    def read_only():
        for path in files:
            table = pq.read_table(path)
            np.stack([table.column(s).to_numpy() for s in signals], axis=1)

    def plain_loop():
        parts = []
        for path in files:
            table = pq.read_table(path)
            ids = table.column("id").to_numpy()
            values = np.stack([table.column(s).to_numpy() for s in signals], axis=1)
            parts.append(verify_arrays(formula, values.reshape(len(ids) // T, T, len(signals)),
                                       signals=signals))
        return parts

    reference = verify_arrays(formula, data, signals=signals)  # also compiles
    rows["read only"], _ = _best(read_only)
    rows["in-memory pipeline"], _ = _best(lambda: verify_arrays(formula, data, signals=signals))
    rows["plain loop"], parts = _best(plain_loop)
    np.testing.assert_array_equal(np.concatenate([p.robustness for p in parts]),
                                  reference.robustness)
    rows["stljax.verify(dir)"], here = _best(lambda: stljax.verify(formula, directory))
    _check(here, reference)
    overhead = {}
    # The quick run (CI) starts no cluster: tests/test_fleet_cluster.py covers that path.
    for workers in (1, 2) if FULL else ():
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                          dashboard_address=":0", silence_logs=50) as cluster, \
                Client(cluster) as client:
            client.run(_warm, formula, str(files[0]))  # every worker compiles, untimed
            seconds, there = _best(lambda c=client: stljax.verify(formula, directory, client=c))
            _check(there, reference)
            rows[f"cluster, {workers} worker{'s' if workers > 1 else ''}"] = seconds
            if workers == 2:
                for size in TASK_MIB:
                    busy = []
                    start = time.perf_counter()
                    stljax.verify(formula, directory, client=client,
                                  task_bytes=int(size * 2**20),
                                  on_task=lambda r, d, t, b=busy: b.append(r.seconds))
                    wall = time.perf_counter() - start
                    overhead[size] = (len(busy), 1 - sum(busy) / (workers * wall))
    kernel = rows["in-memory pipeline"]
    print(f"\nfleet: {FILES} files x {PER_FILE} trajectories x {T} samples x "
          f"{len(signals)} float64 channels = {n} trajectories, {mib:.1f} MiB of Parquet")
    print(f"{'run':<24} {'seconds':>9} {'trajectories/s':>15} {'vs in-memory':>13}")
    for name, seconds in rows.items():
        print(f"{name:<24} {seconds:>9.3f} {n / seconds:>15,.0f} {kernel / seconds:>12.2f}x")
    print("scheduler overhead on 2 workers (1 - busy / (2 x wall)):" if overhead else "")
    for size, (tasks, share) in overhead.items():
        print(f"  tasks of {size:g} MiB: {tasks} tasks, overhead {100 * share:.1f}%")
    assert all(seconds > 0 for seconds in rows.values())
