"""``stljax verify`` on Parquet tables and a Dask cluster: output, --out .parquet, progress,
interruption, and every bad input as one line with exit code 2."""

from __future__ import annotations

import io
import sys

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from stljax.cli.commands import verify as command
from stljax.cli.main import build_parser
from stljax.cli.main import main

SPEC = "G[0,0.3](x >= -1) & F[0.1,0.4](y > 0)"


@pytest.fixture
def fleet(tmp_path):
    """Three Parquet files of four drives each, one drive out of step."""
    rng = np.random.default_rng(0)
    directory = tmp_path / "fleet"
    directory.mkdir()
    for f in range(3):
        ids = np.repeat([f"car{f}-{k}" for k in range(4)], 8)
        times = np.tile(np.arange(8) * 0.1, 4)
        if f == 2:
            times[9] += 0.02
        values = rng.normal(size=(32, 2))
        pq.write_table(pa.table({"id": ids, "time": times, "x": values[:, 0],
                                 "y": values[:, 1]}), directory / f"log{f}.parquet",
                       row_group_size=10)
    return directory


def _count(out: str, label: str) -> int:
    line = next(line for line in out.splitlines() if line.split()[:1] == [label])
    return int(line.split()[1])


def test_a_directory_of_parquet_files(fleet, tmp_path, capsys):
    out_path = tmp_path / "verdicts.parquet"
    code = main(["verify", SPEC, str(fleet), "--out", str(out_path)])
    out, err = capsys.readouterr()
    assert code == 1 and _count(out, "trajectories") == 12 and _count(out, "invalid") == 1
    assert "dt = 0.1 s inferred from column 'time'" in err
    assert "log2.parquet:car2-1: bad input: time step" in out
    table = pq.read_table(out_path)
    assert table.column_names == ["file", "trajectory", "row", "status", "robustness",
                                  "critical_step", "critical_time", "critical_predicate",
                                  "reason"]
    assert table.num_rows == 12
    rows = table.to_pylist()
    assert rows[0]["file"] == "log0.parquet" and rows[0]["row"] == 0 and rows[1]["row"] == 8
    bad = next(r for r in rows if r["status"] == "invalid")
    assert bad["trajectory"] == "car2-1" and bad["robustness"] != bad["robustness"]
    assert bad["critical_step"] is None and "row 9" in bad["reason"]
    good = next(r for r in rows if r["status"] != "invalid")
    assert good["critical_time"] == pytest.approx(good["critical_step"] * 0.1)


def test_only_the_columns_the_spec_names_are_read(tmp_path, capsys):
    table = pa.table({"id": ["a"] * 8, "time": np.arange(8) * 0.1,
                      "x": np.ones(8, np.float32), "y": np.ones(8, np.float32),
                      "speed": np.full(8, np.nan)})  # not in the spec: not a channel
    pq.write_table(table, tmp_path / "one.parquet")
    out_path = tmp_path / "verdicts.csv"
    assert main(["verify", SPEC, str(tmp_path / "one.parquet"), "--out", str(out_path)]) == 0
    assert "satisfied,1.0," in out_path.read_text()  # float32 columns: computed in float32
    assert main(["verify", SPEC, str(tmp_path / "one.parquet"), "--signals", "x,y,speed"]) == 1
    assert "NaN sample at step 0, channel 2 (speed)" in capsys.readouterr().out


