"""The unicycle (the paper's eq. 1) and the feedback-linearisation map to the double integrator.

Unicycle kinematics, states ``[x, y, θ]`` (m, m, rad) and inputs ``[v, ω]`` (m/s, rad/s):

    x' = v cos θ,   y' = v sin θ,   θ' = ω.

(The paper calls ω an angular acceleration; it is the angular velocity.) A sample of length
``dt`` holds ``[v, ω]`` constant and integrates with ``substeps`` classical RK4 steps of
``dt / substeps`` each; θ is not wrapped. Everything is JAX: jit-compiled at the public entry
points, batched over leading dimensions and differentiable, so gradient planners can optimise
through `Unicycle.rollout`.

Feedback linearisation (the paper's eq. 4). Differentiating ``x' = v cos θ, y' = v sin θ``
gives ``[ax, ay] = R(θ) [v', v ω]`` with ``R(θ)`` the rotation by θ, so for a double-integrator
state ``[x, y, vx, vy]`` and input ``[ax, ay]``:

    v = sqrt(vx² + vy²),  θ = atan2(vy, vx),
    v' = cos θ ax + sin θ ay = (vx ax + vy ay) / v,
    ω  = (-sin θ ax + cos θ ay) / v = (vx ay - vy ax) / v².

ω is singular at ``v = 0``. Guard: where ``|v| < v_min`` the map returns ``ω = 0`` (keep the
current heading) while ``v'`` is still the acceleration along the heading, so a vehicle at
rest accelerates straight ahead. Outputs and gradients are finite everywhere, v = 0 included
(the double-``where`` trick). At rest ``atan2(0, 0) = 0``; pass ``heading=`` (the unicycle's
own θ) to keep the vehicle's heading instead, as a closed loop around a real unicycle does.

The unicycle takes the speed as an input, not its rate: `feedback_linearization` returns the
speed to hold over the next sample, the mean of the speed ramp ``v + v' t`` over
``[0, dt]``, i.e. ``v + v' dt / 2``, and eq. 4's ω at the sample instant. Held for one sample
from the same pose, the unicycle then lands within ``O(dt³)`` of the double integrator's next
position (tested).

>>> import jax.numpy as jnp
>>> from planners.models.unicycle import Unicycle
>>> path = Unicycle(dt=0.1).rollout(jnp.zeros(3), jnp.tile(jnp.array([1.0, 0.0]), (10, 1)))
>>> [round(float(c), 6) for c in path[-1]]
[1.0, 0.0, 0.0]
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp

from planners.models.dynamics import ModelError

ArrayLike = Any

DEFAULT_SUBSTEPS = 4
"""RK4 sub-steps per sample: far more accurate than the plans need at dt = 0.1 s
(docs/performance.md)."""

V_MIN = 1e-3
"""Speed (m/s) below which the feedback-linearisation map returns ω = 0."""


# -- the unicycle -------------------------------------------------------------------------------


def unicycle_derivative(state: ArrayLike, control: ArrayLike) -> jax.Array:
    """Eq. 1: ``(..., 3)`` states and ``(..., 2)`` inputs → ``(..., 3)`` time derivatives."""
    theta = state[..., 2]
    v, omega = control[..., 0], control[..., 1]
    return jnp.stack([v * jnp.cos(theta), v * jnp.sin(theta), jnp.broadcast_to(omega, v.shape)],
                     axis=-1)


def _rk4_sample(state: jax.Array, control: jax.Array, dt: jax.Array, substeps: int) -> jax.Array:
    h = dt / substeps

    def rk4(_: int, s: jax.Array) -> jax.Array:
        k1 = unicycle_derivative(s, control)
        k2 = unicycle_derivative(s + 0.5 * h * k1, control)
        k3 = unicycle_derivative(s + 0.5 * h * k2, control)
        k4 = unicycle_derivative(s + h * k3, control)
        return s + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    if substeps <= 8:  # the usual case: unrolled, which XLA runs faster than a loop
        for i in range(substeps):
            state = rk4(i, state)
        return state
    return jax.lax.fori_loop(0, substeps, rk4, state)


@partial(jax.jit, static_argnames=("substeps",))
def _step(state: jax.Array, control: jax.Array, dt: jax.Array, substeps: int) -> jax.Array:
    batch = jnp.broadcast_shapes(state.shape[:-1], control.shape[:-1])
    state = jnp.broadcast_to(state, batch + (3,))
    control = jnp.broadcast_to(control, batch + (2,))
    return _rk4_sample(state, control, dt, substeps)


@partial(jax.jit, static_argnames=("substeps",))
def _rollout(x0: jax.Array, controls: jax.Array, dt: jax.Array, substeps: int) -> jax.Array:
    batch = jnp.broadcast_shapes(x0.shape[:-1], controls.shape[:-2])
    x0 = jnp.broadcast_to(x0, batch + (3,))
    controls = jnp.broadcast_to(controls, batch + controls.shape[-2:])

    def advance(s: jax.Array, u: jax.Array) -> tuple[jax.Array, jax.Array]:
        s_next = _rk4_sample(s, u, dt, substeps)
        return s_next, s_next

    _, X = jax.lax.scan(advance, x0, jnp.moveaxis(controls, -2, 0))
    return jnp.concatenate([x0[..., None, :], jnp.moveaxis(X, 0, -2)], axis=-2)


def _positive_seconds(dt: object, name: str = "dt") -> float:
    if isinstance(dt, bool) or not isinstance(dt, numbers.Real):
        raise ModelError(f"{name} must be a positive number of seconds, got {dt!r}")
    if not (math.isfinite(float(dt)) and float(dt) > 0.0):
        raise ModelError(f"{name} must be a positive, finite number of seconds, got {dt!r}")
    return float(dt)


def _substeps(value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or int(value) < 1:
        raise ModelError(f"substeps must be an integer >= 1, got {value!r}")
    return int(value)


def _array(value: ArrayLike, last: int, name: str, *, time_axis: bool = False) -> jax.Array:
    array = jnp.asarray(value)
    if not jnp.issubdtype(array.dtype, jnp.floating):
        array = array.astype(jnp.result_type(float))
    need = 2 if time_axis else 1
    if array.ndim < need or array.shape[-1] != last:
        want = f"(..., H, {last})" if time_axis else f"(..., {last})"
        raise ModelError(f"{name} must have shape {want}, got {tuple(array.shape)}")
    return array


def _check_batch(a: jax.Array, a_batch: tuple, b_batch: tuple, what: str) -> None:
    try:
        jnp.broadcast_shapes(a_batch, b_batch)
    except ValueError:
        raise ModelError(
            f"batch shapes of the {what} {tuple(a_batch)} and {tuple(b_batch)} do not broadcast"
        ) from None


def unicycle_step(
    state: ArrayLike, control: ArrayLike, dt: float, *, substeps: int = DEFAULT_SUBSTEPS
) -> jax.Array:
    """Advance the unicycle by one sample with ``[v, ω]`` held constant.

    Args:
        state: ``(..., 3)`` poses ``[x, y, θ]`` (m, m, rad).
        control: ``(..., 2)`` inputs ``[v, ω]`` (m/s, rad/s); batch broadcasts with ``state``.
        dt: sample length in seconds.
        substeps: RK4 steps per sample (static: a new value compiles again).

    Returns:
        ``(..., 3)`` poses after ``dt``.
    """
    state = _array(state, 3, "unicycle state")
    control = _array(control, 2, "unicycle control")
    _check_batch(state, state.shape[:-1], control.shape[:-1], "state and control")
    dtype = jnp.result_type(state.dtype, control.dtype)
    dt = jnp.asarray(_positive_seconds(dt), dtype=dtype)
    return _step(state.astype(dtype), control.astype(dtype), dt, _substeps(substeps))


@dataclass(frozen=True)
class Unicycle:
    """The unicycle of eq. 1 sampled at ``dt`` with ``substeps`` RK4 steps per sample.

    Attributes:
        dt: sample time in seconds.
        substeps: RK4 steps per sample (the documented default, `DEFAULT_SUBSTEPS`, is 4).
    """

    dt: float = 0.1
    substeps: int = DEFAULT_SUBSTEPS

    def __post_init__(self) -> None:
        object.__setattr__(self, "dt", _positive_seconds(self.dt))
        object.__setattr__(self, "substeps", _substeps(self.substeps))

    n_states = 3
    n_inputs = 2

    def step(self, state: ArrayLike, control: ArrayLike) -> jax.Array:
        """``(..., 3)`` poses and ``(..., 2)`` inputs → ``(..., 3)`` poses one sample later."""
        return unicycle_step(state, control, self.dt, substeps=self.substeps)

    def rollout(self, x0: ArrayLike, controls: ArrayLike) -> jax.Array:
        """Simulate a whole input sequence.

        Args:
            x0: ``(..., 3)`` initial poses.
            controls: ``(..., H, 2)`` inputs ``[v, ω]``, ``controls[..., k, :]`` held over
                sample ``k``; batch dimensions broadcast with those of ``x0``.

        Returns:
            ``(..., H+1, 3)`` poses, the first being ``x0``.
        """
        x0 = _array(x0, 3, "unicycle initial state")
        controls = _array(controls, 2, "unicycle controls", time_axis=True)
        _check_batch(x0, x0.shape[:-1], controls.shape[:-2], "initial state and controls")
        dtype = jnp.result_type(x0.dtype, controls.dtype)
        dt = jnp.asarray(self.dt, dtype=dtype)
        return _rollout(x0.astype(dtype), controls.astype(dtype), dt, self.substeps)


# -- feedback linearisation ---------------------------------------------------------------------


def _v_min(v_min: object) -> float:
    if isinstance(v_min, bool) or not isinstance(v_min, numbers.Real):
        raise ModelError(f"v_min must be a positive speed in m/s, got {v_min!r}")
    if not (math.isfinite(float(v_min)) and float(v_min) > 0.0):
        raise ModelError(f"v_min must be a positive, finite speed in m/s, got {v_min!r}")
    return float(v_min)


@jax.jit
def _rates(
    state_di: jax.Array, u_di: jax.Array, v_min: jax.Array, heading: jax.Array | None
) -> tuple[jax.Array, jax.Array, jax.Array]:
    vx, vy = state_di[..., 2], state_di[..., 3]
    ax, ay = u_di[..., 0], u_di[..., 1]
    vx, vy, ax, ay = jnp.broadcast_arrays(vx, vy, ax, ay)
    if heading is None:
        squared = vx * vx + vy * vy
        moving = squared > 0.0
        v = jnp.where(moving, jnp.sqrt(jnp.where(moving, squared, 1.0)), 0.0)  # safe norm
        safe = jnp.where(moving, v, 1.0)
        cos = jnp.where(moving, vx / safe, 1.0)  # atan2(0, 0) = 0 at rest
        sin = jnp.where(moving, vy / safe, 0.0)
        small = v < v_min
    else:
        heading = jnp.broadcast_to(heading, vx.shape)
        cos, sin = jnp.cos(heading), jnp.sin(heading)
        v = cos * vx + sin * vy
        small = jnp.abs(v) < v_min
    v_dot = cos * ax + sin * ay
    lateral = -sin * ax + cos * ay
    omega = jnp.where(small, 0.0, lateral / jnp.where(small, 1.0, v))
    return v, v_dot, omega


def _fl_inputs(
    state_di: ArrayLike, u_di: ArrayLike, heading: ArrayLike | None
) -> tuple[jax.Array, jax.Array, jax.Array | None]:
    state_di = _array(state_di, 4, "double-integrator state")
    u_di = _array(u_di, 2, "double-integrator input")
    _check_batch(state_di, state_di.shape[:-1], u_di.shape[:-1], "state and input")
    dtype = jnp.result_type(state_di.dtype, u_di.dtype)
    if heading is not None:
        heading = jnp.asarray(heading, dtype=dtype)
        _check_batch(heading, state_di.shape[:-1], heading.shape, "state and heading")
    return state_di.astype(dtype), u_di.astype(dtype), heading


def linearization_rates(
    state_di: ArrayLike,
    u_di: ArrayLike,
    *,
    v_min: float = V_MIN,
    heading: ArrayLike | None = None,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Eq. 4 at one instant: speed, its rate and the turn rate (see the module docstring).

    Args:
        state_di: ``(..., 4)`` double-integrator states ``[x, y, vx, vy]``.
        u_di: ``(..., 2)`` accelerations ``[ax, ay]`` (m/s²).
        v_min: speed (m/s) below which ``ω = 0`` (the guard).
        heading: ``(...)`` the unicycle's heading θ (rad); when given it replaces
            ``atan2(vy, vx)`` and ``v`` is the signed speed along it (``[vx, vy] · [cos θ,
            sin θ]``), so a reversing vehicle keeps its heading. Omitted: ``θ = atan2(vy, vx)``,
            taken as 0 below ``v_min``.

    Returns:
        ``(v, v_dot, omega)``, each of shape ``(...)``: m/s, m/s², rad/s.
    """
    state_di, u_di, heading = _fl_inputs(state_di, u_di, heading)
    v_min = jnp.asarray(_v_min(v_min), dtype=state_di.dtype)
    return _rates(state_di, u_di, v_min, heading)


