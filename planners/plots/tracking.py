"""Figure of the linear-vs-nonlinear comparison (like the paper's Fig. 1), drawn off-screen.

Uses matplotlib's object API with the Agg canvas: no pyplot, no global backend change, no window.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from planners.plots.scene import movable_label
from planners.plots.scene import place_labels
from planners.tracking.study import LinearVsNonlinearResult


def plot_linear_vs_nonlinear(
    result: LinearVsNonlinearResult, path: str | Path | None = None, *, dpi: int = 150
) -> Figure:
    """Left: waypoint regions (numbered at a corner the paths leave free), the reference and
    the three executed paths; right: deviations.

    Args:
        result: the outcome of `planners.tracking.study.compare_linear_nonlinear`.
        path: where to write the figure (format from the suffix, e.g. ``.png``, ``.pdf``); not
            written when ``None``.
        dpi: resolution of raster output.

    Returns:
        The figure (attached to an Agg canvas).
    """
    setup = result.setup
    figure = Figure(figsize=(12, 5.4), layout="constrained")
    FigureCanvasAgg(figure)
    paths_ax, error_ax = figure.subplots(1, 2, width_ratios=(1.0, 1.15))

    bound = setup.position_bound
    paths_ax.add_patch(Rectangle((-bound, -bound), 2 * bound, 2 * bound, fill=False,
                                 edgecolor="0.4", linewidth=1.0, linestyle="-"))
    w = setup.region_half_width
    for i, (x, y) in enumerate(setup.waypoints, start=1):
        paths_ax.add_patch(Rectangle((x - w, y - w), 2 * w, 2 * w, facecolor="tab:green",
                                     alpha=0.3, edgecolor="darkgreen",
                                     label="waypoint regions" if i == 1 else None))
    ref = result.reference
    paths_ax.plot(ref[:, 0], ref[:, 1], "k--", linewidth=1.0, label="reference")
    paths_ax.plot(result.linear_path[:, 0], result.linear_path[:, 1], color="tab:red",
                  linewidth=1.8, label="linear MPC + eq. 4 (unicycle)")
    paths_ax.plot(result.nonlinear_path[:, 0], result.nonlinear_path[:, 1], color="tab:blue",
                  linewidth=1.4, label="nonlinear MPC (unicycle)")
    paths_ax.plot(result.replay_path[:, 0], result.replay_path[:, 1], color="tab:orange",
                  linewidth=1.0, linestyle=":", label="eq. 4 replayed open loop")
    start = result.linear_path[0]
    paths_ax.plot(start[0], start[1], "ko", markersize=4)
    paths_ax.set(xlim=(-bound - 0.05, bound + 0.05), ylim=(-bound - 0.05, bound + 0.05),
                 xlabel="x (m)", ylabel="y (m)", aspect="equal",
                 title="Linear vs nonlinear model: executed unicycle paths")
    paths_ax.legend(loc="upper right", fontsize=7)
    drawn = np.vstack([ref[:, :2], result.linear_path[:, :2], result.nonlinear_path[:, :2],
                       result.replay_path[:, :2]])
    for i, (x, y) in enumerate(setup.waypoints, start=1):  # a corner the paths leave free
        corners = [((x + sx * w, y + sy * w), (2 * sx, 2 * sy), "left" if sx > 0 else "right",
                    "bottom" if sy > 0 else "top")
                   for sx, sy in ((1, 1), (-1, 1), (1, -1), (-1, -1))]
        movable_label(paths_ax, str(i), corners, drawn, fontsize=8, color="darkgreen")

    t = setup.dt * np.arange(len(ref))
    curves = (
        ("linear vs nonlinear", result.linear_path, result.nonlinear_path, "tab:purple", "-"),
        ("linear vs reference", result.linear_path, ref, "tab:red", "-"),
        ("nonlinear vs reference", result.nonlinear_path, ref, "tab:blue", "-"),
        ("replay vs double integrator", result.replay_path, result.double_integrator_path,
         "tab:orange", ":"),
    )
    for label, a, b, color, style in curves:
        distance = np.linalg.norm(a[:, :2] - b[:, :2], axis=-1)
        error_ax.plot(t, distance, color=color, linestyle=style, label=label)
    d = result.linear_vs_nonlinear
    error_ax.set(xlabel="time (s)", ylabel="position deviation (m)",
                 title=f"Deviation (linear vs nonlinear: max {d.max:.3f} m, RMS {d.rms:.3f} m)")
    error_ax.set_xlim(0.0, t[-1])
    error_ax.set_ylim(bottom=0.0)
    error_ax.grid(alpha=0.3)
    error_ax.legend(fontsize=7)
    place_labels(figure)
    if path is not None:
        figure.savefig(path, dpi=dpi)
    return figure
