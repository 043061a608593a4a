"""The gradient planner's problem set-up: a scenario and `GradientOptions` -> the compiled loop's
static configuration (`LoopConfig`) and traced data (`LoopData`), with the initial guesses."""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from planners.gradient.initial import InitialGuess
from planners.gradient.initial import initial_parameters
from planners.gradient.loop import LoopConfig
from planners.gradient.loop import LoopData
from planners.gradient.options import GradientOptions
from planners.models.dynamics import LinearSystem
from planners.models.unicycle import Unicycle
from planners.scenarios.scenario import Scenario
from stljax.language.formula import predicates
from stljax.language.horizon import horizon as formula_horizon


def signal_scale(scenario: Scenario) -> float:
    """L: the largest finite width of the signal channels the spec reads (1 if none)."""
    read = sorted({c for p in predicates(scenario.formula) for c in p.channels})
    C = scenario.system.C
    widths = []
    for c in read:
        if c >= C.shape[0]:
            continue
        row = C[c]
        nz = np.flatnonzero(row)
        if nz.size == 1:
            j = nz[0]
            w = abs(row[j]) * (scenario.state_upper[j] - scenario.state_lower[j])
            if np.isfinite(w) and w > 0:
                widths.append(float(w))
    return max(widths, default=1.0)


_GUESSES: dict[tuple, InitialGuess] = {}
_GUESSES_KEPT = 16


def _initial_guess(formula, *, system, **kw) -> InitialGuess:
    """`initial_parameters`, remembered for the last few problems (a function of its
    arguments: repeated plans of one problem skip the routing and tracking)."""
    def key_of(v):
        return np.asarray(v).tobytes() if isinstance(v, np.ndarray) else v

    sys_key = None if system is None else tuple(
        np.asarray(getattr(system, m)).tobytes() for m in ("A", "B", "C", "D"))
    key = (formula, sys_key) + tuple((k, key_of(v)) for k, v in sorted(kw.items()))
    hit = _GUESSES.get(key)
    if hit is None:
        hit = initial_parameters(formula, system=system, **kw)
        if len(_GUESSES) >= _GUESSES_KEPT:
            _GUESSES.pop(next(iter(_GUESSES)))
        _GUESSES[key] = hit
    return hit


@dataclass(frozen=True)
class Problem:
    cfg: LoopConfig
    data: LoopData
    objective: str
    rho_min: float | None
    input_weight: float
    scale: float
    bounded_lower: np.ndarray
    bounded_upper: np.ndarray
    tours: int


