"""The design's linear model of obstacle position from two images (its equations 3.5–3.14).

Assumptions of the model: level flight (no roll or pitch), the camera looks along the body x
axis, only the yaw differs between the two views; the camera positions are known.  Image
coordinates are measured from the principal point with ``x̃ = (u − c_x)·d_x`` (right) and
``ỹ = (c_y − v)·d_y`` (up); the focal lengths are ``f_x·d_x`` and ``f_y·d_y`` (the pixel size
``d`` cancels, so it defaults to 1 and everything is in pixels).

With ``a_i = cos ψ_i`` and ``b_i = sin ψ_i`` (ψ the REP-103 yaw; the design writes
``b = −sin α`` for its clockwise angle α) the three equations (3.9), (3.10), (3.13)

    f_x b_1 ỹ_1 x_o − f_x a_1 ỹ_1 y_o − f_y x̃_1 z_o = f_x b_1 x_1 ỹ_1 − f_x a_1 y_1 ỹ_1 − f_y x̃_1 z_1
    (the same for view 2)
    x_o (a_1 ỹ_1 − a_2 ỹ_2) + y_o (b_1 ỹ_1 − b_2 ỹ_2) = f_y (z_2 − z_1) + a_1 x_1 ỹ_1 − a_2 x_2 ỹ_2 + b_1 y_1 ỹ_1 − b_2 y_2 ỹ_2

form ``A x = B``, solved by LU with partial pivoting (LAPACK ``getrf``/``getrs``).  ``A`` is
singular when a keypoint lies at the camera's height (ỹ = 0: the vertical equations vanish) or
when the two views do not separate it (zero baseline, a point on the line of motion); such
points are returned marked invalid with the reason.

**Degeneracy of the design's system for straight-ahead motion.**  When the camera moves along
its optical axis with the same yaw (the design's experiment), a point keeps its image direction
``x̃/ỹ`` from the principal point, so rows (3.9) and (3.10) are proportional and ``A`` has rank
2 for *every* keypoint: only the forward coordinate is determined (by row 3.13), the lateral
position is not.  The design subtracted (3.12) from (3.11) and so discarded the one equation
that fixes it.  ``method="full"`` keeps (3.11) and (3.12) as two rows and solves the 4 × 3
system by least squares (QR), which is well posed for forward motion; ``method="design"`` is
the design's 3 × 3 LU and reports such systems as singular.

Undistort the pixels first (:func:`posekit.vision.calibration.undistort_pixels`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from posekit.errors import DataError

__all__ = ["LinearObstacleResult", "design_system", "full_system", "solve_design_model"]


@dataclass(frozen=True, kw_only=True)
class LinearObstacleResult:
    """Per-keypoint solutions of the design's model.

    Attributes
    ----------
    points_world : (N, 3) obstacle points ``(x_o, y_o, z_o)``, metres (NaN where invalid).
    distance : (N,) Euclidean distance from the second camera position, metres.
    condition : (N,) 2-norm condition number of ``A``.
    valid : (N,) bool.  reason : (N,) str, empty where valid.
    """

    points_world: np.ndarray
    distance: np.ndarray
    condition: np.ndarray
    valid: np.ndarray
    reason: np.ndarray


def design_system(
    pixels1: np.ndarray, pixels2: np.ndarray, K: np.ndarray, position1: np.ndarray, position2: np.ndarray,
    yaw1: float, yaw2: float, *, pixel_size: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """The matrices ``A`` (N, 3, 3) and ``B`` (N, 3) of equation 3.14 for N matched keypoints.

    Parameters
    ----------
    pixels1, pixels2 : (N, 2) undistorted pixels in image 1 and 2.
    K : (3, 3) camera matrix (pixels).
    position1, position2 : (3,) camera positions, world frame, metres.
    yaw1, yaw2 : headings (rad, REP-103, about z).
    pixel_size : metres per pixel (``d_x = d_y``); the solution does not depend on it.
    """
    p1 = np.asarray(pixels1, dtype=np.float64).reshape(-1, 2)
    p2 = np.asarray(pixels2, dtype=np.float64).reshape(-1, 2)
    if p1.shape != p2.shape:
        raise DataError(f"pixels1 and pixels2 must have the same shape, got {p1.shape} and {p2.shape}")
    fx, fy = K[0, 0] * pixel_size, K[1, 1] * pixel_size
    cx, cy = K[0, 2], K[1, 2]
    xt1, yt1 = (p1[:, 0] - cx) * pixel_size, (cy - p1[:, 1]) * pixel_size
    xt2, yt2 = (p2[:, 0] - cx) * pixel_size, (cy - p2[:, 1]) * pixel_size
    a1, b1, a2, b2 = np.cos(yaw1), np.sin(yaw1), np.cos(yaw2), np.sin(yaw2)
    x1, y1, z1 = np.asarray(position1, dtype=np.float64)
    x2, y2, z2 = np.asarray(position2, dtype=np.float64)
    N = len(p1)
    A = np.zeros((N, 3, 3))
    A[:, 0] = np.column_stack([fx * b1 * yt1, -fx * a1 * yt1, -fy * xt1])  # c1 c2 c3
    A[:, 1] = np.column_stack([fx * b2 * yt2, -fx * a2 * yt2, -fy * xt2])  # c4 c5 c6
    A[:, 2] = np.column_stack([a1 * yt1 - a2 * yt2, b1 * yt1 - b2 * yt2, np.zeros(N)])  # c7 c8 c9
    B = np.column_stack([
        fx * b1 * x1 * yt1 - fx * a1 * y1 * yt1 - fy * xt1 * z1,
        fx * b2 * x2 * yt2 - fx * a2 * y2 * yt2 - fy * xt2 * z2,
        fy * (z2 - z1) + a1 * x1 * yt1 - a2 * x2 * yt2 + b1 * y1 * yt1 - b2 * y2 * yt2,
    ])
    return A, B


def full_system(
    pixels1: np.ndarray, pixels2: np.ndarray, K: np.ndarray, position1: np.ndarray, position2: np.ndarray,
    yaw1: float, yaw2: float, *, pixel_size: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """``A`` (N, 4, 3) and ``B`` (N, 4): rows (3.9), (3.10), (3.11), (3.12) of the design."""
    A3, B3 = design_system(pixels1, pixels2, K, position1, position2, yaw1, yaw2, pixel_size=pixel_size)
    p1 = np.asarray(pixels1, dtype=np.float64).reshape(-1, 2)
    p2 = np.asarray(pixels2, dtype=np.float64).reshape(-1, 2)
    fy, cy = K[1, 1] * pixel_size, K[1, 2]
    x1, y1, z1 = np.asarray(position1, dtype=np.float64)
    x2, y2, z2 = np.asarray(position2, dtype=np.float64)
    N = len(p1)
    A = np.zeros((N, 4, 3))
    B = np.zeros((N, 4))
    A[:, :2], B[:, :2] = A3[:, :2], B3[:, :2]
    for row, yt, a, b, xc, yc, zc in ((2, (cy - p1[:, 1]) * pixel_size, np.cos(yaw1), np.sin(yaw1), x1, y1, z1),
                                      (3, (cy - p2[:, 1]) * pixel_size, np.cos(yaw2), np.sin(yaw2), x2, y2, z2)):
        # (ỹ/f_y)[a (x_o - x_i) + b (y_o - y_i)] = z_o - z_i, multiplied by f_y
        A[:, row] = np.column_stack([a * yt, b * yt, -fy * np.ones(N)])
        B[:, row] = a * xc * yt + b * yc * yt - fy * zc
    return A, B


def solve_design_model(
    pixels1: np.ndarray, pixels2: np.ndarray, K: np.ndarray, position1: np.ndarray, position2: np.ndarray,
    yaw1: float = 0.0, yaw2: float = 0.0, *, method: str = "design", max_condition: float = 1e7,
    pixel_size: float = 1.0,
) -> LinearObstacleResult:
    """Solve the design's model for every keypoint; flag singular or ill-conditioned systems.

    Parameters
    ----------
    method : ``"design"`` (eq. 3.14, 3 × 3, LU) or ``"full"`` (4 × 3 least squares, see the
        module notes).
    max_condition : systems whose condition number (in the scaled form, rows of unit norm)
        exceeds this are marked ``singular system``.
    Other parameters as :func:`design_system`.

    Raises
    ------
    DataError
        When the two camera positions coincide (zero baseline): every system is singular.
    """
    from scipy.linalg import lu_factor, lu_solve

    pos1 = np.asarray(position1, dtype=np.float64)
    pos2 = np.asarray(position2, dtype=np.float64)
    if np.linalg.norm(pos2 - pos1) < 1e-9:
        raise DataError("camera positions of image 1 and 2 are identical (zero baseline): the design's model is singular")
    if method == "design":
        A, B = design_system(pixels1, pixels2, K, pos1, pos2, yaw1, yaw2, pixel_size=pixel_size)
    elif method == "full":
        A, B = full_system(pixels1, pixels2, K, pos1, pos2, yaw1, yaw2, pixel_size=pixel_size)
    else:
        raise DataError(f"unknown method {method!r}: expected 'design' or 'full'")
    N = A.shape[0]
    # Row equilibration only changes the condition number estimate, not the solution.
    scale = np.linalg.norm(A, axis=2)
    scale = np.where(scale > 0, scale, 1.0)
    As = A / scale[:, :, None]
    Bs = B / scale
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        cond = np.linalg.cond(As) if N else np.zeros(0)
    cond = np.where(np.isfinite(cond), cond, np.inf)
    X = np.full((N, 3), np.nan)
    reason = np.full(N, "", dtype=object)
    for i in range(N):
        if cond[i] > max_condition:
            reason[i] = "singular system"
            continue
        if method == "design":
            lu, piv = lu_factor(As[i], check_finite=False)
            X[i] = lu_solve((lu, piv), Bs[i], check_finite=False)
        else:
            q, r = np.linalg.qr(As[i])
            X[i] = np.linalg.solve(r, q.T @ Bs[i])
    # points behind the second camera are not obstacles in front of it
    fwd = np.array([np.cos(yaw2), np.sin(yaw2), 0.0])
    ahead = (X - pos2) @ fwd
    behind = np.isfinite(ahead) & (ahead <= 0)
    reason[behind] = "behind camera"
    valid = reason == ""
    dist = np.linalg.norm(X - pos2, axis=1)
    return LinearObstacleResult(points_world=X, distance=dist, condition=cond, valid=valid, reason=reason.astype(str))
