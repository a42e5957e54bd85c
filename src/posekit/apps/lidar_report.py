"""The results of ``posekit lidar-odometry``: trajectories, diagnostics, maps, figures, metrics, report."""

from __future__ import annotations

import csv
import io
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.pyplot as plt
import numpy as np

from posekit.errors import DataError, FormatError
from posekit.eval.kitti_drift import KITTI_LENGTHS, kitti_drift
from posekit.eval.trajectory_metrics import absolute_trajectory_error
from posekit.geometry.se3 import se3_inverse
from posekit.io.kitti import read_kitti, write_kitti
from posekit.io.pcd_write import write_pcd
from posekit.io.ply_write import write_ply
from posekit.io.tum import read_tum, write_tum
from posekit.mapping.height_map import HeightMap, write_height_map_png
from posekit.mapping.height_map_io import write_height_map
from posekit.odometry.lidar3d_local_map import Lidar3dStep
from posekit.odometry.lidar3d_map import VoxelMapBuilder, map_crispness
from posekit.results import ResultsDir
from posekit.types.cloud import PointCloud
from posekit.types.trajectory import Trajectory
from posekit.util.figures import save_figure

__all__ = ["LidarRun", "diagnostics_csv", "lidar_metrics", "read_truth", "truth_at_steps", "truth_metrics",
           "write_lidar_results"]

_COLUMNS = ("index", "time", "status", "x", "y", "z", "n_raw", "n_nonfinite", "n_points", "n_source",
            "iterations", "fitness", "sigma", "map_points", "inserted", "cpu_ms", "reason")


@dataclass(frozen=True, kw_only=True)
class LidarRun:
    """What :func:`posekit.apps.lidar_odometry.run_lidar_frames` produced."""

    steps: list[Lidar3dStep]
    out_of_order: int
    map_points: np.ndarray
    height_map: HeightMap
    wall_seconds: float
    cpu_seconds: float
    scans_kept: list[np.ndarray] | None
    map_rebuilds: int
    prior_scans: int = 0

    def trajectory(self) -> Trajectory:
        if not self.steps:
            raise DataError("no scan was processed: the input holds no usable scan")
        return Trajectory(np.array([s.time for s in self.steps]), np.stack([s.T_world_sensor for s in self.steps]))


