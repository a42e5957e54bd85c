"""Accuracy of a UAV estimate against the simulator's ground truth.

The estimator's world frame is fixed at take-off: origin below the body on the floor, x along
the initial heading.  The estimate is therefore compared with the ground truth after the one
transform known at take-off — the initial ground-truth position (x, y) and yaw — and nothing
is fitted afterwards, so drift is not hidden by an alignment.  Beside it,
``horizontal_ate_aligned_rmse`` is the ATE as the TUM benchmark and ``evo_ape --align`` compute
it: after the least-squares rigid (SE(2)) fit of the whole horizontal trajectory (Umeyama), which
leaves out a constant offset of the map frame (a heading error early in the flight).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from posekit.eval.trajectory_metrics import umeyama_alignment
from posekit.geometry.euler import euler_zyx_from_matrix
from posekit.geometry.so2 import wrap_angle
from posekit.sim.world import World
from posekit.types.trajectory import Trajectory
from posekit.uav.pipeline import EstimatorResult

__all__ = ["EvaluationConfig", "FlightErrors", "MapQuality", "aligned_estimate", "evaluate_flight", "map_quality"]


@dataclass(frozen=True)
class EvaluationConfig:
    """What counts as "over furniture" and as "a storey the flight visited"."""

    furniture_min_height: float = 0.05  # m: a surface this far above the storey's floor is furniture
    storey_min_clearance: float = 0.3  # m above a storey's floor (and below its ceiling) to be flying in it
    storey_min_seconds: float = 2.0  # s flown in a storey for it to count as visited


@dataclass(frozen=True, kw_only=True)
class FlightErrors:
    """Accuracy of one flight's estimate (m, degrees, counts and seconds, as named)."""

    horizontal_ate_rmse: float
    horizontal_ate_aligned_rmse: float  # after the SE(2) fit of the whole trajectory (TUM / evo --align)
    horizontal_ate_mean: float
    horizontal_ate_max: float
    yaw_rmse_deg: float
    yaw_max_deg: float
    roll_pitch_rmse_deg: float
    altitude_rmse: float
    altitude_rmse_over_furniture: float
    altitude_max: float
    storeys_detected: int
    storeys_true: int  # storeys of the world the flight visited
    map_levels: int
    seconds_over_furniture: float

    def as_dict(self) -> dict[str, float | int]:
        """The errors as a plain mapping (field order), e.g. for ``metrics.json``."""
        return dict(vars(self))


