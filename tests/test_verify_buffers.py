"""`stljax.verification.trajectories.ArraySource`: blocks JAX cannot use in place are copied into
reused,
aligned buffers, handed back by ``release``; results do not depend on the input's alignment."""

from __future__ import annotations

import numpy as np

from stljax.language.formula import Always
from stljax.language.formula import Eventually
from stljax.language.formula import Predicate
from stljax.verification.pipeline import verify
from stljax.verification.trajectories import ALIGNMENT
from stljax.verification.trajectories import ArraySource


def _misaligned(shape, dtype=np.float32) -> np.ndarray:
    """A C-contiguous array whose data start 4 bytes past an `ALIGNMENT` boundary."""
    dtype = np.dtype(dtype)
    raw = np.empty(int(np.prod(shape)) * dtype.itemsize + 2 * ALIGNMENT, dtype=np.uint8)
    skip = -raw.__array_interface__["data"][0] % ALIGNMENT + 4
    return raw[skip : skip + int(np.prod(shape)) * dtype.itemsize].view(dtype).reshape(shape)


def _address(array: np.ndarray) -> int:
    return array.__array_interface__["data"][0]


def test_misaligned_blocks_are_copied_into_aligned_reused_buffers():
    array = _misaligned((10, 6, 2))
    array[:] = np.arange(array.size, dtype=np.float32).reshape(array.shape)
    source = ArraySource(array)
    first = source.read(np.arange(0, 4), 6)
    assert _address(first.data) % ALIGNMENT == 0 and first.data.flags.c_contiguous
    np.testing.assert_array_equal(first.data, array[:4])
    second = source.read(np.arange(4, 8), 6)  # the first is still lent: another buffer
    assert _address(second.data) != _address(first.data)
    address = _address(first.data)
    source.release(np.arange(0, 4))
    third = source.read(np.arange(4, 8) + 2, 6)  # reuses the released buffer
    assert _address(third.data) == address
    np.testing.assert_array_equal(third.data, array[6:10])
    np.testing.assert_array_equal(second.data, array[4:8])  # untouched


def test_aligned_contiguous_blocks_are_views_and_conversions_are_copies():
    array = np.zeros((8, 5, 2), dtype=np.float32)
    source = ArraySource(array)
    block = source.read(np.arange(0, 8), 5)
    if _address(array) % ALIGNMENT == 0:
        assert np.shares_memory(block.data, array)
    halves = ArraySource(np.ones((4, 5, 2), dtype=np.float16))
    converted = halves.read(np.arange(0, 4), 5).data
    assert converted.dtype == np.float32 and _address(converted) % ALIGNMENT == 0
    np.testing.assert_array_equal(converted, 1.0)
    short = source.read(np.arange(2, 6), 3).data  # the first samples only: strided, copied
    assert short.shape == (4, 3, 2) and short.flags.c_contiguous


def test_results_do_not_depend_on_alignment_or_chunking():
    spec = Always(Predicate((0,), (1.0,), -1.0), 0, None) & Eventually(
        Predicate((1,), (1.0,), 0.5), 2, 6)
    signals = np.random.default_rng(5).normal(size=(37, 12, 2)).astype(np.float32)
    signals[9, 4, 1] = np.nan
    misaligned = _misaligned(signals.shape)
    misaligned[:] = signals
    expected = verify(spec, signals)
    for chunk in (5, 8, 37):
        result = verify(spec, misaligned, chunk=chunk)
        for name in ("robustness", "status", "critical_time", "critical_predicate", "invalid",
                     "invalid_step", "invalid_channel"):
            np.testing.assert_array_equal(getattr(result, name), getattr(expected, name),
                                          err_msg=f"{name}, chunk={chunk}")
