"""Exact robustness: the JAX kernels, the sliding-window extrema and the two compiled CPU engines
(interpreter and per-formula code).

May import: stljax.language and the root helpers; never verification, smooth or a CLI.
"""
