"""Monitor a live stream of vehicle samples, with `stljax monitor` and with `stljax.Monitor`.

What it shows:

* a CSV stream as a vehicle logger would write it: a header, then one row per vehicle and
  sample (``vehicle``, ``time`` in seconds, speed ``v`` in m/s, ``brake`` pedal in [0, 1]),
  two vehicles interleaved;
* ``python -m stljax monitor SPEC --signals v,brake --dt 0.1 --stream-column vehicle
  --violations`` at the end of a pipe: the rows are written to its standard input one at a
  time, and each violation comes back as soon as it is final (3 s after its sample here, the
  horizon of ``F[0,3]``), while the vehicles are still driving; its exit code is 1;
* `stljax.Monitor` fed the same samples directly, both vehicles in step (``streams=2``), and
  agreeing with the command line on every violation.

Run it (writes only into DIR, default a fresh temporary directory)::

    python examples/monitor_stream.py [--out DIR]

or print the stream and pipe it into the command yourself::

    python examples/monitor_stream.py --print | stljax monitor \\
        "v <= 30 & (brake >= 0.5 -> F[0,3] v <= 5)" --signals v,brake --dt 0.1 \\
        --stream-column vehicle --violations
"""

from __future__ import annotations

import argparse
import csv
import shlex
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

import stljax

# Never above 30 m/s; after a hard brake (pedal >= 0.5), below 5 m/s within 3 s.
SPEC = "v <= 30 & (brake >= 0.5 -> F[0,3] v <= 5)"
SIGNALS = ["v", "brake"]
DT = 0.1  # seconds between samples
DURATION = 10.0  # seconds
VEHICLES = {  # name -> (acceleration m/s^2, top speed m/s, brake time s, pedal, deceleration)
    "car-1": (2.1, 22.0, 6.0, 0.8, 8.5),  # keeps the limit, stops in time
    "car-2": (4.5, 31.5, 8.0, 0.75, 3.0),  # too fast, then brakes too softly
}


def drive() -> dict[str, np.ndarray]:
    """Each vehicle's ``(T, 2)`` samples of ``v, brake``."""
    times = np.arange(round(DURATION / DT) + 1) * DT
    out = {}
    for name, (accel, top, brake_at, pedal, decel) in VEHICLES.items():
        v = np.minimum(accel * times, top)
        braking = times >= brake_at
        v_brake = np.minimum(accel * brake_at, top) - decel * (times - brake_at)
        v = np.round(4 * np.where(braking, np.maximum(v_brake, 0.0), v)) / 4  # 0.25 m/s steps
        out[name] = np.stack([v, np.where(braking, pedal, 0.0)], axis=1)
    return out


def rows(samples: dict[str, np.ndarray]) -> list[str]:
    """The CSV stream: a header, then the vehicles' samples interleaved, time by time."""
    lines = ["vehicle,time,v,brake"]
    for step in range(len(next(iter(samples.values())))):
        for name, table in samples.items():
            v, brake = table[step]
            lines.append(f"{name},{step * DT:.1f},{v:g},{brake:g}")
    return lines


def monitor_on_command_line(lines: list[str]) -> tuple[int, list[dict[str, str]]]:
    """Pipe ``lines`` one at a time into ``python -m stljax monitor``; its exit code and the
    violations it printed, each as it came."""
    command = [sys.executable, "-m", "stljax", "monitor", SPEC, "--signals", ",".join(SIGNALS),
               "--dt", str(DT), "--stream-column", "vehicle", "--violations"]
    print("$ ... | " + shlex.join(["stljax", *command[3:]]))
    process = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, bufsize=1)
    printed: list[str] = []
    sent = [0]  # data rows written when each line came back

    def read() -> None:
        for line in process.stdout:
            printed.append(line)
            if len(printed) <= 4:  # the header and the first violations, as they arrive
                print(f"  (after {sent[0]:3d} rows) {line.rstrip()}")

    reader = threading.Thread(target=read)
    reader.start()
    process.stdin.write(lines[0] + "\n")  # the header; the command answers with its own
    process.stdin.flush()
    while not printed and process.poll() is None:
        time.sleep(0.01)
    for line in lines[1:]:  # at 10 times the vehicles' pace
        process.stdin.write(line + "\n")
        process.stdin.flush()
        sent[0] += 1
        time.sleep(DT / len(VEHICLES) / 10)
    process.stdin.close()
    reader.join()
    code = process.wait()
    print(f"  ... {len(printed) - 1} violations in all; on stderr:")
    for line in process.stderr.read().splitlines():
        print(f"  {line}")
    return code, list(csv.DictReader(printed))


def monitor_in_python(samples: dict[str, np.ndarray]) -> list[tuple[str, float, str]]:
    """`stljax.Monitor` over both vehicles in step: (vehicle, time, robustness) of each
    violated verdict, as the command line prints them."""
    names = list(samples)
    monitor = stljax.Monitor(SPEC, signals=SIGNALS, dt=DT, streams=len(names),
                             dtype="float64", explain=True)
    stacked = np.stack([samples[name] for name in names])  # (B, T, n)
    found = []

    def collect(done: stljax.Verdicts) -> None:
        for b, name in enumerate(names):
            for k in np.flatnonzero(done.robustness[b] < 0):
                found.append((name, round(float(done.times[k]), 9),
                              repr(float(done.robustness[b, k]))))

    for step in range(stacked.shape[1]):
        collect(monitor.update(stacked[:, step]))  # one sample per vehicle
    collect(monitor.finish())
    return sorted(found)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="output directory (default: a new temporary directory)")
    parser.add_argument("--print", action="store_true",
                        help="only print the CSV stream to stdout (for a shell pipe)")
    args = parser.parse_args(argv)
    samples = drive()
    lines = rows(samples)
    if args.print:
        print("\n".join(lines))
        return 0
    out = args.out or Path(tempfile.mkdtemp(prefix="stlkit-monitor-stream-"))
    out.mkdir(parents=True, exist_ok=True)
    (out / "drive.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"spec: {SPEC}")
    print(f"wrote {out / 'drive.csv'}: {len(lines) - 1} rows, {len(samples)} vehicles\n")

    print("== command line, fed one row at a time ==")
    code, violations = monitor_on_command_line(lines)
    if code != 1:
        print(f"stljax monitor exited {code}, expected 1", file=sys.stderr)
        return 1
    for name in samples:
        mine = [v for v in violations if v["stream"] == name]
        if mine:
            first = mine[0]
            print(f"{name}: {len(mine)} violated verdicts, the first at t = {first['time']} s: "
                  f"robustness {first['robustness']}, predicate {first['critical_predicate']} "
                  f"at t = {first['critical_time']} s")
        else:
            print(f"{name}: no violation")

    print("\n== Python API (stljax.Monitor, streams=2) ==")
    api = monitor_in_python(samples)
    cli = sorted((v["stream"], float(v["time"]), v["robustness"]) for v in violations
                 if v["verdict"] == "violated")
    if api != cli:
        print(f"API and command line disagree:\n{api}\n{cli}", file=sys.stderr)
        return 1
    print(f"API and command line agree: {len(api)} violated verdicts")
    return 0


if __name__ == "__main__":
    sys.exit(main())
