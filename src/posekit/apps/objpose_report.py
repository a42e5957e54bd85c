"""Figures of ``posekit objpose``: the pose over the colour image, the candidates on the ground map."""

from __future__ import annotations

import os

import matplotlib
import matplotlib.pyplot as plt
import numpy as np

from posekit.objpose.models import ObjectModel
from posekit.objpose.multiview import MultiViewResult
from posekit.objpose.pipeline import ObjectPose
from posekit.types.camera import CameraIntrinsics
from posekit.util.figures import save_figure

__all__ = ["draw_candidate_map", "draw_overlay"]


def draw_overlay(path: str | os.PathLike[str], rgb: np.ndarray, mask: np.ndarray, model: ObjectModel,
                 pose: ObjectPose, camera: CameraIntrinsics, *, surface_samples: int = 3000) -> None:
    """``overlay.png``: the mask's outline and the posed model's surface points (green valid, red
    rejected) over the colour image."""
    matplotlib.use("Agg")
    h, w = rgb.shape[:2]
    fig, ax = plt.subplots(figsize=(w / 100, h / 100), dpi=100)
    ax.imshow(rgb)
    ax.contour(mask.astype(float), levels=[0.5], colors="cyan", linewidths=0.8)
    if pose.T_camera_model is not None:
        pts, _ = model.sample_surface(surface_samples, np.random.default_rng(0))
        pc = pts @ pose.T_camera_model[:3, :3].T + pose.T_camera_model[:3, 3]
        pc = pc[pc[:, 2] > 0]
        uv = camera.project(pc, distort=False)
        colour = "lime" if pose.valid else "red"
        ax.scatter(uv[:, 0], uv[:, 1], s=0.3, color=colour, alpha=0.6)
        ax.set_title(f"{'valid' if pose.valid else 'rejected'}: {100 * pose.inlier_fraction:.0f}% on surface",
                     fontsize=8)
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)
    ax.set_axis_off()
    save_figure(fig, path, bbox_inches="tight")


def draw_candidate_map(path: str | os.PathLike[str], result: MultiViewResult) -> None:
    """``candidates.png``: the fused candidate map and each candidate (green valid, red rejected)."""
    matplotlib.use("Agg")
    cmap = result.candidate_map
    ext = (cmap.origin[0], cmap.origin[0] + cmap.shape[0] * cmap.resolution,
           cmap.origin[1], cmap.origin[1] + cmap.shape[1] * cmap.resolution)
    fig, ax = plt.subplots(figsize=(5, 5), dpi=100)
    im = ax.imshow(cmap.probability.T, origin="lower", extent=ext, vmin=0, vmax=1, cmap="magma")
    fig.colorbar(im, ax=ax, label="P(object in cell)")
    for k, cp in enumerate(result.poses):
        colour = "lime" if cp.valid else "red"
        ax.plot(*cp.candidate.xy, "+", color=colour, ms=12)
        ax.annotate(f"{k}: {'valid' if cp.valid else 'rejected'}", cp.candidate.xy,  # type: ignore[arg-type]
                    color=colour, fontsize=7, xytext=(4, 4), textcoords="offset points")
    ax.set_xlabel("x world (m)")
    ax.set_ylabel("y world (m)")
    save_figure(fig, path, bbox_inches="tight")
