"""Issue 18, verification: numbers a user can trust and bad input reported as bad input.

Every test runs in JAX's default configuration (x64 off; the `_x64_off` fixture makes sure of
it whatever the session's setting), as users run `stljax.verify` and ``stljax verify``.
"""

from __future__ import annotations

import csv
import io
import json
import os
import subprocess
import sys
import zipfile

import jax
import numpy as np
import pytest

from stljax.cli.main import main
from stljax.errors import TrajectoryFileError
from stljax.language.parser import parse
from stljax.verification.diagnostics import critical
from stljax.verification.pipeline import verify
from stljax.verification.results import Status
from stljax.verification.trajectory_files import read_csv

BIG = 5000000.3  # UTM-sized: float32 rounds it to 5000000.5


@pytest.fixture(autouse=True)
def _x64_off():
    with jax.enable_x64(False):
        yield


def _run(capsys, *argv):
    """``stljax verify ARGV`` in-process: (exit code, stdout, stderr lines)."""
    code = main(["verify", *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err.splitlines()


def _cli(*argv, cwd=None):
    """``stljax verify ARGV`` in a fresh interpreter (JAX's default configuration)."""
    env = dict(os.environ, STLKIT_JAX_CACHE_DIR="off", JAX_PLATFORMS="cpu")
    env.pop("JAX_ENABLE_X64", None)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run(
        [sys.executable, "-m", "stljax.cli.main", "verify", *map(str, argv)],
        capture_output=True, text=True, env=env, cwd=cwd, timeout=300,
    )


def _count(out: str, label: str) -> int:
    line = next(line for line in out.splitlines() if line.split()[:1] == [label])
    return int(line.split()[1])


def _one_error_line(err: list[str], *needles: str) -> None:
    assert len(err) == 1, err
    assert err[0].startswith("stljax verify: error: "), err
    for needle in needles:
        assert needle in err[0], err


# ---------------------------------------------------------------------------------------------
# Item 1: float64 data is computed in float64 (x64 off)


def _write(kind: str, path, array: np.ndarray):
    """``array`` (N, T, 1) as a ``kind`` input; returns what `verify` takes."""
    if kind == "array":
        return array
    if kind == "list":
        return list(array)
    if kind == "npy":
        np.save(path / "x.npy", array)
        return path / "x.npy"
    if kind == "npz":
        np.savez(path / "x.npz", *array)
        return path / "x.npz"
    lines = ["id,time,x"] + [
        f"r{i},{k},{v!r}" for i, row in enumerate(array) for k, v in enumerate(row[:, 0].tolist())
    ]
    (path / "x.csv").write_text("\n".join(lines) + "\n")
    return path / "x.csv"


@pytest.mark.parametrize("kind", ["array", "list", "npy", "npz", "csv"])
def test_float64_input_is_verified_in_float64(tmp_path, kind):
    assert not jax.config.jax_enable_x64
    data = _write(kind, tmp_path, np.full((2, 10, 1), BIG))
    result = verify(parse("G(x >= 5000000)", signals=["x"]), data)
    assert result.dtype == np.float64
    np.testing.assert_allclose(result.robustness, BIG - 5000000, rtol=0, atol=1e-9)
    assert not jax.config.jax_enable_x64  # the user's configuration is left alone


def test_float64_violation_of_1e_9_is_violated_not_boundary():
    result = verify(parse("G(x >= 1)", signals=["x"]), np.full((3, 10, 1), 1 - 1e-9))
    assert result.status.tolist() == [Status.VIOLATED] * 3
    np.testing.assert_allclose(result.robustness, -1e-9, rtol=1e-6)


def test_integer_trajectories_are_verified_in_float64():
    spec = parse("G(x >= 16777216)", signals=["x"])  # 2**24: float32 cannot hold 2**24 + 1
    result = verify(spec, np.full((1, 4, 1), 2**24 + 1, dtype=np.int64))
    assert result.dtype == np.float64 and result.robustness.tolist() == [1.0]


def test_dtype_float32_asks_for_float32_on_float64_data():
    spec = parse("G(x >= 5000000)", signals=["x"])
    result = verify(spec, np.full((1, 10, 1), BIG), dtype="float32")
    assert result.dtype == np.float32 and result.robustness.tolist() == [0.5]
    tiny = verify(parse("G(x >= 1)", signals=["x"]), np.full((1, 4, 1), 1 - 1e-9),
                  dtype=np.float32)
    assert tiny.status.tolist() == [Status.BOUNDARY]
    huge = verify(parse("G(x >= 1)", signals=["x"]), np.full((1, 4, 1), 1e300), dtype="float32")
    assert huge.reason(0) == "infinite sample at step 0, channel 0"
    with pytest.raises(ValueError,
                       match=r"dtype must be one of \('float32', 'float64'\).*got 'int32'"):
        verify(spec, np.zeros((1, 4, 1)), dtype="int32")


def test_critical_computes_float64_in_float64():
    found = critical(parse("G(x >= 5000000)", signals=["x"]), np.full((2, 5, 1), BIG))
    np.testing.assert_allclose(np.asarray(found.robustness), BIG - 5000000, rtol=0, atol=1e-9)
    assert np.asarray(found.robustness).dtype == np.float64


@pytest.mark.slow
def test_cli_float64_file_is_computed_in_float64(tmp_path):
    np.save(tmp_path / "big.npy", np.full((1, 10, 1), BIG))
    np.save(tmp_path / "tiny.npy", np.full((1, 10, 1), 1 - 1e-9))
    big = _cli("G(x >= 5000000)", tmp_path / "big.npy", "--signals", "x", "--out",
               tmp_path / "big.csv")
    assert big.returncode == 0, big.stderr
    assert "min 0.3 " in big.stdout
    row = next(csv.DictReader(io.StringIO((tmp_path / "big.csv").read_text())))
    assert abs(float(row["robustness"]) - 0.3) < 1e-9
    tiny = _cli("G(x >= 1)", tmp_path / "tiny.npy", "--signals", "x")
    assert tiny.returncode == 1 and _count(tiny.stdout, "violated") == 1, tiny.stdout
    fast = _cli("G(x >= 1)", tmp_path / "tiny.npy", "--signals", "x", "--dtype", "float32")
    assert fast.returncode == 1 and _count(fast.stdout, "boundary") == 1, fast.stdout


def test_cli_csv_is_read_as_float64(tmp_path, capsys):
    (tmp_path / "big.csv").write_text(f"id,time,x\na,0,{BIG}\na,1,{BIG}\n")
    code, out, _ = _run(capsys, "G(x >= 5000000)", tmp_path / "big.csv", "--out",
                        tmp_path / "r.json")
    assert code == 0
    rows = json.loads((tmp_path / "r.json").read_text())["trajectories"]
    assert rows[0]["robustness"] == BIG - 5000000  # float64 exactly


# ---------------------------------------------------------------------------------------------
# Item 2: CSV time column in seconds; columns by header name


def _seconds_csv(path, header=("time", "trajectory", "x", "y", "v"), dt=0.1, n=100):
    lines = [",".join(header)]
    for i in range(3):
        for k in range(n):
            cells = {"time": repr(round(k * dt, 10)), "trajectory": f"r{i}", "x": "1.5",
                     "y": "2", "v": repr(round(k * dt, 10))}
            lines.append(",".join(cells[h] for h in header))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_csv_time_column_in_seconds_infers_dt(tmp_path, capsys):
    path = _seconds_csv(tmp_path / "secs.csv")
    opened = read_csv(path)
    assert opened.dt == 0.1 and opened.time_column == "time"
    assert opened.source.ids == ("r0", "r1", "r2")
    assert opened.signals == ("x", "y", "v") and list(opened.source.lengths) == [100] * 3
    assert any("dt = 0.1 s inferred from column 'time'" in note for note in opened.notes)
    # v reaches 6 at 6 s: F[5,8] is in seconds, so every trajectory satisfies it
    code, out, err = _run(capsys, "F[5,8](v >= 6)", path)
    assert code == 0 and _count(out, "satisfied") == 3, out
    assert err == [f"stljax verify: {path}: time step dt = 0.1 s inferred from column 'time'"]


def test_csv_dt_that_disagrees_with_the_time_column_is_an_error(tmp_path, capsys):
    path = _seconds_csv(tmp_path / "secs.csv")
    code, _, err = _run(capsys, "F[5,8](v >= 6)", path, "--dt", "0.2")
    assert code == 2
    _one_error_line(err, "column 'time'", "differs from dt = 0.2")


def test_csv_columns_are_matched_by_header_name(tmp_path):
    a = read_csv(_seconds_csv(tmp_path / "a.csv", header=("time", "trajectory", "x", "y", "v")))
    b = read_csv(_seconds_csv(tmp_path / "b.csv", header=("v", "x", "trajectory", "y", "time")),
                 signals=["x", "y", "v"])
    for opened in (a, b):
        assert opened.source.ids == ("r0", "r1", "r2") and opened.dt == 0.1
        block = opened.source.read(np.arange(3), 100)
        np.testing.assert_array_equal(block.data[:, 3], [[1.5, 2, 0.3]] * 3)


def test_plain_csv_without_id_and_time_is_one_trajectory_in_steps(tmp_path, capsys):
    path = tmp_path / "plain.csv"
    path.write_text("x,y,v\n" + "".join(f"{k},{k},{k}\n" for k in range(20)))
    opened = read_csv(path)
    assert len(opened.source) == 1 and opened.dt is None and opened.signals == ("x", "y", "v")
    code, out, err = _run(capsys, "F[0,5](v >= 4.5)", path)
    assert code == 0 and _count(out, "satisfied") == 1
    assert any("no trajectory id column" in line for line in err)
    assert any("no time column ('time' or 't'): samples are steps" in line for line in err)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("1,2,3\n4,5,6\n", "the first row must be a header naming the columns"),
        ("id,,x\na,0,1\n", "column 2 of the header has no name"),
        ("id,trajectory,t,x\na,a,0,1\n", "'id' and 'trajectory' could both be the id column"),
        ("id,t,x\na,0,1\na,1,2\nb,0,1\nb,2,2\n", "trajectory 'b' has time step 2.0 but"),
        ("id,t,x\na,0,1\nb,0,1\n", "cannot infer the time step from column 't'"),
    ],
)
def test_bad_csv_layouts_get_a_clear_message(tmp_path, capsys, text, message):
    (tmp_path / "bad.csv").write_text(text)
    code, _, err = _run(capsys, "G(x >= 0)", tmp_path / "bad.csv")
    assert code == 2
    _one_error_line(err, message)


