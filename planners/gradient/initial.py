"""Initial guesses of the gradient planner: random inputs and region-visiting tours.

Descent on the smooth robustness only sees the regions that the initial trajectory passes
near, so a specification that needs several regions visited in a particular order (``!door U
key``: the key before the door) traps random initial inputs in local optima. `initial_parameters`
therefore spreads the restarts over *tours*: for a linear model, some restarts start from
inputs that make the trajectory visit the specification's target regions in different orders
(every order of every subset when there are few; random ones otherwise).

* Targets (`visit_targets`): the conjunctions of linear predicates that occur *positively* in
  the negation normal form of the specification (``(x, y) in goal``), i.e. the polytopes a
  satisfying trajectory may need to enter; negated ones (obstacles, doors) are not targets.
  Each is represented by its Chebyshev centre within the signal box (`target_points`).
* A tour visits target points in order from the initial signal, each leg along a route
  around the regions the spec avoids (`planners.gradient.routes`, on 2-D signal boxes) or
  straight, with times proportional to the distance covered (randomised: a start-up delay,
  each leg's share, the arrival at the last point); the points are jittered within their
  Chebyshev balls (`tour_references`).
* Its inputs solve the box-constrained tracking least squares

      min_u  sum_t w_t ||S y_t(u) - r_t||^2 + mu ||u||^2 + v ||state-box violation||^2
      s.t.   u_lo <= u <= u_hi

  (``S`` selects the targets' channels, ``y = C x`` by the prediction matrices), by FISTA
  for every tour at once (`tracking_inputs`), mapped to the parameters of the input map.
  The tour's path is also returned, as the reference of the planner's guide term (a
  tracking term whose weight decays to zero early in the descent, `planners.gradient.loop`).

Nothing here decides the plan: every restart is still optimised on the smooth robustness and
the plan is the best one by the exact robustness.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

from planners.gradient.routes import RouteMap
from planners.gradient.routes import Target
from planners.gradient.routes import avoid_regions
from planners.gradient.routes import visit_targets
from planners.models.dynamics import LinearSystem
from planners.models.dynamics import prediction_matrices
from stljax.language.formula import Formula

#: Largest |arctanh| of an initial parameter (a saturated input still has a gradient).
_THETA_LIMIT = 2.0


def target_points(targets: tuple[Target, ...], channels: tuple[int, ...],
                  lower: np.ndarray, upper: np.ndarray, reference: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Chebyshev centres of the targets within the signal box, in ``channels`` coordinates.

    Args:
        targets: the targets; each reads a subset of ``channels``.
        channels: the tour's channels.
        lower, upper: ``(len(channels),)`` signal bounds (``±inf`` allowed).
        reference: ``(len(channels),)`` value of the channels a target does not read (the
            initial signal).

    Returns:
        ``(points (k, c), radii (k,), mask (k, c))``: the centres, the radius of the largest
        ball inside each (0 when empty), and which channels each target constrains; only the
        targets with a non-empty interior are kept.
    """
    pos = {c: i for i, c in enumerate(channels)}
    points, radii, masks = [], [], []
    for t in targets:
        idx = [pos[c] for c in t.channels]
        G = np.asarray(t.normals, float)
        h = np.asarray(t.offsets, float)
        lo, hi = lower[idx], upper[idx]
        box_rows = [(np.eye(len(idx))[i], hi[i]) for i in range(len(idx)) if np.isfinite(hi[i])]
        box_rows += [(-np.eye(len(idx))[i], -lo[i]) for i in range(len(idx))
                     if np.isfinite(lo[i])]
        if box_rows:
            G = np.vstack([G, np.array([r for r, _ in box_rows])])
            h = np.concatenate([h, [b for _, b in box_rows]])
        norms = np.linalg.norm(G, axis=1)
        # max r  s.t.  G s + ||G_i|| r <= h,  0 <= r <= 1e6 (a bounded LP even if the box is not)
        cost = np.zeros(len(idx) + 1)
        cost[-1] = -1.0
        res = linprog(cost, A_ub=np.hstack([G, norms[:, None]]), b_ub=h,
                      bounds=[(-1e6, 1e6)] * len(idx) + [(0.0, 1e6)], method="highs")
        if res.status != 0 or res.x[-1] <= 0.0:
            continue
        point = np.array(reference, float)
        point[idx] = res.x[:-1]
        mask = np.zeros(len(channels), bool)
        mask[idx] = True
        points.append(point)
        radii.append(float(res.x[-1]))
        masks.append(mask)
    c = len(channels)
    if not points:
        return np.zeros((0, c)), np.zeros(0), np.zeros((0, c), bool)
    return np.array(points), np.array(radii), np.array(masks)


