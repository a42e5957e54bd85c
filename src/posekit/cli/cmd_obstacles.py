"""``posekit obstacles IMG1 IMG2``: obstacle distances from two images at known poses."""

from __future__ import annotations

import argparse
from pathlib import Path

from posekit.cli.common import (
    add_output_argument,
    add_rerun_arguments,
    add_settings_arguments,
    add_subcommand,
    console,
    load_settings,
    show_in_rerun,
)
from posekit.cli.main import EXIT_OK, EXIT_REJECTED

EXAMPLES = """\
  posekit obstacles img1.png img2.png --poses poses.tum --camera camera.yml
  posekit obstacles a.jpg b.jpg --poses poses.tum --camera camera.yml --detector orb --method dlt
  posekit obstacles a.jpg b.jpg --poses poses.tum --camera camera.yml --method design_full
  posekit obstacles a.jpg b.jpg --poses poses.tum --camera camera.yml --set path.delta=0.2 -o runs
  posekit obstacles a.jpg b.jpg --poses poses.tum --camera camera.yml --rerun-save obstacles.rrd
poses.tum holds two lines 'time tx ty tz qx qy qz qw': the body pose (REP-103, x forward) at
IMG1 and at IMG2; the camera looks along the body's x axis (use --pose-frame camera when the
file holds OpenCV camera poses instead).  The annotated obstacles.png and depth.png are the
product of the command and always written.  Exit code 3: no keypoint got a valid distance.
"""

#: The settings each --method stands for: a triangulation method, or the design's linear model.
_METHODS = {
    "optimal": {"distance_model": "triangulation", "two_view.method": "optimal"},
    "dlt": {"distance_model": "triangulation", "two_view.method": "dlt"},
    "midpoint": {"distance_model": "triangulation", "two_view.method": "midpoint"},
    "design": {"distance_model": "design"},
    "design_full": {"distance_model": "design_full"},
}


def register(subparsers) -> None:
    """Add ``posekit obstacles`` to ``subparsers``."""
    parser = add_subcommand(
        subparsers, "obstacles", help="distances of matched keypoints from two images at known poses",
        description="Detect and match features in two images, keep matches on the epipolar lines of the known "
                    "poses, triangulate them (or solve the design's linear model), choose an obstacle-free "
                    "waypoint by the binary programme and write an annotated image, the path and JSON.",
        examples=EXAMPLES,
    )
    parser.add_argument("image1", type=Path, metavar="IMG1", help="first image")
    parser.add_argument("image2", type=Path, metavar="IMG2", help="second image (distances are from its camera)")
    parser.add_argument("--poses", type=Path, required=True, metavar="POSES", help="TUM file with the two poses")
    parser.add_argument("--camera", type=Path, required=True, metavar="CAM.yml", help="OpenCV calibration YAML/XML")
    parser.add_argument("--pose-frame", choices=["body", "camera"], default=None,
                        help="what POSES holds: body poses (default) or OpenCV camera poses (setting pose_frame)")
    parser.add_argument("--detector", default=None,
                        help="sift (default), orb, brisk, akaze, surf (setting two_view.detector)")
    parser.add_argument("--method", default=None, choices=list(_METHODS),
                        help="triangulation (default optimal; setting two_view.method) or the design's linear "
                             "model, design or design_full (setting distance_model)")
    add_settings_arguments(parser, set_example="two_view.max_reprojection_px=1.5")
    add_output_argument(parser)
    parser.set_defaults(func=run)
    add_rerun_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Range the keypoints and print the distances and the waypoint; 3 when no point is valid."""
    from posekit.apps import obstacles as app

    settings = load_settings(app.ObstaclesSettings, args, {
        "pose_frame": args.pose_frame, "two_view.detector": args.detector, **_METHODS.get(args.method, {})})
    summary = app.run_obstacles(args.image1, args.image2, poses=args.poses, camera=args.camera, settings=settings,
                                output=args.output)
    con = console()
    con.print(f"{summary.matches} matches, {summary.valid_points} valid points -> {summary.results}")
    if summary.valid_points:
        con.print(f"distance median {summary.distance_median_m:.2f} m, nearest {summary.distance_nearest_m:.2f} m")
    else:
        con.print(f"[red]no valid point:[/red] {summary.message or 'see obstacles.json'}")
    plan = summary.plan
    if plan is not None:
        con.print(f"waypoint: {plan.waypoint_world.round(3).tolist()}" if plan.choice.valid
                  else f"waypoint: {plan.choice.reason}")
    show_in_rerun(args, summary.results)
    return EXIT_OK if summary.valid_points else EXIT_REJECTED