def test_id_and_time_column_options(tmp_path, capsys):
    path = tmp_path / "runs.csv"
    path.write_text("run,sec,x\n" + "".join(f"{r},{k / 2},{k}\n" for r in "ab" for k in range(6)))
    code, out, err = _run(capsys, "F[2,2.5](x >= 4.5)", path, "--id-column", "run",
                          "--time-column", "sec", "--out", tmp_path / "r.csv")
    assert code == 0, err
    rows = list(csv.DictReader(io.StringIO((tmp_path / "r.csv").read_text())))
    assert [r["trajectory"] for r in rows] == ["a", "b"]
    assert [r["critical_time"] for r in rows] == ["2.5", "2.5"]
    code, _, err = _run(capsys, "G(x >= 0)", path, "--time-column", "when")
    assert code == 2
    _one_error_line(err, "column 'when': no such time column")


# ---------------------------------------------------------------------------------------------
# Item 3: the table agrees with the exact verdicts


def test_negated_zero_robustness_is_boundary_printed_as_0(tmp_path, capsys):
    result = verify(parse("G(!(x >= 0))", signals=["x"]), np.zeros((2, 4, 1)))
    assert result.status.tolist() == [Status.BOUNDARY] * 2
    assert not np.signbit(result.robustness).any()
    np.save(tmp_path / "zeros.npy", np.zeros((2, 4, 1)))
    code, out, _ = _run(capsys, "G(!(x >= 0))", tmp_path / "zeros.npy", "--signals", "x")
    assert code == 1 and "-0" not in out
    assert "min 0   median 0   max 0" in out


