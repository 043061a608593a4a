"""The dtype rule: which dtype a signal is computed in, and JAX's configuration for it.

float32 and float64 are kept; float16 and bfloat16 become float32; integers, unsigned integers
and booleans become float64 (exact for ``|v| < 2**53``). Anything else is refused. With JAX's
x64 off (its default), float64 work runs in a local ``jax.enable_x64(True)`` (`x64_for`) and
its results leave as NumPy arrays, since the next ``jnp`` operation outside would truncate a
float64 JAX array to float32.
"""

from __future__ import annotations

import contextlib

import jax
import jax.numpy as jnp
import numpy as np

#: The dtypes a ``dtype=`` option (``--dtype``) accepts.
DTYPES: tuple[str, ...] = ("float32", "float64")


def float_dtype(dtype: object, what: str = "signal") -> np.dtype:
    """The dtype data of ``dtype`` is computed in (module doc).

    Raises:
        TypeError: ``dtype`` is not a real numeric dtype, or a float wider than float64.
    """
    dtype = np.dtype(dtype)
    if dtype in (np.float32, np.float64):
        return dtype
    if dtype == jnp.bfloat16 or (dtype.kind == "f" and dtype.itemsize < 4):
        return np.dtype(np.float32)
    if dtype.kind in "biu":
        return np.dtype(np.float64)
    if dtype.kind == "f":
        raise TypeError(f"{what} dtype {dtype} is not supported; pass float32 or float64")
    raise TypeError(f"{what} must hold real numbers, got dtype {dtype}")


def requested_dtype(dtype: object) -> np.dtype | None:
    """A ``dtype=`` option as a NumPy dtype (None: the data's, by the rule).

    Raises:
        ValueError: not one of `DTYPES`.
    """
    if dtype is None:
        return None
    try:
        checked = np.dtype(dtype)  # type: ignore[call-overload]
    except (TypeError, ValueError):
        checked = None
    if checked is None or checked.name not in DTYPES or (
            isinstance(dtype, str) and dtype not in DTYPES):
        raise ValueError(f"dtype must be one of {DTYPES} (or None: the data's), got {dtype!r}")
    return checked


def computation_dtype(requested: object, data_dtype: object, what: str = "signal") -> np.dtype:
    """``requested`` (`requested_dtype`) when given, else ``data_dtype`` by the rule."""
    explicit = requested_dtype(requested)
    return float_dtype(data_dtype, what) if explicit is None else explicit


def needs_local_x64(dtype: object) -> bool:
    """Whether work in ``dtype`` needs a local ``jax.enable_x64(True)``: float64 while x64 is
    off (its results then leave as NumPy arrays)."""
    return np.dtype(dtype) == np.float64 and not jax.config.read("jax_enable_x64")


def x64_for(dtype: object) -> contextlib.AbstractContextManager:
    """JAX's configuration for work in ``dtype``: x64 enabled locally (this thread, this
    block) where `needs_local_x64`, nothing changed otherwise."""
    return jax.enable_x64(True) if needs_local_x64(dtype) else contextlib.nullcontext()
