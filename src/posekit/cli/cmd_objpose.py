"""``posekit objpose RGB DEPTH --camera CAM --model SPEC``: 6-D pose of a simple coloured object.

``posekit objpose --views VIEWS --camera CAM --model SPEC``: several views at known camera poses
fused into object candidates on the ground map, then a pose per candidate.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from posekit.cli.common import add_subcommand, console
from posekit.util.figures import save_figure

EXAMPLES = """\
  posekit objpose rgb.png depth.png --camera kinect.yaml --model box:0.19x0.26x0.075 --class-model yellow.npz
  posekit objpose rgb.png depth.npy --camera cam.yaml --model cup:0.04,0.1 --mask cup_mask.png
  posekit objpose rgb.png depth.png --camera cam.yaml --model part.ply --class-model red.npz --out results
  posekit objpose --views views.txt --camera kinect.yaml --model box:0.19x0.26x0.075 --class-model yellow.npz
DEPTH: 16-bit PNG in millimetres (--depth-scale 0.001) or .npy float metres; 0 = no return.
SPEC: box:SXxSYxSZ | cylinder:R,H (closed) | cup:R,H (open top) | MESH (.ply/.stl/.obj), metres.
COLOURS: a colour model .npz written by posekit.objpose.segmentation.ColourModel.save.
WEIGHTS: CRF weights .npz written by posekit.objpose.crf_learning.UnaryWeights.save (learned by
  UnaryWeights.fit: structured SVM by default); they replace --crf.
VIEWS: a text file, one view a line: RGB DEPTH tx ty tz qx qy qz qw [MASK] -- the camera pose
  T_world_camera (m; quaternion in x y z w order, world z up), paths relative to the file; '#'
  starts a comment. The views are fused into candidates on the world xy plane (a Bayesian
  occupancy that lets one-off false detections fade), and each candidate gets a pose from the
  view that sees most of it, checked against the other views.
