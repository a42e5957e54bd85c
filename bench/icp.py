"""ICP benchmarks (issue 3): 2D point-to-line speed and accuracy vs small_gicp, boxing vs k-d tree,
exact recovery on real scans, and the 3D LiDAR pair vs small_gicp GICP — side by side in one run.
Rows for both ICP engines (``IcpConfig.engine``: the default uses numba when the extra ``fast``
is installed; ``numpy`` is the reference); every timing has wall and CPU (``cpu_*``) columns.

Run: ``cd /work/main && .venv/bin/python -m bench.icp [2d] [search] [exact] [3d]`` (all parts by
default; single-threaded everywhere: numpy's
BLAS is pinned to one thread below, small_gicp gets ``num_threads=1``, scipy ``workers=1``).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import math
import statistics
import time

import numpy as np

from bench.harness import BenchTable, data_file, optional_peer
from posekit.config import load_config
from posekit.registration import IcpConfig, compiled, icp_2d, icp_3d


def _se2(x, y, th):
    c, s = math.cos(th), math.sin(th)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])


def _err2(T, T_true):
    E = np.linalg.inv(T_true) @ T
    return float(np.hypot(E[0, 2], E[1, 2])), abs(math.degrees(math.atan2(E[1, 0], E[0, 0])))


def _err3(T, T_ref):
    from scipy.spatial.transform import Rotation

    E = np.linalg.inv(T_ref) @ T
    return float(np.linalg.norm(E[:3, 3])), math.degrees(np.linalg.norm(Rotation.from_matrix(E[:3, :3]).as_rotvec()))


def _intel_scans(n):
    from posekit.io.carmen import stream_carmen
    from posekit.types.laserlog import ScanRecord

    scans = []
    for rec in stream_carmen(data_file("laser/intel.clf.bz2")):
        if isinstance(rec, ScanRecord):
            scans.append(rec.scan.points())
            if len(scans) >= n:
                break
    return scans


def _per_pair_median(fn, pairs, repeat=3):
    """Per pair the best of ``repeat`` runs, wall and CPU (``time.process_time``); medians over pairs.

    The CPU columns are the stable ones on a shared machine (wall time includes time the
    process waited for a core)."""
    times, cpu = [], []
    for a, b in pairs:
        best = best_cpu = math.inf
        for _ in range(repeat):
            c0, t0 = time.process_time(), time.perf_counter()
            fn(a, b)
            best = min(best, time.perf_counter() - t0)
            best_cpu = min(best_cpu, time.process_time() - c0)
        times.append(best)
        cpu.append(best_cpu)
    return {"median_s": statistics.median(times), "min_s": min(times), "mean_s": statistics.fmean(times),
            "runs": len(times), "cpu_median_s": statistics.median(cpu)}


def _time_cpu(fn, repeat=5):
    """``time_call`` plus the CPU time (``time.process_time``) of each run: median and min."""
    fn()
    wall, cpu = [], []
    for _ in range(repeat):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return {"median_s": statistics.median(wall), "min_s": min(wall), "mean_s": statistics.fmean(wall),
            "runs": repeat, "cpu_median_s": statistics.median(cpu), "cpu_min_s": min(cpu)}


def bench_2d(table: BenchTable, scans) -> None:
    sg = optional_peer("small_gicp")
    pairs = [(scans[i + 1], scans[i]) for i in range(100, 2900, 10)]  # (source, target)
    configs = {
        "posekit point-to-line default (numba engine: boxing)": load_config(IcpConfig, {}),
        "posekit point-to-line default, no covariance": load_config(IcpConfig, {"covariance": {"enabled": False}}),
        "posekit point-to-line numba engine, kdtree": load_config(IcpConfig, {"search": {"backend": "kdtree"}}),
        "posekit point-to-line numpy engine (default: kdtree)": load_config(IcpConfig, {"engine": "numpy"}),
        "posekit point-to-line numpy engine, boxing": load_config(
            IcpConfig, {"engine": "numpy", "search": {"backend": "boxing"}}),
        "posekit point-to-line numpy engine, kdtree, no covariance": load_config(
            IcpConfig, {"engine": "numpy", "covariance": {"enabled": False}}),
    }
    if not compiled.available():
        configs = {k: v for k, v in configs.items() if "numba" not in k and "default" not in k}
    case = f"intel 180-beam consecutive pairs ({len(pairs)} pairs, per-pair min of 3, median)"
    for name, cfg in configs.items():
        res = [icp_2d(a, b, None, cfg) for a, b in pairs]
        timing = _per_pair_median(lambda a, b, c=cfg: icp_2d(a, b, None, c), pairs)
        table.add(case, name, timing, target_s=1e-3, converged=f"{sum(map(bool, res))}/{len(res)}",
                  iterations_median=statistics.median(r.iterations for r in res))
    if sg is not None:
        def run_sg(a, b, kind="ICP"):
            a3 = np.column_stack([a, np.zeros(len(a))])
            b3 = np.column_stack([b, np.zeros(len(b))])
            return sg.align(b3, a3, registration_type=kind, downsampling_resolution=1e-3,
                            max_correspondence_distance=1.0, num_threads=1, max_iterations=50)
        res = [run_sg(a, b) for a, b in pairs]
        table.add(case, "small_gicp ICP (point-to-point, z=0)", _per_pair_median(run_sg, pairs),
                  converged=f"{sum(r.converged for r in res)}/{len(res)}",
                  iterations_median=statistics.median(r.iterations for r in res))
    # Accuracy on a known motion of a real scan (the scan against itself, moved): all impls.
    P = scans[1250]
    T = _se2(0.2, -0.1, math.radians(5))
    src = (P - T[:2, 2]) @ T[:2, :2]
    case = "intel scan 1250 vs itself moved (0.2, -0.1) m, 5 deg"
    for name, eng in (("posekit (default engine)", "auto"), ("posekit numpy engine", "numpy")):
        cfg = load_config(IcpConfig, {"engine": eng})
        r = icp_2d(src, P, None, cfg)
        et, er = _err2(r.T_target_source, T)
        table.add(case, name, _time_cpu(lambda c=cfg: icp_2d(src, P, None, c), repeat=50),
                  error_mm=et * 1e3, error_deg=er, iterations=r.iterations)
    if sg is not None:
        a3, b3 = np.column_stack([src, np.zeros(len(src))]), np.column_stack([P, np.zeros(len(P))])
        for kind in ("ICP",):
            rs = sg.align(b3, a3, registration_type=kind, downsampling_resolution=1e-3,
                          max_correspondence_distance=1.0, num_threads=1, max_iterations=50)
            T4 = rs.T_target_source
            T2 = np.array([[T4[0, 0], T4[0, 1], T4[0, 3]], [T4[1, 0], T4[1, 1], T4[1, 3]], [0, 0, 1]])
            et, er = _err2(T2, T)
            table.add(case, f"small_gicp {kind}", _time_cpu(lambda k=kind: sg.align(
                b3, a3, registration_type=k, downsampling_resolution=1e-3, max_correspondence_distance=1.0,
                num_threads=1, max_iterations=50), repeat=50), error_mm=et * 1e3, error_deg=er,
                iterations=rs.iterations)


def bench_search(table: BenchTable, scans) -> None:
    """Boxing vs k-d tree: build and one query of a consecutive scan, on real scans."""
    from posekit.registration.search_boxing import BoxingIndex
    from posekit.registration.search_kdtree import KdTreeIndex

    pairs = [(scans[i + 1], scans[i]) for i in range(100, 2900, 10)]

    def boxing_numba(b, reach):
        return BoxingIndex(b, reach, compiled=True)

    def query_numba(idx, a):
        return compiled.boxing_query_2d(idx, a)

    impls = [("posekit boxing (numpy)", BoxingIndex, None), ("posekit kdtree", KdTreeIndex, None)]
    if compiled.available():
        impls.insert(0, ("posekit boxing (numba engine)", boxing_numba, query_numba))
    for reach in (0.25, 1.0):
        case = f"intel scans: build + 6 queries, reach {reach} m ({len(pairs)} pairs)"
        for name, cls, query in impls:
            def fn(a, b, c=cls, reach=reach, query=query):
                idx = c(b, reach)
                for _ in range(6):
                    idx.query(a) if query is None else query(idx, a)
            table.add(case, name, _per_pair_median(fn, pairs))


def bench_exact(table: BenchTable, scans) -> None:
    moves = [(0.5, 0.0, 0.0), (0.0, 0.5, 0.0), (0.3, -0.4, 15.0), (-0.5, 0.5, -15.0), (0.5, 0.5, 10.0),
             (0.0, 0.0, 15.0), (-0.35, 0.35, -12.0)]
    cfg = load_config(IcpConfig, {"search": {"max_distance": 2.0}})
    ok = wrong = flagged = 0
    worst_t = worst_r = 0.0
    t0 = time.perf_counter()
    for i in range(0, len(scans), 100):
        P = scans[i]
        for dx, dy, deg in moves:
            T = _se2(dx, dy, math.radians(deg))
            r = icp_2d((P - T[:2, 2]) @ T[:2, :2], P, None, cfg)
            et, er = _err2(r.T_target_source, T)
            if r and et < 1e-3 and er < 0.01:
                ok += 1
                worst_t, worst_r = max(worst_t, et), max(worst_r, er)
            elif r:
                wrong += 1
            else:
                flagged += 1
    n = ok + wrong + flagged
    table.add(f"exact recovery, every 100th intel scan x {len(moves)} moves up to 0.5 m / 15 deg",
              "posekit point-to-line", {"median_s": (time.perf_counter() - t0) / n, "runs": n},
              recovered=f"{ok}/{n}", converged_wrong=wrong, flagged_not_converged=flagged,
              worst_recovered_mm=worst_t * 1e3, worst_recovered_deg=worst_r)


def bench_3d(table: BenchTable) -> None:
    from posekit.io.ply import read_ply_cloud

    sg = optional_peer("small_gicp")
    src = np.ascontiguousarray(read_ply_cloud(data_file("lidar3d/pair_small_gicp/source.ply")).xyz, dtype=np.float64)
    tgt = np.ascontiguousarray(read_ply_cloud(data_file("lidar3d/pair_small_gicp/target.ply")).xyz, dtype=np.float64)
    T_ref = np.loadtxt(data_file("lidar3d/pair_small_gicp/T_target_source.txt"))
    case = "small_gicp LiDAR pair (69,792 / 69,088 points), 1 thread, identity start"
    # small_gicp's stop rule (an update below 1 mm and 0.1 deg), so both do the same work
    stop = {"translation_tol": 1e-3, "rotation_tol": math.radians(0.1)}
    variants = {}
    for vox in (0.1, 0.25):
        for eng in ("auto", "numpy"):
            label = "default engine" if eng == "auto" else "numpy engine"
            variants[f"posekit GICP, voxel {vox}, {label}"] = {"metric": "gicp", "engine": eng,
                                                                "preprocess": {"voxel_size": vox}}
        variants[f"posekit point-to-plane, voxel {vox}"] = {"preprocess": {"voxel_size": vox}}
    for name, d in variants.items():
        d = {**d, "search": {"max_distance": 1.0}, "minimizer": {"kernel": "none"}, "covariance": {"enabled": False},
             "convergence": stop}
        cfg = load_config(IcpConfig, d)
        r = icp_3d(src, tgt, None, cfg)
        et, er = _err3(r.T_target_source, T_ref)
        table.add(case, name, _time_cpu(lambda c=cfg: icp_3d(src, tgt, None, c), repeat=5),
                  error_mm=et * 1e3, error_deg=er, iterations=r.iterations, converged=bool(r))
    if sg is not None:
        for res_m in (0.1, 0.25):
            for kind in ("GICP", "PLANE_ICP"):
                r = sg.align(tgt, src, registration_type=kind, downsampling_resolution=res_m, num_threads=1)
                et, er = _err3(r.T_target_source, T_ref)
                table.add(case, f"small_gicp {kind}, voxel {res_m}", _time_cpu(
                    lambda k=kind, v=res_m: sg.align(tgt, src, registration_type=k, downsampling_resolution=v,
                                                     num_threads=1), repeat=5),
                          error_mm=et * 1e3, error_deg=er, iterations=r.iterations, converged=bool(r.converged))


def main(parts: list[str]) -> None:
    """Run every part, or those named on the command line (``2d``, ``search``, ``exact``, ``3d``)."""
    parts = parts or ["2d", "search", "exact", "3d"]
    table = BenchTable("icp" if len(parts) == 4 else "icp_" + "_".join(parts),
                       description="ICP 2D/3D vs small_gicp; boxing vs k-d tree (single thread)")
    scans = _intel_scans(3000) if set(parts) & {"2d", "search", "exact"} else []
    if "2d" in parts:
        bench_2d(table, scans)
    if "search" in parts:
        bench_search(table, scans)
    if "exact" in parts:
        bench_exact(table, scans)
    if "3d" in parts:
        bench_3d(table)
    table.add("machine", "load average (1, 5, 15 min) at the end", None, load_avg=list(os.getloadavg()),
              numba_engine=compiled.available())
    table.finish()


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
