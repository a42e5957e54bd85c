"""Trajectory metrics and TUM/KITTI I/O: posekit next to evo on the slambook2 trajectories.

Run: ``cd /work/main && .venv/bin/python -m bench.eval_trajectory``

Cases (612 poses each, ``../shared/data/images/slambook2_trajectories``):

- ``read TUM`` -- ``posekit.io.tum.read_tum`` vs ``evo.tools.file_interface.read_tum_trajectory_file``;
- ``ATE se3`` / ``ATE sim3`` -- association (max 0.02 s) + Umeyama alignment + translation APE;
- ``RPE 1 frame`` -- translation RPE between consecutive poses;
- ``APE angle_deg se3`` / ``RPE 1 m full`` -- ``posekit.eval.trajectory_compare`` (what ``posekit traj``
  runs) with evo's pose relations, the CPU seconds of one call beside the wall-clock timings;
- ``read 100k TUM`` / ``write 100k TUM`` -- a synthetic 100,000-pose file (posekit only).

The ``value`` column is the RMSE each implementation reports; both must agree to ~1e-12.
evo is a peer (``pip install evo``); without it only the posekit rows are printed.
"""

from __future__ import annotations

import copy
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.harness import BenchTable, data_file, optional_peer, time_call
from posekit.eval.trajectory_compare import ape, rpe
from posekit.eval.trajectory_metrics import absolute_trajectory_error, relative_pose_error
from posekit.io.tum import read_tum, write_tum
from posekit.types.trajectory import Trajectory


def _posekit_ate(gt_path: Path, est_path: Path, align: str) -> float:
    ref, est = read_tum(gt_path).associate(read_tum(est_path), max_difference=0.02)
    return absolute_trajectory_error(ref, est, align=align).translation.rmse


def _posekit_rpe(gt_path: Path, est_path: Path) -> float:
    ref, est = read_tum(gt_path).associate(read_tum(est_path), max_difference=0.02)
    return relative_pose_error(ref, est, delta=1).translation.rmse


def _evo_ate(evo, gt_path: Path, est_path: Path, scale: bool) -> float:
    from evo.core import metrics, sync
    from evo.tools import file_interface

    ref = file_interface.read_tum_trajectory_file(str(gt_path))
    est = file_interface.read_tum_trajectory_file(str(est_path))
    ref, est = sync.associate_trajectories(ref, est, max_diff=0.02)
    est = copy.deepcopy(est)
    est.align(ref, correct_scale=scale)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    return float(ape.get_statistic(metrics.StatisticsType.rmse))


def _evo_rpe(evo, gt_path: Path, est_path: Path) -> float:
    from evo.core import metrics, sync
    from evo.tools import file_interface

    ref = file_interface.read_tum_trajectory_file(str(gt_path))
    est = file_interface.read_tum_trajectory_file(str(est_path))
    ref, est = sync.associate_trajectories(ref, est, max_diff=0.02)
    rpe = metrics.RPE(metrics.PoseRelation.translation_part, delta=1, delta_unit=metrics.Unit.frames)
    rpe.process_data((ref, est))
    return float(rpe.get_statistic(metrics.StatisticsType.rmse))


def _posekit_relation(gt_path: Path, est_path: Path, metric: str) -> float:
    ref, est = read_tum(gt_path).associate(read_tum(est_path), max_difference=0.02)
    if metric == "ape":
        return ape(ref, est, pose_relation="angle_deg", align="se3").stats.rmse
    return rpe(ref, est, pose_relation="full", delta=1.0, delta_unit="m").stats.rmse


def _evo_relation(gt_path: Path, est_path: Path, metric: str) -> float:
    from evo.core import metrics, sync
    from evo.tools import file_interface

    ref = file_interface.read_tum_trajectory_file(str(gt_path))
    est = file_interface.read_tum_trajectory_file(str(est_path))
    ref, est = sync.associate_trajectories(ref, est, max_diff=0.02)
    if metric == "ape":
        est = copy.deepcopy(est)
        est.align(ref)
        m: object = metrics.APE(metrics.PoseRelation.rotation_angle_deg)
    else:
        m = metrics.RPE(metrics.PoseRelation.full_transformation, delta=1.0, delta_unit=metrics.Unit.meters)
    m.process_data((ref, est))  # type: ignore[attr-defined]
    return float(m.get_statistic(metrics.StatisticsType.rmse))  # type: ignore[attr-defined]


def _cpu_s(fn) -> float:  # type: ignore[no-untyped-def]
    t0 = time.process_time()
    fn()
    return time.process_time() - t0


def _relation_rows(table: BenchTable, gt: Path, est: Path, evo: object) -> None:
    for metric, case in (("ape", "APE angle_deg se3"), ("rpe", "RPE 1 m full")):
        table.add(case, "posekit", time_call(lambda m=metric: _posekit_relation(gt, est, m)),
                  value=_posekit_relation(gt, est, metric), cpu_s=_cpu_s(lambda m=metric: _posekit_relation(gt, est, m)))
        if evo is not None:
            table.add(case, "evo", time_call(lambda m=metric: _evo_relation(gt, est, m)),
                      value=_evo_relation(gt, est, metric), cpu_s=_cpu_s(lambda m=metric: _evo_relation(gt, est, m)))


def main() -> None:
    gt = data_file("images/slambook2_trajectories/groundtruth.txt")
    est = data_file("images/slambook2_trajectories/estimated.txt")
    evo = optional_peer("evo")
    table = BenchTable("eval_trajectory", description="trajectory I/O and metrics, posekit vs evo (seconds)")
    table.add("read TUM (612)", "posekit", time_call(lambda: read_tum(gt)), poses=len(read_tum(gt)))
    if evo is not None:
        from evo.tools import file_interface

        table.add("read TUM (612)", "evo",
                  time_call(lambda: file_interface.read_tum_trajectory_file(str(gt))))
    for align in ("se3", "sim3"):
        case = f"ATE {align}"
        table.add(case, "posekit", time_call(lambda a=align: _posekit_ate(gt, est, a)),
                  value=_posekit_ate(gt, est, align))
        if evo is not None:
            scale = align == "sim3"
            table.add(case, "evo", time_call(lambda s=scale: _evo_ate(evo, gt, est, s)),
                      value=_evo_ate(evo, gt, est, scale))
    table.add("RPE 1 frame", "posekit", time_call(lambda: _posekit_rpe(gt, est)), value=_posekit_rpe(gt, est))
    if evo is not None:
        table.add("RPE 1 frame", "evo", time_call(lambda: _evo_rpe(evo, gt, est)),
                  value=_evo_rpe(evo, gt, est))
    _relation_rows(table, gt, est, evo)
    rng = np.random.default_rng(0)
    n = 100_000
    q = rng.normal(size=(n, 4))
    big = Trajectory.from_positions_quat_xyzw(1.6e9 + 0.01 * np.arange(n), rng.normal(size=(n, 3)), q)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "big.tum"
        table.add("write 100k TUM", "posekit", time_call(lambda: write_tum(big, path), repeat=3))
        table.add("read 100k TUM", "posekit", time_call(lambda: read_tum(path), repeat=3))
    table.finish()


if __name__ == "__main__":
    main()
