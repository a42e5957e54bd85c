"""The figure of ``posekit recognize``: the detected models over the scene, as the camera sees it."""

from __future__ import annotations

import os
from dataclasses import dataclass

import matplotlib
import matplotlib.pyplot as plt
import numpy as np

from posekit.recognition.database import ViewDatabase
from posekit.recognition.pose import transform
from posekit.recognition.recognize import RecognitionResult
from posekit.types.cloud import PointCloud
from posekit.util.figures import save_figure

__all__ = ["OverlayStyle", "draw_overlay"]


@dataclass(frozen=True, kw_only=True)
class OverlayStyle:
    """How ``overlay.png`` projects and draws.

    Attributes
    ----------
    focal_px
        Focal length (pixels) of the pinhole camera the points are projected by, principal point
        at the image centre (the Kinect's, which recorded the PCL scenes).
    image_size
        ``(width, height)`` of an unorganised scene's image (an organised one has its own).
    scene_marker, model_marker
        Marker sizes of the scene points (grey by depth) and the posed model points.
    legend_fontsize
        Font size of the legend (object and score).
    """

    focal_px: float = 525.0
    image_size: tuple[int, int] = (640, 480)
    scene_marker: float = 0.2
    model_marker: float = 0.5
    legend_fontsize: float = 7


def _project(points: np.ndarray, focal: float, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates ``(u, v)`` of camera-frame points (z > 0)."""
    return (focal * points[:, 0] / points[:, 2] + width / 2, focal * points[:, 1] / points[:, 2] + height / 2)


def draw_overlay(path: str | os.PathLike[str], cloud: PointCloud, result: RecognitionResult, db: ViewDatabase,
                 style: OverlayStyle = OverlayStyle(), T_scene_sensor: np.ndarray | None = None) -> None:
    """``overlay.png``: the scene's points (grey by depth) and every detection's model cloud at its
    pose (one colour per detection, named with its score in the legend), as the sensor at
    ``T_scene_sensor`` (4, 4; default identity) sees them."""
    matplotlib.use("Agg")
    T_sensor_scene = np.eye(4) if T_scene_sensor is None else np.linalg.inv(T_scene_sensor)
    xyz = transform(T_sensor_scene, cloud.xyz)
    ok = np.isfinite(xyz).all(axis=1) & (xyz[:, 2] > 0)
    f = style.focal_px
    w, h = style.image_size
    if cloud.is_organized and cloud.width is not None and cloud.height is not None:
        w, h = cloud.width, cloud.height
    fig, ax = plt.subplots(figsize=(w / 100, h / 100), dpi=100)
    p = xyz[ok]
    ax.scatter(*_project(p, f, w, h), s=style.scene_marker, c=p[:, 2], cmap="gray")
    colors = plt.get_cmap("tab10").colors  # type: ignore[attr-defined]  # a ListedColormap
    for k, det in enumerate(result.detections):
        m = transform(T_sensor_scene @ det.T_camera_object, db.model_cloud(det.object_index)[0])
        m = m[m[:, 2] > 0]
        ax.scatter(*_project(m, f, w, h), s=style.model_marker, color=colors[k % 10],
                   label=f"{det.object_name} ({det.score:.2f})")
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)
    ax.set_axis_off()
    if result.detections:
        ax.legend(loc="upper right", fontsize=style.legend_fontsize)
    save_figure(fig, path, bbox_inches="tight")
