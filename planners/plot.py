"""Figures of plans: regions, their rho_min margins in a lighter shade, and the trajectory.

Only `matplotlib.figure.Figure` is used (no pyplot, no GUI backend, never ``show``), so
plotting works headless and in tests. The receding-horizon MPC extends these helpers.
"""

from __future__ import annotations

from collections.abc import Mapping
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

from stljax.formula import Formula
from stljax.formula import nnf
from stljax.formula import predicates
from stljax.regions import Polytope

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


def draw_regions(ax, regions: Mapping[str, Polytope], roles: Mapping[str, str], *,
                 rho_min: float = 0.0, labels: bool = True) -> None:
    """Draw 2-D regions; with ``rho_min > 0`` obstacles get their grown margin box and goals
    their shrunk one, in a lighter shade (the paper's Fig. 2 and 3)."""
    for name, region in regions.items():
        if region.dim != 2:
            continue
        role = roles.get(name, "region")
        color = COLORS.get(role, COLORS["region"])
        if rho_min > 0 and role == "obstacle":
            _patch(ax, region.grow(rho_min), color, alpha=0.15, zorder=1)
        _patch(ax, region, color, alpha=0.55 if role == "obstacle" else 0.35, zorder=2)
        if rho_min > 0 and role == "goal":
            inner = region.shrink(rho_min)
            if not inner.is_empty() and inner.chebyshev_radius() > 1e-9:
                _patch(ax, inner, color, alpha=0.25, zorder=3, hatch="//")
        if labels:
            centre, _ = region.chebyshev()
            ax.annotate(name, centre, ha="center", va="center", fontsize=7, zorder=6)


def _patch(ax, region: Polytope, color: str, *, alpha: float, zorder: int,
           hatch: str | None = None) -> None:
    try:
        verts = region.vertices()
    except ValueError:  # empty, flat or unbounded: nothing to draw
        return
    ax.add_patch(Polygon(verts, closed=True, facecolor=color, edgecolor=color, alpha=alpha,
                         zorder=zorder, hatch=hatch, linewidth=0.8))


def plot_plan(scenario, plan, *, path: str | Path | None = None, title: str | None = None,
              channels: tuple[int, int] = (0, 1)) -> Figure:
    """Figure of a plan over the scenario's regions.

    Args:
        scenario: the `planners.scenario.Scenario` (regions, roles, bounds, rho_min).
        plan: the `planners.plan.Plan`.
        path: where to save the figure (format from the suffix), or None.
        title: the figure title (default: scenario name, status and robustness).
        channels: the two signal channels drawn (positions).

    Returns:
        The `matplotlib.figure.Figure`.
    """
    fig = Figure(figsize=(6.0, 5.4), layout="constrained")
    ax = fig.subplots()
    roles = scenario_roles(scenario)
    rho_min = plan.rho_min if plan.rho_min is not None else scenario.options.rho_min
    draw_regions(ax, scenario.regions, roles, rho_min=rho_min)
    i, j = channels
    xy = plan.signal[:, [i, j]]
    ax.plot(xy[:, 0], xy[:, 1], "-", color="#1f77b4", lw=1.4, zorder=4, label="plan")
    ax.plot(xy[:, 0], xy[:, 1], ".", color="#1f77b4", ms=3, zorder=4)
    ax.plot(*xy[0], "o", color="black", ms=6, zorder=5, label="start")
    ax.plot(*xy[-1], "s", color="#d62728", ms=6, zorder=5, label="end")
    C = scenario.system.C
    if C.shape[1] > max(i, j) and np.array_equal(C[[i, j]], np.eye(C.shape[1])[[i, j]]):
        lo, hi = scenario.state_lower, scenario.state_upper
        if np.isfinite([lo[i], hi[i], lo[j], hi[j]]).all():  # the state box, dashed
            ax.add_patch(Polygon([(lo[i], lo[j]), (hi[i], lo[j]), (hi[i], hi[j]), (lo[i], hi[j])],
                                 closed=True, fill=False, ls="--", lw=0.8, color="grey"))
    ax.autoscale_view()
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel(f"{scenario.signals[i]} [m]")
    ax.set_ylabel(f"{scenario.signals[j]} [m]")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.legend(loc="best", fontsize=7)
    if title is None:
        title = (f"{scenario.name}: {plan.status}, exact rho = {plan.exact_rho:.3g}, "
                 f"sum|u| = {plan.input_l1:.3g}")
    ax.set_title(title, fontsize=9)
    if path is not None:
        fig.savefig(path, dpi=130)
    return fig
