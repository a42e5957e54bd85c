"""The results folder of a flight (``posekit fly``, ``posekit demo``): trajectories, maps, figures, report.

:func:`write_flight_results` writes ``trajectory.tum`` / ``.kitti``, with ground truth
``groundtruth.tum`` (the truth at the scan times in the estimate's frame, see
:func:`groundtruth_in_estimate_frame`), ``diagnostics.csv`` (one row
per scan), the per-storey maps (``map_level<k>.pgm`` + ``.yaml``, ROS ``map_server``), unless
``plot`` is off the figures (``trajectory_3d.png``, ``altitude_and_errors.png``,
``map_level<k>.png``) and ``report.md``; it returns the metrics (timings, storeys, pose graphs,
the caller's extra entries and, with ground truth, the errors) for ``metrics.json``.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping
from typing import Any

import matplotlib
import matplotlib.pyplot as plt
import numpy as np

from posekit.apps.map_figure import plot_map_figure, storey_path_xy
from posekit.geometry.euler import euler_zyx_from_matrix
from posekit.geometry.se3 import se3_inverse
from posekit.io.kitti import write_kitti
from posekit.io.tum import write_tum
from posekit.mapping.map_io import write_map_server
from posekit.mapping.multilevel import MultiLevelConfig, MultiLevelGrid
from posekit.mapping.occupancy_grid import OccupancyGridConfig
from posekit.results import ResultsDir
from posekit.types.trajectory import Trajectory
from posekit.uav.evaluate import FlightErrors, aligned_estimate
from posekit.uav.pipeline import EstimatorResult
from posekit.util.figures import save_figure

__all__ = ["ALIGNMENT_NOTE", "build_level_grids", "groundtruth_in_estimate_frame", "write_flight_results"]

#: How the figures and the accuracy table put the estimate and the truth in one frame (report.md says it).
ALIGNMENT_NOTE = ("The errors and figures compare the estimate with the ground truth after an *origin alignment in "
                  "the plane*: the estimate's frame is moved onto the true pose at the first scan (x, y and yaw; "
                  "z, roll and pitch untouched; nothing fitted). `groundtruth.tum` is the ground truth at the scan "
                  "times in the estimate's frame, so `posekit traj trajectory.tum --truth groundtruth.tum` (or "
                  "`evo_ape tum groundtruth.tum trajectory.tum`) without alignment gives these errors (its "
                  "`trans_part` adds the altitude error to the horizontal one).")

#: Goals of the accuracy table in ``report.md``.
_GOALS = {"horizontal_ate_rmse": "≤ 0.05 m", "yaw_max_deg": "≤ 1°", "altitude_rmse": "≤ 0.03 m"}
#: Resolution of the figures.
_DPI = 110


def build_level_grids(result: EstimatorResult, resolution: float = 0.05) -> MultiLevelGrid:
    """Occupancy grids per storey (cells of ``resolution`` m) ray-cast from the keyframes at their
    estimated poses."""
    grids = MultiLevelGrid(MultiLevelConfig(grid=OccupancyGridConfig(resolution=resolution)))
    for level in result.scan_map.levels:
        grids.start_level(level.z_floor)
        for pose, pts in level.keyframes:
            r = np.hypot(pts[:, 0], pts[:, 1])
            a = np.arctan2(pts[:, 1], pts[:, 0])
            grids.insert_scan(pose, r, a)
    return grids


def groundtruth_in_estimate_frame(result: EstimatorResult, truth: Trajectory) -> Trajectory:
    """The ground truth at the estimate's times, ``T_est_body``.

    The estimate starts in its own frame; the report (:func:`posekit.uav.evaluate.aligned_estimate`)
    maps it into the world by ``T_world_est``, the planar pose (x, y, yaw) of the truth at the first
    scan.  This returns ``T_world_est^-1 T_world_body`` of the truth, so both files share one frame.
    """
    gt = truth.as_se3().interpolate(result.trajectory.timestamps)
    first = gt[:1]
    _, _, yaw0 = euler_zyx_from_matrix(first.rotations)
    c, s = float(np.cos(yaw0[0])), float(np.sin(yaw0[0]))
    T_world_est = np.eye(4)
    T_world_est[:2, :2] = [[c, -s], [s, c]]
    T_world_est[:2, 3] = first.positions[0, :2]
    return gt.transformed(se3_inverse(T_world_est))


def _diagnostics_csv(diagnostics: Mapping[str, np.ndarray]) -> str:
    """The per-scan diagnostics as CSV (``altitude_source`` last; floats to 6 digits, flags 0/1)."""
    buffer = io.StringIO()
    columns = [k for k in diagnostics if k != "altitude_source"] + ["altitude_source"]
    writer = csv.writer(buffer)
    writer.writerow(columns)
    for row in zip(*(diagnostics[c] for c in columns)):
        writer.writerow([f"{v:.6g}" if isinstance(v, float) else (int(v) if isinstance(v, (bool, np.bool_)) else v)
                         for v in row])
    return buffer.getvalue()


def _plot_trajectory_3d(pos: np.ndarray, gt_pos: np.ndarray | None, results: ResultsDir) -> str:
    """``trajectory_3d.png``: the estimate (and the ground truth) in 3D."""
    fig = plt.figure(figsize=(9, 6))
    ax = fig.add_subplot(projection="3d")
    if gt_pos is not None:
        ax.plot(*gt_pos.T, color="0.6", lw=2.5, label="ground truth")
    ax.plot(*pos.T, color="tab:red", lw=1.0, label="estimate")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend()
    ax.set_title("3D trajectory")
    fig.tight_layout()
    save_figure(fig, results.file("trajectory_3d.png"), dpi=_DPI)
    return "trajectory_3d.png"


def _draw_altitude(ax: Any, d: Mapping[str, np.ndarray], pos: np.ndarray, gt_pos: np.ndarray | None) -> None:
    """True and estimated altitude, the floor and ceiling levels, where the barometer was used."""
    t = d["t"]
    if gt_pos is not None:
        ax.plot(t, gt_pos[:, 2], color="0.6", lw=2.5, label="true altitude")
    ax.plot(t, pos[:, 2], color="tab:red", lw=1, label="estimated altitude")
    ax.plot(t, d["floor_level"], color="tab:brown", lw=1, label="floor level (estimated)")
    ax.plot(t, d["ceiling_level"], color="tab:purple", lw=1, ls="--", label="ceiling level (estimated)")
    baro = d["baro_used"]
    if baro.any():
        ax.fill_between(t, 0, 1, where=baro, transform=ax.get_xaxis_transform(), color="tab:orange", alpha=0.2,
                        label="barometer in use")
    ax.set_ylabel("z [m]")
    ax.legend(loc="upper left", fontsize=8, ncol=3)
    ax.set_title("altitude and floor over time")


def _draw_levels(ax: Any, d: Mapping[str, np.ndarray]) -> None:
    """The map level over time and the scans whose downward beams were gated."""
    ax.plot(d["t"], d["level"], color="tab:green", drawstyle="steps-post", label="map level")
    gated = d["down_gated"].astype(float) * 0.4
    ax.plot(d["t"], gated, color="tab:gray", lw=0.8, label="down beams gated (MaxVariance)")
    ax.set_ylabel("level")
    ax.legend(loc="upper left", fontsize=8)


def _draw_errors(ax: Any, d: Mapping[str, np.ndarray], pos: np.ndarray, gt_pos: np.ndarray | None) -> None:
    """Horizontal and altitude errors (with ground truth) and the rejected scan matches."""
    t = d["t"]
    if gt_pos is not None:
        ax.plot(t, 100 * np.linalg.norm(pos[:, :2] - gt_pos[:, :2], axis=1), lw=0.8, label="horizontal error [cm]")
        ax.plot(t, 100 * (pos[:, 2] - gt_pos[:, 2]), lw=0.8, label="altitude error [cm]")
    ax.plot(t, 10 * (1 - d["icp_ok"]), lw=0.6, color="k", alpha=0.5, label="ICP rejected (×10)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("error")
    ax.legend(loc="upper left", fontsize=8)


def _plot_altitude_and_errors(d: Mapping[str, np.ndarray], pos: np.ndarray, gt_pos: np.ndarray | None,
                              results: ResultsDir) -> str:
    """``altitude_and_errors.png``: altitude and floor, map level, errors over time."""
    fig, axes = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    _draw_altitude(axes[0], d, pos, gt_pos)
    _draw_levels(axes[1], d)
    _draw_errors(axes[2], d, pos, gt_pos)
    fig.tight_layout()
    save_figure(fig, results.file("altitude_and_errors.png"), dpi=_DPI)
    return "altitude_and_errors.png"


def _plot_level_maps(result: EstimatorResult, grids: MultiLevelGrid, results: ResultsDir) -> list[str]:
    """``map_level<k>.png``: each storey's map with the estimated path flown in it."""
    est_xy = result.trajectory.positions[:, :2]
    names = []
    for level in grids.levels:
        if 0 in level.grid.shape:
            continue
        name = f"map_level{level.index}.png"
        plot_map_figure(level.grid, storey_path_xy(est_xy, result.diagnostics["level"] == level.index),
                        results.file(name), f"map level {level.index} (floor at z = {level.z_floor:.2f} m)",
                        path_label="estimated path on this storey", frame="estimator frame")
        names.append(name)
    return names


