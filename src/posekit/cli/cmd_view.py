"""``posekit view RESULTS_DIR``: a results folder in the rerun viewer; the job is
:func:`posekit.apps.view.run_view`."""

from __future__ import annotations

import argparse
from pathlib import Path

from posekit.cli.common import add_rerun_arguments, add_subcommand, console

EXAMPLES = """\
  posekit view results/slam/latest                          open a spawned rerun viewer
  posekit view results/recognize/latest --rerun-save milk.rrd   write a recording (open: rerun milk.rrd)
  posekit view results/lidar-odometry/latest --rerun-connect rerun+http://127.0.0.1:9876/relay
  POSEKIT_RERUN_URL=rerun+http://10.0.0.5:9876/relay posekit view results/odometry/latest
  posekit slam intel.clf.bz2 --rerun                        the same, right after a run (every geometry command)
"""


def register(subparsers) -> None:
    parser = add_subcommand(
        subparsers, "view", help="show a results folder in the rerun viewer (or write it as a .rrd)",
        description=("Convert a posekit results folder into a rerun recording (extra viz) and open it in a "
                     "spawned viewer (the default), stream it to a running one (--rerun-connect, "
                     "$POSEKIT_RERUN_URL) or write it as a .rrd file (--rerun-save).  Entities, world frame in "
                     "metres, z up (recognize, objpose: the camera's frame): world/<name> and world/<name>/pose for each trajectory (time lines 'time' "
                     "in s and 'frame'), world/map (occupied cells), world/height_map, world/graph/{nodes,edges,"
                     "loop_closures}, world/map_cloud, world/scan (slam, odometry, lidar-odometry: the "
                     "input's scans at the estimated poses), world/scene_cloud and world/detections/<object>/<k> (recognize, "
                     "objpose), world/truth and world/estimates/<name> (traj), metrics and report as text."),
        examples=EXAMPLES,
    )
    parser.add_argument("folder", type=Path, metavar="RESULTS_DIR",
                        help="a results folder (results/<command>/<time>, results/<command>/latest, or results/<command> "
                             "for its latest run)")
    parser.add_argument("--no-scans", dest="scans", action="store_false",
                        help="do not read the run's input (laser log, LiDAR scans) again to show its scans at the poses")
    add_rerun_arguments(parser, view=True)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from posekit.apps import view as app

    spawn = args.rerun or not (args.rerun_save or args.rerun_connect)
    s = app.run_view(args.folder, save=args.rerun_save, spawn=spawn, connect=args.rerun_connect,
                     settings=app.ViewSettings(scans=args.scans))
    out = console()
    for entity, rows in s.rows.items():
        out.print(f"  {entity}: {rows}")
    out.print(f"{len(s.rows)} entities of {s.folder} to {', '.join(s.sinks)} in {s.seconds:.1f} s")
    return 0
