"""Named array-type aliases used in signatures and docstrings across `stljax`.

Shapes are documented where the aliases are used; the aliases only name the role of an array.
"""

from __future__ import annotations

from typing import TypeAlias

import jax
import numpy as np

#: Anything `jax.numpy.asarray` accepts as a signal: a JAX or NumPy array, or nested lists.
ArrayLike: TypeAlias = jax.typing.ArrayLike

#: A signal: ``(..., T, n)`` float array, T samples of n channels (leading batch dimensions).
Signal: TypeAlias = jax.Array

#: A robustness trace: ``(..., L)`` float array, one value per evaluation time (a NumPy
#: array for float64 results while JAX's x64 is off, see `stljax.kernels.robustness`).
Trace: TypeAlias = jax.Array | np.ndarray

#: Robustness at one time: ``(...)`` float array, one value per trajectory (as `Trace`).
Robustness: TypeAlias = jax.Array | np.ndarray

#: A NumPy dtype or anything `numpy.dtype` accepts.
DTypeLike: TypeAlias = np.dtype | type | str
