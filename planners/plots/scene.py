"""Figures of plans: regions, their rho_min margins in a lighter shade, and the trajectory.

Every shaded kind of region has a legend entry, axes carry units (`UNITS`), labels are placed
inside the axes where they cover the least of the paths (`place_labels`), and a 1-D scenario
is drawn over time (`View`).

Only `matplotlib.figure.Figure` is used (no pyplot, no GUI backend, never ``show``), so
plotting works headless and in tests. The receding-horizon MPC extends these helpers.
"""

from __future__ import annotations

from collections.abc import Mapping
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

from stljax.language.formula import Formula
from stljax.language.formula import nnf
from stljax.language.formula import predicates
from stljax.language.regions import Polytope

COLORS = {"obstacle": "#444444", "goal": "#2ca02c", "region": "#ff7f0e"}


def region_roles(formula: Formula, names: Sequence[str]) -> dict[str, str]:
    """Guess each region's role from its polarity in the negation normal form.

    A region whose face predicates appear negated (``!name[i]``) is avoided (an obstacle);
    one that appears as is is visited (a goal); others are plain regions.
    """
    positive, negative = set(), set()
    for p in predicates(nnf(formula)):
        if p.name is None:
            continue
        base = p.name.lstrip("!").split("[")[0]
        (negative if p.name.startswith("!") else positive).add(base)
    roles = {}
    for name in names:
        if name in negative and name not in positive:
            roles[name] = "obstacle"
        elif name in positive and name not in negative:
            roles[name] = "goal"
        else:
            roles[name] = "region"
    return roles


def scenario_roles(scenario) -> dict[str, str]:
    """Each region's role: the scenario's own where it names one, else `region_roles`."""
    roles = region_roles(scenario.formula, list(scenario.regions))
    roles.update({k: v for k, v in scenario.roles.items() if v != "region"})
    return roles


#: Units of the channel names the built-in systems use (others are drawn without a unit).
UNITS = {"x": "m", "y": "m", "z": "m", "vx": "m/s", "vy": "m/s", "vz": "m/s", "v": "m/s",
         "theta": "rad"}

_LEGEND = {"obstacle": "obstacle", "goal": "goal", "region": "region"}


def axis_label(name: str) -> str:
    """``"x [m]"``: a channel's name with its unit, where `UNITS` knows it."""
    unit = UNITS.get(name)
    return name if unit is None else f"{name} [{unit}]"


def channel_unit(name: str) -> str:
    """The unit of a channel (`UNITS`), or ``""``."""
    return UNITS.get(name, "")


@dataclass(frozen=True)
class View:
    """How a trajectory is drawn: the plane of two channels, or one channel over time.

    A scenario whose regions are all 1-D (or whose signal has one channel) is drawn over time
    (``one_d``): its regions become horizontal bands.

    Attributes:
        channels: the signal channels drawn (positions); ``one_d`` uses the first.
        one_d: channel ``channels[0]`` over time instead of the plane.
        dt: seconds per sample (the time axis of ``one_d``).
        names: the signal names.
    """

    channels: tuple[int, int]
    one_d: bool
    dt: float
    names: tuple[str, ...]

    @classmethod
    def of(cls, scenario, channels: tuple[int, int] = (0, 1)) -> View:
        dims = {region.dim for region in scenario.regions.values()}
        one_d = dims == {1} or len(scenario.signals) == 1
        return cls(tuple(int(c) for c in channels), one_d, float(scenario.dt),
                   tuple(scenario.signals))

    def points(self, signal: np.ndarray) -> np.ndarray:
        """``(N, 2)`` drawing coordinates of an ``(N, p)`` signal."""
        signal = np.asarray(signal, float)
        i, j = self.channels
        if self.one_d:
            return np.column_stack([np.arange(signal.shape[0]) * self.dt, signal[:, i]])
        return signal[:, [i, j]]

    @property
    def labels(self) -> tuple[str, str]:
        i, j = self.channels
        if self.one_d:
            return "time [s]", axis_label(self.names[i])
        return axis_label(self.names[i]), axis_label(self.names[j])


