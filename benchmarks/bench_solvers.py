"""The solver table of issue 22: stlpy + Gurobi, our encoding on Gurobi, ours on HiGHS, the MPC.

For each of stlpy's seven benchmarks at its default horizon, go-to-goal@40, and the seven at
the reduced horizons of `bench_milp.SMALL` (``NAME@small``, where stlpy's own models fit the
size-limited licence), in one run:

- ``stlpy+Gurobi``: stlpy's own `GurobiMICPSolver` on stlpy's own benchmark class, built the
  way stlpy's example scripts build it (same regions, x0, state and input bounds as our
  scenario; robustness maximised, no quadratic cost, and without stlpy's ``rho >= 0`` row, so
  both sides solve the same max-rho MILP). Set-up and solve seconds; "too large" where its
  model exceeds the size-limited licence of pip's gurobipy.
- ``ours/Gurobi``: `plan_milp(scenario, solver="gurobi")`, wall-clock of the whole call
  (build, value cuts, solve, exact re-check).
- ``ours/HiGHS``: the same on HiGHS, cold; and from the gradient warm start
  (``warm_start="gradient"``), the gradient planner's seconds included (its JAX compilation
  is done once before, outside the timing).

and for the paper's two scenarios, the closed-loop MPC in full mode (a MILP every step, as in
the paper) on both solvers: solver seconds against the paper's 3.5 s / 4.7 s (Gurobi, i9).
Each cell is the fastest of ``--repeat`` runs (default 3); every plan's exact robustness is
checked, and the table says where the solvers disagree.

    .venv/bin/python benchmarks/bench_solvers.py [--repeat N] [--no-mpc] [NAME ...]

Under pytest (``--benchmark-disable`` in CI) one small case runs every MILP column once and
checks that they reach the same optimum (the full-mode MPC on both solvers is a test of
``tests/test_milp_solvers.py``).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from planners.errors import SolverUnavailableError  # noqa: E402
from planners.milp.planner import plan_milp  # noqa: E402
from planners.mpc.loop import run_mpc  # noqa: E402
from planners.mpc.options import MpcOptions  # noqa: E402
from planners.scenarios.scenario import Scenario  # noqa: E402
from planners.scenarios.scenario import load_scenario  # noqa: E402

STLPY_BENCHMARKS = ("reach-avoid", "either-or", "narrow-passage", "multi-target",
                    "random-multitarget", "stepping-stones", "door-puzzle")
GO_TO_GOAL_40 = "alw(not(X(1:2,t) in obstacle)) and ev_[3,4](X(1:2,t) in goal)"
#: The paper's closed-loop solver seconds (Gurobi on an i9), full mode.
PAPER_MPC = {"go-to-goal": 3.5, "multi-waypoint": 4.7}


def scenario(name: str) -> Scenario:
    """A row's scenario: a built-in at its default horizon, go-to-goal@40, ``NAME@small`` (the
    reduced horizons of `bench_milp.SMALL`, where stlpy's models fit the free licence) or
    ``NAME@T``."""
    if name == "go-to-goal@40":
        return dataclasses.replace(load_scenario("go-to-goal"), spec=GO_TO_GOAL_40)
    if name.endswith("@small"):
        from bench_milp import SMALL

        return load_scenario(name[: -len("@small")]).with_constants(**SMALL[name[:-6]])
    if "@" in name:
        base, T = name.split("@", 1)
        return load_scenario(base).with_constants(T=float(T))
    return load_scenario(name)


# ---------------------------------------------------------------------------------------------
# stlpy


def _box(sc: Scenario, name: str) -> tuple[float, float, float, float]:
    """stlpy's ``(xmin, xmax, ymin, ymax)`` of an axis-aligned region of ``sc``."""
    poly = sc.regions[name]
    normals, offsets = np.asarray(poly.normals), np.asarray(poly.offsets)
    bounds = {}
    for n, b in zip(normals, offsets, strict=True):
        axis = int(np.flatnonzero(n)[0])
        bounds[(axis, n[axis] > 0)] = b / n[axis]
    return bounds[(0, False)], bounds[(0, True)], bounds[(1, False)], bounds[(1, True)]


