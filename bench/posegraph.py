"""Pose-graph benchmark: reference optima, SE-Sync objective, ATE, robustness, speed vs GTSAM LM.

Run::

    cd /work/main && .venv/bin/python -m bench.posegraph            # every section
    .venv/bin/python -m bench.posegraph optima speed3d ate kitti    # chosen sections

Sections: ``command`` (``posekit optimize`` with its defaults end to end -- auto initialisation,
certificate -- on every shared graph and on synthetic SE-Sync-style cubes, next to GTSAM LM's solve
from the file's poses), ``optima`` (2D reference optima + time vs GTSAM LM), ``speed3d`` (sphere2500, garage,
SE-Sync F), ``sesync`` (SE-Sync objective of posekit's optimum vs the published optimum), ``ate``
(M3500 / ring / ringCity against ground truth), ``robust`` (M3500 and city10000 with 10/30/50 %
seeded false closures; ``robust-m3500`` / ``robust-city10000`` for one graph), ``kitti`` (KITTI
00 real closures, every detector setting), ``memory``.
GTSAM (``pip install gtsam``, the ``peers`` extra) runs side by side in the same process.
Timings give wall and CPU time (``time.process_time``) and the 1-minute load average: the
machine is shared, so compare CPU times when the load is above the core count.  Use
``OMP_NUM_THREADS=1``.  The fast linear backend is CHOLMOD (``pip install cvxopt``).
"""

from __future__ import annotations

import gc
import os
import statistics
import sys
import time

import numpy as np

from bench.harness import BenchTable, data_file, optional_peer, peak_memory
from posekit.geometry.se2 import se2_from_xytheta
from posekit.graph.incremental import replay_incremental
from posekit.graph.init_chain import chain_initialize, fill_missing_poses
from posekit.graph.init_chordal import chordal_initialize
from posekit.graph.init_global import global_initialize
from posekit.graph.init_lago import lago_initialize
from posekit.graph.metrics import loop_closure_precision_recall, pose_graph_ate, sesync_objective
from posekit.graph.outliers import add_false_loop_closures
from posekit.graph.robust import RobustOptions, robust_optimize
from posekit.graph.solver import SolverOptions, optimize
from posekit.io.g2o import read_g2o

PG = "posegraph/"
OPTIMA_2D = {  # SOURCES.md reference optima (g2o chi2)
    "csail": ("csail_pose_graph/csail.g2o", 38.956),
    "intel_carlone_1728": ("intel_pose_graph/intel_carlone_1728.g2o", 45.005),
    "manhattanOlson3500_g2o": ("manhattan_M3500/manhattanOlson3500_g2o.g2o", 146.077),
    "city10000": ("city10000/city10000.g2o", 511.985),
    "ring": ("ring/ring.g2o", 11.163),
    "ringCity": ("ringCity/ringCity.g2o", 262.818),
}
SESYNC = {  # Rosen et al. IJRR 2019, Tables 1-2 (published global optima of F)
    "manhattan (5453 edges)": ("manhattan_M3500/manhattan_carlone_5453edges.g2o", 6.432e3),
    "city10000": ("city10000/city10000.g2o", 6.386e2),
    "intel": ("intel_pose_graph/intel_carlone_1728.g2o", 5.235e1),
    "sphere2500": ("sphere2500/sphere2500.g2o", 1.687e3),
    "parking garage": ("parking_garage/parking-garage.g2o", 1.263),
}


def _timed(fn, repeat: int = 3) -> dict:
    """Wall and CPU (``time.process_time``) timings of ``fn()`` after one warm-up run, and the
    1-minute load average at the end (the machine is shared: compare CPU times when it is busy)."""
    fn()
    wall, cpu = [], []
    for _ in range(repeat):
        gc.collect()
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    return {"median_s": statistics.median(wall), "min_s": min(wall), "cpu_median_s": statistics.median(cpu),
            "cpu_min_s": min(cpu), "runs": repeat, "load1": round(os.getloadavg()[0], 2)}


def _run_timed(fn):
    """``(result, wall_s, cpu_s)`` of one call."""
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w0, time.process_time() - c0


