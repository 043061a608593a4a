"""Tables for stljax.verify (stljax.fleet): Parquet files, directories and globs, Arrow and
pandas, long and wide form, split row groups, time checks, bad input per trajectory, and the
same numbers as the in-memory pipeline on every layout (one process: tests/test_fleet_cluster.py
runs the same on a Dask cluster)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from helpers import examples
from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st

import stljax
from stljax.errors import TrajectoryFileError
from stljax.fleet import TableLayout
from stljax.fleet import open_tables
from stljax.fleet.run import table_tasks
from stljax.language.parser import parse
from stljax.verification.pipeline import verify as verify_arrays
from stljax.verification.results import Invalid
from stljax.verification.results import Status

SIGNALS = ("x", "y")
SPEC = parse("G[0,3](x >= -1) & F[1,4](y > 0)", signals=SIGNALS)
FIELDS = ("robustness", "status", "critical_time", "critical_predicate", "invalid")


def _same(result, reference):
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(result, name), getattr(reference, name),
                                      err_msg=name)
    for name in ("robustness",):  # bit for bit, signs of zeros included
        assert np.array_equal(np.signbit(getattr(result, name)),
                              np.signbit(getattr(reference, name)))


def _long(arrays, ids, dt=0.1, *, dtype=np.float64, t0=0.0):
    """A long table: one row per sample."""
    rows = [len(a) for a in arrays]
    data = np.concatenate(arrays).astype(dtype) if arrays else np.zeros((0, 2), dtype)
    return pa.table({
        "id": np.repeat(np.asarray(ids, dtype=object), rows).astype(str),
        "time": np.concatenate([t0 + np.arange(r) * dt for r in rows]),
        "x": data[:, 0], "y": data[:, 1],
    })


def _fleet(rng, n=12, lengths=(8, 12)):
    arrays = [rng.normal(size=(int(rng.integers(*lengths)), 2)) for _ in range(n)]
    return arrays, [f"drive-{k}" for k in range(n)]


def test_one_parquet_file_equals_the_arrays(tmp_path):
    rng = np.random.default_rng(0)
    arrays, ids = _fleet(rng)
    pq.write_table(_long(arrays, ids), tmp_path / "fleet.parquet")
    result = stljax.verify(SPEC, tmp_path / "fleet.parquet")
    _same(result, verify_arrays(SPEC, arrays))
    assert result.ids == tuple(ids) and result.files is None
    assert any("dt = 0.1 s inferred" in note for note in result.notes)
    assert result.dtype == np.float64


def test_directory_and_glob_of_files_in_path_order(tmp_path):
    rng = np.random.default_rng(1)
    arrays, ids = _fleet(rng, n=9)
    (tmp_path / "logs" / "b").mkdir(parents=True)
    parts = [(tmp_path / "logs" / "a.parquet", slice(0, 4)),
             (tmp_path / "logs" / "b" / "c.parquet", slice(4, 9))]
    for path, part in parts:
        pq.write_table(_long(arrays[part], ids[part]), path)
    (tmp_path / "logs" / "notes.txt").write_text("not a table")
    reference = verify_arrays(SPEC, arrays)
    for source in (tmp_path / "logs", str(tmp_path / "logs" / "**" / "*.parquet")):
        result = stljax.verify(SPEC, source)
        _same(result, reference)
        assert result.files == ("a.parquet",) * 4 + (str(parts[1][0].relative_to(
            tmp_path / "logs")),) * 5
        assert result.label(0) == "a.parquet:drive-0"


def test_one_file_per_drive_without_an_id_column(tmp_path):
    rng = np.random.default_rng(2)
    arrays, _ = _fleet(rng, n=3)
    for k, array in enumerate(arrays):
        table = _long([array], ["-"]).drop(["id"])
        pq.write_table(table, tmp_path / f"drive{k}.parquet")
        if k == 2:  # a file of several row groups is still one trajectory, read whole
            pq.write_table(table, tmp_path / f"drive{k}.parquet", row_group_size=3)
    result = stljax.verify(SPEC, tmp_path, task_bytes=100)
    _same(result, verify_arrays(SPEC, arrays))
    assert result.ids == ("drive0.parquet", "drive1.parquet", "drive2.parquet")


def test_pandas_and_arrow_tables(tmp_path):
    rng = np.random.default_rng(3)
    arrays, ids = _fleet(rng)
    table = _long(arrays, ids)
    reference = verify_arrays(SPEC, arrays)
    _same(stljax.verify(SPEC, table), reference)
    _same(stljax.verify(SPEC, table.to_pandas()), reference)
    _same(stljax.verify(SPEC, table.to_batches(max_chunksize=10**6)[0]), reference)


def test_columns_are_matched_by_name_not_position():
    rng = np.random.default_rng(4)
    arrays, ids = _fleet(rng)
    table = _long(arrays, ids)
    shuffled = table.select(["y", "time", "x", "id"]).append_column(
        "speed", pa.array(np.ones(table.num_rows)))
    reference = verify_arrays(SPEC, arrays)
    _same(stljax.verify(SPEC, shuffled, signals=SIGNALS), reference)
    with pytest.raises(ValueError, match="parsed with signals x, y but the columns named are x, z"):
        stljax.verify(SPEC, shuffled, signals=("x", "z"))
    with pytest.raises(TrajectoryFileError, match="column 'z'"):
        stljax.verify(parse("s[0] > 0"), shuffled, signals=("x", "z"))


def test_the_formulas_own_signal_names_pick_the_columns():
    rng = np.random.default_rng(15)
    arrays, ids = _fleet(rng)
    table = _long(arrays, ids).select(["id", "time", "y", "x"])
    noisy = table.append_column("speed", pa.array(np.full(table.num_rows, np.nan)))
    result = stljax.verify(SPEC, noisy)  # SPEC was parsed with signals x, y: read by name
    _same(result, verify_arrays(SPEC, arrays))
    with pytest.raises(ValueError, match="parsed with signals x, y but the columns named"):
        stljax.verify(SPEC, noisy, signals=("y", "x"))
    unnamed = parse("G[0,3](s[0] >= -1) & F[1,4](s[1] > 0)")  # channels by index
    by_order = stljax.verify(unnamed, table.select(["id", "time", "x", "y"]))
    _same(by_order, verify_arrays(unnamed, arrays))
    assert any("in the table's column order" in note for note in by_order.notes)


def test_interleaved_rows_within_a_table():
    rng = np.random.default_rng(5)
    arrays, ids = _fleet(rng, n=5, lengths=(10, 11))
    table = _long(arrays, ids)
    order = np.argsort(np.tile(np.arange(10), 5) * 10 + np.repeat(np.arange(5), 10),
                       kind="stable")  # samples of the five drives taken in turn
    result = stljax.verify(SPEC, table.take(order))
    _same(result, verify_arrays(SPEC, arrays))
    assert result.ids == tuple(ids)


def test_float32_columns_stay_float32_and_a_mix_is_float64(tmp_path):
    rng = np.random.default_rng(6)
    arrays, ids = _fleet(rng)
    single = _long(arrays, ids, dtype=np.float32)
    result = stljax.verify(SPEC, single)
    assert result.dtype == np.float32
    _same(result, verify_arrays(SPEC, [a.astype(np.float32) for a in arrays]))
    mixed = single.set_column(2, "x", pa.array(single.column("x").to_numpy().astype(np.float64)))
    assert stljax.verify(SPEC, mixed).dtype == np.float64
    pq.write_table(single, tmp_path / "a.parquet")
    pq.write_table(_long(arrays, ids), tmp_path / "b.parquet")
    assert open_tables(tmp_path).dtype == np.float64  # one float64 file: never narrowed
    ints = pa.table({"id": ["a"] * 6, "time": np.arange(6.0), "x": np.arange(6),
                     "y": np.arange(6)})
    assert stljax.verify(SPEC, ints).dtype == np.float64


def test_timestamps_are_seconds():
    rng = np.random.default_rng(7)
    arrays, ids = _fleet(rng, n=3)
    table = _long(arrays, ids, dt=0.25)
    stamps = pa.array((table.column("time").to_numpy() * 1e9).astype("int64"),
                      pa.timestamp("ns"))
    timed = table.set_column(1, "time", stamps)
    tables = open_tables(timed)
    assert tables.dt == 0.25
    _same(stljax.verify(SPEC, timed), verify_arrays(SPEC, arrays))


def test_large_files_are_split_into_row_group_pieces(tmp_path):
    rng = np.random.default_rng(8)
    arrays, ids = _fleet(rng, n=40, lengths=(5, 30))
    path = tmp_path / "big.parquet"
    pq.write_table(_long(arrays, ids), path, row_group_size=37)  # trajectories span groups
    tables = open_tables(path, piece_bytes=2000)
    assert sum(p.row_groups is not None for p in tables.pieces) > 5
    result = stljax.verify(SPEC, path, task_bytes=2000)
    _same(result, verify_arrays(SPEC, arrays))
    assert result.ids == tuple(ids)


@settings(max_examples=examples(25), deadline=None)
@given(data=st.data())
def test_any_layout_gives_the_arrays_numbers(tmp_path_factory, data):
    """Random fleets, row groups, pieces, tasks, interleaving and NaN: the same result as the
    in-memory pipeline on the arrays, bit for bit, in float32 and float64."""
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    n = data.draw(st.integers(1, 30))
    dtype = data.draw(st.sampled_from([np.float32, np.float64]))
    arrays, ids = _fleet(rng, n=n, lengths=(1, 25))
    arrays = [a.astype(dtype) for a in arrays]
    if data.draw(st.booleans()):
        k = int(rng.integers(n))
        if arrays[k].size:
            arrays[k][rng.integers(len(arrays[k])), int(rng.integers(2))] = np.nan
    files = data.draw(st.integers(1, 3))
    cuts = sorted(rng.choice(np.arange(1, n), size=min(files - 1, n - 1), replace=False)) if (
        n > 1) else []
    bounds = [0, *cuts, n]
    directory = tmp_path_factory.mktemp("fleet")
    task_bytes = data.draw(st.sampled_from([500, 4000, 10**8]))
    interleave = task_bytes == 10**8 and data.draw(st.booleans())  # files read whole
    for k, (lo, hi) in enumerate(zip(bounds, bounds[1:], strict=False)):
        table = _long(arrays[lo:hi], ids[lo:hi], dtype=dtype)
        if interleave:  # rows of the drives mixed, each drive's in order
            slots = np.concatenate([np.cumsum(rng.random(len(a))) for a in arrays[lo:hi]])
            table = table.take(np.argsort(slots, kind="stable"))
        pq.write_table(table, directory / f"part{k}.parquet",
                       row_group_size=data.draw(st.integers(1, 60)))
    result = stljax.verify(SPEC, directory, task_bytes=task_bytes, layout=TableLayout(dt=0.1))
    if interleave:  # trajectories come in the order of their first row, file by file
        first = [list(dict.fromkeys(pq.read_table(directory / f"part{k}.parquet")
                                    .column("id").to_pylist())) for k in range(len(bounds) - 1)]
        order = [ids.index(name) for names in first for name in names]
        arrays, ids = [arrays[k] for k in order], [ids[k] for k in order]
    _same(result, verify_arrays(SPEC, arrays))
    assert result.ids == tuple(ids)


def test_wide_tables_one_row_per_trajectory(tmp_path):
    rng = np.random.default_rng(9)
    arrays, ids = _fleet(rng, n=6)
    table = pa.table({
        "trajectory": ids,
        "t": [list(np.arange(len(a)) * 0.5) for a in arrays],
        "x": [list(a[:, 0]) for a in arrays],
        "y": [list(a[:, 1]) for a in arrays],
    })
    pq.write_table(table, tmp_path / "wide.parquet", row_group_size=4)
    result = stljax.verify(SPEC, tmp_path / "wide.parquet", task_bytes=100)
    _same(result, verify_arrays(SPEC, arrays))
    assert result.ids == tuple(ids)
    assert open_tables(table).dt == 0.5 and open_tables(table).wide
    short = table.set_column(3, "y", pa.array([list(a[:-1, 1]) for a in arrays]))
    bad = stljax.verify(SPEC, short)
    assert (bad.invalid == Invalid.BAD_INPUT).all()
    assert "column 'y' has" in bad.reason(0)


def test_a_trajectory_out_of_step_is_invalid_with_its_row():
    rng = np.random.default_rng(10)
    arrays, ids = _fleet(rng, n=4, lengths=(10, 11))
    table = _long(arrays, ids)
    times = table.column("time").to_numpy().copy()
    times[13] += 0.05  # drive-1, its 4th sample
    times[25] = times[24]  # drive-2 stands still
    result = stljax.verify(SPEC, table.set_column(1, "time", pa.array(times)))
    assert result.status.tolist() == [verify_arrays(SPEC, arrays[:1]).status[0],
                                      Status.INVALID, Status.INVALID,
                                      verify_arrays(SPEC, arrays[3:]).status[0]]
    assert result.reason(1) == ("bad input: time step 0.15 s at row 13 differs from dt = 0.1 s;"
                                " samples must be evenly spaced")
    assert "does not increase" in result.reason(2) and "(row 25)" in result.reason(2)
    _same(stljax.verify(SPEC, table.take([0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 30, 31, 32, 33, 34,
                                          35, 36, 37, 38, 39])),
          verify_arrays(SPEC, [arrays[0], arrays[3]]))


def test_a_null_id_is_bad_input(tmp_path):
    table = pa.table({"id": pa.array(["a"] * 6 + [None] * 6 + ["b"] * 6),
                      "time": np.tile(np.arange(6.0), 3), "x": np.ones(18), "y": np.ones(18)})
    pq.write_table(table, tmp_path / "nulls.parquet")
    for source in (table, tmp_path / "nulls.parquet"):
        result = stljax.verify(SPEC, source)
        assert result.ids == ("a", "", "b")
        assert result.status.tolist() == [Status.SATISFIED, Status.INVALID, Status.SATISFIED]
        assert result.reason(1) == "bad input: empty trajectory id (row 6)"


def test_a_missing_value_is_a_nan_sample():
    table = pa.table({"id": ["a"] * 6, "time": np.arange(6.0),
                      "x": pa.array([1.0, 2, None, 1, 1, 1]), "y": np.ones(6)})
    result = stljax.verify(SPEC, table)
    assert result.invalid[0] == Invalid.NAN and result.reason(0) == (
        "NaN sample at step 2, channel 0 (x)")


def test_a_bad_file_fails_its_own_trajectories_not_the_run(tmp_path):
    rng = np.random.default_rng(11)
    arrays, ids = _fleet(rng, n=6)
    pq.write_table(_long(arrays[:3], ids[:3]), tmp_path / "a.parquet")
    pq.write_table(_long(arrays[3:], ids[3:]).drop(["y"]), tmp_path / "b.parquet")
    (tmp_path / "c.parquet").write_bytes(b"PAR1 this is not a parquet file")
    result = stljax.verify(SPEC, tmp_path)
    _same(verify_arrays(SPEC, arrays[:3]), _subset(result, slice(0, 3)))
    assert result.ids[3:] == ("drive-3", "drive-4", "drive-5", "c.parquet")
    assert (result.invalid[3:] == Invalid.BAD_INPUT).all()
    assert "column 'y': no such column" in result.reason(3)
    assert "not a readable Parquet file" not in result.reason(6)
    assert result.reason(6).startswith("bad input: cannot read the file")
    assert result.summary().invalid_reasons == {"bad input": 4}


def _subset(result, part):
    class View:
        pass

    view = View()
    for name in FIELDS:
        setattr(view, name, getattr(result, name)[part])
    return view


def test_rows_of_a_trajectory_split_across_pieces_are_reported(tmp_path):
    rng = np.random.default_rng(12)
    arrays, ids = _fleet(rng, n=6, lengths=(10, 11))
    table = _long(arrays, ids)
    order = np.r_[0:5, 10:60, 5:10]  # drive-0's last five rows come at the end of the file
    path = tmp_path / "out-of-order.parquet"
    pq.write_table(table.take(order), path, row_group_size=10)
    result = stljax.verify(SPEC, path, task_bytes=1000)
    assert result.ids.count("drive-0") == 2
    bad = [i for i, name in enumerate(result.ids) if name == "drive-0"]
    for i in bad:
        assert result.invalid[i] == Invalid.BAD_INPUT
        assert "not consecutive" in result.reason(i) and "rows 0, 55" in result.reason(i)
    # read whole, the file is one piece: its rows are gathered
    _same(stljax.verify(SPEC, path), verify_arrays(SPEC, arrays))


@pytest.mark.parametrize("table, message", [
    (pa.table({"id": ["a"], "x": [1.0], "y": ["s"]}), "channel column holds string"),
    (pa.table({"id": ["a"], "time": [0.0], "t": [0.0], "x": [1.0]}), "could both be the time"),
    (pa.table({"id": ["a"], "time": [0.0]}), "no numeric channel column"),
    (pa.table({"id": ["a"], "x": [[1.0]], "y": [1.0]}), "a table is long"),
    (pa.table({"id": ["a"], "time": [[0.0]], "x": [1.0], "y": [1.0]}), "time column is a list"),
])
def test_bad_tables_are_one_clear_error(table, message):
    signals = ("x", "y") if "y" in table.column_names else None
    with pytest.raises(TrajectoryFileError, match=message):
        open_tables(table, TableLayout(signals=signals))


def test_missing_inputs_are_one_clear_error(tmp_path):
    with pytest.raises(TrajectoryFileError, match="no such file"):
        open_tables(tmp_path / "none.parquet")
    with pytest.raises(TrajectoryFileError, match="holds no .parquet"):
        open_tables(tmp_path)
    with pytest.raises(TrajectoryFileError, match="no file matches"):
        open_tables(str(tmp_path / "*.parquet"))
    (tmp_path / "x.parquet").write_bytes(b"garbage")
    with pytest.raises(TrajectoryFileError, match="not a readable Parquet file"):
        open_tables(tmp_path)
    with pytest.raises(ValueError, match="task_bytes"):
        stljax.verify(SPEC, tmp_path, task_bytes=0)


def test_small_files_are_packed_into_tasks(tmp_path):
    rng = np.random.default_rng(13)
    arrays, ids = _fleet(rng, n=20)
    for k in range(20):
        pq.write_table(_long(arrays[k:k + 1], ids[k:k + 1]), tmp_path / f"d{k:02}.parquet")
    tables = open_tables(tmp_path)
    tasks = table_tasks(tables, task_bytes=2000)
    assert 1 < len(tasks) < 20 and sum(len(t.pieces) for t in tasks) == 20
    _same(stljax.verify(SPEC, tmp_path, task_bytes=2000), verify_arrays(SPEC, arrays))


def test_dataframe_with_pandas_types():
    frame = pd.DataFrame({"trajectory": pd.Categorical(["a"] * 6 + ["b"] * 6),
                          "time": pd.to_timedelta(np.tile(np.arange(6), 2), unit="s"),
                          "x": np.arange(12.0), "y": np.ones(12)})
    result = stljax.verify(SPEC, frame)
    assert result.ids == ("a", "b")
    _same(result, verify_arrays(SPEC, [frame[["x", "y"]].to_numpy()[:6],
                                       frame[["x", "y"]].to_numpy()[6:]]))


_MEMORY_PROBE = textwrap.dedent(
    """
    import json, sys
    import stljax
    from stljax.language.parser import parse

    def peak_kib():  # VmHWM: this process's peak resident set (not inherited, unlike ru_maxrss)
        with open("/proc/self/status") as status:
            return next(int(line.split()[1]) for line in status if line.startswith("VmHWM:"))

    path, small = sys.argv[1], sys.argv[2]
    spec = parse("G(x >= -9) & F[5,9](y > 0)", signals=["x", "y", "vx", "vy"])
    stljax.verify(spec, small, task_bytes=4 * 2**20)  # imports, compilation: the baseline
    before = peak_kib()
    result = stljax.verify(spec, path, task_bytes=4 * 2**20)
    print(json.dumps({"before_kib": before, "after_kib": peak_kib(), "n": len(result)}))
    """
)


@pytest.mark.slow
def test_memory_is_bounded_by_the_task_not_the_file(tmp_path):
    """A 98 MB (uncompressed) Parquet file read in tasks of 4 MiB of row groups."""
    n, length = 4096, 500
    path, small = tmp_path / "large.parquet", tmp_path / "small.parquet"
    rng = np.random.default_rng(0)
    with pq.ParquetWriter(path, pa.schema([("id", pa.string()), ("time", pa.float64())] + [
            (c, pa.float64()) for c in ("x", "y", "vx", "vy")])) as writer:
        for lo in range(0, n, 128):  # one row group of 128 trajectories (3 MiB) at a time
            values = rng.normal(size=(128 * length, 4))
            writer.write_table(pa.table({
                "id": np.repeat([f"t{k}" for k in range(lo, lo + 128)], length),
                "time": np.tile(np.arange(length) * 0.1, 128),
                **{c: values[:, j] for j, c in enumerate(("x", "y", "vx", "vy"))}}))
    pq.write_table(pq.read_table(path).slice(0, 256 * length), small, row_group_size=128 * length)
    size_kib = n * length * 6 * 8 / 1024
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", _MEMORY_PROBE, str(path), str(small)],
                         capture_output=True, text=True, check=True, env=env, timeout=300)
    probe = json.loads(out.stdout.strip().splitlines()[-1])
    assert probe["n"] == n
    growth = probe["after_kib"] - probe["before_kib"]
    assert growth < 0.2 * size_kib, (growth, size_kib)  # the whole file would be 1.0


def test_wide_rows_with_empty_null_and_ragged_lists():
    rng = np.random.default_rng(14)
    arrays = [rng.normal(size=(n, 2)) for n in (9, 0, 12, 9)]
    table = pa.table({
        "id": ["a", "b", "c", "d"],
        "x": pa.array([list(a[:, 0]) for a in arrays[:3]] + [None]),
        "y": [list(a[:, 1]) for a in arrays],
    })
    result = stljax.verify(SPEC, table)
    assert result.status[[0, 2]].tolist() == verify_arrays(SPEC, [arrays[0], arrays[2]]
                                                           ).status.tolist()
    assert result.invalid[1] == Invalid.TOO_SHORT
    assert "no samples: column 'x' is null (row 3)" in result.reason(3)
    timed = pa.table({"id": ["a", "b"], "time": [[0.0, 0.1, 0.3], [0.0, 0.1, 0.2]],
                      "x": [[1.0] * 3, [1.0] * 3], "y": [[1.0] * 3, [1.0] * 3]})
    out = stljax.verify(parse("x > 0", signals=SIGNALS), timed, layout=TableLayout(dt=0.1))
    assert out.status.tolist() == [Status.INVALID, Status.SATISFIED]
    assert "time step 0.2 s at row 0 differs from dt = 0.1 s" in out.reason(0)