def build_problem(scenario: Scenario, options: GradientOptions, *, objective: str | None,
             rho_min: float | None, horizon: int | None, input_weight: float | None
             ) -> Problem:
    sc = scenario.with_options(objective=objective, rho_min=rho_min, horizon=horizon,
                               input_weight=input_weight)
    opts = sc.options
    N = int(sc.horizon)
    need = formula_horizon(sc.formula)
    if N < need:
        raise ValueError(f"scenario {sc.name!r}: horizon {N} is shorter than the spec's "
                         f"horizon {need}; plan over at least {need} steps")
    scale = signal_scale(sc)
    beta_start = options.beta_start if options.beta_start is not None else 2.0 / scale
    beta_end = options.beta_end if options.beta_end is not None else 20000.0 / scale
    min_input = opts.objective == "min-input"
    if options.rho_cap is not None:
        cap = float(options.rho_cap)
    elif min_input:
        margin = options.cap_margin if options.cap_margin is not None else 0.01 * scale
        cap = opts.rho_min + margin
    else:
        cap = math.inf
    weight = options.min_input_weight if min_input else opts.input_weight
    target = opts.rho_min if min_input else 0.0
    dtype = np.dtype(options.dtype)
    if options.model == "linear":
        system: LinearSystem | None = sc.system
        uni = None
        x0 = sc.x0
        u_lo, u_hi = sc.input_lower, sc.input_upper
        q_lo, q_hi = sc.state_lower, sc.state_upper
        T_u = sc.system.input_steps(N)
        if sc.system.n_outputs < 1:
            raise ValueError(f"scenario {sc.name!r}: the system has no outputs")
    else:
        if sc.system.n_states != 4 or sc.system.n_outputs != 4:
            raise ValueError(
                f"scenario {sc.name!r}: the unicycle needs a scenario on the 2-D double "
                f"integrator's signal [x, y, vx, vy]; this one has {sc.system.n_outputs} "
                "signal channels"
            )
        system = None
        uni = Unicycle(dt=sc.dt, substeps=options.substeps)
        vx, vy = float(sc.x0[2]), float(sc.x0[3])
        heading = options.initial_heading
        if heading is None:
            heading = math.atan2(vy, vx) if (vx, vy) != (0.0, 0.0) else 0.0
        x0 = np.array([sc.x0[0], sc.x0[1], heading])
        v_max = options.speed_limit
        if v_max is None:
            finite = [b for b in (*np.abs(sc.state_lower[2:4]), *np.abs(sc.state_upper[2:4]))
                      if np.isfinite(b) and b > 0]
            v_max = min(finite) if finite else 1.0
        w_max = options.turn_rate_limit
        u_lo, u_hi = np.array([-v_max, -w_max]), np.array([v_max, w_max])
        q_lo, q_hi = sc.state_lower, sc.state_upper
        T_u = N
    true_lo, true_hi = np.asarray(q_lo, float), np.asarray(q_hi, float)
    width = true_hi - true_lo
    shrink = np.where(np.isfinite(width) & (width > 0), options.bound_margin * width, 0.0)
    q_lo, q_hi = true_lo + shrink, true_hi - shrink
    guess = _initial_guess(
        sc.formula, restarts=options.restarts, input_steps=T_u, n_inputs=len(u_lo),
        init_scale=options.init_scale, tour_fraction=options.tour_fraction, seed=options.seed,
        system=system, x0=np.asarray(x0, float), horizon=N, state_lower=true_lo,
        state_upper=true_hi, input_lower=np.asarray(u_lo, float),
        input_upper=np.asarray(u_hi, float), input_map=options.input_map)
    tour_beta = (options.tour_beta_start if options.tour_beta_start is not None
                 else min(200.0 / scale, beta_end))
    cfg = LoopConfig(
        formula=sc.formula, horizon=N, input_steps=T_u, model=options.model, system=system,
        unicycle=uni, restarts=options.restarts, chunks=options.chunks,
        chunk_length=options.check_every, sound=options.sound, min_input=min_input,
        stop_when_certified=options.stop_when_certified, input_map=options.input_map,
        dtype=options.dtype, guide_channels=guess.channels, tour_restarts=guess.tours,
    )

    def arr(v):
        return jnp.asarray(np.asarray(v, dtype=float), dtype=dtype)

    data = LoopData(
        x0=arr(x0), input_lower=arr(u_lo), input_upper=arr(u_hi),
        bounded_lower=arr(q_lo), bounded_upper=arr(q_hi), input_weight=arr(weight),
        rho_cap=arr(cap), target=arr(target), beta_start=arr(beta_start),
        tour_beta_start=arr(tour_beta),
        beta_end=arr(beta_end), learning_rate=arr(options.learning_rate),
        learning_rate_end=arr(options.learning_rate_end if options.learning_rate_end
                              is not None else options.learning_rate / 25),
        refine_fraction=arr(options.refine_fraction),
        state_penalty=arr(options.state_penalty),
        violation_tol=arr(options.bound_margin + options.violation_tol),
        initial=arr(guess.parameters), guide=arr(guess.guide),
        guide_weight=arr(guess.guide_weight / scale), guide_scale=arr(options.guide_weight),
        guide_fraction=arr(options.guide_fraction),
    )
    return Problem(cfg, data, opts.objective, opts.rho_min if min_input else None,
                    float(weight), scale, true_lo, true_hi, guess.tours)