def _plots(result: EstimatorResult, truth: Trajectory | None, results: ResultsDir,
           grids: MultiLevelGrid) -> list[str]:
    """Draw every figure of the flight; their file names."""
    matplotlib.use("Agg")
    if truth is not None:
        pos, _, gt_pos, _ = aligned_estimate(result, truth)
    else:
        pos, gt_pos = result.trajectory.positions, None
    return [_plot_trajectory_3d(pos, gt_pos, results),
            _plot_altitude_and_errors(result.diagnostics, pos, gt_pos, results),
            *_plot_level_maps(result, grids, results)]


def write_flight_results(results: ResultsDir, result: EstimatorResult, *, truth: Trajectory | None = None,
                         errors: FlightErrors | None = None, extra: Mapping[str, Any] | None = None,
                         sim_seconds: float | None = None, plot: bool = True) -> dict[str, Any]:
    """Write the flight's files into ``results`` (see the module notes); return its metrics.

    Parameters
    ----------
    results
        The run folder.
    result
        The estimator's output.
    truth, errors
        Ground truth (drawn in the figures) and the errors against it (the report's accuracy table).
    extra
        Entries added to the metrics after the pose graphs (the log, world, seed, faults...).
    sim_seconds
        Seconds the simulation took (``timings.simulation_s``), for a simulated flight.
    plot
        Draw the figures; without them ``report.md`` says they were skipped.
    """
    write_tum(result.trajectory, results.file("trajectory.tum"))
    write_kitti(result.trajectory, results.file("trajectory.kitti"))
    if truth is not None:
        write_tum(groundtruth_in_estimate_frame(result, truth), results.file("groundtruth.tum"),
                  header="posekit: ground truth at the scan times in the frame of trajectory.tum (T_est_body)")
    results.write_text("diagnostics.csv", _diagnostics_csv(result.diagnostics))
    grids = build_level_grids(result)
    for level in grids.levels:
        write_map_server(level.grid, results.file(f"map_level{level.index}.yaml"))
    figures = _plots(result, truth, results, grids) if plot else None
    timings = dict(result.timings)
    if sim_seconds is not None:
        timings["simulation_s"] = sim_seconds
    metrics: dict[str, Any] = {"timings": timings, "storeys": result.storeys,
                               "pose_graphs": [vars(g) for g in result.graphs], **(extra or {})}
    if errors is not None:
        metrics["errors"] = errors.as_dict()
    results.write_text("report.md", _report_text(result, errors, figures, metrics))
    return metrics


