"""Test configuration: float64 for reference comparisons; warnings are errors (pyproject)."""

import jax

jax.config.update("jax_enable_x64", True)
