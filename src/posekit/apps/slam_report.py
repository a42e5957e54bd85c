"""Results folder of a SLAM run: trajectories, pose graph, maps, metrics and a short report.

Files (all written atomically through :class:`~posekit.results.ResultsDir`):

``trajectory.tum``, ``trajectory.kitti`` (+ ``.times.txt``)
    optimised pose of the robot (``base_link``: the laser pose moved by the log's laser mount) at
    every processed scan;
``trajectory_laser.tum``
    the same in the laser's frame;
``odometry.tum``
    the local-map odometry before loop closure;
``graph.g2o``
    keyframe graph: odometry edges and the loop closures the robust back-end kept;
``map.pgm`` + ``map.yaml``, ``map.png``
    occupancy grid re-rendered from the optimised poses (map_server trinary PGM, the data; a grey
    PNG, a figure);
``trajectory.png``
    odometry vs optimised path, loop closures drawn between their nodes;
``closures.csv``, ``keyframes.csv``
    every verified candidate with its scores and verdicts; the graph's nodes (scan index, pose);
``report.md``
    counts, timings, and the evaluation when a truth file was given (``metrics.json`` holds the
    metrics :func:`write_results` returns: the job writes it with the run's status);
``relations_worst.png``
    with ``relations``: the worst Kümmerle relations drawn on the map.

With ``plot=False`` the figures (``map.png``, ``trajectory.png``, ``relations_worst.png``) are
left out; the map files ``map.pgm`` + ``map.yaml`` are data and always written.
"""

from __future__ import annotations

import csv
import io
import logging
import time
from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.pyplot as plt
import numpy as np

from posekit.apps.map_figure import plot_map_figure
from posekit.apps.report_md import metrics_tables
from posekit.errors import DataError
from posekit.io.g2o import write_g2o
from posekit.io.kitti import write_kitti
from posekit.io.tum import write_tum
from posekit.mapping.map_io import write_map_server
from posekit.mapping.occupancy_grid import OccupancyGrid, OccupancyGridConfig
from posekit.results import ResultsDir
from posekit.slam.config import SlamConfig
from posekit.slam.evaluate import score_kummerle
from posekit.slam.pipeline import SlamResult
from posekit.types.laserlog import PoseRelations
from posekit.types.trajectory import Trajectory
from posekit.util.figures import save_plan_view
from posekit.util.progress import Progress

log = logging.getLogger(__name__)

__all__ = ["render_map", "slam_metrics", "unmatched_scans", "write_results"]


def render_map(result: SlamResult, scans, config: OccupancyGridConfig, *, every_scan: bool = False,
               progress: Progress | None = None) -> OccupancyGrid:
    """Occupancy grid from the optimised poses of the keyframes (or of every scan).

    Parameters
    ----------
    result
        The SLAM result.
    scans
        The processed scans, indexed like ``result.times``.
    config
        The grid's settings.
    every_scan
        Insert every processed scan, not only the keyframes'.
    progress
        Receives the rays inserted.
    """
    idx = np.arange(len(result.times)) if every_scan else np.array([k.scan_index for k in result.keyframes])
    groups: dict[tuple, list[int]] = {}
    for i in idx:
        s = scans[int(i)]
        groups.setdefault((s.beam_count, s.angle_min, s.angle_increment, s.range_min, s.range_max), []).append(int(i))
    grid = OccupancyGrid(config)  # insert_scans grows it once per beam layout
    for (_, _, _, rmin, rmax), members in groups.items():
        members = sorted(members)
        ranges = np.stack([np.asarray(scans[i].ranges) for i in members])
        grid.insert_scans(result.poses_xytheta[members], ranges, scans[members[0]].angles,
                          range_min=rmin, range_max=rmax, progress=progress)
    return grid


