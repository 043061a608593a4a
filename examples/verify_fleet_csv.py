"""Verify a fleet of vehicle trajectories stored in a CSV file, from Python and from the shell.

What it shows:

* the long CSV layout that `stljax verify` reads: a header naming the columns, one row per
  sample, a trajectory ``id`` column, a ``time`` column in seconds and one column per signal
  (here ``x``, ``y`` in metres and the speed ``v`` in m/s);
* `stljax.open_trajectories`, which finds the columns by their header names and infers the
  time step ``dt`` from the time column;
* `stljax.parse` with the file's signal names, named regions and that ``dt`` (so the spec's
  interval bounds are seconds), and `stljax.verify` with its summary and, per violated
  trajectory, the critical time and the predicate that decided the robustness;
* the same check on the command line (``python -m stljax verify SPEC FILE --regions ...``),
  whose exit code is 1 because some trajectories violate the spec, and whose per-trajectory
  results file agrees with the Python API.

Run it (writes only into DIR, default a fresh temporary directory)::

    python examples/verify_fleet_csv.py [--out DIR]
"""

from __future__ import annotations

import argparse
import csv
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import stljax

# The spec, in the conventional syntax: never enter the obstacle, reach the goal between 4 s
# and 6 s, and never drive faster than 1.2 m/s. With dt given, [4,6] is in seconds.
SPEC = "G !((x, y) in obstacle) & F[4,6] ((x, y) in goal) & G (v <= 1.2)"
BOXES = {  # name -> (lower, upper) corners, metres
    "obstacle": ([1.5, -0.5], [2.5, 0.5]),
    "goal": ([4.0, -0.5], [5.0, 0.5]),
}
DT = 0.1  # seconds between samples in the file we write
DURATION = 6.0  # seconds


def fleet() -> dict[str, np.ndarray]:
    """Twelve trajectories ``id -> (T, 3)`` array of ``x, y, v``.

    Each vehicle drives along x and swerves sideways by ``amplitude`` around x = 2 m, where the
    obstacle is: a small swerve goes through it. Its final x decides whether it reaches the
    goal in time, and a long trip makes it too fast.
    """
    rng = np.random.default_rng(0)
    times = np.arange(round(DURATION / DT) + 1) * DT
    amplitude = [0.9, -0.8, 0.95, 0.2, -0.85, 0.3, 1.0, -0.9, 0.85, -0.95, 0.1, 0.9]
    final_x = [4.5, 4.6, 4.4, 4.5, 3.6, 4.5, 4.7, 6.9, 4.5, 4.3, 4.6, 4.8]
    trajectories = {}
    for k, (a, xf) in enumerate(zip(amplitude, final_x, strict=True)):
        x = xf * times / DURATION
        y = a * np.sin(np.pi * np.clip(x / 4.0, 0.0, 1.0)) + 0.02 * rng.standard_normal(x.size)
        v = np.hypot(np.gradient(x, DT), np.gradient(y, DT))
        trajectories[f"car-{k + 1:02d}"] = np.stack([x, y, v], axis=1)
    return trajectories


def write_csv(path: Path, trajectories: dict[str, np.ndarray]) -> None:
    """The long layout: ``id,time,x,y,v``, one row per sample."""
    with open(path, "w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(["id", "time", "x", "y", "v"])
        for key, samples in trajectories.items():
            for step, (x, y, v) in enumerate(samples):
                writer.writerow([key, f"{step * DT:.2f}", f"{x:.6f}", f"{y:.6f}", f"{v:.6f}"])


def write_regions(path: Path) -> None:
    """The regions TOML that ``stljax verify --regions`` reads (the same boxes as `BOXES`)."""
    lines = []
    for name, (lower, upper) in BOXES.items():
        lines += [f"[regions.{name}]", f"lower = {lower}", f"upper = {upper}", ""]
    path.write_text("\n".join(lines), encoding="utf-8")


def verify_in_python(csv_path: Path) -> stljax.VerificationResult:
    """Open the file, parse the spec with its signal names and dt, verify and report."""
    opened = stljax.open_trajectories(csv_path)  # columns by header name, dt from "time"
    for note in opened.notes:
        print(f"note: {note}")
    regions = {name: stljax.Polytope.from_box(lo, hi, name=name)
               for name, (lo, hi) in BOXES.items()}
    spec = stljax.parse(SPEC, signals=opened.signals, regions=regions, dt=opened.dt)
    result = stljax.verify(spec, opened, signals=opened.signals)

    summary = result.summary(worst=3)
    print(f"spec: {SPEC}")
    print(f"signals {', '.join(opened.signals)}; dt = {opened.dt} s")
    print(f"{summary.n} trajectories: {summary.satisfied} satisfied, {summary.violated} "
          f"violated, {summary.boundary} on the boundary, {summary.invalid} invalid")
    print(f"robustness: min {summary.minimum:.3f}, median {summary.median:.3f}, "
          f"max {summary.maximum:.3f}")
    print("violated trajectories (critical time = when the deciding sample was taken):")
    for i in np.flatnonzero(result.violated):
        seconds = int(result.critical_time[i]) * opened.dt  # critical_time is in steps
        print(f"  {result.label(i)}: robustness {result.robustness[i]:+.3f} at t = "
              f"{seconds:.1f} s, predicate {result.critical_label(i)}")
    return result


def verify_on_command_line(csv_path: Path, regions_path: Path, results_path: Path) -> int:
    """``python -m stljax verify``; returns its exit code (0 all satisfied, 1 some not)."""
    command = [sys.executable, "-m", "stljax", "verify", SPEC, str(csv_path),
               "--regions", str(regions_path), "--out", str(results_path), "--worst", "3"]
    print("$ " + shlex.join(["python", *command[1:]]))
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    print(done.stdout.rstrip())
    if done.returncode == 2:  # bad usage or unreadable input: the reason is on stderr
        print(done.stderr, file=sys.stderr)
    return done.returncode


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="output directory (default: a new temporary directory)")
    args = parser.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="stlkit-verify-fleet-"))
    out.mkdir(parents=True, exist_ok=True)

    csv_path, regions_path = out / "fleet.csv", out / "regions.toml"
    write_csv(csv_path, fleet())
    write_regions(regions_path)
    print(f"wrote {csv_path} and {regions_path}\n")

    print("== Python API ==")
    result = verify_in_python(csv_path)

    print("\n== command line ==")
    results_path = out / "results.csv"
    code = verify_on_command_line(csv_path, regions_path, results_path)
    expected = 0 if result.summary().all_satisfied else 1
    if code != expected:
        print(f"stljax verify exited {code}, expected {expected}", file=sys.stderr)
        return 1

    # Both routes must name the same violated trajectories.
    with open(results_path, newline="", encoding="utf-8") as handle:
        cli_violated = [row["trajectory"] for row in csv.DictReader(handle)
                        if row["status"] == "violated"]
    api_violated = [result.label(i) for i in np.flatnonzero(result.violated)]
    if cli_violated != api_violated:
        print(f"API and CLI disagree: {api_violated} vs {cli_violated}", file=sys.stderr)
        return 1
    print(f"\nAPI and command line agree: {len(api_violated)} violated "
          f"({', '.join(api_violated)}); per-trajectory results in {results_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
