"""icp_2d / icp_3d validate the initial guess: a rotation block that is not a rotation is a DataError."""

from __future__ import annotations

import math

import numpy as np
import pytest

from posekit.errors import DataError
from posekit.registration import icp_2d, icp_3d


def _cloud(dim: int) -> np.ndarray:
    rng = np.random.default_rng(1)
    return rng.uniform(-3.0, 3.0, (200, dim))


@pytest.mark.parametrize("T0", [
    np.diag([1.0, -1.0, 1.0]),  # a reflection (det -1)
    np.array([[1.0, 0.01, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),  # sheared
    np.diag([1.001, 1.0, 1.0]),  # scaled
])
def test_icp_2d_rejects_a_rotation_block_that_is_not_a_rotation(T0):
    pts = _cloud(2)
    with pytest.raises(DataError, match="not a rotation matrix"):
        icp_2d(pts, pts, T0)


def test_icp_accepts_rotations_within_rounding():
    """A rotation off by 1e-9 (rounding in a chain of poses) is accepted, in 2D and 3D."""
    th = 0.3
    c, s = math.cos(th) * (1 + 1e-9), math.sin(th)
    pts = _cloud(2)
    T0 = np.array([[c, -s, 0.1], [s, c, 0.0], [0.0, 0.0, 1.0]])
    assert icp_2d(pts, pts, T0).T_target_source.shape == (3, 3)  # no DataError
    T3 = np.eye(4)
    T3[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    pts3 = _cloud(3)
    assert icp_3d(pts3, pts3, T3, None).T_target_source.shape == (4, 4)
    with pytest.raises(DataError, match="not a rotation matrix"):
        icp_3d(pts3, pts3, np.diag([1.0, 1.0, -1.0, 1.0]), None)
