"""ICP + odometry fused by Covariance Intersection (the service-robot design, ``designs/002``).

Both the scan matcher and the wheels measure the motion between two scans, as a relative pose
``[dx, dy, dθ]`` in the robot frame at the earlier scan.  Their errors are correlated in ways
nobody models (the ICP initial guess *is* the odometry; the local map was built with earlier
fused poses), so they are fused by Covariance Intersection, which is consistent whatever that
correlation is (:func:`posekit.fusion.covariance_intersection`).

:func:`relative_covariance_from_icp` converts the ICP covariance (Censi, of the left increment
``T ← exp(δ) T`` in the target frame, see :mod:`posekit.registration.covariance`) into the
covariance of the relative pose used here.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from posekit.fusion.intersection import Method, covariance_intersection
from posekit.geometry.so2 import wrap_angle

__all__ = ["fuse_increments", "relative_covariance_from_icp"]


def relative_covariance_from_icp(cov_left: ArrayLike, T_target_source: ArrayLike,
                                 T_target_reference: ArrayLike | None = None) -> NDArray[np.float64]:
    """Covariance of ``r = T_target_reference⁻¹ T_target_source`` as ``[x, y, θ]`` of ``r``.

    Parameters
    ----------
    cov_left
        ``(3, 3)`` ICP covariance of the left increment ``δ = (δx, δy, δθ)``
        (``T ← exp(δ) T``, rotation about the target-frame origin), m² / rad².
    T_target_source
        ``(3, 3)`` the registered pose of the source in the target frame.
    T_target_reference
        ``(3, 3)`` the (fixed) pose the relative motion is measured from, in the target frame
        (the previous scan's pose for scan-to-map; ``None``: identity, scan-to-scan).
    """
    T = np.asarray(T_target_source, dtype=np.float64)
    tx, ty = T[0, 2], T[1, 2]
    # pose [x, y, θ] of exp(δ) T to first order: t + δθ·(−t_y, t_x) + δxy, θ + δθ
    G = np.array([[1.0, 0.0, -ty], [0.0, 1.0, tx], [0.0, 0.0, 1.0]])
    H = np.eye(3)
    if T_target_reference is not None:
        R = np.asarray(T_target_reference, dtype=np.float64)[:2, :2]
        H[:2, :2] = R.T
    M = H @ G
    P = M @ np.asarray(cov_left, dtype=np.float64) @ M.T
    return 0.5 * (P + P.T)


def fuse_increments(z_icp: ArrayLike, P_icp: ArrayLike, z_odom: ArrayLike, P_odom: ArrayLike,
                    method: Method = "det") -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """CI fusion of two relative-pose measurements ``[dx, dy, dθ]`` of the same motion.

    The odometry angle is wrapped to within π of the ICP angle before fusing and the fused
    angle wrapped to [−π, π).

    Returns
    -------
    z : (3,) fused increment; P : (3, 3) its covariance; omega : the weight of the ICP estimate.
    """
    a = np.asarray(z_icp, dtype=np.float64).copy()
    b = np.asarray(z_odom, dtype=np.float64).copy()
    b[2] = a[2] + wrap_angle(b[2] - a[2])
    x, P, omega = covariance_intersection(a, np.asarray(P_icp, dtype=np.float64), b,
                                          np.asarray(P_odom, dtype=np.float64), method=method)
    x[2] = wrap_angle(x[2])
    return x, P, omega
