"""Shared machinery of the MILP encodings: sparse row assembly, batched activations, the map
from signal samples to model columns, and windows.

Everything here is vectorised over *instances*: one instance is one (sub-formula, time) pair
to encode, so a node is encoded for all of its times with a handful of NumPy calls, and the
whole model is assembled as COO triplets (never row by row).
"""

from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field

import numpy as np

from stljax.language.formula import Predicate

INF = np.inf


class Builder:
    """Accumulates columns and COO rows; `finish` returns CSR arrays for HiGHS."""

    def __init__(self) -> None:
        self._col_lower: list[np.ndarray] = []
        self._col_upper: list[np.ndarray] = []
        self._col_cost: list[np.ndarray] = []
        self._col_integer: list[np.ndarray] = []
        self._col_kind: list[np.ndarray] = []
        self.n_cols = 0
        self._row_lower: list[np.ndarray] = []
        self._row_upper: list[np.ndarray] = []
        self._rows: list[np.ndarray] = []
        self._cols: list[np.ndarray] = []
        self._vals: list[np.ndarray] = []
        self.n_rows = 0
        self.kinds: dict[str, int] = {}
        self._fixes: list[tuple[np.ndarray, float]] = []

    # -- columns --------------------------------------------------------------------------

    def add_cols(
        self, count: int, lower: float | np.ndarray, upper: float | np.ndarray, *,
        integer: bool = False, cost: float | np.ndarray = 0.0, kind: str = "aux",
    ) -> np.ndarray:
        """Add ``count`` columns; returns their indices ``(count,)``."""
        count = int(count)
        idx = np.arange(self.n_cols, self.n_cols + count)
        self._col_lower.append(np.broadcast_to(np.asarray(lower, float), (count,)).copy())
        self._col_upper.append(np.broadcast_to(np.asarray(upper, float), (count,)).copy())
        self._col_cost.append(np.broadcast_to(np.asarray(cost, float), (count,)).copy())
        self._col_integer.append(np.full(count, integer))
        code = self.kinds.setdefault(kind, len(self.kinds))
        self._col_kind.append(np.full(count, code, dtype=np.int16))
        self.n_cols += count
        return idx

    def binaries(self, count: int, kind: str = "binary") -> np.ndarray:
        return self.add_cols(count, 0.0, 1.0, integer=True, kind=kind)

    def fix_upper(self, cols: np.ndarray, value: float) -> None:
        """Lower the upper bound of existing columns (used to switch impossible binaries off)."""
        self._fixes.append((np.asarray(cols, np.int64), float(value)))

    # -- rows -----------------------------------------------------------------------------

    def add_rows(
        self, row: np.ndarray, col: np.ndarray, val: np.ndarray,
        lower: np.ndarray, upper: np.ndarray,
    ) -> np.ndarray:
        """Add ``len(lower)`` rows ``lower <= sum val * x[col] <= upper``.

        ``row`` holds the local row number (0..len(lower)-1) of each triplet.
        """
        lower = np.asarray(lower, float)
        count = lower.shape[0]
        idx = np.arange(self.n_rows, self.n_rows + count)
        self._row_lower.append(lower)
        self._row_upper.append(np.broadcast_to(np.asarray(upper, float), (count,)).copy())
        self._rows.append(np.asarray(row, np.int64) + self.n_rows)
        self._cols.append(np.asarray(col, np.int64))
        self._vals.append(np.asarray(val, float))
        self.n_rows += count
        return idx

    def finish(self) -> ModelArrays:
        def cat(parts, dtype):
            return np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype)

        rows, cols, vals = cat(self._rows, np.int64), cat(self._cols, np.int64), cat(
            self._vals, float)
        keep = vals != 0.0
        rows, cols, vals = rows[keep], cols[keep], vals[keep]
        # CSR by rows, duplicates summed (a column may appear twice in a row by construction).
        order = np.lexsort((cols, rows))
        rows, cols, vals = rows[order], cols[order], vals[order]
        if rows.size:
            first = np.ones(rows.size, dtype=bool)
            first[1:] = (rows[1:] != rows[:-1]) | (cols[1:] != cols[:-1])
            group = np.cumsum(first) - 1
            vals = np.bincount(group, weights=vals)
            rows, cols = rows[first], cols[first]
            keep = vals != 0.0
            rows, cols, vals = rows[keep], cols[keep], vals[keep]
        start = np.zeros(self.n_rows + 1, dtype=np.int64)
        np.add.at(start, rows + 1, 1)
        start = np.cumsum(start)
        names = {code: name for name, code in self.kinds.items()}
        col_upper = cat(self._col_upper, float)
        for fixed, value in self._fixes:
            col_upper[fixed] = np.minimum(col_upper[fixed], value)
        return ModelArrays(
            col_lower=cat(self._col_lower, float), col_upper=col_upper,
            col_cost=cat(self._col_cost, float), col_integer=cat(self._col_integer, bool),
            col_kind=cat(self._col_kind, np.int16), kind_names=names,
            row_lower=cat(self._row_lower, float), row_upper=cat(self._row_upper, float),
            row_start=start, row_index=cols, row_value=vals,
        )


