"""stljax.verify on a real Dask cluster (a LocalCluster of worker processes): the same numbers
as one process, bit for bit, for tables, arrays, lists and .npy files, and a worker killed
mid-run loses nothing and is reported."""

from __future__ import annotations

import os
import signal

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from distributed import Client
from distributed import LocalCluster

import stljax
from stljax.fleet.cluster import ClusterError
from stljax.fleet.cluster import parse_cluster
from stljax.language.parser import parse
from stljax.verification.pipeline import verify as verify_arrays

SIGNALS = ("x", "y")
SPEC = parse("G[0,3](x >= -1) & F[1,4](y > 0)", signals=SIGNALS)
FIELDS = ("robustness", "status", "critical_time", "critical_predicate", "invalid",
          "invalid_step", "invalid_channel", "lengths", "channels")


def _same(result, reference):
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(result, name), getattr(reference, name),
                                      err_msg=name)
    assert np.array_equal(np.signbit(result.robustness), np.signbit(reference.robustness))


def _cluster(workers=2):
    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                        dashboard_address=":0", silence_logs=50)


@pytest.fixture(scope="module")
def client():
    with _cluster() as cluster, Client(cluster) as client:
        yield client


def _write_fleet(directory, rng, files=12, per_file=20, dtype=np.float64):
    arrays, ids = [], []
    for f in range(files):
        part = [rng.normal(size=(int(rng.integers(6, 14)), 2)).astype(dtype)
                for _ in range(per_file)]
        part[0][2, 1] = np.nan if f == 3 else part[0][2, 1]
        names = [f"f{f}-{k}" for k in range(per_file)]
        rows = [len(a) for a in part]
        pq.write_table(pa.table({
            "id": np.repeat(np.asarray(names), rows),
            "time": np.concatenate([np.arange(r) * 0.1 for r in rows]),
            "x": np.concatenate(part)[:, 0], "y": np.concatenate(part)[:, 1],
        }), directory / f"drive{f:03}.parquet", row_group_size=50)
        arrays += part
        ids += names
    return arrays, ids


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_tables_on_a_cluster_equal_one_process(client, tmp_path, dtype):
    rng = np.random.default_rng(0)
    arrays, ids = _write_fleet(tmp_path, rng, dtype=dtype)
    here = stljax.verify(SPEC, tmp_path, task_bytes=3000)
    seen = []
    there = stljax.verify(SPEC, tmp_path, task_bytes=3000, client=client,
                          on_task=lambda r, done, total: seen.append((r.key, done, total)))
    _same(there, here)
    _same(there, verify_arrays(SPEC, arrays))
    assert there.ids == here.ids == tuple(ids) and there.files == here.files
    assert there.dtype == dtype
    assert sorted(k for k, _, _ in seen) == list(range(len(seen))) and len(seen) > 4
    assert [d for _, d, _ in seen] == list(range(1, len(seen) + 1))
    # Each worker compiles once per chunk shape (a few powers of two), not once per task.
    pids = {pid: address for address, pid in client.run(os.getpid).items()}
    ran: dict[str, int] = {}

    def count(result, done, total):
        address = pids[int(result.worker.rsplit(":", 1)[1])]
        ran[address] = ran.get(address, 0) + 1

    for _ in range(2):
        stljax.verify(SPEC, tmp_path, task_bytes=3000, client=client, on_task=count)
    compiled = client.run(_compiled)
    assert all(compiled[a] <= 8 < ran[a] for a in ran), (compiled, ran)


def _compiled() -> int:
    """JAX compilations of the verify kernel in this (worker) process."""
    from stljax.verification.pipeline import _chunk_kernel

    return _chunk_kernel._cache_size()


def test_arrays_lists_and_npy_files_on_a_cluster(client, tmp_path):
    rng = np.random.default_rng(1)
    batch = rng.normal(size=(300, 12, 2))
    batch[7, 3, 0] = np.inf
    reference = verify_arrays(SPEC, batch)
    _same(stljax.verify(SPEC, batch, client=client, task_bytes=4000), reference)
    np.save(tmp_path / "batch.npy", batch)
    _same(stljax.verify(SPEC, tmp_path / "batch.npy", client=client, task_bytes=4000),
          reference)
    ragged = [rng.normal(size=(int(rng.integers(3, 15)), 2)) for _ in range(50)]
    _same(stljax.verify(SPEC, ragged, client=client, task_bytes=500),
          verify_arrays(SPEC, ragged))
    with pytest.raises(ValueError, match="read .csv files in one process"):
        (tmp_path / "a.csv").write_text("x,y\n1,2\n")
        stljax.verify(SPEC, tmp_path / "a.csv", client=client)


def test_a_worker_killed_mid_run_loses_nothing(tmp_path):
    rng = np.random.default_rng(2)
    arrays, ids = _write_fleet(tmp_path, rng, files=24, per_file=24)
    reference = stljax.verify(SPEC, tmp_path, task_bytes=3000)
    with _cluster() as cluster, Client(cluster) as client:
        client.wait_for_workers(2)
        pids = client.run(os.getpid)
        killed = []

        def kill_one(result, done, total):
            if not killed:
                busy = {a for a, keys in client.processing().items() if keys}
                address = sorted(busy)[0] if busy else sorted(pids)[0]
                os.kill(pids[address], signal.SIGKILL)
                killed.append(address)

        result = stljax.verify(SPEC, tmp_path, task_bytes=3000, client=client,
                               on_task=kill_one)
    _same(result, reference)
    assert result.ids == tuple(ids)
    lost = [note for note in result.notes if "left during the run" in note]
    assert len(lost) == 1 and killed[0] in lost[0] and "recomputed" in lost[0]



@pytest.mark.parametrize("text, expected", [
    ("local", ("local", os.cpu_count() or 1)),
    ("local:3", ("local", 3)),
    ("tcp://10.0.0.1:8786", ("scheduler", "tcp://10.0.0.1:8786")),
])
def test_cluster_addresses(text, expected):
    assert parse_cluster(text) == expected


@pytest.mark.parametrize("text", ["local:0", "local:x", "mycluster", "tcp://"])
def test_bad_cluster_addresses(text):
    with pytest.raises(ClusterError, match="--cluster"):
        parse_cluster(text)
