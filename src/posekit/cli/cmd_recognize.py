"""``posekit recognize SCENE --db DB``: recognise trained objects and their 6-DoF poses; the job is
:func:`posekit.apps.recognize.run_recognize`."""

from __future__ import annotations

import argparse
from pathlib import Path

from posekit.cli.common import (
    add_output_argument,
    add_plot_argument,
    add_rerun_arguments,
    add_settings_arguments,
    add_subcommand,
    bars,
    console,
    finite_float,
    load_settings,
    show_in_rerun,
)

EXAMPLES = """\
  posekit recognize milk_cartoon_all_small_clorox.pcd --db milk.db.npz
  posekit recognize scene.pcd --db lmo.db.npz --config pipeline.yaml -o results
  posekit recognize scene.pcd --db lmo.db.npz --set matching.descriptor=vfh --no-plot
  posekit recognize milk_cartoon_all_small_clorox.pcd --db milk.db.npz --set optical_axis=minus_z
  posekit recognize scene.pcd --db milk.db.npz --sensor-pose 0 0 1.2 0 1 0 0   # T_scene_sensor, 180° about x
  posekit recognize scene_mm.ply --db lmo.db.npz --units mm    # a scene in millimetres (auto detects it too)
The sensor frame (optical axis +z) is the --sensor-pose, else the cloud's VIEWPOINT, else the
cloud's own frame; optical_axis: auto takes the axis as -z when (almost) every point has z < 0.
Detections are reported in the scene cloud's frame.
pipeline.yaml (RecognitionConfig): filters (in order), normals, segmentation, matching
(descriptor esf|vfh, metric l1|l2|chi2, k), pose, icp, verification, seed.
The run folder DIR/recognize/<time>/ holds detections.json, overlay.png, config.yml and metrics.json.
"""


def register(subparsers) -> None:
    """Add ``posekit recognize`` to ``subparsers``."""
    parser = add_subcommand(
        subparsers, "recognize", help="recognise objects and their 6-DoF poses in a depth scene",
        description="Filter the scene, remove the dominant plane, cluster, describe each cluster, match the "
                    "k nearest training views, build CRH roll hypotheses, refine by ICP, verify and write "
                    "detections.json (object, T_camera_object, score, MSE, timings) and overlay.png.",
        examples=EXAMPLES,
    )
    parser.add_argument("scene", type=Path, metavar="SCENE", help="scene cloud (.pcd or .ply), m (see --units); poses come out in its frame")
    parser.add_argument("--db", type=Path, required=True, metavar="DB", help="database from 'posekit train'")
    parser.add_argument("--sensor-pose", type=finite_float, nargs=7, default=None,
                        metavar=("TX", "TY", "TZ", "QW", "QX", "QY", "QZ"),
                        help="the sensor's pose T_scene_sensor in the scene cloud's frame (m; quaternion w x y z, "
                             "the PCD VIEWPOINT order), optical axis +z; default: the cloud's VIEWPOINT")
    parser.add_argument("--units", choices=["auto", "m", "cm", "mm"], default=None,
                        help="units of the scene cloud, scaled to metres (setting units; default auto: mm when "
                             "the median range exceeds max_median_range, else m)")
    add_output_argument(parser)
    add_settings_arguments(parser, config_help="RecognitionConfig settings (YAML; the config.yml of an earlier run)",
                           set_example="matching.descriptor=vfh")
    add_plot_argument(parser, what="overlay.png")
    parser.set_defaults(func=run)
    add_rerun_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Recognise, then print each detection and where the results are."""
    from posekit.apps import recognize as app

    settings = load_settings(app.RecognitionConfig, args, {"units": args.units})
    sensor_pose = None if args.sensor_pose is None else app.pose_from_viewpoint(args.sensor_pose)
    s = app.run_recognize(settings, scene=args.scene, db=args.db, output=args.output, bars=bars(args),
                          plot=args.plot, sensor_pose=sensor_pose)
    out = console()
    for d in s.detections:
        t = d.T_camera_object[:3, 3]
        out.print(f"{d.object_name}: t = ({t[0]:.4f}, {t[1]:.4f}, {t[2]:.4f}) m, score {d.score:.3f}, "
                  f"MSE {d.mse:.2e} m²")
    for note in s.notes:
        out.print(f"note: {note}")
    out.print(f"{len(s.detections)} detection(s) in {len(s.clusters)} cluster(s), {s.total_s:.2f} s; "
              f"results in {s.results}")
    show_in_rerun(args, s.results)
    return 0
