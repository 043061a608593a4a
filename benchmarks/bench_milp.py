"""Benchmarks of the MILP planner on every built-in scenario.

Build time and solve time are measured separately, with the model size in ``extra_info``, for:
our encoding with tight big-M (1 and 2 HiGHS threads), our encoding with the paper's M = 1e3,
and stlpy's standard encoding (the baseline; same problem, same HiGHS, same run).

By default each scenario runs at a reduced horizon so that the file passes quickly with
``--benchmark-disable`` in CI; ``STLKIT_BENCH_FULL=1`` uses the scenarios' real horizons
(Go-To-Goal T = 200, Multi-Waypoint T = 300, the stlpy horizons).

Also a script: ``python benchmarks/bench_milp.py [--full | --issue] [--time-limit S]
[--variants A,B] [NAME ...]`` prints one table row per (scenario, variant) with status,
objective, gap, times and sizes, and the ratio of the standard encoding's solve time to ours
(``--issue``: the sizes quoted in issue 5, e.g. ``narrow-passage@21``, ``go-to-goal@200``).
``--formulations NAME`` compares the formulation measures (tight M, reachable bounds, value
cuts, a gradient warm start, lazy rows) on one scenario;
``--warm-vs-cold NAME ...`` times `plan_milp` cold and warm-started from a gradient plan;
``--tighten NAME ...`` times min-input plans cold, and from a gradient plan or the cold
optimum with and without objective-cutoff bound tightening.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time

import pytest

from planners.milp.lazy import LazyOptions
from planners.milp.options import MilpOptions
from planners.milp.planner import build_model
from planners.milp.planner import plan_from_solution
from planners.milp.planner import plan_milp
from planners.scenarios.scenario import Scenario
from planners.scenarios.scenario import load_scenario

FULL = os.environ.get("STLKIT_BENCH_FULL") == "1"
TIME_LIMIT = float(os.environ.get("STLKIT_BENCH_TIME_LIMIT", "120" if FULL else "30"))

# Reduced instances for CI: (constants, or a spec override for the paper scenarios).
SMALL = {
    "reach-avoid": {"T": 8},
    "either-or": {"T": 10, "dwell": 2, "latest": 8},
    "narrow-passage": {"T": 10},
    "multi-target": {"T": 8},
    "random-multitarget": {"T": 8},
    "stepping-stones": {"T": 6},
    "door-puzzle": {"T": 10},
    "go-to-goal": "alw(not(X(1:2,t) in obstacle)) and ev_[3,4](X(1:2,t) in goal)",
    # Windows this short cannot be met with rho >= 0.2 (best rho -0.2): maximise rho instead.
    "multi-waypoint": ("alw(not(X(1:2,t) in obstacle)) and ev_[1.5,2](X(1:2,t) in waypoint1)"
                       " and ev_[3.5,4](X(1:2,t) in waypoint2)"),
}
SCENARIOS = tuple(SMALL)

# The sizes quoted in issue 5 (stlpy-encoding HiGHS/Gurobi times, and stlpy's published ones).
ISSUE = {
    "reach-avoid@10": ("reach-avoid", {"T": 10}),
    "narrow-passage@21": ("narrow-passage", {"T": 21}),
    "go-to-goal@40": ("go-to-goal", SMALL["go-to-goal"]),
    "either-or@50": ("either-or", {"T": 50, "dwell": 5, "latest": 45}),
    "narrow-passage@50": ("narrow-passage", {"T": 50}),
    "go-to-goal@200": ("go-to-goal", None),
    "multi-waypoint@300": ("multi-waypoint", None),
}

# (label, {"big_m": scenario option, "encoding": MilpOptions field, "lazy": plan_milp}, threads)
VARIANTS = {
    "ours-lazy-1thr": ({"encoding": "strong", "big_m": "tight", "lazy": True}, 1),
    "ours-tight-1thr": ({"encoding": "strong", "big_m": "tight"}, 1),
    "ours-tight-2thr": ({"encoding": "strong", "big_m": "tight"}, 2),
    "ours-M1e3": ({"encoding": "strong", "big_m": 1000.0}, 1),
    "stlpy-standard": ({"encoding": "standard", "big_m": 1000.0}, 1),
}


def scenario(name: str, full: bool = FULL) -> Scenario:
    if name in ISSUE:
        base, value = ISSUE[name]
        sc = load_scenario(base)
        if value is None:
            return sc
        return (dataclasses.replace(sc, spec=value) if isinstance(value, str)
                else sc.with_constants(**value))
    sc = load_scenario(name)
    if full:
        return sc
    small = SMALL[name]
    if isinstance(small, str):
        sc = dataclasses.replace(sc, spec=small)
        return sc.with_options(objective="max-rho") if name == "multi-waypoint" else sc
    return sc.with_constants(**small)


def build_variant(sc: Scenario, kwargs: dict):
    """`build_model` of a `VARIANTS` entry (its big-M and encoding)."""
    return build_model(sc.with_options(big_m=kwargs.get("big_m")),
                       MilpOptions(encoding=kwargs.get("encoding", "strong")))


def plan_with(sc: Scenario, *, time_limit: float, threads: int | None = None,
              warm_start=None, **options):
    """`plan_milp` with the benchmark's gaps (`_gaps`), a time limit and `MilpOptions` fields."""
    gaps = _gaps(sc)
    sc = sc.with_options(time_limit=time_limit, threads=threads, mip_rel_gap=gaps["mip_rel_gap"])
    return plan_milp(sc, MilpOptions(mip_abs_gap=gaps["mip_abs_gap"], **options),
                     warm_start=warm_start)


