"""UAV estimator benchmark: accuracy over seeds and worlds, faults, ablations, speed.

    python -m bench.uav                 # everything (≈ 20 runs of a 6-minute flight)
    python -m bench.uav --quick         # seed 0 of both worlds only
    python -m bench.uav --part seeds|worlds|faults|ablation

Accuracy goals (issue 6): horizontal ATE ≤ 5 cm, yaw error ≤ 1°, altitude RMS ≤ 3 cm, one map
level per storey; speed ≥ 10× real time.  Rows are written to ``bench/out/uav.json``.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

from bench.harness import BenchTable
from posekit.apps.uav_mission import MissionSettings, run_mission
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


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--part", choices=["seeds", "worlds", "faults", "ablation", "all"], default="all")
    args = parser.parse_args()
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
        for name, est in (("boxing search (default: k-d tree)", replace(base, search="boxing")),
                          ("ICP alone (no EKF)", replace(base, use_ekf=False)),
                          ("no variance gate (mirror occluded)", replace(base, variance_gate=False))):
            fault = "mirror_occluded" if "gate" in name else "none"
            _row(table, f"ablation: {name}", "posekit", MissionSettings(world="office", seed=0, fault=fault), est)
    table.finish()


if __name__ == "__main__":
    main()
