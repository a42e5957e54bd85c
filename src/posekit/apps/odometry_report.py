"""The results of ``posekit odometry``: trajectory files, per-scan diagnostics, the plot and the
metrics, written into a :class:`~posekit.results.ResultsDir` (as :mod:`posekit.apps.slam_report`
does for SLAM)."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import numpy as np

from posekit.geometry.se2 import se2_from_xytheta, transform_points_2d
from posekit.io.kitti import write_kitti
from posekit.io.tum import write_tum
from posekit.odometry.config import OdometryConfig
from posekit.odometry.pipeline import OdometryInputs
from posekit.odometry.result import OdometryResult, StepDiagnostics
from posekit.results import ResultsDir
from posekit.util.figures import save_plan_view

__all__ = ["diagnostics_csv", "odometry_metrics", "plot_odometry", "write_results"]


def plot_odometry(path: Path, result: OdometryResult, inputs: OdometryInputs, max_scans: int, title: str) -> None:
    """PNG of the path (laser and wheel odometry), failed registrations and up to ``max_scans``
    scans drawn at their estimated poses."""
    matplotlib.use("Agg")  # no display needed, none used (workers, ssh sessions)
    fig, ax = plt.subplots(figsize=(9, 9), dpi=110)
    poses = result.poses_xytheta
    if max_scans > 0:
        step = max(1, len(poses) // max_scans)
        parts = [transform_points_2d(se2_from_xytheta(poses[k]), inputs.scans[k].points())
                 for k in range(0, len(poses), step)]
        pts = np.concatenate(parts) if parts else np.zeros((0, 2))
        ax.scatter(pts[:, 0], pts[:, 1], s=0.05, c="0.35", linewidths=0, rasterized=True, label="scans")
    if inputs.odometry_xytheta is not None:
        o = inputs.odometry_xytheta
        ax.plot(o[:, 0], o[:, 1], color="tab:orange", lw=0.8, alpha=0.8, label="wheel odometry")
    ax.plot(poses[:, 0], poses[:, 1], color="tab:blue", lw=1.0, label="laser odometry")
    bad = np.array([s.status in ("failed", "skipped") for s in result.steps])
    if bad.any():
        ax.scatter(poses[bad, 0], poses[bad, 1], s=6, c="tab:red", label="registration failed (odometry used)")
    save_plan_view(fig, ax, title, path)


def diagnostics_csv(result: OdometryResult) -> str:
    """One CSV row per scan (:meth:`StepDiagnostics.columns`); times and poses at full precision."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(StepDiagnostics.columns())
    for step in result.steps:
        writer.writerow([repr(float(v)) if name in ("time", "x", "y", "theta") else (f"{v:.6g}" if isinstance(v, float) else v)
                         for name, v in zip(StepDiagnostics.columns(), step.row())])
    return buffer.getvalue()


def odometry_metrics(result: OdometryResult, inputs: OdometryInputs, cfg: OdometryConfig, seconds: float) -> dict:
    """Counts, timing, failure reasons, path length and the final offset from wheel odometry."""
    icp_ms = [1000 * s.icp_seconds for s in result.steps if s.status not in ("first", "skipped")]
    metrics = {
        "scans": len(inputs), "odometry_source": inputs.odometry_source,
        "mode": cfg.mode, "metric": cfg.icp.metric, "search": cfg.icp.search.backend, "fusion": cfg.fusion,
        "seconds": seconds, "scans_per_second": len(inputs) / seconds if seconds > 0 else None,
        "icp_ms_median": float(np.median(icp_ms)) if icp_ms else None,
        "status_counts": result.counts(), "failure_reasons": result.failure_reasons(),
        # of trajectory.tum (time order, what evo measures); the scan-order path differs when stamps jitter
        "path_length_m": result.trajectory().path_length(),
        "path_length_scan_order_m": float(np.sum(np.hypot(*np.diff([(s.x, s.y) for s in result.steps], axis=0).T)))
        if len(result.steps) > 1 else 0.0,
        "map_insertions": int(sum(s.inserted for s in result.steps)),
    }
    if inputs.odometry_xytheta is not None:
        d = result.poses_xytheta[-1, :2] - inputs.odometry_xytheta[-1, :2]
        metrics["final_offset_from_wheel_odometry_m"] = float(np.hypot(*d))
    return metrics


def write_results(results: ResultsDir, result: OdometryResult, inputs: OdometryInputs, cfg: OdometryConfig,
                  seconds: float, *, title: str, plot_scans: int = 400, extra_metrics: dict | None = None,
                  plot: bool = True) -> dict:
    """Write trajectory.tum/.kitti, diagnostics.csv and (with ``plot``) trajectory.png; returns the
    metrics (``extra_metrics`` first) for ``metrics.json``, which the job writes with the run's status."""
    traj = result.trajectory()
    write_tum(traj, results.file("trajectory.tum"))
    write_kitti(traj, results.file("trajectory.kitti"))
    results.write_text("diagnostics.csv", diagnostics_csv(result))
    if plot:
        plot_odometry(results.file("trajectory.png"), result, inputs, plot_scans, title)
    return {**(extra_metrics or {}), **odometry_metrics(result, inputs, cfg, seconds)}