@dataclass(frozen=True)
class ModelArrays:
    """A MILP ``min c·x s.t. row_lower <= A x <= row_upper, col_lower <= x <= col_upper`` with
    ``A`` in CSR form; ``col_integer`` marks the binaries."""

    col_lower: np.ndarray
    col_upper: np.ndarray
    col_cost: np.ndarray
    col_integer: np.ndarray
    col_kind: np.ndarray
    kind_names: dict[int, str]
    row_lower: np.ndarray
    row_upper: np.ndarray
    row_start: np.ndarray
    row_index: np.ndarray
    row_value: np.ndarray

    @property
    def n_cols(self) -> int:
        return self.col_lower.shape[0]

    @property
    def n_rows(self) -> int:
        return self.row_lower.shape[0]

    @property
    def n_nonzeros(self) -> int:
        return self.row_index.shape[0]

    def kind_counts(self) -> dict[str, int]:
        counts = np.bincount(self.col_kind, minlength=len(self.kind_names))
        return {self.kind_names[k]: int(c) for k, c in enumerate(counts) if c}


# ---------------------------------------------------------------------------------------------
# Batched activations


@dataclass(frozen=True)
class Acts:
    """``k`` affine activations ``act_i = const[i] + sum_j coef_j * x[col_j]`` (CSR by instance).

    An instance with activation 1 must hold; with a binary ``z`` it must hold when ``z = 1``.
    """

    const: np.ndarray
    ptr: np.ndarray
    col: np.ndarray
    coef: np.ndarray

    @staticmethod
    def ones(count: int) -> Acts:
        return Acts(np.ones(count), np.zeros(count + 1, np.int64), np.zeros(0, np.int64),
                    np.zeros(0))

    @staticmethod
    def columns(cols: np.ndarray) -> Acts:
        cols = np.asarray(cols, np.int64)
        k = cols.shape[0]
        return Acts(np.zeros(k), np.arange(k + 1, dtype=np.int64), cols, np.ones(k))

    @property
    def size(self) -> int:
        return self.const.shape[0]

    @property
    def counts(self) -> np.ndarray:
        return np.diff(self.ptr)

    @property
    def instance(self) -> np.ndarray:
        """Instance number of every entry ``(nnz,)``."""
        return np.repeat(np.arange(self.size), self.counts)

    def take(self, index: np.ndarray) -> Acts:
        """Instances ``index`` (repeats allowed), in that order."""
        index = np.asarray(index, np.int64)
        counts = self.counts[index]
        ptr = np.zeros(index.shape[0] + 1, np.int64)
        np.cumsum(counts, out=ptr[1:])
        flat = np.repeat(self.ptr[index] - ptr[:-1], counts) + np.arange(ptr[-1])
        return Acts(self.const[index], ptr, self.col[flat], self.coef[flat])

    def always_on(self) -> np.ndarray:
        """Mask of instances that must hold unconditionally (activation identically 1)."""
        return (self.counts == 0) & (self.const >= 1.0)

    def always_off(self) -> np.ndarray:
        """Mask of instances that never need to hold (activation identically 0)."""
        return (self.counts == 0) & (self.const <= 0.0)

    def single_column(self) -> np.ndarray:
        """Mask of instances whose activation is exactly one column with coefficient 1."""
        counts = self.counts
        first = np.minimum(self.ptr[:-1], max(self.col.shape[0] - 1, 0))
        coef = self.coef[first] if self.col.shape[0] else np.zeros(self.size)
        return (counts == 1) & (self.const == 0.0) & (coef == 1.0)


# ---------------------------------------------------------------------------------------------
# Signal samples -> columns


