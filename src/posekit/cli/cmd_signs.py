"""``posekit signs LEFT RIGHT``: find template signs in rectified stereo pairs and range them."""

from __future__ import annotations

import argparse
from pathlib import Path

from posekit.cli.common import (
    add_output_argument,
    add_settings_arguments,
    add_subcommand,
    bars,
    console,
    load_settings,
    positive_float,
)

EXAMPLES = """\
  posekit signs left.png right.png --templates signs/ --camera stereo.yml
  posekit signs l0.png r0.png l1.png r1.png --templates signs/ --camera stereo.yml --poses robot.tum
  posekit signs l.png r.png --templates signs/ --camera left.yml --baseline 0.12
  posekit signs l.png r.png --templates signs/ --camera stereo.yml --set constraints.ratio=0.7 -o runs
IMAGES are rectified LEFT RIGHT pairs.  stereo.yml holds M1 D1 M2 D2 and R T (OpenCV
stereoCalibrate); the baseline is |T| unless --baseline is given.  With --poses (TUM, one body
pose per pair, camera looking along body x) the signs are placed in the world and repeated
sightings are fused (Covariance Intersection, or Covariance Union when they disagree).  The
annotated signs_<k>.png of each pair are part of the product and always written.
"""


def register(subparsers) -> None:
    """Add ``posekit signs`` to ``subparsers``."""
    parser = add_subcommand(
        subparsers, "signs", help="detect and range sign templates in rectified stereo pairs",
        description="Match each template's SIFT features into the left and right image under the disparity, "
                    "orientation and scale constraints, range the sign by Z = f b / d with its first-order "
                    "covariance, fuse repeated sightings and write signs.json with map ellipses.",
        examples=EXAMPLES,
    )
    parser.add_argument("images", nargs="+", type=Path, metavar="IMAGE", help="LEFT RIGHT [LEFT RIGHT ...]")
    parser.add_argument("--templates", type=Path, required=True, metavar="DIR",
                        help="folder of sign images (name = file stem)")
    parser.add_argument("--camera", type=Path, required=True, metavar="STEREO.yml",
                        help="stereo calibration (M1 D1 M2 D2 [R T]) or one camera's OpenCV calibration")
    parser.add_argument("--baseline", type=positive_float, default=None, metavar="M",
                        help="stereo baseline in metres (setting baseline_m; default |T| of STEREO.yml)")
    parser.add_argument("--poses", type=Path, default=None, metavar="TUM", help="one pose per pair (T_world_body)")
    parser.add_argument("--pose-frame", choices=["body", "camera"], default=None,
                        help="what TUM holds: body poses (default) or OpenCV camera poses (setting pose_frame)")
    parser.add_argument("--rectify", action="store_true", default=None,
                        help="rectify the pairs first with STEREO.yml's M1 D1 M2 D2 R T (positions stay in the "
                             "original left camera frame; setting rectify)")
    add_settings_arguments(parser, set_example="constraints.min_pairs=6")
    add_output_argument(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Find and range the signs; print each pair's sightings and the fused signs."""
    import numpy as np

    from posekit.apps import signs as app

    settings = load_settings(app.SignsSettings, args, {
        "baseline_m": args.baseline, "pose_frame": args.pose_frame, "rectify": args.rectify})
    summary = app.run_signs(args.images, templates=args.templates, camera=args.camera, poses=args.poses,
                            settings=settings, output=args.output, bars=bars(args))
    con = console()
    for k, sightings in enumerate(summary.pairs):
        names = ", ".join(f"{s.name} at {s.range_m:.2f} m" for s in sightings) or "none"
        con.print(f"pair {k}: {names}")
    for s in summary.signs:
        con.print(f"{s.name}: {np.round(s.position_world, 3).tolist()} ({s.fusion} of {s.sightings})")
    con.print(f"-> {summary.signs_file}")
    return 0
