"""3D LiDAR odometry (issue 20): the simulated rover with exact truth, and the real MulRan keyframes.

Simulated rover (``posekit.sim.rover_lidar``: 32-beam spinning LiDAR at 10 Hz, ray-cast over a
90 m terrain with 1.2 m hills, 150 rocks and roughness; 2 m/s along a closed wavy path; scans
skewed by the motion, per-point times given; gyro-corrected wheel odometry with slip,
``posekit.sim.rover_odometry``): per seed, posekit's ``Lidar3dOdometry`` with the default settings
without a prior (``posekit``) and with the wheel/gyro odometry as its prior (``posekit+odometry``:
the increment per scan as the initial guess, the twist over the sweep for deskewing), and KISS-ICP (the ``peers`` extra, one thread, its default voxel rule
``max_range / 100`` and deskewing) on the *same* scans in the same run.  Columns: KITTI relative
translation error (% of distance; segment lengths 10–40 m, since a run is 60 m — KITTI's own
100–800 m need km-long runs), rotation error (deg/m), CPU per scan (``time.process_time``, less
disturbed by the shared machine than wall time), failures; for posekit also the height-map RMS
error on confident cells (Algorithm 2 at 0.2 m from the estimated poses, against the exact
terrain averaged over each cell) and the same with the true poses.

MulRan Riverside02 keyframes (281 real Ouster scans; the poses beside them are another system's
estimate, *not* ground truth): failures, CPU per scan, map crispness (mean local plane thickness
of the 0.2 m voxel map) for posekit, KISS-ICP and the shipped poses, and each one's drift
against the shipped poses.

Run::

    OMP_NUM_THREADS=1 .venv/bin/python -m bench.lidar3d            # seeds 0-4 x 250 scans + MulRan
    OMP_NUM_THREADS=1 .venv/bin/python -m bench.lidar3d --quick    # 1 seed x 150 scans, 60 MulRan scans
    OMP_NUM_THREADS=1 .venv/bin/python -m bench.lidar3d --seeds 1,2 --scans 300 --no-mulran
    OMP_NUM_THREADS=1 .venv/bin/python -m bench.lidar3d --metric point_to_plane --no-peer --no-mulran
    OMP_NUM_THREADS=1 .venv/bin/python -m bench.lidar3d --no-peer --no-mulran --set prior_young_scans=0
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from bench.harness import BenchTable, data_file, optional_peer
from posekit.eval.kitti_drift import kitti_drift
from posekit.geometry.se3 import se3_inverse
from posekit.io.scan_folder import open_scan_folder
from posekit.mapping.height_map import HeightMap, HeightMapConfig
from posekit.odometry.lidar3d_config import Lidar3dOdometryConfig
from posekit.odometry.lidar3d_local_map import Lidar3dOdometry
from posekit.odometry.lidar3d_map import VoxelMapBuilder, map_crispness
from posekit.odometry.lidar3d_prior import OdometryPrior, odometry_prior
from posekit.sim.rover_lidar import RoverLidarConfig, simulate_rover_run
from posekit.types.trajectory import Trajectory

SIM_LENGTHS = (10.0, 20.0, 30.0, 40.0)


def run_posekit(times, scans, point_times, config: Lidar3dOdometryConfig, prior: OdometryPrior | None = None):
    """(poses (N, 4, 4), CPU s per scan, failures, cleaned points per scan), from ``prior`` when given."""
    odo = Lidar3dOdometry(config)
    cpu0 = time.process_time()
    kept, failures = [], 0
    for k, (t, pts) in enumerate(zip(times, scans)):
        step = odo.step(k, float(t), pts, None if point_times is None else point_times[k],
                        increment=None if prior is None else prior.increments[k],
                        twist=None if prior is None else prior.twists[k])
        failures += step.status in ("failed", "skipped")
        kept.append(step.points)
    return np.stack(odo.poses), (time.process_time() - cpu0) / len(scans), failures, kept


def run_kiss(scans, point_times, max_range: float, period: float):
    """(poses, CPU s per scan) of KISS-ICP, or ``None`` when it is not installed."""
    kiss = optional_peer("kiss_icp")
    if kiss is None:
        return None
    from kiss_icp.config import KISSConfig
    from kiss_icp.kiss_icp import KissICP

    cfg = KISSConfig()
    cfg.data.max_range = max_range
    cfg.data.deskew = point_times is not None
    cfg.mapping.voxel_size = max_range / 100.0
    cfg.registration.max_num_threads = 1
    odo = KissICP(cfg)
    poses = []
    cpu0 = time.process_time()
    for k, pts in enumerate(scans):
        stamps = np.zeros(len(pts)) if point_times is None else point_times[k] / period + 0.5
        odo.register_frame(np.asarray(pts, dtype=np.float64), stamps)
        poses.append(odo.last_pose.copy())
    return np.stack(poses), (time.process_time() - cpu0) / len(scans)


def height_map_rms(run, poses_first: np.ndarray, points: list[np.ndarray], hm_cfg: HeightMapConfig,
                   max_dist: float = 30.0) -> tuple[float, int]:
    """RMS error (m) of the height map on confident cells, and the number of those cells."""
    hm = HeightMap(hm_cfg)
    T0 = run.T_world_sensor[0]
    for T, pts in zip(poses_first, points):
        hm.add_scan(pts[np.linalg.norm(pts, axis=1) <= max_dist], T0 @ T)
    est = hm.estimate()
    truth = run.terrain.cell_truth(est.origin_xy, est.resolution, est.ground.shape)
    ok = np.isfinite(est.ground) & (est.confidence >= hm_cfg.min_confidence)
    return float(np.sqrt(np.mean((est.ground[ok] - truth[ok]) ** 2))), int(ok.sum())


def _level_frame(T: np.ndarray) -> np.ndarray:
    """``(4, 4)`` the gravity-aligned frame at pose ``T``: its position and heading, no roll or pitch."""
    yaw = np.arctan2(T[1, 0], T[0, 0])
    L = np.eye(4)
    L[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    L[:3, 3] = T[:3, 3]
    return L


def local_height_map_rms(run, poses_first: np.ndarray, points: list[np.ndarray], hm_cfg: HeightMapConfig,
                         window: int = 50, every: int = 25, max_dist: float = 30.0, samples: int = 5) -> float:
    """RMS error (m) of the *local* height map a planner uses, on confident cells.

    At every ``every``-th scan ``k`` (from ``window`` on), the height map of the last ``window``
    scans (10 m of driving) is built in the rover's gravity-aligned frame at its estimated pose
    ``k`` (heading and position, roll and pitch as estimated) and compared with the exact terrain
    in the same frame at the true pose ``k`` (``samples²`` points per cell).
    """
    T0 = run.T_world_sensor[0]
    sq, n = 0.0, 0
    off = (np.arange(samples) + 0.5) / samples
    for k in range(window, len(points), every):
        L_est = _level_frame(T0 @ poses_first[k])
        L_true = _level_frame(run.T_world_sensor[k])
        hm = HeightMap(hm_cfg)
        for j in range(k - window + 1, k + 1):
            pts = points[j][np.linalg.norm(points[j], axis=1) <= max_dist]
            hm.add_scan(pts, se3_inverse(L_est) @ T0 @ poses_first[j])
        est = hm.estimate()
        ok = np.isfinite(est.ground) & (est.confidence >= hm_cfg.min_confidence)
        iy, ix = np.nonzero(ok)
        u = est.origin_xy[0] + (ix[:, None] + off[None, :]) * est.resolution  # (C, s) cell sample x
        v = est.origin_xy[1] + (iy[:, None] + off[None, :]) * est.resolution
        U = np.repeat(u, samples, axis=1)
        V = np.tile(v, (1, samples))
        R = L_true[:2, :2]
        X = L_true[0, 3] + R[0, 0] * U + R[0, 1] * V
        Y = L_true[1, 3] + R[1, 0] * U + R[1, 1] * V
        truth = run.terrain.height(X, Y).mean(axis=1) - L_true[2, 3]
        sq += float(np.sum((est.ground[ok] - truth) ** 2))
        n += int(ok.sum())
    return float(np.sqrt(sq / max(n, 1)))


def bench_sim(table: BenchTable, seeds: list[int], scans: int, metric: str | None = None,
              peer: bool = True, overrides: dict | None = None) -> None:
    hm_cfg = HeightMapConfig(resolution=0.2)
    cfg = RoverLidarConfig(scans=scans)
    odo_cfg = replace(Lidar3dOdometryConfig(max_range=cfg.lidar.max_range), **(overrides or {}))
    if metric is not None:
        odo_cfg = replace(odo_cfg, metric=metric)  # type: ignore[arg-type]
    for seed in seeds:
        run = simulate_rover_run(cfg, seed=seed)
        gt = np.einsum("ij,njk->nik", se3_inverse(run.T_world_sensor[0]), run.T_world_sensor)
        case = f"rover seed {seed} ({scans} scans, {np.mean([len(s) for s in run.scans]):.0f} pts)"
        assert run.odometry is not None
        prior = odometry_prior(Trajectory(run.odometry.times, run.odometry.T_odom_sensor), run.times,
                               cfg.lidar.period)
        dead = Trajectory(run.odometry.times, run.odometry.T_odom_sensor).interpolate(run.times).poses
        d_drift = kitti_drift(gt, np.einsum("ij,njk->nik", se3_inverse(dead[0]), dead), lengths=SIM_LENGTHS)
        table.add(case, "wheel+gyro odometry", drift_pct=d_drift.translation_pct,
                  rot_deg_per_m=d_drift.rotation_deg_per_m)
        for name, pr in (("posekit", None), ("posekit+odometry", prior)):
            poses, cpu, fails, kept = run_posekit(run.times, run.scans, run.point_times, odo_cfg, pr)
            drift = kitti_drift(gt, poses, lengths=SIM_LENGTHS)
            hm_est, cells = height_map_rms(run, poses, kept, hm_cfg)
            hm_true, _ = height_map_rms(run, gt, kept, hm_cfg)
            table.add(case, name, {"median_s": cpu}, drift_pct=drift.translation_pct,
                      rot_deg_per_m=drift.rotation_deg_per_m, failures=fails, cpu_per_scan_s=cpu,
                      height_rms_m=hm_est, height_rms_true_poses_m=hm_true, confident_cells=cells,
                      local_height_rms_m=local_height_map_rms(run, poses, kept, hm_cfg),
                      local_height_rms_true_poses_m=local_height_map_rms(run, gt, kept, hm_cfg))
        kiss = run_kiss(run.scans, run.point_times, cfg.lidar.max_range, cfg.lidar.period) if peer else None
        if not peer:
            continue
        if kiss is not None:
            k_drift = kitti_drift(gt, kiss[0], lengths=SIM_LENGTHS)
            table.add(case, "kiss_icp", {"median_s": kiss[1]}, drift_pct=k_drift.translation_pct,
                      rot_deg_per_m=k_drift.rotation_deg_per_m, cpu_per_scan_s=kiss[1])
        else:
            table.add(case, "kiss_icp", note="not installed (pip install -e '.[peers]')")


def bench_mulran(table: BenchTable, limit: int | None) -> None:
    folder = open_scan_folder(data_file("lidar3d/mulran_riverside02_keyframes"))
    n = len(folder) if limit is None else min(limit, len(folder))
    frames = [folder.frame(k) for k in range(n)]
    times = np.array([f.time for f in frames])
    scans = [f.points for f in frames]
    ref_rows = np.loadtxt(folder.path / "optimized_poses.txt").reshape(-1, 3, 4)[:n]
    ref = np.tile(np.eye(4), (n, 1, 1))
    ref[:, :3, :] = ref_rows
    ref = np.einsum("ij,njk->nik", se3_inverse(ref[0]), ref)
    case = f"MulRan riverside02 keyframes ({n} scans)"

    def crisp(poses, points):
        m = VoxelMapBuilder(0.2)
        for T, p in zip(poses, points):
            m.add(p, T)
        return map_crispness(m.cloud())

    lengths = (100.0, 200.0, 300.0, 400.0) if n > 200 else (20.0, 40.0)
    poses, cpu, fails, kept = run_posekit(times, scans, None, Lidar3dOdometryConfig())
    table.add(case, "posekit", {"median_s": cpu}, failures=fails, cpu_per_scan_s=cpu,
              crispness_m=crisp(poses, kept),
              drift_vs_shipped_pct=kitti_drift(ref, poses, lengths=lengths).translation_pct)
    kiss = run_kiss(scans, None, 100.0, 0.1)
    if kiss is not None:
        table.add(case, "kiss_icp", {"median_s": kiss[1]}, cpu_per_scan_s=kiss[1], crispness_m=crisp(kiss[0], kept),
                  drift_vs_shipped_pct=kitti_drift(ref, kiss[0], lengths=lengths).translation_pct)
    table.add(case, "shipped poses (FAST-LIO2 + SC)", crispness_m=crisp(ref, kept))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="1 seed x 150 scans, 60 MulRan scans")
    parser.add_argument("--no-mulran", action="store_true", help="skip the real-data rows")
    parser.add_argument("--metric", choices=["gicp", "point_to_plane"], default=None,
                        help="posekit's registration metric instead of the default (table lidar3d_<metric>)")
    parser.add_argument("--no-peer", action="store_true", help="skip the KISS-ICP rows of the simulation")
    parser.add_argument("--seeds", default="0,1,2,3,4", help="simulated seeds, comma-separated (default 0-4)")
    parser.add_argument("--scans", type=int, default=250, help="scans per simulated seed (default 250: 50 m)")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=NUMBER",
                        help="a Lidar3dOdometryConfig field for the simulated runs (table lidar3d_set), "
                             "e.g. --set prior_young_scans=0")
    args = parser.parse_args()
    overrides = {k: (int(v) if v.lstrip("-").isdigit() else float(v))
                 for k, v in (item.split("=", 1) for item in args.set)}
    name = "lidar3d" if args.metric is None else f"lidar3d_{args.metric}"
    if overrides:
        name = "lidar3d_set"
    table = BenchTable(name, description="3D LiDAR odometry: simulated rover (exact truth) and MulRan; "
                                         "CPU s per scan on a shared machine")
    if args.quick:
        bench_sim(table, [0], 150, args.metric, not args.no_peer, overrides)
    else:
        bench_sim(table, [int(s) for s in args.seeds.split(",")], args.scans, args.metric, not args.no_peer,
                  overrides)
    if not args.no_mulran:
        bench_mulran(table, 60 if args.quick else None)
    table.finish()


if __name__ == "__main__":
    main()


__all__ = ["bench_mulran", "bench_sim", "height_map_rms", "local_height_map_rms", "main", "run_kiss", "run_posekit"]
