"""Full 2D SLAM on the real logs, scored on the field's ground truth (issue 16).

Headline: for every shared log with Kümmerle et al. (2009) ground-truth relations
(``laser/relations/{intel,fr079,mit-csail}.relations``), ``posekit.slam.run_slam`` with the
default :class:`~posekit.slam.SlamConfig` -- one setting for every log -- over the whole log, the
robot (``base_link``) trajectory scored on every relation
(:func:`posekit.slam.evaluate.score_kummerle`): mean ± std of translation (m) and rotation
(°), local (≤ 20 s) and revisit (> 20 s) relations, the share above 0.5 m, next to the published
figures of Kümmerle et al. (2009) (scan matching / GMapping / graph mapping).

Smoke runs (no reference): ``loop5.log`` and ``mines_hokuyo/test_lab2.dat`` -- keyframes, closures,
scans the front end could not match, map size.

Each log runs in a fresh process, so ``peak_rss_mib`` is that log's own peak (goal ≤ 500 MB);
CPU time is the process's (goal: intel ≤ 60 s for its 45 minutes); run it on one core::

    OMP_NUM_THREADS=1 taskset -c 0 .venv/bin/python -m bench.slam
    .venv/bin/python -m bench.slam --logs intel --limit 3000
    .venv/bin/python -m bench.slam --gmapping     # also the GMapping-relation diagnostics

``--gmapping`` adds the diagnostics of earlier waves (relations drawn from GMapping's corrected
poses, their ICP-verified subset, closure precision against GMapping): constructed references,
never the headline.  Results folders with the maps: ``bench/out/slam/<log>/``.
"""

from __future__ import annotations

import argparse
import os
import resource
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import numpy as np

from bench.harness import OUT_DIR, BenchTable, data_file

# log -> (file, relations file, GMapping-corrected name, published (scan matching, GMapping, graph mapping) mean ± std)
LOGS = {
    "intel": ("intel.clf.bz2", "intel.relations", "intel", ((0.220, 0.296), (0.070, 0.083), (0.031, 0.026))),
    "fr079": ("fr079.clf.bz2", "fr079.relations", "freiburg-079", ((0.258, 0.427), (0.061, 0.044), (0.056, 0.042))),
    "mit-csail": ("mit-csail.clf.bz2", "mit-csail.relations", "csail",
                  ((0.106, 0.325), (0.049, 0.049), (0.004, 0.009))),
}
SMOKE = {"loop5": "loop5.log", "mines-test_lab2": "mines_hokuyo/test_lab2.dat"}
TARGET_CPU_S = {"intel": 60.0}
PEAK_MIB = 500.0


