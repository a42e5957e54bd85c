"""``posekit objpose RGB DEPTH --camera CAM --model SPEC``: 6-D pose of a simple coloured object.

``posekit objpose --views VIEWS --camera CAM --model SPEC``: several views at known camera poses
fused into object candidates on the ground map, then a pose per candidate.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from posekit.cli.common import (
    add_allow_outside_argument,
    add_output_argument,
    add_plot_argument,
    add_rerun_arguments,
    add_settings_arguments,
    add_subcommand,
    bars,
    console,
    load_settings,
    non_negative_float,
    non_negative_int,
    positive_float,
    show_in_rerun,
)
from posekit.cli.main import EXIT_OK, EXIT_REJECTED

EXAMPLES = """\
  posekit objpose rgb.png depth.png --camera kinect.yaml --model box:0.19x0.26x0.075 --class-model yellow.npz
  posekit objpose rgb.png depth.npy --camera cam.yaml --model cup:0.04,0.1 --mask cup_mask.png
  posekit objpose rgb.png depth.png --camera cam.yaml --model part.ply --class-model red.npz -o results
  posekit objpose rgb.png depth.png --camera cam.yaml --model part_cm.stl --units cm --class-model red.npz
  posekit objpose --views views.txt --camera kinect.yaml --model box:0.19x0.26x0.075 --class-model yellow.npz
  posekit objpose rgb.png depth.png --camera cam.yaml --model cup:0.04,0.1 --mask m.png --set pose.icp=false
DEPTH: 16-bit PNG in millimetres (--depth-scale 0.001) or .npy float metres; 0 = no return.
SPEC: box:SXxSYxSZ | cylinder:R,H (closed) | cup:R,H (open top), metres | MESH (.ply/.stl/.obj/.off)
  in --units (auto: a PLY's 'comment units' line, else mm when its bounding-box diagonal exceeds 5,
  else m, as posekit train decides). A model far larger than the foreground depth points, or under
  5 mm, is reported with a warning.
COLOURS: a colour model .npz written by posekit.objpose.segmentation.ColourModel.save.
WEIGHTS: CRF weights .npz written by posekit.objpose.crf_learning.UnaryWeights.save (learned by
  UnaryWeights.fit: structured SVM by default); they replace --crf.
VIEWS: a text file, one view a line: RGB DEPTH tx ty tz qx qy qz qw [MASK] -- the camera pose
  T_world_camera (m; quaternion in x y z w order, world z up), paths relative to the file; '#'
  starts a comment. The views are fused into candidates on the world xy plane (a Bayesian
  occupancy that lets one-off false detections fade), and each candidate gets a pose from the
  view that sees most of it, checked against the other views.
SETTINGS: pose.* is the pose estimate of one view, multiview.* the ground map and the pose of
  each candidate with --views.
