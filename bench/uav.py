"""UAV estimator benchmark: accuracy over seeds and worlds, faults, ablations, speed.

    python -m bench.uav                 # everything (≈ 20 runs of a 6-minute flight)
    python -m bench.uav --quick         # seed 0 of both worlds only
    python -m bench.uav --part seeds|worlds|faults|ablation
    python -m bench.uav --part scorecard [--worlds intel fr079 csail] [--seeds 5] [--faults none imu_bias]
                                         [--first-seed 0] [--name uav_scorecard] [--set KEY=VALUE ...]
    python -m bench.uav --merge PART [PART ...] [--name uav_scorecard]   # join parts run in parallel

Accuracy goals (issue 6): horizontal ATE ≤ 5 cm, yaw error ≤ 1°, altitude RMS ≤ 3 cm, one map
level per storey; speed ≥ 10× real time.  Rows are written to ``bench/out/uav.json``
(``bench/out/uav_scorecard.json`` for the scorecard).

The scorecard (issue 24) flies every world × seed × fault with the default settings: the
worlds built from real floor plans (``intel``, ``fr079``, ``csail``; ``infinite_corridor`` on
request) with people walking and the Hokuyo/IMU/barometer artefacts on, beside the built-in
ones; besides the errors it scores the maps against the true walls (share of map points within
5 / 10 cm of a wall, share farther than 30 cm: ghosts) and gives CPU time (the machine is shared).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace

from bench.harness import OUT_DIR, BenchTable
from posekit.apps.uav_mission import MissionSettings, mission_world, run_mission
from posekit.cli.common import parse_set_items
from posekit.config import override
from posekit.uav.evaluate import map_quality
from posekit.uav.pipeline import EstimatorConfig


def _row(table: BenchTable, case: str, impl: str, config: MissionSettings,
         estimator: EstimatorConfig | None = None) -> None:
    t0 = time.perf_counter()
    out = run_mission(config, estimator)
    e = out.errors
    tm = out.result.timings
    table.add(case, impl, {"median_s": tm["estimator_s"], "runs": 1},
              world=config.world, seed=config.seed, fault=config.fault,
              ate_cm=round(100 * e.horizontal_ate_rmse, 2), ate_max_cm=round(100 * e.horizontal_ate_max, 2),
              yaw_max_deg=round(e.yaw_max_deg, 3), alt_rms_cm=round(100 * e.altitude_rmse, 2),
              alt_furniture_cm=round(100 * e.altitude_rmse_over_furniture, 2),
              storeys=f"{e.storeys_detected}/{e.storeys_true}", levels=e.map_levels,
              realtime_x=round(tm["real_time_factor"], 1), sim_s=round(out.sim_seconds, 1),
              total_s=round(time.perf_counter() - t0, 1),
              passed=bool(e.horizontal_ate_rmse <= 0.05 and e.yaw_max_deg <= 1.0 and e.altitude_rmse <= 0.03
                          and e.storeys_detected == e.storeys_true == e.map_levels))


def _scorecard_row(table: BenchTable, config: MissionSettings, estimator: EstimatorConfig | None = None,
                   settings: str = "defaults") -> None:
    t0, c0 = time.perf_counter(), time.process_time()
    out = run_mission(config, estimator)
    e, tm = out.errors, out.result.timings
    assert out.log.ground_truth is not None
    mq = map_quality(out.result, out.log.ground_truth, mission_world(config.world)[0])
    fell_back = int((~out.result.diagnostics["ekf_icp_used"]).sum())
    degenerate = int(out.result.diagnostics["icp_degenerate"].sum())
    table.add(f"{config.world} seed {config.seed} {config.fault}", "posekit", {"median_s": tm["estimator_s"], "runs": 1},
              world=config.world, seed=config.seed, fault=config.fault, settings=settings,
              people=config.people and config.world not in ("office", "warehouse", "long_corridor"),
              ate_cm=round(100 * e.horizontal_ate_rmse, 2), ate_max_cm=round(100 * e.horizontal_ate_max, 2),
              ate_aligned_cm=round(100 * e.horizontal_ate_aligned_rmse, 2),
              yaw_max_deg=round(e.yaw_max_deg, 3), alt_rms_cm=round(100 * e.altitude_rmse, 2),
              storeys=f"{e.storeys_detected}/{e.storeys_true}", levels=e.map_levels,
              map_5cm=round(mq.within_5cm, 3), map_10cm=round(mq.within_10cm, 3), map_ghost=round(mq.outliers_30cm, 4),
              scans_without_laser_update=fell_back, degenerate_scans=degenerate, flight_s=round(tm["flight_s"], 1),
              est_cpu_s=round(tm["estimator_cpu_s"], 1), realtime_x_cpu=round(tm["real_time_factor_cpu"], 1),
              sim_s=round(out.sim_seconds, 1), total_s=round(time.perf_counter() - t0, 1),
              total_cpu_s=round(time.process_time() - c0, 1),
              passed=bool(e.horizontal_ate_rmse <= 0.05 and e.yaw_max_deg <= 1.0 and e.altitude_rmse <= 0.03
                          and e.storeys_detected == e.storeys_true == e.map_levels))


def scorecard(worlds: list[str], seeds: int, faults: list[str], first_seed: int = 0,
              name: str = "uav_scorecard", overrides: list[str] | None = None) -> None:
    """Every world × seed × fault, one table (``bench/out/<name>.json``; parts of it can run in
    parallel under other names, ``--merge`` joins them); ``overrides``: ``KEY=VALUE`` estimator
    settings as ``posekit demo --set`` takes them (the sweeps behind the chosen defaults)."""
    estimator = override(EstimatorConfig(), parse_set_items(overrides)) if overrides else None
    settings = " ".join(overrides) if overrides else "defaults"
    table = BenchTable(name, description="UAV estimator: worlds from real floor plans with people, glass "
                       "and sensor artefacts, and the built-in worlds (issue 24)")
    for world in worlds:
        for fault in faults:
            for seed in range(first_seed, first_seed + seeds):
                mission = MissionSettings(world=world, seed=seed, fault=fault)  # type: ignore[arg-type]
                _scorecard_row(table, mission, estimator, settings)
    table.finish()


def merge(parts: list[str], name: str = "uav_scorecard") -> None:
    """Join the rows of ``bench/out/<part>.json`` (scorecard parts run in parallel) into one table."""
    table = BenchTable(name, description="UAV estimator: worlds from real floor plans with people, glass "
                       "and sensor artefacts, and the built-in worlds (issue 24)")
    for part in parts:
        table.rows += json.loads((OUT_DIR / f"{part}.json").read_text())["rows"]
    table.finish()


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--part", choices=["seeds", "worlds", "faults", "ablation", "scorecard", "all"], default="all")
    parser.add_argument("--worlds", nargs="+", default=["intel", "fr079", "csail", "office", "warehouse"])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--faults", nargs="+", default=["none"])
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--name", default="uav_scorecard", help="bench/out/NAME.json (a part run in parallel)")
    parser.add_argument("--merge", nargs="+", metavar="PART", help="join bench/out/PART.json into bench/out/NAME.json")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="an estimator setting for the scorecard (repeatable), e.g. projection.shadow_angle=0")
    args = parser.parse_args()
    if args.merge:
        merge(args.merge, args.name)
        return
    if args.part == "scorecard":
        scorecard(args.worlds, args.seeds, args.faults, args.first_seed, args.name, args.set)
        return
    table = BenchTable("uav", description="UAV estimator on the built-in missions (issue 6)")
    parts = {"worlds"} if args.quick else ({"seeds", "worlds", "faults", "ablation"} if args.part == "all" else {args.part})
    if "worlds" in parts:
        for world in ("office", "warehouse"):
            _row(table, f"{world} seed 0", "posekit", MissionSettings(world=world, seed=0))
    if "seeds" in parts:
        for seed in range(1, 11):
            _row(table, f"office seed {seed}", "posekit", MissionSettings(world="office", seed=seed))
    if "faults" in parts:
        for fault in ("laser_dropout", "mirror_occluded", "baro_step", "imu_bias"):
            _row(table, f"office fault {fault}", "posekit", MissionSettings(world="office", seed=0, fault=fault))
    if "ablation" in parts:
        base = EstimatorConfig()
        for name, est in (("k-d tree search (default: boxing)", replace(base, search="kdtree")),
                          ("ICP alone (no EKF)", replace(base, use_ekf=False)),
                          ("no variance gate (mirror occluded)", replace(base, variance_gate=False))):
            fault = "mirror_occluded" if "gate" in name else "none"
            _row(table, f"ablation: {name}", "posekit", MissionSettings(world="office", seed=0, fault=fault), est)
    table.finish()


if __name__ == "__main__":
    main()
