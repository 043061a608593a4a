"""Verify a fleet stored as Parquet files, in one process and on a local Dask cluster.

What it shows:

* the long Parquet layout that `stljax verify` reads: one row per sample, a trajectory ``id``
  column, a ``time`` column in seconds and one column per signal, here the twelve vehicles of
  ``verify_fleet_csv.py`` split over three files, four drives each;
* `stljax.verify` on the directory: columns found by name, ``dt`` inferred from the time column
  and checked per trajectory, results naming each trajectory's file;
* the same run on a local Dask cluster of two worker processes
  (``python -m stljax verify SPEC DIR --workers 2 --out verdicts.parquet``), whose Parquet
  results hold the same verdicts as the Python API, row for row.

Needs the ``stlkit[fleet]`` extra (pyarrow, dask). Run it (writes only into DIR, default a
fresh temporary directory)::

    python examples/verify_fleet_parquet.py [--out DIR]
"""

from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from verify_fleet_csv import BOXES
from verify_fleet_csv import DT
from verify_fleet_csv import SPEC
from verify_fleet_csv import fleet
from verify_fleet_csv import write_regions

import stljax


def write_parquet(directory: Path, trajectories: dict[str, np.ndarray]) -> None:
    """Three files of four drives each, long form: ``id, time, x, y, v``."""
    directory.mkdir(parents=True, exist_ok=True)
    names = list(trajectories)
    for f in range(3):
        part = names[4 * f : 4 * f + 4]
        samples = np.concatenate([trajectories[k] for k in part])
        steps = [len(trajectories[k]) for k in part]
        pq.write_table(pa.table({
            "id": np.repeat(part, steps),
            "time": np.concatenate([np.arange(n) * DT for n in steps]),
            "x": samples[:, 0], "y": samples[:, 1], "v": samples[:, 2],
        }), directory / f"day{f + 1}.parquet")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="output directory (default: a new temporary directory)")
    args = parser.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="stlkit-verify-parquet-"))
    logs, regions_path, verdicts = out / "logs", out / "regions.toml", out / "verdicts.parquet"
    write_parquet(logs, fleet())
    write_regions(regions_path)
    print(f"wrote {logs}/day1..3.parquet and {regions_path}\n")

    print("== Python API, one process ==")
    regions = {name: stljax.Polytope.from_box(lo, hi, name=name)
               for name, (lo, hi) in BOXES.items()}
    spec = stljax.parse(SPEC, signals=["x", "y", "v"], regions=regions, dt=DT)
    result = stljax.verify(spec, logs)
    for note in result.notes:
        print(f"note: {note}")
    summary = result.summary()
    print(f"{summary.n} trajectories: {summary.satisfied} satisfied, {summary.violated} "
          f"violated, {summary.invalid} invalid")
    api = {(result.files[i], result.ids[i]): result.robustness[i] for i in range(len(result))}

    print("\n== command line, local Dask cluster of 2 worker processes ==")
    command = [sys.executable, "-m", "stljax", "verify", SPEC, str(logs), "--regions",
               str(regions_path), "--workers", "2", "--out", str(verdicts), "--worst", "3"]
    print("$ " + shlex.join(["python", *command[1:]]))
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    print(done.stdout.rstrip())
    if done.returncode != (0 if summary.all_satisfied else 1):
        print(f"stljax verify exited {done.returncode}:\n{done.stderr}", file=sys.stderr)
        return 1
    rows = pq.read_table(verdicts).to_pylist()
    cluster = {(r["file"], r["trajectory"]): r["robustness"] for r in rows}
    if cluster != api:
        print(f"API and cluster disagree:\n{api}\n{cluster}", file=sys.stderr)
        return 1
    print(f"\nAPI and cluster agree on all {len(rows)} trajectories, bit for bit; verdicts "
          f"in {verdicts}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
