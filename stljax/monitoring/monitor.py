"""`Monitor`: robustness of a formula over streams of samples, as they arrive.

>>> import numpy as np
>>> from stljax.monitoring.monitor import Monitor
>>> monitor = Monitor("G[0,0.2](v <= 5) & (brake >= 0.5 S[0,1] v <= 1)", signals=["v", "brake"],
...                   dt=0.1)
>>> done = monitor.update(np.array([[0.5, 1.0], [2.0, 0.0], [6.0, 0.0]]))
>>> done.steps.tolist(), done.robustness.tolist()
([0], [-1.0])
>>> monitor.finish().steps.tolist()
[1, 2]

The values are those of the offline ``robustness_trace(formula, signal, truncate=True)`` of the
whole stream, bit for bit: the value at step ``t`` is final once the sample at ``t +
Monitor.horizon`` has arrived (at most ``horizon(formula)``), and `Monitor.finish` gives the
last ones with every window clipped at the last sample.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from collections.abc import Mapping
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np

from stljax.dtypes import computation_dtype
from stljax.dtypes import requested_dtype
from stljax.errors import SignalError
from stljax.kernels.intrinsics import flush_denormals
from stljax.kernels.intrinsics import restore_float_mode
from stljax.language.formula import Formula
from stljax.language.formula import Predicate
from stljax.language.formula import check_channels
from stljax.language.formula import show_value
from stljax.language.formula import spec_context
from stljax.language.parser import parse
from stljax.language.printing import predicate_to_string
from stljax.monitoring import engine
from stljax.monitoring.program import Program
from stljax.monitoring.program import compile_program

_TIME_TOLERANCE = 1e-6  # of dt: how far a time stamp may be from its place on the grid
_UNTIL = ("inclusive", "strict")
#: The compiled `engine.advance` per dtype, called without the dispatcher's type resolution
#: (a few microseconds of a one-sample update).
_ENTRIES: dict[np.dtype, Callable] = {}
_LEAD = 256  # values per node and pass for one stream (fleets: 16, their rings are B wide)


@dataclass(frozen=True)
class Verdicts:
    """The robustness values that became final in one call, and optionally the intervals of
    the values still open.

    Attributes:
        steps: ``(m,)`` int64 time steps of the final values (the same for every stream).
        robustness: ``(m,)`` values for a one-stream monitor, ``(B, m)`` for ``streams=B``.
        dt: the sampling period in seconds (``None``: steps only).
        start_time: the time stamp of step 0, in seconds.
        critical_steps: with ``explain``, ``(m,)`` / ``(B, m)`` int64: the step of the
            predicate sample each value equals (-1: a constant or a NaN decided it).
        critical_predicates: with ``explain``, the same shape of int64 indices into
            `Monitor.critical_predicates` (-1 with the step).
        pending_steps: with ``intervals``, ``(p,)`` the steps not final yet.
        lower, upper: with ``intervals``, ``(p,)`` / ``(B, p)`` robust satisfaction intervals:
            the range of values still possible at each pending step, whatever samples come
            until it is final (Deshmukh et al., FMSD 2017); `finish` clips the windows at
            the end of the stream instead, which can give a value outside (an empty window).
    """

    steps: np.ndarray
    robustness: np.ndarray
    dt: float | None = None
    start_time: float = 0.0
    critical_steps: np.ndarray | None = None
    critical_predicates: np.ndarray | None = None
    pending_steps: np.ndarray | None = None
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None

    @property
    def times(self) -> np.ndarray:
        """``(m,)`` float64 time stamps of the final values, in seconds (steps without dt)."""
        if self.dt is None:
            return self.steps.astype(np.float64)
        return self.start_time + self.steps * self.dt

    def __len__(self) -> int:
        return int(self.steps.shape[0])


def _seconds(value: float) -> str:
    """A grid time as people write it (``0.3``, not ``0.30000000000000004``)."""
    return repr(float(f"{value:.12g}"))


class Monitor:
    """Online robustness of one formula over one stream or ``B`` streams in step.

    Args:
        formula: a `Formula`, or a specification text parsed with ``signals``, ``regions``,
            ``constants`` and ``dt`` (`stljax.parse`). Its future-time operators must be
            bounded; past-time operators may be unbounded (one running value each).
        signals, regions, constants: for a text formula, as `stljax.parse`.
        dt: sampling period in seconds: interval bounds of a text formula are seconds, and
            time stamps given to `update` are checked against it.
        streams: ``None`` for one stream, else the number ``B`` of streams fed together.
        until: ``"inclusive"`` (default) or ``"strict"`` (rtamt): the convention of until and
            since, as in `stljax.robustness_trace`.
        dtype: ``"float32"`` or ``"float64"``; default: that of the first samples by the rule
            of `stljax.robustness` (later samples may be narrower, never wider).
        explain: keep, for each value, the predicate sample that decides it
            (`Verdicts.critical_steps`, `Verdicts.critical_predicates`).
        start_time: the time stamp of step 0 in seconds; default: the first time stamp given
            to `update` (or 0).

    State is allocated once, sized by the formula (its horizon and history), never by the
    stream: ``O(horizon + history)`` values per stream and node.
    """

    def __init__(
        self,
        formula: Formula | str,
        *,
        signals: Sequence[str] | Mapping[str, int] | None = None,
        regions: Mapping | None = None,
        constants: Mapping | None = None,
        dt: float | None = None,
        streams: int | None = None,
        until: str = "inclusive",
        dtype: str | None = None,
        explain: bool = False,
        start_time: float | None = None,
    ) -> None:
        if isinstance(formula, str):
            formula = parse(formula, signals=signals, regions=regions, constants=constants,
                            dt=dt)
        elif not isinstance(formula, Formula):
            raise TypeError(f"formula must be a Formula or a text, got {type(formula).__name__}")
        if dt is not None and not (isinstance(dt, int | float) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {show_value(dt)}")
        if streams is not None and (isinstance(streams, bool) or not isinstance(streams, int)
                                    or streams < 1):
            raise ValueError(f"streams must be a positive integer or None, got {streams!r}")
        if until not in _UNTIL:
            raise ValueError(f"until must be one of {_UNTIL}, got {until!r}")
        self.formula = formula
        self.program: Program = compile_program(formula, _LEAD if streams is None else 16)
        self.dt = None if dt is None else float(dt)
        self.streams = streams
        self.strict = until == "strict"
        self.explain = bool(explain)
        self.start_time = None if start_time is None else float(start_time)
        self._dtype = requested_dtype(dtype)
        context = spec_context(formula)
        # the declared signals, else fixed by the first samples (at least those read)
        self._n_channels: int | None = None if context is None else context.n_declared
        self._seen = 0
        self._finished = False
        self._state: tuple | None = None
        self._accepted: np.dtype | None = None  # the input dtype the last chunk had
        self._scratch: tuple[np.ndarray, np.ndarray] = (np.empty((0, 0)), np.empty((0, 0)))

    # -- what it is ------------------------------------------------------------------------

    @property
    def horizon(self) -> int:
        """Steps after ``t`` that the value at ``t`` waits for: at most
        `stljax.horizon` of the formula (a past window's start gives some back:
        ``O[2,5] F[0,3] x`` waits 1 step, not 3)."""
        return self.program.horizon

    @property
    def samples_seen(self) -> int:
        """Samples received per stream."""
        return self._seen

    @property
    def next_final_step(self) -> int:
        """The step of the next value to become final (the values before it were returned)."""
        if self._state is None:
            return 0
        return int(self._state[4][-1, engine.READY])

    @property
    def critical_predicates(self) -> tuple[Predicate, ...]:
        """The predicates `Verdicts.critical_predicates` indexes: each occurrence of the
        formula's predicates, negated under an odd number of negations (the inequality that
        decides the value)."""
        nodes = self.program.nodes
        polarity = {int(nodes[row, 5]): int(nodes[row, 10]) for row in range(len(nodes))
                    if nodes[row, 0] == 2}
        return tuple(p if polarity[k] > 0 else p.negated()
                     for k, p in enumerate(self.program.predicates))

    def label(self, index: int, signals: Sequence[str] | None = None) -> str:
        """Text of critical predicate ``index`` (``""`` for -1), e.g. ``v <= 5.0``."""
        if index < 0:
            return ""
        pred = self.critical_predicates[index]
        text = predicate_to_string(pred, signals)
        return text if pred.name is None or pred.name == text else f"{text} [{pred.name}]"

    # -- feeding it --------------------------------------------------------------------------

    def update(self, samples: np.ndarray | Sequence, *, times: np.ndarray | Sequence | None = None,
               intervals: bool = False) -> Verdicts:
        """Take new samples; return the values that became final.

        Args:
            samples: one stream: ``(n,)`` one sample or ``(k, n)`` a chunk; ``streams=B``:
                ``(B, n)`` one sample each or ``(B, k, n)``. ``n`` is the formula's channel
                count. NaN samples are allowed (they make the values that read them NaN).
            times: ``(k,)`` time stamps in seconds (needs ``dt``): each must be the next on
                the grid ``start_time + step * dt``; a wrong one raises before any sample of
                the chunk is taken, so the monitor can go on.
            intervals: also return the robust satisfaction intervals of the pending steps.

        Raises:
            SignalError: a wrong shape, channel count, dtype or time stamp.
        """
        if self._finished:
            raise SignalError("the monitor has finished; make a new one for a new stream")
        chunk = self._chunk(samples)
        if times is not None:
            self._check_times(times, chunk.shape[1])
        state = self._allocate(chunk.dtype)
        k = chunk.shape[1]
        out, out_wits = self._scratch
        if k + 1 > out.shape[1]:
            out = np.empty((chunk.shape[0], k + 1), dtype=chunk.dtype)
            out_wits = np.empty((chunk.shape[0], k + 1) if self.explain else (1, 1), np.int64)
        m = self._advance(state, chunk, 0, False, out, out_wits)
        first = self.next_final_step - m
        self._seen += k
        return self._verdicts(first, m, out, out_wits, intervals)

    def finish(self) -> Verdicts:
        """Close the stream(s): the remaining values, every window clipped at the last sample
        (the offline truncated semantics). The monitor takes no samples after this."""
        if self._finished:
            raise SignalError("the monitor has already finished")
        self._finished = True
        if self._state is None:
            return self._verdicts(0, 0, np.empty((self._batch, 0)), None, False)
        dtype = self._state[0].dtype
        pending = self._seen - self.next_final_step
        out = np.empty((self._batch, pending + 1), dtype=dtype)
        out_wits = np.empty((self._batch, pending + 1) if self.explain else (1, 1), np.int64)
        empty = np.empty((self._batch, 0, self._n_channels or 0), dtype=dtype)
        m = self._advance(self._state, empty, self._seen, True, out, out_wits)
        return self._verdicts(self.next_final_step - m, m, out, out_wits, False)

    def intervals(self) -> Verdicts:
        """The robust satisfaction intervals of the pending steps (no samples taken)."""
        first = self.next_final_step
        empty = np.empty((self._batch, 0))
        return self._verdicts(first, 0, empty, None, True)

    # -- inside --------------------------------------------------------------------------------

    @property
    def _batch(self) -> int:
        return 1 if self.streams is None else self.streams

    def _chunk(self, samples: np.ndarray | Sequence) -> np.ndarray:
        x = np.asarray(samples)
        if x.dtype is self._accepted and x.ndim and x.shape[-1] == self._n_channels:
            # the checks of the last chunk hold: only the rank is left to read
            if self.streams is None and x.ndim <= 2:
                x = x.reshape(1, -1, x.shape[-1])
            elif self.streams is not None and x.shape[0] == self._batch and 2 <= x.ndim <= 3:
                x = x.reshape(self._batch, -1, x.shape[-1])
            else:
                return self._checked_chunk(x, samples)
            return np.ascontiguousarray(x, dtype=self._state[0].dtype)
        return self._checked_chunk(x, samples)

    def _checked_chunk(self, x: np.ndarray, samples: np.ndarray | Sequence) -> np.ndarray:
        one = self.streams is None
        if x.ndim == (1 if one else 2):
            x = x[None, None] if one else x[:, None]
        elif x.ndim == (2 if one else 3):
            x = x[None] if one else x
        else:
            shapes = "(n,) or (k, n)" if one else f"({self.streams}, n) or ({self.streams}, k, n)"
            raise SignalError(f"samples must have shape {shapes}, got shape {x.shape}")
        if x.shape[0] != self._batch:
            raise SignalError(f"samples are for {x.shape[0]} streams, the monitor has "
                              f"{self._batch} (shape {np.shape(samples)})")
        if self._n_channels is None or x.shape[2] != self._n_channels:
            check_channels(x.shape[2], self.formula, f" (samples of shape {np.shape(samples)})")
        if self._n_channels is None:
            self._n_channels = x.shape[2]
        elif x.shape[2] != self._n_channels:
            raise SignalError(f"samples have {x.shape[2]} channels, the monitor's stream has "
                              f"{self._n_channels} (shape {np.shape(samples)})")
        try:
            data_dtype = computation_dtype(None, x.dtype, "samples")
        except TypeError as error:
            raise SignalError(str(error)) from None
        dtype = self._dtype
        if dtype is None and self._state is not None:
            dtype = self._state[0].dtype
            if data_dtype.itemsize > dtype.itemsize:  # never narrowed silently
                raise SignalError(
                    f"samples are {x.dtype} but the monitor computes in {dtype} (its first "
                    f"samples'): pass dtype='float64' to the Monitor to keep float64"
                )
        if dtype is None:
            dtype = data_dtype
        self._allocate(dtype)
        self._accepted = x.dtype
        return np.ascontiguousarray(x, dtype=dtype)

    def _check_times(self, times: np.ndarray | Sequence, k: int) -> None:
        if self.dt is None:
            raise SignalError("time stamps need the monitor's dt (Monitor(..., dt=...))")
        stamps = np.asarray(times, dtype=np.float64).reshape(-1)
        if stamps.shape[0] != k:
            raise SignalError(f"{stamps.shape[0]} time stamps for {k} samples")
        start = self.start_time
        if start is None:
            start = float(stamps[0]) - self._seen * self.dt if k else 0.0
        expected = start + (self._seen + np.arange(k)) * self.dt
        wrong = ~(np.abs(stamps - expected) <= _TIME_TOLERANCE * self.dt)
        if wrong.any():
            i = int(np.argmax(wrong))
            previous = (stamps[i - 1] if i else
                        (start + (self._seen - 1) * self.dt if self._seen else None))
            step = self._seen + i
            if previous is not None and not stamps[i] > previous:
                raise SignalError(
                    f"sample {step}: time stamp {show_value(stamps[i])} s is not after the "
                    f"previous one ({show_value(previous)} s); nothing of this chunk was taken"
                )
            raise SignalError(
                f"sample {step}: time stamp {show_value(stamps[i])} s, expected "
                f"{_seconds(float(expected[i]))} s (dt = {show_value(self.dt)} s); nothing "
                f"of this chunk was taken"
            )
        self.start_time = start

    def _allocate(self, dtype: np.dtype) -> tuple:
        if self._state is not None:
            return self._state
        prog, B = self.program, self._batch
        vals = np.zeros((prog.ring_size, B), dtype=dtype)
        wits = np.full((prog.ring_size, B) if self.explain else (1, 1), -1, np.int64)
        aux = np.zeros((prog.aux_size, B), dtype=dtype)
        auxw = np.full((prog.aux_size, B) if self.explain else (1, 1), -1, np.int64)
        ints = np.zeros((prog.n_nodes, engine.STATE), dtype=np.int64)
        tables = (prog.weights.astype(dtype), prog.bounds.astype(dtype),
                  np.array([np.inf, -np.inf], dtype=dtype))
        self._state = (vals, wits, aux, auxw, ints, tables)
        self._scratch = (np.empty((B, prog.lead + 1), dtype=dtype),
                         np.empty((B, prog.lead + 1) if self.explain else (1, 1), np.int64))
        return self._state

    def _advance(self, state: tuple, chunk: np.ndarray, n0: int, final: bool, out: np.ndarray,
                 out_wits: np.ndarray, unknown: int = 0) -> int:
        vals, wits, aux, auxw, ints, (weights, bounds, consts) = state
        prog = self.program
        args = (prog.nodes, prog.children, prog.channels, prog.counts, weights, bounds, consts,
                self.strict, self.explain, prog.lead, chunk, n0 if final else self._seen,
                unknown, final, vals, wits, aux, auxw, ints, out, out_wits)
        entry = _ENTRIES.get(chunk.dtype)
        before = flush_denormals()
        try:
            if entry is not None:
                return entry(*args)
            # compiled for read-only samples, the one signature per dtype that every call
            # then uses (writable ones are the same to the machine code); ~20 s to compile
            readonly = chunk.view()
            readonly.flags.writeable = False
            args = args[:10] + (readonly,) + args[11:]
            produced = engine.advance(*args)
        finally:
            restore_float_mode(before)
        _ENTRIES[chunk.dtype] = engine.advance.overloads[tuple(numba.typeof(a) for a in args)
                                                         ].entry_point
        return produced

    def _bounds(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The pending steps and their lower and upper robustness, from copies of the state
        fed ``horizon`` samples whose predicates take the least (greatest) values."""
        first = self.next_final_step
        pending = self._seen - first
        if self._state is None or pending == 0:
            empty = np.empty((self._batch, 0))
            return np.arange(first, first + pending), empty, empty
        results = []
        for sign in (1, -1):
            vals, wits, aux, auxw, ints, tables = self._state
            copy = (vals.copy(), wits, aux.copy(), auxw, ints.copy(), tables)
            rounds = self.program.horizon
            empty = np.empty((self._batch, rounds, 0), dtype=vals.dtype)
            out = np.empty((self._batch, rounds + 1), dtype=vals.dtype)
            saved = self.explain
            self.explain = False
            try:
                m = self._advance(copy, empty, 0, False, out, np.empty((1, 1), np.int64),
                                  unknown=sign)
            finally:
                self.explain = saved
            assert m >= pending, (m, pending)  # every pending step closes within the horizon
            results.append(out[:, :pending])
        return np.arange(first, first + pending), results[0], results[1]

    def _verdicts(self, first: int, m: int, out: np.ndarray, out_wits: np.ndarray | None,
                  intervals: bool) -> Verdicts:
        one = self.streams is None
        values = out[:, :m].copy()  # `out` may be the scratch buffer
        critical_steps = critical_predicates = None
        if self.explain and out_wits is not None and m:
            w = out_wits[:, :m]
            P = max(len(self.program.predicates), 1)
            critical_steps = np.where(w >= 0, w // P, -1)
            critical_predicates = np.where(w >= 0, w % P, -1)
        elif self.explain:
            critical_steps = np.full((self._batch, m), -1, np.int64)
            critical_predicates = critical_steps.copy()
        pending = lower = upper = None
        if intervals:
            pending, lower, upper = self._bounds()
        if one:
            values = values[0]
            if critical_steps is not None:
                critical_steps, critical_predicates = critical_steps[0], critical_predicates[0]
            if lower is not None:
                lower, upper = lower[0], upper[0]
        return Verdicts(
            steps=np.arange(first, first + m, dtype=np.int64), robustness=values, dt=self.dt,
            start_time=self.start_time or 0.0, critical_steps=critical_steps,
            critical_predicates=critical_predicates, pending_steps=pending, lower=lower,
            upper=upper,
        )
