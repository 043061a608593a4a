"""STL formula -> sparse big-M rows: the planner's own encoding.

The formula is first put in negation normal form (`stljax.language.formula.nnf`). For NNF formulas,
robustness is a monotone min/max of the predicate values, so

    rho(phi, s, t) >= c   iff   s satisfies phi with every predicate mu replaced by mu - c >= 0.

Both problems therefore use the same encoding of *requirements*: "phi holds at time t with
margin c", where the margin c is the constant ``rho_min`` (min-input problem) or a single
continuous column rho (max-rho problem: maximise rho). Requirements carry an *activation*
(1 at the top, a binary or an affine sum of binaries below a choice), and:

* predicate ``a·y_t - b >= c``: one row ``a·y_t - b - c >= -M (1 - act)``, with the tight
  per-row ``M`` = the largest violation over the bounds of ``y_t``; no ``M`` when ``act = 1``;
  no row at all when the bounds already imply it; the binary is fixed to 0 when the bounds
  make the predicate impossible;
* conjunction and always: the children inherit the activation, no new column;
* disjunction and eventually: one binary per disjunct (per time of the window) with
  ``sum z = act``; a one-element choice needs no binary;
* until ``phi U[a,b] psi`` at t: one binary per witness time t' (``sum z = act``); psi at t' is
  activated by ``z_t'``; phi at t'' by the suffix sum ``sum_{t' >= t''} z_t'`` (continuous
  columns defined by a chain of equalities, so the rows stay sparse); the convention is the
  inclusive one (phi must hold on ``[t, t']``);
* release ``phi R[a,b] psi`` at t: one binary per release time k in ``[t, t+b]`` plus one for
  "never" (``sum = act``); phi at k is activated by ``p_k``; psi at t' by the suffix sum
  ``p_never + sum_{k > t'} p_k``;
* true: nothing; false: the activation must be 0.

Choices are kept small before any binary exists: ``F (a | b)`` and ``a | F b`` become one choice
over (operand, time); an option whose robustness the bounds put below the margin is dropped,
and an instance that one option satisfies for every signal within the bounds needs no row at
all (`SpecEncoder` ``prune``); an instance left with one option needs no binary. Root-level
eventually windows are recorded (`SpecEncoder.choices`) for the value cuts of
`planners.milp.model`. (Symmetry breaking, convex-hull rows and running sums over windows were
measured and removed: docs/choices.md.)

Every construct is vectorised over all the times at which a node is needed.
"""

from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field

import numpy as np

from planners.milp.encoding.base import Acts
from planners.milp.encoding.base import Builder
from planners.milp.encoding.base import SignalMap
from planners.milp.encoding.base import Windows
from planners.milp.encoding.base import window_bounds
from planners.milp.encoding.bounds import robustness_trace_from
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


@dataclass
class EncodingStats:
    """What the encoder produced, for reports and benchmarks."""

    binaries: dict[str, int] = field(default_factory=dict)
    predicate_rows: int = 0
    unconditional_rows: int = 0
    redundant_rows: int = 0
    fixed_binaries: int = 0
    largest_m: float = 0.0
    pruned_choices: int = 0
    unsatisfiable: list[Formula] = field(default_factory=list)

    def add_binaries(self, kind: str, count: int) -> None:
        self.binaries[kind] = self.binaries.get(kind, 0) + int(count)


@dataclass(frozen=True)
class Choice:
    """A root-level disjunctive choice (an eventually or a disjunction of eventualities).

    Attributes:
        node: the formula node.
        cols: ``(c,)`` its binaries; exactly one per instance is 1.
        instance: ``(c,)`` the evaluation-time instance each binary belongs to.
        times: ``(k,)`` the signal indices at which the node is required, one per instance
            (``[0]`` for the specification, others for a requirement such as a lazy
            instance): the value cuts are computed at these times.
    """

    node: Formula
    cols: np.ndarray
    instance: np.ndarray
    times: np.ndarray


