"""``posekit recognize SCENE --db DB``: recognise trained objects and their 6-DoF poses."""

from __future__ import annotations

import argparse
from pathlib import Path

from posekit.cli.common import add_subcommand, console, progress_bar
from posekit.util.figures import save_figure

EXAMPLES = """\
  posekit recognize milk_cartoon_all_small_clorox.pcd --db milk.db.npz
  posekit recognize scene.pcd --db lmo.db.npz --config pipeline.yaml --out results
pipeline.yaml (RecognitionConfig): filters (in order), normals, segmentation, matching
(descriptor esf|vfh, metric l1|l2|chi2, k), pose, icp, verification, seed.
"""


def register(subparsers) -> None:
    parser = add_subcommand(
        subparsers, "recognize", help="recognise objects and their 6-DoF poses in a depth scene",
        description="Filter the scene, remove the dominant plane, cluster, describe each cluster, match the "
                    "k nearest training views, build CRH roll hypotheses, refine by ICP, verify and write "
                    "detections.json (object, T_camera_object, score, MSE, timings) and overlay.png.",
        examples=EXAMPLES,
    )
    parser.add_argument("scene", type=Path, metavar="SCENE", help="scene cloud (.pcd or .ply), camera frame, m")
    parser.add_argument("--db", type=Path, required=True, metavar="DB", help="database from 'posekit train'")
    parser.add_argument("--config", type=Path, metavar="YAML", help="RecognitionConfig settings")
    parser.add_argument("--out", type=Path, default=Path("results"), metavar="DIR", help="results root")
    parser.add_argument("--no-plot", action="store_true", help="skip overlay.png")
    parser.add_argument("--quiet", action="store_true")
    parser.set_defaults(func=run)


def _read_scene(path: Path):
    from posekit.errors import FormatError

    if path.suffix.lower() == ".pcd":
        from posekit.io.pcd import read_pcd

        return read_pcd(path)
    if path.suffix.lower() == ".ply":
        from posekit.io.ply import read_ply_cloud

        return read_ply_cloud(path)
    raise FormatError(path, f"unsupported scene format {path.suffix!r}; use .pcd or .ply")


def _overlay(path: Path, cloud, result, db) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from posekit.recognition.pose import transform

    xyz = cloud.xyz
    ok = np.isfinite(xyz).all(axis=1) & (xyz[:, 2] > 0)
    f = 525.0
    w, h = (cloud.width, cloud.height) if cloud.is_organized else (640, 480)
    fig, ax = plt.subplots(figsize=(w / 100, h / 100), dpi=100)
    p = xyz[ok]
    ax.scatter(f * p[:, 0] / p[:, 2] + w / 2, f * p[:, 1] / p[:, 2] + h / 2, s=0.2, c=p[:, 2], cmap="gray")
    colors = plt.cm.tab10.colors
    for k, det in enumerate(result.detections):
        m = transform(det.T_camera_object, db.model_cloud(det.object_index)[0])
        m = m[m[:, 2] > 0]
        ax.scatter(f * m[:, 0] / m[:, 2] + w / 2, f * m[:, 1] / m[:, 2] + h / 2, s=0.5,
                   color=colors[k % 10], label=f"{det.object_name} ({det.score:.2f})")
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)
    ax.set_axis_off()
    if result.detections:
        ax.legend(loc="upper right", fontsize=7)
    save_figure(fig, path, bbox_inches="tight")


def run(args: argparse.Namespace) -> int:
    import time

    from posekit.config import config_to_dict, load_config
    from posekit.recognition.database import load_database
    from posekit.recognition.pipeline_config import RecognitionConfig
    from posekit.recognition.recognize import recognize
    from posekit.results import ResultsDir

    cfg = load_config(RecognitionConfig, args.config)
    db = load_database(args.db)
    cloud = _read_scene(args.scene)
    t0 = time.perf_counter()
    with progress_bar(args, "recognising", unit="clusters") as bar:
        result = recognize(cloud.xyz, db, cfg, progress=bar)
    total = time.perf_counter() - t0
    res = ResultsDir.create(args.out, "recognize")
    res.write_config(cfg)
    detections = [{"object": d.object_name, "T_camera_object": d.T_camera_object.tolist(), "score": d.score,
                   "mse_m2": d.mse, "inlier_fraction": d.inlier_fraction,
                   "explained_fraction": d.explained_fraction, "cluster": d.cluster, "view": d.view,
                   "descriptor_distance": d.descriptor_distance} for d in result.detections]
    clusters = [{"index": c.index, "n_points": c.n_points, "centroid_m": c.centroid.tolist(),
                 "extent_m": c.extent, "n_hypotheses": c.n_hypotheses, "detected": c.detected,
                 "reason": c.reason} for c in result.clusters]
    res.write_json("detections.json", {"scene": str(args.scene), "database": str(args.db),
                                       "detections": detections, "clusters": clusters,
                                       "timings_s": {**result.timings, "total": total},
                                       "notes": result.notes, "config": config_to_dict(cfg)})
    if not args.no_plot:
        _overlay(res.file("overlay.png"), cloud, result, db)
    res.finish()
    out = console()
    for d in result.detections:
        t = d.T_camera_object[:3, 3]
        out.print(f"{d.object_name}: t = ({t[0]:.4f}, {t[1]:.4f}, {t[2]:.4f}) m, score {d.score:.3f}, "
                  f"MSE {d.mse:.2e} m²")
    for note in result.notes:
        out.print(f"note: {note}")
    out.print(f"{len(result.detections)} detection(s) in {len(result.clusters)} cluster(s), {total:.2f} s; "
              f"results in {res.path}")
    return 0
