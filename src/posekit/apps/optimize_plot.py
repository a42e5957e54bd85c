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


#: The plane of each view of a 3D graph: (name, first axis, second axis).
VIEWS_3D = (("top, xy", 0, 1), ("side, xz", 0, 2), ("front, yz", 1, 2))
_AXIS = "xyz"


def _draw(ax, xyz: np.ndarray, graph: PoseGraph, accepted: np.ndarray, after: bool, axes: tuple[int, int]) -> None:
    """One plan view: the loop closures (kept green, rejected red after the solve), the odometry path."""
    a, b = axes
    xy = xyz[:, [a, b]]
    loops = graph.edges[graph.is_loop & (accepted if after else True)]
    rejected = graph.edges[graph.is_loop & ~accepted] if after else graph.edges[:0]
    for edges, colour in ((loops, "tab:green"), (rejected, "tab:red")):
        if len(edges):
            ax.plot(*_segments(xy, edges), color=colour, lw=0.3, alpha=0.5)
    ax.plot(xy[:, 0], xy[:, 1], color="tab:blue", lw=0.6)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(f"{_AXIS[a]} [m]")
    ax.set_ylabel(f"{_AXIS[b]} [m]")


def plot_before_after(before: np.ndarray, after: np.ndarray, graph: PoseGraph, accepted: np.ndarray,
                      path: Path) -> None:
    """Plan view before and after (a 3D graph: its top, side and front views, one row each): one
    NaN-broken line per kind of edge (loop closures, rejected ones) and one line for the odometry
    path -- a few artists however many edges (city10000: 21,378).  Drawn on a bare Agg canvas (no
    pyplot), with a fixed layout and fast PNG compression: the figure costs ~0.3 s (2D) whatever
    the graph.

    Parameters
    ----------
    before, after
        ``(N, d+1, d+1)`` poses ``T_world_node`` before and after the solve (m).
    graph
        The graph (its edges and which are loop closures).
    accepted
        ``(E,)`` bool: the edges the robust back-end kept.
    path
        The PNG to write (atomically).
    """
    # matplotlib is imported here, not at module level: ``posekit optimize --no-plot`` never loads it
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    d = graph.dim
    views = VIEWS_3D if d == 3 else (("xy", 0, 1),)
    fig = Figure(figsize=(12, 6 * len(views) if d == 2 else 4.6 * len(views)))
    FigureCanvasAgg(fig)  # no display needed, none used (workers, ssh sessions)
    axes = np.asarray(fig.subplots(len(views), 2)).reshape(len(views), 2)
    for row, (view, a, b) in enumerate(views):
        for col, (poses, title) in enumerate(((before, "before"), (after, "after"))):
            ax = axes[row, col]
            _draw(ax, poses[:, :d, d], graph, accepted, title == "after", (a, b))
            legend = "green: loop closures, red: rejected" if title == "after" else "green: loop closures"
            ax.set_title(f"{title} ({legend})" if d == 2 else f"{title}, {view} ({legend})", fontsize=10)
    fig.tight_layout()
    with atomic_write(path, "wb") as handle:  # a failed write leaves no partial image
        fig.savefig(handle, format="png", dpi=110 if d == 2 else 90, pil_kwargs={"compress_level": 1})
