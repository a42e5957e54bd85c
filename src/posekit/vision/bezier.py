"""Bézier paths (design eq. 5.10) from the current position to the chosen waypoint."""

from __future__ import annotations

from math import comb
from typing import cast

import numpy as np

from posekit.errors import DataError

__all__ = ["avoidance_control_points", "bezier_curve", "bezier_derivative"]


def _parameters(tau: np.ndarray | int) -> np.ndarray:
    """``(T,)`` curve parameters: ``tau`` itself, or that many evenly spaced in [0, 1] for a count."""
    if np.isscalar(tau):  # numpy's isscalar narrows to its scalar types, which leave out int
        return np.linspace(0.0, 1.0, cast(int, tau))
    return np.asarray(tau, dtype=np.float64)


def bezier_curve(control_points: np.ndarray, tau: np.ndarray | int = 50) -> np.ndarray:
    """Points of the Bézier curve ``q(τ) = Σ C(n,i) τ^i (1−τ)^(n−i) p_i``.

    Parameters
    ----------
    control_points : (n+1, D) control points.
    tau : (T,) parameters in [0, 1], or a count of evenly spaced samples.

    Returns
    -------
    (T, D) curve points.
    """
    P = np.asarray(control_points, dtype=np.float64)
    if P.ndim != 2 or len(P) < 2:
        raise DataError(f"a Bézier curve needs (n+1, D) control points with n >= 1, got shape {P.shape}")
    t = _parameters(tau)
    n = len(P) - 1
    basis = np.stack([comb(n, i) * t**i * (1 - t) ** (n - i) for i in range(n + 1)], axis=1)
    return basis @ P


def bezier_derivative(control_points: np.ndarray, tau: np.ndarray | int = 50) -> np.ndarray:
    """(T, D) derivative dq/dτ: the degree n−1 curve on the points ``n (p_{i+1} − p_i)``."""
    P = np.asarray(control_points, dtype=np.float64)
    t = _parameters(tau)
    D = (len(P) - 1) * np.diff(P, axis=0)
    if len(D) == 1:
        return np.repeat(D, len(t), axis=0)
    return bezier_curve(D, t)


def avoidance_control_points(start: np.ndarray, heading: np.ndarray, waypoint: np.ndarray, *, lead: float = 0.3) -> np.ndarray:
    """Cubic control points leaving ``start`` along ``heading`` and arriving at ``waypoint``.

    Parameters
    ----------
    start, waypoint : (D,) positions, metres.  heading : (D,) current direction of motion.
    lead : fraction of the start–waypoint distance used for the tangent handles.

    Returns
    -------
    (4, D) control points: start, start + lead·L·heading, waypoint − lead·L·heading, waypoint.
    """
    s = np.asarray(start, dtype=np.float64)
    w = np.asarray(waypoint, dtype=np.float64)
    h = np.asarray(heading, dtype=np.float64)
    if np.linalg.norm(h) == 0:
        raise DataError("heading must be a non-zero vector")
    h = h / np.linalg.norm(h)
    L = np.linalg.norm(w - s)
    return np.stack([s, s + lead * L * h, w - lead * L * h, w])
