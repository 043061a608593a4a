"""The ``stljax monitor`` command: verdict lines on a CSV stream, equal to the offline truncated
trace; --violations, --fail-fast, streams, every bad-input path; and a live pipe (a verdict
comes out before the input ends) that survives its reader going away."""

from __future__ import annotations

import csv
import io
import os
import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import reference_trace

import stljax
from stljax.cli.main import main

ROOT = Path(__file__).resolve().parents[1]

# Speed at most 5 for 0.2 s from each sample, and brake held since the speed was last <= 1.
SPEC = "G[0,0.2](v <= 5) & (brake >= 0.5 S[0,1] v <= 1)"
DRIVE = "time,v,brake,note\n0.0,1,0,a\n0.1,6,0,b\n0.2,2,1,c\n0.3,0.5,1,d\n"
GOLDEN = [
    "time,robustness,verdict,critical_time,critical_predicate",
    "0.0,-1.0,violated,0.1,v <= 5.0 [v <= 5]",
    "0.1,-1.0,violated,0.1,v <= 5.0 [v <= 5]",
    "0.2,-0.5,violated,0.0,brake >= 0.5",  # the earliest of the tied samples, as `critical`
    "0.3,0.5,satisfied,0.3,v <= 1.0 [v <= 1]",
]


def monitor(monkeypatch, capsys, stdin: str, *args: str) -> tuple[int, list[str], str]:
    """Run ``stljax monitor ARGS`` in-process on ``stdin``: exit code, stdout lines, stderr."""
    monkeypatch.setattr(sys, "stdin", io.StringIO(stdin))
    code = main(["monitor", *args])
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return code, out.splitlines(), err


def error(capsys_result) -> str:
    """The one-line message of an exit-2 run: stderr's last line, after at most the line that
    says what is monitored."""
    code, _, err = capsys_result
    lines = err.splitlines()
    assert code == 2 and len(lines) <= 2, err
    assert lines[-1].startswith("stljax monitor: error: ")
    assert len(lines) == 1 or "error" not in lines[0]
    return lines[-1] + "\n"


def offline(spec: str, table: np.ndarray, *, signals, dt=None, until="inclusive",
            dtype="float64") -> np.ndarray:
    """`stljax.robustness_trace` of the whole table, truncated."""
    formula = stljax.parse(spec, signals=list(signals), dt=dt)
    return np.asarray(stljax.robustness_trace(formula, table.astype(dtype), until=until,
                                              truncate=True, dtype=dtype))


def reference(spec: str, table: np.ndarray, *, signals, dt=None, until="inclusive"):
    """The slow reference trace (tests/helpers.py), float64, for past-time operators."""
    formula = stljax.parse(spec, signals=list(signals), dt=dt)
    return reference_trace(formula, table, until=until, truncate=True)


def test_golden_verdicts_csv(monkeypatch, capsys):
    code, out, err = monitor(monkeypatch, capsys, DRIVE, SPEC, "--signals", "v,brake",
                             "--dt", "0.1")
    assert code == 1 and out == GOLDEN
    first, last = err.splitlines()
    assert first == ("stljax monitor: channels v, brake; time column 'time'; horizon 2 steps = "
                     "0.2 s: a verdict is final 0.2 s after its sample")
    assert last == ("stljax monitor: 4 samples, 4 verdicts: 1 satisfied, 3 violated, 0 on the "
                    "boundary, 0 invalid")


def test_golden_verdicts_text_and_steps_without_dt(monkeypatch, capsys):
    drive = "".join(line.split(",", 1)[1] + "\n" for line in DRIVE.splitlines())  # no time
    code, out, _ = monitor(monkeypatch, capsys, drive, "G[0,2](v <= 5) & (brake >= 0.5 S v "
                           "<= 1)", "--format", "text", "--signals", "v,brake")
    assert code == 1
    assert out == [
        "step 0  violated   robustness -1.0  critical v <= 5.0 [v <= 5] at step 1",
        "step 1  violated   robustness -1.0  critical v <= 5.0 [v <= 5] at step 1",
        "step 2  violated   robustness -0.5  critical brake >= 0.5 at step 0",
        "step 3  satisfied  robustness 0.5  critical v <= 1.0 [v <= 1] at step 3",
    ]
    code, out, _ = monitor(monkeypatch, capsys, drive, "v <= 9", "--signals", "v")
    assert code == 0 and out[0] == "step,robustness,verdict,critical_step,critical_predicate"


