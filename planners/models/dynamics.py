"""Discrete-time linear vehicle models: exact zero-order hold, rollouts, prediction matrices.

A `LinearSystem` is ``x_{k+1} = A x_k + B u_k``, ``y_k = C x_k + D u_k`` with sample time
``dt``. It is built from a continuous-time model by the exact zero-order hold (ZOH), i.e. the
input is held constant over each sample:

    exp([[Ac, Bc], [0, 0]] · dt) = [[A, B], [0, I]].

The paper's planning model is the 2D double integrator ``double_integrator_2d`` with states
``[x, y, vx, vy]`` (m, m, m/s, m/s) and inputs ``[ax, ay]`` (m/s²). Its printed A matrix is the
continuous one (an erratum, see DESIGN.md); with ``dt = 0.1`` the ZOH gives
``A = [[1,0,dt,0],[0,1,0,dt],[0,0,1,0],[0,0,0,1]]`` and
``B = [[dt²/2,0],[0,dt²/2],[dt,0],[0,dt]]``.

Rollouts take a whole input sequence at once and keep any leading batch dimensions: ``x0`` of
shape ``(..., n)`` and ``U`` of shape ``(..., H, m)`` give ``X`` of shape ``(..., H+1, n)``
whose first sample is ``x0``. `prediction_matrices` gives the same map as one affine function,
``X.ravel() = Phi @ x0 + Gamma @ U.ravel()``, for planners that optimise over ``U``.

>>> from planners.models.dynamics import double_integrator_2d, rollout
>>> system = double_integrator_2d(0.1)
>>> rollout(system, [0.0, 0.0, 1.0, 0.0], [[0.0, 0.0]])[-1].tolist()
[0.1, 0.0, 1.0, 0.0]
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg

from planners.errors import ModelError

ArrayLike = Any  # NumPy or JAX array, or nested sequences of floats


def _matrix(value: ArrayLike, name: str) -> np.ndarray:
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ModelError(f"{name} must be a numeric matrix, got {value!r}") from None
    if array.ndim != 2:
        raise ModelError(f"{name} must be a 2-D matrix, got shape {array.shape}")
    if not np.isfinite(array).all():
        raise ModelError(f"{name} has NaN or infinite entries: {array.tolist()}")
    array.flags.writeable = False
    return array


def _sample_time(dt: object) -> float:
    if isinstance(dt, bool) or not isinstance(dt, numbers.Real):
        raise ModelError(f"dt must be a positive number of seconds, got {dt!r}")
    value = float(dt)
    if not (math.isfinite(value) and value > 0.0):
        raise ModelError(f"dt must be a positive, finite number of seconds, got {dt!r}")
    return value


def _steps(value: object, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or int(value) < 0:
        raise ModelError(f"{name} must be a non-negative integer number of steps, got {value!r}")
    return int(value)


@dataclass(frozen=True, eq=False)
class LinearSystem:
    """Discrete-time linear model ``x_{k+1} = A x_k + B u_k``, ``y_k = C x_k + D u_k``.

    Attributes:
        A: ``(n, n)`` state matrix (read-only float array).
        B: ``(n, m)`` input matrix.
        C: ``(p, n)`` output matrix.
        D: ``(p, m)`` feed-through matrix.
        dt: sample time in seconds.

    Equality and hashing compare the matrices' values and ``dt``, so a system can key a cache.

    Raises:
        ModelError: (a `ValueError`) on mismatched shapes, NaN/inf entries or ``dt <= 0``.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float

    def __post_init__(self) -> None:
        A = _matrix(self.A, "A")
        B = _matrix(self.B, "B")
        C = _matrix(self.C, "C")
        D = _matrix(self.D, "D")
        n = A.shape[0]
        if A.shape != (n, n) or n == 0:
            raise ModelError(f"A must be a non-empty square (n, n) matrix, got shape {A.shape}")
        if B.shape[0] != n or B.shape[1] == 0:
            raise ModelError(f"B must have shape ({n}, m) with m >= 1, got {B.shape}")
        if C.shape[1] != n or C.shape[0] == 0:
            raise ModelError(f"C must have shape (p, {n}) with p >= 1, got {C.shape}")
        if D.shape != (C.shape[0], B.shape[1]):
            raise ModelError(f"D must have shape {(C.shape[0], B.shape[1])}, got {D.shape}")
        for name, value in (("A", A), ("B", B), ("C", C), ("D", D)):
            object.__setattr__(self, name, value)
        object.__setattr__(self, "dt", _sample_time(self.dt))

    @classmethod
    def from_continuous(
        cls,
        Ac: ArrayLike,
        Bc: ArrayLike,
        dt: float,
        *,
        C: ArrayLike | None = None,
        D: ArrayLike | None = None,
    ) -> LinearSystem:
        """Exact zero-order-hold discretisation of ``x' = Ac x + Bc u``.

        Args:
            Ac: ``(n, n)`` continuous-time state matrix (1/s).
            Bc: ``(n, m)`` continuous-time input matrix.
            dt: sample time in seconds (> 0).
            C: ``(p, n)`` output matrix; identity (all states measured) when omitted.
            D: ``(p, m)`` feed-through; zeros when omitted.

        Returns:
            The system with ``A = exp(Ac dt)`` and ``B = ∫_0^dt exp(Ac s) ds · Bc``, both read off
            the matrix exponential of the augmented matrix ``[[Ac, Bc], [0, 0]] · dt``.
        """
        Ac = _matrix(Ac, "Ac")
        Bc = _matrix(Bc, "Bc")
        dt = _sample_time(dt)
        n = Ac.shape[0]
        if Ac.shape != (n, n) or n == 0:
            raise ModelError(f"Ac must be a non-empty square (n, n) matrix, got shape {Ac.shape}")
        if Bc.shape[0] != n or Bc.shape[1] == 0:
            raise ModelError(f"Bc must have shape ({n}, m) with m >= 1, got {Bc.shape}")
        m = Bc.shape[1]
        augmented = np.zeros((n + m, n + m))
        augmented[:n, :n] = Ac
        augmented[:n, n:] = Bc
        phi = scipy.linalg.expm(augmented * dt)
        C = np.eye(n) if C is None else C
        D = np.zeros((np.shape(C)[0], m)) if D is None else D
        return cls(phi[:n, :n], phi[:n, n:], C, D, dt)

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    @property
    def n_inputs(self) -> int:
        return self.B.shape[1]

    @property
    def n_outputs(self) -> int:
        return self.C.shape[0]

    def input_steps(self, horizon: int) -> int:
        """Inputs of a plan over ``horizon`` steps: ``horizon``, one more when the signal reads
        the input (``D != 0``: ``y_N = C x_N + D u_N``)."""
        return horizon + 1 if np.any(self.D != 0.0) else horizon

    def step(self, x: ArrayLike, u: ArrayLike) -> np.ndarray:
        """One sample: ``x (..., n)``, ``u (..., m)`` → ``A x + B u`` of shape ``(..., n)``."""
        x, u = _check_state_input(self, x, u, time_axis=False)
        return x @ self.A.T + u @ self.B.T

    def output(self, x: ArrayLike, u: ArrayLike) -> np.ndarray:
        """``y = C x + D u`` for ``x (..., n)``, ``u (..., m)``; shape ``(..., p)``."""
        x, u = _check_state_input(self, x, u, time_axis=False)
        return x @ self.C.T + u @ self.D.T

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, LinearSystem):
            return NotImplemented
        return self.dt == other.dt and all(
            np.array_equal(getattr(self, k), getattr(other, k)) for k in "ABCD"
        )

    def __hash__(self) -> int:
        matrices = (getattr(self, k) for k in "ABCD")
        return hash((self.dt, *((m.shape, m.tobytes()) for m in matrices)))

    def __repr__(self) -> str:
        return (
            f"LinearSystem(n_states={self.n_states}, n_inputs={self.n_inputs}, "
            f"n_outputs={self.n_outputs}, dt={self.dt})"
        )


