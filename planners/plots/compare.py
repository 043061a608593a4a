"""Figure of a cross-check: the gradient and the MILP plans over the scenario's regions.

Only `matplotlib.figure.Figure` (Agg, no pyplot, never ``show``), as `planners.plots.scene`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from planners.compare import Comparison
from planners.plots.scene import View
from planners.plots.scene import channel_unit
from planners.plots.scene import draw_scene
from planners.plots.scene import finish_axes
from planners.plots.scene import place_labels

STYLES = {"gradient": ("#d62728", "-"), "MILP": ("#1f77b4", "--"),
          "MILP warm": ("#2ca02c", ":")}


def plot_comparison(scenario, comparison: Comparison, *, path: str | Path | None = None,
                    channels: tuple[int, int] = (0, 1)) -> Figure:
    """Both plans (and the warm-started MILP's, when it differs) over the regions.

    Args:
        scenario: the `planners.scenarios.scenario.Scenario` compared.
        comparison: the `planners.compare.Comparison`.
        path: where to save the figure (format from the suffix), or None.
        channels: the two signal channels drawn (positions).

    Returns:
        The `matplotlib.figure.Figure`.
    """
    fig = Figure(figsize=(6.4, 5.6), layout="constrained")
    ax = fig.subplots()
    view = View.of(scenario, channels)
    plans = [("gradient", comparison.gradient), ("MILP", comparison.milp)]
    warm = comparison.milp_warm
    if warm is not None and comparison.milp is not None and not np.allclose(
            warm.signal, comparison.milp.signal, atol=1e-6):
        plans.append(("MILP warm", warm))
    plans = [(label, plan) for label, plan in plans if plan is not None]
    drawn = [view.points(plan.signal) for _, plan in plans]
    draw_scene(ax, scenario, view, rho_min=0.0, avoid=np.vstack(drawn))
    for (label, plan), xy in zip(plans, drawn, strict=True):
        color, style = STYLES[label]
        ax.plot(xy[:, 0], xy[:, 1], style, color=color, lw=1.5, zorder=4,
                label=f"{label}: rho = {plan.exact_rho:.3g}")
        ax.plot(xy[:, 0], xy[:, 1], ".", color=color, ms=3, zorder=4)
    start = drawn[0][0]
    ax.plot(*start, "o", color="black", ms=6, zorder=5, label="start")
    finish_axes(ax, view)
    dist = comparison.distance_max
    title = f"{scenario.name} ({comparison.objective})"
    if np.isfinite(dist):
        unit = channel_unit(scenario.signals[channels[0]])
        title += f": max distance {dist:.3g}" + (f" {unit}" if unit else "")
    ax.set_title(title, fontsize=9)
    place_labels(fig)
    if path is not None:
        fig.savefig(path, dpi=130)
    return fig