"""


def register(subparsers) -> None:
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
    parser.add_argument("--camera", type=Path, required=True, metavar="CAM", help="OpenCV camera YAML")
    parser.add_argument("--model", required=True, metavar="SPEC", help="object model (see below)")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--class-model", type=Path, metavar="COLOURS", help="colour model .npz")
    group.add_argument("--mask", type=Path, metavar="MASK", help="foreground mask image (nonzero = object)")
    parser.add_argument("--map-resolution", type=float, default=0.02, metavar="M",
                        help="--views: ground-map cell size (m)")
    parser.add_argument("--crf", type=float, default=0.0, metavar="W",
                        help="graph-cut CRF pairwise weight (0 = per-pixel only; needs PyMaxflow)")
    parser.add_argument("--crf-weights", type=Path, metavar="WEIGHTS",
                        help="learned CRF (colour + Gabor unary, pairwise) weights .npz, with --class-model")
    parser.add_argument("--depth-scale", type=float, default=0.001, help="metres per unit of an integer depth PNG")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("results"), metavar="DIR", help="results root")
    parser.add_argument("--no-plot", action="store_true", help="skip overlay.png")
    parser.add_argument("--quiet", action="store_true")
    parser.set_defaults(func=run)


def _read_image(path: Path):
    import numpy as np

    from posekit.errors import FormatError

    if path.suffix.lower() == ".npy":
        try:
            return np.load(path)
        except (OSError, ValueError) as exc:
            raise FormatError(path, f"expected a numpy .npy array: {exc}") from exc
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            return np.asarray(im)
    except (OSError, UnidentifiedImageError) as exc:
        raise FormatError(path, f"expected an image file (PNG/JPEG): {exc}") from exc


def _overlay(path: Path, rgb, mask, model, pose, camera) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    h, w = rgb.shape[:2]
    fig, ax = plt.subplots(figsize=(w / 100, h / 100), dpi=100)
    ax.imshow(rgb)
    ax.contour(mask.astype(float), levels=[0.5], colors="cyan", linewidths=0.8)
    if pose.T_camera_model is not None:
        pts, _ = model.sample_surface(3000, np.random.default_rng(0))
        pc = pts @ pose.T_camera_model[:3, :3].T + pose.T_camera_model[:3, 3]
        pc = pc[pc[:, 2] > 0]
        uv = camera.project(pc, distort=False)
        colour = "lime" if pose.valid else "red"
        ax.scatter(uv[:, 0], uv[:, 1], s=0.3, color=colour, alpha=0.6)
        ax.set_title(f"{'valid' if pose.valid else 'rejected'}: {100 * pose.inlier_fraction:.0f}% on surface",
                     fontsize=8)
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)
    ax.set_axis_off()
    save_figure(fig, path, bbox_inches="tight")


def _load_rgbd(rgb_path: Path, depth_path: Path, depth_scale: float):
    """Colour (H, W, 3) uint8 and depth (H, W) metres, checked to be the same size."""
    import numpy as np

    from posekit.errors import DataError

    rgb = _read_image(rgb_path)
    if rgb.ndim != 3 or rgb.shape[2] < 3:
        raise DataError(f"{rgb_path}: expected a colour image, got array shape {rgb.shape}")
    rgb = np.ascontiguousarray(rgb[..., :3]).astype(np.uint8)
    depth = _read_image(depth_path)
    if depth.ndim != 2:
        raise DataError(f"{depth_path}: expected a single-channel depth image, got shape {depth.shape}")
    depth = depth.astype(np.float64) * (depth_scale if np.issubdtype(depth.dtype, np.integer) else 1.0)
    if depth.shape != rgb.shape[:2]:
        raise DataError(f"colour {rgb.shape[1]}x{rgb.shape[0]} and depth {depth.shape[1]}x{depth.shape[0]} "
                        "images differ in size; register depth to colour first")
    return rgb, depth


def _read_views(path: Path) -> list[tuple[Path, Path, object, Path | None]]:
    """Lines ``RGB DEPTH tx ty tz qx qy qz qw [MASK]`` -> (rgb, depth, T_world_camera, mask)."""
    import numpy as np

    from posekit.errors import FormatError
    from posekit.geometry.quaternion import matrix_from_quaternion_xyzw

    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise FormatError(path, f"cannot read the views file: {exc}") from exc
    views = []
    for no, line in enumerate(lines, start=1):
        fields = line.split("#", 1)[0].split()
        if not fields:
            continue
        if len(fields) not in (9, 10):
            raise FormatError(path, f"expected RGB DEPTH tx ty tz qx qy qz qw [MASK] (9 or 10 fields), "
                                    f"got {len(fields)}", line=no)
        try:
            t = np.array([float(v) for v in fields[2:5]])
            q_xyzw = np.array([float(v) for v in fields[5:9]])
        except ValueError as exc:
            raise FormatError(path, f"expected numbers for tx ty tz qx qy qz qw: {exc}", line=no) from exc
        norm = float(np.linalg.norm(q_xyzw))
        if not (np.isfinite(t).all() and np.isfinite(q_xyzw).all()) or abs(norm - 1.0) > 1e-3:
            raise FormatError(path, f"expected a finite position and a unit quaternion (|q| = {norm:.4f})", line=no)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = matrix_from_quaternion_xyzw(q_xyzw / norm), t
        base = path.parent
        views.append((base / fields[0], base / fields[1], T, base / fields[9] if len(fields) == 10 else None))
    if not views:
        raise FormatError(path, "expected at least one view line, found none")
    return views


def _mask_of(rgb, colours, crf: float, mask_path: Path | None, weights=None):
    from posekit.objpose.segmentation import segment

    if mask_path is not None:
        m = _read_image(mask_path)
        return (m if m.ndim == 2 else m[..., 0]) > 0
    if weights is not None:
        return weights.segment(rgb, colours)
    return segment(rgb, colours, crf_weight=crf)


def _crf_weights(args: argparse.Namespace):
    if args.crf_weights is None:
        return None
    from posekit.errors import ConfigError
    from posekit.objpose.crf_learning import UnaryWeights

    if args.class_model is None:
        raise ConfigError("--crf-weights needs --class-model (the colour histograms are part of the features)")
    return UnaryWeights.load(args.crf_weights)


def _map_plot(path: Path, result) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cmap = result.candidate_map
    ext = [cmap.origin[0], cmap.origin[0] + cmap.shape[0] * cmap.resolution,
           cmap.origin[1], cmap.origin[1] + cmap.shape[1] * cmap.resolution]
    fig, ax = plt.subplots(figsize=(5, 5), dpi=100)
    im = ax.imshow(cmap.probability.T, origin="lower", extent=ext, vmin=0, vmax=1, cmap="magma")
    fig.colorbar(im, ax=ax, label="P(object in cell)")
    for k, cp in enumerate(result.poses):
        colour = "lime" if cp.valid else "red"
        ax.plot(*cp.candidate.xy, "+", color=colour, ms=12)
        ax.annotate(f"{k}: {'valid' if cp.valid else 'rejected'}", cp.candidate.xy, color=colour, fontsize=7,
                    xytext=(4, 4), textcoords="offset points")
    ax.set_xlabel("x world (m)")
    ax.set_ylabel("y world (m)")
    save_figure(fig, path, bbox_inches="tight")


def _run_views(args: argparse.Namespace, model, colours) -> int:
    import time

    import numpy as np

    from posekit.cli.common import progress_bar
    from posekit.io.opencv_calibration import read_camera_calibration
    from posekit.objpose.multiview import MultiViewConfig, View, estimate_poses_multiview
    from posekit.results import ResultsDir

    t0 = time.perf_counter()
    weights = _crf_weights(args)
    entries = _read_views(args.views)
    views, camera = [], None
    for rgb_path, depth_path, T, mask_path in entries:
        if mask_path is None and colours is None:
            from posekit.errors import ConfigError

            raise ConfigError(f"{args.views}: view {rgb_path.name} has no MASK column; pass --class-model")
        rgb, depth = _load_rgbd(rgb_path, depth_path, args.depth_scale)
        if camera is None:
            camera = read_camera_calibration(args.camera, image_size=(rgb.shape[1], rgb.shape[0])).intrinsics
        views.append(View(depth, _mask_of(rgb, colours, args.crf, mask_path, weights), camera, T))
    t_seg = time.perf_counter() - t0
    cfg = MultiViewConfig(resolution=args.map_resolution)
    with progress_bar(args, "candidates") as bar:
        result = estimate_poses_multiview(model, views, cfg, rng=np.random.default_rng(args.seed), progress=bar)
    timings = {"read_and_segment": t_seg, **result.timings, "total": time.perf_counter() - t0}
    res = ResultsDir.create(args.out, "objpose")
    res.write_config(cfg)
    res.write_json("objpose.json", {"mode": "multiview", "views": [str(e[0]) for e in entries],
                                    "model": model.describe(), "candidates": [p.to_dict() for p in result.poses],
                                    "valid": bool(result.valid_poses), "timings_s": timings})
    if not args.no_plot:
        _map_plot(res.file("candidates.png"), result)
    res.finish()
    out = console()
    if not result.poses:
        out.print(f"no candidate after {len(views)} views")
    for k, cp in enumerate(result.poses):
        if cp.T_world_model is not None:
            t = cp.T_world_model[:3, 3]
            out.print(f"candidate {k} (p = {cp.candidate.probability:.2f}, view {cp.view_index}): t_world = "
                      f"({t[0]:.4f}, {t[1]:.4f}, {t[2]:.4f}) m, {100 * cp.pose.inlier_fraction:.1f}% on surface, "
                      f"{'valid' if cp.valid else 'REJECTED: ' + cp.reason}")
        else:
            out.print(f"candidate {k} at ({cp.candidate.xy[0]:.3f}, {cp.candidate.xy[1]:.3f}): no pose: {cp.reason}")
    out.print(f"{timings['total']:.2f} s; results in {res.path}")
    return 0 if result.valid_poses else 2


def run(args: argparse.Namespace) -> int:
    import time

    import numpy as np

    from posekit.errors import ConfigError
    from posekit.io.opencv_calibration import read_camera_calibration
    from posekit.objpose.models import model_from_spec
    from posekit.objpose.pipeline import PoseConfig, estimate_pose
    from posekit.objpose.segmentation import ColourModel
    from posekit.results import ResultsDir

    if args.views is not None:
        if args.rgb is not None or args.mask is not None:
            raise ConfigError("--views replaces RGB DEPTH (and --mask: give a MASK column in the views file)")
        model = model_from_spec(args.model)
        colours = ColourModel.load(args.class_model) if args.class_model is not None else None
        return _run_views(args, model, colours)
    if args.rgb is None or args.depth is None:
        raise ConfigError("objpose needs RGB DEPTH, or --views VIEWS")
    if args.class_model is None and args.mask is None:
        raise ConfigError("objpose needs --class-model COLOURS or --mask MASK")
    model = model_from_spec(args.model)
    rgb, depth = _load_rgbd(args.rgb, args.depth, args.depth_scale)
    camera = read_camera_calibration(args.camera, image_size=(rgb.shape[1], rgb.shape[0])).intrinsics
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    colours = ColourModel.load(args.class_model) if args.class_model is not None else None
    mask = _mask_of(rgb, colours, args.crf, args.mask, _crf_weights(args))
    timings["segmentation"] = time.perf_counter() - t0
    cfg = PoseConfig()
    pose = estimate_pose(model, depth, mask, camera, cfg, rng=np.random.default_rng(args.seed))
    timings.update(pose.timings)
    timings["total"] = time.perf_counter() - t0
    res = ResultsDir.create(args.out, "objpose")
    res.write_config(cfg)
    res.write_json("objpose.json", {"rgb": str(args.rgb), "depth": str(args.depth), "model": model.describe(),
                                    "foreground_pixels": int(mask.sum()), **pose.to_dict(), "timings_s": timings})
    if not args.no_plot:
        _overlay(res.file("overlay.png"), rgb, mask, model, pose, camera)
    res.finish()
    out = console()
    if pose.T_camera_model is not None:
        t = pose.T_camera_model[:3, 3]
        out.print(f"t = ({t[0]:.4f}, {t[1]:.4f}, {t[2]:.4f}) m, {100 * pose.inlier_fraction:.1f}% on surface, "
                  f"{'valid' if pose.valid else 'REJECTED: ' + pose.reason}")
    else:
        out.print(f"no pose: {pose.reason}")
    out.print(f"{timings['total']:.2f} s; results in {res.path}")
    return 0 if pose.valid else 2
