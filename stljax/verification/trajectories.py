"""Trajectory sets for batch verification: in-memory batches and ragged lists (the sources).

A `TrajectorySource` knows, for each of its ``N`` trajectories, its length ``T_i`` (samples) and
channel count ``n_i``, and reads any subset of them as one `Block` holding the first ``steps``
samples. `stljax.verify` groups the trajectories by shape and streams each group through the
device in chunks, so only a few chunks at a time are held in host memory.

* `ArraySource`: one ``(N, T, n)`` array. A `numpy.memmap` (``np.load(path, mmap_mode="r")``)
  is read chunk by chunk without a copy: its pages are brought in by the reader thread, used by
  the device in place (JAX's CPU backend aliases 64-byte aligned host memory), and handed back
  to the kernel once the chunk is done (``madvise(MADV_DONTNEED)``), so the resident memory
  stays bounded by the chunk size, not by the file.
* `ListSource`: a list of ``(T_i, n_i)`` arrays of different lengths (ragged); a 1-D array is
  one channel. Elements that are not numeric arrays are recorded in ``problems`` (they become
  invalid trajectories of the result, they do not raise).

Files (``.npy``, ``.npz``, ``.csv``) are opened by `stljax.verification.trajectory_files`.
"""

from __future__ import annotations

import mmap
import threading
from collections.abc import Mapping
from collections.abc import Sequence
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from stljax.dtypes import float_dtype
from stljax.errors import TrajectoryFileError

__all__ = [
    "ALIGNMENT",
    "ArraySource",
    "Block",
    "ListSource",
    "TrajectoryFileError",
    "TrajectorySource",
    "aligned_empty",
]


# ---------------------------------------------------------------------------------------------
# Sources


