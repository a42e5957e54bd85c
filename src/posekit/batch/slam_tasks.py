"""The task of ``posekit eval-slam``: one laser log -- read it, run SLAM, score it on its truth file
when one is given (:mod:`posekit.apps.slam_scoring`).  The batch job around it is
:func:`posekit.batch.eval_slam.run_eval_slam`."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from posekit.apps.log_inputs import read_odometry_inputs
from posekit.apps.slam_scoring import read_truth
from posekit.config import load_config
from posekit.geometry.se2 import xytheta_from_se2
from posekit.slam import SlamConfig, run_slam

__all__ = ["eval_slam_task"]


def eval_slam_task(log: str, reference: str | None, config: dict[str, Any], odometry: str = "auto",
                   first: int = 0, limit: int | None = None, window: float = 20.0) -> dict[str, Any]:
    """Task: SLAM over one log and its scores; returns metrics and the trajectory arrays.

    Parameters
    ----------
    log
        The laser log.
    reference
        Its truth file (a Kümmerle ``.relations`` file -> ``kummerle``, a GMapping-corrected log ->
        ``evaluation``), or ``None``.
    config
        The SLAM settings as a mapping (``config.yml``).
    odometry, first, limit, window
        As for ``posekit slam``.
    """
    cfg = load_config(SlamConfig, config)
    truth = None if reference is None else read_truth(reference, what=f"given for {log}")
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
    if truth is not None:
        out[truth.key] = truth.score(inputs, result, window=window)
    return out