def feedback_linearization(
    state_di: ArrayLike,
    u_di: ArrayLike,
    *,
    dt: float = 0.1,
    v_min: float = V_MIN,
    heading: ArrayLike | None = None,
) -> tuple[jax.Array, jax.Array]:
    """Unicycle inputs ``[v, ω]`` to hold over the next sample for a double-integrator command.

    ``v = v0 + v' dt / 2`` is the mean speed over the sample of the ramp that eq. 4's ``v'``
    drives (``dt = 0`` gives the instantaneous speed), and ``ω`` is eq. 4's turn rate at the
    sample instant, ``(vx ay − vy ax) / v²``, with the guard ``ω = 0`` where ``|v| < v_min``.

    Args:
        state_di: ``(..., 4)`` states ``[x, y, vx, vy]``.
        u_di: ``(..., 2)`` accelerations ``[ax, ay]`` held over the sample (m/s²).
        dt: sample length in seconds (>= 0); the paper's 0.1 by default.
        v_min: guard speed (m/s).
        heading: optional ``(...)`` unicycle heading, see `linearization_rates`.

    Returns:
        ``(v, omega)`` of shape ``(...)``: m/s and rad/s, finite for every finite input.
    """
    if isinstance(dt, bool) or not isinstance(dt, numbers.Real) or not (
        math.isfinite(float(dt)) and float(dt) >= 0.0
    ):
        raise ModelError(f"dt must be a non-negative, finite number of seconds, got {dt!r}")
    v, v_dot, omega = linearization_rates(state_di, u_di, v_min=v_min, heading=heading)
    return v + (0.5 * float(dt)) * v_dot, omega


