"""The standard encoding of stlpy's ``GurobiMICPSolver`` (Belta et al. 2019), as a baseline.

Re-created from its published description so that benchmarks can time HiGHS on both encodings
of the same problem in one run:

* duplicated output columns ``y_t = C x_t + D u_t`` (equality rows);
* one continuous indicator ``z >= 0`` per sub-formula *and time* (no sharing: every time a
  temporal operator reads a child, the child is encoded again), ``z_root = 1``;
* conjunction (and always): ``z <= z_i`` for every child; disjunction (and eventually):
  ``z <= sum_i z_i``; until and release are expanded into their and/or definition;
* one binary per predicate *and time*, ``z = b``, and the big-M row
  ``a·y_t - b + (1 - z) M >= rho`` with the single constant ``M = 1000``;
* one robustness column rho (``rho >= rho_min``; maximised for the max-rho problem).

It does not use the negation normal form's polarity, tight M, or any bound information.
"""

from __future__ import annotations

import numpy as np

from planners.milp.encoding.base import Builder
from planners.milp.encoding.base import SignalMap
from planners.milp.encoding.base import Windows
from planners.milp.encoding.base import window_bounds
from planners.milp.encoding.strong import EncodingStats
from stljax.language.formula import Always
from stljax.language.formula import And
from stljax.language.formula import Eventually
from stljax.language.formula import FalseF
from stljax.language.formula import Formula
from stljax.language.formula import Or
from stljax.language.formula import Predicate
from stljax.language.formula import Release
from stljax.language.formula import TrueF
from stljax.language.formula import Until
from stljax.language.horizon import horizon


def _child_horizon(node: Formula) -> int:
    return max(horizon(child) for child in node.children)