def test_percentages_never_contradict_the_counts(tmp_path, capsys):
    data = np.ones((5000, 3, 1))
    data[7, 1, 0] = -1.0
    np.save(tmp_path / "runs.npy", data)
    code, out, _ = _run(capsys, "G(x >= 0)", tmp_path / "runs.npy", "--signals", "x")
    assert code == 1
    lines = {line.split()[0]: line for line in out.splitlines() if line.startswith("  ")}
    assert lines["satisfied"].split()[1:] == ["4999", ">99.9%"]
    assert lines["violated"].split()[1:] == ["1", "<0.1%"]
    assert lines["boundary"].split()[1:] == ["0", "0.0%"]


# ---------------------------------------------------------------------------------------------
# Item 5: every unreadable file is one line, exit 2


def _damaged(tmp_path, name: str):
    path = tmp_path / name
    good = np.zeros((3, 5, 1))
    if name == "empty.npy":
        path.write_bytes(b"")
    elif name == "header.npy":
        np.save(path, good)
        path.write_bytes(path.read_bytes()[:20])
    elif name == "tokens.npy":  # NumPy parses the header as Python: a broken bracket
        np.save(path, good)
        data = path.read_bytes()
        path.write_bytes(data.replace(b"(3, 5, 1)", b"(3, 5, 1("))
    elif name == "zip.npy":  # an archive named .npy
        np.savez(tmp_path / "z.npz", a=good)
        path.write_bytes((tmp_path / "z.npz").read_bytes())
    elif name == "garbage.npz":
        path.write_bytes(b"PK\x03\x04" + b"garbage" * 10)
    elif name == "empty.npz":
        path.write_bytes(b"")
    elif name == "crc.npz":  # one member's bytes changed after the archive was written
        np.savez(path, a=np.arange(40.0).reshape(20, 2), b=np.zeros((20, 2)))
        data = bytearray(path.read_bytes())
        data[200] ^= 0xFF
        path.write_bytes(bytes(data))
    elif name == "cut.npz":
        np.savez_compressed(path, a=np.random.default_rng(0).normal(size=(50, 20, 1)))
        data = path.read_bytes()
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            start = archive.infolist()[0].header_offset
        path.write_bytes(data[: start + 300] + data[-200:])
    elif name == "binary.csv":
        path.write_bytes(b"id,t,x\n\x00\x01\x02,0,1\n")
    return path


