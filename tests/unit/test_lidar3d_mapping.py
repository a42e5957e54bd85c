"""3D keyframes, loop gating, loop verification, the max-mixture graph and the trajectory correction
(posekit.slam.lidar3d_*), on small synthetic clouds and graphs with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from posekit.errors import ConfigError, DataError
from posekit.geometry.se3 import (
    se3_exp,
    se3_from_rotation_translation,
    se3_inverse,
    se3_log,
    transform_points,
)
from posekit.geometry.so3 import so3_exp
from posekit.slam.lidar3d_config import Lidar3dMappingConfig
from posekit.slam.lidar3d_keyframes import (
    Keyframe,
    build_keyframes,
    odometry_information,
    select_keyframes,
    submap_cloud,
)
from posekit.slam.lidar3d_loops import LoopCandidate, gate_radius, loop_candidates, verify_loop
from posekit.slam.lidar3d_mapping import LoopEdge, build_pose_graph, correct_trajectory, solve_graph


def _pose(x: float, y: float = 0.0, yaw: float = 0.0, z: float = 0.0) -> np.ndarray:
    return se3_from_rotation_translation(so3_exp([0.0, 0.0, yaw]), [x, y, z])


def _scene(rng: np.random.Generator) -> np.ndarray:
    """A 40 × 40 m yard: ground, four walls of different lengths, boxes (world frame, m)."""
    g = rng.uniform(-20, 20, size=(6000, 2))
    parts = [np.column_stack([g, rng.normal(0, 0.01, len(g))])]
    for (x0, y0, x1, y1) in [(-20, 15, 12, 15), (-18, -12, 20, -12), (18, -12, 18, 9), (-15, -10, -15, 4)]:
        t = rng.uniform(0, 1, 1500)
        parts.append(np.column_stack([x0 + t * (x1 - x0), y0 + t * (y1 - y0), rng.uniform(0, 3, 1500)]))
    for cx, cy, s in [(3, 4, 1.0), (-6, -3, 1.5), (9, -5, 0.8), (-2, 9, 1.2)]:
        f = rng.uniform(-s, s, size=(600, 2))
        parts.append(np.column_stack([cx + f[:, 0], cy + s * np.sign(rng.uniform(-1, 1, 600)), 0.5 + 0 * f[:, 1]]))
        parts.append(np.column_stack([cx + s * np.sign(rng.uniform(-1, 1, 600)), cy + f[:, 0], rng.uniform(0, 2 * s, 600)]))
    return np.concatenate(parts)


def test_keyframes_every_n_metres_or_degrees_skip_unregistered_scans():
    poses = np.stack([_pose(0.5 * k) for k in range(21)])
    usable = np.ones(21, dtype=bool)
    assert select_keyframes(poses, usable, 2.0, math.radians(15)).tolist() == [0, 5, 10, 15, 20]
    usable[5] = False  # a failed registration never becomes a keyframe: the next scan does
    assert select_keyframes(poses, usable, 2.0, math.radians(15)).tolist() == [0, 6, 11, 16]
    turn = np.stack([_pose(0.0, yaw=math.radians(4 * k)) for k in range(10)])  # a turn in place
    assert select_keyframes(turn, np.ones(10, bool), 2.0, math.radians(15)).tolist() == [0, 4, 8]
    with pytest.raises(DataError, match="no registered scan"):
        select_keyframes(poses, np.zeros(21, bool), 2.0, 1.0)


def test_submap_is_the_nearby_scans_in_the_keyframe_frame():
    rng = np.random.default_rng(0)
    world = _scene(rng)
    poses = np.stack([_pose(0.5 * k, yaw=0.02 * k) for k in range(11)])
    scans = [transform_points(se3_inverse(T), world[rng.choice(len(world), 3000, replace=False)]) for T in poses]
    cfg = Lidar3dMappingConfig(submap_scans=2, submap_distance=5.0, submap_voxel=0.2)
    usable = np.ones(11, dtype=bool)
    dist = 0.5 * np.arange(11.0)
    cloud = submap_cloud(scans, poses, usable, dist, 5, cfg)
    # every submap point, moved back to the world, lies on the scene (within a voxel)
    d, _ = cKDTree(world).query(transform_points(poses[5], cloud))
    assert np.percentile(d, 95) < 0.2
    # five scans of 3000 points at 0.2 m voxels: more than one scan's worth, and fewer than five
    single = submap_cloud(scans, poses, usable, dist, 5, Lidar3dMappingConfig(submap_scans=0, submap_voxel=0.2))
    assert len(single) < len(cloud) < 5 * len(single)
    kfs = build_keyframes(scans, np.arange(11.0), poses, usable, Lidar3dMappingConfig(keyframe_translation=1.2))
    assert [k.scan for k in kfs] == [0, 3, 6, 9] and [k.number for k in kfs] == [0, 1, 2, 3]
    assert kfs[2].distance == pytest.approx(3.0)


def test_odometry_information_per_metre_model_with_floors():
    cfg = Lidar3dMappingConfig(odom_sigma_translation=0.01, odom_sigma_rotation=0.001,
                               odom_min_sigma_translation=0.02, odom_min_sigma_rotation=0.002)
    info = odometry_information(10.0, cfg)  # 0.1 m and 0.01 rad per component
    assert np.allclose(np.diag(info), [100.0] * 3 + [1e4] * 3)
    info = odometry_information(0.5, cfg)  # floors: 0.02 m, 0.002 rad
    assert np.allclose(np.diag(info), [2500.0] * 3 + [250000.0] * 3)


def test_candidate_gate_grows_with_the_path_and_respects_the_separation():
    cfg = Lidar3dMappingConfig(loop_drift_rate=0.02, loop_gate_sigmas=3.0, loop_base_radius=2.0,
                               loop_max_radius=15.0, loop_min_separation=30.0, loop_max_candidates=2)
    assert gate_radius(100.0, cfg) == pytest.approx(2.0 + 3.0 * 2.0)
    assert gate_radius(1000.0, cfg) == pytest.approx(15.0)  # capped: the submaps must overlap
    # a circle of radius 10 m, keyframes every 2 m, and one more lap drifted 3 m sideways
    s = np.arange(0, 2 * np.pi * 10 + 12, 2.0)
    pos = np.column_stack([10 * np.cos(s / 10), 10 * np.sin(s / 10), np.zeros_like(s)])
    pos[s > 2 * np.pi * 10] += [0.0, 3.0, 0.0]
    j = len(s) - 1  # 74 m along; the keyframe at 12 m is 3.06 m away (gate 2 + 3 * 0.02 * 62 = 5.7 m)
    cands = loop_candidates(pos, s, j, cfg)
    assert [c.i for c in cands] == [6, 7]  # the two nearest, nearest first
    assert cands[0].separation == pytest.approx(s[j] - s[6]) and cands[0].distance <= cands[1].distance
    assert cands[0].gate == pytest.approx(2.0 + 0.06 * (s[j] - s[6]))
    # the same keyframe 3 m off but only 20 m of path later: too close along the path to be a loop
    assert loop_candidates(pos[:11], s[:11], 10, cfg) == []


def _clouds(rng, T_i_j: np.ndarray):
    world = _scene(rng)
    T_w_i = _pose(1.0, -2.0, 0.3)
    T_w_j = T_w_i @ T_i_j
    src = transform_points(se3_inverse(T_w_j), world[rng.choice(len(world), 5000, replace=False)])
    tgt = transform_points(se3_inverse(T_w_i), world[rng.choice(len(world), 5000, replace=False)])
    return src + rng.normal(0, 0.01, src.shape), tgt


def test_verify_loop_recovers_the_relative_pose_from_an_off_guess_and_by_yaw_search():
    rng = np.random.default_rng(1)
    T_i_j = _pose(2.0, 1.0, math.radians(20), 0.1)
    src, tgt = _clouds(rng, T_i_j)
    cand = LoopCandidate(i=0, j=9, distance=2.2, gate=5.0, separation=50.0)
    cfg = Lidar3dMappingConfig()
    guess = T_i_j @ se3_exp([0.6, -0.4, 0.0, 0.0, 0.0, math.radians(6)])
    v = verify_loop(cand, src, tgt, guess, cfg)
    err = se3_log(se3_inverse(T_i_j) @ v.T_i_j)
    assert v.verified and not v.yaw_searched and v.fitness > 0.75 and v.rmse < 0.05
    assert np.linalg.norm(err[:3]) < 0.03 and np.degrees(np.linalg.norm(err[3:])) < 0.3
    # a guess turned 120 degrees: the registration alone fails, the yaw search finds it
    far = T_i_j @ se3_exp([0.0, 0.0, 0.0, 0.0, 0.0, math.radians(120)])
    v = verify_loop(cand, src, tgt, far, cfg)
    err = se3_log(se3_inverse(T_i_j) @ v.T_i_j)
    assert v.verified and v.yaw_searched and np.linalg.norm(err[:3]) < 0.03
    # without the yaw search the same guess is rejected, with a reason
    v = verify_loop(cand, src, tgt, far, Lidar3dMappingConfig(verify_yaw_step=0.0))
    assert not v.verified and v.reason


def test_verify_loop_rejects_a_different_place():
    rng = np.random.default_rng(2)
    src, _ = _clouds(rng, _pose(0.0))
    # another yard: the same generator, a different layout (mirrored, shifted walls and boxes)
    other = _scene(np.random.default_rng(7)) * [1.0, -1.0, 1.0] + [4.0, 3.0, 0.0]
    other = other[np.abs(other[:, 2]) > 0.05]  # no shared ground plane either
    other = other[np.random.default_rng(8).choice(len(other), 5000, replace=False)]
    v = verify_loop(LoopCandidate(i=0, j=5, distance=1.0, gate=5.0, separation=40.0), src, other, np.eye(4),
                    Lidar3dMappingConfig())
    assert not v.verified and ("fitness" in v.reason or "rmse" in v.reason or "failed" in v.reason)


def _drifted_lap(n: int = 40, radius: float = 12.0, yaw_drift: float = math.radians(0.15)):  # 1.6 % drift
    """True keyframe poses on a circle, and odometry that turns ``yaw_drift`` too much per step."""
    step = 2 * np.pi / n
    true = np.stack([_pose(radius * math.sin(k * step), radius * (1 - math.cos(k * step)), k * step)
                     for k in range(n + 1)])
    rel = [se3_inverse(true[k]) @ true[k + 1] for k in range(n)]
    odo = [true[0]]
    for r in rel:
        odo.append(odo[-1] @ r @ _pose(0.0, yaw=yaw_drift))
    odo = np.stack(odo)
    dist = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(true[:, :3, 3], axis=0), axis=1))))
    kfs = [Keyframe(number=k, scan=k, time=float(k), T_odom_sensor=odo[k], distance=float(dist[k]),
                    cloud=np.zeros((0, 3))) for k in range(n + 1)]
    return true, odo, kfs


def test_max_mixture_accepts_true_loops_and_rejects_injected_false_ones():
    true, odo, kfs = _drifted_lap()
    cfg = Lidar3dMappingConfig()
    n = len(kfs) - 1
    good = [LoopEdge(i=i, j=n - 2 + i, T_i_j=se3_inverse(true[i]) @ true[n - 2 + i]) for i in range(3)]
    shift = _pose(6.0)  # a corridor-like repeat: the same place 6 m further along
    # five consecutive false loops (they support each other, as a repeated corridor's would) and two lone ones
    bad = [LoopEdge(i=i, j=i + 20, T_i_j=shift @ se3_inverse(true[i]) @ true[i + 20], injected=True)
           for i in (5, 6, 7, 8, 9, 14, 18)]
    graph = build_pose_graph(kfs, good + bad, odo.copy(), cfg)
    assert graph.num_loops == 10 and graph.num_nodes == n + 1
    poses, accepted = solve_graph(graph, cfg)
    assert accepted.tolist() == [True] * 3 + [False] * 7
    before = np.linalg.norm(odo[-1, :3, 3] - true[-1, :3, 3])
    after = np.linalg.norm(poses[-1, :3, 3] - true[-1, :3, 3])
    # 6 degrees of yaw drift over the lap: the three true loops close it from 1.2 m to 1 cm
    assert before > 1.0 and after < 0.02
    assert np.allclose(poses[0], odo[0])  # the first keyframe keeps its pose
    # the same graph with every loop trusted: the false loops pull the map apart
    trusted, acc = solve_graph(graph, Lidar3dMappingConfig(robust="none"))
    assert acc.all() and np.max(np.linalg.norm(trusted[:, :3, 3] - true[:, :3, 3], axis=1)) > 1.0


def test_correct_trajectory_interpolates_the_keyframe_corrections():
    odom = np.stack([_pose(float(k)) for k in range(9)])
    kfs = [Keyframe(number=n, scan=s, time=float(s), T_odom_sensor=odom[s], distance=float(s), cloud=np.zeros((0, 3)))
           for n, s in enumerate([0, 4, 8])]
    unchanged = correct_trajectory(odom, kfs, odom[[0, 4, 8]])
    assert np.allclose(unchanged, odom)
    lift = _pose(0.0, 0.0, 0.0, 1.0)
    opt = np.stack([odom[0], lift @ odom[4], lift @ odom[8]])
    out = correct_trajectory(odom, kfs, opt)
    # scan 2 is halfway between keyframes 0 (no correction) and 1 (lifted 1 m): lifted 0.5 m
    assert out[2, 2, 3] == pytest.approx(0.5) and out[6, 2, 3] == pytest.approx(1.0)
    assert np.allclose(out[:, :2, 3], odom[:, :2, 3])


def test_config_rejects_bad_values():
    with pytest.raises(ConfigError, match="mapping.keyframe_translation"):
        Lidar3dMappingConfig(keyframe_translation=0.0)
    with pytest.raises(ConfigError, match="robust"):
        Lidar3dMappingConfig(robust="gnc")
    with pytest.raises(ConfigError, match="verify_yaw_step is in radians"):
        Lidar3dMappingConfig(verify_yaw_step=30.0)  # degrees typed for radians: no yaw step would be tried
    assert Lidar3dMappingConfig(verify_yaw_step=math.pi).verify_yaw_step == math.pi