def tour_orders(count: int, tours: int, rng: np.random.Generator) -> list[tuple[int, ...]]:
    """``tours`` visiting orders of ``count`` targets.

    Every order of every non-empty subset, longest first, cycled, when there are at most
    ``tours`` of them; else random non-empty subsets in random orders.
    """
    if count == 0 or tours == 0:
        return []
    total = sum(math.perm(count, k) for k in range(1, count + 1))
    if total <= tours:
        orders = [o for k in range(count, 0, -1) for o in itertools.permutations(range(count), k)]
        return [orders[i % len(orders)] for i in range(tours)]
    out = []
    for _ in range(tours):
        k = int(rng.integers(1, count + 1))
        out.append(tuple(int(i) for i in rng.permutation(count)[:k]))
    return out


def tour_references(y0: np.ndarray, points: np.ndarray, radii: np.ndarray,
                    orders: list[tuple[int, ...]], horizon: int, rng: np.random.Generator, *,
                    lower: np.ndarray, upper: np.ndarray, routes: RouteMap | None = None,
                    detour_probability: float = 0.5, detour_scale: float = 0.5,
                    path_weight: float = 1.0, timing_spread: float = 0.4,
                    start_delay: float = 0.3, end_spread: float = 0.05
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Reference paths through the target points and their tracking weights.

    Each path starts at ``y0`` and visits its order's points (each jittered uniformly within
    half its Chebyshev radius). A leg follows a route of ``routes`` (a random one of its cost
    fields) when given; else it is straight, through a random via point with probability
    ``detour_probability`` (the leg's midpoint moved by a normal of ``detour_scale`` times the
    leg's length, within the box ``[lower, upper]``). Time is proportional to the distance
    covered (each leg's share scaled by a uniform factor in ``1 ± timing_spread``), from a
    random start in ``[0, start_delay] N`` (getting under way) to a random arrival at the last
    point in ``[1 - end_spread, 1] N``, where the path stays. Times of the target points weigh
    1 in the tracking, the others ``path_weight``.

    Returns:
        ``(references (k, N+1, c), weights (k, N+1))``.
    """
    N = horizon
    refs = np.empty((len(orders), N + 1, y0.shape[0]))
    weights = np.full((len(orders), N + 1), path_weight)
    times = np.arange(N + 1, dtype=float)
    for r, order in enumerate(orders):
        pts = points[list(order)]
        pts = pts + rng.uniform(-0.5, 0.5, pts.shape) * radii[list(order), None]
        variant = int(rng.integers(routes.variants)) if routes is not None else 0
        path, marks = [y0[None]], []
        for p in pts:
            prev = path[-1][-1]
            if routes is not None:
                leg = routes.route(prev, p, variant)[1:]
            elif rng.random() < detour_probability:
                spread = detour_scale * float(np.linalg.norm(p - prev))
                via = prev + 0.5 * (p - prev) + spread * rng.standard_normal(p.shape)
                leg = np.vstack([np.clip(via, lower, upper), p])
            else:
                leg = p[None]
            seg = np.linalg.norm(np.diff(np.vstack([prev, leg]), axis=0), axis=1)
            seg = seg * rng.uniform(1.0 - timing_spread, 1.0 + timing_spread)
            path.append(leg)
            marks.append(seg)
        polyline = np.vstack(path)
        steps = np.concatenate(marks) + 1e-9
        cumulative = np.concatenate([[0.0], np.cumsum(steps)]) / np.sum(steps)
        last = rng.uniform(1.0 - end_spread, 1.0) * N
        first = rng.uniform(0.0, start_delay) * N
        arrive = np.concatenate([[0.0], first + (last - first) * cumulative[1:]])
        for j in range(polyline.shape[1]):
            refs[r, :, j] = np.interp(times, arrive, polyline[:, j])
        ends = np.cumsum([len(m) for m in marks])  # index of each target point in polyline
        weights[r, np.rint(arrive[ends]).astype(int)] = 1.0
    return refs, weights


def tracking_inputs(system: LinearSystem, x0: np.ndarray, channels: tuple[int, ...],
                    references: np.ndarray, weights: np.ndarray, lower: np.ndarray,
                    upper: np.ndarray, *, state_lower: np.ndarray | None = None,
                    state_upper: np.ndarray | None = None, state_weight: float = 10.0,
                    regularisation: float = 1e-6, iterations: int = 400) -> np.ndarray:
    """``(k, N, m)`` inputs in ``[lower, upper]`` that track ``(k, N+1, c)`` references.

    Minimises, for every reference at once, the convex

        sum_t w_t ||S y_t(u) - r_t||^2 + mu ||u||^2 + v sum_t ||violation of the state box||^2

    over the input box by FISTA (projected, accelerated gradient); ``mu`` is
    ``regularisation`` times the largest eigenvalue of the unweighted tracking Hessian and
    ``v`` is ``state_weight``. Infinite bounds are not enforced.
    """
    k, N1, _ = references.shape
    N = N1 - 1
    n, m = system.n_states, system.n_inputs
    phi, gamma = prediction_matrices(system, N)
    C = system.C[list(channels)]
    c = len(channels)
    G = np.einsum("pn,tnj->tpj", C, gamma.reshape(N + 1, n, N * m)).reshape(-1, N * m)
    free = (np.einsum("pn,tn->tp", C, (phi @ x0).reshape(N + 1, n))).reshape(-1)
    b = references.reshape(k, -1) - free
    w = np.repeat(weights, c, axis=1)  # (k, (N+1) c)
    mu = regularisation * max(float(np.linalg.eigvalsh(G.T @ G)[-1]), 1e-12)
    x_free = phi @ x0
    s_lo = np.tile(np.full(n, -np.inf) if state_lower is None else state_lower, N + 1)
    s_hi = np.tile(np.full(n, np.inf) if state_upper is None else state_upper, N + 1)
    lipschitz = (2.0 * np.max(w) * float(np.linalg.eigvalsh(G.T @ G)[-1]) + 2.0 * mu
                 + 2.0 * state_weight * float(np.linalg.norm(gamma, 2)) ** 2)
    step = 1.0 / lipschitz
    lo = np.tile(np.where(np.isfinite(lower), lower, -np.inf), N)
    hi = np.tile(np.where(np.isfinite(upper), upper, np.inf), N)

    def gradient(u):
        resid = w * (u @ G.T - b)
        x = x_free + u @ gamma.T
        viol = np.maximum(x - s_hi, 0.0) - np.maximum(s_lo - x, 0.0)
        return 2.0 * (resid @ G + mu * u + state_weight * viol @ gamma)

    u = np.clip(np.zeros((k, N * m)), lo, hi)
    z, t = u.copy(), 1.0
    for _ in range(iterations):
        u_next = np.clip(z - step * gradient(z), lo, hi)
        t_next = 0.5 * (1.0 + math.sqrt(1.0 + 4.0 * t * t))
        z = u_next + ((t - 1.0) / t_next) * (u_next - u)
        u, t = u_next, t_next
    return u.reshape(k, N, m)


def parameters_of_inputs(u: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                         input_map: str) -> np.ndarray:
    """Parameters ``theta`` whose input map gives ``u`` (inverse of the map, saturations eased).

    ``"tanh"``: ``arctanh`` of the scaled input, limited to ``±2``; ``"clip"``: the scaled
    input; ``theta = u`` where a bound is infinite.
    """
    finite = np.isfinite(lower) & np.isfinite(upper) & (upper > lower)
    lo = np.where(finite, lower, 0.0)
    width = np.where(finite, upper - lower, 1.0)
    unit = np.clip(2.0 * (u - lo) / width - 1.0, -1.0, 1.0)
    if input_map == "tanh":
        unit = np.arctanh(np.clip(unit, -math.tanh(_THETA_LIMIT), math.tanh(_THETA_LIMIT)))
    return np.where(finite, unit, u)


@dataclass(frozen=True)
class InitialGuess:
    """Initial parameters of every restart and the tours' reference signals.

    Attributes:
        parameters: ``(R, T_u, m)`` initial parameters.
        guide: ``(R, N+1, c)`` reference signal of each restart on ``channels`` (a tour's
            path; zeros for the other restarts).
        guide_weight: ``(R, N+1)`` tracking weights (0 for a restart without a tour).
        channels: the signal channels of ``guide`` (``()`` when no restart follows a tour).
        tours: how many restarts follow a tour (restarts ``1 .. tours``).
    """

    parameters: np.ndarray
    guide: np.ndarray
    guide_weight: np.ndarray
    channels: tuple[int, ...]
    tours: int


def initial_parameters(formula: Formula, *, restarts: int, input_steps: int, n_inputs: int,
                       init_scale: float, tour_fraction: float, seed: int,
                       system: LinearSystem | None = None, x0: np.ndarray | None = None,
                       horizon: int = 0, state_lower: np.ndarray | None = None,
                       state_upper: np.ndarray | None = None,
                       input_lower: np.ndarray | None = None,
                       input_upper: np.ndarray | None = None, input_map: str = "tanh",
                       ) -> InitialGuess:
    """The initial guesses of R restarts (see the module docstring).

    Restart 0 is all zeros (the mid-range input); with a linear ``system`` (and targets in the
    formula), ``round(tour_fraction * (R - 1))`` of the others follow tours; the rest are
    normal with standard deviation ``init_scale``.

    Args:
        formula: the specification (steps).
        restarts, input_steps, n_inputs: R, T_u, m.
        init_scale: standard deviation of the random restarts (parameter units).
        tour_fraction: share of restarts 1..R-1 that follow tours, in ``[0, 1]``.
        seed: seed of the random numbers (the guesses are a function of it).
        system, x0, horizon: the linear model, initial state and N (``None``: no tours).
        state_lower, state_upper: ``(n,)`` state bounds (give the signal box).
        input_lower, input_upper: ``(m,)`` input bounds.
        input_map: ``"tanh"`` or ``"clip"``.
    """
    rng = np.random.default_rng(seed)
    theta = init_scale * rng.standard_normal((restarts, input_steps, n_inputs))
    theta[0] = 0.0
    none = InitialGuess(theta, np.zeros((restarts, horizon + 1, 0)),
                        np.zeros((restarts, horizon + 1)), (), 0)
    if system is None or restarts < 2 or tour_fraction <= 0.0:
        return none
    targets = visit_targets(formula)
    if not targets:
        return none
    channels = tuple(sorted({c for t in targets for c in t.channels}))
    if max(channels) >= system.n_outputs:
        return none
    lo, hi = _signal_box(system, channels, state_lower, state_upper)
    y0 = system.C[list(channels)] @ x0
    points, radii, _ = target_points(targets, channels, lo, hi, y0)
    tours = min(int(round(tour_fraction * (restarts - 1))), restarts - 1)
    orders = tour_orders(points.shape[0], tours, rng)
    if not orders:
        return none
    routes = None
    if len(channels) == 2 and np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(
            hi > lo):
        routes = RouteMap(lo, hi, channels, avoid_regions(formula), rng=rng)
    refs, weights = tour_references(y0, points, radii, orders, horizon, rng, lower=lo,
                                    upper=hi, routes=routes)
    u = tracking_inputs(system, x0, channels, refs, weights, input_lower, input_upper,
                        state_lower=state_lower, state_upper=state_upper)
    k = len(orders)
    theta[1: 1 + k, :horizon] = parameters_of_inputs(u, input_lower, input_upper, input_map)
    guide = np.zeros((restarts, horizon + 1, len(channels)))
    guide_weight = np.zeros((restarts, horizon + 1))
    guide[1: 1 + k] = refs
    guide_weight[1: 1 + k] = weights
    return InitialGuess(theta, guide, guide_weight, channels, k)


def _signal_box(system: LinearSystem, channels: tuple[int, ...], lower, upper):
    """Bounds of the signal channels that copy one state (scaled), else ``±inf``."""
    lo = np.full(len(channels), -np.inf)
    hi = np.full(len(channels), np.inf)
    if lower is None or upper is None:
        return lo, hi
    for i, c in enumerate(channels):
        row = system.C[c]
        nz = np.flatnonzero(row)
        if nz.size == 1 and not np.any(system.D[c] != 0.0):
            j = int(nz[0])
            a, b = row[j] * lower[j], row[j] * upper[j]
            lo[i], hi[i] = min(a, b), max(a, b)
    return lo, hi
