"""``posekit lidar-odometry INPUT``: 3D LiDAR local-map odometry, the 3D map and the height map;
the job is :func:`posekit.apps.lidar_odometry.run_lidar_odometry`."""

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
  posekit lidar-odometry ../shared/data/lidar3d/mulran_riverside02_keyframes \\
      --truth ../shared/data/lidar3d/mulran_riverside02_keyframes/optimized_poses.txt
  posekit lidar-odometry kitti/sequences/00 --limit 500 --set odometry.max_range=80
  posekit lidar-odometry drive.bag --topic /velodyne_points --metric point_to_plane -o runs
  posekit lidar-odometry rosbag2_folder --from rosbag --no-plot
  posekit lidar-odometry drive.bag --odometry wheel_odom.tum    # wheel/gyro odometry as the prior
  posekit lidar-odometry scans/ --no-prior   # ignore scans/odometry.tum, use the motion model
"""


def register(subparsers) -> None:
    parser = add_subcommand(
        subparsers, "lidar-odometry", help="3D LiDAR odometry, 3D map and height map (scan folder or ROS bag)",
        description=("Register every 3D scan of INPUT against a local map of recent scans (the rover's "
                     "Algorithm 1 in 3D: voxel downsampling, circular scan buffer, point-to-plane or GICP "
                     "ICP, constant-step prediction (the last motion per scan), deskewing with per-point times, KISS-ICP's "
                     "adaptive threshold) and write a results folder: trajectory.tum, trajectory.kitti, "
                     "diagnostics.csv, map.ply/map.pcd, height_map.yaml/.pgm (+ confidence and classes "
                     "layers) and height_map.png (Algorithm 2), trajectory.png, report.md, metrics.json. "
                     "INPUT is a folder of .pcd/.ply/KITTI .bin scans with an optional times.txt, or a "
                     "ROS 1/2 bag with a sensor_msgs/PointCloud2 topic. Wheel/gyro odometry (odometry.tum "
                     "inside a scan folder, or --odometry FILE) is the initial guess of each scan and its "
                     "deskewing motion."),
        examples=EXAMPLES,
    )
    add_lidar_input_arguments(parser)
    parser.add_argument("--metric", choices=["gicp", "point_to_plane"], default=None,
                        help="registration error (default point_to_plane)")
    add_settings_arguments(parser, set_example="odometry.max_range=80")
    add_output_argument(parser)
    add_plot_argument(parser, what="trajectory.png and height_map.png")
    parser.set_defaults(func=run)
    add_rerun_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from posekit.apps import lidar_odometry as app

    settings = load_settings(app.LidarOdometrySettings, args, {"odometry.metric": args.metric,
                                                               "use_prior": False if args.no_prior else None})
    s = app.run_lidar_odometry(settings, **lidar_job_arguments(args))
    out = console()
    rate = 1.0 / s.cpu_per_scan if s.cpu_per_scan > 0 else float("inf")
    out.print(f"[bold]{s.scans}[/] scans, {s.cpu_per_scan * 1000:.0f} ms CPU per scan ({rate:.1f} scans/s): "
              + ", ".join(f"{k} {v}" for k, v in s.status_counts.items() if v))
    if s.failure_reasons:
        out.print("failed / skipped: " + ", ".join(f"{k} ({v})" for k, v in s.failure_reasons.items()))
    m = s.metrics
    if "map_crispness_m" in m:
        out.print(f"map: {m['map_points']} points, crispness {m['map_crispness_m']:.3f} m")
    if "kitti_translation_pct" in m:
        out.print(f"vs --truth: ATE {m['ate_rmse_m']:.3f} m, drift {m['kitti_translation_pct']:.2f} % "
                  f"({m['kitti_rotation_deg_per_m']:.4f} deg/m)")
    if s.metrics.get("prior"):
        out.print(f"odometry prior: {s.metrics['prior']} ({s.metrics['prior_scans']} scans)")
    out.print(f"results: {s.results}")
    show_in_rerun(args, s.results)
    return 0
