"""The ``posekit recognize`` job: the trained objects and their 6-DoF poses in one depth scene.

Reads the scene (``.pcd`` or ``.ply``, metres; the poses come out in the cloud's frame) and the
database of ``posekit train``, runs :func:`~posekit.recognition.recognize.recognize` (filters, dominant plane, clusters,
descriptors, the nearest training views, CRH roll hypotheses, ICP, verification) and writes the run
folder: ``detections.json`` (per detection the object, ``T_camera_object``, score, MSE, inlier and
explained fractions; per cluster its size and why it has no detection; timings per stage; notes;
the settings), ``overlay.png`` (the posed models over the scene), ``config.yml`` and
``metrics.json``.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from posekit.apps.recognize_report import draw_overlay
from posekit.apps.run_folder import ProgressFactory, finish_run, no_progress, recorded_run
from posekit.apps.unit_checks import points_extent, size_warning
from posekit.config import config_to_dict
from posekit.errors import DataError, FormatError
from posekit.io.pcd import read_pcd
from posekit.io.ply import read_ply_cloud
from posekit.recognition.database import ViewDatabase, load_database
from posekit.recognition.pipeline_config import RecognitionConfig
from posekit.recognition.recognize import ClusterReport, Detection, RecognitionResult, recognize
from posekit.recognition.sensor_frame import pose_from_viewpoint, viewpoint_pose
from posekit.types.cloud import UNIT_SCALE_TO_M, PointCloud, Viewpoint

# RecognitionConfig is listed because it is this job's settings class (--config / --set).
__all__ = ["SCENE_READERS", "RecognitionConfig", "RecognizeSummary", "pose_from_viewpoint", "read_scene",
           "run_recognize"]

log = logging.getLogger(__name__)

#: scene file suffix (lower case) → its reader
SCENE_READERS: dict[str, Callable[[Path], PointCloud]] = {".pcd": read_pcd, ".ply": read_ply_cloud}


@dataclass(frozen=True, kw_only=True)
class RecognizeSummary:
    """What the recognition found.

    Attributes
    ----------
    results
        The run folder.
    detections
        At most one per cluster.
    clusters
        A report per cluster (its size, the detection or why there is none).
    notes
        Notes on the scene (no dominant plane, no clusters, …).
    total_s
        Wall time of the recognition (s).
    metrics
        What ``metrics.json`` holds.
    """

    results: Path
    detections: list[Detection]
    clusters: list[ClusterReport]
    notes: list[str]
    total_s: float
    metrics: dict[str, Any]


def read_scene(path: str | os.PathLike[str]) -> PointCloud:
    """The scene cloud in ``path`` (``.pcd`` or ``.ply``); FormatError for any other suffix."""
    p = Path(path)
    reader = SCENE_READERS.get(p.suffix.lower())
    if reader is None:
        raise FormatError(p, f"unsupported scene format {p.suffix!r}; use .pcd or .ply")
    return reader(p)


def _scene_in_metres(cloud: PointCloud, path: Path, settings: RecognitionConfig,
                     sensor_pose: np.ndarray | None) -> tuple[PointCloud, np.ndarray | None, list[str]]:
    """The scene (and ``sensor_pose``) scaled to metres by ``settings.units``.

    ``auto`` takes mm when the median range of an even sample exceeds ``settings.max_median_range``
    (m) and the range read as mm is plausible (within ``settings.mm_median_range`` m), as
    ``posekit train`` takes a model larger than 5 units for mm; a median that fits neither is refused.

    Raises
    ------
    DataError
        ``auto``: the median range is too large for metres and, read as mm, outside ``mm_median_range``.
    """
    units = settings.units
    note = ""
    if units == "auto":
        pts = cloud.xyz[:: max(1, len(cloud.xyz) // settings.units_check_points)]
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        median = float(np.median(np.linalg.norm(pts, axis=1))) if len(pts) else 0.0
        units = "mm" if median > settings.max_median_range else "m"
        if units == "mm":
            lo, hi = settings.mm_median_range
            as_mm = median * UNIT_SCALE_TO_M["mm"]
            if not lo <= as_mm <= hi:
                raise DataError(f"{path}: the scene's median range is {median:.4g} units: more than "
                                f"{settings.max_median_range:g} m for metres, and {as_mm:.4g} m read as millimetres "
                                f"(plausible: {lo:g} to {hi:g} m); give its units with --units m, cm or mm")
            note = (f"--units auto: median range {median:.4g} units > {settings.max_median_range:g} m, "
                    f"read as millimetres ({as_mm:.3g} m); --units m keeps it as it is. ")
            log.warning("scene %s: median range %.4g units, more than %g m: read as millimetres "
                        "(detections in metres; --units m keeps it as it is)", path, median, settings.max_median_range)
    scale = UNIT_SCALE_TO_M[units]
    if scale == 1.0:
        return cloud, sensor_pose, []
    vp = cloud.viewpoint
    cloud = replace(cloud, xyz=cloud.xyz * scale, viewpoint=Viewpoint(origin=vp.origin * scale, quat_wxyz=vp.quat_wxyz))
    if sensor_pose is not None:
        sensor_pose = np.array(sensor_pose, dtype=np.float64)
        sensor_pose[:3, 3] *= scale
    return cloud, sensor_pose, [f"{note}scene read in {units} and scaled by {scale:g} to metres: poses are in metres"]


def model_size_warnings(database: ViewDatabase, scene: np.ndarray, result: RecognitionResult,
                         settings: RecognitionConfig) -> list[str]:
    """Warnings for trained models whose size is implausible for the scene (see :mod:`.unit_checks`):
    larger than ``size_warning_factor`` × the scene's extent, smaller than ``min_model_size``, or, with
    nothing detected, ``size_warning_factor`` × smaller than the median cluster."""
    scene_extent = points_extent(scene[:: max(1, len(scene) // settings.units_check_points)])
    clusters = [c.extent for c in result.clusters if c.extent > 0]
    cluster_m = float(np.median(clusters)) if clusters else None
    largest = max((float(o.get("diameter_m", 0.0)) for o in database.objects), default=0.0)
    small_clusters = not result.detections and cluster_m is not None and largest * settings.size_warning_factor < cluster_m
    factor, min_size, option = settings.size_warning_factor, settings.min_model_size, "posekit train --units"
    warnings = []
    for obj in database.objects:
        what = str(obj.get("source") or obj.get("name"))
        size, read_as = float(obj.get("diameter_m", 0.0)), obj.get("units")
        if small_clusters and cluster_m is not None:
            message = size_warning(what, size, cluster_m, read_as=read_as, factor=factor, min_size=min_size,
                                   against="the scene's clusters measure (median)", option=option)
        else:
            message = size_warning(what, size, scene_extent, read_as=read_as, factor=factor, min_size=min_size,
                                   against="the scene's depth points extend", option=option, larger_only=True,
                                   object_m=cluster_m)
        if message:
            log.warning("%s", message)
            warnings.append(message)
    return warnings


def _detections_json(scene: Path, db: Path, result: RecognitionResult, total: float,
                     settings: RecognitionConfig) -> dict[str, Any]:
    """What ``detections.json`` holds."""
    return {"scene": str(scene), "database": str(db), "detections": [d.to_dict() for d in result.detections],
            "clusters": [c.to_dict() for c in result.clusters], "timings_s": {**result.timings, "total": total},
            "notes": result.notes, "T_scene_sensor": result.T_scene_sensor.tolist(),
            "config": config_to_dict(settings)}


def run_recognize(settings: RecognitionConfig | None = None, *, scene: str | os.PathLike[str],
                  db: str | os.PathLike[str], output: str | os.PathLike[str] = Path("results"),
                  bars: ProgressFactory = no_progress, plot: bool = True,
                  sensor_pose: np.ndarray | None = None) -> RecognizeSummary:
    """Recognise the objects of database ``db`` in ``scene``; writes ``output/recognize/<time>/``.

    Parameters
    ----------
    settings
        The pipeline (default :class:`~posekit.recognition.pipeline_config.RecognitionConfig`).
    scene, db
        The scene cloud (``.pcd`` / ``.ply``, metres; poses are in its frame) and the database of
        ``posekit train``.
    output, bars, plot
        The results root; the progress factory (a bar of the clusters done); draw ``overlay.png``.
    sensor_pose
        ``(4, 4)`` ``T_scene_sensor`` (``--sensor-pose``); default: the cloud's ``VIEWPOINT``,
        else the identity with the optical axis of ``settings.optical_axis``. Detections are
        reported in the scene cloud's frame.

    Raises
    ------
    FormatError
        An unreadable scene or database.
    DataError
        A missing scene or database file, a scene without finite points, one that looks like
        millimetres with ``settings.units`` ``m`` (``auto`` reads it as mm, with a warning), no point
        in front of the sensor, or none left by the filters.  A trained model whose size is implausible
        for the scene is logged as a warning (wrong units?) and listed in ``metrics.json``.
    """
    settings = settings or RecognitionConfig()
    scene_path, db_path = Path(scene), Path(db)
    for path, what in ((scene_path, "scene cloud"), (db_path, "database (write one with 'posekit train')")):
        if not path.is_file():
            raise DataError(f"{path}: {what} not found")
    database = load_database(db_path)
    cloud, sensor_pose, unit_notes = _scene_in_metres(read_scene(scene_path), scene_path, settings, sensor_pose)
    with recorded_run(output, "recognize", settings) as results:
        t0 = time.perf_counter()
        with bars("recognising", unit="clusters") as bar:
            result = recognize(cloud.xyz, database, settings, progress=bar, sensor_pose=sensor_pose,
                               viewpoint=viewpoint_pose(cloud))
        total = time.perf_counter() - t0
        warnings = model_size_warnings(database, cloud.xyz, result, settings)
        result = replace(result, notes=[*unit_notes, *result.notes, *warnings])
        results.write_json("detections.json", _detections_json(scene_path, db_path, result, total, settings))
        if plot:
            draw_overlay(results.file("overlay.png"), cloud, result, database, T_scene_sensor=result.T_scene_sensor)
        metrics = {"scene": str(scene_path), "database": str(db_path), "detections": len(result.detections),
                   "clusters": len(result.clusters), "objects": [d.object_name for d in result.detections],
                   "total_s": total, "warnings": warnings, "notes": list(result.notes)}
        finish_run(results, metrics)
    return RecognizeSummary(results=results.path, detections=result.detections, clusters=result.clusters,
                            notes=result.notes, total_s=total, metrics=metrics)
