"""The ``stljax verify`` command: output, --out files, exit codes and every error path."""

from __future__ import annotations

import csv
import io
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from stljax.cli.commands import verify as command
from stljax.cli.main import main

REGIONS = """
[regions.goal]
lower = [0.5, 0.5]
upper = [1.0, 1.0]

[regions.wall]
xs = [-0.2, 0.2, 0.2, -0.2]
ys = [-1.0, -1.0, -0.5, -0.5]
"""

SPEC = "G !((x, y) in wall) & F[0.2,0.4] (x, y) in goal"


@pytest.fixture
def files(tmp_path):
    """A regions file and trajectories: 0-2 satisfy, 3 enters the wall, 4 misses the goal."""
    (tmp_path / "regions.toml").write_text(REGIONS)
    t = np.arange(6)
    good = np.stack([0.6 + 0.0 * t, 0.6 + 0.01 * t], axis=1)
    batch = np.stack([good, good + 0.1, good + 0.05, good, good - 0.4])
    batch[3, 1] = [0.0, -0.7]
    np.save(tmp_path / "runs.npy", batch)
    np.save(tmp_path / "good.npy", batch[:3])
    (tmp_path / "spec.stl").write_text(SPEC + "  # the specification\n")
    return tmp_path


def _count(out: str, label: str) -> int:
    """The count of a summary line such as ``  satisfied   3   60.0%``."""
    line = next(line for line in out.splitlines() if line.split()[:1] == [label])
    return int(line.split()[1])


def _args(files, *extra, data="runs.npy"):
    return ["verify", SPEC, str(files / data), "--dt", "0.1", "--signals", "x,y",
            "--regions", str(files / "regions.toml"), *extra]


def test_all_satisfied_exits_0(files, capsys):
    assert main(_args(files, data="good.npy")) == 0
    out, err = capsys.readouterr()
    assert _count(out, "satisfied") == 3 and "100.0%" in out
    assert err == ""  # no progress bar when stderr is not a terminal


def test_violations_exit_1_with_summary_and_worst(files, capsys):
    assert main(_args(files, "--worst", "2")) == 1
    out, _ = capsys.readouterr()
    assert "trajectories   5" in out
    assert _count(out, "violated") == 2 and _count(out, "satisfied") == 3
    assert "worst 2 trajectories" in out
    lines = out.splitlines()
    worst = lines[lines.index("worst 2 trajectories") + 2 :]
    assert worst[0].split()[:5] == ["4", "-0.3", "violated", "0.2", "s"]
    assert "0.2 s (step 2)" in worst[0] and "[goal[" in worst[0]
    assert worst[1].split()[:3] == ["3", "-0.2", "violated"]
    assert "0.1 s (step 1)" in worst[1] and "[!wall[" in worst[1]


def test_past_time_spec(files, capsys):
    # in the goal for the 0.2 s up to some time in [0.2, 0.4] s: the past window reaches t = 0
    args = _args(files, "--worst", "1")
    args[1] = "G !((x, y) in wall) & F[0.2,0.4] H[0,0.2] (x, y) in goal"
    assert main(args) == 1
    out, _ = capsys.readouterr()
    assert _count(out, "violated") == 2 and _count(out, "satisfied") == 3
    lines = out.splitlines()
    worst = lines[lines.index("worst 1 trajectories") + 2]
    assert worst.split()[:3] == ["4", "-0.3", "violated"]
    assert "0 s (step 0)" in worst and "[goal[" in worst  # the earliest sample of H


def test_spec_from_a_file(files, capsys):
    args = _args(files, data="good.npy")
    args[1] = str(files / "spec.stl")
    assert main(args) == 0


def test_boundary_and_invalid_exit_1(files, capsys):
    batch = np.load(files / "good.npy")
    batch[1, 2, 0] = np.nan
    np.save(files / "nan.npy", batch)
    assert main(_args(files, data="nan.npy")) == 1
    out, _ = capsys.readouterr()
    assert _count(out, "invalid") == 1 and "(NaN sample: 1)" in out
    assert "1: NaN sample at step 2, channel 0 (x)" in out
    boundary = np.zeros((1, 3, 1))
    np.save(files / "zero.npy", boundary)
    assert main(["verify", "G[0,2](x >= 0)", str(files / "zero.npy"), "--signals", "x"]) == 1
    out, _ = capsys.readouterr()
    assert _count(out, "boundary") == 1


