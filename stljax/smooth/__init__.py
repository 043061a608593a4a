"""Smooth (differentiable) robustness and its error bound against the exact value.

May import: stljax.kernels, stljax.language and the root helpers.
"""