def diagnostics_csv(steps: list[Lidar3dStep]) -> str:
    """One CSV row per scan (columns :data:`_COLUMNS`)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(_COLUMNS)
    for s in steps:
        x, y, z = s.T_world_sensor[:3, 3]
        writer.writerow([s.index, repr(s.time), s.status, repr(float(x)), repr(float(y)), repr(float(z)), s.n_raw,
                         s.n_nonfinite, len(s.points), s.n_source, s.iterations, f"{s.fitness:.4g}",
                         f"{s.sigma:.4g}", s.map_points, int(s.inserted), f"{1000 * s.seconds:.2f}", s.reason])
    return buffer.getvalue()


def _first_row_columns(path: Path) -> int:
    """Number of values on the first data line of a text file (0 when it has none)."""
    with open(path, "rb") as f:
        for line in f:
            text = line.strip()
            if text and not text.startswith(b"#"):
                return len(re.split(rb"[\s,]+", text))
    return 0


def read_truth(path: Path) -> tuple[Trajectory, bool]:
    """The reference file as read, and whether it is KITTI (12 columns, row ``k`` = scan ``k``).

    TUM is tried first; a file that is not TUM is read as KITTI only when its rows hold 12
    values, else the TUM reader's error (naming file and line) stands.
    """
    try:
        return read_tum(path).as_se3(), False
    except FormatError:
        if _first_row_columns(path) != 12:
            raise
    return read_kitti(path, times=np.arange(_count_lines(path), dtype=np.float64)), True


def _count_lines(path: Path) -> int:
    with open(path, "rb") as f:
        return sum(1 for line in f if line.strip() and not line.lstrip().startswith(b"#"))


def truth_at_steps(path: Path, ref: Trajectory, kitti: bool, steps: list[Lidar3dStep],
                    max_gap: float) -> tuple[np.ndarray, Trajectory]:
    """Positions in ``steps`` that have a reference pose, and those poses at the steps' times.

    KITTI: row ``step.index`` (the scan's index in the input, so ``--first``/``--limit`` and
    skipped scans pair right).  TUM: the reference interpolated at each step's time, where the
    time lies in the reference's span between samples at most ``max_gap`` (s) apart.

    Raises
    ------
    DataError
        A KITTI reference with fewer rows than the scans processed, or no step with a reference.
    """
    times = np.array([s.time for s in steps])
    if kitti:
        index = np.array([s.index for s in steps])
        if index.max() >= len(ref):
            raise DataError(f"{path}: {len(ref)} KITTI poses, but scan {int(index.max())} was processed; a "
                            "KITTI reference needs one pose per scan of the input (or give TUM with times)")
        return np.arange(len(steps)), Trajectory(times, ref.poses[index])
    t = ref.timestamps
    inside = (times >= t[0]) & (times <= t[-1])
    hi = np.clip(np.searchsorted(t, times, side="left"), 0, len(t) - 1)
    lo = np.clip(hi - 1, 0, len(t) - 1)
    exact = np.isclose(t[hi], times, rtol=0.0, atol=1e-9)
    sel = np.flatnonzero(inside & (exact | (t[hi] - t[lo] <= max_gap)))
    if sel.size == 0:
        raise DataError(f"{path}: no processed scan time lies within the reference's span "
                        f"[{t[0]!r}, {t[-1]!r}] with reference poses at most {max_gap} s apart")
    return sel, ref.interpolate(times[sel])


def truth_metrics(path: Path, ref_file: tuple[Trajectory, bool], traj: Trajectory, run: LidarRun,
                   settings: Any) -> tuple[dict[str, Any], Trajectory]:
    """Scores against the reference, and the reference at the matched steps in the run's frame."""
    sel, ref_m = truth_at_steps(path, ref_file[0], ref_file[1], run.steps, settings.truth_max_gap)
    est_m = traj[sel]
    # the reference in the estimate's frame at the first matched scan (the plot; ATE aligns anyway)
    ref_m = ref_m.transformed(est_m.poses[0] @ se3_inverse(ref_m.poses[0]))
    out: dict[str, Any] = {"truth": str(path), "truth_poses_matched": len(est_m)}
    ate = absolute_trajectory_error(ref_m, est_m, align="se3")
    out["ate_rmse_m"] = float(ate.translation.rmse)
    length = ref_m.path_length()
    lengths = KITTI_LENGTHS if length > 2 * KITTI_LENGTHS[0] else tuple(length * f for f in (0.1, 0.2, 0.3, 0.4, 0.5))
    drift = kitti_drift(ref_m.poses, est_m.poses, lengths=lengths)
    out.update(kitti_translation_pct=drift.translation_pct, kitti_rotation_deg_per_m=drift.rotation_deg_per_m,
               kitti_segment_lengths_m=list(drift.lengths), kitti_segments=drift.segments)
    if run.scans_kept is not None:
        ref_map = VoxelMapBuilder(settings.map_voxel)
        for k, T in zip(sel, ref_m.poses):  # paired by step, not by position in the reference
            if run.steps[k].status in ("first", "ok", "retried"):
                ref_map.add(run.scans_kept[k], T)
        out["map_crispness_truth_poses_m"] = map_crispness(ref_map.cloud(), radius=settings.crispness_radius,
                                                           max_neighbors=settings.crispness_neighbors)
    return out, ref_m


def lidar_metrics(run: LidarRun, source: Any, settings: Any) -> dict[str, Any]:
    """Counts, failures, timing, path length and map figures of a run."""
    counts = Counter(s.status for s in run.steps)
    counts["out_of_order"] = run.out_of_order
    reasons = Counter(s.reason.split(":")[0] for s in run.steps if s.status in ("failed", "skipped"))
    if run.out_of_order:
        reasons["time stamp not after the previous scan"] = run.out_of_order
    n = len(run.steps)
    traj = run.trajectory()
    registered = [s for s in run.steps if s.status in ("ok", "retried", "failed")]
    return {
        "input": str(Path(source.path).resolve()) if Path(source.path).exists() else str(source.path), "format": source.kind, "topic": source.topic, "scans": n + run.out_of_order,
        "scans_processed": n, "status_counts": dict(counts), "failure_reasons": dict(reasons),
        "failures": counts["failed"], "skipped": counts["skipped"] + run.out_of_order,
        "nonfinite_points_dropped": int(sum(s.n_nonfinite for s in run.steps)),
        "points_per_scan_mean": float(np.mean([s.n_raw for s in run.steps])),
        "source_points_mean": float(np.mean([s.n_source for s in registered])) if registered else 0.0,
        "wall_seconds": run.wall_seconds, "cpu_seconds": run.cpu_seconds,
        "cpu_per_scan_s": run.cpu_seconds / max(n, 1),
        "odometry_cpu_per_scan_s": float(np.mean([s.seconds for s in run.steps])),
        "scans_per_cpu_second": n / run.cpu_seconds if run.cpu_seconds > 0 else None,
        "path_length_m": traj.path_length(), "map_rebuilds": run.map_rebuilds,
        "map_points": len(run.map_points),
        "metric": settings.odometry.metric, "map_voxel_odometry_m": settings.odometry.map_voxel,
        "prior_scans": run.prior_scans,
    }


