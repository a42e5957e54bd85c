"""Full 2D SLAM on the real CARMEN logs (issue 5): accuracy, loop closures, speed, memory, maps.

For intel.clf.bz2, fr079.clf.bz2 and mit-csail.clf.bz2:

* ``posekit.slam.run_slam`` with the default :class:`~posekit.slam.SlamConfig` over the whole log;
  wall time and process CPU time (run it with ``OMP_NUM_THREADS=1 taskset -c 0`` for one core),
  peak RSS, and the 1-minute load average before and after (the machine is shared);
* Kümmerle et al. (2009) relation error against relations drawn from the GMapping-corrected
  Radish poses (:mod:`posekit.slam.evaluate`: keyframes matched to raw scans by identical
  ranges; every pair of matched keyframes within 20 s), next to the published graph-mapping
  figures (Intel 0.031 ± 0.026 m, FR79 0.056 ± 0.042 m, CSAIL 0.004 ± 0.009 m), which used
  hand-verified relations -- the comparison is indicative;
* the same metric on ICP-verified relations (:func:`posekit.slam.evaluate.icp_verified_relations`:
  a seeded sample of 4000 of those relations re-measured by ICP of the two raw scans and kept
  only where ICP converges tightly near GMapping's pose, and to the same pose from two starts
  0.1 m / 0.03 rad away -- closer to Kümmerle's scan-matched, hand-checked relations), with
  GMapping's own mean shift from ICP there (the reference noise);
* loop closures: precision (a closure kept by the back-end is correct when it agrees with the
  reference relative pose within 0.3 m / 0.05 rad), precision after adjudication (closures the
  raw scans show to be right where the reference is off, see
  :func:`posekit.slam.evaluate.closure_truth`) and recall (keyframes with a correct closure /
  keyframes that revisit a place), the percentiles of the closures' disagreement with the
  reference, and ``closures_off_reference.png``: the raw scans around every closure that
  disagrees, placed by GMapping and by the SLAM (:mod:`posekit.slam.closure_evidence`);
* the results folder with the maps under ``bench/out/slam/<log>/``.

The scores come from :func:`posekit.batch.slam_tasks.score_slam`, the same as ``posekit slam
--reference`` and ``posekit eval-slam`` print.

Run::

    OMP_NUM_THREADS=1 taskset -c 0 .venv/bin/python -m bench.slam
    .venv/bin/python -m bench.slam --logs intel --limit 3000
    .venv/bin/python -m bench.slam --icp-engine numpy   # front end on the numpy ICP engine
"""

from __future__ import annotations

import argparse
import os
import resource
import time

from bench.harness import OUT_DIR, BenchTable, data_file
from posekit.batch.slam_tasks import score_slam
from posekit.io.carmen import read_carmen
from posekit.odometry import odometry_inputs
from posekit.results import ResultsDir
from posekit.slam import SlamConfig, run_slam
from posekit.slam.report import write_results

