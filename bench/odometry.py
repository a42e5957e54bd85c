"""Laser odometry speed and memory on whole real logs (issue 3 goals).

Goal: the whole intel.clf.bz2 (13,631 scans) through scan-to-local-map odometry in ≤ 30 s
and ≤ 1 GB.  Rows: reading the log, scan-to-map odometry (default: point-to-line, the default
2D search), the same with boxing and with the k-d tree, scan-to-scan, and the CI-fused variant;
each with wall time, CPU time of the process, scans per second, status counts, and the peak
memory (tracemalloc peak of Python/numpy allocations, and the process's peak RSS).  The
machine is shared: the CPU-time column is the more stable one.  No peer library does 2D laser
odometry in-process (KISS-ICP and small_gicp are 3D; the reference notes show their 2D use is
degenerate), so there is no peer row.

The default ICP engine is numba when the extra ``fast`` is installed (``IcpConfig.engine``); the
``numpy`` row is the reference engine.  Each row also records the 1-minute load average.

Run::

    OMP_NUM_THREADS=1 .venv/bin/python -m bench.odometry            # whole intel log, all variants
    .venv/bin/python -m bench.odometry --quick    # first 2,000 scans
"""

from __future__ import annotations

import argparse
import os
import resource
import time
import tracemalloc
from dataclasses import replace

from bench.harness import BenchTable, data_file
from posekit.io.carmen import read_carmen
from posekit.odometry import OdometryConfig, odometry_inputs, run_odometry


def _measure(fn, trace: bool = False):
    """(value, wall s, CPU s, tracemalloc peak MiB or None); tracing slows numpy code ~2x, so
    timings come from untraced runs and the traced peak from a separate run."""
    if trace:
        tracemalloc.start()
    wall0, cpu0 = time.perf_counter(), time.process_time()
    try:
        value = fn()
        peak = tracemalloc.get_traced_memory()[1] / 2**20 if trace else None
    finally:
        if trace:
            tracemalloc.stop()
    return value, time.perf_counter() - wall0, time.process_time() - cpu0, peak


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="first 2,000 scans only")
    parser.add_argument("--variants", default="default,boxing,kdtree,scan_to_scan,ci,numpy",
                        help="comma-separated subset of default,boxing,kdtree,scan_to_scan,ci,numpy "
                             "(numpy: the default with IcpConfig.engine='numpy', the reference engine)")
    parser.add_argument("--tracemalloc", action="store_true",
                        help="also measure the Python/numpy allocation peak of the default run (slow)")
    args = parser.parse_args()
    path = data_file("laser/intel.clf.bz2")
    table = BenchTable("odometry", description="whole-log laser odometry on intel.clf.bz2 (13,631 scans)")
    laserlog, wall, cpu, peak = _measure(lambda: read_carmen(path))
    rss_after_read = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    inputs = odometry_inputs(laserlog)
    if args.quick:
        inputs = inputs.subset(0, 2000)
    case = f"intel {len(inputs)} scans"
    table.add(case, "posekit read_carmen", {"median_s": wall, "runs": 1}, cpu_s=cpu, peak_rss_mib=rss_after_read)
    base = OdometryConfig()
    icp = base.icp
    variants = {
        "default": base,
        "boxing": replace(base, icp=replace(icp, search=replace(icp.search, backend="boxing"))),
        "kdtree": replace(base, icp=replace(icp, search=replace(icp.search, backend="kdtree"))),
        "scan_to_scan": replace(base, mode="scan_to_scan"),
        "ci": replace(base, fusion="ci"),
        "numpy": replace(base, icp=replace(icp, engine="numpy")),
    }
    read_wall = wall
    for name in args.variants.split(","):
        cfg = variants[name]
        result, wall, cpu, peak = _measure(lambda cfg=cfg: run_odometry(inputs, cfg))
        counts = result.counts()
        label = (f"posekit {cfg.mode} {cfg.icp.metric} {cfg.icp.search.backend} fusion={cfg.fusion} "
                 f"engine={cfg.icp.engine}")
        table.add(case, label, {"median_s": wall + read_wall, "runs": 1},
                  target_s=30.0 if not args.quick and name == "default" else None,
                  odometry_wall_s=wall, cpu_s=cpu, scans_per_s=len(inputs) / wall,
                  matched=counts["matched"] + counts["fused"], failed=counts["failed"], skipped=counts["skipped"],
                  load_avg_1m=os.getloadavg()[0],
                  peak_rss_mib=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
        print(f"{name}: {wall:.1f} s wall ({cpu:.1f} s CPU) + {read_wall:.1f} s reading "
              f"= {wall + read_wall:.1f} s; {len(inputs) / wall:.0f} scans/s; {counts}", flush=True)
    if args.tracemalloc:
        _, wall, cpu, peak = _measure(lambda: run_odometry(inputs, base), trace=True)
        table.add(case, "posekit default run under tracemalloc", None, tracemalloc_peak_mib=peak)
        print(f"tracemalloc peak of the default run: {peak:.0f} MiB", flush=True)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"process peak RSS: {rss:.0f} MiB (goal <= 1024 MiB)", flush=True)
    table.add(case, "process peak RSS (whole benchmark)", None, peak_rss_mib=rss, memory_goal_mib=1024,
              memory_passed=bool(rss <= 1024))
    table.finish()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