def _gtsam_lm(gtsam, path, is3d: bool):
    """GTSAM LM from readG2o's initial values with a tight prior on pose 0; returns (chi2, iterations)."""
    graph, initial = gtsam.readG2o(str(path), is3d)
    if is3d:
        graph.add(gtsam.PriorFactorPose3(0, initial.atPose3(0), gtsam.noiseModel.Diagonal.Sigmas(np.full(6, 1e-6))))
    else:
        graph.add(gtsam.PriorFactorPose2(0, initial.atPose2(0), gtsam.noiseModel.Diagonal.Sigmas(np.full(3, 1e-6))))
    params = gtsam.LevenbergMarquardtParams()
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, initial, params)
    result = optimizer.optimize()
    return 2.0 * graph.error(result), optimizer.iterations()


def _gtsam_timing(gtsam, path, is3d, repeat=3):
    graph, initial = gtsam.readG2o(str(path), is3d)
    if is3d:
        graph.add(gtsam.PriorFactorPose3(0, initial.atPose3(0), gtsam.noiseModel.Diagonal.Sigmas(np.full(6, 1e-6))))
    else:
        graph.add(gtsam.PriorFactorPose2(0, initial.atPose2(0), gtsam.noiseModel.Diagonal.Sigmas(np.full(3, 1e-6))))

    def run():
        return gtsam.LevenbergMarquardtOptimizer(graph, initial, gtsam.LevenbergMarquardtParams()).optimize()

    return _timed(run, repeat=repeat)


def _backend() -> str:
    from posekit.graph.linear import available_backends, cholmod_provider

    best = available_backends()[0]
    return f"cholmod ({cholmod_provider()})" if best == "cholmod" else best


def section_optima(gtsam) -> None:
    table = BenchTable("posegraph_optima_2d", description="2D reference optima (SOURCES.md) and time to the optimum; "
                       "posekit GN from the file's start and LAGO+GN, GTSAM LM side by side (same run), wall and CPU; "
                       f"linear backend {_backend()}")
    for name, (rel, ref) in OPTIMA_2D.items():
        path = data_file(PG + rel)
        graph = read_g2o(path)
        res = optimize(graph)
        timing = _timed(lambda g=graph: optimize(g), repeat=3)
        table.add(name, "posekit GN (file init)", timing, chi2=res.chi2_final, reference=ref,
                  rel_error=abs(res.chi2_final - ref) / ref, iterations=res.iterations)

        def lago_gn(graph=graph):
            return optimize(graph.with_poses(lago_initialize(graph)))

        lres = lago_gn()
        table.add(name, "posekit LAGO+GN", _timed(lago_gn, repeat=3), chi2=lres.chi2_final, reference=ref,
                  rel_error=abs(lres.chi2_final - ref) / ref, iterations=lres.iterations)
        if gtsam is not None:
            chi2, its = _gtsam_lm(gtsam, path, False)
            table.add(name, "gtsam LM (file init)", _gtsam_timing(gtsam, path, False), chi2=chi2, reference=ref,
                      rel_error=abs(chi2 - ref) / ref, iterations=its)
    table.finish()


