"""The screen behind the UAV map defaults (issue 24): every setting on the same simulated flights.

    python -m bench.uav_screen                      # intel, csail, fr079 × seeds 0-9, 120 s each
    python -m bench.uav_screen --seeds 3 --duration 60 --variants defaults map_mean
    python -m bench.uav_screen --duration 0 --first-seed 5 --seeds 5 --variants defaults keyframe_lag_8  # seeds 5-9
    python -m bench.uav_screen --duration 0 --variants before kernel_0.03 kernel_0.03_mean defaults  # whole flights

Each flight (world × seed, cut after ``--duration`` seconds) is simulated once, with people,
glass and every sensor artefact on as in the scorecard, and every variant of :data:`VARIANTS`
is estimated on that same log, so the variants differ by their settings alone.  The first
two minutes hold the first pass through each building, where most of the heading drift the
scorecard shows is made, at 40 % of a full flight's time; a variant that wins here is then run
over whole flights (``--duration 0``; ``python -m bench.uav --part scorecard ... --set KEY=VALUE``
gives the same ATE one variant at a time) before it becomes a default: the fourth wave's
defaults (nearest means, a 3 cm kernel) and the fifth's (the map's points weighed by their
returns, the update across a degenerate match) were chosen on whole flights
(``docs/uav_worlds.md``).  Rows (one
per flight and variant, horizontal ATE as the scorecard computes it) go to
``bench/out/uav_screen.json``; the summary prints the
mean, median and worst ATE per world and over all flights, and how many flights are ≤ 5 cm.
One process per core (``--jobs``).
"""

from __future__ import annotations

import argparse
import logging
import statistics
from multiprocessing import Pool

from bench.harness import BenchTable
from posekit.apps.uav_mission import MissionSettings, mission_world, simulate_mission
from posekit.cli.common import parse_set_items
from posekit.config import override
from posekit.uav.evaluate import evaluate_flight
from posekit.uav.pipeline import EstimatorConfig, run_estimator

#: The settings that were the defaults in issue 24's fourth wave (a 5 cm voxel grid over the map,
#: no count weights, a degenerate match updating the filter fully): the variants below start
#: from them or from :data:`BEFORE`, so each row means the same whatever the defaults are now.
FOURTH = ["scan_map.icp.preprocess.target_voxel_size=0.05", "scan_map.icp.weighting.target_count_prior=0",
          "degenerate_update=full"]

#: The map and ICP settings that were the defaults until issue 24's fourth wave.
BEFORE = [*FOURTH, "scan_map.map_point=first", "scan_map.icp.minimizer.kernel_scale=0.05"]

#: name -> the ``--set KEY=VALUE`` items of the variant (``posekit demo --set`` syntax).
VARIANTS: dict[str, list[str]] = {
    "defaults": [],
    "fourth_wave": FOURTH,
    "before": BEFORE,
    "map_mean": [*BEFORE, "scan_map.map_point=mean"],
    "keyframe_0.5": [*BEFORE, "scan_map.keyframe_distance=0.5"],
    "voxel_0.05": [*BEFORE, "scan_map.icp.preprocess.voxel_size=0.05"],
    "mean_keyframe_voxel": [*BEFORE, "scan_map.map_point=mean", "scan_map.keyframe_distance=0.5",
                            "scan_map.icp.preprocess.voxel_size=0.05"],
    "keyframe_0.125": [*BEFORE, "scan_map.keyframe_distance=0.125"],
    "mean_keyframe_1.0": [*BEFORE, "scan_map.map_point=mean", "scan_map.keyframe_distance=1.0"],
    "yaw_sigma_0.35deg": [*BEFORE, "min_icp_sigma_yaw=0.0061"],
    "kernel_0.1": [*BEFORE, "scan_map.icp.minimizer.kernel_scale=0.1"],
    "gyro_bias_walk_2e-4": [*BEFORE, "ekf.gyro_bias_walk=0.0002"],
    "kernel_0.03": [*FOURTH, "scan_map.map_point=first"],
    "kernel_0.03_mean": [*FOURTH, "scan_map.map_point=mean"],
    "kernel_0.03_mean_max3": [*FOURTH, "scan_map.map_point=mean", "scan_map.map_mean_max=3"],
    "icp_tol_1e-5": [*BEFORE, "scan_map.icp.convergence.translation_tol=1e-5",
                     "scan_map.icp.convergence.rotation_tol=1e-5", "scan_map.icp.convergence.max_iterations=40"],
    "icp_tol_1e-6": [*BEFORE, "scan_map.icp.convergence.translation_tol=1e-6",
                     "scan_map.icp.convergence.rotation_tol=1e-6", "scan_map.icp.convergence.max_iterations=60"],
    # from the fourth wave's defaults (nearest means, 3 cm kernel): the fifth wave's screen
    "mean_max16": [*FOURTH, "scan_map.map_mean_max=16"],
    "mean_max32": [*FOURTH, "scan_map.map_mean_max=32"],
    "nm_keyframe_0.5": [*FOURTH, "scan_map.keyframe_distance=0.5"],
    "nm_keyframe_angle_15": [*FOURTH, "scan_map.keyframe_angle=0.2618"],
    "nm_keyframe_angle_30": [*FOURTH, "scan_map.keyframe_angle=0.5236"],
    "nm_voxel_0.05": [*FOURTH, "scan_map.icp.preprocess.voxel_size=0.05"],
    # from the fifth wave's defaults (the map's own points weighed by their returns)
    "full_update": ["degenerate_update=full"],  # a degenerate match updates the filter fully
    "target_voxel_0": ["degenerate_update=full", "scan_map.icp.weighting.target_count_prior=0"],  # no count weights
    "counts_voxel_0.05": ["degenerate_update=full", "scan_map.icp.preprocess.target_voxel_size=0.05"],  # over a 5 cm grid
    "counts_prior_1": ["degenerate_update=full", "scan_map.icp.preprocess.target_voxel_size=0.05",
                       "scan_map.icp.weighting.target_count_prior=1"],
    # the sixth wave's screen, from the fifth wave's defaults
    "counts_prior_6": ["scan_map.icp.weighting.target_count_prior=6"],
    "counts_prior_12": ["scan_map.icp.weighting.target_count_prior=12"],
    # the seventh wave's: a keyframe waits 8 or 16 scans (0.2 or 0.4 s) for the matches after it
    "keyframe_lag_8": ["keyframe_lag=8"],
    "keyframe_lag_16": ["keyframe_lag=16"],
}


