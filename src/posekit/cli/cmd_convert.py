"""``posekit convert IN OUT``: convert between file formats."""

from __future__ import annotations

import argparse
from pathlib import Path

from posekit.cli.common import add_subcommand, console, progress_bar

EXAMPLES = """\
  posekit convert intel.clf.bz2 intel_odom.tum          CARMEN odometry -> TUM trajectory
  posekit convert M3500.g2o M3500_isam.txt              g2o -> iSAM text
  posekit convert scene.pcd scene.ply                   PCD -> PLY point cloud
  posekit convert poses.txt poses.kitti --from tum --to kitti
"""


def register(subparsers) -> None:
    parser = add_subcommand(
        subparsers, "convert", help="convert a file to another format",
        description="Read IN (format detected or given by --from) and write OUT (format from its "
                    "name or --to). The output is written atomically: no partial file on error.",
        examples=EXAMPLES,
    )
    parser.add_argument("src", type=Path, metavar="IN", help="the file to read")
    parser.add_argument("dst", type=Path, metavar="OUT", help="the file to write (its format from its name or --to)")
    parser.add_argument("--from", dest="src_format", metavar="FORMAT",
                        help="skip format detection: read IN as FORMAT (names: posekit info --formats)")
    parser.add_argument("--to", dest="dst_format", metavar="FORMAT",
                        help="write OUT as FORMAT whatever its name (names: posekit info --formats)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from posekit.apps.convert import convert_file

    with progress_bar(args, f"converting {args.src.name}", unit="B") as bar:
        src, dst, kind = convert_file(args.src, args.dst, src_format=args.src_format,
                                 dst_format=args.dst_format, progress=bar)
    if not args.quiet:
        console().print(f"{args.src} ({src.name}) -> {args.dst} ({dst.name}): {kind}", markup=False, soft_wrap=True)
    return 0
