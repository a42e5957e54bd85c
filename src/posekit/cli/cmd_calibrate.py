"""``posekit calibrate IMAGES``: chessboard calibration of one camera."""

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
  posekit calibrate ../shared/data/images/opencv_chessboard_calib/left*.jpg --board 9x6 --square 0.025
  posekit calibrate img/*.png --board 8x6 --square 0.03 --fix-aspect-ratio -o runs
  posekit calibrate img/*.png --set zero_tangential=true --set fix_k3=true
"""


def _board(text: str) -> tuple[int, int]:
    """``COLSxROWS`` as ``(cols, rows)``."""
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--board expects COLSxROWS of inner corners, e.g. 9x6, got {text!r}") from None
    return cols, rows


def register(subparsers) -> None:
    """Add ``posekit calibrate`` to ``subparsers``."""
    parser = add_subcommand(
        subparsers, "calibrate", help="calibrate a camera from chessboard images",
        description="Detect the chessboard's inner corners in every image, estimate the camera matrix and "
                    "distortion (k1 k2 p1 p2 k3), and write an OpenCV YAML calibration (camera.yml) with "
                    "per-view poses and reprojection errors into a results folder.",
        examples=EXAMPLES,
    )
    parser.add_argument("images", nargs="+", type=Path, metavar="IMAGE",
                        help="chessboard images of one camera, all the same size")
    parser.add_argument("--board", type=_board, default=None, metavar="COLSxROWS",
                        help="inner corners (setting board; default 9x6)")
    parser.add_argument("--square", type=positive_float, default=None, metavar="M",
                        help="square side in metres (setting square_m; default 0.025)")
    parser.add_argument("--fix-aspect-ratio", action="store_true", default=None,
                        help="keep fx = fy (OpenCV CALIB_FIX_ASPECT_RATIO; setting fix_aspect_ratio)")
    add_settings_arguments(parser, set_example="fix_k3=true")
    add_output_argument(parser)
    parser.set_defaults(func=run)


def _print(summary) -> None:
    from rich.table import Table

    table = Table(title=f"calibration of {len(summary.views)} views -> {summary.camera_file}")
    table.add_column("quantity")
    table.add_column("value")
    K = summary.K
    table.add_row("fx, fy (px)", f"{K[0, 0]:.3f}, {K[1, 1]:.3f}")
    table.add_row("cx, cy (px)", f"{K[0, 2]:.3f}, {K[1, 2]:.3f}")
    table.add_row("k1 k2 p1 p2 k3", " ".join(f"{v:.5f}" for v in summary.distortion))
    table.add_row("RMS reprojection (px)", f"{summary.rms_px:.4f}")
    name, rms = summary.worst_view
    table.add_row("worst view", f"{name} ({rms:.3f} px)")
    for name, why in summary.rejected:
        table.add_row("rejected", f"{name}: {why}")
    console().print(table)


def run(args: argparse.Namespace) -> int:
    """Calibrate, print the camera and the per-view errors; 0 on success."""
    from posekit.apps import calibrate as app

    settings = load_settings(app.CalibrateSettings, args, {
        "board": args.board, "square_m": args.square, "fix_aspect_ratio": args.fix_aspect_ratio})
    summary = app.run_calibrate(args.images, settings=settings, output=args.output, bars=bars(args))
    _print(summary)
    return 0
