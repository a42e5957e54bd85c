"""The job of ``posekit objpose``: the 6-D pose of a simple coloured object from colour + depth.

One view (RGB DEPTH): the object class is segmented by colour (Lab histogram back-projection,
optional graph-cut CRF or learned CRF weights) or given as a mask, the foreground depth is
back-projected, the pose sampled by the Scaling Series, refined by ICP and validated by the
on-surface fraction.  Several views at known camera poses (a views file, see
:mod:`posekit.io.rgbd_views`): the views are fused into object candidates on the ground map
first, then each candidate gets a pose.  The results folder holds ``objpose.json``,
``overlay.png`` (one view) or ``candidates.png`` (views) unless ``plot`` is off,
``metrics.json``, ``config.yml`` and ``status.json``.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from posekit.apps.model_files import read_model
from posekit.apps.objpose_report import draw_candidate_map, draw_overlay
from posekit.apps.run_folder import ProgressFactory, finish_run, no_progress, recorded_run
from posekit.apps.unit_checks import points_extent, size_warning
from posekit.errors import ConfigError, PosekitError
from posekit.io.image_files import read_image_array
from posekit.io.opencv_calibration import read_camera_calibration
from posekit.io.rgbd_views import ViewEntry, read_rgbd, read_views
from posekit.objpose.crf_learning import UnaryWeights
from posekit.objpose.models import ObjectModel, model_from_spec
from posekit.objpose.multiview import CandidatePose, MultiViewConfig, View, estimate_poses_multiview
from posekit.objpose.pipeline import ObjectPose, PoseConfig, estimate_pose, points_from_mask
from posekit.objpose.segmentation import ColourModel, segment
from posekit.types.cloud import TriangleMesh, model_units

__all__ = ["ObjposeSettings", "ObjposeSummary", "run_objpose"]

log = logging.getLogger(__name__)

@dataclass(frozen=True, kw_only=True)
class ObjposeSettings:
    """What ``config.yml`` of an objpose run holds.

    Attributes
    ----------
    crf : graph-cut CRF pairwise weight of the colour segmentation (0: per-pixel only; needs PyMaxflow).
    depth_scale : metres per unit of an integer depth image.
    units : units of a mesh file given as the model (``m``, ``cm``, ``mm``) or ``auto``: the
        PLY's ``comment units`` line, else mm when the mesh's bounding-box diagonal exceeds
        ``auto_mm_above``, else m (the rule of ``posekit train``).
    auto_mm_above : see ``units``.
    size_warning_factor : a model whose bounding-box diagonal exceeds this many times the extent of
        the foreground depth points, or is under ``min_model_size`` (m), is reported as implausible
        (wrong units?).
    min_model_size : see ``size_warning_factor``.
    seed : seed of the pose sampling.
    pose : the pose estimate of one view (RGB DEPTH).
    multiview : the ground map, its candidates and the pose of each (with a views file; the
        map's cell size is ``multiview.resolution``, its pose estimate ``multiview.pose``).
    """

    crf: float = 0.0
    depth_scale: float = 0.001
    units: Literal["auto", "m", "cm", "mm"] = "auto"
    auto_mm_above: float = 5.0
    size_warning_factor: float = 5.0
    min_model_size: float = 0.005
    seed: int = 0
    pose: PoseConfig = field(default_factory=PoseConfig)
    multiview: MultiViewConfig = field(default_factory=MultiViewConfig)

    def __post_init__(self) -> None:
        for name in ("auto_mm_above", "size_warning_factor", "min_model_size"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)}")


@dataclass(frozen=True, kw_only=True)
class _Inputs:
    """The files of one objpose run (see :func:`run_objpose`)."""

    camera: Path
    model: str
    rgb: Path | None = None
    depth: Path | None = None
    views: Path | None = None
    class_model: Path | None = None
    mask: Path | None = None
    crf_weights: Path | None = None
    allow_outside: bool = False

    def check(self) -> None:
        """Raise :class:`ConfigError` for a combination of files the job cannot use."""
        if self.views is not None:
            if self.rgb is not None or self.mask is not None:
                raise ConfigError("views replaces rgb and depth (and mask: give a MASK column in the views file)")
        else:
            if self.rgb is None or self.depth is None:
                raise ConfigError("objpose needs rgb and depth, or views (a views file)")
            if self.class_model is None and self.mask is None:
                raise ConfigError("objpose needs --class-model COLOURS or --mask MASK")
        if self.crf_weights is not None and self.class_model is None:
            raise ConfigError("--crf-weights needs --class-model (the colour histograms are part of the features)")

    def rgbd(self) -> tuple[Path, Path]:
        """The colour and depth image of a one-view run (:class:`ConfigError` without them)."""
        if self.rgb is None or self.depth is None:
            raise ConfigError("objpose needs rgb and depth, or views (a views file)")
        return self.rgb, self.depth

    def views_file(self) -> Path:
        """The views file of a multi-view run (:class:`ConfigError` without one)."""
        if self.views is None:
            raise ConfigError("objpose needs rgb and depth, or views (a views file)")
        return self.views


@dataclass(frozen=True, kw_only=True)
class ObjposeSummary:
    """What an objpose run found.

    Attributes
    ----------
    mode : ``single`` (one view) or ``multiview``.
    pose : the pose of one view (``None`` with views).
    candidates : the candidates of the views and their poses (empty for one view).
    views : views used.  valid : a valid pose was found.  seconds : total time.
    results : the run folder.
    """

    mode: Literal["single", "multiview"]
    pose: ObjectPose | None
    candidates: tuple[CandidatePose, ...]
    views: int
    valid: bool
    seconds: float
    results: Path


@dataclass(frozen=True, kw_only=True)
class _Segmenter:
    """The foreground of a view: a mask file, learned CRF weights, or the colour model (and CRF)."""

    colours: ColourModel | None
    weights: UnaryWeights | None
    crf: float

    @classmethod
    def load(cls, inputs: _Inputs, settings: ObjposeSettings) -> _Segmenter:
        colours = ColourModel.load(inputs.class_model) if inputs.class_model is not None else None
        weights = UnaryWeights.load(inputs.crf_weights) if inputs.crf_weights is not None else None
        return cls(colours=colours, weights=weights, crf=settings.crf)

    def __call__(self, rgb: np.ndarray, mask_path: Path | None) -> np.ndarray:
        if mask_path is not None:
            m = read_image_array(mask_path)
            return (m if m.ndim == 2 else m[..., 0]) > 0
        if self.colours is None:
            raise ConfigError("objpose needs --class-model COLOURS or --mask MASK")
        if self.weights is not None:
            return self.weights.segment(rgb, self.colours)
        return segment(rgb, self.colours, crf_weight=self.crf)


def _units_read(spec: str, settings: ObjposeSettings) -> str | None:
    """The unit a mesh file's numbers were read in (``None`` for a box/cylinder SPEC or an unreadable file)."""
    path = Path(spec)
    if not path.is_file():
        return None
    if settings.units != "auto":
        return settings.units
    try:
        source = read_model(path)
    except PosekitError:
        return None
    geometry = source.geometry
    vertices = geometry.vertices if isinstance(geometry, TriangleMesh) else geometry.xyz
    noted = geometry.units if isinstance(geometry, TriangleMesh) and geometry.units != "m" else None
    return model_units(vertices, [noted], auto_mm_above=settings.auto_mm_above, what=path.name)[1]


def _check_model_size(spec: str, model: ObjectModel, extent: float, settings: ObjposeSettings) -> list[str]:
    """Warn (and return the warning) when the model's size is implausible for depth points of ``extent`` (m)."""
    size = 2.0 * model.radius
    factor, min_size = settings.size_warning_factor, settings.min_model_size
    if size_warning(spec, size, extent, read_as=None, factor=factor, min_size=min_size) is None:
        return []
    message = size_warning(spec, size, extent, read_as=_units_read(spec, settings), factor=factor,
                           min_size=min_size) or ""
    log.warning("%s", message)
    return [message]


def _run_single(inputs: _Inputs, settings: ObjposeSettings, model: ObjectModel, *,
                output: str | os.PathLike[str], plot: bool) -> ObjposeSummary:
    """The pose of one view."""
    with recorded_run(output, "objpose", settings) as results:
        rgb, depth = read_rgbd(*inputs.rgbd(), settings.depth_scale)
        camera = read_camera_calibration(inputs.camera, image_size=(rgb.shape[1], rgb.shape[0])).intrinsics
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        mask = _Segmenter.load(inputs, settings)(rgb, inputs.mask)
        timings["segmentation"] = time.perf_counter() - t0
        warnings = (_check_model_size(inputs.model, model, points_extent(points_from_mask(depth, mask, camera)),
                                      settings) if mask.shape == depth.shape else [])
        pose = estimate_pose(model, depth, mask, camera, settings.pose, rng=np.random.default_rng(settings.seed))
        timings.update(pose.timings)
        timings["total"] = time.perf_counter() - t0
        results.write_json("objpose.json", {"rgb": str(inputs.rgb), "depth": str(inputs.depth),
                                            "model": model.describe(), "foreground_pixels": int(mask.sum()),
                                            **pose.to_dict(), "timings_s": timings, "warnings": warnings})
        if plot:
            draw_overlay(results.file("overlay.png"), rgb, mask, model, pose, camera)
        finish_run(results, {"mode": "single", "valid": pose.valid, "inlier_fraction": pose.inlier_fraction,
                             "foreground_pixels": int(mask.sum()), "T_camera_model": pose.T_camera_model,
                             "seconds": timings["total"], "warnings": warnings})
    return ObjposeSummary(mode="single", pose=pose, candidates=(), views=1, valid=pose.valid,
                          seconds=timings["total"], results=results.path)


def _views(entries: list[ViewEntry], inputs: _Inputs, settings: ObjposeSettings,
           segmenter: _Segmenter) -> list[View]:
    """The views of the views file's ``entries`` with their foreground masks."""
    views, camera = [], None
    for entry in entries:
        if entry.mask is None and segmenter.colours is None:
            raise ConfigError(f"{inputs.views}: view {entry.rgb.name} has no MASK column; pass --class-model")
        rgb, depth = read_rgbd(entry.rgb, entry.depth, settings.depth_scale)
        if camera is None:
            camera = read_camera_calibration(inputs.camera, image_size=(rgb.shape[1], rgb.shape[0])).intrinsics
        views.append(View(depth, segmenter(rgb, entry.mask), camera, entry.T_world_camera))
    return views


def _run_views(inputs: _Inputs, settings: ObjposeSettings, model: ObjectModel, *,
               output: str | os.PathLike[str], bars: ProgressFactory, plot: bool) -> ObjposeSummary:
    """Candidates fused over the views of the views file, and a pose per candidate."""
    colours = ColourModel.load(inputs.class_model) if inputs.class_model is not None else None
    with recorded_run(output, "objpose", settings) as results:
        t0 = time.perf_counter()
        weights = UnaryWeights.load(inputs.crf_weights) if inputs.crf_weights is not None else None
        segmenter = _Segmenter(colours=colours, weights=weights, crf=settings.crf)
        entries = read_views(inputs.views_file(), allow_outside=inputs.allow_outside)
        views = _views(entries, inputs, settings, segmenter)
        t_seg = time.perf_counter() - t0
        extent = max((points_extent(points_from_mask(v.depth, v.mask, v.camera)) for v in views), default=0.0)
        warnings = _check_model_size(inputs.model, model, extent, settings)
        with bars("candidates") as bar:
            result = estimate_poses_multiview(model, views, settings.multiview,
                                              rng=np.random.default_rng(settings.seed), progress=bar)
        timings = {"read_and_segment": t_seg, **result.timings, "total": time.perf_counter() - t0}
        valid = bool(result.valid_poses)
        results.write_json("objpose.json", {"mode": "multiview", "views": [str(e.rgb) for e in entries],
                                            "model": model.describe(),
                                            "candidates": [p.to_dict() for p in result.poses],
                                            "valid": valid, "timings_s": timings, "warnings": warnings})
        if plot:
            draw_candidate_map(results.file("candidates.png"), result)
        finish_run(results, {"mode": "multiview", "views": len(views), "candidates": len(result.poses),
                             "valid_candidates": len(result.valid_poses), "seconds": timings["total"],
                             "warnings": warnings})
    return ObjposeSummary(mode="multiview", pose=None, candidates=tuple(result.poses), views=len(views),
                          valid=valid, seconds=timings["total"], results=results.path)


def _path(value: str | os.PathLike[str] | None) -> Path | None:
    return None if value is None else Path(value)


def run_objpose(*, camera: str | os.PathLike[str], model: str, rgb: str | os.PathLike[str] | None = None,
                depth: str | os.PathLike[str] | None = None, views: str | os.PathLike[str] | None = None,
                class_model: str | os.PathLike[str] | None = None, mask: str | os.PathLike[str] | None = None,
                crf_weights: str | os.PathLike[str] | None = None, settings: ObjposeSettings | None = None,
                output: str | os.PathLike[str] = Path("results"), bars: ProgressFactory = no_progress,
                plot: bool = True, allow_outside: bool = False) -> ObjposeSummary:
    """The object pose of one view, or the candidates and poses of several; write ``output/objpose/<time>/``.

    ``summary.valid`` False is a finished run whose pose (or every candidate's) was rejected.

    Parameters
    ----------
    camera
        OpenCV camera calibration.
    model
        Object model SPEC (see :func:`posekit.objpose.models.model_from_spec`); a mesh file's
        units are ``settings.units``. A warning is logged when the model's size is implausible
        for the foreground depth points.
    rgb, depth
        One registered colour and depth image (see :func:`posekit.io.rgbd_views.read_rgbd`).
    views
        A views file in their place (see :mod:`posekit.io.rgbd_views`).
    class_model
        Colour model ``.npz`` of the object class.
    mask
        Foreground mask image in its place (one view; with views, the file's MASK column).
    crf_weights
        Learned CRF weights ``.npz`` (with ``class_model``).
    settings, output, bars, plot
        Segmentation and pose settings (defaults: :class:`ObjposeSettings`); the results root;
        the progress factory; draw ``overlay.png`` / ``candidates.png``.
    allow_outside
        Accept image paths in the views file that leave its folder (``../``; refused by default).

    Raises
    ------
    ConfigError
        A combination of inputs the job cannot use, or a bad model SPEC.
    FormatError
        A file cannot be read.
    DataError
        Colour and depth of different sizes, or unusable views.
    """
    settings = settings or ObjposeSettings()
    inputs = _Inputs(camera=Path(camera), model=model, rgb=_path(rgb), depth=_path(depth), views=_path(views),
                     class_model=_path(class_model), mask=_path(mask), crf_weights=_path(crf_weights),
                     allow_outside=allow_outside)
    inputs.check()
    object_model = model_from_spec(inputs.model, units=settings.units, auto_mm_above=settings.auto_mm_above)
    if inputs.views is not None:
        return _run_views(inputs, settings, object_model, output=output, bars=bars, plot=plot)
    return _run_single(inputs, settings, object_model, output=output, plot=plot)