def test_spec_and_regions_from_files(monkeypatch, capsys, tmp_path):
    (tmp_path / "spec.stl").write_text("G[0,0.2](!((v, brake) in box))  # a comment\n")
    (tmp_path / "regions.toml").write_text("[regions.box]\nlower = [5, -1]\nupper = [9, 2]\n")
    code, out, _ = monitor(monkeypatch, capsys, DRIVE, str(tmp_path / "spec.stl"), "--dt",
                           "0.1", "--signals", "v,brake", "--regions",
                           str(tmp_path / "regions.toml"))
    assert code == 1
    assert out[1:] == ["0.0,-1.0,violated,0.1,v <= 5.0 [!box[2]]",
                       "0.1,-1.0,violated,0.1,v <= 5.0 [!box[2]]",
                       "0.2,3.0,satisfied,0.2,v <= 5.0 [!box[2]]",
                       "0.3,4.5,satisfied,0.3,v <= 5.0 [!box[2]]"]
    assert error(monitor(monkeypatch, capsys, DRIVE, "specs/missing.stl", "--signals",
                         "v,brake")).endswith("no such spec file: specs/missing.stl\n")


def test_violations_only_and_all_satisfied_exits_0(monkeypatch, capsys):
    code, out, err = monitor(monkeypatch, capsys, DRIVE, SPEC, "--signals", "v,brake", "--dt",
                             "0.1", "--violations")
    assert code == 1 and out == GOLDEN[:4]
    code, out, _ = monitor(monkeypatch, capsys, DRIVE, "G[0,0.2](v <= 7)", "--signals",
                           "v,brake", "--dt", "0.1", "--violations")
    assert code == 0 and out == GOLDEN[:1]


def test_boundary_and_nan_verdicts_fail_as_in_verify(monkeypatch, capsys):
    drive = "v\n5\n4\nnan\n\n3\n"  # an empty line is skipped, nan is a NaN sample
    code, out, err = monitor(monkeypatch, capsys, drive, "v <= 5")
    assert code == 1
    assert [row.split(",")[1:3] for row in out[1:]] == [
        ["0.0", "boundary"], ["1.0", "satisfied"], ["nan", "invalid"], ["2.0", "satisfied"]]
    assert out[3] == "2,nan,invalid,," and "1 on the boundary, 1 invalid" in err


def test_fail_fast_stops_at_the_first_violation(monkeypatch, capsys):
    drive = "v\n1\n2\n9\n3\n9\n"
    code, out, err = monitor(monkeypatch, capsys, drive, "v <= 5", "--fail-fast")
    assert code == 1
    assert out[1:] == ["0,4.0,satisfied,0,v <= 5.0 [v <= 5]",
                       "1,3.0,satisfied,1,v <= 5.0 [v <= 5]",
                       "2,-4.0,violated,2,v <= 5.0 [v <= 5]"]
    assert err.splitlines()[-1].endswith("(stopped at the first violation (--fail-fast))")
    assert "3 samples, 3 verdicts" in err


def test_streams_interleaved_each_with_its_own_clock(monkeypatch, capsys):
    drive = ("vehicle,t,v,brake\n"
             "car-1,10.0,1,0\ncar-2,0.5,7,0\ncar-1,10.1,2,0\ncar-2,0.6,1,1\n"
             "car-1,10.2,6,0\ncar-2,0.7,1,1\ncar-1,10.3,1,1\n")
    code, out, err = monitor(monkeypatch, capsys, drive, SPEC, "--dt", "0.1",
                             "--stream-column", "vehicle", "--no-diagnostics")
    assert code == 1
    assert out[0] == "stream,time,robustness,verdict,critical_time,critical_predicate"
    rows = [row.split(",") for row in out[1:]]
    # car-2's step 0 is final at its third sample, before car-1's step 1 (at its fourth).
    assert [(r[0], r[1]) for r in rows] == [
        ("car-1", "10.0"), ("car-2", "0.5"), ("car-1", "10.1"),
        ("car-1", "10.2"), ("car-1", "10.3"), ("car-2", "0.6"), ("car-2", "0.7")]
    assert all(r[4:] == ["", ""] for r in rows)
    for name in ("car-1", "car-2"):
        table = np.array([[float(x) for x in line.split(",")[2:]]
                          for line in drive.splitlines()[1:] if line.startswith(name)])
        got = [float(r[2]) for r in rows if r[0] == name]
        np.testing.assert_array_equal(got, reference(SPEC, table, signals=["v", "brake"],
                                                     dt=0.1))
    assert "2 streams, 7 samples, 7 verdicts" in err
    assert "  car-1: 4 samples, 4 verdicts: 0 satisfied, 3 violated, 1 on the boundary" in err