def _info(benchmark, model) -> None:
    size = model.size
    benchmark.extra_info.update(
        n_continuous=size.n_continuous, n_binary=size.n_binary, n_rows=size.n_rows,
        n_nonzeros=size.n_nonzeros, encoding=model.info.encoding, big_m=str(model.info.big_m),
    )


@pytest.mark.parametrize("variant", ["ours-tight-1thr", "ours-M1e3", "stlpy-standard"])
@pytest.mark.parametrize("name", SCENARIOS)
def test_build(benchmark, name, variant):
    benchmark.group = f"build {name}"
    sc = scenario(name)
    kwargs, _ = VARIANTS[variant]
    model = benchmark(build_variant, sc, kwargs)
    _info(benchmark, model)
    assert model.size.n_rows > 0


def _gaps(sc: Scenario) -> dict:
    max_rho = sc.options.objective == "max-rho"
    return {"mip_rel_gap": 1e-6 if max_rho else 1e-4, "mip_abs_gap": 1e-7}


def _check_plan(plan) -> None:
    if plan.objective_kind == "max-rho":
        assert abs(plan.solver_rho - plan.exact_rho) <= 1e-6
    else:
        assert plan.exact_rho >= plan.rho_min - 1e-6


@pytest.mark.parametrize("name", SCENARIOS)
def test_solve_lazy(benchmark, name):
    """`plan_milp` with lazy row generation (build and every round included)."""
    benchmark.group = f"solve {name}"
    sc = scenario(name)
    plan = benchmark.pedantic(
        plan_with, args=(sc,), kwargs=dict(time_limit=TIME_LIMIT, threads=1),
        rounds=1, iterations=1)
    size = plan.model_size
    benchmark.extra_info.update(
        status=str(plan.status), objective=plan.objective, mip_gap=plan.mip_gap,
        n_binary=size.n_binary, n_rows=size.n_rows, lazy=plan.info.get("lazy"))
    assert plan.status.has_plan
    _check_plan(plan)


MIN_INPUT = tuple(n for n in SCENARIOS if scenario(n).options.objective == "min-input")


@pytest.mark.parametrize("name", MIN_INPUT)
def test_solve_tightened(benchmark, name):
    """`plan_milp` warm-started from the cold optimum with objective-cutoff bound tightening
    (`planners.milp.tighten`: the bounds' LPs, every round's build and solve included)."""
    benchmark.group = f"solve {name}"
    sc = scenario(name).with_options(threads=1)
    cold = plan_with(sc, time_limit=TIME_LIMIT, threads=1)
    plan = benchmark.pedantic(
        lambda: plan_with(sc, time_limit=TIME_LIMIT, threads=1, warm_start=cold, tighten=True),
        rounds=1, iterations=1)
    rounds = plan.info["tighten"]["rounds"]
    benchmark.extra_info.update(status=str(plan.status), objective=plan.objective,
                                rounds=len(rounds), n_binary=plan.model_size.n_binary,
                                bounds_seconds=sum(r["bounds_seconds"] for r in rounds))
    assert plan.objective <= cold.objective * (1 + 2e-4)
    _check_plan(plan)


