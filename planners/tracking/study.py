"""The paper's linear-vs-nonlinear comparison: track one reference with two MPCs, both driving
the same unicycle, and measure how far apart the executed paths are.

Both controllers minimise the paper's eq. 16 over ``H`` steps with 1-norms (the norm of the
paper's MILP cost), so the linear one is an LP:

    J(u_0..u_{H-1}) = Σ_{k=1}^{H} ‖p_k − r_{t+k}‖₁ + λ Σ_{k=0}^{H-1} ‖u_k‖₁,

with ``p_k`` the predicted position and ``r`` the reference (positions only: the paper gives the
reference as points). The bounds are the paper's: ``|x|, |y| <= 1 m`` and, per model, the same
physical limits (speed ``<= 1 m/s``, acceleration ``<= 0.25 m/s²``):

- Linear MPC (`LinearTrackingMPC`): the double integrator, inputs ``[ax, ay]`` with
  ``|ax|, |ay| <= 0.25``, states ``|vx|, |vy| <= 1``. Condensed with the prediction matrices
  into an LP built once for HiGHS; each step changes only row bounds (state and reference).
  (Not a QP: see `planners.tracking.controllers`.)
- Nonlinear MPC (`NonlinearTrackingMPC`): the unicycle (RK4), inputs ``[v, ω]`` with
  ``|v| <= 1``, ``|ω| <= ω_max``, ``|v_k − v_{k−1}| <= 0.25·dt``; SciPy's SLSQP with the cost
  (1-norms smoothed by ``ε = 1 mm``), its gradient and the constraint Jacobians from JAX.

The executed unicycle paths (`compare_linear_nonlinear`):

- *linear*: closed loop on the unicycle. Each step the pose ``[x, y, θ]`` and the controller's
  speed state ``v`` map to ``[x, y, v cos θ, v sin θ]`` (`unicycle_to_double_integrator`), the
  linear MPC returns ``[ax, ay]``, eq. 4 (`linearization_rates`, ``heading=θ``) turns it into
  ``[v + v' dt/2, ω]`` held over the sample, and ``v <- v + v' dt``. The turn rate is clipped to
  the unicycle's ``ω_max`` (counted in the result).
- *replay*: the paper's open-loop check. The linear MPC runs closed loop on its own double
  integrator; its states and inputs go through eq. 4 once and the resulting ``[v, ω]``
  sequence drives the unicycle with no feedback.
- *nonlinear*: the nonlinear MPC closed loop on the unicycle.

Deviations are time-aligned: ``‖p_a(t) − p_b(t)‖`` over every sample, maximum and RMS, metres.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Iterator
from collections.abc import Sequence
from dataclasses import dataclass
from dataclasses import field

import jax
import numpy as np

from planners import progress
from planners.models.dynamics import LinearSystem
from planners.models.dynamics import ModelError
from planners.models.dynamics import double_integrator_2d
from planners.models.unicycle import DEFAULT_SUBSTEPS
from planners.models.unicycle import V_MIN
from planners.models.unicycle import Unicycle
from planners.models.unicycle import linearization_rates
from planners.models.unicycle import unicycle_to_double_integrator
from planners.tracking.controllers import LinearTrackingMPC
from planners.tracking.controllers import NonlinearTrackingMPC
from planners.tracking.controllers import TrackingError
from planners.tracking.controllers import _count
from planners.tracking.controllers import _positive
from stljax.language.regions import Polytope

DEFAULT_WAYPOINTS: tuple[tuple[float, float], ...] = (
    (-0.8, -0.8),
    (-0.2, -0.4),
    (0.4, -0.75),
    (0.8, -0.1),
    (0.25, 0.45),
    (-0.6, 0.75),
)
"""Six waypoints inside the ±1 m workspace: 3.86 m of path, turns of 26° to 89°."""


@contextlib.contextmanager
def _at_step(controller: str, t: int) -> Iterator[None]:
    try:
        yield
    except TrackingError as exc:
        raise TrackingError(f"{controller}, step {t}: {exc}") from None


# -- set-up and reference -----------------------------------------------------------------------


@dataclass(frozen=True)
class TrackingSetup:
    """Parameters of the comparison (defaults: the paper's Ts, H and bounds).

    Attributes:
        waypoints: ``(w, 2)`` points the reference passes through, in order (m), ``w >= 2``.
        dt: sample time (s).
        horizon: MPC horizon H (steps).
        speed: reference speed along the polyline (m/s).
        input_weight: λ in the cost (per m/s² of the double integrator's inputs, per m/s and
            rad/s of the unicycle's), a small weight: tracking dominates.
        position_bound: ``|x|, |y|`` limit (m); the waypoints must lie inside it.
        speed_bound: ``|vx|, |vy|`` (double integrator) and ``|v|`` (unicycle) limit (m/s).
        accel_bound: ``|ax|, |ay|`` and ``|Δv| / dt`` limit (m/s²).
        turn_rate_bound: ``|ω|`` limit of the unicycle (rad/s).
        region_half_width: half side of the square waypoint regions (m).
        substeps: RK4 sub-steps per sample of the unicycle.
        settle_steps: extra steps after the reference ends (it holds its last point).
    """

    waypoints: tuple[tuple[float, float], ...] = DEFAULT_WAYPOINTS
    dt: float = 0.1
    horizon: int = 20
    speed: float = 0.2
    input_weight: float = 0.01
    position_bound: float = 1.0
    speed_bound: float = 1.0
    accel_bound: float = 0.25
    turn_rate_bound: float = 2.0
    region_half_width: float = 0.1
    substeps: int = DEFAULT_SUBSTEPS
    settle_steps: int = 20

    def __post_init__(self) -> None:
        try:
            points = np.array(self.waypoints, dtype=float)
        except (TypeError, ValueError):
            raise ModelError(f"waypoints must be (w, 2) numbers, got {self.waypoints!r}") from None
        if points.ndim != 2 or points.shape[1] != 2 or points.shape[0] < 2:
            raise ModelError(f"waypoints must have shape (w >= 2, 2), got {points.shape}")
        if not np.isfinite(points).all():
            raise ModelError(f"waypoints must be finite, got {points.tolist()}")
        object.__setattr__(self, "waypoints", tuple(tuple(map(float, p)) for p in points))
        for name in ("dt", "speed", "position_bound", "speed_bound", "accel_bound",
                     "turn_rate_bound", "region_half_width"):
            object.__setattr__(self, name, _positive(getattr(self, name), name))
        object.__setattr__(self, "input_weight",
                           _positive(self.input_weight, "input_weight", allow_zero=True))
        object.__setattr__(self, "horizon", _count(self.horizon, "horizon", 1))
        object.__setattr__(self, "substeps", _count(self.substeps, "substeps", 1))
        object.__setattr__(self, "settle_steps", _count(self.settle_steps, "settle_steps", 0))
        if np.abs(points).max() >= self.position_bound:
            raise ModelError(
                f"waypoints must lie strictly inside |x|, |y| < {self.position_bound}, "
                f"got {points.tolist()}"
            )
        if np.any(np.linalg.norm(np.diff(points, axis=0), axis=1) == 0.0):
            raise ModelError(f"consecutive waypoints must differ, got {points.tolist()}")


def reference_trajectory(
    waypoints: Sequence[Sequence[float]] | np.ndarray, *, speed: float, dt: float
) -> np.ndarray:
    """Sample the polyline through ``waypoints`` at constant ``speed`` every ``dt``.

    Returns:
        ``(T+1, 2)`` positions (m), starting at the first waypoint and ending exactly at the
        last (the final sample may be closer than ``speed·dt`` to the one before).
    """
    points = np.asarray(waypoints, dtype=float)
    speed, dt = _positive(speed, "speed"), _positive(dt, "dt")
    if points.ndim != 2 or points.shape[1] != 2 or points.shape[0] < 2:
        raise ModelError(f"waypoints must have shape (w >= 2, 2), got {points.shape}")
    lengths = np.linalg.norm(np.diff(points, axis=0), axis=1)
    if not (np.isfinite(lengths).all() and lengths.sum() > 0.0):
        raise ModelError(f"waypoints must be finite and not all equal, got {points.tolist()}")
    arc = np.concatenate([[0.0], np.cumsum(lengths)])
    s = np.arange(0.0, arc[-1], speed * dt)
    s = np.append(s, arc[-1]) if arc[-1] - s[-1] > 1e-12 else s
    return np.stack([np.interp(s, arc, points[:, 0]), np.interp(s, arc, points[:, 1])], axis=-1)

def _window(reference: np.ndarray, t: int, H: int) -> np.ndarray:
    """``r_{t+1} .. r_{t+H}``, holding the last point past the end: ``(H, 2)``."""
    index = np.minimum(np.arange(t + 1, t + H + 1), len(reference) - 1)
    return reference[index]

# -- metrics and result -------------------------------------------------------------------------


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.array(array, dtype=float)
    array.flags.writeable = False
    return array


@dataclass(frozen=True)
class PathDeviation:
    """Time-aligned distance between two paths: maximum and root-mean-square (m)."""

    max: float
    rms: float

    @classmethod
    def between(cls, a: np.ndarray, b: np.ndarray) -> PathDeviation:
        """From ``(T, >=2)`` paths (only the first two channels, the position, are used)."""
        distance = np.linalg.norm(np.asarray(a)[:, :2] - np.asarray(b)[:, :2], axis=-1)
        return cls.of(distance)

    @classmethod
    def of(cls, distance: np.ndarray) -> PathDeviation:
        """From ``(T,)`` distances."""
        distance = np.asarray(distance, dtype=float)
        return cls(float(distance.max()), float(np.sqrt(np.mean(distance**2))))


@dataclass(frozen=True)
class ControllerTiming:
    """Wall time of one controller over a run (its solves and input conversion, no plant).

    Attributes:
        total_s: sum over the steps (s).
        median_step_s: median step (s).
        max_step_s: slowest step (s).
        setup_s: one-off cost before the loop: model build, and JIT compilation (s).
    """

    total_s: float
    median_step_s: float
    max_step_s: float
    setup_s: float

    @classmethod
    def of(cls, steps: Sequence[float], setup_s: float) -> ControllerTiming:
        steps = np.asarray(steps, dtype=float)
        return cls(float(steps.sum()), float(np.median(steps)), float(steps.max()), setup_s)


@dataclass(frozen=True, eq=False)
class LinearVsNonlinearResult:
    """Outcome of `compare_linear_nonlinear`; arrays are read-only, T steps of ``setup.dt``.

    Attributes:
        setup: the parameters used.
        reference: ``(T+1, 2)`` reference position at each sample (held at the end).
        linear_path: ``(T+1, 3)`` unicycle poses under the linear MPC + eq. 4 (closed loop).
        linear_controls: ``(T, 2)`` the ``[v, ω]`` applied there.
        double_integrator_path: ``(T+1, 4)`` the linear MPC closed loop on its own model.
        replay_path: ``(T+1, 3)`` unicycle driven open loop by eq. 4 of that run.
        nonlinear_path: ``(T+1, 3)`` unicycle poses under the nonlinear MPC.
        nonlinear_controls: ``(T, 2)`` its ``[v, ω]``.
        linear_vs_nonlinear, linear_vs_reference, nonlinear_vs_reference, replay_vs_reference,
        replay_vs_double_integrator: time-aligned position deviations (m).
        one_step_model_error: in the linear closed loop, distance between the double
            integrator's one-step prediction and the unicycle's next position (m).
        linear_timing, nonlinear_timing: controller wall times.
        turn_rate_clipped: steps of the linear closed loop where ``|ω|`` hit its bound.
        replay_turn_rate_clipped: the same for the replay.
        nonlinear_unconverged: steps where SLSQP stopped at its iteration limit.
        waypoints_reached: per path name, whether it entered each waypoint's square region.
    """

    setup: TrackingSetup
    reference: np.ndarray
    linear_path: np.ndarray
    linear_controls: np.ndarray
    double_integrator_path: np.ndarray
    replay_path: np.ndarray
    nonlinear_path: np.ndarray
    nonlinear_controls: np.ndarray
    linear_vs_nonlinear: PathDeviation
    linear_vs_reference: PathDeviation
    nonlinear_vs_reference: PathDeviation
    replay_vs_reference: PathDeviation
    replay_vs_double_integrator: PathDeviation
    one_step_model_error: PathDeviation
    linear_timing: ControllerTiming
    nonlinear_timing: ControllerTiming
    turn_rate_clipped: int
    replay_turn_rate_clipped: int
    nonlinear_unconverged: int
    waypoints_reached: tuple[tuple[str, tuple[bool, ...]], ...] = field(default=())

    @property
    def steps(self) -> int:
        return self.linear_controls.shape[0]

    def summary(self) -> str:
        """A plain-text table of the deviations, timings and waypoint checks."""
        s = self.setup
        length = float(np.sum(np.linalg.norm(np.diff(np.array(s.waypoints), axis=0), axis=1)))
        lines = [
            f"Linear vs nonlinear MPC tracking: {len(s.waypoints)} waypoints, {length:.2f} m at "
            f"{s.speed:g} m/s; T = {self.steps} steps of {s.dt:g} s; H = {s.horizon}; "
            f"lambda = {s.input_weight:g}",
            "",
            f"{'position deviation (m)':<48}{'max':>9}{'RMS':>9}",
        ]
        rows = (
            ("linear (DI MPC + eq. 4) vs nonlinear MPC", self.linear_vs_nonlinear),
            ("linear vs reference", self.linear_vs_reference),
            ("nonlinear vs reference", self.nonlinear_vs_reference),
            ("open-loop replay of eq. 4 vs double integrator", self.replay_vs_double_integrator),
            ("open-loop replay vs reference", self.replay_vs_reference),
            ("one-step DI prediction vs unicycle (linear)", self.one_step_model_error),
        )
        lines += [f"{name:<48}{d.max:>9.4f}{d.rms:>9.4f}" for name, d in rows]
        lines += [
            "",
            f"{'controller time':<28}{'total (s)':>10}{'median (ms)':>13}{'max (ms)':>10}"
            f"{'setup (s)':>11}",
        ]
        for name, t in (("linear MPC (HiGHS LP)", self.linear_timing),
                        ("nonlinear MPC (SLSQP+JAX)", self.nonlinear_timing)):
            lines.append(f"{name:<28}{t.total_s:>10.3f}{1e3 * t.median_step_s:>13.2f}"
                         f"{1e3 * t.max_step_s:>10.2f}{t.setup_s:>11.3f}")
        reached = ", ".join(f"{name} {sum(flags)}/{len(flags)}"
                            for name, flags in self.waypoints_reached)
        lines += [
            "",
            f"waypoint regions (±{s.region_half_width:g} m) entered: {reached}",
            f"|omega| clipped at {s.turn_rate_bound:g} rad/s: linear {self.turn_rate_clipped}, "
            f"replay {self.replay_turn_rate_clipped} steps; SLSQP at its iteration limit: "
            f"{self.nonlinear_unconverged} steps",
        ]
        return "\n".join(lines)


# -- the experiment -----------------------------------------------------------------------------


def _linear_mpc(setup: TrackingSetup, system: LinearSystem) -> LinearTrackingMPC:
    p, v = setup.position_bound, setup.speed_bound
    return LinearTrackingMPC(system, setup.horizon, input_weight=setup.input_weight,
                             state_bound=[p, p, v, v], input_bound=setup.accel_bound)


def _linear_on_unicycle(
    setup: TrackingSetup, unicycle: Unicycle, reference: np.ndarray, pose0: np.ndarray, T: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[float], int, float]:
    start = time.perf_counter()
    system = double_integrator_2d(setup.dt)
    mpc = _linear_mpc(setup, system)
    unicycle_to_double_integrator(pose0, 0.0)  # compile both maps before timing
    linearization_rates(np.zeros(4), np.zeros(2), heading=0.0)
    setup_s = time.perf_counter() - start
    poses, controls = np.empty((T + 1, 3)), np.empty((T, 2))
    poses[0] = pose0
    one_step = np.empty(T)
    times: list[float] = []
    speed, clipped, w_max = 0.0, 0, setup.turn_rate_bound
    for t in range(T):
        start = time.perf_counter()
        theta = poses[t, 2]
        state_di = np.asarray(unicycle_to_double_integrator(poses[t], speed)[0])
        progress.steps(t, T, label="linear MPC on the unicycle: step")
        with _at_step("linear MPC on the unicycle", t):
            u = mpc.solve(state_di, _window(reference, t, setup.horizon))[0]
        v, v_dot, omega = (float(a) for a in linearization_rates(
            state_di, u, v_min=V_MIN, heading=theta))
        clipped += abs(omega) > w_max
        controls[t] = (np.clip(v + 0.5 * setup.dt * v_dot, -setup.speed_bound, setup.speed_bound),
                       np.clip(omega, -w_max, w_max))
        speed = float(np.clip(v + setup.dt * v_dot, -setup.speed_bound, setup.speed_bound))
        times.append(time.perf_counter() - start)
        poses[t + 1] = np.asarray(unicycle.step(poses[t], controls[t]))
        one_step[t] = np.linalg.norm(system.step(state_di, u)[:2] - poses[t + 1, :2])
    return poses, controls, one_step, times, clipped, setup_s


def _linear_replay(
    setup: TrackingSetup, unicycle: Unicycle, reference: np.ndarray, pose0: np.ndarray, T: int
) -> tuple[np.ndarray, np.ndarray, int]:
    system = double_integrator_2d(setup.dt)
    mpc = _linear_mpc(setup, system)
    states, inputs = np.empty((T + 1, 4)), np.empty((T, 2))
    states[0] = [pose0[0], pose0[1], 0.0, 0.0]
    for t in range(T):
        progress.steps(t, T, label="linear MPC on the double integrator: step")
        with _at_step("linear MPC on the double integrator", t):
            inputs[t] = mpc.solve(states[t], _window(reference, t, setup.horizon))[0]
        states[t + 1] = system.step(states[t], inputs[t])
    # The unicycle starts aligned with the plan's first motion (the direction of u_0): at rest
    # the double integrator may accelerate sideways, which no unicycle can follow open loop.
    ax, ay = inputs[0]
    start = np.array([pose0[0], pose0[1], math.atan2(ay, ax) if ax or ay else pose0[2]])
    # eq. 4 on the whole run at once; at rest the heading is the unicycle's start heading.
    velocity = states[:-1, 2:]
    moving = np.linalg.norm(velocity, axis=-1) > 0.0
    heading = np.where(moving, np.arctan2(velocity[:, 1], velocity[:, 0]), start[2])
    v, v_dot, omega = (np.asarray(a) for a in linearization_rates(
        states[:-1], inputs, v_min=V_MIN, heading=heading))
    w_max, v_max = setup.turn_rate_bound, setup.speed_bound
    controls = np.stack([np.clip(v + 0.5 * setup.dt * v_dot, -v_max, v_max),
                         np.clip(omega, -w_max, w_max)], axis=-1)
    replay = np.asarray(unicycle.rollout(start, controls))
    return states, replay, int(np.sum(np.abs(omega) > w_max))


def _nonlinear_on_unicycle(
    setup: TrackingSetup, unicycle: Unicycle, reference: np.ndarray, pose0: np.ndarray, T: int
) -> tuple[np.ndarray, np.ndarray, list[float], int, float]:
    H = setup.horizon
    start = time.perf_counter()
    mpc = NonlinearTrackingMPC(
        unicycle, H, input_weight=setup.input_weight, position_bound=setup.position_bound,
        speed_bound=setup.speed_bound, accel_bound=setup.accel_bound,
        turn_rate_bound=setup.turn_rate_bound,
    )
    guess = np.tile([setup.speed, 0.0], (H, 1))
    mpc.solve(pose0, _window(reference, 0, H), previous_speed=0.0, guess=guess)  # compiles
    setup_s = time.perf_counter() - start
    poses, controls = np.empty((T + 1, 3)), np.empty((T, 2))
    poses[0] = pose0
    times: list[float] = []
    unconverged, previous = 0, 0.0
    for t in range(T):
        start = time.perf_counter()
        progress.steps(t, T, label="nonlinear MPC: step")
        with _at_step("nonlinear MPC", t):
            U, converged = mpc.solve(poses[t], _window(reference, t, H),
                                     previous_speed=previous, guess=guess)
        times.append(time.perf_counter() - start)
        unconverged += not converged
        controls[t] = U[0]
        previous = float(U[0, 0])
        guess = np.concatenate([U[1:], U[-1:]])
        poses[t + 1] = np.asarray(unicycle.step(poses[t], controls[t]))
    return poses, controls, times, unconverged, setup_s


def compare_linear_nonlinear(setup: TrackingSetup | None = None) -> LinearVsNonlinearResult:
    """Run the paper's linear-vs-nonlinear comparison (see the module docstring).

    Both vehicles start at rest on the first waypoint, heading along the first segment; the run
    lasts as long as the reference plus ``setup.settle_steps``.

    Args:
        setup: parameters; the defaults reproduce the paper's set-up with `DEFAULT_WAYPOINTS`.

    Returns:
        The three executed paths, their inputs, deviations, timings and waypoint checks.

    Raises:
        TrackingError: a controller's solver failed at some step.

    The experiment runs in float64 (``jax.enable_x64`` locally), whatever the global setting.
    """
    setup = TrackingSetup() if setup is None else setup
    if not isinstance(setup, TrackingSetup):
        raise ModelError(f"setup must be a TrackingSetup, got {type(setup).__name__}")
    with jax.enable_x64(True):  # the whole experiment in float64, whatever the global setting
        return _compare(setup)


def _compare(setup: TrackingSetup) -> LinearVsNonlinearResult:
    reference = reference_trajectory(setup.waypoints, speed=setup.speed, dt=setup.dt)
    T = len(reference) - 1 + setup.settle_steps
    points = np.asarray(setup.waypoints)
    first = points[1] - points[0]
    pose0 = np.array([points[0, 0], points[0, 1], math.atan2(first[1], first[0])])
    unicycle = Unicycle(setup.dt, setup.substeps)

    linear, linear_u, one_step, linear_times, clipped, linear_setup = _linear_on_unicycle(
        setup, unicycle, reference, pose0, T)
    di_path, replay, replay_clipped = _linear_replay(setup, unicycle, reference, pose0, T)
    nonlinear, nonlinear_u, nl_times, unconverged, nl_setup = _nonlinear_on_unicycle(
        setup, unicycle, reference, pose0, T)

    ref = reference[np.minimum(np.arange(T + 1), len(reference) - 1)]
    paths = (("linear", linear), ("replay", replay), ("nonlinear", nonlinear))
    regions = [Polytope.from_box(p - setup.region_half_width, p + setup.region_half_width)
               for p in points]
    reached = tuple((name, tuple(bool(np.any(r.contains(path[:, :2]))) for r in regions))
                    for name, path in paths)
    return LinearVsNonlinearResult(
        setup=setup,
        reference=_frozen(ref),
        linear_path=_frozen(linear),
        linear_controls=_frozen(linear_u),
        double_integrator_path=_frozen(di_path),
        replay_path=_frozen(replay),
        nonlinear_path=_frozen(nonlinear),
        nonlinear_controls=_frozen(nonlinear_u),
        linear_vs_nonlinear=PathDeviation.between(linear, nonlinear),
        linear_vs_reference=PathDeviation.between(linear, ref),
        nonlinear_vs_reference=PathDeviation.between(nonlinear, ref),
        replay_vs_reference=PathDeviation.between(replay, ref),
        replay_vs_double_integrator=PathDeviation.between(replay, di_path),
        one_step_model_error=PathDeviation.of(one_step),
        linear_timing=ControllerTiming.of(linear_times, linear_setup),
        nonlinear_timing=ControllerTiming.of(nl_times, nl_setup),
        turn_rate_clipped=int(clipped),
        replay_turn_rate_clipped=replay_clipped,
        nonlinear_unconverged=int(unconverged),
        waypoints_reached=reached,
    )
