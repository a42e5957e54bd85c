"""3D ICP on the small_gicp LiDAR pair (real outdoor scans) and on synthetic cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from posekit.config import load_config
from posekit.errors import DataError
from posekit.registration import IcpConfig, build_target, icp_3d

# The settings the bench uses for the real pair: 0.1 m voxels on the source, 0.05 m on the
# target (normals need dense, planar neighbourhoods on a rotating LiDAR), point-to-plane.
PAIR_CONFIG = {"preprocess": {"voxel_size": 0.1, "target_voxel_size": 0.05}, "search": {"max_distance": 1.0},
               "minimizer": {"kernel": "none"}, "covariance": {"enabled": False}}


def _errors(T_est, T_ref):
    E = np.linalg.inv(T_ref) @ T_est
    return float(np.linalg.norm(E[:3, 3])), math.degrees(np.linalg.norm(Rotation.from_matrix(E[:3, :3]).as_rotvec()))


def test_small_gicp_pair_within_2cm_and_0p1deg(shared_data):
    from posekit.io.ply import read_ply_cloud

    src = read_ply_cloud(shared_data("lidar3d/pair_small_gicp/source.ply"))
    tgt = read_ply_cloud(shared_data("lidar3d/pair_small_gicp/target.ply"))
    T_ref = np.loadtxt(shared_data("lidar3d/pair_small_gicp/T_target_source.txt"))
    res = icp_3d(src, tgt, None, load_config(IcpConfig, PAIR_CONFIG))
    assert res, res.reason
    et, er = _errors(res.T_target_source, T_ref)
    assert et < 0.02 and er < 0.1, (et, er)
    # the reference is ~0.5 m / 0.7° away from the identity we started from
    assert _errors(np.eye(4), T_ref)[0] > 0.4


def test_small_gicp_pair_gicp_metric(shared_data):
    """Our GICP at small_gicp's 0.1 m voxels and stop rule lands within 1 mm / 0.005° of the
    reference: small_gicp's own GICP, which likely produced the reference, is at 0.18 mm /
    0.0009° (``bench/icp.py``), ours at 0.18 mm / 0.0009° since every point's covariance is
    plane-regularised as in small_gicp (gating them by planarity left 3.0 mm / 0.043°)."""
    from posekit.io.ply import read_ply_cloud

    src = read_ply_cloud(shared_data("lidar3d/pair_small_gicp/source.ply"))
    tgt = read_ply_cloud(shared_data("lidar3d/pair_small_gicp/target.ply"))
    T_ref = np.loadtxt(shared_data("lidar3d/pair_small_gicp/T_target_source.txt"))
    cfg = load_config(IcpConfig, {"metric": "gicp", "preprocess": {"voxel_size": 0.1}, "search": {"max_distance": 1.0},
                                  "minimizer": {"kernel": "none"},
                                  "convergence": {"translation_tol": 1e-3, "rotation_tol": math.radians(0.1)}})
    res = icp_3d(src, tgt, None, cfg)
    assert res and res.covariance is None, res.reason
    et, er = _errors(res.T_target_source, T_ref)
    assert et < 0.001 and er < 0.005, (et, er)


@pytest.mark.parametrize("metric", ["point_to_plane", "point_to_point", "gicp"])
def test_exact_recovery_3d_synthetic_room(rng, metric):
    # points on the 6 faces of a 6 x 4 x 3 m box plus a tilted panel
    faces = []
    for axis, val in [(0, 0), (0, 6), (1, 0), (1, 4), (2, 0), (2, 3)]:
        p = rng.uniform([0, 0, 0], [6, 4, 3], (1500, 3))
        p[:, axis] = val
        faces.append(p)
    uv = rng.uniform(0, 1, (800, 2))
    faces.append(np.column_stack([2 + uv[:, 0], 1 + uv[:, 1], 0.5 + 0.5 * uv[:, 0]]))
    room = np.vstack(faces)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.02, -0.03, 0.1]).as_matrix()
    T[:3, 3] = [0.15, -0.1, 0.05]
    source = (room - T[:3, 3]) @ T[:3, :3]
    cfg = load_config(IcpConfig, {"metric": metric, "minimizer": {"kernel": "none"},
                                  "convergence": {"max_iterations": 100}})
    res = icp_3d(source, build_target(room, dim=3, config=cfg), None, cfg)
    assert res, res.reason
    et, er = _errors(res.T_target_source, T)
    assert et < 1e-6 and er < 1e-5
    if metric == "point_to_plane":
        assert res.covariance.shape == (6, 6) and np.all(np.linalg.eigvalsh(res.covariance) > 0)


def test_bad_3d_input():
    with pytest.raises(DataError, match=r"shape \(N, 3\)"):
        icp_3d(np.zeros((20, 2, 2)), np.zeros((20, 3)))
    with pytest.raises(DataError, match=r"expected shape \(4, 4\)"):
        icp_3d(np.random.default_rng(1).normal(size=(50, 3)), np.random.default_rng(2).normal(size=(50, 3)), np.eye(3))
