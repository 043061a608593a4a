"""The receding-horizon MILP: one model over a sliding window, built once, re-bounded per step.

At step ``t`` the window holds the ``L = h + H + 1`` samples of absolute times
``t - h .. t + H`` (local index ``i`` is absolute time ``t - h + i``): the ``h`` known past
states and the current one (fixed by column bounds) and ``H`` predicted ones. The model is

    variables  x_0..x_{L-1}, u_0..u_{L-2}, a_i >= |u_i|, one activation column per
               (invariant, local time), one binary per (goal, local time), one "goal on"
               column per goal, terminal slacks, and the binaries of the encoded bodies
    rows       x_{i+1} = A x_i + B u_i            for i = h .. L-2 (the future)
               body_p holds at local i with margin rho_min, switched by activation a_{p,i}
                   (`planners.milp.encoding.strong` under an activation column: big-M (1 - a) rows)
               goal_g holds at local i when w_{g,i} = 1;  sum_i w_{g,i} = on_g
               terminal: y_{L-1} - c = s+ - s-,  y_{L-1} - y_{L-2} = d+ - d-   (soft)
    objective  sum_{i >= h} |u_i|  +  w_term (s+ + s-)  +  w_damp (d+ + d-)

Every step changes only column bounds (fixed states, past inputs, activations in {0, 1}, goal
binaries allowed or not, goal switches) and the terminal rows' right-hand sides, then solves
again with HiGHS (`planners.milp.model.MilpModel`). The activation columns are continuous and
always fixed, so HiGHS's presolve removes them; a part switched off leaves only rows that the
big-M relaxes and binaries forced to 0.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from planners.milp.encoding.base import Builder
from planners.milp.encoding.base import SignalMap
from planners.milp.encoding.strong import SpecEncoder
from planners.milp.model import BuildInfo
from planners.milp.model import Layout
from planners.milp.model import MilpModel
from planners.mpc.spec import MpcSpec


@dataclass(frozen=True)
class WindowLayout:
    """Where the window's quantities live among the model's columns and rows.

    Attributes:
        history: h, past samples kept; horizon: H, predicted samples; length: L = h + H + 1.
        state_cols: ``(L, n)``; input_cols: ``(L-1, m)`` (``(L, m)`` when the signal reads
            inputs); abs_cols: same shape as input_cols.
        act_cols: per invariant, ``(L,)`` activation column of each local time (-1 where the
            body does not fit in the window).
        goal_cols: per goal, ``(L,)`` window binary of each local time (-1 where it does not fit).
        goal_on_cols: ``(n_goals,)`` the "goal is live" columns.
        terminal_rows: ``(p,)`` rows ``y_{L-1}[c] - s+ + s- = target_c``, one per channel c in
            ``terminal_channels``; damping_rows: ``(p,)`` rows ``y_{L-1} - y_{L-2} = d+ - d-``.
        terminal_channels: the signal channels the terminal rows read.
        integer_cols: ``(k,)`` the model's binaries; integer_kind: ``(k,)`` 0 when a binary
            belongs to an invariant instance, 1 to a goal instance; integer_key: ``(k,)``
            ``index * L + local time`` of that instance.
    """

    history: int
    horizon: int
    length: int
    state_cols: np.ndarray
    input_cols: np.ndarray
    abs_cols: np.ndarray
    act_cols: tuple[np.ndarray, ...]
    goal_cols: tuple[np.ndarray, ...]
    goal_on_cols: np.ndarray
    terminal_rows: np.ndarray
    damping_rows: np.ndarray
    terminal_channels: tuple[int, ...]
    integer_cols: np.ndarray
    integer_kind: np.ndarray
    integer_key: np.ndarray


@dataclass(frozen=True)
class StepBounds:
    """Everything that changes between two solves of the window model.

    Attributes:
        fixed_states: ``(h+1, n)`` states of local times 0..h (the last is the current one).
        past_inputs: ``(h, m)`` inputs applied at local times 0..h-1.
        activations: ``(n_invariants, L)`` 0/1 (ignored where the body does not fit).
        goal_allowed: ``(n_goals, L)`` bool: local times where the goal may be met.
        goal_on: ``(n_goals,)`` bool: goals whose rows are live.
        terminal_target: ``(p,)`` target of the terminal rows (NaN: that channel's rows off),
            or None (terminal rows off).
        damping: ``(p,)`` bool, channels whose damping row is on (None: all with a target).
        predicted_lower, predicted_upper: ``(H, n)`` bounds of the predicted states (local
            times h+1..L-1), e.g. the states reachable from the current one; None: the box.
        extra: ``(cols, lower, upper)`` further column bounds (presolved binaries), or None.
    """

    fixed_states: np.ndarray
    past_inputs: np.ndarray
    activations: np.ndarray
    goal_allowed: np.ndarray
    goal_on: np.ndarray
    terminal_target: np.ndarray | None
    damping: np.ndarray | None = None
    predicted_lower: np.ndarray | None = None
    predicted_upper: np.ndarray | None = None
    extra: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None


class WindowModel:
    """The MPC's MILP (see the module docstring) and the per-step bound changes.

    Attributes:
        milp: the underlying `MilpModel` (the solver's model kept between solves).
        layout: the `WindowLayout`.
        build_time: seconds spent building and passing the model to the solver.
    """

    def __init__(self, milp: MilpModel, layout: WindowLayout, build_time: float) -> None:
        self.milp = milp
        self.layout = layout
        self.build_time = build_time
        L, h = layout.length, layout.history
        act = np.asarray(layout.act_cols, np.int64).reshape(-1)
        goal = np.asarray(layout.goal_cols, np.int64).reshape(-1)
        self._act_pos = np.flatnonzero(act >= 0)
        self._goal_pos = np.flatnonzero(goal >= 0)
        self._cols_fixed = np.concatenate([
            layout.state_cols[: h + 1].ravel(), layout.input_cols[:h].ravel()]).astype(np.int32)
        self._cols_pred = layout.state_cols[h + 1: L].ravel().astype(np.int32)
        self._cols_rare = np.concatenate([act[self._act_pos], goal[self._goal_pos],
                                          layout.goal_on_cols]).astype(np.int32)
        self._rare: tuple | None = None        # the switches HiGHS has (as bytes)
        self._rows_sent: tuple | None = None   # the terminal target and damping it has
        self._terminal_rows = np.concatenate([layout.terminal_rows, layout.damping_rows])
        # The encoder fixes to 0 the switch of an instance it found impossible over the box
        # (and then adds no row for it): per-step bounds never exceed the built upper bounds.
        self._integrality: np.ndarray | None = None  # the flags HiGHS has now, if known
        self.built_upper = milp.arrays.col_upper.copy()
        self._act_cap = self.built_upper[act[self._act_pos]]
        self._goal_cap = self.built_upper[goal[self._goal_pos]]
        impossible = np.zeros(act.size, bool)
        impossible[self._act_pos] = self._act_cap <= 0.0
        self.impossible = impossible.reshape(len(layout.act_cols), L) if layout.act_cols else (
            np.zeros((0, L), bool))

    @property
    def size(self):
        return self.milp.size

    def set_integrality(self, parts_on: np.ndarray, goals_on: np.ndarray) -> int:
        """Keep integral only the binaries of live instances; returns how many are live.

        A switched-off instance (activation 0, or a goal time that is not allowed) forces all
        its binaries to 0 through its choice rows, so relaxing their integrality is exact; a
        step whose live instances have no binary is solved as an LP.

        Args:
            parts_on: ``(n_invariants, L)`` bool, instances whose activation is 1.
            goals_on: ``(n_goals, L)`` bool, goal instances that may be chosen.
        """
        lay = self.layout
        if lay.integer_cols.size == 0:
            return 0
        if (self._integrality is not None and not self._integrality.any()
                and not np.any(parts_on) and not np.any(goals_on)):
            return 0  # still an LP
        flags = np.zeros(lay.integer_cols.size, bool)
        inv = lay.integer_kind == 0
        if inv.any():
            flags[inv] = np.asarray(parts_on, bool).reshape(-1)[lay.integer_key[inv]]
        goal = ~inv
        if goal.any():
            flags[goal] = np.asarray(goals_on, bool).reshape(-1)[lay.integer_key[goal]]
        live = int(flags.sum())
        if self._integrality is not None and np.array_equal(flags, self._integrality):
            return live
        self.milp.solver.set_integrality(lay.integer_cols.astype(np.int32, copy=False), flags)
        # A MIP solve's polish sets every binary integral again when it ends.
        self._integrality = None if live else flags
        return live

    def apply(self, bounds: StepBounds) -> None:
        """Set the column bounds and right-hand sides of one step (no solve).

        Switches (activations, goal binaries, goal switches) and the terminal rows change
        rarely; they are sent to HiGHS only when they differ from what it has.
        """
        lay = self.layout
        fixed = np.concatenate([np.asarray(bounds.fixed_states, float).ravel(),
                                np.asarray(bounds.past_inputs, float).ravel()])
        cols, lo, hi = [self._cols_fixed], [fixed], [fixed]
        if bounds.predicted_lower is not None:
            cols.append(self._cols_pred)
            lo.append(np.asarray(bounds.predicted_lower, float).ravel())
            hi.append(np.asarray(bounds.predicted_upper, float).ravel())
        key = (np.asarray(bounds.activations, bool).tobytes(),
               np.asarray(bounds.goal_allowed, bool).tobytes(),
               np.asarray(bounds.goal_on, bool).tobytes())
        if key != self._rare:
            act = np.minimum(np.asarray(bounds.activations, float).reshape(-1)[self._act_pos],
                             self._act_cap) if self._act_pos.size else np.zeros(0)
            allowed = np.minimum(np.asarray(bounds.goal_allowed, float).reshape(-1)[
                self._goal_pos], self._goal_cap) if self._goal_pos.size else np.zeros(0)
            on = np.asarray(bounds.goal_on, float).reshape(-1)
            cols.append(self._cols_rare)
            lo.append(np.concatenate([act, np.zeros(allowed.size), on]))
            hi.append(np.concatenate([act, allowed, on]))
            self._rare = key
        if bounds.extra is not None:
            cols.append(bounds.extra[0])
            lo.append(np.asarray(bounds.extra[1], float))
            hi.append(np.asarray(bounds.extra[2], float))
        self._set_col_bounds(np.concatenate(cols), np.concatenate(lo), np.concatenate(hi))
        rows = self._terminal_rows
        if not rows.size:
            return
        target = None if bounds.terminal_target is None else np.asarray(
            bounds.terminal_target, float)
        damping = None if bounds.damping is None else np.asarray(bounds.damping, bool)
        key = (None if target is None else target.tobytes(),
               None if damping is None else damping.tobytes())
        if key == self._rows_sent:
            return
        if target is None:
            lo = np.full(rows.size, -np.inf)
            hi = np.full(rows.size, np.inf)
        else:
            off = np.isnan(target)
            damp_off = off if damping is None else off | ~damping
            value = np.concatenate([np.where(off, 0.0, target),
                                    np.zeros(lay.damping_rows.size)])
            off = np.concatenate([off, damp_off])
            lo = np.where(off, -np.inf, value)
            hi = np.where(off, np.inf, value)
        self.milp.change_row_bounds(rows, lo, hi)
        self._rows_sent = key

    def _set_col_bounds(self, cols: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> None:
        """`MilpModel.change_col_bounds` without its per-call validation (the values here are
        built consistent); the model's copies of the bounds are kept in step with HiGHS."""
        milp = self.milp
        cols = cols.astype(np.int32, copy=False)
        milp.solver.set_col_bounds(cols, lower, upper)
        milp.col_lower[cols] = lower
        milp.col_upper[cols] = upper


class ReachableBounds:
    """Boxes holding every state reachable ``k = 1..H`` steps after a known state.

    ``x_k = A^k x_0 + sum_j A^(k-1-j) B u_j`` with ``u_j`` in the input box, so
    ``x_k`` lies in ``A^k x_0 + d_k +- r_k`` with ``d_k`` and ``r_k`` the centre and radius of
    the input terms (computed once), intersected with the state box. Fixing the predicted
    states' column bounds to these boxes cuts no trajectory, and lets HiGHS's presolve fix the
    binaries of faces that cannot be reached in time.
    """

    def __init__(self, A: np.ndarray, B: np.ndarray, input_lower: np.ndarray,
                 input_upper: np.ndarray, state_lower: np.ndarray, state_upper: np.ndarray,
                 horizon: int) -> None:
        n = A.shape[0]
        centre = 0.5 * (np.asarray(input_upper, float) + np.asarray(input_lower, float))
        radius = 0.5 * (np.asarray(input_upper, float) - np.asarray(input_lower, float))
        powers = np.empty((horizon + 1, n, n))
        powers[0] = np.eye(n)
        for k in range(horizon):
            powers[k + 1] = A @ powers[k]
        drift = np.zeros((horizon, n))
        spread = np.zeros((horizon, n))
        acc_d, acc_r = np.zeros(n), np.zeros(n)
        for k in range(horizon):  # x_{k+1} terms: A^k B u_0 + ... + B u_k
            gain = powers[k] @ B
            acc_d = acc_d + gain @ centre
            acc_r = acc_r + np.abs(gain) @ radius
            drift[k], spread[k] = acc_d, acc_r
        self.powers = powers[1:]
        self.drift = drift
        self.spread = spread + 1e-9
        self.lower = np.asarray(state_lower, float)
        self.upper = np.asarray(state_upper, float)

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(H, n)`` lower and upper bounds of the states 1..H steps after ``x``."""
        centre = self.powers @ np.asarray(x, float) + self.drift
        lo = np.maximum(centre - self.spread, self.lower)
        hi = np.minimum(centre + self.spread, self.upper)
        return lo, np.maximum(hi, lo)


def build_window_model(
    system, spec: MpcSpec, *, history: int, horizon: int, state_lower: np.ndarray,
    state_upper: np.ndarray, input_lower: np.ndarray, input_upper: np.ndarray,
    rho_min: float, big_m: str | float = "tight", terminal_channels: tuple[int, ...] = (),
    terminal_weight: float = 10.0, damping_weight: float = 10.0, verbose: bool = False,
    solver: str = "highs",
) -> WindowModel:
    """Build the window MILP once (see the module docstring).

    Args:
        system: the `LinearSystem` used for prediction.
        spec: the split specification (`planners.mpc.spec.split_spec`).
        history: h; horizon: H (steps).
        state_lower, state_upper: ``(n,)`` state box (finite where a predicate reads it under
            an activation: the big-M values come from it).
        input_lower, input_upper: ``(m,)`` input box.
        rho_min: margin of every predicate.
        big_m: ``"tight"`` (per row, from the box) or a constant such as the paper's 1e3.
        terminal_channels: signal channels of the terminal rows (empty: none).
        terminal_weight: cost per unit of ``|y_{L-1} - target|`` on those channels.
        damping_weight: cost per unit of ``|y_{L-1} - y_{L-2}|`` on those channels.
        verbose: the solver's console output.
        solver: the back end (`planners.milp.solvers`), kept for the whole run.
    """
    start = time.perf_counter()
    A, B, C, D = (np.asarray(getattr(system, k), float) for k in "ABCD")
    n, m = B.shape
    h, H = int(history), int(horizon)
    L = h + H + 1
    x_lo = np.broadcast_to(np.asarray(state_lower, float), (n,))
    x_hi = np.broadcast_to(np.asarray(state_upper, float), (n,))
    u_lo = np.broadcast_to(np.asarray(input_lower, float), (m,))
    u_hi = np.broadcast_to(np.asarray(input_upper, float), (m,))
    n_u = L if np.any(D != 0.0) else L - 1

    b = Builder()
    s_lo, s_hi = np.tile(x_lo, (L, 1)), np.tile(x_hi, (L, 1))
    xs = b.add_cols(L * n, s_lo.ravel(), s_hi.ravel(), kind="state").reshape(L, n)
    us = b.add_cols(n_u * m, np.tile(u_lo, n_u), np.tile(u_hi, n_u), kind="input").reshape(
        n_u, m)
    _dynamics(b, A, B, xs, us, np.arange(h, L - 1))
    # a_i >= |u_i| for every input; only the free ones (i >= h) cost.
    cost = np.zeros((n_u, m))
    cost[h:] = 1.0
    abs_cols = b.add_cols(n_u * m, 0.0, np.inf, cost=cost.ravel(), kind="abs-input").reshape(
        n_u, m)
    cnt = n_u * m
    local = np.arange(cnt)
    b.add_rows(np.concatenate([local, local, cnt + local, cnt + local]),
               np.concatenate([abs_cols.ravel(), us.ravel(), abs_cols.ravel(), us.ravel()]),
               np.concatenate([np.ones(cnt), -np.ones(cnt), np.ones(cnt), np.ones(cnt)]),
               np.zeros(2 * cnt), np.inf)

    signal = SignalMap(C=C, D=D, state_cols=xs, input_cols=us, state_lower=s_lo,
                       state_upper=s_hi, input_lower=u_lo, input_upper=u_hi)
    encoder = SpecEncoder(b, signal, margin=rho_min, big_m=big_m)
    # Each (part, local time) is encoded on its own so that the binaries it creates are known:
    # the MPC relaxes the integrality of the binaries of every switched-off instance.
    owner: list[tuple[int, int, int, int]] = []  # (column range start, end, kind, index*L+i)
    act_cols = []
    for p, part in enumerate(spec.invariants):
        times = np.arange(L - part.depth)
        act = b.add_cols(times.size, 0.0, 1.0, kind="activation")
        for i in times:
            c0 = b.n_cols
            _require(encoder, part.body, times[i:i + 1], act[i:i + 1], part.text)
            owner.append((c0, b.n_cols, 0, p * L + int(i)))
        full = np.full(L, -1, np.int64)
        full[times] = act
        act_cols.append(full)
    goal_cols, on_cols = [], []
    for g, goal in enumerate(spec.goals):
        times = np.arange(L - goal.depth)
        w = b.binaries(times.size, kind="goal-window")
        for i in times:
            c0 = b.n_cols
            _require(encoder, goal.body, times[i:i + 1], w[i:i + 1], goal.text)
            owner.append((c0, b.n_cols, 1, g * L + int(i)))
            owner.append((int(w[i]), int(w[i]) + 1, 1, g * L + int(i)))
        on = b.add_cols(1, 0.0, 1.0, kind="goal-on")
        b.add_rows(np.zeros(times.size + 1, np.int64), np.concatenate([w, on]),
                   np.concatenate([np.ones(times.size), [-1.0]]), np.zeros(1), np.zeros(1))
        full = np.full(L, -1, np.int64)
        full[times] = w
        goal_cols.append(full)
        on_cols.append(int(on[0]))
    channels = tuple(int(c) for c in terminal_channels)
    terminal_rows = damping_rows = np.zeros(0, np.int64)
    if channels:
        p = len(channels)
        slack = b.add_cols(2 * p, 0.0, np.inf, cost=float(terminal_weight),
                           kind="terminal-slack").reshape(p, 2)
        damp = b.add_cols(2 * p, 0.0, np.inf, cost=float(damping_weight),
                          kind="damping-slack").reshape(p, 2)
        rows_t, cols_t, vals_t = [], [], []
        rows_d, cols_d, vals_d = [], [], []
        for r, c in enumerate(channels):
            nz = np.flatnonzero(C[c])
            rows_t += [np.full(nz.size, r), [r, r]]
            cols_t += [xs[L - 1, nz], slack[r]]
            vals_t += [C[c, nz], [-1.0, 1.0]]
            rows_d += [np.full(nz.size, r), np.full(nz.size, r), [r, r]]
            cols_d += [xs[L - 1, nz], xs[L - 2, nz], damp[r]]
            vals_d += [C[c, nz], -C[c, nz], [-1.0, 1.0]]
        terminal_rows = b.add_rows(np.concatenate(rows_t), np.concatenate(cols_t),
                                   np.concatenate(vals_t), np.full(p, -np.inf), np.inf)
        damping_rows = b.add_rows(np.concatenate(rows_d), np.concatenate(cols_d),
                                  np.concatenate(vals_d), np.full(p, -np.inf), np.inf)
    arrays = b.finish()
    # Owner of every integer column: (kind 0 = invariant / 1 = goal, index * L + local time).
    int_kind = np.full(arrays.n_cols, -1, np.int64)
    int_key = np.full(arrays.n_cols, -1, np.int64)
    for c0, c1, kind, key in owner:
        int_kind[c0:c1] = kind
        int_key[c0:c1] = key
    integer = np.flatnonzero(arrays.col_integer)
    if np.any(int_kind[integer] < 0):  # pragma: no cover - every binary comes from a body
        raise RuntimeError("a binary of the MPC model belongs to no (part, time) instance")
    layout = Layout(state_cols=xs, input_cols=us, abs_cols=abs_cols, rho_col=-1,
                    n_fixed=h + 1, A=A, B=B)
    info = BuildInfo(encoding="strong", objective="min-input", big_m=big_m,
                     reachability=False, stats=encoder.stats)
    milp = MilpModel(arrays, layout, info, verbose=verbose, solver=solver)
    milp._box_lower = np.tile(x_lo, L)
    milp._box_upper = np.tile(x_hi, L)
    window = WindowLayout(
        history=h, horizon=H, length=L, state_cols=xs, input_cols=us, abs_cols=abs_cols,
        act_cols=tuple(act_cols), goal_cols=tuple(goal_cols),
        goal_on_cols=np.asarray(on_cols, np.int64), terminal_rows=terminal_rows,
        damping_rows=damping_rows, terminal_channels=channels,
        integer_cols=integer.astype(np.int32), integer_kind=int_kind[integer],
        integer_key=int_key[integer],
    )
    build_time = time.perf_counter() - start
    info.build_time = build_time
    return WindowModel(milp, window, build_time)


def _require(encoder: SpecEncoder, body, times: np.ndarray, switch: np.ndarray,
             text: str) -> None:
    """Encode ``body`` at ``times``, each instance switched by its own column of ``switch``."""
    try:
        encoder.require(body, times, activation=switch)
    except ValueError as exc:
        raise ValueError(f"cannot encode {text} for the MPC: {exc}") from None


def _dynamics(b: Builder, A, B, xs, us, steps) -> None:
    """Rows ``x_{i+1} - A x_i - B u_i = 0`` for ``i`` in ``steps``."""
    n = A.shape[0]
    k = steps.size
    local = np.arange(k * n).reshape(k, n)
    rows, cols, vals = [local.ravel()], [xs[steps + 1].ravel()], [np.ones(k * n)]
    for mat, src in ((A, xs), (B, us)):
        r, c = np.nonzero(mat)
        rows.append(local[:, r].ravel())
        cols.append(src[steps][:, c].ravel())
        vals.append(np.tile(-mat[r, c], k))
    b.add_rows(np.concatenate(rows), np.concatenate(cols), np.concatenate(vals),
               np.zeros(k * n), np.zeros(k * n))
