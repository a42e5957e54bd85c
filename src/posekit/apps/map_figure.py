"""``map.png`` as a figure people read: the occupancy grid with axes in metres (world frame), a
scale bar and the path drawn on it.

``map.pgm`` + ``map.yaml`` stay the data (map_server's trinary image, one pixel per cell); this
figure is drawn from the grey levels, block-reduced (darkest cell of each block, so that thin
walls survive) to at most :attr:`MapFigureConfig.max_pixels` on the long side.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from posekit.mapping.map_io import map_image
from posekit.mapping.occupancy_grid import OccupancyGrid
from posekit.util.atomic import atomic_write

__all__ = ["MapFigureConfig", "block_min", "nice_length", "plot_map_figure", "storey_path_xy"]


@dataclass(frozen=True, kw_only=True)
class MapFigureConfig:
    """How the map figure is drawn."""

    #: the grid image is reduced to at most this many pixels on its long side
    max_pixels: int = 2000
    #: the scale bar is about this share of the map's width
    scale_share: float = 0.2
    #: figure width (inches) and resolution (dots per inch)
    width_in: float = 9.0
    dpi: int = 120


def nice_length(span_m: float) -> float:
    """The 1, 2 or 5 × 10^k metres at or below ``span_m`` (a scale bar's length); 0 for no span."""
    if not span_m > 0 or not math.isfinite(span_m):
        return 0.0
    power = 10.0 ** math.floor(math.log10(span_m))
    return max(m * power for m in (1.0, 2.0, 5.0) if m * power <= span_m * (1 + 1e-12))


def block_min(image: np.ndarray, block: int) -> np.ndarray:
    """``(ceil(H/block), ceil(W/block))`` image: the darkest pixel of each ``block × block`` tile.

    Parameters
    ----------
    image
        ``(H, W)`` uint8 grey image.
    block
        Tile side (pixels, ≥ 1).
    """
    if block <= 1:
        return image
    h, w = image.shape
    padded = np.full((math.ceil(h / block) * block, math.ceil(w / block) * block), 255, dtype=image.dtype)
    padded[:h, :w] = image
    ph, pw = padded.shape
    return padded.reshape(ph // block, block, pw // block, block).min(axis=(1, 3))


def storey_path_xy(positions_xy: np.ndarray, on_storey: np.ndarray) -> np.ndarray:
    """The part of a path on one storey, with a NaN row wherever it left the storey and came back.

    Parameters
    ----------
    positions_xy
        ``(N, 2)`` positions (m).
    on_storey
        ``(N,)`` bool: the pose is on this storey.

    Returns
    -------
    numpy.ndarray
        ``(M, 2)`` float64 path for :func:`plot_map_figure` (``M`` = selected poses + gaps).
    """
    xy = np.asarray(positions_xy, dtype=np.float64).reshape(-1, 2)
    index = np.flatnonzero(np.asarray(on_storey, dtype=bool))
    if index.size == 0:
        return np.empty((0, 2))
    breaks = np.flatnonzero(np.diff(index) > 1) + 1
    pieces = np.split(xy[index], breaks)
    gap = np.full((1, 2), np.nan)
    return np.concatenate([row for piece in pieces for row in (gap, piece)][1:])


def plot_map_figure(grid: OccupancyGrid, path_xy: np.ndarray, target: str | os.PathLike[str], title: str, *,
                    keyframes_xy: np.ndarray | None = None, config: MapFigureConfig | None = None,
                    path_label: str = "path (laser)", frame: str = "map frame") -> None:
    """Write the map figure (see the module notes) to ``target``.

    Parameters
    ----------
    grid
        The occupancy grid (world frame, m).
    path_xy
        ``(N, 2)`` path in the world frame (m), drawn over the map; a row of NaN breaks the line
        (a path that leaves the map and comes back).
    target
        The PNG to write (atomically).
    title
        The figure's title.
    keyframes_xy
        ``(K, 2)`` keyframe positions (m), drawn as dots.
    config
        The figure's settings.
    path_label, frame
        The path's legend entry and the name of the axes' frame.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    cfg = config or MapFigureConfig()
    image = map_image(grid, trinary=False)
    ny, nx = image.shape
    shown = block_min(image, math.ceil(max(ny, nx) / cfg.max_pixels))
    x0, y0 = (float(v) for v in grid.origin_xy)
    x1, y1 = x0 + nx * grid.resolution, y0 + ny * grid.resolution
    aspect = (y1 - y0) / (x1 - x0)
    fig = Figure(figsize=(cfg.width_in, min(max(cfg.width_in * aspect, 3.0), 2 * cfg.width_in) + 0.8))
    FigureCanvasAgg(fig)  # no display needed, none used (workers, ssh sessions)
    ax = fig.add_subplot(1, 1, 1)
    ax.imshow(shown, cmap="gray", vmin=0, vmax=255, origin="upper", extent=(x0, x1, y0, y1),
              interpolation="nearest")
    p = np.asarray(path_xy, dtype=float).reshape(-1, 2)
    drawn = p[np.all(np.isfinite(p), axis=1)]
    if len(drawn):
        ax.plot(p[:, 0], p[:, 1], color="tab:blue", lw=0.8, alpha=0.9, label=path_label)
        ax.plot(drawn[0, 0], drawn[0, 1], "o", color="tab:green", ms=5, label="start")
        ax.plot(drawn[-1, 0], drawn[-1, 1], "s", color="tab:red", ms=5, label="end")
    if keyframes_xy is not None and len(keyframes_xy):
        k = np.asarray(keyframes_xy, dtype=float).reshape(-1, 2)
        ax.plot(k[:, 0], k[:, 1], ".", color="tab:orange", ms=2, label=f"keyframes ({len(k)})")
    bar = nice_length(cfg.scale_share * (x1 - x0))
    if bar > 0:
        label = f"{bar:g} m" if bar >= 1 else f"{100 * bar:g} cm"
        ax.add_artist(AnchoredSizeBar(ax.transData, bar, label, loc="lower right", pad=0.4, sep=4, frameon=True,
                                      size_vertical=(y1 - y0) / 150))
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel(f"x (m, {frame})")
    ax.set_ylabel(f"y (m, {frame})")
    ax.set_title(f"{title}: {x1 - x0:.0f} × {y1 - y0:.0f} m, {grid.resolution * 100:g} cm cells")
    ax.legend(loc="upper right", fontsize=8, framealpha=0.85)
    fig.tight_layout()
    with atomic_write(target, "wb") as handle:  # a failed write leaves no partial image
        fig.savefig(handle, format="png", dpi=cfg.dpi)
