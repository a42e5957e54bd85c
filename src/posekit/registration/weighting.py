"""ICP step 3: weighting — how much each accepted pair counts before the robust kernel."""

from __future__ import annotations

import math

import numpy as np

from posekit.errors import ArgumentError
from posekit.registration.config import WeightingConfig

__all__ = ["pair_weights"]


def pair_weights(
    config: WeightingConfig,
    dist: np.ndarray,
    max_distance: float,
    source_normals: np.ndarray | None = None,
    target_normals: np.ndarray | None = None,
) -> np.ndarray | None:
    """Weights ``(K,)`` of the K accepted pairs, or ``None`` for uniform weights (fast path).

    Parameters
    ----------
    config
        The weighting settings.
    dist
        ``(K,)`` pair distances (m).
    max_distance
        Distance (m) at which the ``distance`` weight reaches 0.
    source_normals, target_normals
        ``(K, d)`` unit normals of the paired points, both in the target frame (needed by
        ``normal_compatibility``).

    Returns
    -------
    weights : (K,) ndarray or None
        ``uniform``: ``None`` (all 1). ``distance``: ``1 - dist/max_distance`` clipped to
        [0, 1]. ``normal_compatibility``: ``|n_s · n_t|`` (normal signs are arbitrary), 0 where
        the normals differ by more than ``normal_max_angle``.
    """
    if config.kind == "uniform":
        return None
    if config.kind == "distance":
        return np.clip(1.0 - dist / max_distance, 0.0, 1.0)
    if source_normals is None or target_normals is None:
        raise ArgumentError("normal_compatibility weighting needs source and target normals")
    c = np.abs(np.einsum("ij,ij->i", source_normals, target_normals))
    c[c < math.cos(config.normal_max_angle)] = 0.0
    return c
