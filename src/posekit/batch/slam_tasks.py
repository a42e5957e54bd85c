"""``posekit eval-slam``: one task per laser log — read it, run SLAM, score it against a
GMapping-corrected reference log when one is given — and the summary over all logs."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from posekit.config import load_config
from posekit.errors import DataError
from posekit.geometry.se2 import xytheta_from_se2
from posekit.odometry.log_inputs import read_odometry_inputs
from posekit.slam import SlamConfig, run_slam
from posekit.slam.evaluate import score_kummerle

__all__ = ["eval_slam_task", "is_relations_file", "parse_log_spec", "score_slam", "summarize"]


def is_relations_file(path: str | os.PathLike[str]) -> bool:
    """True for a Kümmerle ``.relations`` file (by name, ``.relations[.gz|.bz2]``), False for a
    GMapping-corrected log."""
    name = Path(path).name.lower()
    for ext in (".gz", ".bz2"):
        name = name.removesuffix(ext)
    return name.endswith(".relations")


def parse_log_spec(spec: str) -> tuple[Path, Path | None]:
    """``LOG`` or ``LOG=REFERENCE`` → paths."""
    log, sep, ref = spec.partition("=")
    if sep and not ref:
        raise DataError(f"{spec!r}: expected LOG or LOG=REFERENCE_LOG")
    return Path(log), (Path(ref) if ref else None)


def score_slam(inputs, result, reference: str | os.PathLike[str], *, window: float = 20.0,
               closures_figure: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """Kümmerle relation error of ``result`` against the relations of the GMapping-corrected
    log ``reference`` and against their ICP-verified subset, and the loop closures'
    precision/recall (see :mod:`posekit.slam.evaluate`).  With ``closures_figure``, the raw
    scans around every closure that disagrees with the reference are drawn there
    (:func:`posekit.slam.closure_evidence.plot_closure_checks`; nothing is written when none does)."""
    from posekit.eval.trajectory_metrics import relation_error
    from posekit.io.carmen import read_carmen
    from posekit.slam.closure_evidence import plot_closure_checks
    from posekit.slam.evaluate import closure_truth, icp_verified_relations, reference_from_corrected

    n = len(result.times)
    ref = reference_from_corrected(inputs.scans[:n], inputs.times[:n], read_carmen(reference), window=window)
    trajectory = result.trajectory()
    r = relation_error(trajectory, ref.relations, max_difference=1e-6, missing="skip")
    verified = icp_verified_relations(ref, inputs.scans)
    closures = closure_truth(result, ref, scans=inputs.scans)
    out = {"reference": str(reference), "relations": len(r.used), "window_s": window,
           "matched_reference_keyframes": len(ref.raw_index),
           "trans_mean": r.translation.mean, "trans_std": r.translation.std,
           "rot_mean_deg": float(np.degrees(r.rotation.mean)), "rot_std_deg": float(np.degrees(r.rotation.std)),
           "verified_relations": verified.summary(), "closures": closures}
    if verified.relations:
        rv = relation_error(trajectory, verified.relations, max_difference=1e-6, missing="skip")
        out.update({"verified_trans_mean": rv.translation.mean, "verified_trans_std": rv.translation.std})
    off = closures["wrong"] + closures["disputed"]
    if closures_figure is not None and off:
        plot_closure_checks(result, ref, inputs.scans, off, closures_figure)
    return out


def eval_slam_task(log: str, reference: str | None, config: dict[str, Any], odometry: str = "auto",
                   first: int = 0, limit: int | None = None, window: float = 20.0) -> dict[str, Any]:
    """Task: SLAM over one log and its scores; returns metrics and the trajectory arrays."""
    cfg = load_config(SlamConfig, config)
    if reference is not None and not Path(reference).is_file():
        raise DataError(f"{reference}: reference log not found (given for {log})")
    t0, c0 = time.perf_counter(), time.process_time()
    spec, _, inputs = read_odometry_inputs(log, odometry=odometry, first=first, limit=limit)
    result = run_slam(inputs, cfg)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    traj = result.trajectory("base")
    out: dict[str, Any] = {
        "log": log, "format": spec.name, "odometry_source": inputs.odometry_source, "scans": len(result.times),
        "keyframes": len(result.keyframes), "closures_in_graph": len(result.loop_closures),
        "slam_wall_s": wall, "slam_cpu_s": cpu, "input_bytes": Path(log).stat().st_size,
        "times": np.asarray(traj.timestamps, dtype=np.float64), "poses_xytheta": xytheta_from_se2(traj.poses),
    }
    if reference is not None:
        if is_relations_file(reference):
            out["kummerle"] = score_kummerle(result, reference, window=window)
        else:
            out["evaluation"] = score_slam(inputs, result, reference, window=window)
    return out


SUMMARY_KEYS = ("scans", "keyframes", "closures_in_graph", "slam_wall_s", "slam_cpu_s")


def summarize(values: list[dict[str, Any]]) -> dict[str, Any]:
    """Per-log rows and their means (relation error and closures only over scored logs)."""
    rows = []
    for v in values:
        row = {k: v[k] for k in ("log", "format", "odometry_source", *SUMMARY_KEYS)}
        kr = v.get("kummerle")
        if kr:
            row.update({"reference": kr["relations_file"], "relations": kr["relations"],
                        "trans_mean": kr["all"]["trans_mean_m"], "trans_std": kr["all"]["trans_std_m"],
                        "rot_mean_deg": kr["all"]["rot_mean_deg"],
                        "local_trans_mean": (kr["local"] or {}).get("trans_mean_m"),
                        "revisit_trans_mean": (kr["revisit"] or {}).get("trans_mean_m"),
                        "over_0_5_m": kr["over_threshold"]})
        ev = v.get("evaluation")
        if ev:
            row.update({"reference": ev["reference"], "relations": ev["relations"], "trans_mean": ev["trans_mean"],
                        "trans_std": ev["trans_std"], "rot_mean_deg": ev["rot_mean_deg"],
                        "closure_precision": ev["closures"]["precision"], "closure_recall": ev["closures"]["recall"]})
        rows.append(row)
    mean = {k: float(np.mean([r[k] for r in rows])) for k in SUMMARY_KEYS}
    for k in ("trans_mean", "local_trans_mean", "revisit_trans_mean", "rot_mean_deg", "closure_precision",
              "closure_recall"):
        vals = [r[k] for r in rows if r.get(k) is not None]
        if vals:
            mean[k] = float(np.mean(vals))
    return {"logs": rows, "mean": mean, "total_slam_cpu_s": float(sum(r["slam_cpu_s"] for r in rows))}