class SpecEncoder:
    """Adds the rows of an NNF formula to a `Builder`.

    Args:
        builder: where columns and rows go.
        signal: columns and bounds of the signal samples.
        margin: constant margin ``c`` on every predicate (``rho_min``; 0 with ``rho_col``).
        rho_col: column of the robustness variable (max-rho problem), or None.
        rho_lower, rho_upper: bounds of that column (used for tight big-M).
        big_m: ``"tight"`` for per-row M from the bounds, or a constant (the paper's 1e3).
        truncate: cut windows at the horizon instead of raising when they reach past it.
        prune: drop choice instances that the bounds already satisfy (an option's robustness
            lower bound clears the margin) and options they rule out (upper bound below it),
            before creating any binary.
    """

    def __init__(
        self, builder: Builder, signal: SignalMap, *, margin: float = 0.0,
        rho_col: int | None = None, rho_lower: float = -np.inf, rho_upper: float = np.inf,
        big_m: str | float = "tight", truncate: bool = False, prune: bool = True,
    ) -> None:
        self.b = builder
        self.signal = signal
        self.margin = float(margin)
        self.rho_col = rho_col
        self.rho_lower = float(rho_lower)
        self.rho_upper = float(rho_upper)
        if big_m != "tight" and not (isinstance(big_m, int | float) and big_m > 0):
            raise ValueError(f"big_m must be 'tight' or a positive number, got {big_m!r}")
        self.big_m = big_m
        self.truncate = truncate
        self.prune = prune
        self._intervals: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.T = signal.horizon
        self.stats = EncodingStats()
        self._horizons: dict[int, int] = {}
        self.choices: list[Choice] = []

    # -- entry point ----------------------------------------------------------------------

    def require(self, formula: Formula, times: np.ndarray,
                activation: np.ndarray | None = None) -> None:
        """Require ``formula`` (NNF) to hold with the margin at each of ``times``.

        Args:
            formula: in negation normal form.
            times: ``(k,)`` signal indices.
            activation: ``(k,)`` columns (binary or fixed 0/1) that switch each instance on:
                the rows of instance ``i`` are enforced only when column ``activation[i]`` is
                1 (the receding-horizon MPC's per-step switches). None: always enforced, and
                root-level conjunctions and choices get the top-level treatment.
        """
        times = np.asarray(times, np.int64)
        if activation is None:
            self._req(formula, times, Acts.ones(times.shape[0]), top=True)
            return
        activation = np.asarray(activation, np.int64)
        if activation.shape != times.shape:
            raise ValueError(f"activation must have one column per time, shape {times.shape}, "
                             f"got {activation.shape}")
        self._req(formula, times, Acts.columns(activation))

    # -- dispatch -------------------------------------------------------------------------

    def _req(self, node: Formula, times: np.ndarray, acts: Acts, top: bool = False) -> None:
        live = ~acts.always_off()
        if not live.all():
            keep = np.flatnonzero(live)
            times, acts = times[keep], acts.take(keep)
        if times.shape[0] == 0 or isinstance(node, TrueF):
            return
        if isinstance(node, Predicate):
            self._predicate(node, times, acts)
        elif isinstance(node, FalseF):
            self._false(node, acts)
        elif isinstance(node, And):
            for op in node.operands:
                self._req(op, times, acts, top)
        elif isinstance(node, Or):
            self._or(node, times, acts, top)
        elif isinstance(node, Always):
            first, last = self._window(node, times)
            w = Windows.build(first, last)
            self._req(node.child, w.times, acts.take(w.instance))
        elif isinstance(node, Eventually):
            self._eventually(node, times, acts, top)
        elif isinstance(node, Until):
            self._until(node, times, acts)
        elif isinstance(node, Release):
            self._release(node, times, acts)
        else:
            raise TypeError(
                f"the encoder needs negation normal form; found {type(node).__name__}"
            )

    def _window(self, node, times):
        return window_bounds(times, node.start, node.end, self.T, truncate=self.truncate,
                             child_horizon=self._child_horizon(node), what=str(node))

    def _child_horizon(self, node: Formula) -> int:
        key = id(node)
        if key not in self._horizons:
            self._horizons[key] = max(horizon(child) for child in node.children)
        return self._horizons[key]

    # -- leaves ---------------------------------------------------------------------------

    def _false(self, node: Formula, acts: Acts) -> None:
        on = acts.always_on()
        if on.any():
            self.stats.unsatisfiable.append(node)
            # An empty row 0 >= 1: the solver reports infeasibility; the caller diagnoses it.
            self.b.add_rows(np.zeros(0), np.zeros(0), np.zeros(0), np.ones(1), np.inf)
        cond = np.flatnonzero(~on)
        if cond.size:
            self._act_at_most_zero(acts.take(cond))

    def _act_at_most_zero(self, acts: Acts) -> None:
        """Rows ``act_i <= 0`` (single binaries are fixed instead)."""
        single = acts.single_column()
        if single.any():
            cols = acts.col[acts.ptr[:-1][single]]
            self.b.fix_upper(cols, 0.0)
            self.stats.fixed_binaries += int(single.sum())
        rest = np.flatnonzero(~single)
        if rest.size:
            sub = acts.take(rest)
            self.b.add_rows(sub.instance, sub.col, sub.coef, np.full(rest.size, -np.inf),
                            -sub.const)

    def _predicate(self, pred: Predicate, times: np.ndarray, acts: Acts) -> None:
        lo, hi = self.signal.value_range(pred, times)  # range of a·y_t - b
        has_rho = self.rho_col is not None
        slack_min = lo - self.margin - (self.rho_upper if has_rho else 0.0)
        slack_max = hi - self.margin - (self.rho_lower if has_rho else 0.0)
        on = acts.always_on()
        redundant = slack_min >= 0.0
        impossible = (slack_max < 0.0) & ~on
        fixable = impossible & acts.single_column()
        if fixable.any():
            self.b.fix_upper(acts.col[acts.ptr[:-1][fixable]], 0.0)
            self.stats.fixed_binaries += int(fixable.sum())
        keep = np.flatnonzero(~redundant & ~fixable)
        self.stats.redundant_rows += int(redundant.sum())
        if keep.size == 0:
            return
        times, acts, on = times[keep], acts.take(keep), on[keep]
        slack_min = slack_min[keep]
        k = keep.size
        if self.big_m == "tight":
            big_m = -slack_min
            if not np.isfinite(big_m[~on]).all():
                raise ValueError(
                    f"tight big-M needs finite bounds on every state and input that {pred} "
                    "reads under a disjunction; give state/input bounds or pass big_m=1e3"
                )
        else:
            big_m = np.full(k, float(self.big_m))
        big_m = np.where(on, 0.0, big_m)
        if (~on).any():
            self.stats.largest_m = max(self.stats.largest_m, float(big_m[~on].max()))
        inst, cols, vals = self.signal.entries(pred, times)
        parts_i, parts_c, parts_v = [inst], [cols], [vals]
        if has_rho:
            parts_i.append(np.arange(k))
            parts_c.append(np.full(k, self.rho_col))
            parts_v.append(np.full(k, -1.0))
        act_inst = acts.instance
        parts_i.append(act_inst)
        parts_c.append(acts.col)
        parts_v.append(-big_m[act_inst] * acts.coef)
        lower = pred.bound + self.margin - big_m * (1.0 - acts.const)
        lower = np.where(on, pred.bound + self.margin, lower)
        self.b.add_rows(np.concatenate(parts_i), np.concatenate(parts_c),
                        np.concatenate(parts_v), lower, np.inf)
        self.stats.predicate_rows += k
        self.stats.unconditional_rows += int(on.sum())

    # -- choices --------------------------------------------------------------------------

    def _choice_rows(self, count_per_instance: np.ndarray, cols: np.ndarray, acts: Acts,
                     extra: np.ndarray | None = None) -> None:
        """Rows ``sum_j z_ij (+ extra_i) - act_i = 0`` for every instance."""
        k = acts.size
        inst = np.repeat(np.arange(k), count_per_instance)
        parts_i, parts_c, parts_v = [inst], [cols], [np.ones(cols.shape[0])]
        if extra is not None:
            parts_i.append(np.arange(k))
            parts_c.append(extra)
            parts_v.append(np.ones(k))
        parts_i.append(acts.instance)
        parts_c.append(acts.col)
        parts_v.append(-acts.coef)
        self.b.add_rows(np.concatenate(parts_i), np.concatenate(parts_c),
                        np.concatenate(parts_v), acts.const, acts.const)

    def _or(self, node: Or, times: np.ndarray, acts: Acts, top: bool) -> None:
        k = times.shape[0]
        everyone = np.arange(k)
        options: list[tuple[Formula, np.ndarray, np.ndarray]] = []
        for op in node.operands:
            if isinstance(op, Eventually):  # flatten: one choice over (operand, time)
                first, last = self._window(op, times)
                w = Windows.build(first, last)
                options.extend(self._child_options(op.child, w))
            else:
                options.append((op, times, everyone))
        temporal = any(isinstance(op, Eventually) for op in node.operands)
        self._choice(node, options, acts, kind="or", top=top and temporal, node_times=times)

    def _eventually(self, node: Eventually, times: np.ndarray, acts: Acts, top: bool) -> None:
        first, last = self._window(node, times)
        w = Windows.build(first, last)
        self._choice(node, self._child_options(node.child, w), acts, kind="eventually",
                     top=top, node_times=times)

    @staticmethod
    def _child_options(child: Formula, w: Windows):
        """Options of ``F child`` over windows ``w``; ``F (a | b)`` gives ``F a`` and ``F b``."""
        ops = child.operands if isinstance(child, Or) else (child,)
        return [(op, w.times, w.instance) for op in ops]

    def _choice(self, node: Formula, options, acts: Acts, *, kind: str, top: bool,
                node_times: np.ndarray) -> None:
        """Exactly one option holds when active: one binary per option, ``sum z = act``.

        Args:
            options: ``(formula, times, instance)`` triples; each flat element is one option
                (``formula`` at ``times[j]``) of instance ``instance[j]``.
            top: record the choice for root-level cuts (`SpecEncoder.choices`).
            node_times: ``(k,)`` the times at which ``node`` is required (instance ``i`` at
                ``node_times[i]``).
        """
        k = acts.size
        keep = [np.ones(o[1].shape[0], bool) for o in options]
        satisfied = np.zeros(k, bool)
        if self.prune:  # options the bounds decide: always true, or never true
            has_rho = self.rho_col is not None
            sure = self.margin + (self.rho_upper if has_rho else 0.0)
            never = self.margin + (self.rho_lower if has_rho else 0.0)
            for j, (formula, times, owner) in enumerate(options):
                lo, hi = self._interval(formula)
                satisfied[owner[lo[times] >= sure]] = True
                keep[j] = hi[times] >= never
            self.stats.pruned_choices += int(satisfied.sum())
        for j, (_, _, owner) in enumerate(options):
            keep[j] &= ~satisfied[owner]
        inst = np.concatenate([o[2][m] for o, m in zip(options, keep, strict=True)]).astype(
            np.int64)
        counts = np.bincount(inst, minlength=k)
        empty = np.flatnonzero((counts == 0) & ~satisfied)
        if empty.size:
            self._false(node, acts.take(empty))
        multi = counts >= 2
        n_bin = int(counts[multi].sum())
        z_all = self.b.binaries(n_bin, kind=kind) if n_bin else np.zeros(0, np.int64)
        if n_bin:
            self.stats.add_binaries(kind, n_bin)
        owners, cols = [], []
        offset = 0
        for j, (formula, times, owner) in enumerate(options):
            m = keep[j]
            one = m & ~multi[owner]
            if one.any():  # the only option left of its instance: no binary
                self._req(formula, times[one], acts.take(owner[one]))
            many = m & multi[owner]
            if not many.any():
                continue
            z = z_all[offset:offset + int(many.sum())]
            offset += z.shape[0]
            owners.append(owner[many])
            cols.append(z)
            self._req(formula, times[many], Acts.columns(z))
        if not n_bin:
            return
        owners_flat = np.concatenate(owners)
        cols_flat = np.concatenate(cols)
        order = np.argsort(owners_flat, kind="stable")
        rows_of = np.flatnonzero(multi)
        self._choice_rows(counts[rows_of], cols_flat[order], acts.take(rows_of))
        if top:
            self.choices.append(Choice(node=node, cols=cols_flat, instance=owners_flat,
                                       times=np.asarray(node_times, np.int64)))

    def _interval(self, formula: Formula) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds ``(T+1,)`` of the formula's robustness over the bounds."""
        key = id(formula)
        if key not in self._intervals:
            times = np.arange(self.T + 1)
            lo = robustness_trace_from(formula, lambda p: self.signal.value_range(p, times)[0],
                                       self.T, truncate=self.truncate)
            hi = robustness_trace_from(formula, lambda p: self.signal.value_range(p, times)[1],
                                       self.T, truncate=self.truncate)
            self._intervals[key] = (lo, hi)
        return self._intervals[key]

    def _suffix_sums(self, w: Windows, z: np.ndarray, base: np.ndarray | None,
                     kind: str) -> np.ndarray:
        """Continuous ``s_e = z_e + s_{e+1}`` along each window (``s_last = z_last + base``).

        Returns the ``(total,)`` columns s, one per flat element of ``w``.
        """
        s = self.b.add_cols(z.shape[0], 0.0, 1.0, kind=kind)
        nxt = np.arange(z.shape[0]) + 1
        last = w.is_last
        n = z.shape[0]
        rows = [np.arange(n), np.arange(n)]
        cols = [s, z]
        vals = [np.ones(n), -np.ones(n)]
        inner = np.flatnonzero(~last)
        rows.append(inner)
        cols.append(s[nxt[inner]])
        vals.append(-np.ones(inner.size))
        if base is not None:
            tail = np.flatnonzero(last)
            rows.append(tail)
            cols.append(base[w.instance[tail]])
            vals.append(-np.ones(tail.size))
        self.b.add_rows(np.concatenate(rows), np.concatenate(cols), np.concatenate(vals),
                        np.zeros(n), np.zeros(n))
        return s

    def _until(self, node: Until, times: np.ndarray, acts: Acts) -> None:
        first, last = self._window(node, times)
        empty = first > last
        if empty.any():
            self._false(node, acts.take(np.flatnonzero(empty)))
        ok = np.flatnonzero(~empty)
        if ok.size == 0:
            return
        times, first, last, acts = times[ok], first[ok], last[ok], acts.take(ok)
        w = Windows.build(first, last)
        # phi on [t, t+a] (before or at the first witness time): activated by act itself.
        pre = Windows.build(times, first)
        self._req(node.left, pre.times, acts.take(pre.instance))
        if (w.lengths == 1).all():  # a single witness time: no binary
            self._req(node.right, first, acts)
            return
        z = self.b.binaries(w.times.shape[0], kind="until")
        self.stats.add_binaries("until", z.size)
        self._choice_rows(w.lengths, z, acts)
        self._req(node.right, w.times, Acts.columns(z))
        # phi at t'' in (t+a, t'] for the chosen witness t': suffix sums of z.
        s = self._suffix_sums(w, z, None, kind="until-suffix")
        later = np.flatnonzero(w.offset > 0)
        self._req(node.left, w.times[later], Acts.columns(s[later]))

    def _release(self, node: Release, times: np.ndarray, acts: Acts) -> None:
        first, last = self._window(node, times)
        ok = np.flatnonzero(first <= last)  # an empty window holds trivially
        if ok.size == 0:
            return
        times, first, last, acts = times[ok], first[ok], last[ok], acts.take(ok)
        k = times.shape[0]
        rel = Windows.build(times, last)  # release times k in [t, t+b]
        p = self.b.binaries(rel.times.shape[0], kind="release")
        never = self.b.binaries(k, kind="release")
        self.stats.add_binaries("release", p.size + k)
        self._choice_rows(rel.lengths, p, acts, extra=never)
        self._req(node.left, rel.times, Acts.columns(p))
        # psi at t' in [t+a, t+b] unless released at some k <= t':
        # activation = p_never + sum_{k > t'} p_k.
        shifted = np.concatenate([p[1:], [0]])  # p_{k+1} along each window (last: none)
        s = self.b.add_cols(rel.times.shape[0], 0.0, 1.0, kind="release-suffix")
        n = s.shape[0]
        lastmask = rel.is_last
        inner = np.flatnonzero(~lastmask)
        tail = np.flatnonzero(lastmask)
        rows = [np.arange(n), inner, inner, tail]
        cols = [s, s[inner + 1], shifted[inner], never[rel.instance[tail]]]
        vals = [np.ones(n), -np.ones(inner.size), -np.ones(inner.size), -np.ones(tail.size)]
        self.b.add_rows(np.concatenate(rows), np.concatenate(cols), np.concatenate(vals),
                        np.zeros(n), np.zeros(n))
        in_window = np.flatnonzero(rel.times >= first[rel.instance])
        self._req(node.right, rel.times[in_window], Acts.columns(s[in_window]))