def _csv_lines(table: np.ndarray) -> str:
    """``table``'s columns x, y, z as a CSV with a time column and an ignored one, shuffled."""
    lines = ["t,z,x,y,extra"] + [f"{0.1 * k:.1f},{z},{x},{y},{k}" for k, (x, y, z)
                                 in enumerate(table.tolist())]
    return "\n".join(lines) + "\n"


def _table(seed: int) -> np.ndarray:
    table = np.round(np.random.default_rng(seed).normal(size=(60, 3)), 3)
    table[17, 1] = np.nan
    return table


@pytest.mark.parametrize("extra", [[], ["--fail-fast"], ["--violations", "--format", "text"]])
def test_rows_read_together_print_as_rows_read_one_by_one(monkeypatch, capsys, extra):
    """A file's rows go to the monitors in batches; the lines printed are those of a live
    pipe's row-by-row run, in the same order (streams interleaved unevenly, a bad stamp)."""
    rng = np.random.default_rng(5)
    keys = rng.choice(["a", "b", "c"], size=300, p=[0.5, 0.3, 0.2])
    seen = dict.fromkeys(keys, 0)
    lines = ["id,time,x"]
    for key in keys:
        lines.append(f"{key},{0.1 * seen[key]:.1f},{rng.normal():.2f}")
        seen[key] += 1
    lines.append("b,99.0,1.0")  # a time stamp off the grid
    text = "\n".join(lines) + "\n"
    spec = "F[0,0.4](x > 0.8) | O[0.1,0.3](x < -1)"
    batched = monitor(monkeypatch, capsys, text, spec, "--dt", "0.1", *extra)
    monkeypatch.setattr(sys, "stdin", _Typed(text, interrupt=False))
    code = main(["monitor", spec, "--dt", "0.1", *extra])
    out, err = capsys.readouterr()
    assert (code, out.splitlines(), err) == batched
    assert len(batched[1]) > (1 if code == 1 else 10)
    assert code == 1 if extra[:1] == ["--fail-fast"] else code == 2 and "99.0 s" in err
    assert {row[0] for row in batched[1][1:]} == {"a", "b", "c"}
    if code == 1:  # stopped at the first violation
        assert [",violated," in row for row in batched[1][1:]].index(True) == len(batched[1]) - 2


@pytest.mark.parametrize(("until", "dtype"), [("inclusive", "float64"), ("strict", "float32")])
def test_values_equal_the_offline_truncated_trace(monkeypatch, capsys, until, dtype):
    table = _table(3)
    spec = "(x >= -1 U[0,0.3] y > 0.5) | G[0.1,0.4](z <= 1) & (x > 0 -> F[0,0.5] y < z)"
    code, out, _ = monitor(monkeypatch, capsys, _csv_lines(table), spec, "--signals", "x,y,z",
                           "--dt", "0.1", "--until", until, "--dtype", dtype)
    assert code == 1
    rows = list(csv.reader(out[1:]))
    expected = offline(spec, table, signals="xyz", dt=0.1, until=until, dtype=dtype)
    got = np.array([float(r[1]) for r in rows], dtype=dtype)
    np.testing.assert_array_equal(got, expected)
    assert [r[0] for r in rows] == [f"{0.1 * k:.1f}" for k in range(60)]
    if dtype == "float32":  # printed as the float32's shortest decimal
        assert all(r[1] == "nan" or r[1] == str(np.float32(r[1])) for r in rows)
    assert any(r[1] == "nan" for r in rows) and any(r[2] == "satisfied" for r in rows)