def _plot_trajectory(path: Path, result: SlamResult, title: str) -> None:
    matplotlib.use("Agg")  # no display needed, none used (workers, ssh sessions)
    fig, ax = plt.subplots(figsize=(8, 8), dpi=110)
    o, p = result.odometry_xytheta, result.poses_xytheta
    ax.plot(o[:, 0], o[:, 1], color="tab:orange", lw=0.7, alpha=0.8, label="local-map odometry")
    ax.plot(p[:, 0], p[:, 1], color="tab:blue", lw=0.9, label="SLAM (optimised)")
    kp = np.array([p[k.scan_index] for k in result.keyframes]).reshape(-1, 3)
    for a in result.loop_closures:
        ax.plot(kp[[a.candidate, a.new], 0], kp[[a.candidate, a.new], 1], color="tab:green", lw=0.6)
    ax.plot([], [], color="tab:green", lw=0.6, label=f"loop closures ({len(result.loop_closures)})")
    save_plan_view(fig, ax, title, path)


def _closures_csv(result: SlamResult) -> str:
    buffer = io.StringIO()
    w = csv.writer(buffer, lineterminator="\n")
    w.writerow(["candidate", "new", "verified", "in_graph", "score", "fitness", "dx", "dy", "dtheta", "seconds", "reason"])
    for a in result.attempts:
        T = a.T_candidate_new
        w.writerow([a.candidate, a.new, int(a.verified), int(a.in_graph), f"{a.score:.4f}", f"{a.fitness:.4f}",
                    f"{T[0, 2]:.4f}", f"{T[1, 2]:.4f}", f"{np.arctan2(T[1, 0], T[0, 0]):.5f}", f"{a.seconds:.4f}",
                    a.reason])
    return buffer.getvalue()


def unmatched_scans(result: SlamResult) -> int:
    """Scans the front end could not register (odometry status ``failed`` or ``skipped``): their poses
    come from the odometry / constant-velocity prediction."""
    status = result.counts.odometry_status
    return int(sum(v for k, v in status.items() if k in ("failed", "skipped")))


def slam_metrics(result: SlamResult) -> dict:
    """Counts and timings of a run as a JSON-friendly dict."""
    # path_length_m is that of trajectory.tum (time order, what evo measures); a log whose stamps jitter
    # (intel.clf: 1,612 scans up to 0.9 s early) zigzags in time order, so the scan-order path is kept beside it
    scan_order = float(np.sum(np.hypot(*np.diff(result.poses_xytheta[:, :2], axis=0).T))) if len(result.times) > 1 else 0.0
    path = result.trajectory("base").path_length()
    return {"scans": len(result.times), "keyframes": len(result.keyframes), "path_length_m": path,
            "path_length_scan_order_m": scan_order,
            "scans_unmatched": unmatched_scans(result),
            "counts": result.counts.to_dict(), "timings_s": result.timings,
            "closures_verified": sum(a.verified for a in result.attempts),
            "closures_in_graph": len(result.loop_closures),
            "candidates_tried": len(result.attempts), "messages": result.messages,
            "interrupted": result.interrupted}


def _write_trajectories(results: ResultsDir, result: SlamResult) -> None:
    """trajectory.tum/.kitti, trajectory_laser.tum, odometry.tum, graph.g2o, closures.csv, keyframes.csv."""
    traj = result.trajectory("base")
    mount = ", ".join(f"{v:g}" for v in result.laser_in_base_xytheta)
    write_tum(traj, results.file("trajectory.tum"),
              header=f"posekit slam: optimised robot (base_link) poses; laser in base [x y theta] = [{mount}]")
    write_tum(result.trajectory("laser"), results.file("trajectory_laser.tum"),
              header="posekit slam: optimised laser poses")
    write_kitti(traj, results.file("trajectory.kitti"))
    order = np.argsort(result.times, kind="stable")
    keep = np.concatenate(([True], np.diff(result.times[order]) > 0))
    write_tum(Trajectory.from_xytheta(result.times[order][keep], result.odometry_xytheta[order][keep]),
              results.file("odometry.tum"), header="posekit slam: local-map odometry before loop closure")
    if result.graph is not None:
        write_g2o(result.graph.subset_edges(result.accepted), results.file("graph.g2o"))
    results.write_text("closures.csv", _closures_csv(result))
    results.write_text("keyframes.csv", "node,scan_index,time,x,y,theta\n" + "".join(
        f"{k.node},{k.scan_index},{k.time!r},{p[0]:.6f},{p[1]:.6f},{p[2]:.6f}\n"
        for k, p in zip(result.keyframes, result.poses_xytheta[[k.scan_index for k in result.keyframes]])))


