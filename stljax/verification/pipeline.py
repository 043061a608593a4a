"""Batch verification: which trajectories violate a specification, where, and by how much.

>>> import numpy as np
>>> from stljax.language.formula import Predicate, always
>>> from stljax.verification.pipeline import verify
>>> spec = always(Predicate((0,), (1.0,), 0.0))            # G(s[0] >= 0)
>>> result = verify(spec, np.array([[[1.0], [2.0]], [[1.0], [-3.0]]]))
>>> result.robustness.tolist(), result.critical_time.tolist()
([1.0, -3.0], [0, 1])

How it runs:

* Trajectories come from any `stljax.verification.trajectories` source: a ``(N, T, n)`` array, a
list of
  ``(T_i, n_i)`` arrays of different lengths, a memory-mapped ``.npy`` larger than memory, an
  ``.npz`` or a ``.csv``.
* Each trajectory is first checked on its shape: a trajectory shorter than
  ``t + horizon + 1`` samples or with the wrong channel count is invalid (with the reason);
  the rest are grouped by shape. A bounded specification reads only samples
  ``0 .. t + horizon``, so the device gets only those (which changes no value) and the
  trajectories share one group whatever their lengths; the later samples are still checked on
  the host for NaN/inf. An unbounded one (plain ``G``/``alw``) reads every sample, so its
  trajectories are grouped by length. Nothing is padded in time.
* Each group is streamed through the device in chunks of ``chunk`` trajectories: a background
  thread reads the next chunks from memory or disk while the device computes, so host memory
  holds a few chunks at a time, never the whole input. The last chunk of a group is padded with
  zero trajectories to a power of two (their results are discarded) to bound the number of
  compilations.
* On the device, one jitted function per formula structure (predicate numbers are data)
  computes the robustness and the diagnostics together in one pass
  (`stljax.verification.diagnostics.critical_at`): an always/eventually over a pointwise operand,
  as the
  top-level operators of most specifications are, is searched on the samples of its window
  directly (`stljax.kernels.window_extreme`: min/max and first arg-min/arg-max fused with the
  predicates, no trace written), other nodes through the exact kernel's recorded traces
  (`stljax.kernels.robustness`). It also sums each trajectory: a NaN or infinite sample makes the
  sum
  NaN or infinite (a finite sum clears the trajectory; a flagged one is checked exactly on the
  host, so an overflowing sum of finite samples is no false alarm). A trajectory with a NaN or
  infinite sample anywhere is invalid (`stljax.kernels.robustness.robustness` gives NaN for a NaN
  anywhere, too).
* The computation dtype is the trajectories' (float32 and float64 are kept, smaller floats
  become float32, integers and booleans float64) or ``dtype=``. float64 is computed in float64
  whatever JAX's x64 setting: the JAX work runs inside a local ``jax.enable_x64(True)`` (in
  the reader thread too), which leaves the rest of the program's configuration alone.
* When JAX sees several devices, each chunk is sharded along the batch over a 1-D mesh of all of
  them (`jax.sharding.NamedSharding`); results are identical to a single-device run.
"""

from __future__ import annotations

import functools
import os
import queue
import threading
from collections.abc import Callable
from collections.abc import Iterator
from collections.abc import Sequence
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from stljax.dtypes import computation_dtype
from stljax.dtypes import x64_for
from stljax.kernels.robustness import UNTIL_CONVENTIONS
from stljax.kernels.robustness import PlanNode
from stljax.kernels.robustness import _predicate_arrays
from stljax.kernels.robustness import build_plan
from stljax.language.formula import Formula
from stljax.language.formula import n_channels as formula_channels
from stljax.language.formula import spec_context
from stljax.language.horizon import is_bounded
from stljax.verification.diagnostics import critical_at
from stljax.verification.diagnostics import critical_predicates
from stljax.verification.diagnostics import occurrence_index
from stljax.verification.results import ChunkResult
from stljax.verification.results import Invalid
from stljax.verification.results import Requirements
from stljax.verification.results import Status
from stljax.verification.results import VerificationResult
from stljax.verification.trajectories import Block
from stljax.verification.trajectories import TrajectorySource
from stljax.verification.trajectories import aligned_empty
from stljax.verification.trajectory_files import as_source