@pytest.mark.parametrize("until", ["inclusive", "strict"])
def test_past_operators_equal_the_offline_trace(monkeypatch, capsys, until):
    table = _table(4)
    spec = "H[0.1,0.4](z <= 1) | (x > 0 S[0,0.5] y < z) & (O(y >= 1) | (x > -0.5) S (z > 0))"
    code, out, _ = monitor(monkeypatch, capsys, _csv_lines(table), spec, "--signals", "x,y,z",
                           "--dt", "0.1", "--until", until)
    got = np.array([float(r[1]) for r in csv.reader(out[1:])])
    np.testing.assert_array_equal(got, reference(spec, table, signals="xyz", dt=0.1,
                                                 until=until))
    np.testing.assert_array_equal(got, offline(spec, table, signals="xyz", dt=0.1,
                                               until=until))


def test_time_stamp_errors_name_the_line(monkeypatch, capsys):
    drive = "time,v\n0.0,1\n0.1,2\n0.2,3\n0.25,4\n"
    code, out, err = monitor(monkeypatch, capsys, drive, "F[0,0.1](v >= 2)", "--dt", "0.1")
    assert error((code, out, err)) == (
        "stljax monitor: error: line 5, column 'time': sample 3: time stamp 0.25 s, expected "
        "0.3 s (dt = 0.1 s)\n")
    assert len(out) == 3  # the header and the two verdicts final before line 5
    drive = "id,time,v\na,0.0,1\nb,5.0,1\na,0.1,2\nb,5.0,1\n"
    err = error(monitor(monkeypatch, capsys, drive, "v >= 0", "--dt", "0.1"))
    assert err.endswith("line 5, stream 'b', column 'time': sample 1: time stamp 5.0 s is not "
                        "after the previous one (5.0 s)\n")
    err = error(monitor(monkeypatch, capsys, "time,v\n0,1\n", "v >= 0"))
    assert "line 1, column 'time': time stamps need --dt SECONDS" in err


@pytest.mark.parametrize(
    ("stdin", "args", "message"),
    [
        ("time,v\n0.0,1\n", ["--signals", "v,brake"],
         "line 1: no column 'brake' for --signals (channel columns: v)"),
        ("v\n1\n2,3\n", [], "line 3: expected 1 fields like the header, got 2"),
        ("v,w\n1,2\n1,oops\n", [], "line 3, column 'w': not a number: 'oops'"),
        ("time,v\n0.0,1\n,2\n", ["--dt", "0.1"], "line 3, column 'time': empty cell"),
        ("id,v\n,1\n", [], "line 2, column 'id': empty stream id"),
        ("1,2\n3,4\n", [], "line 1: the first line must be a header"),
        ("v,v\n", [], "line 1: columns named more than once: v"),
        ("", [], "standard input is empty"),
        ("time,t,v\n", ["--dt", "0.1"], "columns 'time' and 't' could both be the time column"),
        ("v\n", ["--stream-column", "car"], "line 1: no stream column 'car' (columns: v)"),
        ("id,v\n", ["--signals", "v,id", "--stream-column", "id"],
         "line 1: column 'id' of --signals is the stream column (--stream-column)"),
    ],
)
def test_bad_input_exits_2_with_one_line(monkeypatch, capsys, stdin, args, message):
    spec = "v >= 0" if "brake" not in str(args) else "v >= brake"
    err = error(monitor(monkeypatch, capsys, stdin, spec, *args))
    assert message in err


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("G(v <= 5)", "cannot monitor the specification: an online monitor needs bounded "
                      "future-time operators"),
        ("F[0,0.05](v <= 5)", "cannot parse the specification: interval bound 0.05 s is not "
                              "a multiple of dt"),
        ("v <= ", "cannot parse the specification"),
    ],
)
def test_specifications_the_monitor_refuses(monkeypatch, capsys, spec, message):
    code, out, err = monitor(monkeypatch, capsys, "", spec, "--signals", "v", "--dt", "0.1")
    assert code == 2 and out == []  # said before any input is read
    assert err.startswith(f"stljax monitor: error: {message}")


class _Typed:
    """Standard input read line by line, as from a terminal or a slow pipe (a StringIO is
    read in chunks, as a file); after the lines, Ctrl-C (or the end, with ``interrupt=False``)."""

    def __init__(self, text: str, *, interrupt: bool = True) -> None:
        self.lines = text.splitlines(keepends=True)
        self.interrupt = interrupt

    def readline(self) -> str:
        if self.lines:
            return self.lines.pop(0)
        if self.interrupt:
            raise KeyboardInterrupt
        return ""

    def isatty(self) -> bool:
        return False