@pytest.mark.parametrize("suffix", [".csv", ".json", ".jsonl"])
def test_out_files(files, capsys, suffix):
    out_path = files / f"results{suffix}"
    assert main(_args(files, "--out", str(out_path), "--chunk", "2")) == 1
    text = out_path.read_text()
    if suffix == ".csv":
        rows = list(csv.DictReader(io.StringIO(text)))
    elif suffix == ".json":
        document = json.loads(text)
        rows = document["trajectories"]
        assert document["summary"]["n"] == 5 and document["summary"]["violated"] == 2
        assert document["dt"] == 0.1 and document["spec"].startswith("(G(")
    else:
        rows = [json.loads(line) for line in text.splitlines()]
    assert sorted(int(r["index"]) for r in rows) == [0, 1, 2, 3, 4]
    by_index = {int(r["index"]): r for r in rows}
    assert by_index[3]["status"] == "violated"
    assert float(by_index[3]["critical_time"]) == pytest.approx(0.1)
    assert int(by_index[3]["critical_step"]) == 1
    assert "[!wall" in by_index[3]["critical_predicate"]
    assert by_index[0]["status"] == "satisfied" and by_index[0]["reason"] == ""


def test_out_csv_trajectory_ids_from_a_csv_input(files, capsys):
    lines = ["trajectory,time,x,y"]
    for name, (x, y) in (("alpha", (0.6, 0.6)), ("beta", (0.0, 0.0))):
        lines += [f"{name},{k / 10},{x},{y}" for k in range(6)]
    (files / "runs.csv").write_text("\n".join(lines) + "\n")
    out_path = files / "results.csv"
    args = ["verify", SPEC, str(files / "runs.csv"), "--dt", "0.1", "--regions",
            str(files / "regions.toml"), "--out", str(out_path)]
    assert main(args) == 1
    rows = list(csv.DictReader(io.StringIO(out_path.read_text())))
    assert [r["trajectory"] for r in rows] == ["alpha", "beta"]
    assert [r["status"] for r in rows] == ["satisfied", "violated"]
    out, _ = capsys.readouterr()
    assert "beta" in out


def test_interrupted_run_keeps_the_finished_rows(files, capsys, monkeypatch):
    from stljax.verification.report import ResultWriter

    original = ResultWriter.write
    calls = []

    def write_then_interrupt(self, part):
        original(self, part)
        calls.append(len(part))
        if len(calls) == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(ResultWriter, "write", write_then_interrupt)
    out_path = files / "partial.csv"
    assert main(_args(files, "--out", str(out_path), "--chunk", "2")) == 130
    rows = list(csv.DictReader(io.StringIO(out_path.read_text())))
    assert len(rows) == sum(calls) == 4
    _, err = capsys.readouterr()
    assert "interrupted; finished rows are in" in err


def test_example(capsys):
    assert main(["verify", "--example", "--example-size", "300", "--worst", "3"]) == 1
    out, _ = capsys.readouterr()
    assert "trajectories   300" in out and "worst 3 trajectories" in out
    assert "[goal" in out or "[!obstacle" in out
    satisfied, violated = _count(out, "satisfied"), _count(out, "violated")
    assert satisfied > 0 and violated > 0 and satisfied + violated == 300


def test_progress_bar_on_a_terminal(files):
    class Terminal(io.StringIO):
        def isatty(self):
            return True

    args = command_parser().parse_args(_args(files, "--chunk", "1"))
    stdout, stderr = io.StringIO(), Terminal()
    assert command._run(args, stdout=stdout, stderr=stderr) == 1
    assert "5/5 trajectories" in stderr.getvalue() and "100.0%" in stderr.getvalue()
    assert "trajectories" not in stdout.getvalue().split("\n")[0]


def command_parser():
    from stljax.cli.main import build_parser

    return build_parser()


def _error(capsys):
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return err


