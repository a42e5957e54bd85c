"""Would a batch back end hold the heading of a first pass better than the online map? (issue 24)

    python -m bench.uav_dense_graph                                   # intel, csail, fr079 x seeds 0-4
    python -m bench.uav_dense_graph --submap 12 --edge-yaw-sigma 0.3 --name uav_dense_graph_submap12

Each flight is simulated as the scorecard simulates it (people, glass and every artefact on) and
estimated with the default settings, the post-flight loop closure left out so that the ground
floor's keyframes keep the poses the filter gave them.  A pose graph is then built over those
keyframes and solved in one batch:

- **odometry edges** join consecutive keyframes with the filter's relative pose (σ 1 cm and
  ``--odometry-yaw-sigma`` degrees);
- **dense edges** register each keyframe's scan against a submap of an earlier keyframe (its
  scans and the ``--submap`` keyframes on each side, at the filter's relative poses), at the
  keyframe offsets ``--offsets`` within ``--reach`` metres, by the estimator's own point-to-line
  ICP (σ 2 cm and ``--edge-yaw-sigma`` degrees); a match below 50 % fitness or more than
  0.3 m / 3° from the guess is left out.

This is what a keyframe back end with scan-to-submap constraints (Cartographer's design) adds
to the online scan-to-map estimate: every keyframe is tied to many earlier ones, directly,
over up to ``--reach`` metres, instead of through the map alone.  Columns per flight: the
ground-floor keyframes' horizontal RMS error and mean |heading error| against the truth, as the
filter left them and after the batch solve; the dense edges' count and their yaw error's
standard deviation against the true relative poses.  A diagnostic: the headline stays the
scorecard's ATE of the whole trajectory (``bench.uav``).  Rows go to ``bench/out/uav_dense_graph.json`` (``--name``).
"""

from __future__ import annotations

import argparse
import logging
from dataclasses import replace
from multiprocessing import Pool

import numpy as np

from bench.harness import BenchTable
from bench.uav_known_poses import true_poses
from posekit.apps.uav_mission import MissionSettings, simulate_mission
from posekit.errors import DataError
from posekit.geometry.se2 import se2_from_xytheta, transform_points_2d, xytheta_between, xytheta_from_se2
from posekit.geometry.so2 import wrap_angle
from posekit.graph import optimize
from posekit.registration import IcpConfig, build_target
from posekit.registration.config import PreprocessConfig, SearchConfig
from posekit.uav.keyframe_graph import LoopClosureConfig, level_pose_graph, register_keyframe
from posekit.uav.pipeline import EstimatorConfig, run_estimator
from posekit.uav.slam import LevelMap


def edge_icp_config() -> IcpConfig:
    """The estimator's scan-to-map ICP with a k-d tree and a 5 cm grid over the submap."""
    base = EstimatorConfig().scan_map.icp
    return replace(base, preprocess=PreprocessConfig(voxel_size=0.08, target_voxel_size=0.05, min_points=30),
                   search=SearchConfig(backend="kdtree", max_distance=0.25),
                   weighting=replace(base.weighting, target_count_prior=0.0))


def edge_config(args: argparse.Namespace) -> LoopClosureConfig:
    """How the batch graph registers and weighs its edges (see the module docstring)."""
    return LoopClosureConfig(min_fitness=0.5, max_correction_xy=0.3, max_correction_yaw=np.radians(3.0),
                             odom_sigma_xy=0.01, odom_sigma_yaw=np.radians(args.odometry_yaw_sigma),
                             loop_sigma_xy=0.02, loop_sigma_yaw=np.radians(args.edge_yaw_sigma), icp=edge_icp_config())


def ground_floor(world: str, seed: int) -> tuple[np.ndarray, LevelMap]:
    """The true ``(K, 3)`` poses of one flight's ground-floor keyframes, and that level's map."""
    log, _ = simulate_mission(MissionSettings(world=world, seed=seed))
    cfg = replace(EstimatorConfig(), loop_closure=LoopClosureConfig(enabled=False))
    result = run_estimator(log, cfg)
    d = result.diagnostics
    rows = np.flatnonzero(d["keyframe"].astype(bool) & (d["level"] == 0))
    level = result.scan_map.levels[0]
    assert len(rows) == len(level.keyframes), "every ground-floor keyframe flag has its keyframe"
    return true_poses(log)[rows], level


def submap(level: LevelMap, i: int, half: int) -> np.ndarray:
    """The scans of keyframes ``i - half … i + half`` in keyframe ``i``'s frame."""
    centre = level.keyframes[i][0]
    return np.vstack([transform_points_2d(se2_from_xytheta(xytheta_between(centre, pose)), scan)
                      for pose, scan in level.keyframes[max(0, i - half): i + half + 1]])