def write_results(results: ResultsDir, result: SlamResult, scans, config: SlamConfig, *, title: str,
                  extra_metrics: dict | None = None, progress: Progress | None = None,
                  relations: PoseRelations | str | None = None, relations_source: str | None = None,
                  window: float = 20.0, plot: bool = True) -> dict:
    """Write every file of the folder but ``metrics.json`` (see the module notes); returns the metrics.

    Parameters
    ----------
    results, result, scans, config
        The folder, the SLAM result, the processed scans (indexed like ``result.times``) and the
        run's settings (its grid).
    title
        Title of the figures and the report.
    extra_metrics
        Added to the metrics (the log, its format, timings of the run).
    progress
        Receives the rays inserted into the map.
    relations, relations_source
        Kümmerle relations (a ``.relations`` file, or relations read from ``relations_source``) to
        score the run on (``metrics["kummerle"]``, ``relations_worst.png``).
    window
        Relations at most this far apart (s) are local, the rest revisits.
    plot
        Draw the figures (``map.png``, ``trajectory.png``, ``relations_worst.png``).
    """
    t0 = time.perf_counter()
    _write_trajectories(results, result)
    metrics = {**slam_metrics(result), **(extra_metrics or {})}
    t_map = time.perf_counter()
    grid = render_map(result, scans, config.grid, every_scan=config.map_every_scan, progress=progress)
    if plot:
        keyframes = np.array([result.poses_xytheta[k.scan_index, :2] for k in result.keyframes]).reshape(-1, 2)
        plot_map_figure(grid, result.poses_xytheta[:, :2], results.file("map.png"), title, keyframes_xy=keyframes)
    write_map_server(grid, results.file("map.yaml"))
    metrics["timings_s"] = {**metrics["timings_s"], "map_render": time.perf_counter() - t_map}
    if relations is not None:
        name = relations_source or str(relations)
        try:
            metrics["kummerle"] = score_kummerle(result, relations, window=window, grid=grid, title=title, source=name,
                                                 figure=results.file("relations_worst.png") if plot else None)
        except DataError as exc:  # e.g. a run stopped before the first relation's second pose
            log.warning("%s: not scored: %s", name, exc)
            result.messages.append(f"{name}: not scored: {exc}")
    if plot:
        _plot_trajectory(results.file("trajectory.png"), result, title)
    metrics["timings_s"]["write_results"] = time.perf_counter() - t0
    results.write_text("report.md", _report(result, metrics, title, plot=plot, results_path=results.path))
    return metrics


def _report(result: SlamResult, m: dict, title: str, *, plot: bool = True, results_path: Path = Path(".")) -> str:
    t = m["timings_s"]
    lines = [f"# SLAM: {title}", "",
             f"- status: {'**interrupted** (results cover the scans processed so far)' if result.interrupted else 'complete'}",
             f"- scans processed: {m['scans']}, keyframes: {m['keyframes']}, path {m['path_length_m']:.1f} m",
             (f"- loop closures: {m['candidates_tried']} candidates verified by correlative search, "
              f"{m['closures_verified']} passed verification, {m['closures_in_graph']} kept by the robust back-end"),
             (f"- odometry status: {_counts(m['counts'].get('odometry_status'))} ({m['scans_unmatched']} scans the front end "
              "could not match: their poses come from the odometry prediction)"),
             "", "## Timings (s)", "", "| stage | seconds |", "|---|---:|"]
    lines += [f"| {k} | {v:.2f} |" for k, v in t.items()]
    if "kummerle" in m:
        lines += _kummerle_section(m["kummerle"], float(np.min(result.times)) if len(result.times) else 0.0)
    if "evaluation" in m:
        lines += _evaluation_section(m["evaluation"], plot=plot and (results_path / "closures_off_reference.png").is_file())
    if result.messages:
        lines += ["", "## Input notes", ""] + [f"- {msg}" for msg in result.messages[:20]]
    if plot:
        lines += ["", "## Figures", "", "![map: occupancy grid, path and keyframes (m)](map.png)", "",
                  "![trajectory: odometry and optimised path, loop closures](trajectory.png)", ""]
        if "kummerle" in m:
            lines += ["![worst relations](relations_worst.png)", ""]
    else:
        lines += [""]
    return "\n".join(lines)