def _run_log(name: str, limit: int | None, gmapping: bool) -> dict:
    """One log in this (fresh) process: SLAM, scores, results folder; returns the row's fields."""
    from posekit.apps.log_inputs import read_odometry_inputs
    from posekit.apps.run_folder import finish_run
    from posekit.apps.slam_report import unmatched_scans, write_results
    from posekit.apps.slam_scoring import score_slam
    from posekit.results import ResultsDir
    from posekit.slam import SlamConfig, run_slam

    path = data_file(f"laser/{LOGS[name][0]}" if name in LOGS else f"laser/{SMOKE[name]}")
    load0 = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), time.process_time()
    _, _, inputs = read_odometry_inputs(path, limit=limit)
    read_s, read_cpu = time.perf_counter() - t0, time.process_time() - c0
    cfg = SlamConfig()
    t1, c1 = time.perf_counter(), time.process_time()
    result = run_slam(inputs, cfg)
    slam_s, slam_cpu = time.perf_counter() - t1, time.process_time() - c1
    load1 = os.getloadavg()[0]
    results = ResultsDir.create(OUT_DIR / "slam", name, stamp="run")
    results.write_config(cfg)
    extra: dict = {}
    if gmapping and name in LOGS:
        extra["evaluation"] = score_slam(inputs, result, data_file(f"laser/radish_corrected/{LOGS[name][2]}-corrected.log.gz"),
                                         closures_figure=results.file("closures_off_reference.png"))
    relations = data_file(f"laser/relations/{LOGS[name][1]}") if name in LOGS else None
    metrics = write_results(results, result, inputs.scans, cfg, title=f"{path.name}: {len(inputs)} scans",
                            extra_metrics=extra, relations=relations)
    finish_run(results, metrics)
    status = result.counts.odometry_status
    row = {"scans": len(inputs), "read_cpu_s": read_cpu, "slam_wall_s": slam_s, "slam_cpu_s": slam_cpu,
           "total_cpu_s": read_cpu + slam_cpu, "read_s": read_s, "load_1min_before": load0, "load_1min_after": load1,
           "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
           "keyframes": len(result.keyframes), "closures_in_graph": len(result.loop_closures),
           "closures_confirmed": result.counts.closures_confirmed,
           "closures_unconfirmed": result.counts.closures_unconfirmed,
           "scans_unmatched": unmatched_scans(result),
           "odometry_status": status, "timings": result.timings, "map": str(results.file("map.png"))}
    if "kummerle" in metrics:
        row["kummerle"] = metrics["kummerle"]
    if "evaluation" in metrics:
        ev = metrics["evaluation"]
        row["gmapping_diagnostic"] = {"trans_mean": ev["trans_mean"], "verified_trans_mean": ev.get("verified_trans_mean"),
                                      "precision": ev["closures"]["precision"], "recall": ev["closures"]["recall"]}
    return row