def test_ctrl_c_exits_130_keeping_the_printed_verdicts(monkeypatch, capsys):
    monkeypatch.setattr(sys, "stdin", _Typed("v\n1\n2\n"))
    assert main(["monitor", "v <= 5"]) == 130
    out, err = capsys.readouterr()
    assert out.splitlines()[1:] == ["0,4.0,satisfied,0,v <= 5.0 [v <= 5]",
                                    "1,3.0,satisfied,1,v <= 5.0 [v <= 5]"]
    assert err.splitlines()[-1] == ("stljax monitor: 2 samples, 2 verdicts: 2 satisfied, 0 "
                                    "violated, 0 on the boundary, 0 invalid (interrupted)")


def test_bytes_with_a_byte_order_mark_crlf_and_no_final_newline(monkeypatch, capsys):
    data = "\ufeffv,w\r\n1,2\r\n3,0".encode()  # as Windows tools write it
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(data)))
    assert main(["monitor", "v < w"]) == 1
    assert capsys.readouterr().out.splitlines() == [
        "step,robustness,verdict,critical_step,critical_predicate",
        "0,1.0,satisfied,0,v - w <= 0.0 [v < w]", "1,-3.0,violated,1,v - w <= 0.0 [v < w]"]
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(b"v\n1\n\xff\n")))
    code, out, err = main(["monitor", "v < 2"]), *capsys.readouterr()
    assert code == 2 and out.splitlines()[1:] == ["0,1.0,satisfied,0,v <= 2.0 [v < 2]"]
    assert err.splitlines()[-1].startswith("stljax monitor: error: line 3: not UTF-8 text")


def test_header_only_has_no_verdict_and_exits_0(monkeypatch, capsys):
    code, out, err = monitor(monkeypatch, capsys, "x,y\n", "x <= y")
    assert code == 0 and len(out) == 1 and "0 samples, 0 verdicts" in err


class _Lines:
    """The lines a process writes to a pipe, each waited for with a timeout (no thread: the
    test may close the pipe while nothing reads it)."""

    def __init__(self, pipe) -> None:
        self.pipe = pipe
        self.buffer = b""

    def next(self, timeout: float) -> str | None:
        """The next line, or None when none came within ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while b"\n" not in self.buffer:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self.pipe], [], [], left)[0]:
                return None
            data = os.read(self.pipe.fileno(), 4096)
            if not data:
                return None
            self.buffer += data
        line, self.buffer = self.buffer.split(b"\n", 1)
        return line.decode() + "\n"


@pytest.mark.slow
def test_live_pipe_prints_each_verdict_before_the_input_ends(tmp_path):
    """One real process: a verdict is out as soon as its window has arrived while stdin is
    still open; then its reader goes away and it exits 141 without a traceback."""
    env = dict(os.environ, JAX_PLATFORMS="cpu", STLKIT_JAX_CACHE_DIR="off",
               PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
    process = subprocess.Popen(
        [sys.executable, "-m", "stljax", "monitor", "F[0,0.2](v >= 2)", "--dt", "0.1"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
        cwd=tmp_path,
    )

    def send(line: str) -> None:
        process.stdin.write(line.encode())
        process.stdin.flush()

    try:
        out = _Lines(process.stdout)
        send("time,v\n")
        assert out.next(180) == "time,robustness,verdict,critical_time,critical_predicate\n"
        for k, v in enumerate([1, 1, 3]):
            send(f"{0.1 * k:.1f},{v}\n")
        assert out.next(60) == "0.0,1.0,satisfied,0.2,v >= 2.0 [v >= 2]\n"
        assert out.next(0.5) is None and process.poll() is None  # step 1 waits for 0.3 s
        send("0.3,0\n")
        assert out.next(60) == "0.1,1.0,satisfied,0.2,v >= 2.0 [v >= 2]\n"
        process.stdout.close()  # the reader goes away (as `| head` does)
        for k in range(4, 10_000):  # until a verdict finds the pipe closed
            if process.poll() is not None:
                break
            try:
                send(f"{0.1 * k:.1f},0\n")
            except BrokenPipeError:
                break
        assert process.wait(timeout=60) == 141
        err = process.stderr.read().decode()
        assert "Traceback" not in err and "BrokenPipe" not in err
    finally:
        process.kill()
        process.wait()
        for pipe in (process.stdin, process.stderr):
            try:
                pipe.close()
            except BrokenPipeError:
                pass