@dataclass(frozen=True, eq=False)
class Block:
    """Trajectories read for one chunk.

    Attributes:
        data: ``(k, steps, n)`` first ``steps`` samples of each trajectory.
        tail_bad: ``(k,)`` int64 flat index ``step * n + channel`` of the first NaN or infinite
            sample after the first ``steps`` (-1: none).
        tail_nan: ``(k,)`` bool: that sample is NaN (else infinite).
    """

    data: np.ndarray
    tail_bad: np.ndarray
    tail_nan: np.ndarray

    @classmethod
    def of(cls, data: np.ndarray, tail: np.ndarray) -> Block:
        """From the returned samples and the ``(k, T - steps, n)`` rest (checked, not kept)."""
        k, steps, width = data.shape
        tail_bad = np.full(k, -1, dtype=np.int64)
        tail_nan = np.zeros(k, dtype=bool)
        if tail.size:
            bad = (~np.isfinite(tail)).reshape(k, -1)  # no copy of the (strided) samples
            rows = np.flatnonzero(bad.any(axis=1))
            if rows.size:
                first = np.argmax(bad[rows], axis=1)
                tail_bad[rows] = steps * width + first
                tail_nan[rows] = np.isnan(tail[rows, first // width, first % width])
        return cls(data, tail_bad, tail_nan)

    @classmethod
    def gather(cls, arrays: Sequence[np.ndarray], steps: int, dtype: np.dtype) -> Block:
        """From ``(T_i, n)`` arrays of one channel count, each ``T_i >= steps``."""
        width = arrays[0].shape[1] if arrays else 0
        data = aligned_empty((len(arrays), steps, width), dtype)
        tail_bad = np.full(len(arrays), -1, dtype=np.int64)
        tail_nan = np.zeros(len(arrays), dtype=bool)
        for k, array in enumerate(arrays):
            data[k] = array[:steps]
            if array.shape[0] > steps:
                rest = cls.of(data[k : k + 1], array[None, steps:])
                tail_bad[k], tail_nan[k] = rest.tail_bad[0], rest.tail_nan[0]
        return cls(data, tail_bad, tail_nan)


class TrajectorySource:
    """Base class: ``N`` trajectories of known shapes, read in blocks.

    Attributes:
        lengths: ``(N,)`` int64 samples per trajectory (0 for a problem trajectory).
        channels: ``(N,)`` int64 channels per trajectory (0 for a problem trajectory).
        ids: per-trajectory labels (CSV ids, NPZ member names), or None (labels are indices).
        problems: index -> message for trajectories that are not a numeric ``(T, n)`` array.
        faults: index -> message for trajectories whose input is bad otherwise (a table's
            time column out of step, a missing column); they are reported
            `stljax.verification.results.Invalid.BAD_INPUT` with the message. Default none.
        dtype: float dtype of the blocks `read` returns.
    """

    lengths: np.ndarray
    channels: np.ndarray
    ids: tuple[str, ...] | None = None
    problems: dict[int, str]
    faults: Mapping[int, str] = MappingProxyType({})
    dtype: np.dtype

    def __len__(self) -> int:
        return int(self.lengths.shape[0])

    def read(self, indices: np.ndarray, steps: int) -> Block:
        """The first ``steps`` samples of the given trajectories, and where the rest is bad.

        Args:
            indices: ``(k,)`` increasing indices of trajectories of one channel count ``n``, each
                at least ``steps`` samples long.
            steps: samples to return from each; the samples after them are read too, but only
                to find the first NaN or infinite one.

        Returns:
            A `Block`; its ``(k, steps, n)`` data of `dtype` may be a view of the source (read
            it, do not write it), 64-byte aligned when freshly allocated so that JAX's CPU
            backend can use it without a copy.
        """
        raise NotImplementedError

    def release(self, indices: np.ndarray) -> None:
        """Called once the block of ``indices`` is no longer needed (default: nothing); its
        data must not be used after this (a source may reuse the memory)."""

    def close(self) -> None:
        """Release files held open (idempotent)."""


class ArraySource(TrajectorySource):
    """One ``(N, T, n)`` array, in memory or memory-mapped.

    Args:
        array: ``(N, T, n)`` numeric array; a `numpy.memmap` is streamed with bounded memory.
        ids: optional labels, one per trajectory.
    """

    def __init__(self, array: np.ndarray, *, ids: Sequence[str] | None = None) -> None:
        if not isinstance(array, np.ndarray):
            array = np.asarray(array)
        if array.ndim != 3:
            raise ValueError(
                f"a trajectory batch must have shape (N, T, n), got shape {array.shape}"
            )
        self.array = array
        self.dtype = float_dtype(array.dtype, "the trajectory array")
        n, length, width = array.shape
        self.lengths = np.full(n, length, dtype=np.int64)
        self.channels = np.full(n, width, dtype=np.int64)
        self.problems = {}
        self.ids = None if ids is None else _check_ids(ids, n)
        self._mmap = _underlying_mmap(array)
        self._mmap_offset = _offset_in_mmap(array, self._mmap)
        self._lock = threading.Lock()  # read runs in the reader thread, release in the caller's
        self._free: dict[tuple[int, ...], list[np.ndarray]] = {}  # buffers to reuse, by shape
        self._lent: dict[int, np.ndarray] = {}  # first index of a block -> its buffer

    def read(self, indices: np.ndarray, steps: int) -> Block:
        indices = np.asarray(indices, dtype=np.int64)
        contiguous = bool(indices.size) and indices[-1] - indices[0] + 1 == indices.size
        if contiguous:
            rows = self.array[indices[0] : indices[-1] + 1]  # a view: no copy
        else:
            rows = self.array[indices]
        if self._mmap is not None and contiguous:
            # fault the pages in here (the reader thread), not in the kernel
            if not self._populate(indices):
                _touch(rows)
        data = rows[:, :steps]
        if data.dtype != self.dtype or not _usable_in_place(data):
            data = self._copy(indices, data)
        return Block.of(data, rows[:, steps:])

    def _copy(self, indices: np.ndarray, data: np.ndarray) -> np.ndarray:
        """``data`` in a C-contiguous, aligned buffer of `dtype`, taken from the buffers that
        `release` gave back (a fresh allocation and `jax.device_put`'s own copy of misaligned
        memory both cost more than the kernel that follows)."""
        with self._lock:
            pool = self._free.setdefault(data.shape, [])
            buffer = pool.pop() if pool else None
        if buffer is None:
            buffer = aligned_empty(data.shape, self.dtype)
        np.copyto(buffer, data, casting="unsafe")
        if len(indices):
            with self._lock:
                self._lent[int(indices[0])] = buffer
        return buffer

    def _populate(self, indices: np.ndarray) -> bool:
        """Map the file pages of these rows in one call (``MADV_POPULATE_READ``, Linux 5.14+:
        cheaper than a fault per page); False where it is not available."""
        if self._mmap_offset is None or not len(indices) or not _POPULATE[0]:
            return False
        start, length = self._span(indices)
        if length <= 0:
            return True
        try:
            self._mmap.madvise(_MADV_POPULATE_READ, start, length)
        except OSError:  # an older kernel: EINVAL
            _POPULATE[0] = False
            return False
        return True

    def _span(self, indices: np.ndarray) -> tuple[int, int]:
        """Page-aligned byte range ``(start, length)`` of the mapping holding these rows."""
        stride = self.array.strides[0]
        start = self._mmap_offset + int(indices[0]) * stride
        end = self._mmap_offset + (int(indices[-1]) + 1) * stride
        start -= start % mmap.PAGESIZE
        return start, min(end, len(self._mmap)) - start

    def release(self, indices: np.ndarray) -> None:
        """Drop the file pages of these rows from this process (they stay in the page cache),
        so the resident set does not grow with a memory-mapped file; take back the buffer
        their block was copied into, if any."""
        if len(indices):
            with self._lock:
                buffer = self._lent.pop(int(indices[0]), None)
                if buffer is not None:
                    pool = self._free.setdefault(buffer.shape, [])
                    if len(pool) < _POOLED:
                        pool.append(buffer)
        if self._mmap is None or self._mmap_offset is None or not len(indices):
            return
        start, length = self._span(indices)
        if length > 0:
            self._mmap.madvise(mmap.MADV_DONTNEED, start, length)


class ListSource(TrajectorySource):
    """A list of ``(T_i, n_i)`` arrays (a 1-D array is one channel), possibly ragged.

    Elements that are not numeric arrays of rank 1 or 2 are recorded in `problems`.
    """

    def __init__(self, arrays: Sequence[object], *, ids: Sequence[str] | None = None) -> None:
        self.arrays: list[np.ndarray | None] = []
        self.problems = {}
        dtypes = []
        for i, item in enumerate(arrays):
            array, problem = _trajectory_array(item)
            self.arrays.append(array)
            if problem is not None:
                self.problems[i] = problem
            else:
                dtypes.append(array.dtype)
        n = len(self.arrays)
        self.lengths = np.array(
            [0 if a is None else a.shape[0] for a in self.arrays], dtype=np.int64
        )
        self.channels = np.array(
            [0 if a is None else a.shape[1] for a in self.arrays], dtype=np.int64
        )
        self.dtype = np.result_type(*dtypes) if dtypes else np.dtype(np.float64)
        self.ids = None if ids is None else _check_ids(ids, n)

    def read(self, indices: np.ndarray, steps: int) -> Block:
        return Block.gather([self.arrays[int(i)] for i in indices], steps, self.dtype)


def _trajectory_array(item: object) -> tuple[np.ndarray | None, str | None]:
    try:
        array = np.asarray(item)
    except (TypeError, ValueError) as exc:
        return None, f"not an array ({exc})"
    if array.dtype.kind not in "biuf":
        return None, f"not a numeric array (dtype {array.dtype})"
    if array.ndim == 1:
        array = array[:, None]
    if array.ndim != 2:
        return None, f"not a (T, n) array (shape {array.shape})"
    return array.astype(float_dtype(array.dtype, "a trajectory"), copy=False), None


def _check_ids(ids: Sequence[str], n: int) -> tuple[str, ...]:
    ids = tuple(str(i) for i in ids)
    if len(ids) != n:
        raise ValueError(f"got {len(ids)} ids for {n} trajectories")
    return ids


_POOLED = 4  # buffers kept for reuse per shape (the pipeline holds a few chunks at a time)


def _usable_in_place(data: np.ndarray) -> bool:
    """Whether JAX's CPU backend can use ``data`` without a copy (C-contiguous, aligned)."""
    return data.flags.c_contiguous and data.__array_interface__["data"][0] % ALIGNMENT == 0


_MADV_POPULATE_READ = getattr(mmap, "MADV_POPULATE_READ", 22)  # Linux's value
_POPULATE = [True]  # cleared when the kernel refuses it

ALIGNMENT = 64
"""Byte alignment of freshly allocated blocks (what XLA's CPU backend needs to alias them)."""


def aligned_empty(shape: tuple[int, ...], dtype: np.dtype) -> np.ndarray:
    """An uninitialised C-contiguous array whose data starts on an `ALIGNMENT` boundary."""
    dtype = np.dtype(dtype)
    count = int(np.prod(shape))
    raw = np.empty(count * dtype.itemsize + ALIGNMENT, dtype=np.uint8)
    skip = -raw.__array_interface__["data"][0] % ALIGNMENT
    return raw[skip : skip + count * dtype.itemsize].view(dtype).reshape(shape)


def _touch(data: np.ndarray) -> None:
    """Read one value per memory page of ``data`` (brings memory-mapped pages in)."""
    flat = data.reshape(-1) if data.flags.c_contiguous else None
    if flat is None or flat.size == 0:
        return
    step = max(1, mmap.PAGESIZE // data.itemsize)
    np.add.reduce(flat[::step])


def _offset_in_mmap(array: np.ndarray, mapping: mmap.mmap | None) -> int | None:
    """Byte offset of ``array``'s first element inside ``mapping``."""
    if mapping is None:
        return None
    try:
        probe = np.frombuffer(mapping, dtype=np.uint8, count=1)
    except (TypeError, ValueError):
        return None
    base = probe.__array_interface__["data"][0]
    del probe
    offset = array.__array_interface__["data"][0] - base
    return offset if 0 <= offset < len(mapping) else None


def _underlying_mmap(array: np.ndarray) -> mmap.mmap | None:
    """The shared `mmap.mmap` a `numpy.memmap` (or a view of one) reads from, if any.

    Only shared mappings (modes ``r``, ``r+``, ``w+``) qualify: dropping the pages of a
    copy-on-write mapping (mode ``c``) would discard the caller's in-memory changes.
    """
    base = array
    while isinstance(base, np.ndarray):
        if isinstance(base, np.memmap):
            candidate = getattr(base, "_mmap", None)
            if isinstance(candidate, mmap.mmap) and getattr(base, "mode", None) in (
                "r", "r+", "w+", "readonly", "readwrite", "write",
            ):
                return candidate
            if candidate is not None:
                return None
        base = base.base
    return None