def dense_edges(level: LevelMap, args: argparse.Namespace) -> list[tuple[int, int, np.ndarray]]:
    """``(i, j, measured T_i_j as (x, y, ψ))`` of every accepted scan-to-submap match."""
    cfg = edge_config(args)
    poses = np.array([p for p, _ in level.keyframes])
    targets = {}
    edges = []
    for j in range(len(poses)):
        for off in args.offsets:
            i = j - off
            if i < 0 or np.hypot(*(poses[i, :2] - poses[j, :2])) > args.reach:
                continue
            if i not in targets:
                targets[i] = build_target(submap(level, i, args.submap), dim=2, config=cfg.icp)
            try:
                meas = register_keyframe(level.keyframes[j][1], targets[i], xytheta_between(poses[i], poses[j]), cfg)
            except DataError:  # too few points on one side
                continue
            if meas is not None:
                edges.append((i, j, meas))
    return edges


def solve(level: LevelMap, edges: list[tuple[int, int, np.ndarray]], args: argparse.Namespace) -> np.ndarray:
    """The batch solution ``(K, 3)`` of the odometry and dense edges, the first keyframe held."""
    return xytheta_from_se2(optimize(level_pose_graph(level, edges, edge_config(args))).graph.poses)


def keyframe_errors(poses: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Horizontal RMS error (cm) and mean |heading error| (deg) of keyframe poses."""
    xy = 100 * float(np.sqrt(np.mean(np.sum((poses[:, :2] - truth[:, :2]) ** 2, axis=1))))
    return round(xy, 2), round(float(np.abs(np.degrees(wrap_angle(poses[:, 2] - truth[:, 2]))).mean()), 3)


def _flight(job: tuple[str, int, argparse.Namespace]) -> dict:
    world, seed, args = job
    truth, level = ground_floor(world, seed)
    poses = np.array([p for p, _ in level.keyframes])
    edges = dense_edges(level, args)
    batch = solve(level, edges, args)
    yaw_err = [np.degrees(wrap_angle(m[2] - xytheta_between(truth[i], truth[j])[2])) for i, j, m in edges]
    (xy0, yaw0), (xy1, yaw1) = keyframe_errors(poses, truth), keyframe_errors(batch, truth)
    return {"world": world, "seed": seed, "keyframes": len(poses), "filter_xy_rms_cm": xy0, "filter_yaw_deg": yaw0,
            "batch_xy_rms_cm": xy1, "batch_yaw_deg": yaw1, "edges": len(edges),
            "edge_yaw_sd_deg": round(float(np.std(yaw_err)), 4)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", nargs="+", default=["intel", "csail", "fr079"])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--submap", type=int, default=4, help="keyframes on each side of a submap's centre")
    parser.add_argument("--offsets", type=int, nargs="+", default=[6, 9, 14, 21, 34, 55, 89, 144],
                        help="keyframes back that each keyframe is registered against")
    parser.add_argument("--reach", type=float, default=8.0, help="m between the keyframes of a dense edge")
    parser.add_argument("--odometry-yaw-sigma", type=float, default=0.03, help="deg")
    parser.add_argument("--edge-yaw-sigma", type=float, default=0.1, help="deg")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--name", default="uav_dense_graph", help="the table's name: bench/out/NAME.json")
    args = parser.parse_args()
    logging.disable(logging.WARNING)
    jobs = [(w, s, args) for w in args.worlds for s in range(args.first_seed, args.first_seed + args.seeds)]
    with Pool(args.jobs) as pool:
        rows = pool.map(_flight, jobs, chunksize=1)
    table = BenchTable(args.name, description="UAV ground-floor keyframes: the online filter against a batch "
                       "pose graph with dense scan-to-submap edges (issue 24)")
    for row in rows:
        table.add(f"{row['world']} seed {row['seed']}", "posekit", **row)
    table.finish()
    logging.disable(logging.NOTSET)
    better = sum(r["batch_xy_rms_cm"] < r["filter_xy_rms_cm"] for r in rows)
    print(f"keyframe xy RMS, mean of {len(rows)} flights: filter {np.mean([r['filter_xy_rms_cm'] for r in rows]):.2f} cm, "
          f"batch {np.mean([r['batch_xy_rms_cm'] for r in rows]):.2f} cm; batch better on {better} of {len(rows)}")


if __name__ == "__main__":
    main()
