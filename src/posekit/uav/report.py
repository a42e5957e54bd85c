"""The results folder of a flight: trajectories, per-floor maps, plots and a one-page report."""

from __future__ import annotations

import csv
import io

import numpy as np

from posekit.mapping.multilevel import MultiLevelGrid
from posekit.mapping.occupancy_grid import OccupancyGridConfig
from posekit.results import ResultsDir
from posekit.uav.evaluate import FlightErrors, aligned_estimate
from posekit.uav.pipeline import EstimatorResult
from posekit.util.figures import save_figure

__all__ = ["build_level_grids", "write_flight_results"]


def build_level_grids(result: EstimatorResult, resolution: float = 0.05) -> MultiLevelGrid:
    """Occupancy grids per storey ray-cast from the keyframes at their estimated poses."""
    grids = MultiLevelGrid()
    grids.config = type(grids.config)(grid=OccupancyGridConfig(resolution=resolution))
    for level in result.scan_map.levels:
        grids.start_level(level.z_floor)
        for pose, pts in level.keyframes:
            r = np.hypot(pts[:, 0], pts[:, 1])
            a = np.arctan2(pts[:, 1], pts[:, 0])
            grids.insert_scan(pose, r, a)
    return grids


def _plots(result: EstimatorResult, truth, results: ResultsDir, grids: MultiLevelGrid) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from posekit.mapping.map_io import map_image

    d = result.diagnostics
    t = d["t"]
    names = []
    has_truth = truth is not None
    if has_truth:
        pos, yaw, gt_pos, _ = aligned_estimate(result, truth)
    else:
        pos, gt_pos = result.trajectory.positions, None

    fig = plt.figure(figsize=(9, 6))
    ax = fig.add_subplot(projection="3d")
    if has_truth:
        ax.plot(*gt_pos.T, color="0.6", lw=2.5, label="ground truth")
    ax.plot(*pos.T, color="tab:red", lw=1.0, label="estimate")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend()
    ax.set_title("3D trajectory")
    fig.tight_layout()
    save_figure(fig, results.file("trajectory_3d.png"), dpi=110)
    names.append("trajectory_3d.png")

    fig, axes = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    ax = axes[0]
    if has_truth:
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
    ax = axes[1]
    ax.plot(t, d["level"], color="tab:green", drawstyle="steps-post", label="map level")
    gated = d["down_gated"].astype(float) * 0.4
    ax.plot(t, gated, color="tab:gray", lw=0.8, label="down beams gated (MaxVariance)")
    ax.set_ylabel("level")
    ax.legend(loc="upper left", fontsize=8)
    ax = axes[2]
    if has_truth:
        ax.plot(t, 100 * np.linalg.norm(pos[:, :2] - gt_pos[:, :2], axis=1), lw=0.8, label="horizontal error [cm]")
        ax.plot(t, 100 * (pos[:, 2] - gt_pos[:, 2]), lw=0.8, label="altitude error [cm]")
    ax.plot(t, 10 * (1 - d["icp_ok"]), lw=0.6, color="k", alpha=0.5, label="ICP rejected (×10)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("error")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    save_figure(fig, results.file("altitude_and_errors.png"), dpi=110)
    names.append("altitude_and_errors.png")

    est_xy = result.trajectory.positions
    for level in grids.levels:
        img = map_image(level.grid)
        x0, y0, x1, y1 = level.grid.extent
        fig, ax = plt.subplots(figsize=(9, 6))
        ax.imshow(img, cmap="gray", extent=(x0, x1, y0, y1), origin="upper", vmin=0, vmax=255)
        sel = d["level"] == level.index
        ax.plot(est_xy[sel, 0], est_xy[sel, 1], ",", color="tab:red", alpha=0.6)
        ax.set_title(f"map level {level.index} (floor at z = {level.z_floor:.2f} m), estimated path in red")
        ax.set_xlabel("x [m] (estimator frame)")
        ax.set_ylabel("y [m]")
        fig.tight_layout()
        name = f"map_level{level.index}.png"
        save_figure(fig, results.file(name), dpi=110)
        names.append(name)
    return names


def write_flight_results(results: ResultsDir, result: EstimatorResult, truth=None,
                         errors: FlightErrors | None = None, extra: dict | None = None,
                         sim_seconds: float | None = None) -> None:
    """Write trajectories (TUM, KITTI), diagnostics CSV, maps (PNG, PGM+YAML), plots and report.md."""
    from posekit.io.kitti import write_kitti
    from posekit.io.tum import write_tum
    from posekit.mapping.map_io import write_map_server

    write_tum(result.trajectory, results.file("trajectory.tum"))
    write_kitti(result.trajectory, results.file("trajectory.kitti"))
    d = result.diagnostics
    buffer = io.StringIO()
    columns = [k for k in d if k != "altitude_source"] + ["altitude_source"]
    writer = csv.writer(buffer)
    writer.writerow(columns)
    for row in zip(*(d[c] for c in columns)):
        writer.writerow([f"{v:.6g}" if isinstance(v, float) else (int(v) if isinstance(v, (bool, np.bool_)) else v)
                         for v in row])
    results.write_text("diagnostics.csv", buffer.getvalue())
    grids = build_level_grids(result)
    for level in grids.levels:
        write_map_server(level.grid, results.file(f"map_level{level.index}.yaml"))
    figures = _plots(result, truth, results, grids)
    metrics = {"timings": result.timings, "storeys": result.storeys,
               "pose_graphs": [vars(g) for g in result.graphs], **(extra or {})}
    if sim_seconds is not None:
        metrics["timings"]["simulation_s"] = sim_seconds
    if errors is not None:
        metrics["errors"] = errors.as_dict()
    results.write_json("metrics.json", metrics)
    results.write_config(result.config)
    results.write_text("report.md", _report_text(result, errors, figures, metrics))


def _report_text(result: EstimatorResult, errors: FlightErrors | None, figures: list[str], metrics: dict) -> str:
    tm = result.timings
    d = result.diagnostics
    lines = ["# posekit flight report", ""]
    if "world" in metrics:
        lines += [f"World **{metrics['world']}**, seed {metrics.get('seed')}, faults: {metrics.get('faults') or 'none'}.", ""]
    lines += ["## Accuracy", ""]
    if errors is not None:
        goal = {"horizontal_ate_rmse": "≤ 0.05 m", "yaw_max_deg": "≤ 1°", "altitude_rmse": "≤ 0.03 m"}
        lines += ["| metric | value | goal |", "|---|---|---|"]
        for key, value in errors.as_dict().items():
            shown = f"{value:.4f}" if isinstance(value, float) else str(value)
            lines.append(f"| {key.replace('_', ' ')} | {shown} | {goal.get(key, '')} |")
    else:
        lines.append("No ground truth in this log: trajectory and maps only.")
    lines += ["", "## What the estimator did", "",
              f"- scans: {len(d['t'])}, ICP accepted: {100 * d['icp_ok'].mean():.1f} %, "
              f"EKF laser updates used: {100 * d['ekf_icp_used'].mean():.1f} %",
              f"- downward beams disregarded by the variance gate: {100 * d['down_gated'].mean():.1f} % of scans, "
              f"upward: {100 * d['up_gated'].mean():.1f} %, barometer used: {100 * d['baro_used'].mean():.1f} %",
              f"- storeys found (floor z): {', '.join(f'{s:.2f} m' for s in result.storeys)}; "
              f"map levels: {len(result.scan_map.levels)}",
              *[f"- level {g.level} pose graph: {g.keyframes} keyframes, {g.closures_found} loop closures found by "
                f"scan matching, {g.closures_accepted} accepted (max-mixture), χ² {g.chi2_before:.1f} → "
                f"{g.chi2_after:.1f}, largest keyframe correction {100 * g.max_keyframe_shift:.1f} cm"
                for g in result.graphs],
              "", "## Timings", "",
              f"- flight {tm['flight_s']:.1f} s, estimator {tm['estimator_s']:.1f} s "
              f"(**{tm['real_time_factor']:.1f}× real time**), of which ICP {tm['icp_s']:.1f} s"]
    if "simulation_s" in tm:
        lines.append(f"- simulation {tm['simulation_s']:.1f} s")
    lines += ["", "## Figures", ""]
    lines += [f"![{name}]({name})" for name in figures]
    return "\n".join(lines) + "\n"
