"""Compile the numba kernels for one dtype into numba's on-disk cache: ``python
tests/warm_kernels.py float64``.

tests/conftest.py runs it once per dtype, in parallel, before pytest-xdist's workers start, so
that the workers load the native interpreter, the fused engine's interpreter and the online
monitor's step from the cache instead of each compiling all of them (about 50 s of CPU per
dtype and worker). A cache only: the compiled code is the same.
"""

from __future__ import annotations

import sys

import numpy as np

import stljax
from stljax.monitoring import Monitor

#: Every operator, so that every instruction of the engines is compiled.
SPEC = ("G[0,3](x > 0 -> O[1,2] y > 0) & (x > 0 S[0,2] y > 0) & (x > 0 U[0,2] y > 0) & H(x > 0)"
        " & F[0,2](x > 0 R[0,2] y > 0) & (x > 0 trigger (y > 0)) & !(x > 0 S y > 0)")


def warm(dtype: str) -> None:
    formula = stljax.parse(SPEC, signals=["x", "y"])
    signal = np.random.default_rng(0).normal(size=(4, 40, 2)).astype(dtype)
    for engine in ("native", "fused"):
        stljax.robustness_trace(formula, signal, engine=engine)
        stljax.robustness(formula, signal, engine=engine)
    monitor = Monitor(formula, explain=True)
    monitor.update(signal[0], intervals=True)
    monitor.finish()


if __name__ == "__main__":
    warm(sys.argv[1])
