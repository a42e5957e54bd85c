"""The results of ``posekit lidar-map``: what ``lidar-odometry`` writes (from the corrected poses),
the graph, the loops, the odometry-only comparison, figures, metrics and the report."""

from __future__ import annotations

import csv
import io
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.pyplot as plt
import numpy as np

from posekit.apps.lidar_report import (
    LidarRun,
    read_truth,
    truth_at_steps,
    truth_metrics,
    write_lidar_results,
)
from posekit.geometry.se3 import se3_inverse
from posekit.io.g2o import write_g2o
from posekit.io.tum import write_tum
from posekit.odometry.lidar3d_map import map_crispness
from posekit.results import ResultsDir
from posekit.slam.lidar3d_mapping import Lidar3dMapResult
from posekit.types.trajectory import Trajectory
from posekit.util.figures import save_figure

__all__ = ["LidarMapRun", "loop_metrics", "loops_csv", "write_lidar_map_results"]


@dataclass(frozen=True, kw_only=True)
class LidarMapRun:
    """What :func:`posekit.apps.lidar_map.run_lidar_map_frames` produced: the odometry run (its
    poses, map and height map), the same scans with the corrected poses and rebuilt maps, and the
    keyframe graph."""

    odometry: LidarRun
    mapped: LidarRun
    graph: Lidar3dMapResult


def loops_csv(graph: Lidar3dMapResult) -> str:
    """One row per verified candidate and per injected loop: keyframes, scans, verdicts."""
    buffer = io.StringIO()
    w = csv.writer(buffer, lineterminator="\n")
    w.writerow(["i", "j", "scan_i", "scan_j", "separation_m", "distance_m", "gate_m", "verified", "fitness",
                "rmse_m", "yaw_searched", "injected", "accepted", "reason"])
    accepted = {(e.i, e.j, e.injected): bool(a) for e, a in zip(graph.loops, graph.loop_accepted)}
    kf = graph.keyframes
    for v in graph.verifications:
        c = v.candidate
        w.writerow([c.i, c.j, kf[c.i].scan, kf[c.j].scan, f"{c.separation:.2f}", f"{c.distance:.3f}", f"{c.gate:.2f}",
                    int(v.verified), f"{v.fitness:.3f}", f"{v.rmse:.4f}", int(v.yaw_searched), 0,
                    int(accepted.get((c.i, c.j, False), False)) if v.verified else 0, v.reason])
    for e, a in zip(graph.loops, graph.loop_accepted):
        if e.injected:
            w.writerow([e.i, e.j, kf[e.i].scan, kf[e.j].scan, f"{kf[e.j].distance - kf[e.i].distance:.2f}", "", "",
                        "", "", "", "", 1, int(a), ""])
    return buffer.getvalue()


def loop_metrics(graph: Lidar3dMapResult) -> dict[str, Any]:
    """Keyframe and loop counts: proposed, verified, accepted by the back-end, injected."""
    injected = np.array([e.injected for e in graph.loops], dtype=bool)
    acc = np.asarray(graph.loop_accepted, dtype=bool)
    reasons = Counter(v.reason.split(":")[0].split(" ")[0] for v in graph.verifications if not v.verified)
    return {"keyframes": len(graph.keyframes), "loops_proposed": len(graph.candidates),
            "loops_verified": int(sum(v.verified for v in graph.verifications)),
            "loops_accepted": int(acc[~injected].sum()) if acc.size else 0,
            "loops_injected": int(injected.sum()), "injected_loops_accepted": int(acc[injected].sum()) if acc.size else 0,
            "loops_yaw_searched": int(sum(v.yaw_searched for v in graph.verifications)),
            "loop_rejection_reasons": dict(reasons), "graph_solves": graph.solves,
            "mapping_cpu_seconds": graph.seconds}


def _final_error(path: Path, ref_file: tuple[Trajectory, bool], run: LidarRun, settings: Any) -> float:
    """Distance (m) between the last matched estimated and reference positions, the reference moved
    into the estimate's frame at the first matched scan."""
    sel, ref_m = truth_at_steps(path, ref_file[0], ref_file[1], run.steps, settings.truth_max_gap)
    est = run.trajectory()[sel]
    ref_m = ref_m.transformed(est.poses[0] @ se3_inverse(ref_m.poses[0]))
    return float(np.linalg.norm(est.positions[-1] - ref_m.positions[-1]))


