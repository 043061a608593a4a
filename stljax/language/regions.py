"""Convex polytopes ``P = {x | G x <= l}`` with unit-norm rows, and the formulas they induce.

With unit-norm rows, ``l_i - g_i · x`` is the signed distance from ``x`` to face ``i``, so the
robustness of ``x in P`` (``min_i (l_i - g_i · x)``) has the unit of the signal (metres).

>>> from stljax.language.regions import Polytope
>>> goal = Polytope.from_box([0.5, 0.5], [0.9, 0.9], name="goal")
>>> goal.contains([0.7, 0.6])
True
>>> goal.shrink(0.1).chebyshev_radius()
0.1
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from dataclasses import field

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull
from scipy.spatial import HalfspaceIntersection
from scipy.spatial import QhullError

from stljax.errors import RegionError
from stljax.language.formula import Formula
from stljax.language.formula import Not
from stljax.language.formula import Predicate
from stljax.language.formula import SpecContext
from stljax.language.formula import conj
from stljax.language.formula import show_value

_NORM_TOLERANCE = 1e-12
_EMPTY_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Polytope:
    """Convex polytope ``G x <= l``.

    Attributes:
        normals: ``(f, n)`` rows ``g_i`` of unit Euclidean norm, as nested tuples.
        offsets: ``(f,)`` right-hand sides ``l_i``.
        name: optional label, used to name the predicates; ignored by equality.
    """

    normals: tuple[tuple[float, ...], ...]
    offsets: tuple[float, ...]
    name: str | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        G = np.asarray(self.normals, dtype=float)
        l = np.asarray(self.offsets, dtype=float)  # noqa: E741
        if G.ndim != 2 or G.shape[0] == 0 or G.shape[1] == 0:
            raise RegionError(f"normals must be a non-empty (faces, dims) array, got {G.shape}")
        if l.shape != (G.shape[0],):
            raise RegionError(f"offsets must have shape ({G.shape[0]},), got {l.shape}")
        if not (np.isfinite(G).all() and np.isfinite(l).all()):
            raise RegionError(f"region {self._label} has NaN or infinite coefficients")
        norms = np.linalg.norm(G, axis=1)
        if np.any(np.abs(norms - 1.0) > 1e-9):
            raise RegionError(
                f"rows of G must have unit norm (use Polytope.from_halfspaces), got norms {norms}"
            )
        # Canonical storage: nested tuples of Python floats (hashable, no -0.0), whatever the
        # caller passed (lists, NumPy arrays or NumPy scalars).
        object.__setattr__(self, "normals", _tuples(G))
        object.__setattr__(self, "offsets", tuple(float(v) + 0.0 for v in l))

    @property
    def _label(self) -> str:
        return _region_label(self.name)

    # -- constructors ---------------------------------------------------------------------

    @classmethod
    def from_halfspaces(
        cls, G: Sequence[Sequence[float]] | np.ndarray, l: Sequence[float] | np.ndarray,
        *, name: str | None = None,
    ) -> Polytope:  # noqa: E741
        """From any ``G x <= l``; rows are scaled to unit norm (zero rows are an error)."""
        G = np.asarray(G, dtype=float)
        l = np.asarray(l, dtype=float)  # noqa: E741
        if G.ndim != 2 or l.ndim != 1 or G.shape[0] != l.shape[0]:
            raise RegionError(f"G must be (f, n) and l (f,), got {G.shape} and {l.shape}")
        if not (np.isfinite(G).all() and np.isfinite(l).all()):
            raise RegionError(f"region {_region_label(name)} has NaN or infinite coefficients")
        norms = np.linalg.norm(G, axis=1)
        if np.any(norms < _NORM_TOLERANCE):
            row = int(np.argmin(norms))
            raise RegionError(f"region {_region_label(name)}: row {row} of G is zero")
        return cls(_tuples(G / norms[:, None]), tuple(float(v) + 0.0 for v in l / norms), name=name)

    @classmethod
    def from_box(
        cls, lower: Sequence[float], upper: Sequence[float], *, name: str | None = None
    ) -> Polytope:
        """Axis-aligned box ``lower <= x <= upper`` (per dimension)."""
        lo = np.asarray(lower, dtype=float)
        hi = np.asarray(upper, dtype=float)
        if lo.ndim != 1 or lo.shape != hi.shape or lo.size == 0:
            raise RegionError(
                f"box bounds must be equal-length vectors, got {lo.shape}, {hi.shape}"
            )
        if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            raise RegionError(f"box {_region_label(name)} has NaN or infinite bounds")
        if np.any(lo >= hi):
            k = int(np.argmax(lo >= hi))
            raise RegionError(
                f"box {_region_label(name)} is empty or flat in dimension {k}: "
                f"lower {lo[k]} >= upper {hi[k]}"
            )
        eye = np.eye(lo.size)
        return cls(_tuples(np.vstack([eye, -eye])), tuple(np.concatenate([hi, -lo])), name=name)

    @classmethod
    def from_vertices(
        cls, points: Sequence[Sequence[float]] | np.ndarray, *, name: str | None = None
    ) -> Polytope:
        """Convex hull of points given as ``(m, n)`` rows (one point each)."""
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] < 1:
            raise RegionError(f"vertices must be an (m, n) array of points, got shape {pts.shape}")
        if not np.isfinite(pts).all():
            raise RegionError(f"region {_region_label(name)}: vertices contain NaN or inf")
        distinct = np.unique(pts, axis=0)
        n = pts.shape[1]
        if n == 1:
            if distinct.shape[0] < 2:
                raise RegionError(f"region {_region_label(name)}: needs 2 distinct points in 1D")
            return cls.from_box([distinct.min()], [distinct.max()], name=name)
        if distinct.shape[0] < n + 1:
            raise RegionError(
                f"region {_region_label(name)}: needs at least {n + 1} distinct points in {n}D, "
                f"got {distinct.shape[0]}"
            )
        if np.linalg.matrix_rank(distinct[1:] - distinct[0], tol=1e-12) < n:
            raise RegionError(
                f"region {_region_label(name)}: points are collinear/coplanar (zero volume)"
            )
        try:
            hull = ConvexHull(distinct)
        except QhullError as exc:  # pragma: no cover - rank check catches the usual cases
            raise RegionError(f"region {_region_label(name)}: convex hull failed: {exc}") from None
        eq = _merge_duplicate_faces(hull.equations)
        # Qhull: normal · x + offset <= 0 inside, normals already of unit length.
        return cls.from_halfspaces(eq[:, :-1], -eq[:, -1], name=name)

    @classmethod
    def from_coordinate_lists(
        cls, xs: Sequence[float], ys: Sequence[float], *, name: str | None = None
    ) -> Polytope:
        """The paper's ``[xs, ys]``: convex hull of the points ``(xs[i], ys[i])``."""
        xs_arr, ys_arr = np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)
        if xs_arr.ndim != 1 or xs_arr.shape != ys_arr.shape:
            raise RegionError(
                f"region {_region_label(name)}: xs and ys must be lists of equal length, got "
                f"{xs_arr.shape} and {ys_arr.shape}"
            )
        return cls.from_vertices(np.stack([xs_arr, ys_arr], axis=1), name=name)

    # -- geometry -------------------------------------------------------------------------

    @property
    def G(self) -> np.ndarray:
        """``(f, n)`` unit-norm face normals."""
        return np.asarray(self.normals, dtype=float)

    @property
    def l(self) -> np.ndarray:  # noqa: E743
        """``(f,)`` face offsets."""
        return np.asarray(self.offsets, dtype=float)

    @property
    def dim(self) -> int:
        return len(self.normals[0])

    @property
    def n_faces(self) -> int:
        return len(self.offsets)

    def signed_distance(self, x: Sequence[float] | np.ndarray) -> np.ndarray:
        """``min_i (l_i - g_i · x)`` for points ``x`` of shape ``(..., n)``: > 0 inside."""
        x = np.asarray(x, dtype=float)
        return np.min(self.l - x @ self.G.T, axis=-1)

    def contains(self, x: Sequence[float] | np.ndarray) -> bool | np.ndarray:
        """Whether points ``(..., n)`` satisfy ``G x <= l``."""
        result = self.signed_distance(x) >= 0
        return bool(result) if np.ndim(result) == 0 else result

    def shrink(self, margin: float) -> Polytope:
        """Move every face inward by ``margin`` (outward if negative): ``G x <= l - margin``."""
        if not math.isfinite(margin):
            raise RegionError(f"margin must be finite, got {show_value(margin)}")
        name = self.name
        return Polytope(self.normals, tuple(v - margin for v in self.offsets), name=name)

    def grow(self, margin: float) -> Polytope:
        """Move every face outward by ``margin``: ``G x <= l + margin``."""
        return self.shrink(-margin)

    def chebyshev(self) -> tuple[np.ndarray, float]:
        """Centre and radius of the largest inscribed ball; radius < 0 means empty.

        The radius is capped at 1e6 for unbounded regions.
        """
        G, l = self.G, self.l  # noqa: E741
        n = self.dim
        c = np.zeros(n + 1)
        c[-1] = -1.0
        A = np.hstack([G, np.ones((G.shape[0], 1))])
        res = linprog(c, A_ub=A, b_ub=l, bounds=[(None, None)] * n + [(None, 1e6)], method="highs")
        if res.status != 0:  # pragma: no cover - the LP is always feasible (r free below)
            raise RegionError(f"region {self._label}: Chebyshev LP failed: {res.message}")
        return res.x[:n], float(res.x[-1])

    def chebyshev_radius(self) -> float:
        """Radius of the largest ball inside the region (negative: the region is empty)."""
        return round(self.chebyshev()[1], 12) + 0.0

    def is_empty(self) -> bool:
        """True when the region has no interior (Chebyshev radius <= 1e-9).

        That is, no point satisfies ``G x <= l``, or only a flat set does (a point, a segment):
        no point can be inside with a positive margin. Shrinking a 0.4 m wide box by 0.2 m
        leaves a single point, which counts as empty; deciding on the exact radius 0 would
        depend on rounding in the LP.
        """
        return self.chebyshev()[1] <= _EMPTY_TOLERANCE

    def vertices(self) -> np.ndarray:
        """``(m, 2)`` vertices of a bounded 2D region in counter-clockwise order (for plots)."""
        if self.dim != 2:
            raise RegionError(f"vertices() is for 2D regions, this one is {self.dim}D")
        centre, radius = self.chebyshev()
        if radius <= 0:
            raise RegionError(f"region {self._label} is empty or flat")
        if radius >= 1e6 - 1:
            raise RegionError(f"region {self._label} is unbounded")
        halfspaces = np.hstack([self.G, -self.l[:, None]])
        pts = HalfspaceIntersection(halfspaces, centre).intersections
        angles = np.arctan2(pts[:, 1] - centre[1], pts[:, 0] - centre[0])
        pts = pts[np.argsort(angles)]
        keep = np.ones(len(pts), dtype=bool)
        keep[1:] = np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-12
        return pts[keep]

    # -- formulas -------------------------------------------------------------------------

    def face_predicates(
        self, channels: Sequence[int], *, context: SpecContext | None = None
    ) -> tuple[Predicate, ...]:
        """One predicate ``l_i - g_i · s[channels] >= 0`` per face (robustness: distance).

        ``context``: the `SpecContext` the predicates carry (`stljax.parse` passes its own).
        """
        channels = tuple(int(c) for c in channels)
        if len(channels) != self.dim:
            raise RegionError(
                f"region {self._label} is {self.dim}D but {len(channels)} channels were given"
            )
        preds = []
        for i, (g, off) in enumerate(zip(self.normals, self.offsets, strict=True)):
            used = [(ch, -c) for ch, c in zip(channels, g, strict=True) if c != 0.0]
            chs, coeffs = zip(*used, strict=True)
            label = None if self.name is None else f"{self.name}[{i}]"
            preds.append(Predicate(chs, coeffs, -off, name=label, context=context))
        return tuple(preds)

    def inside(
        self, channels: Sequence[int], *, context: SpecContext | None = None
    ) -> Formula:
        """Formula ``s[channels] in P``: the conjunction of the face predicates."""
        return conj(*self.face_predicates(channels, context=context))

    def outside(
        self, channels: Sequence[int], *, context: SpecContext | None = None
    ) -> Formula:
        """Formula ``s[channels] not in P``, i.e. ``!(s[channels] in P)``."""
        return Not(self.inside(channels, context=context))


def inside(region: Polytope, channels: Sequence[int]) -> Formula:
    """``s[channels] in region`` (see `Polytope.inside`)."""
    return region.inside(channels)


def outside(region: Polytope, channels: Sequence[int]) -> Formula:
    """``s[channels] not in region`` (see `Polytope.outside`)."""
    return region.outside(channels)


def _region_label(name: str | None) -> str:
    """How messages name a region: ``'goal'`` or ``(unnamed)``."""
    return repr(name) if name else "(unnamed)"


def _tuples(array: np.ndarray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) + 0.0 for v in row) for row in array)  # no -0.0


def _merge_duplicate_faces(equations: np.ndarray) -> np.ndarray:
    """Qhull triangulates facets in 3D+; keep one copy of each distinct hyperplane."""
    rounded = np.round(equations, 12)
    _, index = np.unique(rounded, axis=0, return_index=True)
    return equations[np.sort(index)]