def _flight(job: tuple[str, int, float | None, list[str]]) -> list[dict]:
    world, seed, duration, names = job
    log, _ = simulate_mission(MissionSettings(world=world, seed=seed, duration=duration))
    assert log.ground_truth is not None, "a simulated log holds its ground truth"
    rows = []
    for name in names:
        items = VARIANTS[name]
        estimator = override(EstimatorConfig(), parse_set_items(items)) if items else None
        result = run_estimator(log, estimator)
        errors = evaluate_flight(result, log.ground_truth, mission_world(world)[0])
        rows.append({"world": world, "seed": seed, "variant": name, "settings": " ".join(items) or "defaults",
                     "ate_cm": round(100 * errors.horizontal_ate_rmse, 2),
                     "ate_aligned_cm": round(100 * errors.horizontal_ate_aligned_rmse, 2),
                     "yaw_max_deg": round(errors.yaw_max_deg, 3),
                     "est_cpu_s": round(result.timings["estimator_cpu_s"], 2)})
    return rows


def _summary(rows: list[dict], worlds: list[str], names: list[str]) -> list[str]:
    lines = []
    for name in names:
        mine = [r for r in rows if r["variant"] == name]
        parts = []
        for world in [*worlds, "all"]:
            ate = [r["ate_cm"] for r in mine if world in ("all", r["world"])]
            parts.append(f"{world} {statistics.mean(ate):.2f} / {statistics.median(ate):.2f} / {max(ate):.1f} cm "
                         f"({sum(a <= 5.0 for a in ate)}/{len(ate)} ≤ 5 cm)")
        lines.append(f"{name:18s} " + " | ".join(parts))
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", nargs="+", default=["intel", "csail", "fr079"])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--duration", type=float, default=120.0, help="s of each flight (0: the whole flight)")
    parser.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=list(VARIANTS))
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    logging.disable(logging.WARNING)
    jobs = [(w, s, args.duration or None, args.variants) for w in args.worlds
            for s in range(args.first_seed, args.first_seed + args.seeds)]
    with Pool(args.jobs) as pool:
        rows = [row for flight in pool.map(_flight, jobs, chunksize=1) for row in flight]
    span = f"the first {args.duration:.0f} s" if args.duration else "whole flights"
    table = BenchTable("uav_screen", description="UAV map settings on the same flights: horizontal ATE "
                       f"of {span}, people, glass and artefacts on (issue 24)")
    for row in rows:
        table.add(f"{row['world']} seed {row['seed']} {row['variant']}", "posekit", **row)
    table.finish()
    logging.disable(logging.NOTSET)
    print("variant            world: ATE mean / median / worst (flights ≤ 5 cm)")
    for line in _summary(rows, args.worlds, args.variants):
        print(line)


if __name__ == "__main__":
    main()