__all__ = ["DEFAULT_CHUNK_BYTES", "verify"]

DEFAULT_CHUNK_BYTES = 16 * 2**20
"""Signal bytes per chunk on a CPU when ``chunk`` is not given (4x that on accelerators, where
a chunk must also amortise the transfer and the dispatch); a chunk holds at least one
trajectory. Host memory stays within a few chunks: about 0.4 GiB peak resident on a CPU with
the default (the JAX runtime included), whatever the number of trajectories."""

_PREFETCH = 1  # chunks read and transferred ahead by the reader thread

Progress = Callable[[int, int], None]


def verify(
    formula: Formula,
    trajectories: object,
    *,
    t: int = 0,
    chunk: int | None = None,
    n_channels: int | None = None,
    signals: Sequence[str] | None = None,
    until: str = "inclusive",
    dtype: str | np.dtype | type | None = None,
    diagnostics: bool = True,
    devices: Sequence[jax.Device] | None = None,
    on_chunk: Callable[[ChunkResult], None] | None = None,
    progress: Progress | None = None,
) -> VerificationResult:
    """Robustness, status and diagnostics of every trajectory of a set.

    Args:
        formula: the specification (time in steps).
        trajectories: a ``(N, T, n)`` array (NumPy, `numpy.memmap`, JAX), a list of
            ``(T_i, n_i)`` arrays, a path to a ``.npy``/``.npz``/``.csv`` file, or a
            `stljax.verification.trajectories.TrajectorySource`. Values are float32 or float64
            (other real
            dtypes are converted), in the units of the formula's predicates.
        t: evaluation time step (>= 0).
        chunk: trajectories per device batch; default: about `DEFAULT_CHUNK_BYTES` of signal
            (CPU). Host memory stays within a few chunks whatever the input size.
        n_channels: the exact channel count a trajectory must have; default: the declared
            signals' count for a formula parsed with ``signals`` (as `stljax.kernels.robustness`),
            else at least the largest channel the formula reads, plus one.
        signals: channel names, used to print predicates in diagnostics.
        until: until convention, as in `stljax.kernels.robustness.robustness`.
        dtype: ``"float32"`` or ``"float64"``, the dtype the robustness is computed in;
            default: the trajectories' (float32 and float64 kept, float16 becomes float32,
            integers and booleans float64). ``"float32"`` on float64 data trades precision for
            speed (values beyond float32's range then become infinite samples: invalid).
        diagnostics: compute the critical time and predicate (in the same pass as the
            robustness; a little more work per chunk); without them both are -1.
        devices: devices to shard the batch across; default: all of `jax.devices()`.
        on_chunk: called with each `stljax.verification.results.ChunkResult` as it finishes (first
        the
            trajectories rejected on their shape, then one per chunk); together they cover
            every trajectory once. Used to write results incrementally.
        progress: called as ``progress(done, total)`` after each chunk.

    Returns:
        A `stljax.verification.results.VerificationResult`, in the order of the input; its
        robustness is
        float64 NumPy, holding values computed in its ``dtype``.

    Raises:
        ValueError: bad ``t``, ``chunk``, ``n_channels`` or ``dtype``, or an array that is not
            ``(N, T, n)``; `stljax.verification.trajectories.TrajectoryFileError` for an unreadable
            file.
    """
    source = as_source(trajectories)
    try:
        return _verify(formula, source, t=t, chunk=chunk, n_channels=n_channels,
                       signals=signals, until=until, dtype=dtype, diagnostics=diagnostics,
                       devices=devices, on_chunk=on_chunk, progress=progress)
    finally:
        if isinstance(trajectories, str | os.PathLike):
            source.close()  # opened here


