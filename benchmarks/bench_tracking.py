"""Benchmarks of the vehicle models and the two tracking MPCs (cheap with --benchmark-disable).

Run: ``.venv/bin/pytest benchmarks/bench_tracking.py --benchmark-only``. Baselines timed in the
same run: a linear MPC rebuilt every step (what model reuse saves) and the NumPy rollout.
"""

from __future__ import annotations

import jax
import numpy as np
import pytest

from planners.models.dynamics import double_integrator_2d
from planners.models.dynamics import rollout
from planners.models.dynamics import rollout_jax
from planners.models.unicycle import Unicycle
from planners.tracking.controllers import LinearTrackingMPC
from planners.tracking.controllers import NonlinearTrackingMPC
from planners.tracking.study import DEFAULT_WAYPOINTS
from planners.tracking.study import reference_trajectory

H = 20
REFERENCE = reference_trajectory(DEFAULT_WAYPOINTS, speed=0.2, dt=0.1)
WINDOW = REFERENCE[30:30 + H]
STATE = np.array([*REFERENCE[29], 0.1, 0.05])


def _linear_mpc() -> LinearTrackingMPC:
    return LinearTrackingMPC(double_integrator_2d(0.1), H, input_weight=0.01,
                             state_bound=[1.0, 1.0, 1.0, 1.0], input_bound=0.25)


def test_linear_mpc_step_reused_model(benchmark):
    mpc = _linear_mpc()
    mpc.solve(STATE, WINDOW)
    rng = np.random.default_rng(0)
    states = STATE + 0.01 * rng.normal(size=(64, 4))
    counter = iter(range(10**9))
    U = benchmark(lambda: mpc.solve(states[next(counter) % 64], WINDOW))
    assert U.shape == (H, 2)


def test_linear_mpc_step_rebuilt_model_baseline(benchmark):
    U = benchmark(lambda: _linear_mpc().solve(STATE, WINDOW))
    assert U.shape == (H, 2)


def test_nonlinear_mpc_step(benchmark):
    unicycle = Unicycle(0.1)
    mpc = NonlinearTrackingMPC(unicycle, H, input_weight=0.01, position_bound=1.0,
                               speed_bound=1.0, accel_bound=0.25, turn_rate_bound=2.0)
    pose = np.array([*STATE[:2], np.arctan2(STATE[3], STATE[2])])
    guess = np.tile([0.11, 0.0], (H, 1))
    mpc.solve(pose, WINDOW, previous_speed=0.11, guess=guess)  # compile
    U, _ = benchmark(lambda: mpc.solve(pose, WINDOW, previous_speed=0.11, guess=guess))
    assert U.shape == (H, 2)


@pytest.mark.parametrize("implementation", ["numpy", "jax"])
def test_double_integrator_rollout_batch(benchmark, implementation):
    """1 000 trajectories × 200 steps."""
    rng = np.random.default_rng(1)
    x0, U = rng.normal(size=(1000, 4)), rng.normal(size=(1000, 200, 2))
    system = double_integrator_2d(0.1)
    if implementation == "numpy":
        X = benchmark(rollout, system, x0, U)
    else:
        x0, U = jax.numpy.asarray(x0), jax.numpy.asarray(U)
        rollout_jax(system, x0, U).block_until_ready()
        X = benchmark(lambda: rollout_jax(system, x0, U).block_until_ready())
    assert X.shape == (1000, 201, 4)


def test_unicycle_rollout_batch(benchmark):
    """1 000 trajectories × 200 steps, RK4 with 4 sub-steps."""
    rng = np.random.default_rng(2)
    x0 = jax.numpy.asarray(rng.normal(size=(1000, 3)))
    controls = jax.numpy.asarray(rng.normal(size=(1000, 200, 2)))
    model = Unicycle(0.1)
    model.rollout(x0, controls).block_until_ready()
    X = benchmark(lambda: model.rollout(x0, controls).block_until_ready())
    assert X.shape == (1000, 201, 3)
