"""Figures of closed-loop MPC runs, like the paper's Fig. 2 and 3, drawn off-screen.

Left: the regions with their rho_min margin boxes in a lighter shade (`planners.plots.scene`), the
executed path, the vehicle drawn along it and the points where each goal was met. Right, top:
the exact robustness of every sub-specification over time, with rho_min and the goal windows;
right, bottom: solver time per step (MIP steps marked). Only `matplotlib.figure.Figure` with
the Agg canvas is used: no pyplot, no window.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

from planners.mpc.result import MpcResult
from planners.plots.scene import COLORS
from planners.plots.scene import View
from planners.plots.scene import draw_scene
from planners.plots.scene import finish_axes
from planners.plots.scene import movable_label
from planners.plots.scene import place_labels
from planners.plots.scene import point_candidates
from planners.scenarios.scenario import Scenario

_VEHICLE = "#d62728"


def _headings(result: MpcResult, channels: tuple[int, int]) -> np.ndarray:
    """``(T+1,)`` heading of the vehicle: the unicycle's, else the velocity's direction."""
    if result.poses is not None:
        return np.asarray(result.poses[:, 2])
    xy = result.signal[:, list(channels)]
    step = np.diff(xy, axis=0)
    step = np.vstack([step, step[-1:]]) if len(step) else np.zeros((1, 2))
    heading = np.arctan2(step[:, 1], step[:, 0])
    moving = np.hypot(step[:, 0], step[:, 1]) > 1e-9
    for t in range(1, len(heading)):  # keep the last heading while at rest
        if not moving[t]:
            heading[t] = heading[t - 1]
    return heading


def _vehicle(ax, x: float, y: float, theta: float, size: float, *, alpha: float = 0.9) -> None:
    """A triangle pointing along ``theta`` (the paper draws the AV along its path)."""
    c, s = math.cos(theta), math.sin(theta)
    shape = np.array([[1.0, 0.0], [-0.6, 0.55], [-0.6, -0.55]]) * size
    pts = shape @ np.array([[c, s], [-s, c]]) + np.array([x, y])
    ax.add_patch(Polygon(pts, closed=True, facecolor=_VEHICLE, edgecolor="black", lw=0.4,
                         alpha=alpha, zorder=7))


def plot_mpc(scenario: Scenario, result: MpcResult, path: str | Path | None = None, *,
             channels: tuple[int, int] = (0, 1), vehicle_every: float = 2.0,
             title: str | None = None, dpi: int = 130) -> Figure:
    """Figure of a closed-loop run (see the module docstring).

    Args:
        scenario: the scenario that was run (regions, roles, bounds).
        result: the `MpcResult`.
        path: where to write the figure (format from the suffix), or None.
        channels: the two signal channels drawn as the plane (positions).
        vehicle_every: seconds between two drawings of the vehicle.
        title: figure title (default: scenario, status and exact robustness).
        dpi: resolution of raster output.

    Returns:
        The figure (attached to an Agg canvas).
    """
    figure = Figure(figsize=(12.0, 5.6), layout="constrained")
    FigureCanvasAgg(figure)
    grid = figure.add_gridspec(2, 2, width_ratios=(1.0, 1.1), height_ratios=(2.0, 1.0))
    plane = figure.add_subplot(grid[:, 0])
    rho_ax = figure.add_subplot(grid[0, 1])
    time_ax = figure.add_subplot(grid[1, 1], sharex=rho_ax)

    view = View.of(scenario, channels)
    xy = view.points(result.signal)
    met = [(goal, xy[goal.met_step]) for goal in result.goals if goal.met_step is not None]
    draw_scene(plane, scenario, view, rho_min=result.rho_min,
               avoid=np.vstack([xy] + [point[None] for _, point in met]))
    plane.plot(xy[:, 0], xy[:, 1], "-", color="#1f77b4", lw=1.5, zorder=5, label="executed path")
    plane.plot(*xy[0], "o", color="black", ms=6, zorder=8, label="start")
    if not view.one_d:  # a triangle in (time, value) coordinates would be distorted
        headings = _headings(result, channels)
        span = float(np.ptp(xy, axis=0).max()) if len(xy) > 1 else 1.0
        size = 0.035 * max(span, 0.5)
        every = max(1, int(round(vehicle_every / result.dt)))
        for t in list(range(0, len(xy), every)) + [len(xy) - 1]:
            _vehicle(plane, xy[t, 0], xy[t, 1], headings[t], size,
                     alpha=0.9 if t == len(xy) - 1 else 0.55)
    for k, (_, point) in enumerate(met):
        plane.plot(*point, "*", color=COLORS["goal"], mec="black", ms=12, zorder=9,
                   label="goal met" if k == 0 else None)
    finish_axes(plane, view)
    for goal, point in met:
        movable_label(plane, f"{goal.name} at {goal.met_step * result.dt:g} s",
                      point_candidates(point), xy, fontsize=7, zorder=9)

    times = np.arange(result.signal.shape[0]) * result.dt
    for sub in result.subspecs:
        color = COLORS["goal"] if sub.kind == "goal" else COLORS["obstacle"]
        style = "-" if sub.kind == "goal" else "--"
        rho_ax.plot(times, sub.trace, style, lw=1.2, label=f"{sub.name} ({sub.kind})",
                    color=None if len(result.subspecs) > 2 else color)
        if sub.kind == "goal":
            a, b = sub.window
            rho_ax.axvspan(a * result.dt, b * result.dt, color=COLORS["goal"], alpha=0.08)
    rho_ax.axhline(result.rho_min, color="black", lw=0.8, ls=":",
                   label=f"rho_min = {result.rho_min:g}")
    rho_ax.axhline(0.0, color="grey", lw=0.6)
    rho_ax.set_ylabel("exact robustness [m]")
    rho_ax.grid(True, lw=0.3, alpha=0.5)
    rho_ax.legend(loc="best", fontsize=7)

    steps = np.arange(result.n_steps) * result.dt
    solve_ms = result.times.solve * 1e3
    mip = result.times.live_binaries > 0
    time_ax.plot(steps, solve_ms, "-", lw=0.8, color="#1f77b4", label="HiGHS")
    time_ax.plot(steps, result.times.python * 1e3, "-", lw=0.8, color="#ff7f0e", label="Python")
    if mip.any():
        time_ax.plot(steps[mip], solve_ms[mip], ".", ms=4, color="#d62728", label="MIP step")
    time_ax.set_yscale("log")
    time_ax.set_xlabel("time [s]")
    time_ax.set_ylabel("per step [ms]")
    time_ax.grid(True, lw=0.3, alpha=0.5)
    time_ax.legend(loc="best", fontsize=7)

    if title is None:
        title = (f"{result.scenario}: {result.status}, exact rho = {result.spec_rho:.3g}, "
                 f"{result.n_steps} steps, solver {result.total_solve_time:.2f} s "
                 f"({result.options.get('obstacles')} obstacles, {result.options.get('plant')} "
                 "plant)")
    figure.suptitle(title, fontsize=10)
    place_labels(figure)
    if path is not None:
        figure.savefig(path, dpi=dpi)
    return figure