@pytest.mark.parametrize(
    "name",
    ["empty.npy", "header.npy", "tokens.npy", "zip.npy", "garbage.npz", "empty.npz", "crc.npz",
     "cut.npz", "binary.csv"],
)
def test_unreadable_file_is_one_line_exit_2(tmp_path, capsys, name):
    path = _damaged(tmp_path, name)
    code, out, err = _run(capsys, "G(x >= -1)", path, "--signals", "x")
    assert code == 2 and out == ""
    _one_error_line(err, str(path))


def test_unreadable_file_raises_trajectory_file_error_in_the_api(tmp_path):
    with pytest.raises(TrajectoryFileError, match="not a readable .npy array"):
        verify(parse("G(x >= 0)", signals=["x"]), _damaged(tmp_path, "empty.npy"))


# ---------------------------------------------------------------------------------------------
# Item 6: file-level mismatches are bad input


def test_stacked_npy_with_the_wrong_channel_count_is_bad_input(tmp_path, capsys):
    np.save(tmp_path / "runs.npy", np.zeros((300, 10, 3)))
    code, out, err = _run(capsys, "G(x >= 0)", tmp_path / "runs.npy", "--signals", "x,y",
                          "--out", tmp_path / "r.csv")
    assert code == 2 and out == ""
    _one_error_line(err, "the trajectories have 3 channels but --signals names 2 (x, y)")
    assert not (tmp_path / "r.csv").exists()


def test_file_whose_every_trajectory_is_too_short_is_bad_input(tmp_path, capsys):
    np.save(tmp_path / "runs.npy", np.zeros((300, 10, 1)))
    code, _, err = _run(capsys, "G[0,2](x >= 0)", tmp_path / "runs.npy", "--signals", "x",
                        "--dt", "0.1")
    assert code == 2
    _one_error_line(err, "every trajectory is shorter than the specification needs",
                    "has 10 samples, it needs 21 (horizon 20 steps = 2 s at dt 0.1 s, + 1)")


def test_mix_of_valid_and_too_short_trajectories_stays_per_trajectory(tmp_path, capsys):
    np.savez(tmp_path / "runs.npz", long=np.ones((30, 1)), short=np.ones((3, 1)))
    code, out, _ = _run(capsys, "G[0,2](x >= 0)", tmp_path / "runs.npz", "--signals", "x",
                        "--dt", "0.1")
    assert code == 1
    assert _count(out, "satisfied") == 1 and _count(out, "invalid") == 1
    assert "short: too short: 3 samples" in out


# ---------------------------------------------------------------------------------------------
# Item 7: --out naming an input


