"""The before/after figure of ``posekit optimize``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from posekit.types.posegraph import PoseGraph
from posekit.util.atomic import atomic_write

__all__ = ["plot_before_after"]


def _segments(xy: np.ndarray, edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x and y of every edge as one polyline broken by NaN (``[x_i, x_j, nan, …]``): one path for
    matplotlib to draw, not one ``Path`` object per edge."""
    pts = np.full((len(edges), 3, 2), np.nan)
    pts[:, 0], pts[:, 1] = xy[edges[:, 0]], xy[edges[:, 1]]
    flat = pts.reshape(-1, 2)
    return flat[:, 0], flat[:, 1]


def plot_before_after(before: np.ndarray, after: np.ndarray, graph: PoseGraph, accepted: np.ndarray,
                      path: Path) -> None:
    """Plan view before and after: one NaN-broken line per kind of edge (loop closures, rejected
    ones) and one line for the odometry path -- a few artists however many edges (city10000: 21,378).
    Drawn on a bare Agg canvas (no pyplot), with a fixed layout and fast PNG compression: the
    figure costs ~0.3 s whatever the graph.

    Parameters
    ----------
    before, after
        ``(N, d+1, d+1)`` poses ``T_world_node`` before and after the solve.
    accepted
        ``(E,)`` bool: the edges the robust back-end kept.
    """
    # matplotlib is imported here, not at module level: ``posekit optimize --no-plot`` never loads it
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    d = graph.dim
    fig = Figure(figsize=(12, 6))
    FigureCanvasAgg(fig)  # no display needed, none used (workers, ssh sessions)
    axes = fig.subplots(1, 2)
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.09, top=0.94, wspace=0.22)
    for ax, poses, title in ((axes[0], before, "before"), (axes[1], after, "after")):
        xy = poses[:, :2, d]
        loops = graph.edges[graph.is_loop & (accepted if title == "after" else True)]
        rejected = graph.edges[graph.is_loop & ~accepted]
        for edges, colour in ((loops, "tab:green"), (rejected if title == "after" else rejected[:0], "tab:red")):
            if len(edges):
                ax.plot(*_segments(xy, edges), color=colour, lw=0.3, alpha=0.5)
        ax.plot(xy[:, 0], xy[:, 1], color="tab:blue", lw=0.6)
        ax.set_title(f"{title} ({'green: loop closures, red: rejected' if title == 'after' else 'green: loop closures'})")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    with atomic_write(path, "wb") as handle:  # a failed write leaves no partial image
        fig.savefig(handle, format="png", dpi=110, pil_kwargs={"compress_level": 1})
