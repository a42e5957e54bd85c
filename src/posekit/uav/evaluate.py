"""Accuracy of a UAV estimate against the simulator's ground truth.

The estimator's world frame is fixed at take-off: origin below the body on the floor, x along
the initial heading.  The estimate is therefore compared with the ground truth after the one
transform known at take-off — the initial ground-truth position (x, y) and yaw — and nothing
is fitted afterwards, so drift is not hidden by an alignment.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from posekit.geometry.euler import euler_zyx_from_matrix
from posekit.geometry.so2 import wrap_angle
from posekit.sim.world import World
from posekit.types.trajectory import Trajectory
from posekit.uav.pipeline import EstimatorResult

__all__ = ["EvaluationConfig", "FlightErrors", "aligned_estimate", "evaluate_flight"]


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
