"""Outcomes of batch verification: per-trajectory status, reasons, diagnostics and a summary.

Robustness ``rho > 0`` is satisfied, ``rho == 0`` a boundary case (neither robustly satisfied
nor violated, reported on its own), ``rho < 0`` violated. A trajectory that cannot be evaluated
is invalid, with an `Invalid` reason; invalid trajectories are counted, never dropped, so the
counts of a `Summary` always add up to the number of trajectories.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from collections.abc import Sequence
from dataclasses import dataclass
from dataclasses import field

import numpy as np

from stljax.language.formula import Formula
from stljax.language.formula import Predicate
from stljax.language.formula import n_channels as formula_channels
from stljax.language.horizon import horizon
from stljax.verification.diagnostics import predicate_label

__all__ = ["ChunkResult", "Invalid", "Requirements", "Status", "Summary", "VerificationResult"]


class Status(enum.IntEnum):
    """Outcome of one trajectory; ``member.message`` says what it means."""

    SATISFIED = 0
    BOUNDARY = 1
    VIOLATED = 2
    INVALID = 3

    @property
    def message(self) -> str:
        return _STATUS_MESSAGES[self]

    @property
    def label(self) -> str:
        return self.name.lower()


_STATUS_MESSAGES = {
    Status.SATISFIED: "robustness > 0: the specification holds with margin",
    Status.BOUNDARY: "robustness == 0: on the boundary, neither robustly satisfied nor violated",
    Status.VIOLATED: "robustness < 0: the specification is violated",
    Status.INVALID: "the trajectory could not be evaluated (see its reason)",
}


class Invalid(enum.IntEnum):
    """Why a trajectory is invalid (``NONE`` for a valid one)."""

    NONE = 0
    NAN = 1
    INF = 2
    TOO_SHORT = 3
    CHANNELS = 4
    NOT_AN_ARRAY = 5
    NAN_ROBUSTNESS = 6
    BAD_INPUT = 7

    @property
    def label(self) -> str:
        return _INVALID_LABELS[self]


_INVALID_LABELS = {
    Invalid.NONE: "",
    Invalid.NAN: "NaN sample",
    Invalid.INF: "infinite sample",
    Invalid.TOO_SHORT: "too short",
    Invalid.CHANNELS: "wrong channel count",
    Invalid.NOT_AN_ARRAY: "not a (T, n) array",
    Invalid.NAN_ROBUSTNESS: "NaN robustness",
    Invalid.BAD_INPUT: "bad input",
}


@dataclass(frozen=True)
class Requirements:
    """What a trajectory needs to be evaluated.

    Attributes:
        t: evaluation time step.
        length: samples needed: ``t + horizon(formula) + 1``.
        channels: channels needed (exactly, when ``exact``; else at least).
        exact: whether a different channel count, not only a smaller one, is invalid.
    """

    t: int
    length: int
    channels: int
    exact: bool

    @classmethod
    def of(cls, formula: Formula, *, t: int = 0, n_channels: int | None = None) -> Requirements:
        """What ``formula`` at step ``t`` needs; ``n_channels``: the exact channel count
        (default: at least the channels the formula reads)."""
        return cls(
            t=t,
            length=t + horizon(formula) + 1,
            channels=formula_channels(formula) if n_channels is None else n_channels,
            exact=n_channels is not None,
        )

    def channels_ok(self, channels: np.ndarray) -> np.ndarray:
        """``(N,)`` bool: which channel counts are acceptable."""
        channels = np.asarray(channels)
        return channels == self.channels if self.exact else channels >= self.channels

    def describe(
        self, code: Invalid, *, length: int, channels: int, step: int, channel: int,
        signals: Sequence[str] | None = None, message: str | None = None,
    ) -> str:
        """Why a trajectory is invalid, with the offending value ("" for `Invalid.NONE`);
        ``message`` is what the source said of a `Invalid.BAD_INPUT` trajectory."""
        code = Invalid(code)
        if code == Invalid.NONE:
            return ""
        if code == Invalid.BAD_INPUT:
            return f"bad input: {message}" if message else code.label
        if code in (Invalid.NAN, Invalid.INF):
            return f"{code.label} at step {step}, channel {_channel_name(channel, signals)}"
        if code == Invalid.TOO_SHORT:
            return (
                f"too short: {length} samples, the specification needs {self.length} "
                f"(t = {self.t} + horizon {self.length - self.t - 1} + 1)"
            )
        if code == Invalid.CHANNELS:
            relation = "exactly" if self.exact else "at least"
            return f"wrong channel count: {channels} channels, expected {relation} {self.channels}"
        if code == Invalid.NOT_AN_ARRAY:
            return "not a numeric (T, n) array"
        return code.label


_FLOAT64 = np.dtype(np.float64)


@dataclass(frozen=True, eq=False)
class ChunkResult:
    """Results for a subset of the trajectories, as `stljax.verification.pipeline.iter_verify`
    yields them.

    Attributes:
        indices: ``(k,)`` int64 positions of these trajectories in the input.
        robustness: ``(k,)`` float64 (NaN where invalid).
        status: ``(k,)`` int8 `Status` values.
        critical_time: ``(k,)`` int64 critical time step (-1: none).
        critical_predicate: ``(k,)`` int32 index into the result's ``predicates`` (-1: none).
        invalid: ``(k,)`` int8 `Invalid` reasons.
        invalid_step: ``(k,)`` int64 first NaN/inf sample's time step (-1: none).
        invalid_channel: ``(k,)`` int64 first NaN/inf sample's channel (-1: none).
        lengths: ``(k,)`` int64 samples; channels: ``(k,)`` int64 channel counts.
        requirements: what the trajectories needed (to word the reasons).
        dtype: the dtype the robustness was computed in (its values are exact in it).
        messages: row ``k`` -> what the source said of a `Invalid.BAD_INPUT` row.
    """

    indices: np.ndarray
    robustness: np.ndarray
    status: np.ndarray
    critical_time: np.ndarray
    critical_predicate: np.ndarray
    invalid: np.ndarray
    invalid_step: np.ndarray
    invalid_channel: np.ndarray
    lengths: np.ndarray
    channels: np.ndarray
    requirements: Requirements
    dtype: np.dtype = _FLOAT64
    messages: Mapping[int, str] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.indices.shape[0])

    def reason(self, k: int, signals: Sequence[str] | None = None) -> str:
        """Why row ``k`` is invalid ("" when valid)."""
        return self.requirements.describe(
            Invalid(int(self.invalid[k])), length=int(self.lengths[k]),
            channels=int(self.channels[k]), step=int(self.invalid_step[k]),
            channel=int(self.invalid_channel[k]), signals=signals,
            message=self.messages.get(k),
        )

    @classmethod
    def rejected(
        cls, indices: np.ndarray, reason: Invalid, *, lengths: np.ndarray, channels: np.ndarray,
        requirements: Requirements, dtype: np.dtype = _FLOAT64,
        messages: Sequence[str] | None = None,
    ) -> ChunkResult:
        """Trajectories invalid for ``reason`` before any evaluation (``messages``: one per
        trajectory, for `Invalid.BAD_INPUT`)."""
        k = len(indices)
        return cls(
            indices=np.asarray(indices, dtype=np.int64),
            robustness=np.full(k, np.nan),
            status=np.full(k, Status.INVALID, dtype=np.int8),
            critical_time=np.full(k, -1, dtype=np.int64),
            critical_predicate=np.full(k, -1, dtype=np.int32),
            invalid=np.full(k, reason, dtype=np.int8),
            invalid_step=np.full(k, -1, dtype=np.int64),
            invalid_channel=np.full(k, -1, dtype=np.int64),
            lengths=np.asarray(lengths, dtype=np.int64),
            channels=np.asarray(channels, dtype=np.int64),
            requirements=requirements,
            dtype=np.dtype(dtype),
            messages={} if messages is None else dict(enumerate(messages)),
        )


@dataclass(frozen=True)
class Summary:
    """Counts and robustness statistics of a `VerificationResult`.

    Attributes:
        n: number of trajectories; ``satisfied + boundary + violated + invalid == n``.
        satisfied, boundary, violated, invalid: counts per `Status`.
        invalid_reasons: count per `Invalid` reason label (only reasons that occur).
        minimum, median, maximum: robustness over the valid trajectories (None if none is).
        worst: indices of up to ``k`` valid trajectories of lowest robustness, lowest first
            (ties: lower index first).
    """

    n: int
    satisfied: int
    boundary: int
    violated: int
    invalid: int
    invalid_reasons: dict[str, int]
    minimum: float | None
    median: float | None
    maximum: float | None
    worst: tuple[int, ...]

    @property
    def all_satisfied(self) -> bool:
        """True when every trajectory satisfies the specification (and there is at least one)."""
        return self.n > 0 and self.satisfied == self.n


@dataclass(frozen=True, eq=False)
class VerificationResult:
    """Per-trajectory outcome of `stljax.verification.pipeline.verify`, in the order of the input.

    Attributes:
        formula: the verified formula.
        requirements: evaluation time and what a trajectory needs (`Requirements`).
        robustness: ``(N,)`` float64 robustness at ``t`` (NaN where invalid).
        status: ``(N,)`` int8 `Status` values.
        critical_time: ``(N,)`` int64 time step whose sample decided the value (-1: none, e.g.
            invalid or diagnostics off).
        critical_predicate: ``(N,)`` int32 index into `predicates` of the predicate that decided
            the value: ``robustness == predicates[k](s[critical_time])`` (-1: none).
        predicates: predicates of the negation normal form of `formula` (see
            `stljax.verification.diagnostics`).
        invalid: ``(N,)`` int8 `Invalid` reason (``Invalid.NONE`` for valid trajectories).
        invalid_step, invalid_channel: ``(N,)`` int64 first NaN/inf sample (-1: none).
        lengths: ``(N,)`` int64 samples per trajectory; channels: ``(N,)`` channel counts.
        ids: per-trajectory labels from the input file, or None (labels are the indices).
        signals: channel names used to print predicates, or None.
        devices: number of devices the batch was sharded across.
        dtype: the dtype the robustness was computed in (float32 or float64; `robustness`
            holds its values as float64).
        messages: index -> what the source said of a `Invalid.BAD_INPUT` trajectory (a time
            column out of step, a missing column, an unreadable file).
        files: per-trajectory file (tables read from several files), or None.
        notes: what the run inferred or met on the way (the time step, a worker lost and
            its tasks recomputed), one sentence each.
    """

    formula: Formula
    requirements: Requirements
    robustness: np.ndarray
    status: np.ndarray
    critical_time: np.ndarray
    critical_predicate: np.ndarray
    predicates: tuple[Predicate, ...]
    invalid: np.ndarray
    invalid_step: np.ndarray
    invalid_channel: np.ndarray
    lengths: np.ndarray
    channels: np.ndarray
    ids: tuple[str, ...] | None = None
    signals: tuple[str, ...] | None = None
    devices: int = 1
    dtype: np.dtype = _FLOAT64
    messages: Mapping[int, str] = field(default_factory=dict)
    files: tuple[str, ...] | None = None
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name in (
            "robustness", "status", "critical_time", "critical_predicate", "invalid",
            "invalid_step", "invalid_channel", "lengths", "channels",
        ):
            getattr(self, name).setflags(write=False)

    def __len__(self) -> int:
        return int(self.robustness.shape[0])

    def __repr__(self) -> str:
        s = self.summary(worst=0)
        return (
            f"VerificationResult(n={s.n}, satisfied={s.satisfied}, boundary={s.boundary}, "
            f"violated={s.violated}, invalid={s.invalid}, formula={str(self.formula)!r})"
        )

    @property
    def t(self) -> int:
        """Evaluation time step."""
        return self.requirements.t

    # -- per-trajectory views ---------------------------------------------------------------

    @property
    def satisfied(self) -> np.ndarray:
        """``(N,)`` bool: robustness > 0."""
        return self.status == Status.SATISFIED

    @property
    def boundary(self) -> np.ndarray:
        """``(N,)`` bool: robustness == 0."""
        return self.status == Status.BOUNDARY

    @property
    def violated(self) -> np.ndarray:
        """``(N,)`` bool: robustness < 0."""
        return self.status == Status.VIOLATED

    @property
    def valid(self) -> np.ndarray:
        """``(N,)`` bool: the trajectory was evaluated."""
        return self.status != Status.INVALID

    @property
    def predicate_labels(self) -> tuple[str, ...]:
        """Printable text of each entry of `predicates` (with `signals` as channel names)."""
        return tuple(predicate_label(p, self.signals) for p in self.predicates)

    def label(self, i: int) -> str:
        """The trajectory's id in its file (``file:id`` for several files), or its index."""
        own = self.ids[i] if self.ids is not None else str(i)
        return own if self.files is None else f"{self.files[i]}:{own}"

    def critical_label(self, i: int) -> str:
        """Text of trajectory ``i``'s critical predicate ("" when there is none)."""
        k = int(self.critical_predicate[i])
        if k < 0:
            return "" if self.status[i] == Status.INVALID or self.critical_time[i] < 0 else (
                "constant"
            )
        return predicate_label(self.predicates[k], self.signals)

    def reason(self, i: int) -> str:
        """Why trajectory ``i`` is invalid, with the offending value ("" when valid)."""
        return self.requirements.describe(
            Invalid(int(self.invalid[i])), length=int(self.lengths[i]),
            channels=int(self.channels[i]), step=int(self.invalid_step[i]),
            channel=int(self.invalid_channel[i]), signals=self.signals,
            message=self.messages.get(i),
        )

    # -- summary ----------------------------------------------------------------------------

    def summary(self, worst: int = 10) -> Summary:
        """Counts, robustness statistics over valid trajectories and the ``worst`` lowest."""
        if worst < 0:
            raise ValueError(f"worst must be >= 0, got {worst}")
        counts = np.bincount(self.status.astype(np.int64), minlength=len(Status))
        reasons = np.bincount(self.invalid.astype(np.int64), minlength=len(Invalid))
        valid = np.flatnonzero(self.valid)
        values = self.robustness[valid]
        if values.size:
            minimum, median, maximum = (
                float(values.min()), float(np.median(values)), float(values.max())
            )
        else:
            minimum = median = maximum = None
        return Summary(
            n=len(self),
            satisfied=int(counts[Status.SATISFIED]),
            boundary=int(counts[Status.BOUNDARY]),
            violated=int(counts[Status.VIOLATED]),
            invalid=int(counts[Status.INVALID]),
            invalid_reasons={
                Invalid(k).label: int(c) for k, c in enumerate(reasons) if k and c
            },
            minimum=minimum,
            median=median,
            maximum=maximum,
            worst=_lowest(valid, values, worst),
        )


def _lowest(indices: np.ndarray, values: np.ndarray, k: int) -> tuple[int, ...]:
    if k == 0 or indices.size == 0:
        return ()
    if indices.size > k:
        # Candidates: everything up to the k-th smallest value (keeps every tie at the cut).
        cut = np.partition(values, k - 1)[k - 1]
        keep = values <= cut
        indices, values = indices[keep], values[keep]
    order = np.lexsort((indices, values))[:k]
    return tuple(int(i) for i in indices[order])


def _channel_name(channel: int, signals: Sequence[str] | None) -> str:
    if signals is not None and 0 <= channel < len(signals):
        return f"{channel} ({signals[channel]})"
    return str(channel)
