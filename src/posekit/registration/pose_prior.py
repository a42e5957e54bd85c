"""A Gaussian prior on the registered pose: the MAP of the pairs and a predicted pose.

:func:`~posekit.registration.icp.icp_3d` with ``prior=PosePrior(...)`` minimises

    Σ w (pair residual)²  +  e(T)ᵀ Λ e(T),     e(T) = log(T_priorᵀ⁻¹ · T)  (the source frame)

so along directions the pairs do not constrain (a flat plane: yaw, x, y) the pose stays at the
prior, and elsewhere the pairs win by their weight.  ``Λ`` is in the units of the pair cost:
with pair residuals of standard deviation ``σ_pair`` (m) and unit weights, a prior of
covariance ``Σ`` enters as ``Λ = σ_pair² Σ⁻¹`` (:meth:`PosePrior.from_sigmas`).

The Gauss–Newton strategies add ``JᵀΛJ`` and ``JᵀΛe`` to their normal equations, where
``J = Ad(T⁻¹)`` maps the loop's left increment ``δ = (ρ, φ)`` (target frame) to the right
perturbation of ``e`` (source frame), to first order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from posekit.errors import DataError
from posekit.geometry.se3 import se3_inverse, se3_log

__all__ = ["PosePrior"]


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


@dataclass(frozen=True, kw_only=True)
class PosePrior:
    """A Gaussian prior on ``T_target_source``.

    Attributes
    ----------
    T_target_source
        ``(4, 4)`` the prior's pose of the source in the target frame.
    information
        ``(6, 6)`` information of ``e = log(T_prior⁻¹ T)`` in the source frame, order
        ``[ρ, φ]`` (m, rad), in the units of the weighted pair cost (``σ_pair² Σ⁻¹``).
    """

    T_target_source: np.ndarray
    information: np.ndarray

    def __post_init__(self) -> None:
        T = np.asarray(self.T_target_source, dtype=np.float64)
        L = np.asarray(self.information, dtype=np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise DataError(f"PosePrior.T_target_source must be a finite (4, 4) pose, got shape {T.shape}")
        if L.shape != (6, 6) or not np.isfinite(L).all() or np.abs(L - L.T).max() > 1e-9 * max(1.0, np.abs(L).max()):
            raise DataError(f"PosePrior.information must be a finite symmetric (6, 6) matrix, got shape {L.shape}")
        if np.linalg.eigvalsh(L).min() < -1e-9 * max(1.0, np.abs(L).max()):
            raise DataError("PosePrior.information must be positive semi-definite")
        object.__setattr__(self, "T_target_source", T)
        object.__setattr__(self, "information", L)

    @classmethod
    def from_sigmas(cls, T_target_source: np.ndarray, sigmas: np.ndarray, pair_sigma: float) -> PosePrior:
        """A diagonal prior from standard deviations.

        Parameters
        ----------
        T_target_source
            ``(4, 4)`` the prior pose.
        sigmas
            ``(6,)`` standard deviations of ``[ρx, ρy, ρz, φx, φy, φz]`` in the source frame
            (m, rad); 0 leaves that direction free (no information).
        pair_sigma
            Standard deviation of one pair residual (m), the unit of the pair cost.
        """
        s = np.asarray(sigmas, dtype=np.float64).reshape(6)
        if not (np.isfinite(s).all() and (s >= 0).all() and pair_sigma > 0):
            raise DataError(f"prior sigmas must be >= 0 and pair_sigma > 0, got {s!r}, {pair_sigma!r}")
        info = np.where(s > 0, (pair_sigma / np.where(s > 0, s, 1.0)) ** 2, 0.0)
        return cls(T_target_source=T_target_source, information=np.diag(info))

    def normal_terms(self, T: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """``(H, g, cost)`` of the prior at pose ``T`` in the loop's left-increment coordinates.

        ``H = JᵀΛJ`` (6, 6), ``g = JᵀΛe`` (6,), ``cost = eᵀΛe``, ``J = Ad(T⁻¹)``.
        """
        e = se3_log(se3_inverse(self.T_target_source) @ T)
        Ti = se3_inverse(T)
        R, t = Ti[:3, :3], Ti[:3, 3]
        J = np.zeros((6, 6))
        J[:3, :3] = R
        J[:3, 3:] = _skew(t) @ R
        J[3:, 3:] = R
        JL = J.T @ self.information
        return JL @ J, JL @ e, float(e @ self.information @ e)
