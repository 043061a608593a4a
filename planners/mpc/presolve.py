"""Exact per-step presolve of obstacle instances over the reachable states.

An obstacle body ``y not in P`` is, in negation normal form, a disjunction of face predicates
``a_j . y - b_j >= 0`` (each with the margin rho_min). At a local time whose state is known
to lie in a box (the states reachable from the current one, `planners.mpc.model.
ReachableBounds`), interval arithmetic gives each face's smallest and largest value:

* a face that holds with margin everywhere in the box makes the instance hold for any input:
  its rows are switched off (nothing is lost);
* when exactly one face can hold anywhere in the box, the instance is that face's row: its
  binaries are fixed (1 for that face, 0 for the others) and lose their integrality.

This is what HiGHS's presolve would find from the same bounds, done before the solve so that a
step whose remaining instances are all decided is solved as an LP (HiGHS's MIP path costs
several milliseconds even when its presolve removes every binary).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planners.mpc.model import WindowLayout
from planners.mpc.spec import MpcSpec
from stljax.language.formula import Or
from stljax.language.formula import Predicate


@dataclass(frozen=True)
class _Disjunction:
    part: int
    W: np.ndarray        # (k, n) face coefficients on the state
    b: np.ndarray        # (k,) bound + margin
    cols: np.ndarray     # (L, k) the instance's binaries in face order (-1: not encoded)


@dataclass(frozen=True)
class PresolveResult:
    """Per disjunctive part: instances that hold for sure and faces forced.

    Attributes:
        parts: indices of the parts presolved.
        holds: ``(len(parts), L)`` bool, instances met by every reachable state.
        forced: ``(len(parts), L)`` int, the only face that can hold (-1: several or none).
    """

    parts: np.ndarray
    holds: np.ndarray
    forced: np.ndarray


class FacePresolve:
    """Presolve of the disjunctive invariants of a window model (see the module docstring).

    Args:
        spec: the split specification; layout: the window model's layout.
        C, D: the output map (a face that reads inputs is not presolved).
        rho_min: the margin of every predicate.
        built_upper: the model's column upper bounds as built (binaries the encoder fixed).
    """

    def __init__(self, spec: MpcSpec, layout: WindowLayout, C: np.ndarray, D: np.ndarray,
                 rho_min: float, built_upper: np.ndarray) -> None:
        L = layout.length
        self.items: list[_Disjunction] = []
        for p, part in enumerate(spec.invariants):
            body = part.body
            if part.depth or not isinstance(body, Or) or not all(
                    isinstance(op, Predicate) for op in body.operands):
                continue
            W, b = [], []
            for op in body.operands:
                a = np.zeros(C.shape[0])
                a[list(op.channels)] = op.coefficients
                W.append(a @ C)
                b.append(op.bound + rho_min)
                if np.any(a @ D != 0.0):
                    break
            else:
                k = len(body.operands)
                cols = np.full((L, k), -1, np.int64)
                mine = layout.integer_kind == 0
                usable = True
                for i in range(L):
                    ints = layout.integer_cols[mine & (layout.integer_key == p * L + i)]
                    if ints.size == k:
                        cols[i] = np.sort(ints)
                    elif ints.size:
                        usable = False  # the encoder simplified this instance: leave it to HiGHS
                        break
                if usable:
                    self.items.append(_Disjunction(p, np.asarray(W), np.asarray(b), cols))
        self.parts = np.array([d.part for d in self.items], np.int64)
        self.all_cols = (np.concatenate([d.cols[d.cols >= 0] for d in self.items]) if (
            self.items) else np.zeros(0, np.int64)).astype(np.int32)
        # A face the encoder found impossible over the box has its binary fixed to 0 and no
        # row: it must stay at 0.
        self.caps = [np.where(d.cols >= 0, built_upper[np.maximum(d.cols, 0)], 0.0)
                     for d in self.items]

    def __call__(self, lower: np.ndarray, upper: np.ndarray) -> PresolveResult:
        """Presolve for state boxes ``lower``, ``upper`` of shape ``(L, n)``."""
        L = lower.shape[0]
        holds = np.zeros((len(self.items), L), bool)
        forced = np.full((len(self.items), L), -1, np.int64)
        for r, d in enumerate(self.items):
            pos, neg = np.maximum(d.W, 0.0), np.minimum(d.W, 0.0)
            vmin = lower @ pos.T + upper @ neg.T - d.b          # (L, k)
            vmax = upper @ pos.T + lower @ neg.T - d.b
            holds[r] = (vmin >= 1e-9).any(axis=1)
            possible = vmax >= 0.0
            possible &= self.caps[r] > 0.0
            single = possible.sum(axis=1) == 1
            forced[r] = np.where(single & (d.cols[:, 0] >= 0), possible.argmax(axis=1), -1)
        return PresolveResult(self.parts, holds, forced)

    def undecided(self, length: int) -> PresolveResult:
        """The result that decides nothing (every presolved binary free)."""
        n = len(self.items)
        return PresolveResult(self.parts, np.zeros((n, length), bool),
                              np.full((n, length), -1, np.int64))

    def binary_bounds(self, result: PresolveResult, on: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Bounds of every presolved binary, and the instances whose binaries are all fixed.

        Args:
            result: from `__call__`.
            on: ``(n_parts, L)`` bool, live instances.

        Returns:
            ``(cols, lower, upper, fixed)``: the columns and their bounds (a forced live
            instance has its face at 1 and the others at 0; every other binary is [0, 1]),
            and ``(n_parts, L)`` bool of the instances now without a free binary.
        """
        lowers, uppers = [], []
        fixed = np.zeros_like(on)
        for r, d in enumerate(self.items):
            lo = np.zeros(d.cols.shape)
            hi = self.caps[r].copy()
            sel = on[d.part] & (result.forced[r] >= 0)
            rows = np.flatnonzero(sel)
            hi[rows] = 0.0
            lo[rows, result.forced[r, rows]] = 1.0
            hi[rows, result.forced[r, rows]] = 1.0
            fixed[d.part] = sel
            mask = d.cols >= 0
            lowers.append(lo[mask])
            uppers.append(hi[mask])
        if not self.items:
            return self.all_cols, np.zeros(0), np.zeros(0), fixed
        return self.all_cols, np.concatenate(lowers), np.concatenate(uppers), fixed
