"""The scripts of examples/ run as a user runs them (a fresh interpreter, from the repository
root) and do what they say: exit 0, print their key result and write only into --out."""

import csv
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(name: str, out: Path) -> str:
    env = dict(os.environ)
    env.update(JAX_PLATFORMS="cpu", STLKIT_JAX_CACHE_DIR="off")
    # This checkout's packages, whatever is installed in the environment.
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    done = subprocess.run(
        [sys.executable, str(ROOT / "examples" / name), "--out", str(out)],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300, check=False,
    )
    assert done.returncode == 0, f"{name} exited {done.returncode}:\n{done.stdout}\n{done.stderr}"
    return done.stdout


def _written(out: Path) -> set[str]:
    return {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()}


def test_examples_folder_lists_every_script():
    scripts = {p.name for p in (ROOT / "examples").glob("*.py")}
    readme = (ROOT / "examples" / "README.md").read_text(encoding="utf-8")
    assert scripts == {"verify_fleet_csv.py", "plan_custom_scenario.py", "smooth_loss_jax.py",
                       "monitor_stream.py", "verify_fleet_parquet.py"}
    for script in scripts:
        assert script in readme
        assert f"python examples/{script} [--out DIR]" in (ROOT / "examples" / script).read_text(
            encoding="utf-8")


@pytest.mark.slow
def test_verify_fleet_csv(tmp_path):
    stdout = _run("verify_fleet_csv.py", tmp_path)
    assert _written(tmp_path) == {"fleet.csv", "regions.toml", "results.csv"}
    assert "time step dt = 0.1 s inferred from column 'time'" in stdout
    assert "12 trajectories: 6 satisfied, 6 violated, 0 on the boundary, 0 invalid" in stdout
    # Each violated trajectory with its critical time (seconds) and deciding predicate.
    assert "car-05: robustness -0.400 at t = 6.0 s, predicate x >= 4.0 [goal[2]]" in stdout
    assert "predicate v <= 1.2" in stdout and "[!obstacle[1]]" in stdout
    assert "API and command line agree: 6 violated" in stdout
    with open(tmp_path / "results.csv", newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 12 and sum(r["status"] == "violated" for r in rows) == 6


@pytest.mark.slow
def test_verify_fleet_parquet(tmp_path):
    stdout = _run("verify_fleet_parquet.py", tmp_path)
    assert _written(tmp_path) == {"logs/day1.parquet", "logs/day2.parquet", "logs/day3.parquet",
                                  "regions.toml", "verdicts.parquet"}
    assert "12 trajectories: 6 satisfied, 6 violated, 0 invalid" in stdout
    assert "day2.parquet:car-05" in stdout  # the worst list names file and id
    assert "API and cluster agree on all 12 trajectories, bit for bit" in stdout


@pytest.mark.slow
def test_monitor_stream(tmp_path):
    stdout = _run("monitor_stream.py", tmp_path)
    assert _written(tmp_path) == {"drive.csv"}
    # Fed one row at a time, the command printed each violation as it came (how many rows
    # were sent by then depends on the machine's speed).
    live = [line for line in stdout.splitlines() if line.startswith("  (after")]
    assert live[1].endswith("rows) car-2,6.7,-0.25,violated,6.7,v <= 30.0 [v <= 30]")
    assert "car-1: no violation" in stdout
    assert "car-2: 34 violated verdicts, the first at t = 6.7 s: robustness -0.25" in stdout
    assert "2 streams, 202 samples, 202 verdicts: 168 satisfied, 34 violated" in stdout
    assert "API and command line agree: 34 violated verdicts" in stdout


@pytest.mark.slow
def test_plan_custom_scenario(tmp_path):
    stdout = _run("plan_custom_scenario.py", tmp_path)
    assert _written(tmp_path) == {"around-the-wall.png"}
    assert (tmp_path / "around-the-wall.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "MILP: optimal" in stdout
    assert "exact robustness of the plan: 0.1000 (required >= 0.1)" in stdout


@pytest.mark.slow
def test_smooth_loss_jax(tmp_path):
    stdout = _run("smooth_loss_jax.py", tmp_path)
    assert _written(tmp_path) == {"path.csv"}
    line = next(s for s in stdout.splitlines() if s.startswith("met after"))
    smooth, exact = (float(part.split()[-1]) for part in line.split("<="))
    assert 0.05 < smooth <= exact
    path = np.loadtxt(tmp_path / "path.csv", delimiter=",", skiprows=1)
    assert path.shape == (26, 2) and np.allclose(path[0], 0.0)