def draw_scene(ax, scenario, view: View, *, rho_min: float, avoid: np.ndarray | None = None
               ) -> None:
    """The scenario's regions (with their rho_min margins) and state box, as ``view`` draws
    them; region names are placed away from the points ``avoid`` (drawing coordinates)."""
    roles = scenario_roles(scenario)
    i, j = view.channels
    lo, hi = scenario.state_lower, scenario.state_upper
    C = scenario.system.C
    plain = C.shape[1] > max(i, j) and np.array_equal(C[[i, j]], np.eye(C.shape[1])[[i, j]])
    if view.one_d:
        draw_bands(ax, scenario.regions, roles, rho_min=rho_min)
        if plain and np.isfinite([lo[i], hi[i]]).all():
            for bound in (lo[i], hi[i]):
                ax.axhline(bound, ls="--", lw=0.8, color="grey")
        return
    draw_regions(ax, scenario.regions, roles, rho_min=rho_min, avoid=avoid)
    if plain and np.isfinite([lo[i], hi[i], lo[j], hi[j]]).all():  # the state box, dashed
        ax.add_patch(Polygon([(lo[i], lo[j]), (hi[i], lo[j]), (hi[i], hi[j]), (lo[i], hi[j])],
                             closed=True, fill=False, ls="--", lw=0.8, color="grey"))


def finish_axes(ax, view: View, *, legend_loc: str = "best") -> None:
    """Limits, aspect, axis labels with units, grid and legend."""
    ax.autoscale_view()
    if not view.one_d:
        ax.set_aspect("equal", adjustable="box")
    xlabel, ylabel = view.labels
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.legend(loc=legend_loc, fontsize=7)


def movable_label(ax, text: str, candidates: Sequence[tuple], avoid: np.ndarray | None,
                  **kwargs):
    """An annotation that `place_labels` puts at the first of its ``candidates`` that stays
    inside the axes and covers the fewest of the points ``avoid``.

    Args:
        ax: the axes.
        text: the label.
        candidates: ``(xy, offset, ha, va)`` each: the anchor in data coordinates, the text's
            offset from it in points, and its alignment.
        avoid: ``(N, 2)`` points (data coordinates, e.g. a path) the text should not cover.
    """
    xy, offset, ha, va = candidates[0]
    label = ax.annotate(text, xy, xytext=offset, textcoords="offset points", ha=ha, va=va,
                        **kwargs)
    label.set_in_layout(False)  # placed after the layout: it must not change it
    labels = getattr(ax, "_planners_labels", [])
    labels.append((label, tuple(candidates), None if avoid is None else np.asarray(avoid)))
    ax._planners_labels = labels
    return label


def point_candidates(xy, offset: float = 8.0) -> list[tuple]:
    """The four diagonal placements of a label next to the point ``xy``."""
    return [(xy, (dx * offset, dy * offset), "left" if dx > 0 else "right",
             "bottom" if dy > 0 else "top") for dx, dy in ((1, 1), (-1, 1), (1, -1), (-1, -1))]


def _dense(points: np.ndarray, per_segment: int = 8) -> np.ndarray:
    """Points along a polyline, ``per_segment`` per segment (so a segment crossing a label
    counts even without a vertex inside it)."""
    points = np.asarray(points, float).reshape(-1, 2)
    if len(points) < 2:
        return points
    s = np.linspace(0.0, 1.0, per_segment, endpoint=False)[None, :, None]
    inner = points[:-1, None, :] + s * (points[1:] - points[:-1])[:, None, :]
    return np.vstack([inner.reshape(-1, 2), points[-1:]])


