"""``posekit lidar-map INPUT``: 3D LiDAR odometry, keyframe pose graph with max-mixture loop
closures, and the map and height map from the optimised poses; the job is
:func:`posekit.apps.lidar_map.run_lidar_map`."""

from __future__ import annotations

import argparse

from posekit.cli.common import (
    add_output_argument,
    add_plot_argument,
    add_rerun_arguments,
    add_settings_arguments,
    add_subcommand,
    console,
    load_settings,
    show_in_rerun,
)
from posekit.cli.lidar_options import add_lidar_input_arguments, lidar_job_arguments

EXAMPLES = """\
  posekit lidar-map ../shared/data/lidar3d/mulran_riverside02_keyframes --no-plot
  posekit lidar-map rover_lap/ --truth rover_lap/truth.tum
  posekit lidar-map drive.bag --topic /velodyne_points --set mapping.loop_max_radius=20 -o runs
  posekit lidar-map kitti/sequences/00 --set odometry.max_range=80 --set mapping.robust=none
"""


def register(subparsers) -> None:
    parser = add_subcommand(
        subparsers, "lidar-map", help="3D LiDAR map with loop closures: keyframe pose graph, map, height map",
        description=("Run lidar-odometry's local-map odometry over INPUT, take keyframes every 2 m / 15 deg with "
                     "a submap of the scans near each, propose loop closures between keyframes whose distance "
                     "in the graph is within a gate that grows with the path travelled between them, verify "
                     "each by point-to-plane ICP of the submaps (with a coarse yaw search), and solve the SE(3) "
                     "pose graph with max-mixture loop edges (a null hypothesis per loop). Every scan's pose is "
                     "corrected by the optimised keyframes and the map and the height map are rebuilt: "
                     "trajectory.tum/.kitti, graph.g2o, keyframes.tum, trajectory_odometry.tum, loops.csv, map.ply/map.pcd, "
                     "height_map.yaml/.pgm (+ confidence and classes layers), height_map.png, trajectory.png, "
                     "report.md, metrics.json. INPUT is a folder of .pcd/.ply/KITTI .bin scans with an optional "
                     "times.txt, or a ROS 1/2 bag with a sensor_msgs/PointCloud2 topic."),
        examples=EXAMPLES,
    )
    add_lidar_input_arguments(parser)
    parser.add_argument("--robust", choices=["max_mixture", "none"], default=None,
                        help="back-end for the loop edges (default max_mixture)")
    add_settings_arguments(parser, set_example="mapping.loop_max_radius=20")
    add_output_argument(parser)
    add_plot_argument(parser, what="trajectory.png")
    parser.set_defaults(func=run)
    add_rerun_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from posekit.apps import lidar_map as app

    settings = load_settings(app.LidarMapSettings, args, {"mapping.robust": args.robust,
                                                          "use_prior": False if args.no_prior else None})
    s = app.run_lidar_map(settings, **lidar_job_arguments(args))
    out = console()
    m = s.metrics
    rate = 1.0 / s.cpu_per_scan if s.cpu_per_scan > 0 else float("inf")
    out.print(f"[bold]{s.scans}[/] scans, {s.keyframes} keyframes, {s.cpu_per_scan * 1000:.0f} ms CPU per scan "
              f"({rate:.1f} scans/s): " + ", ".join(f"{k} {v}" for k, v in m["status_counts"].items() if v))
    out.print(f"loops: {s.loops_proposed} proposed, {s.loops_verified} verified, {s.loops_accepted} accepted")
    if "map_crispness_m" in m:
        out.print(f"map: {m['map_points']} points, crispness {m['map_crispness_m']:.3f} m")
    if "kitti_translation_pct" in m:
        out.print(f"vs --truth: ATE {m['ate_rmse_m']:.3f} m (odometry {m['odometry_ate_rmse_m']:.3f}), drift "
                  f"{m['kitti_translation_pct']:.2f} % (odometry {m['odometry_kitti_translation_pct']:.2f} %), final "
                  f"position error {m['final_position_error_m']:.3f} m (odometry "
                  f"{m['odometry_final_position_error_m']:.3f})")
    out.print(f"results: {s.results}")
    show_in_rerun(args, s.results)
    return 0
