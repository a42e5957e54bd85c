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

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from posekit.apps.recognize_report import draw_overlay
from posekit.apps.run_folder import ProgressFactory, finish_run, no_progress, recorded_run
from posekit.config import config_to_dict
from posekit.errors import DataError, FormatError
from posekit.io.pcd import read_pcd
from posekit.io.ply import read_ply_cloud
from posekit.recognition.database import load_database
from posekit.recognition.pipeline_config import RecognitionConfig
from posekit.recognition.recognize import ClusterReport, Detection, RecognitionResult, recognize
from posekit.recognition.sensor_frame import pose_from_viewpoint, viewpoint_pose
from posekit.types.cloud import PointCloud

# RecognitionConfig is listed because it is this job's settings class (--config / --set).
__all__ = ["SCENE_READERS", "RecognitionConfig", "RecognizeSummary", "pose_from_viewpoint", "read_scene",
           "run_recognize"]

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
        millimetres, no point in front of the sensor, or none left by the filters.
    """
    settings = settings or RecognitionConfig()
    scene_path, db_path = Path(scene), Path(db)
    for path, what in ((scene_path, "scene cloud"), (db_path, "database (write one with 'posekit train')")):
        if not path.is_file():
            raise DataError(f"{path}: {what} not found")
    database = load_database(db_path)
    cloud = read_scene(scene_path)
    with recorded_run(output, "recognize", settings) as results:
        t0 = time.perf_counter()
        with bars("recognising", unit="clusters") as bar:
            result = recognize(cloud.xyz, database, settings, progress=bar, sensor_pose=sensor_pose,
                               viewpoint=viewpoint_pose(cloud))
        total = time.perf_counter() - t0
        results.write_json("detections.json", _detections_json(scene_path, db_path, result, total, settings))
        if plot:
            draw_overlay(results.file("overlay.png"), cloud, result, database, T_scene_sensor=result.T_scene_sensor)
        metrics = {"scene": str(scene_path), "database": str(db_path), "detections": len(result.detections),
                   "clusters": len(result.clusters), "objects": [d.object_name for d in result.detections],
                   "total_s": total}
        finish_run(results, metrics)
    return RecognizeSummary(results=results.path, detections=result.detections, clusters=result.clusters,
                            notes=result.notes, total_s=total, metrics=metrics)