def aligned_estimate(result: EstimatorResult,
                     truth: Trajectory) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Estimated positions/yaw in the ground-truth frame, and the ground truth at the scan times.

    Parameters
    ----------
    result
        The estimator's output.
    truth
        Ground-truth ``T_world_body`` (interpolated at the scan times).

    Returns
    -------
    positions, yaw, true_positions, true_rotations
        ``(K, 3)`` and ``(K,)`` of the estimate in the ground-truth frame, ``(K, 3)`` and
        ``(K, 3, 3)`` of the ground truth.
    """
    t = result.trajectory.timestamps
    gt = truth.interpolate(t)
    x0, y0 = gt.positions[0, :2]
    _, _, yaw_gt = euler_zyx_from_matrix(gt.rotations)
    yaw0 = yaw_gt[0]
    c, s = np.cos(yaw0), np.sin(yaw0)
    est = result.trajectory.positions
    pos = np.column_stack([x0 + c * est[:, 0] - s * est[:, 1], y0 + s * est[:, 0] + c * est[:, 1], est[:, 2]])
    yaw = wrap_angle(result.diagnostics["yaw"] + yaw0)
    return pos, yaw, gt.positions, gt.rotations


def evaluate_flight(result: EstimatorResult, truth: Trajectory, world: World | None = None,
                    config: EvaluationConfig | None = None) -> FlightErrors:
    """Errors of ``result`` against the ground-truth trajectory ``truth``.

    Parameters
    ----------
    result
        The estimator's output.
    truth
        Ground-truth ``T_world_body``.
    world
        The simulated building, for the errors over furniture and the storeys visited
        (without it those are NaN and -1).
    config
        Thresholds of those two (defaults: :class:`EvaluationConfig`).

    Returns
    -------
    FlightErrors
    """
    cfg = config or EvaluationConfig()
    pos, yaw, gt_pos, gt_R = aligned_estimate(result, truth)
    roll_gt, pitch_gt, yaw_gt = euler_zyx_from_matrix(gt_R)
    horiz = np.linalg.norm(pos[:, :2] - gt_pos[:, :2], axis=1)
    R_fit, t_fit, _ = umeyama_alignment(pos[:, :2], gt_pos[:, :2])
    horiz_aligned = np.linalg.norm(pos[:, :2] @ R_fit.T + t_fit - gt_pos[:, :2], axis=1)
    dyaw = np.degrees(np.abs(wrap_angle(yaw - yaw_gt)))
    drp = np.degrees(np.concatenate([result.diagnostics["roll"] - roll_gt, result.diagnostics["pitch"] - pitch_gt]))
    dz = pos[:, 2] - gt_pos[:, 2]
    over = np.zeros(len(pos), dtype=bool)
    if world is not None:
        floors = np.array([world.floor_height_at(*p) for p in gt_pos])
        storey = np.array([max([lv.z_floor for lv in world.levels if lv.z_floor <= p[2] + 1e-6] or [0.0])
                           for p in gt_pos])
        over = floors > storey + cfg.furniture_min_height
    dt = float(np.median(np.diff(result.trajectory.timestamps))) if len(pos) > 1 else 0.0
    visited = -1
    if world is not None:
        # storeys the flight really spent time in (at least 2 s above the floor, below the ceiling)
        visited = sum(1 for lv in world.levels
                      if ((gt_pos[:, 2] > lv.z_floor + cfg.storey_min_clearance)
                          & (gt_pos[:, 2] < lv.z_ceiling)).sum() * dt >= cfg.storey_min_seconds)
    return FlightErrors(
        horizontal_ate_rmse=float(np.sqrt(np.mean(horiz**2))),
        horizontal_ate_aligned_rmse=float(np.sqrt(np.mean(horiz_aligned**2))),
        horizontal_ate_mean=float(horiz.mean()),
        horizontal_ate_max=float(horiz.max()),
        yaw_rmse_deg=float(np.sqrt(np.mean(dyaw**2))),
        yaw_max_deg=float(dyaw.max()),
        roll_pitch_rmse_deg=float(np.sqrt(np.mean(drp**2))),
        altitude_rmse=float(np.sqrt(np.mean(dz**2))),
        altitude_rmse_over_furniture=float(np.sqrt(np.mean(dz[over] ** 2))) if over.any() else float("nan"),
        altitude_max=float(np.abs(dz).max()),
        storeys_detected=len(result.storeys),
        storeys_true=visited,
        map_levels=len(result.scan_map.levels),
        seconds_over_furniture=float(over.sum() * dt),
    )


@dataclass(frozen=True, kw_only=True)
class MapQuality:
    """How well the per-storey maps (keyframe points) lie on the world's true walls.

    Attributes
    ----------
    points
        Map points scored (all levels).
    within_5cm, within_10cm
        Share of them within 5 / 10 cm of a true wall.
    outliers_30cm
        Share farther than 30 cm from any wall: ghosts (people, mixed pixels) or a map gone wrong.
    """

    points: int
    within_5cm: float
    within_10cm: float
    outliers_30cm: float

    def as_dict(self) -> dict[str, float | int]:
        """The scores as a plain mapping."""
        return dict(vars(self))


def _segment_distance(p: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """Distance (m) of points ``(N, 2)`` to the nearest of the segments ``walls[:, :4]``."""
    a, b = walls[:, 0:2], walls[:, 2:4]
    ab = b - a
    out = np.full(len(p), np.inf)
    for start in range(0, len(p), 4096):
        q = p[start:start + 4096, None, :]
        u = np.clip(((q - a) * ab).sum(axis=2) / np.maximum((ab**2).sum(axis=1), 1e-12), 0.0, 1.0)
        d = np.linalg.norm(q - (a + u[..., None] * ab), axis=2)
        out[start:start + 4096] = d.min(axis=1)
    return out


def _wall_distance(world: World, p: np.ndarray, z: float) -> np.ndarray:
    """Distance (m) of points ``(N, 2)`` to the walls of ``world`` at height ``z``."""
    out = np.full(len(p), np.inf)
    w = world.walls
    if len(w):
        at = w[(w[:, 4] <= z) & (w[:, 5] >= z)]
        if len(at):
            out = _segment_distance(p, at)
    g = world.grid
    if g is not None and g.z_lo <= z <= g.z_hi:
        dist = ndimage.distance_transform_edt(~g.occupied) * g.resolution
        rows, cols = g.cells_of(p)
        ok = (rows >= 0) & (rows < dist.shape[0]) & (cols >= 0) & (cols < dist.shape[1])
        grid_d = np.full(len(p), np.inf)
        grid_d[ok] = dist[rows[ok], cols[ok]]
        out = np.minimum(out, grid_d)
    return out


def map_quality(result: EstimatorResult, truth: Trajectory, world: World, flight_height: float = 1.2) -> MapQuality:
    """Score the keyframe maps of every level against the true walls at flight height.

    The map is put in the ground-truth frame by the take-off transform (as :func:`aligned_estimate`);
    estimator level ``k`` is the world's storey ``k``.
    """
    gt0 = truth.interpolate(result.trajectory.timestamps[:1])
    x0, y0 = gt0.positions[0, :2]
    yaw0 = float(euler_zyx_from_matrix(gt0.rotations)[2][0])
    c, s = np.cos(yaw0), np.sin(yaw0)
    dists = []
    for k, level in enumerate(result.scan_map.levels):
        if k >= len(world.levels) or not level.keyframes:
            continue
        pts = []
        for xyt, p in level.keyframes:
            ck, sk = np.cos(xyt[2]), np.sin(xyt[2])
            pts.append(np.column_stack([xyt[0] + ck * p[:, 0] - sk * p[:, 1], xyt[1] + sk * p[:, 0] + ck * p[:, 1]]))
        q = np.vstack(pts)
        q = np.column_stack([x0 + c * q[:, 0] - s * q[:, 1], y0 + s * q[:, 0] + c * q[:, 1]])
        dists.append(_wall_distance(world, q, world.levels[k].z_floor + flight_height))
    d = np.concatenate(dists) if dists else np.empty(0)
    n = max(len(d), 1)
    return MapQuality(points=len(d), within_5cm=float((d <= 0.05).sum() / n), within_10cm=float((d <= 0.10).sum() / n),
                      outliers_30cm=float((d > 0.30).sum() / n))
