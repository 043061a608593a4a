"""Test configuration. The tests run in JAX's default configuration (x64 off), as users do;
a test that needs x64 uses a local ``jax.enable_x64(True)``. Warnings are errors (pyproject)."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import helpers
import jax
import pytest
from hypothesis import HealthCheck
from hypothesis import settings

# The command-line programs keep JAX's compiled kernels on disk (`stljax.cli.subcommands.
# use_jax_cache`); the tests that run them in-process must not change this session's JAX
# configuration nor write to the user's cache (tested on its own in a subprocess).
os.environ["STLKIT_JAX_CACHE_DIR"] = "off"

# JAX's persistent compilation cache, as the command-line programs use it (a cache: the compiled
# code and the numbers are the same; x64 and every other setting stay at JAX's defaults). It is
# shared by pytest-xdist's workers and kept between runs, so a warm run compiles nothing again:
# STLKIT_TEST_JAX_CACHE_DIR names it (default ~/.cache/stlkit/tests/jax), "off" turns it off.
# JAX writes entries without a lock (a size limit would lock and rescan the folder on every
# write: 1 min 40 s more per suite), so a worker may read an entry the other is writing: JAX
# then compiles it again and warns (that one warning is ignored, pyproject.toml).
_jax_cache = os.environ.get("STLKIT_TEST_JAX_CACHE_DIR") or os.path.join(
    os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"),
    "stlkit", "tests", "jax")

#: The test JAX cache is emptied when a session starts with more than this in it.
JAX_CACHE_LIMIT_BYTES = 1 << 30


def _writable(path: str) -> bool:
    """Whether the cache directory exists or can be made, and can be written (else JAX would
    warn on every write, and warnings are errors)."""
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return False
    return os.access(path, os.W_OK)


def _prune(path: str) -> None:
    """Empty the cache when it holds more than `JAX_CACHE_LIMIT_BYTES` (once per session, by
    the process that starts it, before any worker runs)."""
    if os.environ.get("PYTEST_XDIST_WORKER") or not os.path.isdir(path):
        return
    with os.scandir(path) as entries:
        size = sum(e.stat().st_size for e in entries if e.is_file())
    if size > JAX_CACHE_LIMIT_BYTES:
        shutil.rmtree(path, ignore_errors=True)


if _jax_cache.lower() != "off":
    _prune(_jax_cache)
    if _writable(_jax_cache):
        jax.config.update("jax_compilation_cache_dir", _jax_cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)

# Hypothesis profiles (``--hypothesis-profile``): ``ci`` (the default, the README's test
# command) draws every test's full budget at random; ``dev`` (the quick tier) a quarter of it,
# the same draws every run (derandomized: a warm run finds their kernels compiled)
# (`helpers.examples`, `helpers.pool_size`).
settings.register_profile("ci", max_examples=100, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("dev", max_examples=25, deadline=None, derandomize=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


def pytest_configure(config):
    """With pytest-xdist workers, compile the numba kernels once per dtype before they start
    (tests/warm_kernels.py, one process per dtype in parallel): each worker would otherwise
    compile all of them itself. ``STLKIT_TEST_WARM=0`` skips it; a failure here is left to the
    tests, which compile what they need and report what is wrong."""
    if os.environ.get("PYTEST_XDIST_WORKER") or os.environ.get("STLKIT_TEST_WARM") == "0":
        return
    if not getattr(config.option, "numprocesses", None):
        return
    script = Path(__file__).with_name("warm_kernels.py")
    runs = [subprocess.Popen([sys.executable, str(script), dtype], stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL) for dtype in ("float32", "float64")]
    for run in runs:
        run.wait()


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
