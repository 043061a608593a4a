"""The gradient planner's options (`GradientOptions`), validated when constructed."""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

MODELS = ("linear", "unicycle")
INPUT_MAPS = ("tanh", "clip")
OBJECTIVES = ("min-input", "max-rho")


@dataclass(frozen=True)
class GradientOptions:
    """Options of the gradient planner.

    Attributes:
        restarts: R, independent initial guesses optimised together (>= 1).
        iterations: Adam steps (rounded up to a multiple of ``check_every``).
        check_every: steps between checkpoints (each rates every restart; early stop).
        learning_rate: Adam's initial step size in parameter space (``tanh`` units).
        learning_rate_end: the final one (``None``: learning_rate / 25).
        refine_fraction: share of the iterations (the last ones) over which the step size
            decays geometrically from learning_rate to learning_rate_end; before, it is
            constant (exploration).
        beta_start, beta_end: temperature schedule in 1/(signal unit); ``None``: 2/L and
            20000/L, with L the largest finite width of the signal channels the spec reads.
        rho_cap: cap of the robustness term; ``None``: +inf for max-rho,
            ``rho_min + cap_margin`` for min-input.
        cap_margin: ``None``: 0.01 L.
        min_input_weight: lambda of the input cost for the min-input objective.
        state_penalty: w, weight of the squared, width-normalised violation of the state
            bounds shrunk by ``bound_margin``.
        bound_margin: the penalty keeps the states inside the box shrunk by this fraction of
            each finite width, so that the plans keep the true bounds exactly (a hard
            requirement of the MILP, e.g. for warm starts) although a penalty is soft.
        violation_tol: largest width-normalised violation of the true bounds of an
            acceptable plan.
        init_scale: standard deviation of the random initial parameters (restart 0 starts
            at 0).
        tour_fraction: share of the other restarts that start from a tour of the spec's
            target regions (linear model; see `planners.gradient.initial`), in ``[0, 1]``; the
            rest start at random.
        guide_weight: weight of the tour restarts' tracking of their tour's path (a sum of
            squared distances over time divided by L); it decays linearly to 0 at the share
            ``guide_fraction`` of the iterations (a continuation from following the route to
            the specification alone).
        guide_fraction: see guide_weight, in ``[0, 1]``.
        hops: basin-hopping rounds after the first run: each runs the whole schedule again
            (the same compiled program) from perturbations of the best candidates so far by
            the exact rating, and adds its candidates to the pool (skipped once a plan is
            certified when ``stop_when_certified``).
        hop_copies: restarts per perturbed candidate (so ``ceil(R / hop_copies)`` of the
            best candidates are perturbed).
        hop_scale: standard deviation of the perturbation (parameter units).
        tour_beta_start: the first temperature of the tour restarts (they start in a chosen
            basin, which a hot start would blur); ``None``: 200/L, at most beta_end.
        hop_beta_start: the first temperature of the hop rounds (they refine candidates
            that already have the right shape, so they start colder); ``None``: as
            tour_beta_start.
        sound: use the sound smooth robustness in the loss (a lower bound of the exact one,
            up to rounding: a plan is certified by the exact kernels only).
        stop_when_certified: stop at the first checkpoint where some restart is certified:
            within the bounds with exact rho > 0 (and >= rho_min), recomputed in float64 by
            `stljax.kernels.robustness`. The loop stops when the sound smooth rho says so; if the
            exact kernels do not confirm it, the round runs its whole schedule.
        seed: PRNG seed of the initial guesses.
        model: ``"linear"`` (the scenario's system) or ``"unicycle"``.
        speed_limit: unicycle ``|v|`` bound (m/s); ``None``: the largest finite velocity
            bound of the scenario (states 2 and 3), else 1.
        turn_rate_limit: unicycle ``|omega|`` bound (rad/s).
        initial_heading: unicycle theta_0 (rad); ``None``: the direction of the scenario's
            initial velocity (0 at rest).
        substeps: RK4 steps per sample of the unicycle.
        input_map: ``"tanh"`` (``u = lo + (hi - lo)(tanh(theta) + 1)/2``) or ``"clip"``
            (Adam on the scaled input, projected onto the box after each step).
        dtype: ``"float32"`` (default, fastest on CPU) or ``"float64"`` for the optimisation;
            the exact robustness of the candidates is always computed in float64.
    """

    restarts: int = 64
    iterations: int = 2000
    check_every: int = 25
    learning_rate: float = 0.05
    learning_rate_end: float | None = None
    refine_fraction: float = 0.5
    beta_start: float | None = None
    beta_end: float | None = None
    rho_cap: float | None = None
    cap_margin: float | None = None
    min_input_weight: float = 0.01
    state_penalty: float = 100.0
    bound_margin: float = 1e-3
    violation_tol: float = 1e-9
    init_scale: float = 0.5
    tour_fraction: float = 0.5
    guide_weight: float = 1.0
    guide_fraction: float = 0.25
    hops: int = 1
    hop_copies: int = 8
    hop_scale: float = 0.3
    hop_beta_start: float | None = None
    tour_beta_start: float | None = None
    sound: bool = True
    stop_when_certified: bool = False
    seed: int = 0
    model: str = "linear"
    speed_limit: float | None = None
    turn_rate_limit: float = math.pi / 2
    initial_heading: float | None = None
    substeps: int = 4
    input_map: str = "tanh"
    dtype: str = "float32"

    def __post_init__(self) -> None:
        for name in ("restarts", "iterations", "check_every", "substeps", "hop_copies"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if (isinstance(self.hops, bool) or not isinstance(self.hops, numbers.Integral)
                or self.hops < 0):
            raise ValueError(f"hops must be a non-negative integer, got {self.hops!r}")
        positive = ["learning_rate", "turn_rate_limit", "violation_tol"]
        nonneg = ["min_input_weight", "state_penalty", "init_scale", "bound_margin",
                  "guide_weight", "hop_scale"]
        for name in ("refine_fraction", "tour_fraction", "guide_fraction"):
            value = getattr(self, name)
            if not (isinstance(value, numbers.Real) and 0.0 <= value <= 1.0):
                raise ValueError(f"{name} must be in [0, 1], got {value!r}")
        optional_positive = ["beta_start", "beta_end", "speed_limit", "learning_rate_end",
                             "hop_beta_start", "tour_beta_start"]
        for name in positive + [n for n in optional_positive if getattr(self, n) is not None]:
            _check_real(getattr(self, name), name, positive=True)
        for name in nonneg:
            _check_real(getattr(self, name), name, positive=False)
        if self.cap_margin is not None:
            _check_real(self.cap_margin, "cap_margin", positive=False)
        if self.rho_cap is not None and (not isinstance(self.rho_cap, numbers.Real)
                                         or math.isnan(self.rho_cap)):
            raise ValueError(f"rho_cap must be a number, got {self.rho_cap!r}")
        if self.model not in MODELS:
            raise ValueError(f"model must be one of {MODELS}, got {self.model!r}")
        if self.input_map not in INPUT_MAPS:
            raise ValueError(f"input_map must be one of {INPUT_MAPS}, got {self.input_map!r}")
        if self.dtype not in ("float32", "float64"):
            raise ValueError(f"dtype must be 'float32' or 'float64', got {self.dtype!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, numbers.Integral):
            raise ValueError(f"seed must be an integer, got {self.seed!r}")

    @property
    def chunks(self) -> int:
        return -(-self.iterations // self.check_every)


def _check_real(value: object, name: str, *, positive: bool) -> None:
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(
        value) and (value > 0 if positive else value >= 0)
    if not ok:
        kind = "positive" if positive else "non-negative"
        raise ValueError(f"{name} must be a {kind} finite number, got {value!r}")