def test_the_missing_extra_is_named(fleet, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    assert main(["verify", SPEC, str(fleet)]) == 2
    assert "pip install 'stlkit[fleet]'" in capsys.readouterr().err


def test_a_local_cluster_gives_the_same_rows(fleet, tmp_path, capsys):
    here, there = tmp_path / "here.csv", tmp_path / "there.csv"
    assert main(["verify", SPEC, str(fleet / "*.parquet"), "--out", str(here)]) == 1
    capsys.readouterr()
    assert main(["verify", SPEC, str(fleet / "*.parquet"), "--out", str(there),
                 "--workers", "2"]) == 1
    _, err = capsys.readouterr()
    assert "starting a local cluster of 2 worker processes" in err
    assert sorted(here.read_text().splitlines()) == sorted(there.read_text().splitlines())


def test_progress_line_counts_tasks_and_trajectories(fleet):
    class Terminal(io.StringIO):
        def isatty(self):
            return True

    args = build_parser().parse_args(["verify", SPEC, str(fleet)])
    stderr = Terminal()
    assert command._run(args, stdout=io.StringIO(), stderr=stderr) == 1
    assert "1/1 tasks, 12 trajectories" in stderr.getvalue()


def test_interrupted_run_keeps_a_readable_parquet_file(fleet, tmp_path, capsys, monkeypatch):
    from stljax.fleet import run as fleet_run

    original = fleet_run.run_task
    calls = []

    def run_then_interrupt(*args):
        if calls:
            raise KeyboardInterrupt
        calls.append(1)
        return original(*args)

    monkeypatch.setattr(fleet_run, "run_task", run_then_interrupt)
    out_path = tmp_path / "partial.parquet"
    code = main(["verify", SPEC, str(fleet), "--out", str(out_path), "--task-mib", "0.001"])
    assert code == 130
    err = capsys.readouterr().err
    finished = int(err.split("interrupted; the ")[1].split()[0])
    assert 0 < finished < 12 and f"finished rows are in {out_path}" in err
    assert pq.read_table(out_path).column("trajectory").to_pylist() == [
        f"car0-{k}" for k in range(finished)]  # the first task's, read back


@pytest.mark.parametrize("make_args, message", [
    (lambda d, t: ["verify", SPEC, str(d), "--cluster", "mars"], "--cluster 'mars': use local"),
    (lambda d, t: ["verify", SPEC, str(d), "--cluster", "local:2", "--workers", "2"],
     "not both"),
    (lambda d, t: ["verify", SPEC, str(d), "--out", str(d / "r.parquet")], "among the input"),
    (lambda d, t: ["verify", SPEC, str(d), "--signals", "x,z"], "column 'z'"),
    (lambda d, t: ["verify", SPEC, str(t / "none" / "*.parquet")], "no file matches"),
    (lambda d, t: ["verify", SPEC, str(t / "none.parquet")], "no such file"),
    (lambda d, t: ["verify", "G(speed > 0)", str(d)], "unknown name 'speed'"),
    (lambda d, t: ["verify", SPEC, str(d), "--time-column", "stamp"], "no such time column"),
    (lambda d, t: ["verify", SPEC, str(d / "log0.parquet"), "--dt", "0.05"], None),
])
def test_bad_input_is_one_line_and_exit_2(fleet, tmp_path, capsys, make_args, message):
    code = main(make_args(fleet, tmp_path))
    out, err = capsys.readouterr()
    if message is None:  # every trajectory out of step with --dt: invalid, not an error
        assert code == 1 and _count(out, "invalid") == 4
        return
    assert code == 2 and "Traceback" not in err and message in err, err
    errors = [line for line in err.splitlines() if line.startswith("stljax verify: error:")]
    assert len(errors) == 1 and err.endswith("\n")
    if "parse" not in errors[0]:  # a parse error shows its line and caret below
        assert err.splitlines()[-1] == errors[0]


def test_empty_tables_are_bad_input(tmp_path, capsys):
    empty = pa.table({"id": pa.array([], pa.string()), "time": pa.array([], pa.float64()),
                      "x": pa.array([], pa.float64()), "y": pa.array([], pa.float64())})
    pq.write_table(empty, tmp_path / "empty.parquet")
    assert main(["verify", SPEC, str(tmp_path / "empty.parquet"), "--dt", "0.1"]) == 2
    assert "the tables hold no trajectories" in capsys.readouterr().err


def test_csv_is_refused_on_a_cluster_with_a_reason(tmp_path, capsys):
    (tmp_path / "a.csv").write_text("id,time,x,y\na,0,1,1\na,0.1,1,1\n")
    assert main(["verify", SPEC, str(tmp_path / "a.csv"), "--workers", "1"]) == 2
    assert "read" in capsys.readouterr().err


def test_missing_extras_name_the_extra(monkeypatch):
    from stljax.fleet.cluster import require_dask
    from stljax.fleet.tables import require_pyarrow

    monkeypatch.setitem(sys.modules, "pyarrow", None)
    with pytest.raises(ImportError, match=r"stlkit\[fleet\]"):
        require_pyarrow()
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(ImportError, match=r"stlkit\[fleet\]"):
        require_dask()
