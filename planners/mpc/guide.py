"""A guide point around obstacles for the terminal strategy: shortest visible path in the plane.

A terminal cost pulling straight toward a goal behind an obstacle can trap the vehicle at the
obstacle's face (the pull's gradient along the face vanishes). `VisibilityGuide` finds the
shortest polyline from the vehicle to the goal's centre that stays clear of every obstacle
grown by ``rho_min`` (a visibility graph over the vertices of the obstacles grown a little
more), and returns its first corner: the MPC pulls toward that point until the goal itself is
in sight. The path is only a guide; the MPC's obstacle rows are what keeps the vehicle safe.
"""

from __future__ import annotations

import numpy as np

from stljax.language.regions import Polytope

#: Extra clearance (metres) of the guide's corner points beyond the rho_min-grown obstacles.
CORNER_CLEARANCE = 0.05


def segment_hits(polytope: Polytope, p: np.ndarray, q: np.ndarray, eps: float = 1e-9) -> bool:
    """Whether the segment ``p -> q`` passes through the interior of ``polytope``."""
    faces = _Faces((polytope,))
    return bool(faces.hits(np.asarray(p, float)[None], np.asarray(q, float)[None], eps)[0])


class _Faces:
    """The faces of several polytopes stacked, for vectorised segment tests."""

    def __init__(self, polytopes: tuple[Polytope, ...]) -> None:
        self.G = np.vstack([o.G for o in polytopes]) if polytopes else np.zeros((0, 2))
        self.l = np.concatenate([o.l for o in polytopes]) if polytopes else np.zeros(0)
        counts = [o.n_faces for o in polytopes]
        self.starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        self.n = len(polytopes)

    def hits(self, P: np.ndarray, Q: np.ndarray, eps: float = 1e-9) -> np.ndarray:
        """``(k,)`` whether each segment ``P[i] -> Q[i]`` enters some polytope's interior.

        Cyrus-Beck clipping: ``p + s d`` with ``s`` in [0, 1] is inside face ``g.x <= l``
        where ``s (g.d) <= l - g.p``; the segment enters a polytope when the clipped range of
        ``s`` has a positive length and it does not run along one of its faces (parallel to
        it, on it or outside).
        """
        if self.n == 0:
            return np.zeros(len(P), bool)
        D = Q - P
        gd = D @ self.G.T                       # (k, F)
        slack = self.l - P @ self.G.T           # (k, F)
        parallel = np.abs(gd) <= 1e-15
        safe = np.where(parallel, 1.0, gd)
        ratio = slack / safe
        lo = np.where(gd < -1e-15, ratio, -np.inf)
        hi = np.where(gd > 1e-15, ratio, np.inf)
        lo = np.where(parallel & (slack <= eps), np.inf, lo)  # along or outside a face
        s_lo = np.maximum(np.maximum.reduceat(lo, self.starts, axis=1), 0.0)   # (k, n)
        s_hi = np.minimum(np.minimum.reduceat(hi, self.starts, axis=1), 1.0)
        return np.any(s_hi - s_lo > eps, axis=1)