def _verify(
    formula, source, *, t, chunk, n_channels, signals, until, dtype, diagnostics, devices,
    on_chunk, progress,
) -> VerificationResult:
    plan = _Plan.build(formula, source, t=t, chunk=chunk, n_channels=n_channels, until=until,
                       dtype=dtype, devices=devices)
    n = len(source)
    arrays = {
        "robustness": np.full(n, np.nan),
        "status": np.full(n, Status.INVALID, dtype=np.int8),
        "critical_time": np.full(n, -1, dtype=np.int64),
        "critical_predicate": np.full(n, -1, dtype=np.int32),
        "invalid": np.full(n, Invalid.NONE, dtype=np.int8),
        "invalid_step": np.full(n, -1, dtype=np.int64),
        "invalid_channel": np.full(n, -1, dtype=np.int64),
    }
    seen = np.zeros(n, dtype=bool)
    messages: dict[int, str] = {}
    for part in plan.run(source, diagnostics=diagnostics, progress=progress):
        seen[part.indices] = True
        messages.update((int(part.indices[k]), text) for k, text in part.messages.items())
        for name, values in arrays.items():
            values[part.indices] = getattr(part, name)
        if on_chunk is not None:
            on_chunk(part)
    if not seen.all():  # pragma: no cover - every index belongs to exactly one group
        raise RuntimeError(f"internal error: {int((~seen).sum())} trajectories not evaluated")
    return VerificationResult(
        formula=formula,
        requirements=plan.requirements,
        predicates=critical_predicates(formula),
        lengths=source.lengths.copy(),
        channels=source.channels.copy(),
        ids=source.ids,
        signals=None if signals is None else tuple(signals),
        devices=plan.placement.count,
        dtype=plan.dtype,
        messages=messages,
        **arrays,
    )


# ---------------------------------------------------------------------------------------------
# Planning: shape checks, groups and chunks


@dataclass(frozen=True)
class _Group:
    steps: int  # samples read per trajectory
    width: int  # channels
    members: np.ndarray  # (k,) increasing indices
    chunk: int  # trajectories per batch