def place_labels(fig: Figure) -> None:
    """Put every `movable_label` of ``fig`` at its best candidate (drawn once for the final
    layout; needs an Agg canvas)."""
    if not isinstance(fig.canvas, FigureCanvasAgg):
        FigureCanvasAgg(fig)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        box = ax.get_window_extent(renderer)
        for label, candidates, avoid in getattr(ax, "_planners_labels", []):
            pts = np.zeros((0, 2)) if avoid is None else ax.transData.transform(_dense(avoid))
            scores = []
            for k, candidate in enumerate(candidates):
                _apply(label, candidate)
                bb = label.get_window_extent(renderer).padded(2.0)
                inside = (bb.x0 >= box.x0 and bb.x1 <= box.x1 and bb.y0 >= box.y0
                          and bb.y1 <= box.y1)
                covered = int(np.sum((pts[:, 0] >= bb.x0) & (pts[:, 0] <= bb.x1)
                                     & (pts[:, 1] >= bb.y0) & (pts[:, 1] <= bb.y1)))
                scores.append((not inside, covered, k))
            _apply(label, candidates[min(scores)[2]])


def _apply(label, candidate: tuple) -> None:
    xy, offset, ha, va = candidate
    label.xy = xy
    label.set_position(offset)
    label.set_horizontalalignment(ha)
    label.set_verticalalignment(va)


def _legend_label(ax, label: str) -> str | None:
    """``label`` the first time it is drawn on ``ax``, else None (one legend entry each)."""
    seen = getattr(ax, "_planners_legend", set())
    if label in seen:
        return None
    seen.add(label)
    ax._planners_legend = seen
    return label


def draw_regions(ax, regions: Mapping[str, Polytope], roles: Mapping[str, str], *,
                 rho_min: float = 0.0, labels: bool = True,
                 avoid: np.ndarray | None = None) -> None:
    """Draw 2-D regions; with ``rho_min > 0`` obstacles get their grown margin box and goals
    their shrunk one, in a lighter shade (the paper's Fig. 2 and 3). Each kind of patch gets
    one legend entry; region names go where they are farthest from the points ``avoid``
    (``(N, 2)``, e.g. the path), inside the region."""
    for name, region in regions.items():
        if region.dim != 2:
            continue
        role, color, kind = _role_style(roles, name)
        if rho_min > 0 and role == "obstacle":
            _patch(ax, region.grow(rho_min), color, alpha=0.15, zorder=1,
                   label=_legend_label(ax, f"{kind} grown by rho_min = {rho_min:g} (kept out)"))
        verts = _patch(ax, region, color, alpha=0.55 if role == "obstacle" else 0.35, zorder=2,
                       label=_legend_label(ax, kind))
        if rho_min > 0 and role == "goal":
            inner = region.shrink(rho_min)
            if not inner.is_empty() and inner.chebyshev_radius() > 1e-9:
                _patch(ax, inner, color, alpha=0.25, zorder=3, hatch="//",
                       label=_legend_label(ax, f"{kind} shrunk by rho_min = {rho_min:g} "
                                               "(reached)"))
        if labels and verts is not None:
            movable_label(ax, name, _region_candidates(verts), avoid, fontsize=7, zorder=6)


def _role_style(roles: Mapping[str, str], name: str) -> tuple[str, str, str]:
    """A region's role, colour and legend kind (``region`` where it has no known role)."""
    role = roles.get(name, "region")
    return role, COLORS.get(role, COLORS["region"]), _LEGEND.get(role, "region")


def _region_candidates(verts: np.ndarray) -> list[tuple]:
    """Placements of a region's name inside its bounding box: top, bottom, centre, left and
    right edges."""
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    cx, cy = (lo + hi) / 2
    return [((cx, hi[1]), (0, -3), "center", "top"), ((cx, lo[1]), (0, 3), "center", "bottom"),
            ((cx, cy), (0, 0), "center", "center"), ((lo[0], cy), (3, 0), "left", "center"),
            ((hi[0], cy), (-3, 0), "right", "center")]


def _interval(region: Polytope) -> tuple[float, float]:
    """``(lower, upper)`` of a 1-D region (infinite where unbounded)."""
    lo, hi = -np.inf, np.inf
    for (g,), offset in zip(region.normals, region.offsets, strict=True):
        if g > 0:
            hi = min(hi, offset / g)
        elif g < 0:
            lo = max(lo, offset / g)
    return lo, hi