def _counts(counts: Any) -> str:
    """``first 1, matched 1499`` of a dict of counts."""
    if isinstance(counts, dict):
        return ", ".join(f"{k} {v}" for k, v in counts.items()) or "none"
    return str(counts)


def _kummerle_section(k: dict, t0: float) -> list[str]:
    lines = ["", f"## Kümmerle relations ({Path(k['relations_file']).name}, robot frame)", "",
             "| relations | count | translation (m) | rotation (°) | above 0.5 m |", "|---|---:|---:|---:|---:|"]
    for name in ("all", "local", "revisit"):
        g = k[name]
        if g is None:
            continue
        label = {"all": "all", "local": f"local (≤ {k['window_s']:g} s)", "revisit": f"revisit (> {k['window_s']:g} s)"}[name]
        lines.append(f"| {label} | {g['count']} | {g['trans_mean_m']:.4f} ± {g['trans_std_m']:.4f} | "
                     f"{g['rot_mean_deg']:.3f} ± {g['rot_std_deg']:.3f} | {100 * g['share_over']:.1f} % |")
    if k["skipped"]:
        lines.append(f"\n{k['skipped']} relations had no pose at one of their times (not scored).")
    lines += ["", "Worst relations (t1 → t2, seconds since the first scan):", ""]
    lines += [f"- {w['t1'] - t0:.1f} → {w['t2'] - t0:.1f}: {w['trans_m']:.3f} m, {w['rot_deg']:.2f}°" for w in k["worst"][:10]]
    return lines


#: Units of the evaluation's keys that name none.
_EVALUATION_UNITS = {"trans_mean": "m", "trans_std": "m", "verified_trans_mean": "m", "verified_trans_std": "m",
                     "reference_shift_xy_mean": "m", "reference_shift_xy_rms": "m", "reference_shift_theta_mean": "rad"}


def _evaluation_section(e: dict[str, Any], *, plot: bool) -> list[str]:
    """The GMapping-corrected-log diagnostic as tables (its closures' lists summarised), and the
    figure of the closures that disagree with the reference."""
    lines = ["", "## Evaluation against the GMapping-corrected log (diagnostic)", "",
             (f"Reference `{Path(str(e.get('reference', ''))).name}`: {e.get('relations')} relations drawn from "
              f"its keyframes at most {e.get('window_s')} s apart (not ground truth: GMapping's own estimate).")]
    scalars = {k: v for k, v in e.items() if k not in ("reference", "closures", "verified_relations")}
    lines += metrics_tables(scalars, level=3, title="Relation error", units=_EVALUATION_UNITS)
    if isinstance(e.get("verified_relations"), dict):
        lines += metrics_tables(e["verified_relations"], level=3, title="ICP-verified relations", units=_EVALUATION_UNITS)
    if isinstance(e.get("closures"), dict):
        lines += metrics_tables(e["closures"], level=3, title="Loop closures against the reference", units=_EVALUATION_UNITS)
    if plot:
        lines += ["", "![closures that disagree with the reference: the raw scans around each](closures_off_reference.png)"]
    return lines
