"""3D LiDAR mapping with loop closures (``posekit lidar-map``) against the odometry alone.

Simulated rover (exact truth): the full lap and a bit more (``--scans``, default 825 scans of
0.1 s at 2 m/s: 165 m of a 150 m lap), several seeds.  Per seed, the same run's odometry
(``lidar-odometry``'s poses) beside the mapped trajectory: KITTI drift (10-40 m segments), final
position error, ATE, height-map RMS against the true terrain on cells with confidence, loops
proposed / verified / accepted, CPU per scan.  Then the false-loop test on the same keyframes:
``--false-loops`` wrong loop edges (a corridor-like repeat: the true relative pose of two
keyframes far apart on the lap shifted 6 m along the first one's heading) injected into the final
solve unverified; the table shows how many the max-mixture back-end accepted and the drift after.
MulRan Riverside02 (281 real scans, no revisit): loops proposed / accepted, CPU per scan, map and
height map written.  CPU time from ``time.process_time`` (the shared machine disturbs wall time).

The simulated runs use the rover's gyro-corrected wheel odometry as the odometry prior (initial guess
and deskewing motion), as ``posekit lidar-map`` does by default on a scan folder with
``odometry.tum`` (and as ``bench.lidar3d``); ``--no-prior`` runs the lidar alone (motion model) and
writes ``bench/out/lidar3d_map_no_prior.json`` instead of ``bench/out/lidar3d_map.json``.

``OMP_NUM_THREADS=1 .venv/bin/python -m bench.lidar3d_map`` (``--quick``: 1 seed; ``--no-mulran``;
``--no-prior``).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace

import numpy as np

from bench.harness import BenchTable, data_file
from posekit.apps.lidar_map import LidarMapSettings, memory_input, run_lidar_map, run_lidar_map_frames
from posekit.eval.kitti_drift import kitti_drift
from posekit.eval.trajectory_metrics import absolute_trajectory_error
from posekit.geometry.se3 import se3_from_rotation_translation, se3_inverse
from posekit.mapping.height_map import HeightMap
from posekit.odometry.lidar3d_config import Lidar3dOdometryConfig
from posekit.sim.rover_lidar import RoverLidarConfig, simulate_rover_run
from posekit.slam.lidar3d_keyframes import build_keyframes
from posekit.slam.lidar3d_mapping import LoopEdge, correct_trajectory, map_keyframes
from posekit.types.trajectory import Trajectory

SIM_LENGTHS = (10.0, 20.0, 30.0, 40.0)

__all__ = ["bench_mulran", "bench_sim", "false_loops", "height_rms", "main"]


def height_rms(height: HeightMap, terrain, min_confidence: float) -> tuple[float, int]:
    """RMS (m) of a height map built in the world frame against the true terrain, on cells with
    confidence, and the number of those cells."""
    est = height.estimate()
    truth = terrain.cell_truth(est.origin_xy, est.resolution, est.ground.shape)
    ok = np.isfinite(est.ground) & (est.confidence >= min_confidence)
    return float(np.sqrt(np.mean((est.ground[ok] - truth[ok]) ** 2))), int(ok.sum())


def _world_height_map(steps, poses: np.ndarray, T0: np.ndarray, settings: LidarMapSettings) -> HeightMap:
    hm = HeightMap(settings.height_map)
    for s, T in zip(steps, poses):
        if s.status in ("first", "ok", "retried"):
            hm.add_scan(s.points[np.linalg.norm(s.points, axis=1) <= settings.height_map_range], T0 @ T)
    return hm


def false_loops(keyframes, gt_kf: np.ndarray, count: int, rng: np.random.Generator) -> list[LoopEdge]:
    """``count`` wrong loop edges between keyframes far apart: the true relative pose shifted 6 m
    along keyframe ``i``'s heading (a corridor-like repeat a registration could accept)."""
    n = len(keyframes)
    out: list[LoopEdge] = []
    while len(out) < count:
        i, j = sorted(rng.choice(n, size=2, replace=False))
        if keyframes[j].distance - keyframes[i].distance < 40.0:
            continue
        T = se3_inverse(gt_kf[i]) @ gt_kf[j]
        shift = se3_from_rotation_translation(np.eye(3), [6.0, 0.0, 0.0])
        out.append(LoopEdge(i=int(i), j=int(j), T_i_j=shift @ T, injected=True))
    return out


def _scores(gt: np.ndarray, poses: np.ndarray) -> dict:
    drift = kitti_drift(gt, poses, lengths=SIM_LENGTHS)
    ate = absolute_trajectory_error(Trajectory(np.arange(len(gt), dtype=float), gt),
                                    Trajectory(np.arange(len(gt), dtype=float), poses), align="se3")
    e = poses[:, :3, 3] - gt[:, :3, 3]  # in the first scan's frame, no alignment
    return {"drift_pct": drift.translation_pct, "rot_deg_per_m": drift.rotation_deg_per_m,
            "rms_xy_m": float(np.sqrt(np.mean(np.sum(e[:, :2] ** 2, axis=1)))),
            "rms_z_m": float(np.sqrt(np.mean(e[:, 2] ** 2))),
            "final_error_m": float(np.linalg.norm(poses[-1, :3, 3] - gt[-1, :3, 3])),
            "ate_m": float(ate.translation.rmse)}


