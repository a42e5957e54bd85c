"""A posekit results folder as a rerun recording: what ``posekit view`` and ``--rerun`` log.

The folder is read by the names the commands write (``posekit slam``, ``odometry``, ``fly``,
``demo``, ``optimize``, ``recognize``, ``objpose``, ``obstacles``, ``lidar-odometry``, ``traj``), each file that
is there becoming entities (world frame, z up, metres):

=============================================  ==============================================
file                                           entities
=============================================  ==============================================
``<name>.tum`` (or ``<name>.kitti`` + times)   ``world/<name>`` (path), ``world/<name>/pose``
``map.yaml``, ``map_level<k>.yaml``            ``world/map``, ``world/map_level<k>`` (occupied cells;
                                               a storey at its floor z, ``metrics.json`` ``storeys``)
``height_map.yaml``                            ``world/height_map`` (known cells at ground height)
``graph.g2o``                                  ``world/graph/{nodes,edges,loop_closures}``
``map.pcd`` / ``map.ply`` (other clouds)       ``world/map_cloud`` (``world/cloud/<name>``)
``detections.json`` (recognize)                ``world/scene_cloud``, ``world/sensor``,
                                               ``world/detections/<object>/<k>`` (+ ``/box``, ``/model``)
``objpose.json``                               ``world/detections/<kind>/0`` (+ ``/box``); world = camera
``obstacles.json``, ``path.txt``, ``obstacles.png``  ``world/obstacles/{points,path,waypoint}`` (the
                                               world of the poses file), ``images/obstacles``
``metrics.json`` of ``traj``                   ``world/truth``, ``world/estimates/<name>`` (aligned)
``metrics.json`` naming a ``log`` / ``input``   ``world/scan`` (slam, odometry, lidar-odometry: the scans
                                               at the estimated poses)
``metrics.json``, ``report.md``                ``metrics``, ``report`` (text)
=============================================  ==============================================

``world`` itself carries the view coordinates: z up (REP-103) for maps and trajectories, the
camera's x right / y down / z ahead for ``recognize`` and ``objpose`` folders.
"""

from __future__ import annotations

import json
import logging
import os
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from posekit.apps.rerun_entities import (
    import_rerun,
    log_boxes,
    log_cloud,
    log_grid_cells,
    log_pose_graph,
    log_text,
    log_trajectory,
)
from posekit.apps.rerun_scans import log_lidar_scans, log_log_scans
from posekit.apps.trajectory_files import read_trajectory
from posekit.errors import PosekitError
from posekit.graph.init_chain import fill_missing_poses
from posekit.io.g2o import read_g2o
from posekit.io.kitti import read_kitti, times_sidecar_path
from posekit.io.pcd import read_pcd
from posekit.io.ply import read_ply_cloud
from posekit.io.tum import read_tum
from posekit.mapping.height_map_io import read_height_map
from posekit.mapping.map_io import read_map_server
from posekit.recognition.database import load_database

if TYPE_CHECKING:
    import rerun as rr

    from posekit.apps.view import ViewSettings

__all__ = ["log_results_folder", "resolve_named_path"]

log = logging.getLogger(__name__)

#: The note of a ``recognize`` run whose scene was not in metres (``--units``).
_SCALED = re.compile(r"scaled by ([0-9.eE+-]+) to metres")

#: Height-map classes (``height_map.yaml``) as colours: unknown, drivable, steep, obstacle, uncertain.
CLASS_COLORS = np.array([[128, 128, 128], [60, 170, 70], [230, 160, 30], [200, 40, 40], [120, 120, 220]],
                        dtype=np.uint8)


def _part(name: str) -> str:
    """``name`` as one entity-path part (a ``/`` or a space in a file or object name escaped)."""
    return str(import_rerun().escape_entity_path_part(name))


def resolve_named_path(name: str, folder: Path) -> Path | None:
    """A path a run recorded (``metrics.json``'s ``log``, ``detections.json``'s ``scene``): as
    written (absolute, or relative to the current folder), else relative to the results folder."""
    for candidate in (Path(name), folder / name):
        if candidate.exists():
            return candidate
    log.warning("%s names %s, which is not there: not shown", folder, name)
    return None


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        log.warning("%s: not readable JSON (%s): not shown", path, exc)
        return {}
    return data if isinstance(data, dict) else {}


