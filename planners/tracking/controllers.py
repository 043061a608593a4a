"""The two tracking MPCs of the linear-vs-nonlinear comparison (see `planners.tracking.study`).

`LinearTrackingMPC`: the 1-norm tracking LP on a linear model, built once for HiGHS, re-solved
with new row bounds each step. `NonlinearTrackingMPC`: the same cost on the unicycle, by SciPy's
SLSQP with JAX derivatives.

(A quadratic cost was tried first for the linear MPC: HiGHS's active-set QP solver cycled on
some of these small strictly convex QPs, e.g. H = 5, λ = 1e-3 from rest, and never returned;
HiGHS issues #1583 and #2489 report the same. The LP's simplex is robust.)
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import math
import numbers
from collections.abc import Iterator
from collections.abc import Sequence

import highspy
import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize
import scipy.sparse

from planners.models.dynamics import LinearSystem
from planners.models.dynamics import ModelError
from planners.models.dynamics import prediction_matrices
from planners.models.unicycle import Unicycle


class TrackingError(RuntimeError):
    """A tracking controller's solver failed (the message names the step and solver status)."""


def _positive(value: object, name: str, *, allow_zero: bool = False) -> float:
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
    if ok:
        v = float(value)
        ok = math.isfinite(v) and (v >= 0.0 if allow_zero else v > 0.0)
    if not ok:
        kind = "non-negative" if allow_zero else "positive"
        raise ModelError(f"{name} must be a {kind} finite number, got {value!r}")
    return float(value)