Exit code 3: the run finished but the pose (with --views: every candidate's) was rejected.
"""


def register(subparsers) -> None:
    """Add ``posekit objpose`` to ``subparsers``."""
    parser = add_subcommand(
        subparsers, "objpose", help="6-D pose of a simple coloured object from colour + depth",
        description="Segment the object class by colour (Lab histogram back-projection, optional graph-cut "
                    "CRF), back-project the foreground depth, sample the 6-D pose with the Scaling Series, "
                    "refine by ICP, validate by the on-surface fraction and write objpose.json and overlay.png. "
                    "With --views: fuse several views at known camera poses into object candidates on the "
                    "ground map first, then a pose per candidate (objpose.json and candidates.png).",
        examples=EXAMPLES,
    )
    parser.add_argument("rgb", type=Path, nargs="?", metavar="RGB", help="colour image (PNG/JPEG)")
    parser.add_argument("depth", type=Path, nargs="?", metavar="DEPTH", help="depth image registered to RGB")
    parser.add_argument("--views", type=Path, metavar="VIEWS",
                        help="several views at known camera poses, in place of RGB DEPTH (see below)")
    add_allow_outside_argument(parser, what="the --views file")
    parser.add_argument("--camera", type=Path, required=True, metavar="CAM", help="OpenCV camera YAML")
    parser.add_argument("--model", required=True, metavar="SPEC", help="object model (see below)")
    parser.add_argument("--units", choices=["auto", "m", "cm", "mm"], default=None,
                        help="units of a MESH model, scaled to metres (setting units; default auto: the PLY's "
                             "note, else mm when larger than 5 units, else m)")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--class-model", type=Path, metavar="COLOURS", help="colour model .npz")
    group.add_argument("--mask", type=Path, metavar="MASK", help="foreground mask image (nonzero = object)")
    parser.add_argument("--map-resolution", type=positive_float, default=None, metavar="M",
                        help="--views: ground-map cell size in m (setting multiview.resolution; default 0.02)")
    parser.add_argument("--crf", type=non_negative_float, default=None, metavar="W",
                        help="graph-cut CRF pairwise weight (0 = per-pixel only; needs PyMaxflow; setting crf)")
    parser.add_argument("--crf-weights", type=Path, metavar="WEIGHTS",
                        help="learned CRF (colour + Gabor unary, pairwise) weights .npz, with --class-model")
    parser.add_argument("--depth-scale", type=positive_float, default=None, metavar="M",
                        help="metres per unit of an integer depth PNG (setting depth_scale; default 0.001)")
    parser.add_argument("--seed", type=non_negative_int, default=None,
                        help="seed of the pose sampling (setting seed; default 0)")
    add_settings_arguments(parser, set_example="pose.icp_iterations=50")
    add_plot_argument(parser, what="overlay.png / candidates.png")
    add_output_argument(parser)
    parser.set_defaults(func=run)
    add_rerun_arguments(parser)


def _print_single(con, summary) -> None:
    pose = summary.pose
    if pose.T_camera_model is not None:
        t = pose.T_camera_model[:3, 3]
        con.print(f"t = ({t[0]:.4f}, {t[1]:.4f}, {t[2]:.4f}) m, {100 * pose.inlier_fraction:.1f}% on surface, "
                  f"{'valid' if pose.valid else 'REJECTED: ' + pose.reason}")
        if pose.icp_reason:
            con.print(f"ICP {'converged' if pose.icp_converged else 'did not converge'}: {pose.icp_reason}; "
                      f"{pose.timings.get('total_pose', 0.0):.2f} s")
    else:
        con.print(f"no pose: {pose.reason}")


def _print_candidates(con, summary) -> None:
    if not summary.candidates:
        con.print(f"no candidate after {summary.views} views")
    for k, cp in enumerate(summary.candidates):
        if cp.T_world_model is not None:
            t = cp.T_world_model[:3, 3]
            con.print(f"candidate {k} (p = {cp.candidate.probability:.2f}, view {cp.view_index}): t_world = "
                      f"({t[0]:.4f}, {t[1]:.4f}, {t[2]:.4f}) m, {100 * cp.pose.inlier_fraction:.1f}% on surface, "
                      f"{'valid' if cp.valid else 'REJECTED: ' + cp.reason}")
        else:
            con.print(f"candidate {k} at ({cp.candidate.xy[0]:.3f}, {cp.candidate.xy[1]:.3f}): no pose: {cp.reason}")


def run(args: argparse.Namespace) -> int:
    """Estimate the pose(s) and print them; 3 when the run finished with no valid pose."""
    from posekit.apps import objpose as app

    settings = load_settings(app.ObjposeSettings, args, {
        "multiview.resolution": args.map_resolution, "crf": args.crf, "depth_scale": args.depth_scale,
        "units": args.units, "seed": args.seed})
    summary = app.run_objpose(camera=args.camera, model=args.model, rgb=args.rgb, depth=args.depth, views=args.views,
                              class_model=args.class_model, mask=args.mask, crf_weights=args.crf_weights,
                              settings=settings, output=args.output, bars=bars(args), plot=args.plot,
                              allow_outside=args.allow_outside)
    con = console()
    (_print_single if summary.mode == "single" else _print_candidates)(con, summary)
    con.print(f"{summary.seconds:.2f} s; results in {summary.results}")
    show_in_rerun(args, summary.results)
    return EXIT_OK if summary.valid else EXIT_REJECTED