def double_integrator_2d(dt: float = 0.1) -> LinearSystem:
    """The paper's planning model: two decoupled double integrators, exact ZOH at ``dt``.

    States ``[x, y, vx, vy]`` (m, m, m/s, m/s), inputs ``[ax, ay]`` (m/s²), all states measured
    (``C = I``, ``D = 0``).

    Args:
        dt: sample time in seconds (the paper's ``Ts = 0.1``).
    """
    Ac = np.zeros((4, 4))
    Ac[0, 2] = Ac[1, 3] = 1.0
    Bc = np.zeros((4, 2))
    Bc[2, 0] = Bc[3, 1] = 1.0
    return LinearSystem.from_continuous(Ac, Bc, dt)


def _check_state_input(
    system: LinearSystem, x0: ArrayLike, U: ArrayLike, *, time_axis: bool, xp: Any = np
) -> tuple[Any, Any]:
    x0 = xp.asarray(x0)
    U = xp.asarray(U)
    n, m = system.n_states, system.n_inputs
    if x0.ndim < 1 or x0.shape[-1] != n:
        raise ModelError(f"state must have shape (..., {n}), got {tuple(x0.shape)}")
    if time_axis:
        if U.ndim < 2 or U.shape[-1] != m:
            raise ModelError(f"inputs must have shape (..., H, {m}), got {tuple(U.shape)}")
        u_batch = U.shape[:-2]
    else:
        if U.ndim < 1 or U.shape[-1] != m:
            raise ModelError(f"input must have shape (..., {m}), got {tuple(U.shape)}")
        u_batch = U.shape[:-1]
    try:
        np.broadcast_shapes(x0.shape[:-1], u_batch)
    except ValueError:
        raise ModelError(
            f"batch shapes of the state {tuple(x0.shape[:-1])} and the inputs {tuple(u_batch)} "
            "do not broadcast"
        ) from None
    if xp is np:
        x0 = x0.astype(np.result_type(x0.dtype, np.float64))
        U = U.astype(np.result_type(U.dtype, np.float64))
    return x0, U