def section_speed3d(gtsam) -> None:
    table = BenchTable("posegraph_3d", description="3D graphs: chi2 (geodesic residual = GTSAM's convention, "
                       "and g2o's quaternion-vector residual), SE-Sync F at the result, wall and CPU time vs GTSAM LM "
                       f"(same run); linear backend {_backend()}")
    for name, rel in (("sphere2500", "sphere2500/sphere2500.g2o"), ("parking garage", "parking_garage/parking-garage.g2o")):
        path = data_file(PG + rel)
        graph = read_g2o(path)
        if _backend() != "superlu":
            fallback = SolverOptions(linear_solver="superlu")
            table.add(name, "posekit GN geodesic, SciPy SuperLU (no fast extra)",
                      _timed(lambda g=graph, o=fallback: optimize(g, o), repeat=3), chi2=optimize(graph, fallback).chi2_final)
        res = optimize(graph)
        table.add(name, "posekit GN geodesic (file init)", _timed(lambda g=graph: optimize(g), repeat=3),
                  chi2=res.chi2_final, iterations=res.iterations, sesync_F=sesync_objective(res.graph))
        g2o_res = optimize(graph, SolverOptions(se3_residual="g2o"))
        table.add(name, "posekit GN g2o-residual (file init)", None, chi2=g2o_res.chi2_final,
                  iterations=g2o_res.iterations, time_s=g2o_res.time_s, sesync_F=sesync_objective(g2o_res.graph))

        def chordal_gn(graph=graph):
            return optimize(graph.with_poses(chordal_initialize(graph)))

        cres = chordal_gn()
        table.add(name, "posekit chordal+GN", _timed(chordal_gn, repeat=3), chi2=cres.chi2_final,
                  iterations=cres.iterations, sesync_F=sesync_objective(cres.graph))
        if gtsam is not None:
            chi2, its = _gtsam_lm(gtsam, path, True)
            table.add(name, "gtsam LM (file init)", _gtsam_timing(gtsam, path, True, repeat=3), chi2=chi2, iterations=its)
    table.finish()


COMMAND_GRAPHS = {  # name -> (file, reference optimum: g2o chi2 from SOURCES.md, or None)
    **{("M3500" if name == "manhattanOlson3500_g2o" else name): spec for name, spec in OPTIMA_2D.items()},
    "intel_g2o_943": ("intel_pose_graph/intel_g2o_943.g2o", 546.461),
    "manhattan 5453": ("manhattan_M3500/manhattan_carlone_5453edges.g2o", 3549.04),
    "MIT_carlone": ("mit_killian_pose_graph/MIT_carlone.g2o", 770.66),
    "sphere2500": ("sphere2500/sphere2500.g2o", None),
    "parking garage": ("parking_garage/parking-garage.g2o", None),
}


