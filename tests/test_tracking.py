"""The linear-vs-nonlinear comparison: both MPC trackers, the metrics, the figure and the CLI."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pytest
import scipy.optimize

from planners.cli.main import main
from planners.models.dynamics import ModelError
from planners.models.dynamics import double_integrator_2d
from planners.models.dynamics import rollout
from planners.models.unicycle import Unicycle
from planners.plots.tracking import plot_linear_vs_nonlinear
from planners.tracking.controllers import LinearTrackingMPC
from planners.tracking.controllers import NonlinearTrackingMPC
from planners.tracking.controllers import TrackingError
from planners.tracking.controllers import _nmpc_evaluate
from planners.tracking.controllers import _openblas_thread_setters
from planners.tracking.controllers import _single_threaded_blas
from planners.tracking.study import PathDeviation
from planners.tracking.study import TrackingSetup
from planners.tracking.study import compare_linear_nonlinear
from planners.tracking.study import reference_trajectory

SHORT = TrackingSetup(
    waypoints=((-0.5, -0.5), (-0.1, -0.2), (0.3, -0.5)), horizon=8, speed=0.15, settle_steps=10
)


@pytest.fixture(scope="module")
def short_run():
    return compare_linear_nonlinear(SHORT)


# -- reference and set-up -----------------------------------------------------------------------


def test_reference_runs_along_the_polyline_at_constant_speed():
    points = np.array([[0.0, 0.0], [0.3, 0.0], [0.3, 0.25]])
    ref = reference_trajectory(points, speed=0.2, dt=0.1)
    np.testing.assert_allclose(ref[0], points[0])
    np.testing.assert_allclose(ref[-1], points[-1])
    steps = np.linalg.norm(np.diff(ref, axis=0), axis=1)
    assert len(ref) == 29  # 0.55 m at 0.02 m per sample, plus the end point
    np.testing.assert_allclose(steps[:14], 0.02, atol=1e-12)  # straight first segment
    assert np.all(steps <= 0.02 + 1e-12)
    on_first = (ref[:, 1] == 0.0) & (ref[:, 0] <= 0.3)
    on_second = np.isclose(ref[:, 0], 0.3) & (ref[:, 1] >= 0.0)
    assert np.all(on_first | on_second)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"waypoints": ((0.0, 0.0),)}, r"waypoints must have shape \(w >= 2, 2\)"),
        ({"waypoints": ((0.0, 0.0), (1.0, 0.5))}, "strictly inside"),
        ({"waypoints": ((0.0, 0.0), (0.0, 0.0))}, "consecutive waypoints must differ"),
        ({"waypoints": ((0.0, np.nan), (0.1, 0.0))}, "must be finite"),
        ({"horizon": 0}, "horizon must be an integer >= 1"),
        ({"speed": -0.1}, "speed must be a positive"),
        ({"input_weight": -1.0}, "input_weight must be a non-negative"),
        ({"dt": 0.0}, "dt must be a positive"),
        ({"turn_rate_bound": float("inf")}, "turn_rate_bound must be a positive"),
    ],
)
def test_setup_validation(kwargs, match):
    with pytest.raises(ModelError, match=match):
        TrackingSetup(**kwargs)


# -- the linear MPC -----------------------------------------------------------------------------


def _tracking_cost(system, x0, U, ref, weight):
    positions = rollout(system, x0, U)[1:, :2]
    return np.abs(positions - ref).sum() + weight * np.abs(U).sum()


def _reference_lp_optimum(system, x0, ref, weight, x_max, u_max):
    """The same problem posed independently: states as variables, dynamics as equality rows."""
    H, n, m = len(ref), system.n_states, system.n_inputs
    nx, nu, ne = (H + 1) * n, H * m, 2 * H
    n_var = nx + nu + ne + nu
    X = lambda k: slice(k * n, (k + 1) * n)  # noqa: E731
    U = lambda k: slice(nx + k * m, nx + (k + 1) * m)  # noqa: E731
    eq_rows, eq_rhs = [], []
    for k in range(H):
        row = np.zeros((n, n_var))
        row[:, X(k + 1)] = np.eye(n)
        row[:, X(k)] = -system.A
        row[:, U(k)] = -system.B
        eq_rows.append(row)
        eq_rhs.append(np.zeros(n))
    first = np.zeros((n, n_var))
    first[:, X(0)] = np.eye(n)
    eq_rows.append(first)
    eq_rhs.append(x0)
    ub_rows, ub_rhs = [], []
    for k in range(H):
        for i in range(2):
            for sign in (1.0, -1.0):  # ±(p - r) <= e
                row = np.zeros(n_var)
                row[(k + 1) * n + i] = sign
                row[nx + nu + 2 * k + i] = -1.0
                ub_rows.append(row)
                ub_rhs.append(sign * ref[k, i])
        for j in range(m):
            for sign in (1.0, -1.0):  # ±u <= s
                row = np.zeros(n_var)
                row[nx + k * m + j] = sign
                row[nx + nu + ne + k * m + j] = -1.0
                ub_rows.append(row)
                ub_rhs.append(0.0)
    cost = np.concatenate([np.zeros(nx + nu), np.ones(ne), np.full(nu, weight)])
    bounds = ([(None, None)] * n + [(-x_max[i % n], x_max[i % n]) for i in range(H * n)]
              + [(-u_max, u_max)] * nu + [(0, None)] * (ne + nu))
    result = scipy.optimize.linprog(
        cost, A_ub=np.array(ub_rows), b_ub=ub_rhs, A_eq=np.vstack(eq_rows),
        b_eq=np.concatenate(eq_rhs), bounds=bounds, method="highs")
    assert result.status == 0, result.message
    return result.fun


@pytest.mark.parametrize("seed", range(3))
def test_linear_mpc_is_optimal_and_reuses_its_model(seed):
    rng = np.random.default_rng(seed)
    system, H, weight = double_integrator_2d(0.1), 6, 0.01
    x_max = np.array([1.0, 1.0, 1.0, 1.0])
    mpc = LinearTrackingMPC(system, H, input_weight=weight, state_bound=x_max, input_bound=0.25)
    for _ in range(3):  # the same model, re-solved with new bounds each time
        x0 = np.concatenate([rng.uniform(-0.5, 0.5, 2), rng.uniform(-0.3, 0.3, 2)])
        ref = x0[:2] + np.cumsum(rng.uniform(-0.05, 0.05, (H, 2)), axis=0)
        U = mpc.solve(x0, ref)
        assert U.shape == (H, 2)
        assert np.all(np.abs(U) <= 0.25 + 1e-9)
        assert np.all(np.abs(rollout(system, x0, U)) <= 1.0 + 1e-9)
        optimum = _reference_lp_optimum(system, x0, ref, weight, x_max, 0.25)
        assert _tracking_cost(system, x0, U, ref, weight) == pytest.approx(optimum, abs=1e-7)
    fresh = LinearTrackingMPC(system, H, input_weight=weight, state_bound=x_max, input_bound=0.25)
    np.testing.assert_allclose(
        _tracking_cost(system, x0, fresh.solve(x0, ref), ref, weight),
        _tracking_cost(system, x0, U, ref, weight), atol=1e-9)


def test_linear_mpc_reports_an_infeasible_start():
    mpc = LinearTrackingMPC(double_integrator_2d(), 4, input_weight=0.01,
                            state_bound=[1, 1, 1, 1], input_bound=0.25)
    with pytest.raises(TrackingError, match=r"not solved to optimality from x0 = \[0.0, 0.0, 2.0"):
        mpc.solve(np.array([0.0, 0.0, 2.0, 0.0]), np.zeros((4, 2)))
    with pytest.raises(ModelError, match=r"reference window must have shape \(4, 2\)"):
        mpc.solve(np.zeros(4), np.zeros((3, 2)))


# -- the nonlinear MPC --------------------------------------------------------------------------


@pytest.mark.slow
def test_nonlinear_mpc_improves_on_its_guess_within_the_bounds():
    unicycle, H = Unicycle(0.1), 8  # the horizon of SHORT: one compilation for the module
    mpc = NonlinearTrackingMPC(unicycle, H, input_weight=0.01, position_bound=1.0,
                               speed_bound=1.0, accel_bound=0.25, turn_rate_bound=2.0)
    pose = np.array([0.0, 0.0, 0.0])
    ref = np.stack([0.02 * np.arange(1, H + 1), 0.01 * np.arange(1, H + 1) ** 1.5], axis=-1)
    guess = np.tile([0.1, 0.0], (H, 1))
    U, converged = mpc.solve(pose, ref, previous_speed=0.1, guess=guess)
    assert converged
    assert np.all(np.abs(U[:, 0]) <= 1.0 + 1e-9) and np.all(np.abs(U[:, 1]) <= 2.0 + 1e-9)
    speeds = np.concatenate([[0.1], U[:, 0]])
    assert np.all(np.abs(np.diff(speeds)) <= 0.025 + 1e-7)

    def cost(controls):
        return float(_nmpc_evaluate(controls.ravel(), pose, ref, *mpc._parameters,
                                    unicycle=unicycle)[0])

    assert cost(U) < cost(guess)
    # a stationary point: no feasible coordinate step improves it
    for k in range(H):
        for j in (0, 1):
            for step in (1e-4, -1e-4):
                trial = U.copy()
                trial[k, j] += step
                rate_ok = np.all(np.abs(np.diff(np.concatenate([[0.1], trial[:, 0]]))) <= 0.025)
                if rate_ok and abs(trial[k, 1]) <= 2.0:
                    assert cost(trial) >= cost(U) - 1e-5


def test_nonlinear_mpc_gradient_matches_finite_differences():
    with jax.enable_x64(True):  # as `NonlinearMPC.solve` evaluates it
        _check_nonlinear_mpc_gradient()


def _check_nonlinear_mpc_gradient():
    unicycle, H = Unicycle(0.1), 8
    rng = np.random.default_rng(5)
    flat, pose, ref = rng.normal(size=2 * H) * 0.3, np.array([0.1, 0.2, 0.3]), rng.normal(
        size=(H, 2)) * 0.1
    params = (0.01, 1.0, 1e-3)
    value, grad, g, jac = (np.asarray(a) for a in _nmpc_evaluate(
        flat, pose, ref, *params, unicycle=unicycle))
    h = 1e-6
    for i in range(2 * H):
        bump = np.zeros(2 * H)
        bump[i] = h
        plus = _nmpc_evaluate(flat + bump, pose, ref, *params, unicycle=unicycle)
        minus = _nmpc_evaluate(flat - bump, pose, ref, *params, unicycle=unicycle)
        assert grad[i] == pytest.approx((float(plus[0]) - float(minus[0])) / (2 * h), abs=1e-6)
        fd_jac = (np.asarray(plus[2]) - np.asarray(minus[2])) / (2 * h)
        np.testing.assert_allclose(jac[:, i], fd_jac, atol=1e-6)


# -- the comparison, end to end -----------------------------------------------------------------


def test_short_comparison_runs_end_to_end(short_run):
    r = short_run
    T = r.steps
    assert T == len(reference_trajectory(SHORT.waypoints, speed=0.15, dt=0.1)) - 1 + 10
    assert r.reference.shape == (T + 1, 2)
    for path in (r.linear_path, r.replay_path, r.nonlinear_path):
        assert path.shape == (T + 1, 3)
        assert np.isfinite(path).all()
        with pytest.raises(ValueError, match="read-only"):
            path[0, 0] = 1.0
    assert r.double_integrator_path.shape == (T + 1, 4)
    assert r.linear_controls.shape == r.nonlinear_controls.shape == (T, 2)
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.turn_rate_clipped = 0


def test_short_comparison_metrics_are_those_of_the_paths(short_run):
    r = short_run
    assert r.linear_vs_nonlinear == PathDeviation.between(r.linear_path, r.nonlinear_path)
    distance = np.linalg.norm(r.linear_path[:, :2] - r.reference, axis=1)
    assert r.linear_vs_reference.max == pytest.approx(distance.max())
    assert r.linear_vs_reference.rms == pytest.approx(np.sqrt(np.mean(distance**2)))
    assert r.replay_vs_double_integrator == PathDeviation.between(
        r.replay_path, r.double_integrator_path)
    assert 0.0 < r.linear_vs_nonlinear.rms <= r.linear_vs_nonlinear.max


def test_short_comparison_reproduces_the_papers_claim(short_run):
    """Both executed paths stay close to each other and to the reference, through every region."""
    r = short_run
    assert r.linear_vs_nonlinear.max < 0.05 and r.linear_vs_nonlinear.rms < 0.02
    assert r.linear_vs_reference.rms < 0.03 and r.nonlinear_vs_reference.rms < 0.03
    assert r.one_step_model_error.max < 1e-3  # eq. 4 + the unicycle ≈ the double integrator
    reached = dict(r.waypoints_reached)
    assert all(reached["linear"]) and all(reached["nonlinear"])
    assert r.nonlinear_unconverged == 0


def test_short_comparison_respects_the_bounds(short_run):
    r, s = short_run, SHORT
    for controls in (r.linear_controls, r.nonlinear_controls):
        assert np.all(np.abs(controls[:, 0]) <= s.speed_bound + 1e-9)
        assert np.all(np.abs(controls[:, 1]) <= s.turn_rate_bound + 1e-9)
    speeds = np.concatenate([[0.0], r.nonlinear_controls[:, 0]])
    assert np.all(np.abs(np.diff(speeds)) <= s.accel_bound * s.dt + 1e-6)
    assert np.all(np.abs(r.double_integrator_path[:, 2:]) <= s.speed_bound + 1e-9)
    for path in (r.linear_path, r.nonlinear_path, r.double_integrator_path):
        assert np.all(np.abs(path[:, :2]) <= s.position_bound + 1e-9)


def test_summary_and_timings(short_run):
    text = short_run.summary()
    for label in ("linear (DI MPC + eq. 4) vs nonlinear MPC", "linear MPC (HiGHS LP)",
                  "nonlinear MPC (SLSQP+JAX)", "waypoint regions", "T = "):
        assert label in text
    for timing in (short_run.linear_timing, short_run.nonlinear_timing):
        assert 0.0 < timing.median_step_s <= timing.max_step_s <= timing.total_s
        assert timing.setup_s > 0.0


def test_figure_is_written(short_run, tmp_path):
    out = tmp_path / "fig1.png"
    figure = plot_linear_vs_nonlinear(short_run, out, dpi=60)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(figure.axes) == 2


def test_cli_runs_and_reports(tmp_path, capsys):
    out = tmp_path / "cmp.png"
    code = main(["linear-vs-nonlinear", "--waypoints=-0.5,-0.5;-0.2,-0.3", "--horizon", "8",
                 "--speed", "0.15", "--out", str(out)])
    captured = capsys.readouterr().out
    assert code == 0
    assert "linear (DI MPC + eq. 4) vs nonlinear MPC" in captured
    assert out.exists() and f"figure written to {out}" in captured


def test_cli_rejects_bad_input(capsys):
    assert main(["linear-vs-nonlinear", "--waypoints", "0,0;1.5,0"]) == 2
    assert "strictly inside" in capsys.readouterr().err
    assert main(["linear-vs-nonlinear", "--waypoints", "0,0;x"]) == 2
    assert "waypoints must read" in capsys.readouterr().err


def test_lp_size():
    """Columns: inputs, position-error bounds, input-magnitude bounds; rows: their two sides
    and the state box."""
    mpc = LinearTrackingMPC(double_integrator_2d(), 3, input_weight=0.0,
                            state_bound=[1, 1, 1, 1], input_bound=0.25)
    lp = mpc._highs.getLp()
    assert lp.num_col_ == 3 * 2 + 2 * 3 + 3 * 2
    assert lp.num_row_ == 2 * 6 + 2 * 6 + 3 * 4


def test_slsqp_runs_on_one_blas_thread_and_restores_the_count():
    setters = _openblas_thread_setters()
    if not setters:
        pytest.skip("no OpenBLAS found in this process")
    original = [setter(2) for setter in setters]
    with _single_threaded_blas():
        inside = [setter(1) for setter in setters]
    after = [setter(count) for setter, count in zip(setters, original, strict=True)]
    assert inside == [1] * len(setters)
    assert after == [2] * len(setters)
