"""Trajectory files for stljax.verify: NPY (memory-mapped), NPZ, CSV, errors, bounded memory."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from stljax.language.formula import Predicate
from stljax.language.formula import always
from stljax.language.formula import eventually
from stljax.verification.pipeline import verify
from stljax.verification.trajectories import ArraySource
from stljax.verification.trajectories import TrajectoryFileError
from stljax.verification.trajectories import _underlying_mmap
from stljax.verification.trajectory_files import NpzSource
from stljax.verification.trajectory_files import open_trajectories
from stljax.verification.trajectory_files import read_csv

SPEC = always(Predicate((0,), (1.0,), -1.0)) & eventually(Predicate((1,), (1.0,), 0.0), 1, 3)


def _same(a, b):
    for name in ("robustness", "status", "critical_time", "critical_predicate", "invalid"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.fixture
def batch():
    rng = np.random.default_rng(0)
    signals = rng.normal(size=(20, 8, 3))
    signals[4, 2, 1] = np.nan
    return signals


def test_npy_round_trip_is_memory_mapped(tmp_path, batch):
    path = tmp_path / "batch.npy"
    np.save(path, batch)
    opened = open_trajectories(path)
    assert isinstance(opened.source, ArraySource)
    assert isinstance(opened.source.array, np.memmap)
    assert _underlying_mmap(opened.source.array) is not None
    _same(verify(SPEC, path, chunk=3), verify(SPEC, batch))
    _same(verify(SPEC, np.load(path, mmap_mode="r"), chunk=7), verify(SPEC, batch))


def test_float32_file_stays_float32(tmp_path, batch):
    path = tmp_path / "batch32.npy"
    np.save(path, batch.astype(np.float32))
    source = open_trajectories(path).source
    assert source.dtype == np.float32
    block = source.read(np.arange(2, 5), 4)
    assert block.data.dtype == np.float32 and block.data.shape == (3, 4, 3)
    _same(verify(SPEC, path), verify(SPEC, batch.astype(np.float32)))


def test_copy_on_write_memmap_pages_are_not_dropped(tmp_path, batch):
    path = tmp_path / "batch.npy"
    np.save(path, batch)
    changed = np.load(path, mmap_mode="c")
    changed[0] = 5.0  # in memory only
    assert _underlying_mmap(changed) is None
    result = verify(SPEC, changed, chunk=2)
    assert result.robustness[0] == 5.0  # min(G: 5 + 1, F: 5) from the changed values
    np.testing.assert_array_equal(changed[0], 5.0)  # the change survived the read


def test_npz_one_array_per_trajectory(tmp_path):
    rng = np.random.default_rng(1)
    items = {f"run{i}": rng.normal(size=(int(rng.integers(2, 9)), 3)) for i in range(12)}
    items["run5"][1, 0] = np.inf
    path = tmp_path / "ragged.npz"
    np.savez(path, **items)
    source = open_trajectories(path).source
    assert isinstance(source, NpzSource)
    assert source.ids == tuple(items)
    result = verify(SPEC, path, chunk=4)
    _same(result, verify(SPEC, list(items.values())))
    assert result.ids == tuple(items)
    assert result.label(5) == "run5"


def test_npz_stacked_array_is_streamed(tmp_path, batch):
    for save in (np.savez, np.savez_compressed):
        path = tmp_path / f"stacked_{save.__name__}.npz"
        save(path, trajectories=batch)
        source = open_trajectories(path).source
        assert source.ids is None and len(source) == 20
        _same(verify(SPEC, path, chunk=3), verify(SPEC, batch))


def test_npz_member_that_is_not_a_trajectory_is_invalid_not_fatal(tmp_path, batch):
    path = tmp_path / "mixed.npz"
    np.savez(path, a=batch[0], b=np.array(["x", "y"]), c=batch[1])
    result = verify(SPEC, path)
    assert result.status.tolist()[1] == 3 and "not a numeric" in result.reason(1)
    assert result.status[0] != 3 and result.status[2] != 3


def _write_csv(path, batch, ids=None, header=("id", "t", "x", "y", "z"), dt=0.1):
    lines = [",".join(header)]
    for i, trajectory in enumerate(batch):
        for k, row in enumerate(trajectory):
            name = ids[i] if ids is not None else f"traj{i}"
            lines.append(",".join([name, repr(round(k * dt, 10))] + [repr(float(v)) for v in row]))
    path.write_text("\n".join(lines) + "\n")


def test_csv_round_trip(tmp_path, batch):
    path = tmp_path / "batch.csv"
    _write_csv(path, batch)
    opened = open_trajectories(path, dt=0.1)
    assert opened.signals == ("x", "y", "z")
    assert opened.source.ids == tuple(f"traj{i}" for i in range(20))
    _same(verify(SPEC, opened.source, chunk=6), verify(SPEC, batch))


def test_csv_column_selection_and_interleaved_rows(tmp_path):
    path = tmp_path / "mixed.csv"
    path.write_text(
        "run,time,x,y,speed\n"
        "a,0,1,2,3\nb,0,10,20,30\na,1,4,5,6\nb,1,40,50,60\n"
    )
    opened = read_csv(path, signals=["speed", "x"], id_column="run")
    assert opened.signals == ("speed", "x")
    block = opened.source.read(np.array([0, 1]), 2)
    np.testing.assert_array_equal(block.data, [[[3, 1], [6, 4]], [[30, 10], [60, 40]]])


def test_csv_missing_value_makes_the_trajectory_invalid(tmp_path):
    path = tmp_path / "gap.csv"
    path.write_text("id,t,x,y\na,0,1,1\na,1,,1\na,2,1,1\na,3,1,1\nb,0,1,1\nb,1,1,1\nb,2,1,1\n"
                    "b,3,1,1\n")
    result = verify(SPEC, path)
    assert result.reason(0) == "NaN sample at step 1, channel 0"
    assert result.status[1] == 0


@pytest.mark.parametrize(
    ("text", "kwargs", "row", "column", "message"),
    [
        ("", {}, None, None, "the file is empty"),
        ("id,t\n", {}, 1, None, "no channel column"),
        ("1,2,3\n4,5,6\n", {}, 1, None, "must be a header"),
        ("id,t,x,x\n", {}, 1, None, r"named more than once: \['x'\]"),
        ("id,t,x\n", {}, 2, None, "no data rows"),
        ("id,t,x\na,0,1\na,1\n", {}, 3, None, "expected 3 fields like the header, got 2"),
        ("id,t,x\na,0,1\na,1,abc\n", {}, 3, "x", "not a number: 'abc'"),
        ("id,t,x\na,0,1\na,,1\n", {}, 3, "t", "empty cell"),
        ("id,t,x\na,0,1\na,oops,1\n", {}, 3, "t", "not a number: 'oops'"),
        ("id,t,x\na,0,1\na,0,2\n", {}, 3, "t", "does not increase"),
        ("id,t,x\na,0,1\na,1,2\na,3,3\n", {}, 4, "t", "evenly spaced"),
        ("id,t,x\na,0,1\na,0.2,2\n", {"dt": 0.1}, 3, "t", r"differs from dt = 0\.1"),
        ("id,t,x\n,0,1\n", {}, 2, "id", "empty trajectory id"),
        ("id,t,x\na,0,1\n", {"signals": ["y"]}, 1, "y", "no such channel column"),
        ("id,t,x\na,0,1\na,inf,2\n", {}, 3, "t", "time must be finite"),
    ],
)
def test_csv_errors_name_the_row_and_column(tmp_path, text, kwargs, row, column, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(TrajectoryFileError, match=message) as info:
        read_csv(path, **kwargs)
    assert info.value.row == row and info.value.column == column
    assert str(info.value).startswith(str(path))
    if row is not None:
        assert f"row {row}" in str(info.value)


def test_file_errors(tmp_path):
    with pytest.raises(TrajectoryFileError, match="no such file"):
        open_trajectories(tmp_path / "missing.npy")
    with pytest.raises(TrajectoryFileError, match="unknown trajectory format '.txt'"):
        open_trajectories(tmp_path / "x.txt")
    (tmp_path / "dir.npy").mkdir()
    with pytest.raises(TrajectoryFileError, match="is a directory"):
        open_trajectories(tmp_path / "dir.npy")
    (tmp_path / "junk.npy").write_bytes(b"not numpy")
    with pytest.raises(TrajectoryFileError, match="not a readable .npy array"):
        open_trajectories(tmp_path / "junk.npy")
    np.save(tmp_path / "flat.npy", np.zeros((5, 3)))
    with pytest.raises(TrajectoryFileError, match=r"shape \(N, T, n\), got shape \(5, 3\)"):
        open_trajectories(tmp_path / "flat.npy")
    np.save(tmp_path / "text.npy", np.full((2, 3, 1), "a"))
    with pytest.raises(TrajectoryFileError, match="must hold real numbers"):
        open_trajectories(tmp_path / "text.npy")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(TrajectoryFileError, match="not a readable .npz archive"):
        open_trajectories(tmp_path / "junk.npz")
    np.savez(tmp_path / "two3d.npz", a=np.zeros((2, 3, 1)), b=np.zeros((3, 1)))
    with pytest.raises(TrajectoryFileError, match="member 'a' is 3-D") as info:
        open_trajectories(tmp_path / "two3d.npz")
    assert info.value.column == "a"
    (tmp_path / "latin.csv").write_bytes(b"id,t,x\n\xff,0,1\n")
    with pytest.raises(TrajectoryFileError, match="not a UTF-8 text file"):
        open_trajectories(tmp_path / "latin.csv")


def test_truncated_npy_file_is_an_error(tmp_path, batch):
    path = tmp_path / "cut.npy"
    np.save(path, batch)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(TrajectoryFileError, match="not a readable .npy array"):
        open_trajectories(path)


def test_memory_mapped_file_larger_than_the_chunk(tmp_path):
    rng = np.random.default_rng(7)
    path = tmp_path / "big.npy"
    mapped = np.lib.format.open_memmap(path, mode="w+", dtype=np.float32, shape=(3000, 40, 3))
    for lo in range(0, 3000, 500):
        mapped[lo : lo + 500] = rng.normal(size=(500, 40, 3))
    mapped.flush()
    del mapped
    in_memory = np.load(path)
    chunk = 128  # 128 * 40 * 3 * 4 bytes = 60 KiB per chunk, the file is 1.4 MiB
    _same(verify(SPEC, path, chunk=chunk), verify(SPEC, in_memory))


_MEMORY_PROBE = textwrap.dedent(
    """
    import json, resource, sys
    import numpy as np
    from stljax.language.formula import Predicate, always, eventually
    from stljax.verification.pipeline import verify


    def peak_kib():
        # VmHWM: this process's peak resident set. ru_maxrss is not used: Linux carries it over
        # from the parent through fork and exec, so it would show pytest's own peak.
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


    path, small = sys.argv[1], sys.argv[2]
    spec = always(Predicate((0,), (1.0,), -9.0)) & eventually(Predicate((1,), (1.0,), 0.0), 5, 9)
    verify(spec, small, chunk=1024)  # imports, compilation, buffers: the baseline
    before = peak_kib()
    result = verify(spec, path, chunk=1024)
    after = peak_kib()
    print(json.dumps({"before_kib": before, "after_kib": after, "n": len(result)}))
    """
)


@pytest.mark.slow
def test_streaming_memory_is_bounded_by_the_chunk_not_the_file(tmp_path):
    n, length, width = 40_960, 200, 4  # 131 MB of float32; chunks of 1024 are 3.3 MB
    path, small = tmp_path / "large.npy", tmp_path / "small.npy"
    mapped = np.lib.format.open_memmap(path, mode="w+", dtype=np.float32,
                                       shape=(n, length, width))
    rng = np.random.default_rng(0)
    for lo in range(0, n, 4096):
        mapped[lo : lo + 4096] = rng.normal(size=(4096, length, width))
    mapped.flush()
    del mapped
    np.save(small, np.zeros((3072, length, width), np.float32))
    size_kib = os.path.getsize(path) / 1024
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    out = subprocess.run(
        [sys.executable, "-c", _MEMORY_PROBE, str(path), str(small)],
        capture_output=True, text=True, check=True, env=env, timeout=300,
    )
    probe = json.loads(out.stdout.strip().splitlines()[-1])
    assert probe["n"] == n
    growth = probe["after_kib"] - probe["before_kib"]
    # Without page release the resident set would grow by the whole file (131 MB).
    assert growth < 0.25 * size_kib, (growth, size_kib)