def _accuracy_lines(errors: FlightErrors | None) -> list[str]:
    """The accuracy table of the report (or the line saying there is no ground truth)."""
    if errors is None:
        return ["No ground truth in this log: trajectory and maps only."]
    lines = ["| metric | value | goal |", "|---|---|---|"]
    for key, value in errors.as_dict().items():
        shown = f"{value:.4f}" if isinstance(value, float) else str(value)
        lines.append(f"| {key.replace('_', ' ')} | {shown} | {_GOALS.get(key, '')} |")
    return lines


def _estimator_lines(result: EstimatorResult) -> list[str]:
    """What the estimator did: scan matches, gates, storeys, each level's pose graph."""
    d = result.diagnostics
    return [(f"- scans: {len(d['t'])}, ICP accepted: {100 * d['icp_ok'].mean():.1f} %, "
             f"EKF laser updates used: {100 * d['ekf_icp_used'].mean():.1f} %"),
            (f"- downward beams disregarded by the variance gate: {100 * d['down_gated'].mean():.1f} % of scans, "
             f"upward: {100 * d['up_gated'].mean():.1f} %, barometer used: {100 * d['baro_used'].mean():.1f} %"),
            (f"- storeys found (floor z): {', '.join(f'{s:.2f} m' for s in result.storeys)}; "
             f"map levels: {len(result.scan_map.levels)}"),
            *[f"- level {g.level} pose graph: {g.keyframes} keyframes, {g.closures_found} loop closures found by "
              f"scan matching, {g.closures_accepted} accepted (max-mixture), χ² {g.chi2_before:.1f} → "
              f"{g.chi2_after:.1f}, largest keyframe correction {100 * g.max_keyframe_shift:.1f} cm"
              for g in result.graphs]]


def _report_text(result: EstimatorResult, errors: FlightErrors | None, figures: list[str] | None,
                 metrics: Mapping[str, Any]) -> str:
    """``report.md``: the flight, its accuracy, what the estimator did, timings, figures."""
    tm = metrics["timings"]
    lines = ["# posekit flight report", ""]
    if "world" in metrics:
        lines += [(f"World **{metrics['world']}**, seed {metrics.get('seed')}, "
                   f"faults: {metrics.get('faults') or 'none'}."), ""]
    lines += ["## Accuracy", "", *_accuracy_lines(errors)]
    if errors is not None:
        lines += ["", ALIGNMENT_NOTE]
    lines += ["", "## What the estimator did", "", *_estimator_lines(result), "", "## Timings", "",
              (f"- flight {tm['flight_s']:.1f} s, estimator {tm['estimator_s']:.1f} s "
               f"(**{tm['real_time_factor']:.1f}× real time**), of which ICP {tm['icp_s']:.1f} s")]
    if "simulation_s" in tm:
        lines.append(f"- simulation {tm['simulation_s']:.1f} s")
    lines += ["", "## Figures", ""]
    if figures is None:
        lines.append("Figures were skipped (`plot=False`, `--no-plot`).")
    else:
        lines += [f"![{name}]({name})" for name in figures]
    return "\n".join(lines) + "\n"