def _truth(path: Path, run: LidarMapRun, settings: Any) -> tuple[dict[str, Any], Trajectory]:
    """Scores of the mapped and of the odometry trajectory against the reference."""
    ref_file = read_truth(path)
    out, ref_m = truth_metrics(path, ref_file, run.mapped.trajectory(), run.mapped, settings)
    odo, _ = truth_metrics(path, ref_file, run.odometry.trajectory(), run.odometry, settings)
    out["final_position_error_m"] = _final_error(path, ref_file, run.mapped, settings)
    out["odometry_final_position_error_m"] = _final_error(path, ref_file, run.odometry, settings)
    for key in ("ate_rmse_m", "kitti_translation_pct", "kitti_rotation_deg_per_m", "map_crispness_truth_poses_m"):
        if key in odo:
            out[f"odometry_{key}"] = odo[key]
    return out, ref_m


def _plot(path: Path, run: LidarMapRun, ref: Trajectory | None, title: str) -> None:
    matplotlib.use("Agg")
    fig, ax = plt.subplots(figsize=(9, 8), dpi=100)
    if ref is not None:
        ax.plot(ref.positions[:, 0], ref.positions[:, 1], color="tab:orange", lw=1.0, label="reference")
    odo = run.odometry.trajectory().positions
    ax.plot(odo[:, 0], odo[:, 1], color="tab:gray", lw=0.8, ls="--", label="lidar odometry")
    p = run.mapped.trajectory().positions
    ax.plot(p[:, 0], p[:, 1], color="tab:blue", lw=1.0, label="lidar map (optimised)")
    kp = run.graph.T_world_keyframe[:, :3, 3]
    for e, a in zip(run.graph.loops, run.graph.loop_accepted):
        colour = "tab:green" if a else "tab:red"
        ax.plot(kp[[e.i, e.j], 0], kp[[e.i, e.j], 1], color=colour, lw=0.8)
    ax.plot([], [], color="tab:green", label="accepted loop")
    ax.plot([], [], color="tab:red", label="rejected loop")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    save_figure(fig, path)


def _report(metrics: dict[str, Any], plot: bool) -> str:
    rows: list[tuple[str, Any]] = [
        ("scans", metrics["scans"]), ("status", metrics["status_counts"]), ("keyframes", metrics["keyframes"]),
        ("loops proposed / verified / accepted", (f"{metrics['loops_proposed']} / {metrics['loops_verified']} / "
                                                 f"{metrics['loops_accepted']}")),
        ("injected loops (accepted)", f"{metrics['loops_injected']} ({metrics['injected_loops_accepted']})"),
        ("CPU per scan (s)", f"{metrics['cpu_per_scan_s']:.4f}"), ("path length (m)", f"{metrics['path_length_m']:.2f}"),
        ("map points", metrics["map_points"])]
    for key in ("map_crispness_m", "odometry_map_crispness_m", "ate_rmse_m", "odometry_ate_rmse_m",
                "kitti_translation_pct", "odometry_kitti_translation_pct", "final_position_error_m",
                "odometry_final_position_error_m"):
        if key in metrics:
            rows.append((key, f"{metrics[key]:.4f}"))
    lines = ["# posekit lidar-map", "", f"Input: `{metrics['input']}` ({metrics['format']})", "",
             "| figure | value |", "|---|---|"] + [f"| {k} | {v} |" for k, v in rows]
    lines += ["", ("`odometry_*`: the same scans' lidar-odometry poses before the loop closures. "
              "`loops.csv` lists every verified candidate and the back-end's verdict.")]
    if plot:
        lines += ["", "![trajectory](trajectory.png)", "", "![height map](height_map.png)"]
    return "\n".join(lines) + "\n"


def write_lidar_map_results(results: ResultsDir, run: LidarMapRun, source: Any, settings: Any, *,
                            truth: Any = None, plot: bool = True) -> dict[str, Any]:
    """Write every file of the run folder and return the metrics (module notes of the job)."""
    metrics = write_lidar_results(results, run.mapped, source, settings, truth=None, plot=False)
    write_g2o(run.graph.graph, results.file("graph.g2o"))
    kf_times = np.array([kf.time for kf in run.graph.keyframes])
    write_tum(Trajectory(kf_times, run.graph.T_world_keyframe), results.file("keyframes.tum"))
    write_tum(run.odometry.trajectory(), results.file("trajectory_odometry.tum"))
    results.write_text("loops.csv", loops_csv(run.graph))
    metrics.update(loop_metrics(run.graph))
    if len(run.odometry.map_points) >= 8:
        metrics["odometry_map_crispness_m"] = map_crispness(run.odometry.map_points, radius=settings.crispness_radius,
                                                            max_neighbors=settings.crispness_neighbors)
    ref = None
    if truth is not None:
        extra, ref = _truth(Path(truth), run, settings)
        metrics.update(extra)
    if plot:
        _plot(results.file("trajectory.png"), run, ref, f"{Path(source.path).name}: {len(run.mapped.steps)} scans, "
              f"{metrics['loops_accepted']} loops")
    results.write_text("report.md", _report(metrics, plot))
    return metrics