def _count(value: object, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ModelError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _vector(value: object, shape: tuple[int, ...], name: str) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.shape != shape:
        raise ModelError(f"{name} must have shape {shape}, got {array.shape}")
    if not np.isfinite(array).all():
        raise ModelError(f"{name} must be finite, got {array.tolist()}")
    return array


# -- BLAS threads ---------------------------------------------------------------------------------


@functools.cache
def _openblas_thread_setters() -> tuple:
    """``openblas_set_num_threads_local`` of every OpenBLAS loaded in this process (Linux)."""
    try:
        with open("/proc/self/maps") as maps:
            paths = {line.split()[-1] for line in maps if "openblas" in line}
    except OSError:  # pragma: no cover - not Linux
        return ()
    setters = []
    for path in sorted(p for p in paths if p.startswith("/")):
        try:
            setter = ctypes.CDLL(path).openblas_set_num_threads_local
        except (OSError, AttributeError):  # pragma: no cover - older OpenBLAS
            continue
        setter.restype, setter.argtypes = ctypes.c_int, [ctypes.c_int]
        setters.append(setter)
    return tuple(setters)


@contextlib.contextmanager
def _single_threaded_blas() -> Iterator[None]:
    """Run SLSQP's tiny dense algebra on one BLAS thread (this thread only).

    OpenBLAS's thread hand-off dominates such small problems on a busy machine
    (docs/performance.md).
    """
    setters = _openblas_thread_setters()
    previous = [setter(1) for setter in setters]
    try:
        yield
    finally:
        for setter, count in zip(setters, previous, strict=True):
            setter(count)


# -- controllers --------------------------------------------------------------------------------


class LinearTrackingMPC:
    """The tracking LP on a linear model (positions = states 0 and 1), solved by HiGHS.

    Over the inputs ``U`` (``H·m``), position-error bounds ``e`` (``2H``) and input-magnitude
    bounds ``s`` (``H·m``), with ``G`` the position rows of ``Γ`` and ``f = Φ_p x0 − r``:

        min  Σ e + λ Σ s
        s.t. −e <= G U + f <= e,   −s <= U <= s,   |U| <= u_max,
             −x_max − Φ x0 <= Γ U <= x_max − Φ x0        (the state box, x_1 .. x_H).

    The model is passed to HiGHS once; each `solve` changes only the row bounds that depend on
    ``x0`` and ``r`` and re-solves (dual simplex, hot-started from the previous basis).
    """

    def __init__(
        self,
        system: LinearSystem,
        horizon: int,
        *,
        input_weight: float,
        state_bound: Sequence[float] | np.ndarray,
        input_bound: Sequence[float] | np.ndarray,
    ) -> None:
        n, m = system.n_states, system.n_inputs
        H = _count(horizon, "horizon", 1)
        weight = _positive(input_weight, "input_weight", allow_zero=True)
        state_hi = np.tile(np.broadcast_to(np.asarray(state_bound, dtype=float), (n,)), H)
        input_hi = np.tile(np.broadcast_to(np.asarray(input_bound, dtype=float), (m,)), H)
        if not (np.all(state_hi > 0) and np.all(input_hi > 0)):
            raise ModelError(f"state_bound and input_bound must be positive, got {state_bound!r} "
                             f"and {input_bound!r}")
        Phi, Gamma = prediction_matrices(system, H)
        self.system, self.horizon = system, H
        self._Phi = Phi[n:]  # x_1 .. x_H
        position_rows = (np.arange(H)[:, None] * n + np.arange(2)).ravel()
        self._Phi_p = self._Phi[position_rows]
        self._state_hi = state_hi
        nu, ne = H * m, 2 * H
        G = scipy.sparse.csr_matrix(Gamma[n:][position_rows])
        I_u, I_e = scipy.sparse.identity(nu), scipy.sparse.identity(ne)
        A = scipy.sparse.bmat([
            [G, -I_e, None],                              # G U - e <= -f
            [-G, -I_e, None],                             # -G U - e <= f
            [I_u, None, -I_u],                            # U - s <= 0
            [-I_u, None, -I_u],                           # -U - s <= 0
            [scipy.sparse.csr_matrix(Gamma[n:]), None, None],  # state box
        ]).tocsc()
        A.eliminate_zeros()
        n_col, n_row = A.shape[1], A.shape[0]
        self._row_lower = np.full(n_row, -np.inf)
        self._row_upper = np.zeros(n_row)
        self._row_upper[2 * ne + 2 * nu:] = state_hi
        self._row_lower[2 * ne + 2 * nu:] = -state_hi
        changing = np.r_[np.arange(2 * ne), np.arange(2 * ne + 2 * nu, n_row)]
        self._changing = changing.astype(np.int32)
        self._ne, self._nu = ne, nu
        cost = np.concatenate([np.zeros(nu), np.ones(ne), np.full(nu, weight)])
        col_lower = np.concatenate([-input_hi, np.zeros(ne + nu)])
        col_upper = np.concatenate([input_hi, np.full(ne + nu, np.inf)])
        self._highs = highspy.Highs()
        self._highs.setOptionValue("output_flag", False)
        status = self._highs.passModel(
            n_col, n_row, A.nnz, int(highspy.MatrixFormat.kColwise),
            int(highspy.ObjSense.kMinimize), 0.0, cost, col_lower, col_upper,
            self._row_lower, self._row_upper, A.indptr.astype(np.int32),
            A.indices.astype(np.int32), A.data, np.zeros(n_col, dtype=np.int32),
        )
        if status != highspy.HighsStatus.kOk:
            raise TrackingError(f"HiGHS rejected the tracking LP: {status}")

    def solve(self, x0: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """Optimal inputs ``(H, m)`` from state ``x0 (n,)`` for the window ``reference (H, 2)``.

        Raises:
            TrackingError: HiGHS did not return an optimal solution (e.g. ``x0`` outside the
                state box makes the LP infeasible).
        """
        x0 = _vector(x0, (self.system.n_states,), "x0")
        reference = _vector(reference, (self.horizon, 2), "reference window")
        f = self._Phi_p @ x0 - reference.ravel()
        shift = self._Phi @ x0
        ne = self._ne
        lower = np.concatenate([np.full(2 * ne, -np.inf), -self._state_hi - shift])
        upper = np.concatenate([-f, f, self._state_hi - shift])
        h = self._highs
        for status in (
            h.changeRowsBounds(len(self._changing), self._changing, lower, upper),
            h.run(),
        ):
            if status != highspy.HighsStatus.kOk:
                raise TrackingError(f"HiGHS failed on the tracking LP from x0 = {x0.tolist()}: "
                                    f"{status}")
        model_status = h.getModelStatus()
        if model_status != highspy.HighsModelStatus.kOptimal:
            raise TrackingError(
                f"tracking LP not solved to optimality from x0 = {x0.tolist()}: "
                f"{h.modelStatusToString(model_status)}"
            )
        solution = np.asarray(h.getSolution().col_value)
        return solution[: self._nu].reshape(self.horizon, self.system.n_inputs)


@functools.partial(jax.jit, static_argnames=("unicycle",))
def _nmpc_evaluate(
    flat: jax.Array, x0: jax.Array, reference: jax.Array, weight: jax.Array, p_max: jax.Array,
    eps: jax.Array, *, unicycle: Unicycle,
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """Nonlinear MPC: cost, gradient, position-box constraints (>= 0) and their Jacobian.

    One compilation per unicycle and horizon; the weights and bounds are data.
    """
    H = flat.size // 2

    def positions(f: jax.Array) -> jax.Array:
        return unicycle.rollout(x0, f.reshape(H, 2))[1:, :2].ravel()

    def smooth_l1(z: jax.Array) -> jax.Array:
        return jnp.sum(jnp.sqrt(z * z + eps * eps) - eps)

    p, jvp = jax.linearize(positions, flat)
    error = p - reference.ravel()
    jac = jax.vmap(jvp, out_axes=1)(jnp.eye(flat.size, dtype=flat.dtype))
    value = smooth_l1(error) + weight * smooth_l1(flat)
    grad = jax.grad(smooth_l1)(error) @ jac + weight * jax.grad(smooth_l1)(flat)
    return value, grad, jnp.concatenate([p_max - p, p_max + p]), jnp.concatenate([-jac, jac])


class NonlinearTrackingMPC:
    """The same tracking cost on the unicycle, solved by SLSQP with JAX derivatives.

    Decision variables ``U = [v_k, ω_k]_{k<H}``; bounds ``|v| <= speed_bound``,
    ``|ω| <= turn_rate_bound``; constraints ``|v_k − v_{k−1}| <= accel_bound·dt`` (``v_{−1}`` the
    speed applied last) and ``|x_k|, |y_k| <= position_bound`` on the RK4 prediction. The cost is
    the linear MPC's, ``Σ ‖p_k − r_k‖₁ + λ Σ ‖u_k‖₁``, with each ``|z|`` replaced by
    ``sqrt(z² + ε²) − ε`` (``ε = smoothing``) so that SLSQP sees a smooth function; each term
    moves by less than ε.
    """

    def __init__(
        self,
        unicycle: Unicycle,
        horizon: int,
        *,
        input_weight: float,
        position_bound: float,
        speed_bound: float,
        accel_bound: float,
        turn_rate_bound: float,
        smoothing: float = 1e-3,
        max_iterations: int = 100,
        tolerance: float = 1e-6,
    ) -> None:
        H = _count(horizon, "horizon", 1)
        weight = _positive(input_weight, "input_weight", allow_zero=True)
        p_max = _positive(position_bound, "position_bound")
        eps = _positive(smoothing, "smoothing")
        self.unicycle, self.horizon = unicycle, H
        self._max_iterations = _count(max_iterations, "max_iterations", 1)
        self._tolerance = _positive(tolerance, "tolerance")

        self._parameters = (weight, p_max, eps)
        difference = np.zeros((H, 2 * H))  # v_k - v_{k-1}
        difference[np.arange(H), 2 * np.arange(H)] = 1.0
        difference[np.arange(1, H), 2 * np.arange(H - 1)] = -1.0
        self._difference = difference
        self._rate_jac = np.vstack([difference, -difference])
        self._rate = _positive(accel_bound, "accel_bound") * unicycle.dt
        bounds = [(-_positive(speed_bound, "speed_bound"), speed_bound),
                  (-_positive(turn_rate_bound, "turn_rate_bound"), turn_rate_bound)]
        self._bounds = scipy.optimize.Bounds(*np.array(bounds * H).T)

    def solve(
        self, x0: np.ndarray, reference: np.ndarray, *, previous_speed: float, guess: np.ndarray
    ) -> tuple[np.ndarray, bool]:
        """Inputs ``(H, 2)`` from pose ``x0 (3,)`` for ``reference (H, 2)``, warm-started.

        Returns:
            ``(U, converged)``: SLSQP's final iterate and whether it reported success (an
            iteration limit still returns the best iterate; the caller counts these steps).

        Raises:
            TrackingError: SLSQP stopped for another reason (incompatible constraints, NaN).
        """
        H = self.horizon
        x0 = _vector(x0, (3,), "pose x0")
        reference = _vector(reference, (H, 2), "reference window")
        guess = _vector(guess, (H, 2), "guess")
        with jax.enable_x64(True), _single_threaded_blas():
            return self._solve(x0, reference, float(previous_speed), guess)

    def _solve(
        self, x0: np.ndarray, reference: np.ndarray, previous_speed: float, guess: np.ndarray
    ) -> tuple[np.ndarray, bool]:
        memo: dict[bytes, tuple] = {}

        def evaluate(flat: np.ndarray) -> tuple:
            key = flat.tobytes()
            if key not in memo:
                memo.clear()
                value, grad, g, jac = _nmpc_evaluate(
                    jnp.asarray(flat), x0, reference, *self._parameters, unicycle=self.unicycle)
                memo[key] = (float(value), np.asarray(grad), np.asarray(g), np.asarray(jac))
            return memo[key]

        offset = np.zeros(self.horizon)
        offset[0] = previous_speed

        def rate(flat: np.ndarray) -> np.ndarray:
            step = self._difference @ flat - offset
            return np.concatenate([self._rate + step, self._rate - step])

        result = scipy.optimize.minimize(
            lambda f: evaluate(f)[0],
            np.clip(np.ravel(guess), self._bounds.lb, self._bounds.ub),
            jac=lambda f: evaluate(f)[1],
            method="SLSQP",
            bounds=self._bounds,
            constraints=[
                {"type": "ineq", "fun": rate, "jac": lambda _: self._rate_jac},
                {"type": "ineq", "fun": lambda f: evaluate(f)[2], "jac": lambda f: evaluate(f)[3]},
            ],
            options={"maxiter": self._max_iterations, "ftol": self._tolerance},
        )
        if not result.success and result.status != 9:  # 9: iteration limit reached
            raise TrackingError(
                f"SLSQP failed from pose {np.asarray(x0).tolist()}: {result.message} "
                f"(status {result.status})"
            )
        return result.x.reshape(self.horizon, 2), bool(result.success)