def stlpy_benchmark(name: str, sc: Scenario):
    """stlpy's benchmark object for our scenario ``name`` (its parameters as in the TOML)."""
    from stlpy import benchmarks as b

    T = int(round(sc.constants.get("T", sc.horizon)))
    if name == "reach-avoid":
        return b.ReachAvoid(_box(sc, "goal"), _box(sc, "obstacle"), T)
    if name == "either-or":
        return b.EitherOr(_box(sc, "goal"), _box(sc, "target1"), _box(sc, "target2"),
                          _box(sc, "obstacle"), T, int(sc.constants["dwell"]))
    if name == "narrow-passage":
        return b.NarrowPassage(T)
    if name == "multi-target":
        return b.RandomMultitarget(1, 5, 2, T, seed=0)
    if name == "random-multitarget":
        return b.RandomMultitarget(4, 3, 2, T, seed=3)
    if name == "stepping-stones":
        return b.SteppingStones(15, T, seed=1)
    if name == "door-puzzle":
        return b.DoorPuzzle(T, 2)
    raise KeyError(name)


@dataclasses.dataclass(frozen=True)
class Cell:
    status: str
    seconds: float = math.nan
    setup: float = math.nan
    value: float = math.nan
    note: str = ""


def run_stlpy(name: str, sc: Scenario, time_limit: float) -> Cell:
    """stlpy's GurobiMICPSolver on its own benchmark (set-up and solve seconds, rho)."""
    try:
        import gurobipy as gp
        from stlpy.solvers import GurobiMICPSolver
    except ImportError as exc:
        return Cell(f"not installed ({exc.name})")
    name = name.split("@", 1)[0]
    if name not in STLPY_BENCHMARKS:
        return Cell("-")
    class FreeRho(GurobiMICPSolver):
        """stlpy's solver without its ``rho >= 0`` row: max rho also where the spec cannot
        be met (the reduced horizons), as our max-rho model."""

        def AddRobustnessConstraint(self, rho_min=0.0):  # noqa: N802 - stlpy's name
            self.rho.LB = -gp.GRB.INFINITY

    bench = stlpy_benchmark(name, sc)
    start = time.perf_counter()
    spec = bench.GetSpecification()
    solver = FreeRho(spec, bench.GetSystem(), np.asarray(sc.x0, float),
                     int(round(sc.constants.get("T", sc.horizon))), verbose=False)
    solver.AddControlBounds(np.asarray(sc.input_lower), np.asarray(sc.input_upper))
    solver.AddStateBounds(np.asarray(sc.state_lower), np.asarray(sc.state_upper))
    solver.model.setParam("TimeLimit", time_limit)
    setup = time.perf_counter() - start
    start = time.perf_counter()
    try:
        _, _, rho, _ = solver.Solve()
    except gp.GurobiError as exc:
        if exc.errno == 10010:
            solver.model.update()
            return Cell("too large", note=f"{solver.model.NumVars} variables, "
                                          f"{solver.model.NumConstrs} rows")
        return Cell(f"error: {exc}")
    seconds = time.perf_counter() - start
    status = {2: "optimal", 9: "time-limit", 3: "infeasible"}.get(solver.model.Status,
                                                                  str(solver.model.Status))
    return Cell(status, seconds, setup, float(rho))


# ---------------------------------------------------------------------------------------------
# ours


def run_ours(sc: Scenario, solver: str, warm_start: str | None = None) -> Cell:
    """`plan_milp`: wall-clock of the whole call; the value is the exact robustness."""
    start = time.perf_counter()
    try:
        plan = plan_milp(sc, warm_start=warm_start, solver=solver)
    except SolverUnavailableError as exc:
        return Cell("too large" if "too large" in str(exc) else "unavailable", note=str(exc))
    seconds = time.perf_counter() - start
    note = "" if plan.exact_rho >= plan.solver_rho - 1e-6 else "exact rho below the solver's"
    return Cell(str(plan.status), seconds, value=float(plan.objective), note=note)


def run_mpc_full(name: str, solver: str) -> Cell:
    result = run_mpc(load_scenario(name), MpcOptions(obstacles="full", solver=solver,
                                                     threads=1))
    return Cell("success" if result.success else str(result.status),
                float(result.total_solve_time), value=float(result.spec_rho))


def fastest(run, repeat: int) -> Cell:
    cells = [run() for _ in range(repeat)]
    timed = [c for c in cells if math.isfinite(c.seconds)]
    return min(timed, key=lambda c: c.seconds) if timed else cells[0]


# ---------------------------------------------------------------------------------------------
# the table


def _s(cell: Cell) -> str:
    if not math.isfinite(cell.seconds):
        return cell.status
    mark = "" if cell.status in ("optimal", "success") else f" ({cell.status})"
    return f"{cell.seconds:.3f}{mark}"