class VisibilityGuide:
    """Shortest obstacle-free polylines in a 2D signal plane.

    Args:
        obstacles: the obstacle polytopes in the plane's coordinates.
        margin: rho_min; the path keeps that far from every obstacle (up to the corners'
            clearance), measured as the robustness of ``y not in P`` (distance past a face).
        lower, upper: ``(2,)`` the plane's bounds (corners outside are not used).
    """

    def __init__(self, obstacles: tuple[Polytope, ...], margin: float, lower: np.ndarray,
                 upper: np.ndarray) -> None:
        self.blocks = tuple(o.grow(0.9 * margin) for o in obstacles)
        nodes = []
        for o in obstacles:
            nodes.extend(o.grow(margin + CORNER_CLEARANCE).vertices())
        nodes = np.asarray(nodes, float).reshape(-1, 2)
        clear = np.ones(len(nodes), bool)
        for grown in (o.grow(margin) for o in obstacles):
            clear &= grown.signed_distance(nodes) < 0
        ok = clear & np.all((nodes >= lower) & (nodes <= upper), axis=1)
        self.nodes = nodes[ok]
        self._faces = _Faces(self.blocks)
        self._plain = [[(float(g[0]), float(g[1]), float(off)) for g, off in zip(
            b.G, b.l, strict=True)] for b in self.blocks]
        k = len(self.nodes)
        i, j = np.triu_indices(k, 1)
        self.edges = np.full((k, k), np.inf)
        clear = ~self._faces.hits(self.nodes[i], self.nodes[j])
        length = np.linalg.norm(self.nodes[i] - self.nodes[j], axis=1)
        self.edges[i[clear], j[clear]] = self.edges[j[clear], i[clear]] = length[clear]
        # All-pairs shortest distances between corner points (Floyd-Warshall, k is small),
        # with the next corner on each shortest path.
        dist = self.edges.copy()
        np.fill_diagonal(dist, 0.0)
        nxt = np.tile(np.arange(k), (k, 1))
        for m in range(k):
            via = dist[:, m:m + 1] + dist[m:m + 1, :]
            better = via < dist
            dist = np.where(better, via, dist)
            nxt = np.where(better, nxt[:, m:m + 1], nxt)
        self.dist = dist
        self.next = nxt
        self._path: list[int] = []   # corners of the last path computed, and its goal
        self._goal: np.ndarray | None = None

    def visible(self, p: np.ndarray, q: np.ndarray) -> bool:
        """Whether ``p -> q`` clears every obstacle (plain floats: called every MPC step)."""
        px, py = float(p[0]), float(p[1])
        dx, dy = float(q[0]) - px, float(q[1]) - py
        for faces in self._plain:
            s_lo, s_hi = 0.0, 1.0
            for gx, gy, off in faces:
                gd = gx * dx + gy * dy
                slack = off - gx * px - gy * py
                if abs(gd) <= 1e-15:
                    if slack <= 1e-9:
                        s_lo = 2.0
                        break
                elif gd > 0.0:
                    s_hi = min(s_hi, slack / gd)
                else:
                    s_lo = max(s_lo, slack / gd)
            if s_hi - s_lo > 1e-9:
                return False
        return True

    def waypoint(self, start: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, bool]:
        """The first corner of the shortest path ``start -> goal``.

        The last path found is kept: while its goal is unchanged, the furthest of its corners
        in sight is returned without searching again (the vehicle moves a few centimetres per
        step along it).

        Returns ``(point, is_goal)``: the goal itself when it is in sight or no path exists.
        """
        start, goal = np.asarray(start, float), np.asarray(goal, float)
        if self.visible(start, goal) or not len(self.nodes):
            return goal, True
        if self._goal is not None and np.array_equal(self._goal, goal):
            for i in reversed(self._path):
                if self.visible(start, self.nodes[i]):
                    return self.nodes[i], False
        k = len(self.nodes)
        ends = np.vstack([self.nodes, self.nodes])
        starts = np.vstack([np.tile(start, (k, 1)), np.tile(goal, (k, 1))])
        clear = ~self._faces.hits(starts, ends)
        length = np.linalg.norm(ends - starts, axis=1)
        from_start = np.where(clear[:k], length[:k], np.inf)
        to_goal = np.where(clear[k:], length[k:], np.inf)
        # Shortest start -> corner i -> ... -> corner j -> goal; its first corner is i.
        total = from_start[:, None] + self.dist + to_goal[None, :]
        if not np.isfinite(total).any():
            return goal, True
        first, last = (int(v) for v in np.unravel_index(np.argmin(total), total.shape))
        path = [first]
        while path[-1] != last and len(path) <= k:
            path.append(int(self.next[path[-1], last]))
        self._path, self._goal = path, goal.copy()
        return self.nodes[first], False
