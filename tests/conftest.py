"""Test configuration. The tests run in JAX's default configuration (x64 off), as users do;
a test that needs x64 uses a local ``jax.enable_x64(True)``. Warnings are errors (pyproject)."""

import os

import helpers
import pytest
from hypothesis import HealthCheck
from hypothesis import settings

# The command-line programs keep JAX's compiled kernels on disk (`stljax.cli.subcommands.
# use_jax_cache`); the tests that run them in-process must not change this session's JAX
# configuration nor write to the user's cache (tested on its own in a subprocess).
os.environ["STLKIT_JAX_CACHE_DIR"] = "off"

# Hypothesis profiles (``--hypothesis-profile``): ``ci`` (the default, the README's test
# command) draws every test's full budget; ``dev`` (the quick tier) a quarter of it
# (`helpers.examples`, `helpers.pool_size`).
settings.register_profile("ci", max_examples=100, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("dev", max_examples=25, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(autouse=True)
def _active_engine(request):
    """Tell `helpers.formulas` which engine the running test checks (its ``engine``
    parameter): the fused engine's random formulas share a pool of structures."""
    callspec = getattr(request.node, "callspec", None)
    engine = callspec.params.get("engine") if callspec else None
    if request.node.get_closest_marker("structure_pool"):  # every engine in one test
        engine = "fused"
    helpers.ACTIVE_ENGINE[0] = engine
    yield
    helpers.ACTIVE_ENGINE[0] = None
