"""The results of ``posekit traj``: per-pose error CSVs, the two figures, ``report.md`` and the
metrics, written into a :class:`~posekit.results.ResultsDir`."""

from __future__ import annotations

import csv
import io
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.pyplot as plt
import numpy as np

from posekit.eval.trajectory_compare import PoseErrors
from posekit.results import ResultsDir
from posekit.types.trajectory import Trajectory
from posekit.util.figures import save_figure, save_plan_view

__all__ = ["errors_csv", "estimate_names", "traj_metrics", "write_traj_results"]

_STATS = ("rmse", "mean", "median", "std", "min", "max")


def estimate_names(paths: list[Path]) -> list[str]:
    """Short unique names of the estimate files (their stems, ``_2``, ``_3``... on repeats),
    safe in file names."""
    names: list[str] = []
    for p in paths:
        stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", p.name.split(".")[0] or p.name) or "estimate"
        name, k = stem, 2
        while name in names:
            name, k = f"{stem}_{k}", k + 1
        names.append(name)
    return names


def errors_csv(errors: PoseErrors) -> str:
    """One CSV row per pose (APE: ``time, error``) or pair (RPE: ``time, i, j, error``); times at full
    precision, the error column named with its unit."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    column = f"{errors.pose_relation}_{errors.unit}" if errors.unit else errors.pose_relation
    if errors.pairs is None:
        writer.writerow(["time_s", column])
        writer.writerows([repr(float(t)), repr(float(e))] for t, e in zip(errors.timestamps, errors.errors))
    else:
        writer.writerow(["time_s", "i", "j", column])
        writer.writerows([repr(float(t)), int(i), int(j), repr(float(e))]
                         for t, (i, j), e in zip(errors.timestamps, errors.pairs, errors.errors))
    return buffer.getvalue()


def traj_metrics(settings: Any, truth: Path, reference: Trajectory, paths: Mapping[str, Path],
                 estimates: Mapping[str, Trajectory], errors: Mapping[str, PoseErrors]) -> dict[str, Any]:
    """What ``metrics.json`` holds: the settings' meaning, and per estimate its file, pose counts, the
    error statistics (in ``unit``), the alignment and the path lengths (m)."""
    first = next(iter(errors.values()))
    out: dict[str, Any] = {"metric": settings.metric, "pose_relation": settings.pose_relation, "unit": first.unit,
                           "align": settings.align, "truth": str(Path(truth).resolve()), "truth_poses": len(reference),
                           "truth_path_length_m": reference.path_length(), "estimates": {}}
    for name, e in errors.items():
        a = e.alignment
        out["estimates"][name] = {
            "file": str(Path(paths[name]).resolve()), "poses": len(estimates[name]), "matched_poses": len(e.aligned),
            "compared": int(e.stats.n), **{k: getattr(e.stats, k) for k in (*_STATS, "sse")},
            "path_length_m": estimates[name].path_length(),
            "alignment": {"method": a.method, "scale": float(a.scale), "rotation": np.asarray(a.rotation).tolist(),
                          "translation_m": np.asarray(a.translation).tolist()},
        }
    return out


def _plot_trajectories(path: Path, reference: Trajectory, errors: Mapping[str, PoseErrors], title: str) -> None:
    matplotlib.use("Agg")
    fig, ax = plt.subplots(figsize=(8, 8), dpi=110)
    p = reference.as_se3().positions
    ax.plot(p[:, 0], p[:, 1], color="0.3", lw=1.4, ls="--", label="reference")
    for name, e in errors.items():
        q = e.aligned.positions
        ax.plot(q[:, 0], q[:, 1], lw=1.0, label=name)
    save_plan_view(fig, ax, title, path)


def _plot_errors(path: Path, errors: Mapping[str, PoseErrors], ylabel: str, title: str) -> None:
    matplotlib.use("Agg")
    fig, ax = plt.subplots(figsize=(9, 4), dpi=110)
    t0 = min(float(e.timestamps[0]) for e in errors.values())
    for name, e in errors.items():
        ax.plot(e.timestamps - t0, e.errors, lw=0.9, label=f"{name} (rmse {e.stats.rmse:.4g})")
    ax.set_xlabel("time since the first matched pose (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)


def _report(metrics: Mapping[str, Any], settings: Any, plot: bool) -> str:
    unit = metrics["unit"] or "unit-less"
    what = metrics["metric"].upper()
    if settings.metric == "rpe":
        what += f", delta {settings.delta:g} {settings.delta_unit}" + (", all pairs" if settings.all_pairs else "")
    lines = [f"# {what} against {metrics['truth']}", "",
             (f"Pose relation `{metrics['pose_relation']}` ({unit}); alignment `{metrics['align']}`; poses matched "
              f"by time within {settings.max_diff:g} s (offset {settings.t_offset:g} s)."), "",
             "| estimate | matched / poses | compared | " + " | ".join(f"{k} ({unit})" for k in _STATS)
             + " | scale | path (m) |",
             "|---|---|---|" + "---|" * len(_STATS) + "---|---|"]
    for name, m in metrics["estimates"].items():
        lines.append(f"| {name} | {m['matched_poses']} / {m['poses']} | {m['compared']} | "
                     + " | ".join(f"{m[k]:.6g}" for k in _STATS)
                     + f" | {m['alignment']['scale']:.6g} | {m['path_length_m']:.4g} |")
    lines += ["", f"Reference: {metrics['truth_poses']} poses, path {metrics['truth_path_length_m']:.4g} m.", ""]
    if plot:
        lines += ["![trajectories](trajectories.png)", "", "![errors](errors.png)", ""]
    lines += ["Per-pose errors: " + ", ".join(f"[errors_{n}.csv](errors_{n}.csv)" for n in metrics["estimates"]), ""]
    return "\n".join(lines)


def write_traj_results(results: ResultsDir, settings: Any, *, truth: Path, reference: Trajectory,
                       paths: Mapping[str, Path], estimates: Mapping[str, Trajectory],
                       errors: Mapping[str, PoseErrors], plot: bool = True) -> dict[str, Any]:
    """Write the CSVs, the figures (unless ``plot`` is False) and ``report.md``; return the metrics."""
    metrics = traj_metrics(settings, truth, reference, paths, estimates, errors)
    for name, e in errors.items():
        results.write_text(f"errors_{name}.csv", errors_csv(e))
    if plot:
        title = f"{settings.metric.upper()} {settings.pose_relation}, align {settings.align}"
        _plot_trajectories(results.file("trajectories.png"), reference, errors, f"{title} (xy)")
        unit = metrics["unit"]
        _plot_errors(results.file("errors.png"), errors, f"{settings.pose_relation}" + (f" ({unit})" if unit else ""),
                     title)
    results.write_text("report.md", _report(metrics, settings, plot))
    return metrics