def _trajectories(rec: rr.RecordingStream, folder: Path, rows: dict[str, int]) -> None:
    """Every ``*.tum`` and every ``*.kitti`` without a TUM of the same name."""
    colors = {"trajectory": (40, 120, 220), "groundtruth": (60, 180, 60), "odometry": (200, 120, 40)}
    tum = sorted(folder.glob("*.tum"))
    kitti = [p for p in sorted(folder.glob("*.kitti")) if not p.with_suffix(".tum").exists()]
    for path in tum + kitti:
        if path.suffix == ".tum":
            traj = read_tum(path)
        elif times_sidecar_path(path).exists():
            traj = read_kitti(path)
        else:
            rows_in_file = sum(1 for line in path.read_text(encoding="utf-8").splitlines() if line.strip())
            traj = read_kitti(path, times=np.arange(rows_in_file, dtype=np.float64))  # no times: the index
        rows[f"world/{_part(path.stem)}/pose"] = log_trajectory(rec, f"world/{_part(path.stem)}", traj,
                                                         color=colors.get(path.stem, (150, 60, 200)))


def _map_height(stem: str, metrics: dict[str, Any]) -> float:
    """The z (m) of an occupancy map: ``map_level<k>`` of a UAV run at its storey's floor
    (``metrics.json`` ``storeys``), every other map at 0."""
    level = re.fullmatch(r"map_level(\d+)", stem)
    storeys = metrics.get("storeys")
    if level is None or not isinstance(storeys, list) or int(level.group(1)) >= len(storeys):
        return 0.0
    return float(storeys[int(level.group(1))])


def _maps(rec: rr.RecordingStream, folder: Path, rows: dict[str, int], metrics: dict[str, Any]) -> None:
    """Occupancy maps (map_server YAML + image) as their occupied cells (a UAV run's storeys at their
    floor heights); height maps as their ground."""
    for path in sorted(folder.glob("*.yaml")):
        entity = f"world/{_part(path.stem)}"
        text = path.read_text(encoding="utf-8", errors="replace")
        if "min_height:" in text:
            hm = read_height_map(path)
            iy, ix = np.nonzero(np.isfinite(hm.ground))
            xy = hm.origin_xy + (np.column_stack([ix, iy]) + 0.5) * hm.resolution
            colors = CLASS_COLORS[np.minimum(hm.classes[iy, ix], len(CLASS_COLORS) - 1)]
            rows[entity] = log_grid_cells(rec, entity, xy, z_m=hm.ground[iy, ix], resolution_m=hm.resolution,
                                          colors=colors)
        elif "occupied_thresh:" in text:
            grid = read_map_server(path)
            iy, ix = np.nonzero(grid.data == 100)
            ox, oy, yaw = grid.origin
            local = (np.column_stack([ix, iy]) + 0.5) * grid.resolution
            c, s = np.cos(yaw), np.sin(yaw)
            xy = np.column_stack([ox + c * local[:, 0] - s * local[:, 1], oy + s * local[:, 0] + c * local[:, 1]])
            rows[entity] = log_grid_cells(rec, entity, xy, z_m=_map_height(path.stem, metrics),
                                          resolution_m=grid.resolution)


def _graphs_and_clouds(rec: rr.RecordingStream, folder: Path, rows: dict[str, int], max_points: int) -> None:
    for path in sorted(folder.glob("*.g2o")):
        entity = "world/graph" if path.stem == "graph" else f"world/graph_{_part(path.stem)}"
        graph = read_g2o(path)
        counts = log_pose_graph(rec, entity, fill_missing_poses(graph) if graph.poses_missing else graph)
        rows.update({f"{entity}/{k}": v for k, v in counts.items()})
    clouds = sorted(folder.glob("*.pcd"))
    clouds += [p for p in sorted(folder.glob("*.ply")) if not p.with_suffix(".pcd").exists()]
    for path in clouds:
        cloud = read_pcd(path) if path.suffix == ".pcd" else read_ply_cloud(path)
        entity = "world/map_cloud" if path.stem == "map" else f"world/cloud/{_part(path.stem)}"
        rows[entity] = log_cloud(rec, entity, cloud.xyz, colors=cloud.colors, max_points=max_points)


def _scene_scale(data: dict[str, Any]) -> float:
    """The factor ``recognize`` scaled its scene by to metres (``--units``): from the run's note
    "... scaled by F to metres", else its ``units`` setting, else 1."""
    for note in data.get("notes", []):
        found = _SCALED.search(str(note))
        if found:
            return float(found.group(1))
    units = data.get("config", {}).get("units") if isinstance(data.get("config"), dict) else None
    return {"cm": 0.01, "mm": 0.001}.get(str(units), 1.0)