@dataclass(frozen=True)
class SignalMap:
    """Where the signal ``y_t = C x_t + D u_t`` lives in the model, and its bounds per time.

    Attributes:
        C: ``(p, n)``; D: ``(p, m)`` output map.
        state_cols: ``(T+1, n)`` column of each state; input_cols: ``(T_u, m)``.
        state_lower, state_upper: ``(T+1, n)`` bounds of each state sample (box bounds, or the
            tighter bounds reachable from the initial state).
        input_lower, input_upper: ``(m,)`` input bounds.
    """

    C: np.ndarray
    D: np.ndarray
    state_cols: np.ndarray
    input_cols: np.ndarray
    state_lower: np.ndarray
    state_upper: np.ndarray
    input_lower: np.ndarray
    input_upper: np.ndarray
    # value ranges of each predicate at every time, computed once (the encoder and the big-M
    # values ask for the same predicates many times; the bounds never change)
    _ranges: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def horizon(self) -> int:
        return self.state_cols.shape[0] - 1

    @property
    def n_signals(self) -> int:
        return self.C.shape[0]

    def linear(self, pred: Predicate) -> tuple[np.ndarray, np.ndarray]:
        """Coefficients of ``pred``'s left-hand side on ``x_t`` ``(n,)`` and ``u_t`` ``(m,)``."""
        ch = np.asarray(pred.channels)
        if ch.max() >= self.n_signals:
            raise ValueError(
                f"predicate {pred} reads signal channel {int(ch.max())} but the system has "
                f"{self.n_signals} output channels"
            )
        a = np.asarray(pred.coefficients)
        return a @ self.C[ch], a @ self.D[ch]

    def value_range(self, pred: Predicate, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Smallest and largest ``a · y_t - b`` over the bounds, ``(k,)`` each."""
        ranges = self._ranges.get(pred)
        if ranges is None:
            cx, cu = self.linear(pred)
            lo_x, hi_x = self.state_lower, self.state_upper
            with np.errstate(invalid="ignore"):
                lo = _dot_min(cx, lo_x, hi_x) + _dot_min(cu, self.input_lower, self.input_upper)
                hi = -_dot_min(-cx, lo_x, hi_x) - _dot_min(-cu, self.input_lower,
                                                           self.input_upper)
            ranges = self._ranges[pred] = (lo - pred.bound, hi - pred.bound)
        return ranges[0][times], ranges[1][times]

    def entries(self, pred: Predicate, times: np.ndarray):
        """COO triplets ``(instance, col, val)`` of ``a · y_t`` for each time ``(k,)``."""
        cx, cu = self.linear(pred)
        parts_i, parts_c, parts_v = [], [], []
        k = times.shape[0]
        for coef, cols in ((cx, self.state_cols), (cu, self.input_cols)):
            nz = np.flatnonzero(coef)
            if nz.size == 0:
                continue
            if cols is self.input_cols and times.max(initial=0) >= cols.shape[0]:
                raise ValueError("the signal reads u_T but the model has no input at time T")
            parts_i.append(np.repeat(np.arange(k), nz.size))
            parts_c.append(cols[times][:, nz].ravel())
            parts_v.append(np.tile(coef[nz], k))
        return np.concatenate(parts_i), np.concatenate(parts_c), np.concatenate(parts_v)


def _dot_min(c: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``min over lo <= v <= hi of c · v`` along the last axis (zero coefficients ignored)."""
    c = np.asarray(c, float)
    terms = np.where(c > 0, c * lo, np.where(c < 0, c * hi, 0.0))
    return terms.sum(axis=-1)


# ---------------------------------------------------------------------------------------------
# Windows


@dataclass(frozen=True)
class Windows:
    """Flattened windows ``[first_i, last_i]`` of ``k`` instances (empty when first > last)."""

    first: np.ndarray
    last: np.ndarray
    lengths: np.ndarray
    instance: np.ndarray  # (total,) instance of each flat element
    offset: np.ndarray    # (total,) position inside its window
    times: np.ndarray     # (total,) time of each flat element

    @staticmethod
    def build(first: np.ndarray, last: np.ndarray) -> Windows:
        lengths = np.maximum(last - first + 1, 0)
        instance = np.repeat(np.arange(first.shape[0]), lengths)
        starts = np.zeros(first.shape[0], np.int64)
        np.cumsum(lengths[:-1], out=starts[1:])
        offset = np.arange(instance.shape[0]) - starts[instance]
        return Windows(first, last, lengths, instance, offset, first[instance] + offset)

    @property
    def starts(self) -> np.ndarray:
        s = np.zeros(self.first.shape[0], np.int64)
        np.cumsum(self.lengths[:-1], out=s[1:])
        return s

    @property
    def is_last(self) -> np.ndarray:
        """``(total,)`` whether each flat element is the last of its window."""
        return self.offset == self.lengths[self.instance] - 1


def window_bounds(
    times: np.ndarray, start: int, end: int | None, horizon: int, *, truncate: bool,
    child_horizon: int, what: str,
) -> tuple[np.ndarray, np.ndarray]:
    """``[t + start, t + end]`` for each time, with `stljax.kernels.robustness`'s signal-end rules.

    An unbounded window (``end=None``) reaches the last time at which its operand is defined,
    ``horizon - child_horizon`` (with ``truncate``: the last sample). A bounded window reaching
    past the horizon is an error unless ``truncate`` (then it is clipped).

    Raises:
        ValueError: a bounded window reaches past the horizon and ``truncate`` is False.
    """
    first = times + start
    if end is None:
        stop = horizon if truncate else horizon - child_horizon
        last = np.full_like(times, stop)
    else:
        last = times + end
        if not truncate and last.size and last.max() + child_horizon > horizon:
            t = int(times[np.argmax(last)])
            raise ValueError(
                f"{what} evaluated at step {t} reads up to step "
                f"{int(last.max()) + child_horizon}, beyond the horizon T = {horizon}; plan "
                "over a longer horizon"
            )
        last = np.minimum(last, horizon)
    return first, last