def unicycle_to_double_integrator(
    state_uni: ArrayLike,
    v: ArrayLike,
    *,
    v_dot: ArrayLike = 0.0,
    omega: ArrayLike = 0.0,
) -> tuple[jax.Array, jax.Array]:
    """The inverse map: a unicycle pose and motion → double-integrator state and input.

    ``[x, y, v cos θ, v sin θ]`` and ``[ax, ay] = R(θ) [v', v ω]``; `linearization_rates` of
    the result gives back ``(v, v', ω)`` (for ``v > v_min``, or any ``v`` with ``heading=θ``).

    Args:
        state_uni: ``(..., 3)`` poses ``[x, y, θ]``.
        v: ``(...)`` speed (m/s).
        v_dot: ``(...)`` rate of the speed (m/s²).
        omega: ``(...)`` turn rate (rad/s).

    Returns:
        ``(state_di, u_di)`` of shapes ``(..., 4)`` and ``(..., 2)``.
    """
    state_uni = _array(state_uni, 3, "unicycle state")
    dtype = state_uni.dtype
    v, v_dot, omega = (jnp.asarray(a, dtype=dtype) for a in (v, v_dot, omega))
    try:
        batch = jnp.broadcast_shapes(state_uni.shape[:-1], v.shape, v_dot.shape, omega.shape)
    except ValueError:
        raise ModelError(
            f"batch shapes of the state {tuple(state_uni.shape[:-1])}, v {v.shape}, v_dot "
            f"{v_dot.shape} and omega {omega.shape} do not broadcast"
        ) from None
    return _to_di(jnp.broadcast_to(state_uni, batch + (3,)), v, v_dot, omega)


@jax.jit
def _to_di(
    state_uni: jax.Array, v: jax.Array, v_dot: jax.Array, omega: jax.Array
) -> tuple[jax.Array, jax.Array]:
    x, y, theta = state_uni[..., 0], state_uni[..., 1], state_uni[..., 2]
    cos, sin = jnp.cos(theta), jnp.sin(theta)
    v = jnp.broadcast_to(v, x.shape)
    lateral = v * omega
    state_di = jnp.stack([x, y, v * cos, v * sin], axis=-1)
    u_di = jnp.stack([cos * v_dot - sin * lateral, sin * v_dot + cos * lateral], axis=-1)
    return state_di, jnp.broadcast_to(u_di, state_di.shape[:-1] + (2,))
