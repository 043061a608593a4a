"""Test configuration. The tests run in JAX's default configuration (x64 off), as users do;
a test that needs x64 uses a local ``jax.enable_x64(True)``. Warnings are errors (pyproject)."""

import os

# The command-line programs keep JAX's compiled kernels on disk (`stljax.cli.subcommands.
# use_jax_cache`); the tests that run them in-process must not change this session's JAX
# configuration nor write to the user's cache (tested on its own in a subprocess).
os.environ["STLKIT_JAX_CACHE_DIR"] = "off"