@pytest.mark.parametrize("variant", [v for v in VARIANTS if "lazy" not in VARIANTS[v][0]])
@pytest.mark.parametrize("name", SCENARIOS)
def test_solve(benchmark, name, variant):
    benchmark.group = f"solve {name}"
    sc = scenario(name)
    kwargs, threads = VARIANTS[variant]

    def setup():
        return (build_variant(sc, kwargs),), {}

    def solve(model):
        return model, model.solve(time_limit=TIME_LIMIT, threads=threads, **_gaps(sc))

    model, solution = benchmark.pedantic(solve, setup=setup, rounds=1, iterations=1)
    _info(benchmark, model)
    benchmark.extra_info.update(status=str(solution.status), objective=solution.objective,
                                mip_gap=solution.mip_gap, nodes=solution.node_count)
    assert solution.status.has_plan
    _check_plan(plan_from_solution(model, sc, solution))


# ---------------------------------------------------------------------------------------------
# Script: one table for the report


def run_table(names, *, full: bool, time_limit: float, variants=None) -> list[dict]:
    rows = []
    for name in names:
        sc = scenario(name, full)
        for label in variants or VARIANTS:
            kwargs, threads = VARIANTS[label]
            if kwargs.get("lazy"):
                rows.append(_lazy_row(name, sc, label, threads, time_limit))
                print(_format(rows[-1]), flush=True)
                continue
            start = time.perf_counter()
            model = build_variant(sc, kwargs)
            build = time.perf_counter() - start
            sol = model.solve(time_limit=time_limit, threads=threads, **_gaps(sc))
            row = {"scenario": name, "T": model.layout.state_cols.shape[0] - 1,
                   "variant": label, "status": str(sol.status), "objective": sol.objective,
                   "gap": sol.mip_gap, "build_s": build, "solve_s": sol.solve_time,
                   "binary": model.size.n_binary, "continuous": model.size.n_continuous,
                   "rows": model.size.n_rows, "nodes": sol.node_count}
            if sol.values is not None:
                row["exact_rho"] = plan_from_solution(model, sc, sol).exact_rho
            rows.append(row)
            print(_format(row), flush=True)
    return rows


def _lazy_row(name: str, sc: Scenario, label: str, threads: int, time_limit: float) -> dict:
    """A `run_table` row for `plan_milp` with lazy row generation (all rounds)."""
    from planners.errors import SolverError

    start = time.perf_counter()
    try:
        plan = plan_with(sc, time_limit=time_limit, threads=threads)
    except SolverError as exc:
        print(f"  {name}: {exc}")
        return {"scenario": name, "T": sc.horizon, "variant": label, "status": "no plan",
                "objective": None, "gap": None, "build_s": 0.0,
                "solve_s": time.perf_counter() - start, "binary": 0, "continuous": 0,
                "rows": 0, "nodes": "-"}
    lazy = plan.info.get("lazy") or {}
    objective = plan.objective if plan.objective_kind == "min-input" else -plan.objective
    size = plan.model_size
    return {"scenario": name, "T": plan.horizon, "variant": label, "status": str(plan.status),
            "objective": objective, "gap": plan.mip_gap, "build_s": plan.build_time,
            "solve_s": plan.solve_time, "binary": size.n_binary,
            "continuous": size.n_continuous, "rows": size.n_rows,
            "nodes": f"{plan.info['node_count']} rounds={lazy.get('rounds', 0)}",
            "exact_rho": plan.exact_rho}


def _format(row: dict) -> str:
    obj = "-" if row["objective"] is None else f"{row['objective']:.5g}"
    gap = "-" if row["gap"] is None else f"{100 * row['gap']:.3g}%"
    rho = f"{row['exact_rho']:.4g}" if "exact_rho" in row else "-"
    return (f"{row['scenario']:18s} T={row['T']:3d} {row['variant']:16s} {row['status']:10s} "
            f"obj={obj:>9s} gap={gap:>7s} rho={rho:>7s} build={row['build_s']:6.2f}s "
            f"solve={row['solve_s']:7.2f}s bin={row['binary']:5d} cont={row['continuous']:5d} "
            f"rows={row['rows']:5d} nodes={row['nodes']}")


