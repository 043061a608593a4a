"""The end of a closed-loop run: the executed trajectory re-checked with the exact kernels.

Every sub-specification's trace, the whole specification's robustness at time 0 and its trace
are recomputed with `stljax.kernels.robustness` on the executed signal. An invariant whose exact
robustness is negative anywhere in its window (beyond `planners.plan.RHO_TOLERANCE`) is a
violation of the specification (a ``"violation"`` failure); one that is only below rho_min is
reported as not satisfied. Every verdict uses `planners.plan.meets_requirement`.
"""

from __future__ import annotations

import jax
import numpy as np

from planners.mpc.result import MpcResult
from planners.mpc.result import MpcStatus
from planners.mpc.result import StepFailure
from planners.mpc.result import StepTimes
from planners.mpc.result import SubSpecResult
from planners.mpc.spec import MpcSpec
from planners.plan import RHO_TOLERANCE
from planners.plan import meets_requirement
from planners.scenarios.scenario import Scenario
from stljax.kernels.robustness import robustness
from stljax.kernels.robustness import robustness_trace

#: Exact robustness at least rho_min - MET_TOLERANCE counts as meeting the margin (the
#: planners' one tolerance, `planners.plan.RHO_TOLERANCE`).
MET_TOLERANCE = RHO_TOLERANCE


def build_result(scenario: Scenario, spec: MpcSpec, loop, model, rho: float, *,
                 setup_time: float, options: dict) -> MpcResult:
    """The `MpcResult` of a finished loop, every robustness recomputed exactly.

    Args:
        scenario: the scenario run; spec: its split; loop: the finished closed loop
            (`planners.mpc.loop`); model: the window model; rho: rho_min.
        setup_time: seconds before the first step; options: the run's options.
    """
    states = np.asarray(loop.states)
    m = scenario.system.n_inputs
    inputs = np.asarray(loop.inputs).reshape(-1, m)
    signal = loop.signal_of(states, inputs)
    T1 = signal.shape[0]
    subspecs = []
    failures = list(loop.failures)
    with jax.enable_x64(True):
        for part in spec.invariants:
            trace = _padded_trace(part.body, signal, part.depth)
            first, last = part.window
            last = T1 - 1 if last is None else min(last, T1 - 1)
            window = trace[first: last + 1]
            window = window[~np.isnan(window)]
            value = float(window.min()) if window.size else float("nan")
            ok = not window.size or meets_requirement(value, rho)
            if window.size and not meets_requirement(value, 0.0):
                tau = first + int(np.nanargmin(trace[first: last + 1]))
                failures.append(StepFailure(
                    step=tau, kind="violation", name=part.name, text=part.text,
                    subformula=part.body, window=(tau, tau), action="none",
                    message=f"the executed trajectory violates {part.name!r} ({part.text}) at "
                            f"step {tau}: exact robustness {value:.4g}"))
            subspecs.append(SubSpecResult(
                name=part.name, kind="invariant", text=part.text, body=part.body,
                window=(first, last if part.window[1] is not None else T1 - 1), trace=trace,
                rho=value, met_step=None, satisfied=ok))
        for g, goal in enumerate(spec.goals):
            trace = _padded_trace(goal.body, signal, goal.depth)
            first, last = goal.window
            window = trace[first: min(last, T1 - 1) + 1]
            value = float(np.nanmax(window)) if np.isfinite(window).any() else float("nan")
            met = loop.met.get(g)
            ok = met is not None and first <= met <= last and meets_requirement(trace[met], rho)
            subspecs.append(SubSpecResult(
                name=goal.name, kind="goal", text=goal.text, body=goal.body, window=(first, last),
                trace=trace, rho=value, met_step=met, satisfied=bool(ok)))
        spec_rho = float(robustness(scenario.formula, signal, 0, truncate=True))
        spec_trace = np.asarray(robustness_trace(scenario.formula, signal, truncate=True))
    failures.sort(key=lambda f: f.step)
    if failures:
        status = MpcStatus.FAILED
    elif meets_requirement(spec_rho, rho) and all(s.satisfied for s in subspecs):
        status = MpcStatus.SUCCESS
    else:
        status = MpcStatus.NOT_MET
    rec = loop.rec
    times = StepTimes(
        solve=np.asarray(rec["solve"], float), python=np.asarray(rec["python"], float),
        plant=np.asarray(rec["plant"], float), lazy_iterations=np.asarray(rec["iterations"]),
        live_binaries=np.asarray(rec["live"]), nodes=np.asarray(rec["nodes"]),
        objective=np.asarray(rec["objective"], float))
    poses = None
    if getattr(loop.plant, "poses", None) is not None:
        poses = np.asarray(loop.plant.poses)
    return MpcResult(
        scenario=scenario.name, states=states, inputs=inputs, signal=signal, poses=poses,
        dt=scenario.dt, spec=scenario.formula, rho_min=rho, spec_rho=spec_rho,
        spec_trace=spec_trace, subspecs=tuple(subspecs),
        status=status, failures=tuple(failures),
        times=times, build_time=model.build_time, setup_time=setup_time, options=options,
        model_size=model.size)


def _padded_trace(body, signal: np.ndarray, depth: int) -> np.ndarray:
    """``(T+1,)`` exact trace of ``body``, NaN where the run is too short to evaluate it."""
    out = np.full(signal.shape[0], np.nan)
    if signal.shape[0] > depth:
        trace = np.asarray(robustness_trace(body, signal))
        out[: trace.size] = trace
    return out
