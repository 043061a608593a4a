"""Collision-aware routes between target points for the gradient planner's tour restarts.

A straight tour between two targets may cross a region the specification must avoid; when
that region touches the state bounds on the near side, descent pushes the trajectory out on
the blocked side and stalls (the door puzzle's walls). `RouteMap` therefore routes each leg of
a tour on a grid over a 2-D signal box: shortest paths (Dijkstra, 8-connected) in which a
cell inside an avoided polytope, grown by one cell, costs `BLOCKED_COST` times its length
(so a route still exists when every way crosses one, e.g. a door that is only closed until a
key is visited). Avoided polytopes are the disjunctions of predicates in the negation normal
form of the specification (``!((x, y) in P)`` becomes such a disjunction). Routes are computed
once per source point for a few randomly perturbed cost fields, so tours with the same order
may take different ways around the obstacles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from stljax.language.formula import And
from stljax.language.formula import Formula
from stljax.language.formula import Or
from stljax.language.formula import Predicate
from stljax.language.formula import nnf
from stljax.language.formula import walk


@dataclass(frozen=True)
class Target:
    """A polytope ``{s : normals @ s[channels] <= offsets}`` of the signal to visit.

    Attributes:
        channels: the signal channels it reads, sorted.
        normals: ``(k, len(channels))`` outward normals.
        offsets: ``(k,)`` offsets (signal units).
    """

    channels: tuple[int, ...]
    normals: tuple[tuple[float, ...], ...]
    offsets: tuple[float, ...]


def visit_targets(formula: Formula) -> tuple[Target, ...]:
    """The positive conjunctions of predicates of ``formula`` (in NNF), deduplicated.

    Args:
        formula: the specification.

    Returns:
        The targets in order of first occurrence (empty if there are none).
    """
    seen: dict[Target, None] = {}
    for node in walk(nnf(formula)):
        if not isinstance(node, And) or not all(isinstance(p, Predicate) for p in node.operands):
            continue
        channels = tuple(sorted({c for p in node.operands for c in p.channels}))
        col = {c: i for i, c in enumerate(channels)}
        normals, offsets = [], []
        for p in node.operands:  # a . s - b >= 0  <=>  -a . s <= -b
            row = [0.0] * len(channels)
            for c, a in zip(p.channels, p.coefficients, strict=True):
                row[col[c]] = -a
            normals.append(tuple(row))
            offsets.append(-p.bound)
        seen.setdefault(Target(channels, tuple(normals), tuple(offsets)), None)
    return tuple(seen)


#: Cost per unit length of a grid cell inside an avoided region (relative to a free one).
BLOCKED_COST = 100.0


def avoid_regions(formula: Formula) -> tuple[Target, ...]:
    """Polytopes ``{s : normals @ s <= offsets}`` where a disjunction of predicates fails.

    ``Or(a_i . s - b_i >= 0)`` is violated exactly where ``a_i . s <= b_i`` for every i.
    """
    seen: dict[Target, None] = {}
    for node in walk(nnf(formula)):
        if not isinstance(node, Or) or not all(isinstance(p, Predicate) for p in node.operands):
            continue
        channels = tuple(sorted({c for p in node.operands for c in p.channels}))
        col = {c: i for i, c in enumerate(channels)}
        normals = []
        for p in node.operands:
            row = [0.0] * len(channels)
            for c, a in zip(p.channels, p.coefficients, strict=True):
                row[col[c]] = a
            normals.append(tuple(row))
        seen.setdefault(Target(channels, tuple(normals), tuple(p.bound for p in node.operands)),
                        None)
    return tuple(seen)


class RouteMap:
    """Shortest routes on a grid over a 2-D box, around the avoided regions.

    Args:
        lower, upper: ``(2,)`` finite box (signal units).
        channels: the two signal channels of the box.
        avoid: polytopes to route around (those reading other channels are ignored).
        cells: grid cells along the longer side of the box.
        variants: number of cost fields (the first unperturbed, the others with a lognormal
            noise of standard deviation ``noise`` on each cell's cost).
        rng: random numbers of the perturbations.
    """

    def __init__(self, lower: np.ndarray, upper: np.ndarray, channels: tuple[int, int],
                 avoid: tuple[Target, ...], *, rng: np.random.Generator, cells: int = 48,
                 variants: int = 4, noise: float = 0.3) -> None:
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        width = self.upper - self.lower
        self.h = float(max(width)) / cells
        self.shape = tuple(int(max(1, np.ceil(w / self.h))) for w in width)
        nx, ny = self.shape
        gx = self.lower[0] + (np.arange(nx) + 0.5) * width[0] / nx
        gy = self.lower[1] + (np.arange(ny) + 0.5) * width[1] / ny
        self.centres = np.stack(np.meshgrid(gx, gy, indexing="ij"), -1).reshape(-1, 2)
        blocked = np.zeros(nx * ny, bool)
        for region in avoid:
            if set(region.channels) - set(channels):
                continue
            idx = [channels.index(c) for c in region.channels]
            normals = np.asarray(region.normals, float)
            margin = self.h * np.linalg.norm(normals, axis=1)
            inside = self.centres[:, idx] @ normals.T <= np.asarray(region.offsets) + margin
            blocked |= inside.all(axis=1)
        self.blocked = blocked
        base = np.where(blocked, BLOCKED_COST, 1.0)
        ids = np.arange(nx * ny).reshape(nx, ny)
        pairs = []
        for dx, dy in ((1, 0), (0, 1), (1, 1), (1, -1)):
            ja, jb = (slice(0, ny - dy), slice(dy, ny)) if dy >= 0 else (slice(1, ny),
                                                                          slice(0, ny - 1))
            a, b = ids[: nx - dx, ja], ids[dx:, jb]
            pairs.append((a.ravel(), b.ravel(), float(np.hypot(dx, dy))))
        self._graphs = []
        for v in range(variants):
            cost = base * (np.exp(noise * rng.standard_normal(base.shape)) if v else 1.0)
            rows, cols, vals = [], [], []
            for a, b, length in pairs:
                w = 0.5 * length * self.h * (cost[a] + cost[b])
                rows += [a, b]
                cols += [b, a]
                vals += [w, w]
            n = nx * ny
            self._graphs.append(coo_matrix((np.concatenate(vals), (np.concatenate(rows),
                                            np.concatenate(cols))), shape=(n, n)).tocsr())
        self._paths: dict[tuple[int, int], np.ndarray] = {}
        self._routes: dict[tuple[int, int, int], np.ndarray] = {}

    @property
    def variants(self) -> int:
        return len(self._graphs)

    def node(self, point: np.ndarray) -> int:
        """The grid cell holding ``point`` (clipped into the box)."""
        return int(self.nodes(np.asarray(point, float)[None])[0])

    def nodes(self, points: np.ndarray) -> np.ndarray:
        """``(k,)`` grid cells holding ``(k, 2)`` points (clipped into the box)."""
        frac = (points - self.lower) / (self.upper - self.lower)
        shape = np.array(self.shape)
        i = np.minimum(np.maximum((frac * shape).astype(int), 0), shape - 1)
        return i[:, 0] * self.shape[1] + i[:, 1]

    def route(self, start: np.ndarray, end: np.ndarray, variant: int) -> np.ndarray:
        """``(k, 2)`` polyline from ``start`` to ``end`` (both included) on cost field
        ``variant``: the shortest cell path, string-pulled (vertices that a straight segment
        no more blocked than its ends can skip are dropped)."""
        source, target = self.node(start), self.node(end)
        key = (variant, source, target)
        if key not in self._routes:
            if (variant, source) not in self._paths:
                _, pred = dijkstra(self._graphs[variant], indices=source,
                                   return_predecessors=True)
                self._paths[(variant, source)] = pred
            pred = self._paths[(variant, source)]
            node, cells = target, []
            while node >= 0 and node != source:
                cells.append(node)
                node = int(pred[node])
            cells = [source] + cells[::-1]
            self._routes[key] = self._shortcut(self.centres[cells])[1:-1]
        return np.vstack([start, self._routes[key], end])

    def _free(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether the segment ``a``-``b`` crosses no more blocked cells than its ends."""
        count = int(np.ceil(2.0 * np.linalg.norm(b - a) / self.h)) + 2
        samples = a + np.linspace(0.0, 1.0, count)[:, None] * (b - a)
        hits = self.blocked[self.nodes(samples)]
        return not hits[1:-1].any() or hits[1:-1].all() and hits[0] and hits[-1]

    def _shortcut(self, polyline: np.ndarray) -> np.ndarray:
        """Greedy string pulling: from each kept vertex, go as far along as stays free."""
        out, i = [polyline[0]], 0
        last = len(polyline) - 1
        while i < last:
            j = i + 1
            while j < last and self._free(polyline[i], polyline[j + 1]):
                j += 1
            out.append(polyline[j])
            i = j
        return np.array(out)