def _recognize(rec: rr.RecordingStream, folder: Path, rows: dict[str, int], max_points: int) -> None:
    """``detections.json``: the scene cloud, the sensor frame, each detection's frame, box and model."""
    data = _read_json(folder / "detections.json")
    scene = resolve_named_path(str(data["scene"]), folder) if "scene" in data else None
    if scene is not None:
        cloud = read_pcd(scene) if scene.suffix.lower() == ".pcd" else read_ply_cloud(scene)
        rows["world/scene_cloud"] = log_cloud(rec, "world/scene_cloud", cloud.xyz * _scene_scale(data),
                                              colors=cloud.colors,
                                              radius_m=0.002, max_points=max_points)
    if "T_scene_sensor" in data:
        rr = import_rerun()
        T = np.asarray(data["T_scene_sensor"], dtype=np.float64)
        rec.log("world/sensor", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]), static=True)
        rec.log("world/sensor", rr.TransformAxes3D(0.1), static=True)
    db_path = resolve_named_path(str(data["database"]), folder) if "database" in data else None
    db = load_database(db_path) if db_path is not None else None
    clusters = {c.get("index"): c for c in data.get("clusters", [])}
    counts: dict[str, int] = {}
    for det in data.get("detections", []):
        name = str(det["object"])
        k = counts.get(name, 0)
        counts[name] = k + 1
        entity = f"world/detections/{_part(name)}/{k}"
        label = f"{name} {float(det.get('score', float('nan'))):.2f}"
        if db is not None and name in db.object_names:
            points, _ = db.model_cloud(db.object_names.index(name))
            lo, hi = points.min(axis=0), points.max(axis=0)
            log_boxes(rec, entity, np.asarray(det["T_camera_object"]), sizes_m=hi - lo, centers_m=(lo + hi) / 2,
                      label=label)
            log_cloud(rec, f"{entity}/model", points, radius_m=0.002, max_points=max_points)
        else:  # no database: a cube the size of the detected cluster
            extent = float(clusters.get(det.get("cluster"), {}).get("extent_m", 0.1))
            log_boxes(rec, entity, np.asarray(det["T_camera_object"]), sizes_m=np.full(3, extent), label=label)
        rows[entity] = 1
    rows["world/detections"] = sum(counts.values())


def _objpose(rec: rr.RecordingStream, folder: Path, rows: dict[str, int]) -> None:
    """``objpose.json``: the posed model's frame and its box (world = the camera frame)."""
    data = _read_json(folder / "objpose.json")
    if "T_camera_model" not in data:
        return
    model = data.get("model", {})
    kind = str(model.get("kind", "model"))
    if "size_m" in model:
        sizes = np.asarray(model["size_m"], dtype=np.float64)
    elif "radius_m" in model and "height_m" in model:
        sizes = np.array([2 * model["radius_m"], 2 * model["radius_m"], model["height_m"]], dtype=np.float64)
    else:
        sizes = np.full(3, 2 * float(model.get("radius_m", 0.05)))
    label = f"{kind} {'valid' if data.get('valid') else 'rejected'}"
    color = (40, 200, 80) if data.get("valid") else (220, 50, 50)
    log_boxes(rec, f"world/detections/{_part(kind)}/0", np.asarray(data["T_camera_model"]), sizes_m=sizes, label=label,
              color=color)
    rows[f"world/detections/{_part(kind)}/0"] = 1
    rows["world/detections"] = 1


def _obstacles(rec: rr.RecordingStream, folder: Path, rows: dict[str, int]) -> None:
    """``posekit obstacles``: the ranged keypoints (red near, blue far), the planned path and waypoint
    in the world of the poses file, and the annotated image."""
    rr = import_rerun()
    data = _read_json(folder / "obstacles.json")
    valid = [p for p in data.get("points", []) if p.get("valid")]
    if valid:
        xyz = np.asarray([p["point_world"] for p in valid], dtype=np.float64).reshape(-1, 3)
        d = np.asarray([p["distance_m"] for p in valid], dtype=np.float64)
        near = np.clip((d - d.min()) / max(float(np.ptp(d)), 1e-9), 0.0, 1.0)[:, None]
        colors = (np.array([230, 40, 40]) * (1 - near) + np.array([40, 80, 230]) * near).astype(np.uint8)
        rec.log("world/obstacles/points", rr.Points3D(xyz, colors=colors, radii=0.02), static=True)
        rows["world/obstacles/points"] = len(xyz)
    if (folder / "path.txt").is_file():
        path = np.loadtxt(folder / "path.txt", ndmin=2)
        if path.shape[0] >= 2 and path.shape[1] == 3:
            rec.log("world/obstacles/path", rr.LineStrips3D([path], colors=(40, 200, 80)), static=True)
            rows["world/obstacles/path"] = len(path)
    waypoint = data.get("waypoint", {})
    if waypoint.get("valid") and waypoint.get("waypoint_world") is not None:
        rec.log("world/obstacles/waypoint", rr.Points3D([waypoint["waypoint_world"]], colors=(40, 200, 80), radii=0.08,
                                                        labels="waypoint"), static=True)
        rows["world/obstacles/waypoint"] = 1
    if (folder / "obstacles.png").is_file():
        rec.log("images/obstacles", rr.EncodedImage(path=folder / "obstacles.png"), static=True)
        rows["images/obstacles"] = 1


