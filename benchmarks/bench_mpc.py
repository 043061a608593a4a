"""Benchmarks of the receding-horizon MPC on the paper's two scenarios.

For Go-To-Goal and Multi-Waypoint, closed loop on the double integrator: total and per-step
(median, p95, max) HiGHS time, the MPC's own Python time per step, MIP steps and lazy solves,
for obstacle rows lazy vs full and with vs without warm start (HiGHS's state kept between
steps and the shifted previous plan given to MIP solves; the basis only; the solver's state
cleared before every step). The paper reports 3.5 s (Go-To-Goal) and 4.7 s (Multi-Waypoint) with
Gurobi on an i9; the target here is under 1 s of solver time per scenario and a p95 under
20 ms per step on 2 cores. Each run also meets every goal window (checked).

With ``--benchmark-disable`` (CI) only the lazy, warm-started runs execute (a few seconds
each); ``STLKIT_BENCH_FULL=1`` adds the full-encoding and cold-start variants and the unicycle
plant. Also a script that prints one row per variant, all measured in the same process::

    .venv/bin/python benchmarks/bench_mpc.py [--threads N] [--repeat N] [--solver gurobi] [NAME ...]
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

from planners.mpc.loop import run_mpc
from planners.mpc.options import MpcOptions
from planners.scenarios.scenario import load_scenario

FULL = os.environ.get("STLKIT_BENCH_FULL") == "1"
SCENARIOS = ("go-to-goal", "multi-waypoint")

# label -> MpcOptions fields
# warm: HiGHS's basis kept between steps and the shifted plan given to MIP solves (the
# default); warm-basis: the basis only; cold: the solver's state cleared before every step.
VARIANTS = {
    "lazy-warm": {"obstacles": "lazy", "warm_start": True},
    "lazy-warm-basis": {"obstacles": "lazy", "warm_start": True, "mip_start": False},
    "lazy-cold": {"obstacles": "lazy", "warm_start": False},
    "full-warm": {"obstacles": "full", "warm_start": True},
    "full-warm-basis": {"obstacles": "full", "warm_start": True, "mip_start": False},
    "full-cold": {"obstacles": "full", "warm_start": False},
    "lazy-warm-unicycle": {"obstacles": "lazy", "warm_start": True, "plant": "unicycle"},
}
DEFAULT = ("lazy-warm",)


def figures(result) -> dict:
    """The per-run figures reported in ``extra_info`` and by the script."""
    t = result.times
    mip = t.live_binaries > 0
    return {
        "success": result.success,
        "steps": result.n_steps,
        "goals_met_s": [None if g.met_step is None else round(g.met_step * result.dt, 2)
                        for g in result.goals],
        "solve_total_s": round(result.total_solve_time, 4),
        "solve_median_ms": round(t.percentile("solve", 50) * 1e3, 3),
        "solve_p95_ms": round(t.percentile("solve", 95) * 1e3, 3),
        "solve_max_ms": round(t.percentile("solve", 100) * 1e3, 3),
        "python_total_s": round(result.total_python_time, 4),
        "python_median_ms": round(t.percentile("python", 50) * 1e3, 3),
        "mip_steps": int(mip.sum()),
        "mip_median_ms": round(float(np.median(t.solve[mip])) * 1e3, 3) if mip.any() else 0.0,
        "lp_median_ms": round(float(np.median(t.solve[~mip])) * 1e3, 3) if (~mip).any()
        else 0.0,
        "lazy_solves": int(t.lazy_iterations.sum()),
        "build_ms": round(result.build_time * 1e3, 2),
        "spec_rho": round(result.spec_rho, 5),
    }


def _cases():
    labels = VARIANTS if FULL else DEFAULT
    return [(name, label) for name in SCENARIOS for label in labels]


@pytest.mark.parametrize("name, variant", _cases())
def test_closed_loop(benchmark, name, variant):
    benchmark.group = f"mpc {name}"
    scenario = load_scenario(name)
    options = MpcOptions(**VARIANTS[variant], threads=1)
    result = benchmark.pedantic(run_mpc, args=(scenario, options), rounds=1, iterations=1)
    info = figures(result)
    benchmark.extra_info.update(info)
    assert result.success, result.summary()
    assert all(g.satisfied for g in result.goals)


def main(argv: list[str]) -> int:
    threads, repeat, solver = 1, 1, "highs"
    if "--solver" in argv:
        k = argv.index("--solver")
        solver = argv[k + 1]
        del argv[k: k + 2]
    for flag in ("--threads", "--repeat"):
        if flag in argv:
            k = argv.index(flag)
            value = int(argv[k + 1])
            del argv[k: k + 2]
            if flag == "--threads":
                threads = value
            else:
                repeat = value
    names = argv or list(SCENARIOS)
    columns = ("success", "steps", "goals_met_s", "solve_total_s", "solve_median_ms",
               "solve_p95_ms", "solve_max_ms", "mip_steps", "mip_median_ms", "lp_median_ms",
               "python_total_s", "python_median_ms", "lazy_solves")
    print(f"solver {solver}, threads = {threads}; each row: the run with the least solver "
          f"time of {repeat}")
    print(" | ".join(["scenario", "variant", *columns]))
    for name in names:
        scenario = load_scenario(name)
        for label, kwargs in VARIANTS.items():
            options = MpcOptions(threads=threads, solver=solver, **kwargs)
            runs = [figures(run_mpc(scenario, options)) for _ in range(repeat)]
            info = min(runs, key=lambda r: r["solve_total_s"])
            print(" | ".join([name, label, *(str(info[c]) for c in columns)]), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
