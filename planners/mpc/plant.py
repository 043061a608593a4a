"""What the MPC's inputs drive: the prediction model itself, or the unicycle (eq. 1 and 4).

A plant exposes the state the MPC measures (`observe`, in the prediction model's coordinates)
and applies one input per step (`apply`).

* `LinearPlant`: the discrete model the MPC predicts with (no mismatch).
* `UnicyclePlant`: the paper's unicycle ``[x, y, theta]`` driven through the
  feedback-linearisation map of `planners.models.unicycle`: each double-integrator command
  ``[ax, ay]`` becomes ``[v, omega]`` held over the sample (eq. 4 at the unicycle's own heading,
  guard ``omega = 0`` below `planners.models.unicycle.V_MIN`), integrated with RK4. The MPC measures
  ``[x, y, s cos theta, s sin theta]`` with ``s`` the speed the map commanded at the end of
  the last sample, so the executed path is the nonlinear one. At rest the vehicle's heading
  is the direction of its first non-zero command (or ``heading0``).
"""

from __future__ import annotations

import math

import numpy as np

from planners.models.dynamics import LinearSystem
from planners.models.unicycle import V_MIN
from planners.models.unicycle import Unicycle
from planners.models.unicycle import linearization_rates

PLANTS = ("linear", "unicycle")


class LinearPlant:
    """The prediction model as the plant: ``x+ = A x + B u``."""

    name = "linear"

    def __init__(self, system: LinearSystem, x0: np.ndarray) -> None:
        self.system = system
        self.x = np.asarray(x0, float).copy()
        self.poses: list[np.ndarray] | None = None

    def observe(self) -> np.ndarray:
        """``(n,)`` the current state."""
        return self.x.copy()

    def apply(self, u: np.ndarray) -> None:
        """Advance one sample with input ``u`` ``(m,)``."""
        self.x = self.system.A @ self.x + self.system.B @ np.asarray(u, float)


class UnicyclePlant:
    """The unicycle driven through feedback linearisation (see the module docstring).

    Args:
        dt: sample time in seconds.
        x0: ``(4,)`` initial double-integrator state ``[x, y, vx, vy]``.
        heading0: initial heading in radians; None: the direction of ``x0``'s velocity, or at
            rest the direction of the first non-zero command.
        substeps: RK4 steps per sample.
    """

    name = "unicycle"

    def __init__(self, dt: float, x0: np.ndarray, *, heading0: float | None = None,
                 substeps: int = 4) -> None:
        x0 = np.asarray(x0, float)
        if x0.shape != (4,):
            raise ValueError(
                f"the unicycle plant needs the 4-state double integrator [x, y, vx, vy], got a "
                f"state of shape {x0.shape}"
            )
        self.dt = float(dt)
        self.unicycle = Unicycle(dt=self.dt, substeps=substeps)
        speed = float(np.hypot(x0[2], x0[3]))
        if heading0 is None and speed > 0.0:
            heading0 = math.atan2(x0[3], x0[2])
        self.heading_set = heading0 is not None
        self.pose = np.array([x0[0], x0[1], 0.0 if heading0 is None else float(heading0)])
        if self.heading_set:
            speed = float(np.cos(self.pose[2]) * x0[2] + np.sin(self.pose[2]) * x0[3])
        self.speed = speed
        self.poses = [self.pose.copy()]
        self.controls: list[np.ndarray] = []

    def observe(self) -> np.ndarray:
        theta = self.pose[2]
        return np.array([self.pose[0], self.pose[1], self.speed * math.cos(theta),
                         self.speed * math.sin(theta)])

    def apply(self, u: np.ndarray) -> None:
        u = np.asarray(u, float)
        if not self.heading_set and np.abs(u).max() > 0.0:
            self.pose[2] = math.atan2(u[1], u[0])
            self.heading_set = True
        state = self.observe()
        v, v_dot, omega = (float(a) for a in linearization_rates(
            state, u, v_min=V_MIN, heading=self.pose[2]))
        control = np.array([v + 0.5 * self.dt * v_dot, omega])
        self.pose = np.asarray(self.unicycle.step(self.pose, control), float)
        self.speed = v + self.dt * v_dot
        self.poses.append(self.pose.copy())
        self.controls.append(control)


def make_plant(kind: str, system: LinearSystem, x0: np.ndarray, *,
               heading0: float | None = None):
    """The plant ``kind`` (one of `PLANTS`) starting at ``x0``."""
    if kind == "linear":
        return LinearPlant(system, x0)
    if kind == "unicycle":
        return UnicyclePlant(system.dt, x0, heading0=heading0)
    raise ValueError(f"plant must be one of {PLANTS}, got {kind!r}")