# The formulation study of issue 5 on one scenario: each measure alone and together (the
# `MilpOptions` fields, ``big_m`` of the scenario; the removed experiments: docs/choices.md).
FORMULATIONS = {
    "stlpy standard (M=1e3)": {"encoding": "standard", "big_m": 1000.0},
    "ours, M=1e3, no bounds/cuts": {"big_m": 1000.0, "reachability": False,
                                    "choice_cuts": False},
    "ours, tight M (box)": {"reachability": False, "choice_cuts": False},
    "+ reachable bounds": {"choice_cuts": False},
    "+ value cuts (default)": {},
    "+ gradient warm start": {"warm_start": "gradient"},
    "+ lazy row generation": {"lazy": LazyOptions()},
}


def run_formulations(name: str, *, full: bool, time_limit: float) -> None:
    """Each formulation measure on one scenario (``--formulations NAME``)."""
    sc = scenario(name, full)
    warm = None
    for label, options in FORMULATIONS.items():
        options = dict(options)
        if options.get("warm_start") == "gradient":
            from planners.gradient.planner import plan_gradient

            start = time.perf_counter()
            warm = plan_gradient(sc)
            print(f"  (gradient plan: exact rho {warm.exact_rho:.4g}, sum|u| "
                  f"{warm.input_l1:.4g}, {time.perf_counter() - start:.1f} s)")
            options["warm_start"] = warm
        options.setdefault("lazy", None)
        warm_start = options.pop("warm_start", None)
        big_m = options.pop("big_m", None)
        plan = plan_milp(sc.with_options(time_limit=time_limit, big_m=big_m),
                         MilpOptions(**options), warm_start=warm_start)
        bound = plan.info.get("dual_bound")
        print(f"{label:30s} {str(plan.status):10s} obj={plan.objective:9.5g} "
              f"bound={bound if bound is None else round(bound, 5)!s:>9s} "
              f"gap={100 * (plan.mip_gap or 0):6.3g}% build={plan.build_time:5.2f}s "
              f"solve={plan.solve_time:6.2f}s bin={plan.model_size.n_binary:5d} "
              f"rows={plan.model_size.n_rows:5d} nodes={plan.info['node_count']}", flush=True)


def run_warm_vs_cold(names, *, restarts: int = 64, repeat: int = 2,
                     time_limit: float = 120.0) -> None:
    """`plan_milp` (max-rho, 1 thread) cold, warm-started from a gradient plan, and on the
    stlpy-style standard encoding (cold, the baseline)
    (``--warm-vs-cold NAME ...``, built-in names at their full horizons or the issue's sizes
    such as ``narrow-passage@21``): best of ``repeat`` wall times, the warm start's completion
    solve included; the gradient plan's own time (compiled, best of ``repeat``) is printed
    beside them, so ``gradient + warm`` is the end-to-end time of a warm-started plan; the last
    ratio takes the quicker of cold and ``gradient + warm`` (the gradient planner costs more
    than a tiny cold solve)."""
    from planners.gradient.planner import GradientOptions
    from planners.gradient.planner import plan_gradient

    for name in names:
        sc = scenario(name, full=True).with_options(objective="max-rho")
        options = GradientOptions(restarts=restarts, stop_when_certified=True)
        seed = plan_gradient(sc, options=options)  # compiles
        grad_times = []
        for _ in range(repeat):
            start = time.perf_counter()
            seed = plan_gradient(sc, options=options)
            grad_times.append(time.perf_counter() - start)
        best = {}
        for label, extra in (("standard", {"encoding": "standard", "big_m": 1000.0}),
                             ("cold", {}), ("warm", {"warm_start": seed})):
            times, plan = [], None
            for _ in range(repeat):
                start = time.perf_counter()
                plan = plan_milp(sc.with_options(threads=1, time_limit=time_limit,
                                                 big_m=extra.get("big_m")),
                                 MilpOptions(encoding=extra.get("encoding", "strong")),
                                 warm_start=extra.get("warm_start"))
                times.append(time.perf_counter() - start)
            best[label] = (min(times), plan.objective)
        (std, obj_s), (cold, obj_c), (warm, obj_w) = best["standard"], best["cold"], best["warm"]
        grad = min(grad_times)
        print(f"{name:18s} gradient rho {seed.exact_rho:8.4g} in {grad:5.2f} s  "
              f"standard {std:6.2f} s  cold {cold:6.2f} s  warm {warm:6.2f} s  "
              f"speed-up {cold / warm:5.2f}x ({cold / (grad + warm):5.2f}x with the gradient "
              f"plan; {std / (grad + warm):5.2f}x vs standard, "
              f"{std / min(cold, grad + warm):5.2f}x for the quicker of ours)  "
              f"optima {obj_s:.6g} / {obj_c:.6g} / {obj_w:.6g}",
              flush=True)