def bench_sim(table: BenchTable, seeds: list[int], scans: int, n_false: int, mapping: dict | None = None,
              use_prior: bool = True) -> None:
    cfg = RoverLidarConfig(scans=scans)
    settings = LidarMapSettings(odometry=Lidar3dOdometryConfig(max_range=cfg.lidar.max_range))
    if mapping:
        settings = replace(settings, mapping=replace(settings.mapping, **mapping))
    mc = settings.height_map.min_confidence
    for seed in seeds:
        sim = simulate_rover_run(cfg, seed=seed)
        T0 = sim.T_world_sensor[0]
        gt = np.einsum("ij,njk->nik", se3_inverse(T0), sim.T_world_sensor)
        case = f"rover seed {seed} ({scans} scans, lap + {scans * 0.2 - 150:.0f} m)"
        prior = None
        if use_prior:
            assert sim.odometry is not None
            prior = Trajectory(sim.odometry.times, sim.odometry.T_odom_sensor)
        c0 = time.process_time()
        run = run_lidar_map_frames(memory_input(sim.times, sim.scans, sim.point_times), settings, prior=prior)
        cpu = (time.process_time() - c0) / scans
        odo = np.stack([s.T_world_sensor for s in run.odometry.steps])
        mapped = np.stack([s.T_world_sensor for s in run.mapped.steps])
        g = run.graph
        counts = {"keyframes": len(g.keyframes), "proposed": len(g.candidates),
                  "verified": sum(v.verified for v in g.verifications), "accepted": int(g.loop_accepted.sum())}
        rms_o, cells_o = height_rms(_world_height_map(run.odometry.steps, odo, T0, settings), sim.terrain, mc)
        rms_m, cells_m = height_rms(_world_height_map(run.mapped.steps, mapped, T0, settings), sim.terrain, mc)
        table.add(case, "lidar-odometry", {"median_s": run.odometry.cpu_seconds / scans}, **_scores(gt, odo),
                  height_rms_m=rms_o, confident_cells=cells_o)
        table.add(case, "lidar-map", {"median_s": cpu}, **_scores(gt, mapped), height_rms_m=rms_m,
                  confident_cells=cells_m, cpu_per_scan_s=cpu, prior_scans=run.odometry.prior_scans, **counts)
        if n_false:
            usable = np.array([s.status in ("first", "ok", "retried") for s in run.odometry.steps])
            usable[:settings.mapping.warmup_scans] = False
            kfs = build_keyframes([s.points for s in run.odometry.steps], sim.times, odo, usable, settings.mapping)
            wrong = false_loops(kfs, gt[[k.scan for k in kfs]], n_false, np.random.default_rng(seed))
            res = map_keyframes(kfs, settings.mapping, extra_loops=wrong)
            inj = np.array([e.injected for e in res.loops])
            poses = correct_trajectory(odo, kfs, res.T_world_keyframe)
            table.add(case, f"lidar-map + {n_false} false loops", **_scores(gt, poses),
                      injected=n_false, injected_accepted=int(res.loop_accepted[inj].sum()),
                      accepted=int(res.loop_accepted[~inj].sum()))


def bench_mulran(table: BenchTable, limit: int | None) -> None:
    folder = data_file("lidar3d/mulran_riverside02_keyframes")
    with tempfile.TemporaryDirectory() as out:
        s = run_lidar_map(LidarMapSettings(), input=folder, limit=limit, output=out, plot=False)
        names = sorted(p.name for p in s.results.iterdir())
    m = s.metrics
    table.add(f"MulRan riverside02 keyframes ({s.scans} scans, no revisit)", "lidar-map",
              {"median_s": s.cpu_per_scan}, cpu_per_scan_s=s.cpu_per_scan, keyframes=s.keyframes,
              proposed=s.loops_proposed, verified=s.loops_verified, accepted=s.loops_accepted,
              failures=m["failures"], crispness_m=m.get("map_crispness_m"),
              odometry_crispness_m=m.get("odometry_map_crispness_m"),
              map_written="map.ply" in names and "map.pcd" in names,
              height_map_written="height_map.pgm" in names and "height_map_confidence.pgm" in names)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="1 seed, 60 MulRan scans")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--scans", type=int, default=825, help="scans per simulated run (825: lap + 15 m)")
    parser.add_argument("--false-loops", type=int, default=10)
    parser.add_argument("--no-mulran", action="store_true")
    parser.add_argument("--no-sim", action="store_true")
    parser.add_argument("--no-prior", action="store_true",
                        help="simulated runs without the wheel/gyro odometry prior (lidar alone)")
    parser.add_argument("--tag", default="", help="suffix of the JSON's name (an experiment beside the defaults)")
    parser.add_argument("--mapping", nargs="*", default=[], metavar="KEY=VALUE",
                        help="mapping settings other than the defaults (integers or floats), e.g. "
                             "loop_sigma_rotation=0.0175 warmup_scans=20")
    args = parser.parse_args()
    prior = "lidar alone, no odometry prior" if args.no_prior else "wheel/gyro odometry prior"
    name = "lidar3d_map" + ("_no_prior" if args.no_prior else "") + (f"_{args.tag}" if args.tag else "")
    table = BenchTable(name,
                       description="3D LiDAR mapping with max-mixture loop closures vs the odometry: simulated "
                                   f"rover laps (exact truth; {prior}) and MulRan; CPU s per scan on a shared "
                                   "machine")
    if not args.no_sim:
        mapping = {k: int(v) if v.isdigit() else float(v) for k, v in (item.split("=", 1) for item in args.mapping)}
        bench_sim(table, args.seeds[:1] if args.quick else args.seeds, args.scans, args.false_loops, mapping,
                  use_prior=not args.no_prior)
    if not args.no_mulran:
        bench_mulran(table, 60 if args.quick else None)
    table.finish()


if __name__ == "__main__":
    main()
