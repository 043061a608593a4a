"""Test configuration: float64 for reference comparisons; warnings are errors (pyproject)."""

import os

import jax

# The command-line programs keep JAX's compiled kernels on disk (`stljax.subcommands.
# use_jax_cache`); the tests that run them in-process must not change this session's JAX
# configuration nor write to the user's cache (tested on its own in a subprocess).
os.environ["STLKIT_JAX_CACHE_DIR"] = "off"

jax.config.update("jax_enable_x64", True)