LOGS = {"intel": ("intel.clf.bz2", "intel", (0.031, 0.026)),
        "fr079": ("fr079.clf.bz2", "freiburg-079", (0.056, 0.042)),
        "mit-csail": ("mit-csail.clf.bz2", "csail", (0.004, 0.009))}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--logs", default="intel,fr079,mit-csail")
    parser.add_argument("--limit", type=int, default=None, help="first N scans only (quick runs)")
    parser.add_argument("--icp-engine", choices=("auto", "numba", "numpy"), default=None,
                        help="ICP engine of the front end (default: the registration default)")
    args = parser.parse_args()
    table = BenchTable("slam" + (f"_{args.icp_engine}" if args.icp_engine else ""),
                       description="full 2D SLAM on real logs vs GMapping-corrected relations")
    for name in args.logs.split(","):
        raw_name, radish, published = LOGS[name]
        load0 = os.getloadavg()[0]
        t0, c0 = time.perf_counter(), time.process_time()
        raw = read_carmen(data_file(f"laser/{raw_name}"))
        inputs = odometry_inputs(raw)
        if args.limit:
            inputs = inputs.subset(0, args.limit)
        read_s, read_cpu = time.perf_counter() - t0, time.process_time() - c0
        cfg = SlamConfig()
        if args.icp_engine:
            from dataclasses import replace

            cfg = replace(cfg, odometry=replace(cfg.odometry, icp=replace(cfg.odometry.icp, engine=args.icp_engine)))
        t1, c1 = time.perf_counter(), time.process_time()
        result = run_slam(inputs, cfg)
        slam_s, slam_cpu = time.perf_counter() - t1, time.process_time() - c1
        load1 = os.getloadavg()[0]
        results = ResultsDir.create(OUT_DIR / "slam", name, stamp="run")
        results.write_config(cfg)
        ev = score_slam(inputs, result, data_file(f"laser/radish_corrected/{radish}-corrected.log.gz"),
                        closures_figure=results.file("closures_off_reference.png"))
        closures, verified = ev["closures"], ev["verified_relations"]
        t2 = time.perf_counter()
        metrics = write_results(results, result, inputs.scans, cfg, title=f"{raw_name}: {len(inputs)} scans",
                                extra_metrics={"evaluation": ev})
        results.finish("complete")
        write_s = time.perf_counter() - t2
        peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        row = table.add(
            f"{name} {len(inputs)} scans", "posekit slam", {"median_s": read_s + slam_s, "runs": 1},
            target_s=90.0 if name == "intel" and not args.limit else None,
            read_s=read_s, read_cpu_s=read_cpu, slam_wall_s=slam_s, slam_cpu_s=slam_cpu,
            total_cpu_s=read_cpu + slam_cpu, write_results_s=write_s, load_1min_before=load0, load_1min_after=load1,
            peak_rss_mib=peak_mib, keyframes=len(result.keyframes), relations=ev["relations"],
            kummerle_trans_mean=ev["trans_mean"], kummerle_trans_std=ev["trans_std"],
            kummerle_rot_mean_deg=ev["rot_mean_deg"], kummerle_rot_std_deg=ev["rot_std_deg"],
            verified_trans_mean=ev["verified_trans_mean"], verified_trans_std=ev["verified_trans_std"],
            verified_relations=verified,
            published_graph_mapping=published, closures_in_graph=closures["accepted"],
            closures_correct=closures["accepted_correct"], precision=closures["precision"],
            precision_adjudicated=closures["precision_adjudicated"], reference_disputed=len(closures["disputed"]),
            recall=closures["recall"], revisit_keyframes=closures["revisit_keyframes"],
            closure_error_percentiles=closures["error_percentiles"],
            wrong_closures=closures["wrong"], timings=result.timings, icp_engine=cfg.odometry.icp.engine,
            local_check_uninformative=result.counts.get("local_check_uninformative", 0), map=str(results.file("map.png")))
        row["cpu_passed"] = bool(name != "intel" or args.limit or read_cpu + slam_cpu <= 90.0)
        print(f"{name}: {ev['trans_mean']:.3f} ± {ev['trans_std']:.3f} m (published {published}), "
              f"ICP-verified relations {ev['verified_trans_mean']:.3f} ± {ev['verified_trans_std']:.3f} m "
              f"({verified['kept']}; GMapping's shift {verified['reference_shift_xy_mean']:.3f} m), "
              f"precision {closures['precision']} (adjudicated {closures['precision_adjudicated']}, "
              f"{len(closures['disputed'])} disputed, {len(closures['wrong'])} wrong), recall {closures['recall']:.3f}, slam cpu {slam_cpu:.1f} s "
              f"wall {slam_s:.1f} s, load {load0:.1f}->{load1:.1f}, peak {peak_mib:.0f} MiB, "
              f"metrics {metrics['closures_in_graph']} closures", flush=True)
    table.finish()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