def _key(cell: Cell) -> float:
    return cell.seconds if math.isfinite(cell.seconds) else math.inf


def _ratio(a: Cell, b: Cell) -> str:
    if math.isfinite(a.seconds) and math.isfinite(b.seconds) and b.seconds > 0:
        return f"{a.seconds / b.seconds:.1f}x"
    return "-"


def table(names: list[str], *, repeat: int, time_limit: float = 120.0,
          mpc: bool = True) -> str:
    head = ("| benchmark | stlpy+Gurobi set-up + solve s | ours/Gurobi s | ours/HiGHS cold s | "
            "ours/HiGHS gradient-warm s | objective (stlpy / ours) | HiGHS cold / Gurobi | "
            "HiGHS best / Gurobi | stlpy / ours on Gurobi |")
    lines = [head, "|" + " --- |" * 9]
    for name in names:
        sc = scenario(name)
        plan_milp(sc, warm_start="gradient")  # compile the gradient planner once (JAX)
        stlpy = fastest(lambda: run_stlpy(name, sc, time_limit), repeat)  # noqa: B023
        gurobi = fastest(lambda: run_ours(sc, "gurobi"), repeat)  # noqa: B023
        cold = fastest(lambda: run_ours(sc, "highs"), repeat)  # noqa: B023
        warm = fastest(lambda: run_ours(sc, "highs", "gradient"), repeat)  # noqa: B023
        stlpy_total = Cell(stlpy.status, stlpy.setup + stlpy.seconds, value=stlpy.value)
        stlpy_text = (f"{stlpy.setup:.3f} + {stlpy.seconds:.3f}"
                      if math.isfinite(stlpy.seconds) else stlpy.status)
        values = {round(c.value, 5) for c in (gurobi, cold, warm) if math.isfinite(c.value)}
        ours_rho = "/".join(f"{v:g}" for v in sorted(values)) or "-"
        stlpy_rho = f"{stlpy.value:.5g}" if math.isfinite(stlpy.value) else "-"
        notes = {c.note for c in (gurobi, cold, warm) if c.note}
        lines.append(f"| {name} | {stlpy_text} | {_s(gurobi)} | {_s(cold)} | {_s(warm)} | "
                     f"{stlpy_rho} / {ours_rho}{' ' + '; '.join(notes) if notes else ''} | "
                     f"{_ratio(cold, gurobi)} | {_ratio(min(cold, warm, key=_key), gurobi)} | "
                     f"{_ratio(stlpy_total, gurobi)} |")
        print(lines[-1], file=sys.stderr, flush=True)
    if mpc:
        lines += ["", "| MPC, full mode (a MILP every step) | HiGHS solver s | Gurobi solver s "
                      "| paper (Gurobi, i9) s |", "|" + " --- |" * 4]
        for name in PAPER_MPC:
            highs = fastest(lambda: run_mpc_full(name, "highs"), repeat)  # noqa: B023
            gurobi = fastest(lambda: run_mpc_full(name, "gurobi"), repeat)  # noqa: B023
            lines.append(f"| {name} | {_s(highs)} | {_s(gurobi)} | {PAPER_MPC[name]} |")
            print(lines[-1], file=sys.stderr, flush=True)
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# pytest: every column once on a small case, all at the same optimum


def test_every_column_reaches_the_same_optimum():
    pytest.importorskip("gurobipy")
    pytest.importorskip("stlpy")
    sc = load_scenario("reach-avoid")
    stlpy = run_stlpy("reach-avoid", sc, 60.0)
    ours = [run_ours(sc, "gurobi"), run_ours(sc, "highs")]
    assert stlpy.status == "optimal" and all(c.status == "optimal" for c in ours)
    for cell in ours:
        assert cell.value == pytest.approx(stlpy.value, abs=1e-6) and not cell.note


def main(argv: list[str]) -> int:
    repeat = 3
    if "--repeat" in argv:
        k = argv.index("--repeat")
        repeat = int(argv[k + 1])
        del argv[k: k + 2]
    mpc = "--no-mpc" not in argv
    argv = [a for a in argv if a != "--no-mpc"]
    names = argv or [*STLPY_BENCHMARKS, "go-to-goal@40",
                     *(f"{name}@small" for name in STLPY_BENCHMARKS)]
    print(table(names, repeat=repeat, mpc=mpc))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
