"""A PNG of a plan: the cloud in grey and the best grasps as parallel-jaw grippers (palm bar,
two fingers, approach stem; ``gripper.posed_segments``), seen from two sides with equal axis
scales."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from icgrasp_ros.geometry import gripper
from icgrasp_ros.geometry.point_cloud import downsample
from icgrasp_ros.planning.cell import CellPlan
from icgrasp_ros.visual import colours

DRAWN_POINTS = 20000  # more points only slow the drawing down
VIEWS = (("from the side", 20.0, -60.0), ("from above", 65.0, 30.0))  # title, elev, azim (deg)


def save_plan_png(plan: CellPlan, out: str | Path, top: int = 8) -> None:
    """Write ``out``: the cloud ``plan`` was planned on (N, 3) and its best ``top`` grasps, both
    in the planning frame (metres); the best grasp in ``colours.BEST``, the others in
    ``colours.OTHERS``, drawn over the cloud."""
    points = plan.cloud.points
    from matplotlib.figure import Figure  # no pyplot: no global backend to set
    from matplotlib.lines import Line2D

    shown = downsample(points, DRAWN_POINTS, np.random.default_rng(0))
    segments = gripper.posed_segments(plan.poses[:top], plan.widths[:top])
    fig = Figure(figsize=(11, 5.5), dpi=100)
    fig.subplots_adjust(left=0.02, right=0.95, bottom=0.1, top=0.9, wspace=0.15)
    for i, (title, elev, azim) in enumerate(VIEWS):
        ax = fig.add_subplot(1, 2, i + 1, projection="3d", computed_zorder=False)
        ax.scatter(*shown.T, s=4, color=colours.CLOUD, depthshade=False, linewidths=0)
        for rank in reversed(range(len(segments))):  # the best last: on top
            for a, b in segments[rank]:
                colour = colours.grasp_colour(rank)
                ax.plot(*zip(a, b), color=colour, lw=2.8 if rank == 0 else 1.6)
        _equal_axes(ax, np.concatenate([shown, segments.reshape(-1, 3)]))
        ax.view_init(elev=elev, azim=azim)
        ax.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)", title=title)
    legend = [
        Line2D([], [], color=colours.BEST, lw=2.8, label="best grasp"),
        Line2D([], [], color=colours.OTHERS, lw=1.6, label=f"next {len(segments) - 1}"),
    ]
    if len(segments):
        fig.legend(handles=legend[: min(len(segments), 2)], loc="lower center", ncol=2)
    fig.suptitle(f"{len(points)} points, {len(plan.widths)} grasps")
    fig.savefig(out)


def _equal_axes(ax, points: np.ndarray) -> None:
    """Limits with one scale on x, y and z around ``points`` (M, 3)."""
    from matplotlib.ticker import MaxNLocator

    lo, hi = points.min(0), points.max(0)
    centre, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 1e-3)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):  # fewer ticks: the labels stay apart
        axis.set_major_locator(MaxNLocator(5))
    ax.tick_params(labelsize=8)
