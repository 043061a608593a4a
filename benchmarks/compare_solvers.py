"""Export the planner's MILPs to MPS and solve the same files with HiGHS and (if installed) Gurobi.

    python benchmarks/compare_solvers.py [--time-limit S] [--out-dir DIR] [--threads N] [NAME ...]

NAME is a built-in scenario, optionally ``name@T`` to set the stlpy constant ``T`` (e.g.
``narrow-passage@21``), or one of the issue sizes of `bench_milp.ISSUE`. Both encodings (ours
and stlpy's standard one) are exported; each MPS file is read back by a fresh HiGHS and, when
``gurobipy`` imports, by Gurobi, and both times and objectives are printed side by side.

Gurobi is optional: without ``gurobipy`` its columns read "not installed". Its pip package has a
size-limited licence (about 2000 variables and 2000 rows); larger models print "too large for
the licence". This is a script, not a test (pytest collects only ``bench_*.py``).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import highspy  # noqa: E402
from bench_milp import ISSUE  # noqa: E402
from bench_milp import scenario as bench_scenario  # noqa: E402

from planners.milp.options import MilpOptions  # noqa: E402
from planners.milp.planner import build_model  # noqa: E402
from planners.milp.solvers.highs import new_highs  # noqa: E402
from planners.milp.solvers.highs import plan_status  # noqa: E402
from planners.scenarios.scenario import builtin_scenarios  # noqa: E402
from planners.scenarios.scenario import load_scenario  # noqa: E402


def resolve(name: str):
    if name in ISSUE:
        return bench_scenario(name)
    if "@" in name:
        base, T = name.split("@", 1)
        return load_scenario(base).with_constants(T=float(T))
    return load_scenario(name)


def solve_highs(path: Path, time_limit: float, threads: int | None) -> tuple[str, float, float]:
    h = new_highs(verbose=False)
    h.readModel(str(path))
    h.setOptionValue("time_limit", float(time_limit))
    if threads:
        h.setOptionValue("threads", int(threads))
    start = time.perf_counter()
    h.run()
    elapsed = time.perf_counter() - start
    info = h.getInfo()
    feasible = info.primal_solution_status == highspy.kSolutionStatusFeasible
    obj = info.objective_function_value if feasible else float("nan")
    return str(plan_status(h.getModelStatus())), elapsed, obj


def solve_gurobi(path: Path, time_limit: float, threads: int | None):
    try:
        import gurobipy as gp
    except ImportError:
        return "not installed", float("nan"), float("nan")
    try:
        env = gp.Env(params={"OutputFlag": 0})
        model = gp.read(str(path), env=env)
        model.Params.TimeLimit = float(time_limit)
        if threads:
            model.Params.Threads = int(threads)
        start = time.perf_counter()
        model.optimize()
        elapsed = time.perf_counter() - start
    except gp.GurobiError as exc:
        if "size-limited" in str(exc) or "too large" in str(exc).lower():
            return "too large for the licence", float("nan"), float("nan")
        return f"error: {exc}", float("nan"), float("nan")
    status = {2: "optimal", 9: "time-limit", 3: "infeasible"}.get(model.Status,
                                                                  str(model.Status))
    obj = model.ObjVal if model.SolCount else float("nan")
    return status, elapsed, obj


def solve_scip(path: Path, time_limit: float, threads: int | None):
    """SCIP (PySCIPOpt) on the same file, to see whether a SCIP back end would pay."""
    try:
        import pyscipopt
    except ImportError:
        return "not installed", float("nan"), float("nan")
    model = pyscipopt.Model()
    model.hideOutput()
    model.readProblem(str(path))
    model.setParam("limits/time", float(time_limit))
    start = time.perf_counter()
    model.optimize()
    elapsed = time.perf_counter() - start
    status = model.getStatus()
    obj = model.getObjVal() if model.getNSols() else float("nan")
    return {"timelimit": "time-limit"}.get(status, status), elapsed, obj


def _num(value: float, unit: str = "") -> str:
    return f"{'-':>7s}" if value != value else f"{value:6.3g}{unit}"


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="scenarios (default: every built-in)")
    parser.add_argument("--time-limit", type=float, default=60.0)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--scip", action="store_true", help="also solve with SCIP (PySCIPOpt)")
    parser.add_argument("--encodings", default="strong,standard")
    parser.add_argument("--out-dir", default=None, help="keep the MPS files here")
    args = parser.parse_args(argv)
    out_dir = Path(args.out_dir) if args.out_dir else Path(tempfile.mkdtemp(prefix="stl-mps-"))
    out_dir.mkdir(parents=True, exist_ok=True)
    names = args.names or list(builtin_scenarios())
    print(f"{'model':34s} {'cols':>6s} {'rows':>6s} {'bin':>5s} | {'HiGHS':>22s} | "
          f"{'Gurobi':>30s} | {'SCIP':>24s}")
    for name in names:
        sc = resolve(name)
        for encoding in args.encodings.split(","):
            model = build_model(sc, MilpOptions(encoding=encoding))
            path = out_dir / f"{name.replace('@', '_T')}-{encoding}.mps"
            model.write_mps(path)
            size = model.size
            hs, ht, ho = solve_highs(path, args.time_limit, args.threads)
            gs, gt, go = solve_gurobi(path, args.time_limit, args.threads)
            ss, st, so = (solve_scip(path, args.time_limit, args.threads) if args.scip
                          else ("not run", float("nan"), float("nan")))
            print(f"{name + ' ' + encoding:34s} {size.n_columns:6d} {size.n_rows:6d} "
                  f"{size.n_binary:5d} | {hs:10s} {_num(ht, 's')} {_num(ho)} | "
                  f"{gs:16s} {_num(gt, 's')} {_num(go)} | {ss:10s} {_num(st, 's')} {_num(so)}",
                  flush=True)
    print(f"MPS files in {out_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