@pytest.mark.parametrize("which", ["trajectories", "relative", "hardlink", "regions", "spec"])
def test_out_naming_an_input_file_is_refused(tmp_path, capsys, monkeypatch, which):
    (tmp_path / "runs.csv").write_text("id,t,x\na,0,0.5\na,1,0.5\n")
    (tmp_path / "regions.toml").write_text("[regions.goal]\nlower = [0.0]\nupper = [1.0]\n")
    (tmp_path / "spec.stl").write_text("G(x in goal)\n")
    monkeypatch.chdir(tmp_path)
    os.link(tmp_path / "runs.csv", tmp_path / "same.csv")
    out = {"trajectories": tmp_path / "runs.csv", "relative": "./sub/../runs.csv",
           "hardlink": "same.csv", "regions": "regions.toml", "spec": "spec.stl"}[which]
    (tmp_path / "sub").mkdir()
    before = {p: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    code, _, err = _run(capsys, "spec.stl", "runs.csv", "--signals", "x", "--regions",
                        "regions.toml", "--out", out)
    assert code == 2
    _one_error_line(err, "is the input file", "choose another output file")
    assert {p: p.read_bytes() for p in before} == before


# ---------------------------------------------------------------------------------------------
# Item 8: a misspelled spec file name


@pytest.mark.parametrize("spec", ["spec.stll", "specs/reach.stl", "specs/reach"])
def test_missing_spec_file_says_no_such_spec_file(tmp_path, capsys, spec):
    np.save(tmp_path / "runs.npy", np.ones((2, 4, 1)))
    code, _, err = _run(capsys, spec, tmp_path / "runs.npy", "--signals", "x")
    assert code == 2
    _one_error_line(err, f"no such spec file: {spec}")


def test_spec_text_with_a_slash_is_still_parsed(tmp_path, capsys):
    np.save(tmp_path / "runs.npy", np.ones((2, 4, 1)))
    code, _, _ = _run(capsys, "G(x / 2 >= 0.25)", tmp_path / "runs.npy", "--signals", "x")
    assert code == 0
    code, _, err = _run(capsys, "G(x >= )", tmp_path / "runs.npy", "--signals", "x")
    assert code == 2 and err[0].startswith("stljax verify: error: cannot parse")


# ---------------------------------------------------------------------------------------------
# Item 12: numbers in messages and files


@pytest.mark.parametrize("suffix", [".csv", ".json", ".jsonl"])
def test_float32_results_are_written_with_their_shortest_repr(tmp_path, capsys, suffix):
    np.save(tmp_path / "f32.npy", np.full((1, 4, 1), 0.1, dtype=np.float32))
    np.save(tmp_path / "f64.npy", np.full((1, 4, 1), 0.1))
    texts = {}
    for name in ("f32", "f64"):
        out = tmp_path / f"{name}{suffix}"
        assert _run(capsys, "G(x >= 0)", tmp_path / f"{name}.npy", "--signals", "x",
                    "--out", out)[0] == 0
        texts[name] = out.read_text()
    assert "0.1," in texts["f32"] or "0.1}" in texts["f32"] or '"robustness": 0.1' in texts["f32"]
    assert "0.10000000149011612" not in texts["f32"]
    assert "0.1" in texts["f64"] and "0.1000000" not in texts["f64"]
    np.save(tmp_path / "third.npy", np.full((1, 4, 1), 1 / 3, dtype=np.float32))
    assert _run(capsys, "G(x >= 0)", tmp_path / "third.npy", "--signals", "x", "--out",
                tmp_path / f"third{suffix}")[0] == 0
    text = (tmp_path / f"third{suffix}").read_text()
    assert "0.33333334" in text and "0.3333333432674408" not in text


def test_messages_show_plain_numbers_not_numpy_reprs(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("id,t,x\na,0,1\na,0.1,1\na,0.3,1\n")
    with pytest.raises(TrajectoryFileError) as info:
        read_csv(path)
    assert "np." not in str(info.value) and "time step 0.2 from row 3" in str(info.value)
    with pytest.raises(TrajectoryFileError) as info:
        read_csv(path, dt=np.float64(0.1))
    assert "np." not in str(info.value) and "dt = 0.1" in str(info.value)
    path.write_text("id,t,x\na,0.5,1\na,0.5,1\n")
    with pytest.raises(TrajectoryFileError, match=r"time 0\.5 does not increase after 0\.5"):
        read_csv(path)
    with pytest.raises(ValueError, match=r"chunk must be an integer, got 2\.5$"):
        verify(parse("G(x >= 0)", signals=["x"]), np.ones((1, 2, 1)), chunk=np.float64(2.5))


# ---------------------------------------------------------------------------------------------
# Item 22: the --chunk help states the real default


def test_chunk_help_is_derived_from_default_chunk_bytes(capsys, monkeypatch):
    import importlib

    from stljax.cli.commands import verify as command

    module = importlib.import_module("stljax.verification.pipeline")

    def help_text() -> str:
        import argparse

        parser = argparse.ArgumentParser()
        command.add_arguments(parser)
        return " ".join(parser.format_help().split())

    mib = module.DEFAULT_CHUNK_BYTES // 2**20
    assert f"about {mib} MiB of signal on a CPU" in help_text()
    monkeypatch.setattr(module, "DEFAULT_CHUNK_BYTES", 8 * 2**20)
    assert "about 8 MiB of signal on a CPU, 32 MiB on an accelerator" in help_text()


def test_long_double_trajectories_are_refused_not_narrowed():
    """The readers narrowed float128 trajectories to float64 without a word."""
    with pytest.raises(TypeError, match="float128 is not supported; pass float32 or float64"):
        verify(parse("G(x >= 0)", signals=["x"]), np.ones((2, 5, 1), np.longdouble))