def draw_bands(ax, regions: Mapping[str, Polytope], roles: Mapping[str, str], *,
               rho_min: float = 0.0) -> None:
    """Draw 1-D regions as horizontal bands (the value axis is vertical), with their rho_min
    margins as in `draw_regions`, one legend entry per kind, names at the left edge."""
    for name, region in regions.items():
        if region.dim != 1:
            continue
        role, color, kind = _role_style(roles, name)
        lo, hi = _interval(region)
        if not lo < hi or not np.isfinite([lo, hi]).all():
            continue
        if rho_min > 0 and role == "obstacle":
            ax.axhspan(lo - rho_min, hi + rho_min, color=color, alpha=0.15, lw=0, zorder=1,
                       label=_legend_label(ax, f"{kind} grown by rho_min = {rho_min:g} "
                                               "(kept out)"))
        ax.axhspan(lo, hi, color=color, alpha=0.55 if role == "obstacle" else 0.35, lw=0,
                   zorder=2, label=_legend_label(ax, kind))
        if rho_min > 0 and role == "goal" and hi - lo > 2 * rho_min:
            ax.axhspan(lo + rho_min, hi - rho_min, facecolor=color, edgecolor=color,
                       alpha=0.25, lw=0, hatch="//", zorder=3,
                       label=_legend_label(ax, f"{kind} shrunk by rho_min = {rho_min:g} "
                                               "(reached)"))
        ax.annotate(name, (0.01, (lo + hi) / 2), xycoords=("axes fraction", "data"),
                    ha="left", va="center", fontsize=7, zorder=6)


def _patch(ax, region: Polytope, color: str, *, alpha: float, zorder: int,
           hatch: str | None = None, label: str | None = None) -> np.ndarray | None:
    try:
        verts = region.vertices()
    except ValueError:  # empty, flat or unbounded: nothing to draw
        return None
    ax.add_patch(Polygon(verts, closed=True, facecolor=color, edgecolor=color, alpha=alpha,
                         zorder=zorder, hatch=hatch, linewidth=0.8, label=label))
    return verts


def plot_plan(scenario, plan, *, path: str | Path | None = None, title: str | None = None,
              channels: tuple[int, int] = (0, 1)) -> Figure:
    """Figure of a plan over the scenario's regions.

    Args:
        scenario: the `planners.scenarios.scenario.Scenario` (regions, roles, bounds, rho_min).
        plan: the `planners.plan.Plan`.
        path: where to save the figure (format from the suffix), or None.
        title: the figure title (default: scenario name, status and robustness).
        channels: the two signal channels drawn (positions).

    Returns:
        The `matplotlib.figure.Figure`.
    """
    fig = Figure(figsize=(6.0, 5.4), layout="constrained")
    ax = fig.subplots()
    rho_min = plan.rho_min if plan.rho_min is not None else scenario.options.rho_min
    view = View.of(scenario, channels)
    xy = view.points(plan.signal)
    draw_scene(ax, scenario, view, rho_min=rho_min, avoid=xy)
    ax.plot(xy[:, 0], xy[:, 1], "-", color="#1f77b4", lw=1.4, zorder=4, label="plan")
    ax.plot(xy[:, 0], xy[:, 1], ".", color="#1f77b4", ms=3, zorder=4)
    ax.plot(*xy[0], "o", color="black", ms=6, zorder=5, label="start")
    ax.plot(*xy[-1], "s", color="#d62728", ms=6, zorder=5, label="end")
    finish_axes(ax, view)
    if title is None:
        title = (f"{scenario.name}: {plan.status}, exact rho = {plan.exact_rho:.3g}, "
                 f"sum|u| = {plan.input_l1:.3g}")
    ax.set_title(title, fontsize=9)
    place_labels(fig)
    if path is not None:
        fig.savefig(path, dpi=130)
    return fig