def rollout(system: LinearSystem, x0: ArrayLike, U: ArrayLike) -> np.ndarray:
    """Simulate a whole input sequence (NumPy, float64).

    Args:
        system: the discrete-time model.
        x0: ``(..., n)`` initial states.
        U: ``(..., H, m)`` inputs, ``U[..., k, :]`` held over sample ``k``; batch dimensions
            broadcast against those of ``x0``.

    Returns:
        ``(..., H+1, n)`` states ``x_0 .. x_H`` (``X[..., 0, :]`` is ``x0``).
    """
    x0, U = _check_state_input(system, x0, U, time_axis=True)
    batch = np.broadcast_shapes(x0.shape[:-1], U.shape[:-2])
    H = U.shape[-2]
    X = np.empty(batch + (H + 1, system.n_states))
    X[..., 0, :] = x0
    drive = U @ system.B.T  # (..., H, n): the input's contribution to each next state
    At = system.A.T
    for k in range(H):
        X[..., k + 1, :] = X[..., k, :] @ At + drive[..., k, :]
    return X


@jax.jit
def _rollout_jax(A: jax.Array, B: jax.Array, x0: jax.Array, U: jax.Array) -> jax.Array:
    batch = jnp.broadcast_shapes(x0.shape[:-1], U.shape[:-2])
    x0 = jnp.broadcast_to(x0, batch + x0.shape[-1:])
    U = jnp.broadcast_to(U, batch + U.shape[-2:])

    def advance(x: jax.Array, u: jax.Array) -> tuple[jax.Array, jax.Array]:
        x_next = x @ A.T + u @ B.T
        return x_next, x_next

    _, X = jax.lax.scan(advance, x0, jnp.moveaxis(U, -2, 0))
    return jnp.concatenate([x0[..., None, :], jnp.moveaxis(X, 0, -2)], axis=-2)


def rollout_jax(system: LinearSystem, x0: ArrayLike, U: ArrayLike) -> jax.Array:
    """`rollout` in JAX: jit-compiled, batched and differentiable in ``x0`` and ``U``.

    The matrices are passed as data, so systems of equal size share one compilation. It may be
    called inside a user's ``jax.jit`` / ``jax.grad`` (``system`` is then a constant).

    Args:
        system: the discrete-time model.
        x0: ``(..., n)`` initial states.
        U: ``(..., H, m)`` inputs; batch dimensions broadcast against those of ``x0``.

    Returns:
        ``(..., H+1, n)`` states, in the floating dtype of ``x0`` and ``U``.
    """
    x0, U = _check_state_input(system, x0, U, time_axis=True, xp=jnp)
    dtype = jnp.result_type(x0.dtype, U.dtype, jnp.float32)
    A = jnp.asarray(system.A, dtype=dtype)
    B = jnp.asarray(system.B, dtype=dtype)
    return _rollout_jax(A, B, x0.astype(dtype), U.astype(dtype))


def prediction_matrices(system: LinearSystem, H: int) -> tuple[np.ndarray, np.ndarray]:
    """Stacked prediction matrices of an ``H``-step rollout.

    ``X = Phi @ x0 + Gamma @ U.ravel()`` where ``X`` stacks ``x_0, x_1, .., x_H`` (``x_0``
    included as the first block, matching `rollout`: ``X = rollout(system, x0, U).ravel()``) and
    ``U.ravel()`` stacks ``u_0, .., u_{H-1}``:

        Phi[k] = A^k,   Gamma[k, j] = A^(k-1-j) B for j < k, else 0   (blocks of n rows).

    Args:
        system: the discrete-time model (n states, m inputs).
        H: number of steps (>= 0).

    Returns:
        ``Phi`` of shape ``((H+1)·n, n)`` and ``Gamma`` of shape ``((H+1)·n, H·m)``, float64.
    """
    H = _steps(H, "horizon H")
    n, m = system.n_states, system.n_inputs
    powers = np.empty((H + 1, n, n))
    powers[0] = np.eye(n)
    for k in range(H):
        powers[k + 1] = system.A @ powers[k]
    blocks = powers[:H] @ system.B  # (H, n, m): A^i B
    gamma = np.zeros((H + 1, H, n, m))
    rows, cols = np.tril_indices(H + 1, k=-1, m=H)  # j < k
    gamma[rows, cols] = blocks[rows - 1 - cols]
    Phi = powers.reshape((H + 1) * n, n)
    Gamma = gamma.transpose(0, 2, 1, 3).reshape((H + 1) * n, H * m)
    return Phi, Gamma
