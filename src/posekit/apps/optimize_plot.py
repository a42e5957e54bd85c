"""The before/after figure of ``posekit optimize``."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import cast

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import numpy.typing as npt
from matplotlib.collections import LineCollection

from posekit.types.posegraph import PoseGraph
from posekit.util.figures import save_figure

__all__ = ["plot_before_after"]


def plot_before_after(before: np.ndarray, after: np.ndarray, graph: PoseGraph, accepted: np.ndarray,
                      path: Path) -> None:
    """Plan view before and after: one ``LineCollection`` per kind of edge (loop closures, rejected
    ones) and one line for the odometry path -- a few artists however many edges (city10000: 21,378).

    Parameters
    ----------
    before, after
        ``(N, d+1, d+1)`` poses ``T_world_node`` before and after the solve.
    accepted
        ``(E,)`` bool: the edges the robust back-end kept.
    """
    d = graph.dim
    matplotlib.use("Agg")  # no display needed, none used (workers, ssh sessions)
    fig, axes = plt.subplots(1, 2, figsize=(12, 6))
    for ax, poses, title in ((axes[0], before, "before"), (axes[1], after, "after")):
        xy = poses[:, :2, d]
        loops = graph.edges[graph.is_loop & (accepted if title == "after" else True)]
        rejected = graph.edges[graph.is_loop & ~accepted]
        for edges, colour in ((loops, "tab:green"), (rejected if title == "after" else rejected[:0], "tab:red")):
            if len(edges):
                segments = cast("Sequence[npt.ArrayLike]", np.stack([xy[edges[:, 0]], xy[edges[:, 1]]], axis=1))
                ax.add_collection(LineCollection(segments, colors=colour, linewidths=0.3, alpha=0.5))
        ax.plot(xy[:, 0], xy[:, 1], color="tab:blue", lw=0.6)
        ax.set_title(f"{title} ({'green: loop closures, red: rejected' if title == 'after' else 'green: loop closures'})")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