def run_tighten(names, *, time_limit: float = 300.0, threads: int | None = None) -> None:
    """`plan_milp` (min-input) cold (lazy rows where they apply), and warm-started with and
    without objective-cutoff bound tightening, from the gradient planner's first plan and from
    the cold optimum (a re-plan) (``--tighten NAME ...``): wall times, the gradient plan's
    included (compiled beforehand; its compilation printed apart). Every run uses the waiting
    reduction where it applies (`planners.milp.waiting`), one run shows the same without it."""
    from planners.gradient.planner import GradientOptions
    from planners.gradient.planner import plan_gradient
    from planners.seeds import GRADIENT_WARM_START

    for name in names:
        sc = scenario(name, full=True).with_options(threads=threads)
        start = time.perf_counter()
        plan_gradient(sc, options=GradientOptions(**GRADIENT_WARM_START))
        print(f"{name}: gradient planner compiled and run once in "
              f"{time.perf_counter() - start:.2f} s", flush=True)
        cold = None
        for label, extra in (("cold", {}),
                             ("gradient + tightening", {"warm_start": "gradient",
                                                        "tighten": True}),
                             ("  same, window as given", {"warm_start": "gradient",
                                                          "tighten": True, "waiting": False}),
                             ("gradient, no tightening", {"warm_start": "gradient"}),
                             ("re-plan + tightening", {"warm_start": "cold", "tighten": True}),
                             ("re-plan, no tightening", {"warm_start": "cold"})):
            if extra.get("warm_start") == "cold":
                extra = dict(extra, warm_start=cold)
            start = time.perf_counter()
            plan = plan_with(sc, time_limit=time_limit, threads=threads, **extra)
            seconds = time.perf_counter() - start
            cold = plan if label == "cold" else cold
            rounds = plan.info.get("tighten", {}).get("rounds", [])
            detail = "; ".join(f"cutoff {r['cutoff']:.4g}: {r['binaries']} binaries, LPs "
                               f"{r['bounds_seconds']:.2f} s, solve {r['solve_seconds']:.2f} s"
                               for r in rounds)
            print(f"  {label:24s} {seconds:7.2f} s  {plan.status}  {plan.objective:.6g}  "
                  f"{detail}", flush=True)


def main(argv: list[str]) -> int:
    full = "--full" in argv or FULL
    limit = TIME_LIMIT
    names = []
    variants = None
    it = iter(argv)
    for arg in it:
        if arg == "--time-limit":
            limit = float(next(it))
        elif arg == "--variants":
            variants = next(it).split(",")
        elif arg == "--issue":
            names.extend(ISSUE)
        elif arg == "--formulations":
            run_formulations(next(it), full=True, time_limit=limit)
            return 0
        elif arg == "--tighten":
            run_tighten(list(it) or ["go-to-goal@40", "go-to-goal@200"], time_limit=limit)
            return 0
        elif arg == "--warm-vs-cold":
            run_warm_vs_cold(list(it) or list(SCENARIOS))
            return 0
        elif not arg.startswith("--"):
            names.append(arg)
    names = names or list(SCENARIOS)
    rows = run_table(names, full=full, time_limit=limit, variants=variants)
    print("\nsolve-time ratio stlpy-standard / ours (same run):")
    for name in names:
        base = [r for r in rows if r["scenario"] == name and r["variant"] == "stlpy-standard"]
        if not base:
            continue
        b = base[0]
        note = "" if b["status"] == "optimal" else f" (baseline {b['status']})"
        for label in ("ours-tight-1thr", "ours-lazy-1thr"):
            ours = [r for r in rows if r["scenario"] == name and r["variant"] == label]
            if ours:
                ratio = b["solve_s"] / max(ours[0]["solve_s"], 1e-9)
                print(f"  {name:18s} {label:16s} {ratio:7.1f}x{note}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