@dataclass(frozen=True, eq=False)
class _Plan:
    formula: Formula
    requirements: Requirements
    rejected: tuple[tuple[np.ndarray, Invalid], ...]
    groups: tuple[_Group, ...]
    placement: _Placement
    structure: PlanNode  # static: the jit cache key, with t and the until convention
    weights: np.ndarray  # (channels, P) predicate coefficients (data)
    bounds: np.ndarray  # (P,)
    occurrences: np.ndarray  # (P + 1,) plan occurrence -> critical predicate index; [-1] = -1
    strict: bool
    dtype: np.dtype  # the computation's

    @classmethod
    def build(
        cls, formula, source: TrajectorySource, *, t, chunk, n_channels, until, devices,
        dtype=None,
    ) -> _Plan:
        if not isinstance(formula, Formula):
            raise TypeError(f"formula must be a Formula, got {type(formula).__name__}")
        t = _check_count(t, "t", minimum=0)
        if chunk is not None:
            chunk = _check_count(chunk, "chunk", minimum=1)
        if until not in UNTIL_CONVENTIONS:
            raise ValueError(f"until must be one of {UNTIL_CONVENTIONS}, got {until!r}")
        dtype = computation_dtype(dtype, source.dtype, "the trajectories")
        needed = formula_channels(formula)
        context = spec_context(formula)
        declared = None if context is None else context.n_declared
        if n_channels is None:
            n_channels = declared  # one channel rule with the kernels (`check_channels`)
        elif declared is not None and n_channels != declared:
            raise ValueError(
                f"n_channels={n_channels} but the formula was parsed with {declared} declared "
                f"signals ({context.names()})"
            )
        if n_channels is not None:
            n_channels = _check_count(n_channels, "n_channels", minimum=1)
            if n_channels < needed:
                raise ValueError(
                    f"n_channels={n_channels} but the formula reads channel {needed - 1}"
                )
        requirements = Requirements.of(formula, t=t, n_channels=n_channels)
        lengths, widths = source.lengths, source.channels
        problem = np.zeros(len(source), dtype=bool)
        problem[np.fromiter(source.problems, dtype=np.int64)] = True
        fault = np.zeros(len(source), dtype=bool)
        fault[np.fromiter(source.faults, dtype=np.int64)] = True
        fault &= ~problem
        wrong = ~requirements.channels_ok(widths) & ~problem & ~fault
        short = (lengths < requirements.length) & ~problem & ~fault & ~wrong
        good = ~(problem | fault | wrong | short)
        rejected = tuple(
            (np.flatnonzero(mask), reason)
            for mask, reason in (
                (problem, Invalid.NOT_AN_ARRAY),
                (fault, Invalid.BAD_INPUT),
                (wrong, Invalid.CHANNELS),
                (short, Invalid.TOO_SHORT),
            )
            if mask.any()
        )
        placement = _Placement(devices)
        # A bounded formula reads samples 0 .. t + horizon only: the device gets only those.
        steps = np.where(good, requirements.length if is_bounded(formula) else lengths, 0)
        groups = []
        indices = np.flatnonzero(good)
        if indices.size:
            itemsize = dtype.itemsize
            budget = DEFAULT_CHUNK_BYTES * (1 if placement.platform == "cpu" else 4)
            codes = steps[indices] * (int(widths.max()) + 1) + widths[indices]
            if (codes == codes[0]).all():  # one shape (any (N, T, n) array): no sort
                members_of = [indices]
            else:
                _, inverse = np.unique(codes, return_inverse=True)
                order = np.argsort(inverse.reshape(-1), kind="stable")
                bounds = np.searchsorted(inverse.reshape(-1)[order], np.arange(inverse.max() + 2))
                members_of = [indices[order[lo:hi]] for lo, hi in zip(bounds, bounds[1:],
                                                                      strict=False)]
            for members in members_of:
                length, width = int(steps[members[0]]), int(widths[members[0]])
                size = chunk or max(1, budget // (length * width * itemsize))
                groups.append(_Group(length, width, members, placement.round_up(size)))
        structure, preds = build_plan(formula)
        weights, coefficient_bounds = _predicate_arrays(preds, needed, dtype)
        return cls(
            formula=formula, requirements=requirements, rejected=rejected, groups=tuple(groups),
            placement=placement, structure=structure, weights=weights,
            bounds=coefficient_bounds,
            occurrences=np.append(occurrence_index(formula), -1).astype(np.int32),
            strict=until == "strict", dtype=dtype,
        )

    def run(self, source, *, diagnostics, progress) -> Iterator[ChunkResult]:
        total = len(source)
        done = 0
        for indices, reason in self.rejected:
            done += len(indices)
            yield ChunkResult.rejected(
                indices, reason, lengths=source.lengths[indices],
                channels=source.channels[indices], requirements=self.requirements,
                dtype=self.dtype,
                messages=([source.faults[int(i)] for i in indices]
                          if reason == Invalid.BAD_INPUT else None),
            )
        if progress is not None:
            progress(done, total)
        if not self.groups:
            return
        with x64_for(self.dtype):
            weights, bounds = self.placement.replicate(self.weights, self.bounds)
        jobs = [
            (group.members[lo : lo + group.chunk], group)
            for group in self.groups
            for lo in range(0, len(group.members), group.chunk)
        ]
        placement = self.placement
        dtype = self.dtype

        def transfer(job, block: Block) -> tuple[Block, jax.Array]:  # in the reader thread
            indices, group = job
            rows = placement.bucket(len(indices), group.chunk, len(group.members))
            if block.data.dtype != dtype:  # dtype= asked for another precision
                converted = aligned_empty(block.data.shape, dtype)
                with np.errstate(over="ignore"):  # beyond float32's range: inf (invalid)
                    np.copyto(converted, block.data, casting="unsafe")
                block = Block(converted, block.tail_bad, block.tail_nan)
            with x64_for(dtype):
                return block, placement.put(_pad_rows(block.data, rows))

        pending = None
        for (indices, group), block, signal in _prefetch(jobs, source, transfer):
            with x64_for(dtype):
                outputs = _chunk_kernel(  # dispatched asynchronously
                    signal, weights, bounds, plan=self.structure, t=self.requirements.t,
                    strict=self.strict, diagnostics=diagnostics,
                )
            del signal
            if pending is not None:
                part = self.finish(source, *pending)
                done += len(part)
                yield part
                if progress is not None:
                    progress(done, total)
            pending = (indices, group.width, block, outputs)
        if pending is not None:
            part = self.finish(source, *pending)
            done += len(part)
            yield part
            if progress is not None:
                progress(done, total)

    def finish(
        self, source, indices: np.ndarray, width: int, block: Block, outputs
    ) -> ChunkResult:
        """Host-side statuses and reasons of one computed chunk (blocks on its outputs)."""
        k = len(indices)
        rho, time, occurrence, maybe_finite = (_fetch(o)[:k] for o in outputs)
        rho = rho.astype(np.float64) + 0.0  # + 0.0: -0.0 (a negated 0) is printed as 0
        # The first bad sample (rare): among those the device got, else among the later ones.
        first_bad = block.tail_bad.copy()
        bad_is_nan = block.tail_nan.copy()
        rows = np.flatnonzero(~maybe_finite)  # checked exactly here (see _chunk_kernel)
        if rows.size:
            flat = block.data[rows].reshape(rows.size, -1)
            bad = ~np.isfinite(flat)
            position = np.argmax(bad, axis=1)
            found = bad[np.arange(rows.size), position]  # False: the sum only overflowed
            first_bad[rows[found]] = position[found]
            bad_is_nan[rows[found]] = np.isnan(flat[np.arange(rows.size), position][found])
        finite = first_bad < 0
        status = np.full(k, Status.BOUNDARY, dtype=np.int8)
        status[rho > 0] = Status.SATISFIED
        status[rho < 0] = Status.VIOLATED
        invalid = np.full(k, Invalid.NONE, dtype=np.int8)
        invalid[np.isnan(rho)] = Invalid.NAN_ROBUSTNESS
        invalid[~finite] = np.where(bad_is_nan[~finite], Invalid.NAN, Invalid.INF)
        bad = invalid != Invalid.NONE
        status[bad] = Status.INVALID
        predicate = self.occurrences[occurrence]
        source.release(indices)
        return ChunkResult(
            indices=np.asarray(indices, dtype=np.int64),
            robustness=np.where(bad, np.nan, rho),
            status=status,
            critical_time=np.where(bad | (time < 0), -1, time).astype(np.int64),
            critical_predicate=np.where(bad, -1, predicate).astype(np.int32),
            invalid=invalid,
            invalid_step=np.where(finite, -1, first_bad // width),
            invalid_channel=np.where(finite, -1, first_bad % width),
            lengths=source.lengths[indices],
            channels=source.channels[indices],
            requirements=self.requirements,
            dtype=self.dtype,
        )


def _check_count(value: object, name: str, *, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        shown = value.item() if isinstance(value, np.generic) else value  # no NumPy repr
        raise ValueError(f"{name} must be an integer, got {shown!r}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def _fetch(array: jax.Array) -> np.ndarray:
    """A device result on the host (gathered from every process on a multi-host mesh)."""
    if array.is_fully_addressable:
        return np.asarray(array)
    from jax.experimental import multihost_utils  # multi-process runs only (untested here)

    return np.asarray(multihost_utils.process_allgather(array, tiled=True))


def _pad_rows(block: np.ndarray, rows: int) -> np.ndarray:
    """``block`` with zero trajectories appended up to ``rows`` (a copy only if needed)."""
    if block.shape[0] == rows:
        return block
    out = aligned_empty((rows,) + block.shape[1:], block.dtype)
    out[: block.shape[0]] = block
    out[block.shape[0] :] = 0
    return out


# ---------------------------------------------------------------------------------------------
# Host reads in a background thread


_DONE = object()


def _prefetch(
    jobs: list, source: TrajectorySource,
    transfer: Callable[[tuple, Block], tuple[Block, jax.Array]],
) -> Iterator[tuple[tuple, Block, jax.Array]]:
    """Yield ``(job, block, device array)`` in order; a thread reads and transfers (which may
    convert the block) up to `_PREFETCH` chunks ahead of the consumer."""
    slots: queue.Queue = queue.Queue(maxsize=_PREFETCH)
    stop = threading.Event()

    def offer(item) -> bool:
        while not stop.is_set():
            try:
                slots.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def work() -> None:
        try:
            for job in jobs:
                if stop.is_set():
                    return
                block = source.read(job[0], job[1].steps)
                if not offer((job, *transfer(job, block))):
                    return
        except BaseException as exc:  # noqa: BLE001 - re-raised in the consumer
            offer(exc)
            return
        offer(_DONE)

    reader = threading.Thread(target=work, name="stljax-verify-reader", daemon=True)
    reader.start()
    try:
        while True:
            item = slots.get()
            if item is _DONE:
                return
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        reader.join()


# ---------------------------------------------------------------------------------------------
# Device side


class _Placement:
    """Where chunks go: one device, or a batch-sharded 1-D mesh over several."""

    def __init__(self, devices: Sequence[jax.Device] | None) -> None:
        self.devices = tuple(jax.devices() if devices is None else devices)
        if not self.devices:
            raise ValueError("devices is empty")
        self.count = len(self.devices)
        self.platform = self.devices[0].platform
        if self.count > 1:
            mesh = jax.sharding.Mesh(np.array(self.devices), ("batch",))
            self.target = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))
            self.everywhere = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
        else:
            self.target = self.everywhere = self.devices[0]

    def round_up(self, rows: int) -> int:
        return -(-rows // self.count) * self.count

    def bucket(self, rows: int, chunk: int, total: int) -> int:
        """Padded batch size of a chunk of ``rows`` from a group of ``total``: ``chunk`` when
        the group fills several chunks (the shape of the others: no new compilation), else
        the next power of two (at most ``chunk``); always a multiple of the device count."""
        if total > chunk:
            return chunk
        size = 1 << max(0, int(rows - 1).bit_length())
        return self.round_up(min(max(size, rows), chunk))

    def put(self, block: np.ndarray) -> jax.Array:
        """A chunk, split along the batch across the devices."""
        return jax.device_put(block, self.target)

    def replicate(self, *arrays: np.ndarray) -> tuple[jax.Array, ...]:
        """Small arrays (predicate numbers), copied to every device."""
        return tuple(jax.device_put(a, self.everywhere) for a in arrays)


@functools.partial(jax.jit, static_argnames=("plan", "t", "strict", "diagnostics"))
def _chunk_kernel(
    signal: jax.Array, weights: jax.Array, bounds: jax.Array, *, plan: PlanNode, t: int,
    strict: bool, diagnostics: bool,
):
    """Robustness, critical time and occurrence, and whether all samples may be finite.

    One pass (`stljax.verification.diagnostics.critical_at`) gives the robustness and the
    diagnostics
    together. Compiled once per formula structure, ``t``, convention and chunk shape: the
    predicate numbers (``weights``, ``bounds``) are data.

    The finiteness flag is that of each trajectory's sum (a plain sum: one fast pass, and a
    NaN or infinite sample always makes the sum NaN or infinite); a trajectory whose finite
    samples overflow the sum is flagged too, so a flagged trajectory is checked exactly on
    the host (`_Plan.finish`).
    """
    batch = signal.shape[0]
    total = jnp.sum(signal.reshape(batch, -1), axis=1)
    maybe_finite = jnp.isfinite(total)
    rho, time, occurrence = critical_at(plan, signal, weights, bounds, t, strict=strict,
                                        locate=diagnostics)
    if not diagnostics:
        time = jnp.full((batch,), -1, jnp.int32)
        occurrence = jnp.full((batch,), -1, jnp.int32)
    return rho, time, occurrence, maybe_finite

