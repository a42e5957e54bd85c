"""Drawing of results onto images (presentation only; used by the CLI)."""

from __future__ import annotations

import numpy as np

from posekit.errors import DataError

__all__ = ["draw_obstacles", "draw_signs", "encode_png"]


def _bgr(image: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()


def draw_obstacles(image: np.ndarray, pixels: np.ndarray, distance: np.ndarray, *, valid: np.ndarray | None = None,
                   waypoint_px: np.ndarray | None = None, path_px: np.ndarray | None = None,
                   label_every: int = 8, max_distance: float = 8.0) -> np.ndarray:
    """Keypoints coloured by distance (red near, blue far), some labelled in metres, the chosen
    waypoint as a green ring and the path as a green polyline.  Returns a new BGR image."""
    import cv2

    out = _bgr(image)
    valid = np.ones(len(pixels), bool) if valid is None else valid
    order = np.argsort(distance)
    for rank, i in enumerate(order):
        p = (round(float(pixels[i][0])), round(float(pixels[i][1])))
        if not valid[i] or not np.isfinite(distance[i]):
            cv2.drawMarker(out, p, (128, 128, 128), cv2.MARKER_TILTED_CROSS, 5, 1)
            continue
        s = float(np.clip(distance[i] / max_distance, 0, 1))
        colour = (int(255 * s), 0, int(255 * (1 - s)))
        cv2.circle(out, p, 3, colour, -1)
        if rank % label_every == 0:
            cv2.putText(out, f"{distance[i]:.2f}", (p[0] + 4, p[1] - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.35, colour, 1)
    if path_px is not None and len(path_px) > 1:
        pts = np.round(path_px[np.isfinite(path_px).all(axis=1)]).astype(np.int32)
        cv2.polylines(out, [pts.reshape(-1, 1, 2)], False, (0, 200, 0), 2)
    if waypoint_px is not None and np.all(np.isfinite(waypoint_px)):
        cv2.circle(out, (round(float(waypoint_px[0])), round(float(waypoint_px[1]))), 10, (0, 255, 0), 2)
    return out


def draw_signs(image: np.ndarray, detections) -> np.ndarray:
    """Stereo pairs of each detected sign and its range label."""
    import cv2

    out = _bgr(image)
    for det in detections:
        for p in det.pixels_left:
            cv2.circle(out, (int(p[0]), int(p[1])), 3, (0, 200, 255), 1)
        x0, y0 = det.pixels_left.min(axis=0).astype(int)
        x1, y1 = det.pixels_left.max(axis=0).astype(int)
        cv2.rectangle(out, (x0, y0), (x1, y1), (0, 200, 0), 1)
        z, sz = det.position_camera[2], np.sqrt(det.covariance_camera[2, 2])
        cv2.putText(out, f"{det.name} {z:.2f}+-{sz:.2f} m", (x0, max(y0 - 5, 10)), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (0, 200, 0), 1)
    return out


def encode_png(image: np.ndarray) -> bytes:
    """PNG bytes of an image (for atomic writing)."""
    import cv2

    ok, buf = cv2.imencode(".png", image)
    if not ok:  # pragma: no cover - OpenCV always encodes uint8 images
        raise DataError("PNG encoding failed")
    return buf.tobytes()
