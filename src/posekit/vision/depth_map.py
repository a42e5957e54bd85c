"""Depth maps and waypoint candidates from triangulated keypoints (design chapter 5).

The triangulated keypoints of the two-view pipeline form a sparse depth map of the scene in
front of the camera.  :func:`depth_image` spreads it to a dense image (each pixel takes the
nearest keypoint within a radius) for display; :func:`waypoint_candidates` turns the keypoints
into the candidates of the design's binary programme: ``ρ_i`` (pixels from the image centre),
the effective distance of eq. 5.4 and a free radius ``r_i``.

Free radius (a decision the design leaves open): the design uses the SURF keypoint radius.
Here ``radius="clearance"`` (default) is the free space around the approach to keypoint i —
the segment from the camera along the ray to ``stand_off`` (η) short of i — measured as the
smallest distance from that segment to any other triangulated keypoint.  The effective
distance (eq. 5.4) decides feasibility: a keypoint is a candidate only if ``d_eff`` reaches
``min_effective_distance``, which keeps near obstacles out of the candidate set.  ``radius="keypoint"`` is the
keypoint's own size in metres at its depth (``size/2 · depth / f``), the design's choice.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from posekit.errors import DataError
from posekit.vision.ego_dynamic import effective_distance

__all__ = ["WaypointCandidates", "clearance_radius", "depth_image", "flight_lengths", "waypoint_candidates"]


@dataclass(frozen=True)
class WaypointCandidates:
    """Per-keypoint quantities for :func:`posekit.vision.waypoint_milp.choose_waypoint`.

    Attributes
    ----------
    rho : (M,) pixels from the principal point.  radius : (M,) free radius, metres.
    d_eff : (M,) effective distance (eq. 5.4), metres.  depth : (M,) camera-frame z, metres.
    feasible : (M,) bool, ``d_eff >= min_effective_distance``.
    """

    rho: np.ndarray
    radius: np.ndarray
    d_eff: np.ndarray
    depth: np.ndarray
    feasible: np.ndarray


def depth_image(pixels: np.ndarray, depth: np.ndarray, image_size: tuple[int, int], *, max_gap_px: float = 30.0,
                step: int = 2) -> np.ndarray:
    """(H, W) float depth image filled from the nearest keypoint (NaN beyond ``max_gap_px``).

    Parameters
    ----------
    pixels : (N, 2) keypoint pixels.  depth : (N,) depth or distance, metres.
    image_size : ``(width, height)``.  step : evaluate on a grid of this spacing and upsample.
    """
    import cv2
    from scipy.spatial import cKDTree

    W, H = image_size
    out = np.full((H, W), np.nan, dtype=np.float32)
    if len(pixels) == 0:
        return out
    tree = cKDTree(np.asarray(pixels, dtype=np.float64))
    gx, gy = np.meshgrid(np.arange(0, W, step), np.arange(0, H, step))
    d, i = tree.query(np.column_stack([gx.ravel(), gy.ravel()]), distance_upper_bound=max_gap_px)
    vals = np.full(d.shape, np.nan, dtype=np.float32)
    hit = np.isfinite(d)
    vals[hit] = np.asarray(depth, dtype=np.float32)[i[hit]]
    small = vals.reshape(gx.shape)
    return cv2.resize(small, (W, H), interpolation=cv2.INTER_NEAREST)


def flight_lengths(points_camera: np.ndarray, d_eff: npt.ArrayLike, stand_off: float) -> np.ndarray:
    """(N,) length flown towards each point: ``min(d_eff, |P| − stand_off)``, at least 0."""
    P = np.asarray(points_camera, dtype=np.float64)
    return np.maximum(np.minimum(np.asarray(d_eff, dtype=np.float64), np.linalg.norm(P, axis=1) - stand_off), 0.0)


def clearance_radius(points_camera: np.ndarray, lengths: np.ndarray | None = None, *, cap: float = 5.0) -> np.ndarray:
    """(N,) smallest distance (m) from the segment flown towards point i to any other point j.

    Parameters
    ----------
    points_camera : (N, 3) keypoints in the camera frame (the camera at the origin), metres.
    lengths : (N,) length flown along each ray (default: the full distance to the point).
    cap : upper bound of the result (also when there is no other point).
    """
    P = np.asarray(points_camera, dtype=np.float64)
    n = np.linalg.norm(P, axis=1)
    u = P / np.where(n > 0, n, 1.0)[:, None]
    L = n if lengths is None else np.asarray(lengths, dtype=np.float64)
    s = np.clip(u @ P.T, 0.0, L[:, None])  # s[i, j]: foot of j on segment i
    foot = s[:, :, None] * u[:, None, :]
    d = np.linalg.norm(P[None, :, :] - foot, axis=2)
    np.fill_diagonal(d, np.inf)
    return np.minimum(d.min(axis=1), cap)


def waypoint_candidates(
    pixels: np.ndarray,
    points_camera: np.ndarray,
    K: np.ndarray,
    *,
    size_px: np.ndarray | None = None,
    radius: str = "clearance",
    expected_error: float = 0.0,
    dt: float = 0.5,
    a_brake: float = 2.0,
    min_effective_distance: float = 0.5,
    stand_off: float = 0.3,
) -> WaypointCandidates:
    """Candidates of the design's programme from triangulated keypoints.

    Parameters
    ----------
    pixels : (M, 2) keypoint pixels (undistorted).  points_camera : (M, 3) in the current
        camera frame (OpenCV), metres.  K : (3, 3).
    size_px : (M,) keypoint sizes (needed for ``radius="keypoint"``).
    expected_error : mean distance error subtracted before eq. 5.4 (``avg(e^E)``), metres.
    dt, a_brake : response time (s) and braking deceleration (m/s²) of eq. 5.4.
    min_effective_distance : candidates with a shorter effective distance are infeasible.
    stand_off : how far short of a keypoint the flight stops (use ``η``), metres.
    """
    px = np.asarray(pixels, dtype=np.float64)
    P = np.asarray(points_camera, dtype=np.float64)
    if px.shape[0] != P.shape[0]:
        raise DataError(f"pixels and points differ in count: {px.shape[0]} vs {P.shape[0]}")
    rho = np.linalg.norm(px - K[:2, 2], axis=1)
    depth = P[:, 2]
    d_obs = np.linalg.norm(P, axis=1) - expected_error
    d_eff = effective_distance(d_obs, dt, a_brake)
    if radius == "clearance":
        r = clearance_radius(P, flight_lengths(P, np.inf, stand_off))
    elif radius == "keypoint":
        if size_px is None:
            raise DataError("radius='keypoint' needs the keypoint sizes (size_px)")
        r = 0.5 * np.asarray(size_px, dtype=np.float64) * depth / K[0, 0]
    else:
        raise DataError(f"unknown radius {radius!r}: expected 'clearance' or 'keypoint'")
    r = np.maximum(r, 1e-9)
    return WaypointCandidates(rho, r, d_eff, depth, d_eff >= min_effective_distance)
