"""posekit's data as rerun entities: trajectories, maps, pose graphs, clouds, scans, detections.

Every function logs one kind of data to a ``rerun.RecordingStream`` under the entity path it is
given (``world/...``: the world frame, z up, metres).  Poses that change over time go on two time
lines: their stamps, on ``time`` (a duration, s) when they are relative, or on ``unix_time`` (a
timestamp) when they are Unix times (all above 1e8 s), since a rerun time line holds one type;
and ``frame`` (the pose's index).  The static things (a map, a cloud, the whole path) are logged once,
``static=True``.  rerun is imported in :func:`import_rerun` only, so posekit imports without it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from posekit.geometry.quaternion import quaternion_xyzw_from_matrix
from posekit.types.posegraph import PoseGraph
from posekit.types.trajectory import Trajectory
from posekit.util.optional import require

if TYPE_CHECKING:
    import rerun as rr

__all__ = [
    "TIME_LINE",
    "UNIX_TIME_ABOVE_S",
    "UNIX_TIME_LINE",
    "import_rerun",
    "log_boxes",
    "log_cloud",
    "log_grid_cells",
    "log_pose_graph",
    "log_scans",
    "log_text",
    "log_trajectory",
    "time_column",
]

#: Stamps all above this (s) are Unix times: they go on the ``unix_time`` line (dates), not on ``time``.
UNIX_TIME_ABOVE_S = 1e8
#: The time line of relative stamps (a duration, s) and the one of Unix stamps (a timestamp).
TIME_LINE, UNIX_TIME_LINE = "time", "unix_time"


def import_rerun() -> Any:
    """The ``rerun`` module, or :class:`posekit.errors.DependencyError` saying to install posekit[viz].

    The CLI calls it before a job whose results will be shown, so a missing rerun fails first."""
    return require("rerun", extra="viz", purpose="the rerun viewer (--rerun, --rerun-save, posekit view)")


def time_column(stamps_s: np.ndarray) -> Any:
    """The time line column of ``(N,)`` stamps in seconds: ``time`` (a duration) for relative
    stamps, ``unix_time`` (a timestamp) when every stamp is above :data:`UNIX_TIME_ABOVE_S`."""
    rr = import_rerun()
    stamps = np.asarray(stamps_s, dtype=np.float64)
    if len(stamps) and float(np.min(stamps)) > UNIX_TIME_ABOVE_S:
        return rr.TimeColumn(UNIX_TIME_LINE, timestamp=stamps)
    return rr.TimeColumn(TIME_LINE, duration=stamps)


def _se3(poses: np.ndarray) -> np.ndarray:
    """``(N, 3, 3)`` SE(2) or ``(N, 4, 4)`` SE(3) poses as ``(N, 4, 4)`` SE(3) (z = 0 for SE(2))."""
    if poses.shape[-1] == 4:
        return poses
    out = np.tile(np.eye(4), (len(poses), 1, 1))
    out[:, :2, :2] = poses[:, :2, :2]
    out[:, :2, 3] = poses[:, :2, 2]
    return out


def log_trajectory(rec: rr.RecordingStream, entity: str, traj: Trajectory, *,
                   color: tuple[int, int, int] = (40, 120, 220), axes_length_m: float = 0.3) -> int:
    """A trajectory as ``entity`` (the path, one static ``LineStrips3D``) and ``entity/pose`` (the moving
    ``T_world_body``: one ``Transform3D`` per pose on the ``time`` and ``frame`` lines, with axes).

    Parameters
    ----------
    traj
        ``T_world_body`` SE(2) (drawn at z = 0) or SE(3), metres.
    axes_length_m
        Length of the body's axes drawn at the moving pose (m).

    Returns
    -------
    int
        The number of poses logged (rows on ``entity/pose``).
    """
    rr = import_rerun()
    T = _se3(np.asarray(traj.poses, dtype=np.float64))
    positions = T[:, :3, 3]
    rec.log(entity, rr.LineStrips3D([positions], colors=[color], radii=rr.Radius.ui_points(1.5)), static=True)
    quat_xyzw = quaternion_xyzw_from_matrix(T[:, :3, :3])
    rec.log(f"{entity}/pose", rr.TransformAxes3D(axes_length_m), static=True)
    rec.send_columns(
        f"{entity}/pose",
        indexes=[time_column(traj.timestamps), rr.TimeColumn("frame", sequence=np.arange(len(T)))],
        columns=rr.Transform3D.columns(translation=positions, quaternion=quat_xyzw),
    )
    return len(T)


def log_cloud(rec: rr.RecordingStream, entity: str, xyz: np.ndarray, *, colors: np.ndarray | None = None,
              radius_m: float = 0.02, max_points: int) -> int:
    """``(N, 3)`` points (m, world frame) as one static ``Points3D``; NaN rows dropped, at most
    ``max_points`` kept (every k-th; the caller passes ``ViewSettings.max_cloud_points``).  ``colors``:
    ``(N, 3|4)`` uint8 or floats in [0, 1].

    Returns
    -------
    int
        The number of points logged.
    """
    rr = import_rerun()
    xyz = np.asarray(xyz, dtype=np.float64)
    keep = np.all(np.isfinite(xyz), axis=1)
    step = max(1, int(np.ceil(int(keep.sum()) / max(1, max_points))))
    index = np.flatnonzero(keep)[::step]
    kwargs: dict[str, Any] = {"radii": radius_m}
    if colors is not None:
        kwargs["colors"] = np.asarray(colors)[index]
    rec.log(entity, rr.Points3D(xyz[index], **kwargs), static=True)
    return len(index)


def log_grid_cells(rec: rr.RecordingStream, entity: str, cells_xy: np.ndarray, *, z_m: np.ndarray | float = 0.0,
                   resolution_m: float, colors: np.ndarray | tuple[int, int, int] = (30, 30, 30)) -> int:
    """Grid cells (their centres ``(N, 2)`` in m, at height ``z_m``) as one static ``Points3D``
    whose radius is half a cell: an occupancy map's occupied cells, a height map's ground."""
    rr = import_rerun()
    xyz = np.column_stack([cells_xy, np.broadcast_to(np.asarray(z_m, dtype=np.float64), (len(cells_xy),))])
    rec.log(entity, rr.Points3D(xyz, radii=0.5 * resolution_m, colors=colors), static=True)
    return len(xyz)


def log_pose_graph(rec: rr.RecordingStream, entity: str, graph: PoseGraph) -> dict[str, int]:
    """A pose graph as ``entity/nodes`` (``Points3D``, one per vertex), ``entity/edges`` (the
    odometry edges) and ``entity/loop_closures`` (the loop edges), each edge a two-point strip.

    Returns
    -------
    dict
        ``{"nodes": n, "edges": m_odometry, "loop_closures": m_loop}``.
    """
    rr = import_rerun()
    positions = _se3(np.asarray(graph.poses, dtype=np.float64))[:, :3, 3]
    rec.log(f"{entity}/nodes", rr.Points3D(positions, radii=rr.Radius.ui_points(3.0), colors=(90, 90, 90),
                                           labels=None), static=True)
    counts = {"nodes": len(positions)}
    for name, mask, color in (("edges", ~graph.is_loop, (120, 120, 120)), ("loop_closures", graph.is_loop,
                                                                           (230, 60, 40))):
        pairs = graph.edges[mask]
        strips = np.stack([positions[pairs[:, 0]], positions[pairs[:, 1]]], axis=1) if len(pairs) else \
            np.zeros((0, 2, 3))
        rec.log(f"{entity}/{name}", rr.LineStrips3D(strips, colors=color, radii=rr.Radius.ui_points(1.0)),
                static=True)
        counts[name] = len(pairs)
    return counts


def log_scans(rec: rr.RecordingStream, entity: str, stamps_s: np.ndarray, points_world: list[np.ndarray], *,
              frames: np.ndarray | None = None) -> int:
    """Laser scans in the world frame at the estimated poses, one ``Points3D`` per stamp on the
    ``time`` and ``frame`` lines (``points_world[k]``: ``(M_k, 2|3)`` m; ``frames``: ``(K,)`` the
    index of each scan's pose on the trajectory, default ``0..K-1``).  Returns the scans logged."""
    rr = import_rerun()
    if not points_world:
        return 0
    sizes = np.array([len(p) for p in points_world], dtype=np.int64)
    xyz = np.concatenate([np.column_stack([p[:, :2], p[:, 2] if p.shape[1] > 2 else np.zeros(len(p))])
                          for p in points_world]) if sizes.sum() else np.zeros((0, 3))
    rec.log(entity, rr.Points3D.from_fields(radii=rr.Radius.ui_points(1.5), colors=(220, 40, 160)), static=True)
    rec.send_columns(
        entity,
        indexes=[time_column(stamps_s), rr.TimeColumn("frame", sequence=np.arange(len(sizes)) if frames is None else frames)],
        columns=rr.Points3D.columns(positions=xyz).partition(sizes),
    )
    return len(sizes)


def log_boxes(rec: rr.RecordingStream, entity: str, T_world_object: np.ndarray, *, sizes_m: np.ndarray,
              centers_m: np.ndarray | None = None, label: str, color: tuple[int, int, int] = (40, 200, 80),
              axes_length_m: float = 0.1) -> None:
    """A detected object: ``entity`` is its frame (a static ``Transform3D`` of ``T_world_object``,
    4×4, m, with axes) and ``entity/box`` its bounding box in the object frame (``sizes_m`` (3,),
    centred at ``centers_m`` (3,), default the origin), labelled ``label``."""
    rr = import_rerun()
    T = np.asarray(T_world_object, dtype=np.float64)
    rec.log(entity, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]), static=True)
    rec.log(entity, rr.TransformAxes3D(axes_length_m), static=True)
    centers = np.zeros(3) if centers_m is None else np.asarray(centers_m, dtype=np.float64)
    rec.log(f"{entity}/box", rr.Boxes3D(sizes=[sizes_m], centers=[centers], labels=[label], colors=[color]),
            static=True)


def log_text(rec: rr.RecordingStream, entity: str, text: str, *, markdown: bool = True) -> None:
    """A static ``TextDocument`` (metrics, a report)."""
    rr = import_rerun()
    media = rr.MediaType.MARKDOWN if markdown else rr.MediaType.TEXT
    rec.log(entity, rr.TextDocument(text, media_type=media), static=True)
