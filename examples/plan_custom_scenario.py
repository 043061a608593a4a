"""Plan a custom scenario written in TOML with the MILP planner, re-check it and plot it.

What it shows:

* a scenario written from scratch as TOML text (the format of ``planners/scenarios/*.toml``):
  the built-in 2-D double integrator (state ``x, y, vx, vy``, input the two accelerations),
  state and input bounds, an obstacle and a goal region, the spec in the paper's syntax and
  the planner options in the ``[planner]`` table;
* `planners.Scenario.from_toml`, which validates all of it (a mistake raises a `ScenarioError`
  naming the bad value), and `planners.plan_milp`, the exact big-M MILP solved by HiGHS;
* re-checking the plan independently with the exact robustness kernel, `stljax.robustness`;
* a figure of the plan over the regions, written to a PNG (matplotlib, no display needed).

Run it (writes only into DIR, default a fresh temporary directory)::

    python examples/plan_custom_scenario.py [--out DIR]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

import planners
import stljax
from planners.plots.scene import plot_plan

# Seconds everywhere: dt is the sampling period, and with it the spec's interval bounds are
# seconds too (ev_[6,8] is steps 12..16). X(1:2,t) is the position (x, y), 1-based as in the
# paper. Every option of the planner lives in [planner], so plan_milp(scenario) needs no
# keyword arguments.
SCENARIO_TOML = """
name = "around-the-wall"
description = "Start left of a wall, go around it and be in the goal between 6 s and 8 s."
system = "double-integrator-2d"
dt = 0.5
x0 = [0.0, 0.0, 0.0, 0.0]
spec = "alw(not(X(1:2,t) in wall)) and ev_[6,8](X(1:2,t) in goal)"

[bounds]
state_lower = [-1.0, -2.0, -1.0, -1.0]
state_upper = [5.0, 2.0, 1.0, 1.0]
input_lower = [-0.5, -0.5]
input_upper = [0.5, 0.5]

[regions]
wall = { lower = [1.5, -1.0], upper = [2.5, 1.0], role = "obstacle" }
goal = { xs = [3.5, 4.5, 4.5, 3.5], ys = [-0.5, -0.5, 0.5, 0.5], role = "goal" }

[planner]
objective = "min-input"   # minimise sum |u| subject to robustness >= rho_min
rho_min = 0.1             # metres of margin from the wall and inside the goal
big_m = "tight"
time_limit = 30.0
"""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="output directory (default: a new temporary directory)")
    args = parser.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="stlkit-plan-scenario-"))
    out.mkdir(parents=True, exist_ok=True)

    scenario = planners.Scenario.from_toml(SCENARIO_TOML, source="<example>")
    print(f"scenario {scenario.name}: {scenario.description}")
    print(f"spec {scenario.formula}; horizon {scenario.horizon} steps of {scenario.dt} s")

    plan = planners.plan_milp(scenario)
    print(f"MILP: {plan.status} ({plan.status.message})")
    if not plan.status.has_plan:
        return 1
    print(f"  sum |u| = {plan.input_l1:.4f}, solver's rho = {plan.solver_rho:.4f}, "
          f"solved in {plan.solve_time:.2f} s")

    # Never take the solver's word for it: evaluate the plan's signal (T+1, 4) exactly.
    rho = float(stljax.robustness(scenario.formula, plan.signal))
    rho_min = scenario.options.rho_min
    print(f"exact robustness of the plan: {rho:.4f} (required >= {rho_min})")
    if not np.isclose(rho, plan.exact_rho, atol=1e-9) or not plan.meets:
        print("the plan does not meet the requirement", file=sys.stderr)
        return 1

    inside = scenario.regions["goal"].contains(plan.signal[:, :2])  # (T+1,) bool
    print(f"in the goal at t = {', '.join(f'{t:g}' for t in plan.times[inside])} s")

    figure = out / f"{scenario.name}.png"
    plot_plan(scenario, plan, path=figure)
    print(f"figure written to {figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