class StandardEncoder:
    """Adds stlpy-style rows for an NNF formula (see module docstring).

    Args:
        builder: where columns and rows go.
        signal: the state/input columns; duplicated output columns are added here.
        rho_col: the robustness column (always present in this encoding).
        big_m: the constant M (stlpy's default 1000).
        truncate: cut windows at the horizon instead of raising.
    """

    def __init__(self, builder: Builder, signal: SignalMap, *, rho_col: int,
                 big_m: float = 1000.0, truncate: bool = False) -> None:
        self.b = builder
        self.rho_col = rho_col
        self.big_m = float(big_m)
        self.truncate = truncate
        self.T = signal.horizon
        self.stats = EncodingStats()
        # Duplicated outputs: y_t = C x_t + D u_t as free columns with equality rows.
        p = signal.C.shape[0]
        n_t = self.T + 1
        y = builder.add_cols(n_t * p, -np.inf, np.inf, kind="output").reshape(n_t, p)
        rows, cols, vals = [], [], []
        local = np.arange(n_t * p).reshape(n_t, p)
        rows.append(local.ravel())
        cols.append(y.ravel())
        vals.append(np.ones(n_t * p))
        for mat, src in ((signal.C, signal.state_cols), (signal.D, signal.input_cols)):
            r, c = np.nonzero(mat)
            if r.size == 0:
                continue
            steps = np.arange(min(n_t, src.shape[0]))
            rows.append((local[steps][:, r]).ravel())
            cols.append(src[steps][:, c].ravel())
            vals.append(np.tile(-mat[r, c], steps.size))
        builder.add_rows(np.concatenate(rows), np.concatenate(cols), np.concatenate(vals),
                         np.zeros(n_t * p), np.zeros(n_t * p))
        eye = np.eye(p)
        self.outputs = SignalMap(
            C=eye, D=np.zeros((p, 0)), state_cols=y, input_cols=np.zeros((n_t, 0), np.int64),
            state_lower=np.full((n_t, p), -np.inf), state_upper=np.full((n_t, p), np.inf),
            input_lower=np.zeros(0), input_upper=np.zeros(0),
        )

    def require(self, formula: Formula, times: np.ndarray) -> None:
        times = np.asarray(times, np.int64)
        z = self.b.add_cols(times.shape[0], 1.0, 1.0, kind="indicator")  # z_spec = 1
        self._enc(formula, times, z)

    def _sub(self, count: int) -> np.ndarray:
        return self.b.add_cols(count, 0.0, np.inf, kind="indicator")

    def _le(self, parent: np.ndarray, children: np.ndarray, inst: np.ndarray) -> None:
        """Rows ``z_parent[i] <= z_child`` for each child (``inst`` maps child -> parent)."""
        n = children.shape[0]
        self.b.add_rows(np.concatenate([np.arange(n), np.arange(n)]),
                        np.concatenate([parent[inst], children]),
                        np.concatenate([np.ones(n), -np.ones(n)]), np.full(n, -np.inf), 0.0)

    def _le_sum(self, parent: np.ndarray, children: np.ndarray, inst: np.ndarray) -> None:
        """Rows ``z_parent[i] <= sum of its children``."""
        k = parent.shape[0]
        self.b.add_rows(np.concatenate([np.arange(k), inst]),
                        np.concatenate([parent, children]),
                        np.concatenate([np.ones(k), -np.ones(children.shape[0])]),
                        np.full(k, -np.inf), 0.0)

    def _enc(self, node: Formula, times: np.ndarray, z: np.ndarray) -> None:
        k = times.shape[0]
        if k == 0 or isinstance(node, TrueF):
            return
        if isinstance(node, FalseF):
            self.b.fix_upper(z, 0.0)
        elif isinstance(node, Predicate):
            binary = self.b.binaries(k, kind="predicate")
            self.stats.add_binaries("predicate", k)
            self.b.add_rows(np.concatenate([np.arange(k), np.arange(k)]),
                            np.concatenate([z, binary]),
                            np.concatenate([np.ones(k), -np.ones(k)]), np.zeros(k), 0.0)
            inst, cols, vals = self.outputs.entries(node, times)
            M = self.big_m
            rows = np.concatenate([inst, np.arange(k), np.arange(k)])
            cols = np.concatenate([cols, np.full(k, self.rho_col), z])
            vals = np.concatenate([vals, -np.ones(k), np.full(k, -M)])
            self.b.add_rows(rows, cols, vals, np.full(k, node.bound - M), np.inf)
            self.stats.predicate_rows += k
        elif isinstance(node, And | Or):
            n_ops = len(node.operands)
            subs = self._sub(k * n_ops).reshape(k, n_ops)
            inst = np.repeat(np.arange(k), n_ops)
            if isinstance(node, And):
                self._le(z, subs.ravel(), inst)
            else:
                self._le_sum(z, subs.ravel(), inst)
            for j, op in enumerate(node.operands):
                self._enc(op, times, subs[:, j])
        elif isinstance(node, Always | Eventually):
            first, last = window_bounds(times, node.start, node.end, self.T,
                                        truncate=self.truncate,
                                        child_horizon=_child_horizon(node), what=str(node))
            w = Windows.build(first, last)
            subs = self._sub(w.times.shape[0])
            if isinstance(node, Always):
                self._le(z, subs, w.instance)
            else:
                self._le_sum(z, subs, w.instance)
                empty = np.flatnonzero(w.lengths == 0)
                if empty.size:
                    self.b.fix_upper(z[empty], 0.0)
            self._enc(node.child, w.times, subs)
        elif isinstance(node, Until | Release):
            self._until_release(node, times, z)
        else:
            raise TypeError(f"the encoder needs negation normal form; found {type(node).__name__}")

    def _until_release(self, node: Until | Release, times: np.ndarray, z: np.ndarray) -> None:
        # until:   OR_{t'} ( psi(t') AND AND_{t'' in [t, t']} phi(t'') )
        # release: AND_{t'} ( psi(t') OR OR_{t'' in [t, t']} phi(t'') )
        first, last = window_bounds(times, node.start, node.end, self.T,
                                    truncate=self.truncate,
                                        child_horizon=_child_horizon(node), what=str(node))
        w = Windows.build(first, last)
        outer = self._sub(w.times.shape[0])
        is_until = isinstance(node, Until)
        if is_until:
            self._le_sum(z, outer, w.instance)
            empty = np.flatnonzero(w.lengths == 0)
            if empty.size:
                self.b.fix_upper(z[empty], 0.0)
        else:
            self._le(z, outer, w.instance)
        n = w.times.shape[0]
        right = self._sub(n)
        inner = Windows.build(times[w.instance], w.times)  # t'' in [t, t'] for each t'
        left = self._sub(inner.times.shape[0])
        if is_until:
            self._le(outer, right, np.arange(n))
            self._le(outer, left, inner.instance)
        else:
            cols = np.concatenate([right, left])
            inst = np.concatenate([np.arange(n), inner.instance])
            self._le_sum(outer, cols, inst)
        self._enc(node.right, w.times, right)
        self._enc(node.left, inner.times, left)