def _traj_inputs(rec: rr.RecordingStream, folder: Path, metrics: dict[str, Any], rows: dict[str, int]) -> None:
    """``posekit traj``: the reference and each estimate (with the alignment the metrics used)."""
    truth = resolve_named_path(str(metrics["truth"]), folder)
    if truth is not None:
        rows["world/truth/pose"] = log_trajectory(rec, "world/truth", read_trajectory(truth)[1], color=(60, 180, 60))
    for name, est in metrics.get("estimates", {}).items():
        path = resolve_named_path(str(est.get("file", "")), folder) if isinstance(est, dict) else None
        if path is None:
            continue
        traj = read_trajectory(path)[1].as_se3()
        align = est.get("alignment", {})
        if "rotation" in align and "translation_m" in align:  # T_ref_body = s R p + t, R R_i
            T = np.eye(4)
            T[:3, :3] = float(align.get("scale", 1.0)) * np.asarray(align["rotation"], dtype=np.float64)
            T[:3, 3] = np.asarray(align["translation_m"], dtype=np.float64)
            poses = np.einsum("ij,njk->nik", T, traj.poses)
            poses[:, :3, :3] /= float(align.get("scale", 1.0))
            traj = type(traj)(traj.timestamps, poses)
        rows[f"world/estimates/{_part(name)}/pose"] = log_trajectory(rec, f"world/estimates/{_part(name)}", traj)


def _texts(rec: rr.RecordingStream, folder: Path, metrics: dict[str, Any]) -> None:
    if metrics:
        log_text(rec, "metrics", "```json\n" + json.dumps(metrics, indent=2, default=str)[:200_000] + "\n```")
    report = folder / "report.md"
    if report.is_file():
        log_text(rec, "report", report.read_text(encoding="utf-8", errors="replace"))


def log_results_folder(rec: rr.RecordingStream, folder: str | os.PathLike[str],
                       settings: ViewSettings) -> dict[str, int]:
    """Log every file of a results folder that posekit knows (see the module notes) to ``rec``.

    Parameters
    ----------
    folder
        A run folder (``results/slam/latest``) holding ``status.json``/``metrics.json``.
    settings
        The caps and switches of :class:`posekit.apps.view.ViewSettings`.

    Returns
    -------
    dict
        Entity path → rows logged (poses of a trajectory, points of a map or cloud, edges, scans,
        detections), in the order logged.

    Raises
    ------
    posekit.errors.PosekitError
        A file of the folder is malformed (its reader's error, naming the file and line).
    """
    folder = Path(folder)
    rows: dict[str, int] = {}
    rr = import_rerun()
    camera_frame = (folder / "detections.json").is_file() or (folder / "objpose.json").is_file()
    # maps and trajectories: REP-103 world, z up; recognize / objpose: the camera's frame (x right, y down, z ahead)
    rec.log("world", rr.ViewCoordinates.RDF if camera_frame else rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    metrics = _read_json(folder / "metrics.json") if (folder / "metrics.json").is_file() else {}
    _trajectories(rec, folder, rows)
    _maps(rec, folder, rows, metrics)
    _graphs_and_clouds(rec, folder, rows, settings.max_cloud_points)
    if (folder / "detections.json").is_file():
        _recognize(rec, folder, rows, settings.max_cloud_points)
    if (folder / "objpose.json").is_file():
        _objpose(rec, folder, rows)
    if (folder / "obstacles.json").is_file():
        _obstacles(rec, folder, rows)
    if "truth" in metrics and "estimates" in metrics:
        _traj_inputs(rec, folder, metrics, rows)
    if settings.scans and "log" in metrics:
        log_path = resolve_named_path(str(metrics["log"]), folder)
        if log_path is not None:
            try:
                rows["world/scan"] = log_log_scans(rec, folder, log_path, metrics.get("format"), settings)
            except PosekitError as exc:  # the log changed or moved: the rest of the folder still shows
                log.warning("scans of %s not shown: %s", log_path, exc)
    if settings.scans and "input" in metrics and (folder / "trajectory.tum").is_file():
        input_path = resolve_named_path(str(metrics["input"]), folder)
        if input_path is not None:
            try:
                rows["world/scan"] = log_lidar_scans(rec, folder, input_path, metrics.get("format"),
                                                     metrics.get("topic"), settings)
            except PosekitError as exc:
                log.warning("scans of %s not shown: %s", input_path, exc)
    _texts(rec, folder, metrics)
    return rows
