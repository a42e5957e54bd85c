"""Registration inside the UAV estimator (issue 24, speed): the three hot spots, before and after.

* ``target``: the level map rebuilt after every keyframe. A map grown from the GMapping-corrected
  Intel scans (``laser/radish_corrected/intel-corrected.log.gz``, a keyframe every 0.25 m / 8°,
  first point per 5 cm voxel, as ``posekit.uav.slam`` does): ``build_target`` with all normals
  recomputed (before) vs ``build_target(..., previous=old_target)`` (after; the normals of
  unchanged neighbourhoods reused). Both give the same normals (checked every keyframe).
* ``censi``: the Censi covariance of the final point-to-line pairs, isotropic noise (the UAV
  setting) — numpy (before) vs the compiled kernel (after), on real Intel scan pairs.
* ``voxel``: ``voxel_downsample`` of scans and of the map — numpy vs compiled.

Run: ``cd /work/main && .venv/bin/python -m bench.uav_registration`` (≈ 1 min, one thread).
Writes ``bench/out/uav_registration.json``. Timings: wall and CPU (``cpu_*``; the stable column
on a shared machine).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import math
import statistics
import time

import numpy as np

from bench.harness import BenchTable, data_file
from posekit.registration import IcpConfig, build_target, compiled, icp_2d
from posekit.registration.config import (
    CovarianceConfig,
    MinimizerConfig,
    PreprocessConfig,
    RejectionConfig,
    SearchConfig,
)
from posekit.registration.covariance import censi_covariance
from posekit.registration.preprocess import voxel_downsample

# the UAV scan-to-map settings (posekit.uav.slam._default_icp)
UAV_ICP = IcpConfig(preprocess=PreprocessConfig(voxel_size=0.08, target_voxel_size=0.05, min_points=30),
                    search=SearchConfig(backend="boxing", max_distance=0.25), rejection=RejectionConfig(kind="none"),
                    minimizer=MinimizerConfig(kernel="cauchy", kernel_scale=0.05),
                    covariance=CovarianceConfig(sigma=0.02, noise_model="isotropic", degeneracy_ratio=0.0))


def _scans_with_poses(n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    from posekit.io.carmen import stream_carmen
    from posekit.types.laserlog import ScanRecord

    out = []
    for rec in stream_carmen(data_file("laser/radish_corrected/intel-corrected.log.gz")):
        if isinstance(rec, ScanRecord) and rec.laser_pose_xytheta is not None:
            pts = rec.scan.points()
            out.append((pts[np.isfinite(pts).all(axis=1)], np.asarray(rec.laser_pose_xytheta, dtype=float)))
            if len(out) >= n:
                break
    return out


def _world(pts: np.ndarray, pose: np.ndarray) -> np.ndarray:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return pts @ np.array([[c, s], [-s, c]]) + pose[:2]


def _keyframe_maps(scans, voxel: float = 0.05, max_keyframes: int = 300) -> list[np.ndarray]:
    """The map after each keyframe: first point per voxel, in insertion order."""
    maps, last = [], None
    pts = np.empty((0, 2))
    keys: set[tuple[int, int]] = set()
    for scan, pose in scans:
        if last is not None and math.hypot(*(pose[:2] - last[:2])) < 0.25 and \
                abs((pose[2] - last[2] + math.pi) % (2 * math.pi) - math.pi) < math.radians(8.0):
            continue
        last = pose
        w = _world(scan, pose)
        fresh = []
        for i, k in enumerate(map(tuple, np.floor(w / voxel).astype(np.int64).tolist())):
            if k not in keys:
                keys.add(k)
                fresh.append(i)
        pts = np.vstack([pts, w[fresh]])
        maps.append(pts)
        if len(maps) >= max_keyframes:
            break
    return maps


def _se2(pose: np.ndarray) -> np.ndarray:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.array([[c, -s, pose[0]], [s, c, pose[1]], [0.0, 0.0, 1.0]])


def _cpu_wall(fn) -> tuple[float, float]:
    c0, t0 = time.process_time(), time.perf_counter()
    fn()
    return time.perf_counter() - t0, time.process_time() - c0


def bench_target(table: BenchTable, maps: list[np.ndarray]) -> None:
    fresh_t, fresh_c, inc_t, inc_c = [], [], [], []
    prev = build_target(maps[0], search="boxing", dim=2, config=UAV_ICP)
    _ = prev.normals
    for pts in maps[1:]:
        c0, t0 = time.process_time(), time.perf_counter()
        fresh = build_target(pts, search="boxing", dim=2, config=UAV_ICP).normals
        fresh_t.append(time.perf_counter() - t0)
        fresh_c.append(time.process_time() - c0)
        c0, t0 = time.process_time(), time.perf_counter()
        prev = build_target(pts, search="boxing", dim=2, config=UAV_ICP, previous=prev)
        inc_t.append(time.perf_counter() - t0)
        inc_c.append(time.process_time() - c0)
        assert np.array_equal(prev.normals, fresh), "incremental normals differ from a fresh build"
    case = f"map update, {len(maps) - 1} keyframes ({len(maps[-1])} points at the end)"
    for impl, wall, cpu in (("fresh build (before)", fresh_t, fresh_c), ("previous= (after)", inc_t, inc_c)):
        table.add(case, impl, {"median_s": statistics.median(wall), "runs": len(wall),
                               "cpu_median_s": statistics.median(cpu), "cpu_total_s": sum(cpu)})


def _final_pairs(scans, step: int = 10):
    """(p, p_source, R, q, n, j, w) of converged UAV-setting matches of scan i+1 onto scan i."""
    out = []
    for i in range(0, len(scans) - 1, step):
        (a, pose_a), (b, pose_b) = scans[i + 1], scans[i]
        target = build_target(b, dim=2, config=UAV_ICP)
        res = icp_2d(a, target, np.linalg.solve(_se2(pose_b), _se2(pose_a)),
                     UAV_ICP)  # from the corrected poses, as the UAV EKF predicts the match
        if not res.converged:
            continue
        src = voxel_downsample(a, 0.08)
        R, t = res.T_target_source[:2, :2], res.T_target_source[:2, 2]
        p = src @ R.T + t
        _, j = target.index.query(p)
        keep = (j >= 0) & target.normal_ok_ext[j]
        j = j[keep]
        out.append((p[keep], src[keep], R, target.points[j], target.normals[j], j, np.ones(len(j))))
    return out


def bench_censi(table: BenchTable, pairs) -> None:
    kern = compiled.kernels(required=True)
    cov, H = np.empty((3, 3)), np.empty((3, 3))

    def numpy_all():
        for p, ps, R, q, n, j, w in pairs:
            censi_covariance("point_to_line", p, ps, R, q, n, j, w, 0.02, "isotropic")

    def compiled_all():
        for p, _ps, R, q, n, j, w in pairs:
            kern.censi_line_isotropic_2d(p, R, q, n, j, w, 0.02, cov, H)

    compiled_all()
    worst = 0.0
    for p, ps, R, q, n, j, w in pairs:
        ref, _ = censi_covariance("point_to_line", p, ps, R, q, n, j, w, 0.02, "isotropic")
        kern.censi_line_isotropic_2d(p, R, q, n, j, w, 0.02, cov, H)
        worst = max(worst, float(np.abs(cov - ref).max() / np.abs(ref).max()))
    case = f"Censi isotropic, {len(pairs)} real scan matches (~{int(np.mean([len(x[0]) for x in pairs]))} pairs)"
    for impl, fn in (("numpy (before)", numpy_all), ("compiled (after)", compiled_all)):
        runs = [_cpu_wall(fn) for _ in range(3)]
        table.add(case, impl, {"median_s": statistics.median(r[0] for r in runs) / len(pairs), "runs": 3,
                               "cpu_median_s": statistics.median(r[1] for r in runs) / len(pairs)},
                  max_rel_diff=worst)


def bench_voxel(table: BenchTable, scans, big_map: np.ndarray) -> None:
    clouds = {"scan (0.08 m)": ([s for s, _ in scans[:300]], 0.08), "map (0.05 m)": ([big_map] * 5, 0.05)}
    for case, (items, vox) in clouds.items():
        for impl, flag in (("numpy (before)", False), ("compiled (after)", True)):
            def run(items=items, vox=vox, flag=flag):
                for c in items:
                    voxel_downsample(c, vox, compiled=flag)
            run()
            runs = [_cpu_wall(run) for _ in range(3)]
            table.add(f"voxel_downsample, {case}", impl,
                      {"median_s": statistics.median(r[0] for r in runs) / len(items), "runs": 3,
                       "cpu_median_s": statistics.median(r[1] for r in runs) / len(items)})


def main() -> None:
    if not compiled.available():
        raise SystemExit("this benchmark compares the numpy code with the compiled kernels: numba is needed")
    table = BenchTable("uav_registration", description="UAV registration hot spots: before / after (issue 24)")
    scans = _scans_with_poses(3000)
    maps = _keyframe_maps(scans)
    bench_target(table, maps)
    bench_censi(table, _final_pairs(scans[:1500]))
    bench_voxel(table, scans, maps[-1])
    table.finish()


if __name__ == "__main__":
    main()