@pytest.mark.parametrize(
    ("make_args", "message"),
    [
        (lambda f: ["verify"], "give SPEC and TRAJECTORIES (or --example)"),
        (lambda f: ["verify", SPEC], "give SPEC and TRAJECTORIES"),
        (lambda f: ["verify", "--example", SPEC], "--example takes no SPEC"),
        (lambda f: ["verify", "--example", "--dt", "0.1"], "brings its own"),
        (lambda f: _args(f, data="missing.npy"), "missing.npy: no such file"),
        (lambda f: _args(f, data="regions.toml"), "unknown trajectory format '.toml'"),
        (lambda f: ["verify", SPEC, str(f / "runs.npy"), "--signals", "x,y"],
         "unknown region 'wall'"),
        (lambda f: ["verify", SPEC, str(f / "runs.npy"), "--regions", str(f / "nope.toml")],
         "nope.toml: No such file"),
        (lambda f: _args(f, "--out", str(f / "no" / "dir.csv")),
         "dir.csv: cannot write the results: No such file"),
        (lambda f: _args(f, "--out", str(f / "results.txt")), "unknown output format '.txt'"),
        (lambda f: ["verify", "G(x >= 0)", str(f / "runs.npy"), "--signals", "x,in"],
         "reserved word"),
    ],
)
def test_usage_errors_exit_2_with_one_line(files, capsys, make_args, message):
    assert main(make_args(files)) == 2
    err = _error(capsys)
    assert message in err
    # One line, except parse errors: their message, the source line and a caret under it.
    lines = 3 if "cannot parse the specification" in err else 1
    assert err.startswith("stljax verify: error: ") and err.count("\n") == lines


def test_parse_error_is_shown_with_its_caret(files, capsys):
    assert main(["verify", "G[0,1](x >= ) & y", str(files / "runs.npy"), "--signals",
                 "x,y"]) == 2
    err = _error(capsys)
    first, source, caret = err.rstrip("\n").splitlines()
    assert first.startswith("stljax verify: error: cannot parse the specification: ")
    assert "(line 1, column" in first
    assert source == "  G[0,1](x >= ) & y"
    assert caret.index("^") == source.index(")")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[regions.goal\n", "invalid TOML"),
        ("[other]\nx = 1\n", "[other]: unknown top-level key"),
        ("[regions.goal]\nlower = [0, 0]\n", "[regions.goal]: expected keys lower/upper"),
        ("[regions.goal]\nlower = [1, 0]\nupper = [0, 1]\n", "[regions.goal]: box 'goal' is empty"),
        ("[regions.goal]\nxs = [0, 1]\nys = [0, 1]\n", "[regions.goal]: region 'goal'"),
        ("title = 'x'\n", "unknown top-level key"),
    ],
)
def test_bad_regions_file(files, capsys, text, message):
    (files / "bad.toml").write_text(text)
    args = ["verify", SPEC, str(files / "runs.npy"), "--regions", str(files / "bad.toml")]
    assert main(args) == 2
    err = _error(capsys)
    assert "bad.toml" in err and message in err and err.count("\n") == 1


def test_bad_csv_names_row_and_column(files, capsys):
    (files / "bad.csv").write_text("id,t,x,y\na,0,1,1\na,0.1,1,oops\n")
    assert main(_args(files, data="bad.csv")) == 2
    err = _error(capsys)
    assert "bad.csv, row 3, column 'y': not a number: 'oops'" in err
    assert err.count("\n") == 1


def test_empty_file_is_bad_input(files, capsys):
    np.save(files / "empty.npy", np.zeros((0, 5, 2)))
    assert main(_args(files, data="empty.npy")) == 2
    assert "holds no trajectories" in _error(capsys)


@pytest.mark.parametrize(
    "extra",
    [["--dt", "0"], ["--dt", "abc"], ["--worst", "-1"], ["--chunk", "0"], ["--signals", "x,,y"],
     ["--signals", "x,x"], ["--bogus"]],
)
def test_bad_options_exit_2(files, capsys, extra):
    assert main(["verify", SPEC, str(files / "runs.npy"), *extra]) == 2
    err = _error(capsys)
    assert "error:" in err


def test_no_command_exits_2(capsys):
    assert main([]) == 2
    assert main(["--help"]) == 0


@pytest.mark.slow
def test_console_script_in_a_subprocess(files):
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    run = subprocess.run(
        [sys.executable, "-m", "stljax.cli.main", *_args(files, data="missing.npy")],
        capture_output=True, text=True, env=env, timeout=120,
    )
    assert run.returncode == 2 and run.stdout == ""
    assert run.stderr.count("\n") == 1 and "Traceback" not in run.stderr
    run = subprocess.run(
        [sys.executable, "-m", "stljax.cli.main", *_args(files, data="good.npy")],
        capture_output=True, text=True, env=env, timeout=120,
    )
    assert run.returncode == 0, run.stderr