def _plot_trajectory(path: Path, traj: Trajectory, steps: list[Lidar3dStep], ref: Trajectory | None,
                     title: str) -> None:
    matplotlib.use("Agg")
    fig, (ax, az) = plt.subplots(1, 2, figsize=(13, 6), dpi=100, gridspec_kw={"width_ratios": [3, 2]})
    p = traj.positions
    if ref is not None:
        r = ref.positions
        ax.plot(r[:, 0], r[:, 1], color="tab:orange", lw=1.0, label="reference")
        az.plot(ref.distances(), r[:, 2], color="tab:orange", lw=1.0, label="reference")
    ax.plot(p[:, 0], p[:, 1], color="tab:blue", lw=1.0, label="lidar odometry")
    bad = np.array([s.status in ("failed", "skipped") for s in steps])
    if bad.any():
        ax.scatter(p[bad, 0], p[bad, 1], s=8, c="tab:red", label="failed / skipped")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=8)
    ax.set_title(title)
    az.plot(traj.distances(), p[:, 2], color="tab:blue", lw=1.0, label="lidar odometry")
    az.set_xlabel("distance travelled (m)")
    az.set_ylabel("z (m)")
    az.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)


def _report(metrics: dict[str, Any], plot: bool) -> str:
    rows = [("scans", metrics["scans"]), ("status", metrics["status_counts"]),
            ("failed registrations", metrics["failures"]), ("skipped scans", metrics["skipped"]),
            ("non-finite points dropped", metrics["nonfinite_points_dropped"]),
            ("CPU per scan (s)", f"{metrics['cpu_per_scan_s']:.4f}"), ("path length (m)", f"{metrics['path_length_m']:.2f}"),
            ("map points", metrics["map_points"]), ("map crispness (m)", f"{metrics.get('map_crispness_m', float('nan')):.4f}")]
    for key in ("ate_rmse_m", "kitti_translation_pct", "kitti_rotation_deg_per_m", "map_crispness_truth_poses_m"):
        if key in metrics:
            rows.append((key, f"{metrics[key]:.4f}"))
    lines = ["# posekit lidar-odometry", "", f"Input: `{metrics['input']}` ({metrics['format']})", "",
             "| figure | value |", "|---|---|"] + [f"| {k} | {v} |" for k, v in rows]
    if plot:
        lines += ["", "![trajectory](trajectory.png)", "", "![height map](height_map.png)"]
    return "\n".join(lines) + "\n"


def write_lidar_results(results: ResultsDir, run: LidarRun, source: Any, settings: Any, *,
                        truth: Any = None, plot: bool = True) -> dict[str, Any]:
    """Write every file of the run folder and return the metrics (module notes of the job)."""
    traj = run.trajectory()
    write_tum(traj, results.file("trajectory.tum"))
    write_kitti(traj, results.file("trajectory.kitti"))
    results.write_text("diagnostics.csv", diagnostics_csv(run.steps))
    metrics = lidar_metrics(run, source, settings)
    if len(run.map_points):
        cloud = PointCloud(xyz=run.map_points)
        write_ply(cloud, results.file("map.ply"))
        write_pcd(cloud, results.file("map.pcd"))
        metrics["map_crispness_m"] = map_crispness(run.map_points, radius=settings.crispness_radius,
                                                   max_neighbors=settings.crispness_neighbors)
    if run.height_map.point_count:
        est = run.height_map.estimate()
        write_height_map(est, results.file("height_map.yaml"), min_confidence=settings.height_map.min_confidence)
        write_height_map_png(est, results.file("height_map.png"))
        metrics["height_map_cells_known"] = int(np.isfinite(est.ground).sum())
        metrics["height_map_classes"] = est.class_fractions()
    ref = None
    if truth is not None:
        extra, ref = truth_metrics(Path(truth), read_truth(Path(truth)), traj, run, settings)
        metrics.update(extra)
    if plot:
        _plot_trajectory(results.file("trajectory.png"), traj, run.steps, ref,
                         f"{Path(source.path).name}: {len(run.steps)} scans")
    results.write_text("report.md", _report(metrics, plot))
    return metrics
