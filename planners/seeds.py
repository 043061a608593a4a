"""Warm starts of the MILP from the other planners: ``plan_milp(warm_start="gradient" | "mpc")``.

The MILP and the gradient planner never import each other; this module, above both, registers
them as seed sources of `planners.milp.planner` (imported by ``import planners``).
"""

from __future__ import annotations

import numpy as np

from planners.gradient.planner import GradientOptions
from planners.gradient.planner import plan_gradient
from planners.milp.planner import register_seed
from planners.mpc.loop import run_mpc
from planners.mpc.options import MpcOptions
from planners.plan import Plan
from planners.scenarios.scenario import Scenario

#: The gradient planner's options for ``plan_milp(warm_start="gradient")``: stop at the first
#: plan that meets the spec (min-input: with rho_min), which is enough for an incumbent
#: (longer runs: `benchmarks/bench_milp.py --warm-vs-cold`, docs/performance.md).
GRADIENT_WARM_START = {"stop_when_certified": True}


def gradient_seed(sc: Scenario) -> tuple[Plan, dict]:
    """The gradient planner's first plan that meets the spec, and its status and compile time."""
    seed = plan_gradient(sc, options=GradientOptions(**GRADIENT_WARM_START))
    return seed, {"exact_rho": float(seed.exact_rho), "status": seed.status.name,
                  "compile_time": float(seed.info.get("compile_time", 0.0))}


def mpc_seed(sc: Scenario) -> tuple[np.ndarray, dict]:
    """The receding-horizon MPC's closed-loop inputs over the horizon (`run_mpc`, linear plant,
    run for the horizon's length at most; zero inputs after it stops), and its robustness on
    the executed trajectory (truncated semantics)."""
    run = run_mpc(sc, MpcOptions(max_time=sc.horizon * sc.dt, threads=sc.options.threads))
    n_u = sc.system.input_steps(sc.horizon)
    inputs = np.zeros((n_u, sc.system.n_inputs))
    k = min(run.inputs.shape[0], n_u)
    inputs[:k] = run.inputs[:k]
    return inputs, {"exact_rho": float(run.spec_rho), "status": run.status.name,
                    "compile_time": 0.0}


register_seed("gradient", gradient_seed)
register_seed("mpc", mpc_seed)