def _command_subprocess(path, tmp) -> tuple[float, float]:
    """Wall and CPU seconds of ``python -m posekit -q optimize PATH -o TMP`` as its own process
    (interpreter start and imports included: what a user at a shell waits for)."""
    import resource
    import subprocess

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "posekit", "-q", "optimize", str(path), "-o", str(tmp)], check=True,
                   env={**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"})
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def section_command(gtsam) -> None:
    """``posekit optimize GRAPH`` with every default, timed end to end (read, initialisation,
    solve, certificate, plot, files), on the shared graphs and on synthetic cubes (posekit.sim.pose_graphs)."""
    import json
    import tempfile
    from pathlib import Path

    from posekit.cli.main import main as posekit_main
    from posekit.io.g2o import write_g2o
    from posekit.sim.pose_graphs import grid_graph

    table = BenchTable("posegraph_command", description="posekit optimize with its defaults, end to end, vs GTSAM LM's "
                       "solve alone (file initialisation)")
    with tempfile.TemporaryDirectory() as tmp:
        cases = [(name, data_file(PG + rel), ref) for name, (rel, ref) in COMMAND_GRAPHS.items()]
        for side, sigma_r in ((8, 0.05), (8, 0.2)):
            graph, _ = grid_graph(side, 3, p_loop=0.3, sigma_t=0.1, sigma_r=sigma_r, seed=1)
            path = Path(tmp) / f"cube{side}_r{sigma_r}.g2o"
            write_g2o(graph, path)
            cases.append((f"synthetic cube {side}^3, sigma_r {sigma_r}", path, None))
        for name, path, ref in cases:
            c0, t0 = time.process_time(), time.perf_counter()
            if posekit_main(["-q", "optimize", str(path), "-o", tmp]) != 0:
                raise RuntimeError(f"posekit optimize {path} failed")
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            summary = json.loads((Path(tmp) / "optimize" / "latest" / "metrics.json").read_text())
            sub_wall, sub_cpu = _command_subprocess(path, tmp)
            cert = summary["certificate"] or {}
            row = table.add(name, "posekit optimize (defaults)", {"median_s": wall, "runs": 1}, cpu_s=cpu,
                            command_process_s=sub_wall, command_process_cpu_s=sub_cpu,
                            solve_s=summary["solve_s"], chi2=summary["chi2_final"], reference_chi2=ref,
                            rel_gap=None if ref is None else (summary["chi2_final"] - ref) / ref,
                            sesync_F=summary["sesync_objective"], initialisation=summary["initialisation"],
                            certified=cert.get("certified"), certificate_s=summary.get("certificate_s"),
                            certificate_vs_solve=summary.get("certificate_s", 0.0) / max(summary["solve_s"], 1e-9),
                            proven_relative_gap=cert.get("relative_gap"), global_optimum=summary["global_optimum"])
            if gtsam is not None:
                is3d = read_g2o(path).dim == 3
                chi2, its = _gtsam_lm(gtsam, path, is3d)
                timing = _gtsam_timing(gtsam, path, is3d)
                table.add(name, "gtsam LM solve (file init)", timing, chi2=chi2, iterations=its)
                row["command_vs_gtsam_solve"] = wall / timing["median_s"]
                row["command_process_vs_gtsam_solve"] = sub_wall / timing["median_s"]
                row["command_process_cpu_vs_gtsam_solve_cpu"] = sub_cpu / timing["cpu_median_s"]
    table.finish()


def section_sesync() -> None:
    table = BenchTable("posegraph_sesync", description="SE-Sync objective F at posekit's (geodesic, full-information) "
                       "optimum vs SE-Sync's published global optimum of F")
    for name, (rel, published) in SESYNC.items():
        graph = fill_missing_poses(read_g2o(data_file(PG + rel)))
        init = global_initialize(graph)
        res = optimize(graph.with_poses(init))
        value = sesync_objective(res.graph)
        table.add(name, "posekit geodesic optimum", None, sesync_F=value, published_F=published,
                  rel_gap=(value - published) / published, chi2=res.chi2_final, time_s=res.time_s)
        t0 = time.perf_counter()
        fmin = optimize(res.graph, SolverOptions(se3_residual="sesync"))
        value = sesync_objective(fmin.graph)
        table.add(name, "posekit minimising F (se3_residual='sesync')", None, sesync_F=value, published_F=published,
                  rel_gap=(value - published) / published, iterations=fmin.iterations,
                  time_s=time.perf_counter() - t0)
    table.finish()


def section_ate() -> None:
    table = BenchTable("posegraph_ate", description="ATE (SE(2)-aligned and unaligned) against ground truth")
    m3500 = read_g2o(data_file(PG + "manhattan_M3500/manhattanOlson3500_g2o.g2o"))
    cases = {
        "manhattanOlson3500_g2o": (m3500, se2_from_xytheta(np.loadtxt(data_file(
            PG + "manhattan_M3500/manhattanOlson3500_nodes_groundTruth.dat")))),
        "ring": (read_g2o(data_file(PG + "ring/ring.g2o")), read_g2o(data_file(PG + "ring/ring_groundtruth.g2o")).poses),
        "ringCity": (read_g2o(data_file(PG + "ringCity/ringCity.g2o")),
                     read_g2o(data_file(PG + "ringCity/ringCity_groundtruth.g2o")).poses),
    }
    for name, (graph, truth) in cases.items():
        res = optimize(graph)
        ate = pose_graph_ate(res.graph, truth)
        ate_raw = pose_graph_ate(res.graph, truth, align=False)
        start = pose_graph_ate(graph, truth)
        table.add(name, "posekit GN", None, ate_rmse_m=ate["rmse"], ate_max_m=ate["max"],
                  ate_unaligned_rmse_m=ate_raw["rmse"], rot_rmse_rad=ate["rotation_rmse"],
                  start_ate_rmse_m=start["rmse"])
    table.finish()


def section_robust(levels=(0.1, 0.3, 0.5), graphs=("M3500", "city10000"),
                   methods=("dcs", "switchable", "max-mixture", "gnc")) -> None:
    suffix = "" if len(graphs) == 2 and len(levels) == 3 else "_" + "_".join(graphs) + "_" + "_".join(
        str(int(v * 100)) for v in levels)
    table = BenchTable("posegraph_robust" + suffix, description="seeded random false loop closures (fraction of the "
                       "correct closures, rng seed 1), odometry start, default RobustOptions (consistent seed); ATE vs "
                       f"ground truth (M3500) or the outlier-free optimum (city10000); time vs the outlier-free L2 solve "
                       f"(wall and CPU); linear backend {_backend()}")
    files = {"M3500": ("manhattan_M3500/manhattanOlson3500_g2o.g2o", "manhattan_M3500/manhattanOlson3500_nodes_groundTruth.dat"),
             "city10000": ("city10000/city10000.g2o", None)}
    for gname in graphs:
        rel, truth_rel = files[gname]
        graph = read_g2o(data_file(PG + rel))
        clean_t = _timed(lambda g=graph: optimize(g), repeat=3)
        clean = optimize(graph)
        truth = se2_from_xytheta(np.loadtxt(data_file(PG + truth_rel))) if truth_rel else clean.graph.poses
        clean_ate = pose_graph_ate(clean.graph, truth)["rmse"]
        table.add(gname, "outlier-free L2", clean_t, ate_m=clean_ate, chi2=clean.chi2_final, iterations=clean.iterations,
                  note="ATE vs ground truth" if truth_rel else "ATE vs the outlier-free optimum")
        l2_cap = 20 if gname == "M3500" else 3  # L2 only shows the breakage (city: ~2 s per iteration with the fill)
        for level in levels:
            noisy, is_out = add_false_loop_closures(graph, level, rng=np.random.default_rng(1))
            noisy = noisy.with_poses(chain_initialize(noisy.subset_edges(~noisy.is_loop)))
            case = f"{gname} +{int(level * 100)}%"
            plain, wall, cpu = _run_timed(lambda g=noisy, c=l2_cap: optimize(g, SolverOptions(max_iterations=c)))
            table.add(case, f"L2 (no robust, <= {l2_cap} iterations)", None, time_s=wall, cpu_s=cpu,
                      false_closures=int(is_out.sum()), ate_m=pose_graph_ate(plain.graph, truth)["rmse"],
                      iterations=plain.iterations, load1=round(os.getloadavg()[0], 2))
            runs = [(m, RobustOptions(method=m)) for m in methods]
            if gname == "M3500":
                runs.append(("gnc, init='given' (plain odometry start)", RobustOptions(method="gnc", init="given")))
            for name, ropts in runs:
                r, wall, cpu = _run_timed(lambda g=noisy, o=ropts: robust_optimize(g, o))
                pr = loop_closure_precision_recall(noisy, r.accepted, ~is_out)
                ate = pose_graph_ate(r.result.graph, truth)["rmse"]
                extra = {"ate_vs_clean": ate / clean_ate} if truth_rel else {}
                table.add(case, name, None, time_s=wall, cpu_s=cpu, time_vs_clean=wall / clean_t["median_s"],
                          cpu_vs_clean=cpu / clean_t["cpu_median_s"], ate_m=ate, **extra,
                          chi2_inliers=r.chi2_inliers, precision=pr["precision"], recall=pr["recall"],
                          iterations=r.inner_iterations, load1=round(os.getloadavg()[0], 2))
    table.finish()


def section_kitti(alphas=("0.00", "0.25", "0.50", "0.75", "1.00")) -> None:
    table = BenchTable("posegraph_kitti00", description="KITTI 00 (libviso2 odometry + real place-recognition closures): "
                       "precision/recall of accepted closures vs *_GT_LC.txt, ATE vs kitti_00_GT.g2o")
    base = PG + "kitti_robust_lc/00/"
    truth = fill_missing_poses(read_g2o(data_file(base + "kitti_00_GT.g2o"))).poses  # files: edges only
    ref = read_g2o(data_file(base + "kitti_00_odom_GT_LC.g2o"))
    ref_res = optimize(ref.with_poses(chain_initialize(ref.subset_edges(~ref.is_loop))))
    ref_ate = pose_graph_ate(ref_res.graph, truth)["rmse"]
    odo = fill_missing_poses(read_g2o(data_file(base + "kitti_00_odom.g2o")))
    table.add("reference", "odometry + correct closures only (L2)", None, ate_m=ref_ate, time_s=ref_res.time_s)
    table.add("reference", "odometry only", None, ate_m=pose_graph_ate(odo, truth)["rmse"])
    for alpha in alphas:
        graph = read_g2o(data_file(base + f"kitti_00_alpha_{alpha}.g2o"))
        pairs = np.loadtxt(data_file(base + f"kitti_00_alpha_{alpha}_GT_LC.txt"), dtype=np.int64).reshape(-1, 2)
        key = set(map(tuple, pairs.tolist())) | set(map(tuple, pairs[:, ::-1].tolist()))
        correct = np.array([tuple(e) in key for e in graph.ids[graph.edges].tolist()]) & graph.is_loop
        start = graph.with_poses(chain_initialize(graph.subset_edges(~graph.is_loop)))
        plain = optimize(start)
        case = f"alpha {alpha} ({int(graph.is_loop.sum())} proposed, {int(correct.sum())} correct)"
        table.add(case, "L2 (no robust)", None, ate_m=pose_graph_ate(plain.graph, truth)["rmse"], time_s=plain.time_s)
        runs = {
            "switchable (xi=1e3), batch from odometry (consistent seed)": lambda start=start: robust_optimize(
                start, RobustOptions(method="switchable", switch_prior=1e3)),
            "switchable (xi=1e4), batch from odometry (consistent seed)": lambda start=start: robust_optimize(
                start, RobustOptions(method="switchable", switch_prior=1e4)),
            "max-mixture (defaults), batch from odometry (consistent seed)": lambda start=start: robust_optimize(
                start, RobustOptions(method="max-mixture")),
            "gnc (defaults), batch from odometry (consistent seed)": lambda start=start: robust_optimize(
                start, RobustOptions(method="gnc")),
            "switchable (xi=1e4), incremental": lambda graph=graph: replay_incremental(
                graph, batch=100, robust=RobustOptions(method="switchable", switch_prior=1e4)),
            "dcs (phi=1e4), incremental": lambda graph=graph: replay_incremental(
                graph, batch=100, robust=RobustOptions(method="dcs", dcs_phi=1e4)),
        }
        for name, fn in runs.items():
            r = fn()
            pr = loop_closure_precision_recall(graph, r.accepted, correct)
            ate = pose_graph_ate(r.result.graph, truth)["rmse"]
            table.add(case, name, None, ate_m=ate, ate_vs_reference=ate / ref_ate, precision=pr["precision"],
                      recall=pr["recall"], time_s=r.time_s, load1=round(os.getloadavg()[0], 2))
    table.finish()


def section_memory() -> None:
    table = BenchTable("posegraph_memory", description="peak Python/numpy memory (tracemalloc) of a city10000 solve")
    graph = read_g2o(data_file(PG + "city10000/city10000.g2o"))
    mib = peak_memory(lambda: optimize(graph))
    table.add("city10000", "posekit GN", None, peak_mib=mib, target_mib=500, passed=mib <= 500)
    table.finish()


def main(argv: list[str]) -> int:
    sections = argv or ["command", "optima", "speed3d", "sesync", "ate", "robust", "kitti", "memory"]
    gtsam = optional_peer("gtsam") if {"optima", "speed3d", "command"} & set(sections) else None
    t0 = time.perf_counter()
    for name in sections:
        if name == "command":
            section_command(gtsam)
        elif name == "optima":
            section_optima(gtsam)
        elif name == "speed3d":
            section_speed3d(gtsam)
        elif name == "sesync":
            section_sesync()
        elif name == "ate":
            section_ate()
        elif name == "robust":
            section_robust()
        elif name == "robust-m3500":
            section_robust(graphs=("M3500",))
        elif name == "robust-city10000":
            section_robust(graphs=("city10000",))
        elif name == "kitti":
            section_kitti()
        elif name == "memory":
            section_memory()
        else:
            raise SystemExit(f"unknown section {name!r}")
    print(f"total {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