def _large_map(width: float = 400.0, height: float = 200.0) -> dict:
    """Peak memory of rendering and writing the map of a ``width`` x ``height`` m area (issue 16:
    ≤ 500 MB): a lawn-mower path of 3,000 keyframes with 361-beam scans reaching 30 m (every
    beam hits), the grid at the default 5 cm, then map.png and map.pgm + map.yaml."""
    import tempfile
    from pathlib import Path

    from posekit.mapping.map_io import write_map_png, write_map_server
    from posekit.mapping.occupancy_grid import OccupancyGrid
    from posekit.slam import SlamConfig

    cfg = SlamConfig().grid
    rng = np.random.default_rng(0)
    n = 3000
    s = np.linspace(0.0, 1.0, n)
    lanes = 6
    lane = np.minimum((s * lanes).astype(int), lanes - 1)
    u = s * lanes - lane
    x = 20.0 + (width - 40.0) * np.where(lane % 2 == 0, u, 1.0 - u)
    y = 20.0 + (height - 40.0) * lane / (lanes - 1)
    poses = np.c_[x, y, rng.uniform(-np.pi, np.pi, n)]
    angles = np.linspace(-np.pi / 2, np.pi / 2, 361)
    ranges = rng.uniform(2.0, 30.0, (n, 361))
    t0, c0 = time.perf_counter(), time.process_time()
    grid = OccupancyGrid(cfg)  # grows once to the rays' extent (insert_scans)
    grid.insert_scans(poses, ranges, angles, range_max=80.0)
    with tempfile.TemporaryDirectory() as tmp:
        write_map_png(grid, Path(tmp) / "map.png")
        write_map_server(grid, Path(tmp) / "map.yaml")
    return {"cells": int(grid.log_odds.size), "shape": list(grid.shape), "wall_s": time.perf_counter() - t0,
            "cpu_s": time.process_time() - c0,
            "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--logs", default=",".join([*LOGS, *SMOKE]),
                        help=f"comma-separated, of {', '.join([*LOGS, *SMOKE])}")
    parser.add_argument("--limit", type=int, default=None, help="first N scans only (quick runs)")
    parser.add_argument("--gmapping", action="store_true", help="also the GMapping-relation diagnostics")
    parser.add_argument("--no-large-map", action="store_true", help="skip the 400 x 200 m map-memory row")
    args = parser.parse_args(argv)
    names = [n for n in args.logs.split(",") if n]
    unknown = [n for n in names if n not in LOGS and n not in SMOKE]
    if unknown:
        parser.error(f"unknown log(s) {unknown}")
    table = BenchTable("slam", description="2D SLAM on real logs, Kümmerle ground-truth relations (robot frame)")
    lines = []
    for name in names:
        with ProcessPoolExecutor(max_workers=1, mp_context=get_context("spawn")) as pool:  # per-log peak RSS
            row = pool.submit(_run_log, name, args.limit, args.gmapping).result()
        k = row.get("kummerle")
        fields = {**row}
        if k is not None:
            pub = LOGS[name][3]
            fields.update(relations=k["relations"], trans_mean_m=k["all"]["trans_mean_m"],
                          trans_std_m=k["all"]["trans_std_m"], rot_mean_deg=k["all"]["rot_mean_deg"],
                          local_trans_mean_m=(k["local"] or {}).get("trans_mean_m"),
                          revisit_trans_mean_m=(k["revisit"] or {}).get("trans_mean_m"),
                          local_count=(k["local"] or {}).get("count"), revisit_count=(k["revisit"] or {}).get("count"),
                          over_0_5_m=k["over_threshold"], share_over_0_5=k["all"]["share_over"],
                          published_scan_matching=pub[0], published_gmapping=pub[1], published_graph_mapping=pub[2])
            fields.pop("kummerle")
            lines.append(f"| {name} | {k['all']['trans_mean_m']:.3f} ± {k['all']['trans_std_m']:.3f} | "
                         f"{pub[2][0]:.3f} ± {pub[2][1]:.3f} / {pub[1][0]:.3f} ± {pub[1][1]:.3f} | "
                         f"{fields['local_trans_mean_m']:.3f} ({fields['local_count']}) | "
                         f"{fields['revisit_trans_mean_m']:.3f} ({fields['revisit_count']}) | "
                         f"{100 * k['all']['share_over']:.1f} % | {row['total_cpu_s']:.1f} s | {row['peak_rss_mib']:.0f} MiB |")
        else:
            lines.append(f"| {name} (smoke) | {row['keyframes']} keyframes, {row['closures_in_graph']} closures, "
                         f"{row['scans_unmatched']} of {row['scans']} scans unmatched | — | — | — | — | "
                         f"{row['total_cpu_s']:.1f} s | {row['peak_rss_mib']:.0f} MiB |")
        target = TARGET_CPU_S.get(name) if not args.limit else None
        out = table.add(f"{name} {row['scans']} scans", "posekit slam", {"median_s": row["total_cpu_s"], "runs": 1},
                        target_s=target, **fields)
        out["memory_passed"] = bool(row["peak_rss_mib"] <= PEAK_MIB)
        print(lines[-1], flush=True)
    if not args.no_large_map:
        with ProcessPoolExecutor(max_workers=1, mp_context=get_context("spawn")) as pool:
            big = pool.submit(_large_map).result()
        row = table.add("map 400 x 200 m, 3000 scans", "posekit occupancy grid + map files",
                        {"median_s": big["cpu_s"], "runs": 1}, **big)
        row["memory_passed"] = bool(big["peak_rss_mib"] <= PEAK_MIB)
        lines.append(f"| map 400 × 200 m ({big['shape'][1]} × {big['shape'][0]} cells, 3000 scans) | — | — | — | — | — | "
                     f"{big['cpu_s']:.1f} s | {big['peak_rss_mib']:.0f} MiB |")
        print(lines[-1], flush=True)
    table.finish()
    print("\n| log | posekit slam (m) | published graph mapping / GMapping (m) | local ≤ 20 s (m) | "
          "revisit > 20 s (m) | > 0.5 m | CPU | peak RSS |\n|---|---|---|---|---|---|---|---|")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
