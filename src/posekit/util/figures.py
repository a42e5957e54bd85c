"""Saving matplotlib figures the way every posekit writer writes: atomically, then closed."""

from __future__ import annotations

import os
from typing import Any

from posekit.util.atomic import atomic_write

__all__ = ["save_figure", "save_plan_view"]


def save_figure(fig: Any, path: str | os.PathLike[str], **savefig: Any) -> None:
    """Write ``fig`` as PNG to ``path`` through a temporary file (a failed or interrupted write
    leaves no partial image) and close it; ``savefig`` options (``dpi``, ``bbox_inches``…) pass
    through to :meth:`matplotlib.figure.Figure.savefig`."""
    import matplotlib.pyplot as plt

    try:
        with atomic_write(path, "wb") as handle:
            fig.savefig(handle, format="png", **savefig)
    finally:
        plt.close(fig)


def save_plan_view(fig: Any, ax: Any, title: str, path: str | os.PathLike[str]) -> None:
    """Finish a top-down x/y plot of trajectories (equal axes in metres, legend, ``title``) and
    write it with :func:`save_figure`."""
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    save_figure(fig, path)
