"""Planner paths that need float64 run it locally in JAX's default configuration (x64 off),
and leave that configuration as it was (issue 18, item 1)."""

from __future__ import annotations

import jax
import numpy as np

from planners.gradient.planner import GradientOptions
from planners.gradient.planner import plan_gradient
from planners.scenarios.scenario import load_scenario


def test_gradient_float64_option_is_not_truncated_with_x64_off():
    # with x64 off, jnp.asarray(..., float64) truncates to float32 (and warns: an error here)
    assert not jax.config.read("jax_enable_x64")
    opts = GradientOptions(restarts=2, iterations=20, check_every=20, dtype="float64")
    plan = plan_gradient(load_scenario("reach-avoid"), options=opts)
    assert plan.info["dtype"] == "float64" and np.isfinite(plan.exact_rho)
    assert not jax.config.read("jax_enable_x64")
