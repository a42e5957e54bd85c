"""How precise one UAV scan match is when the map has no drift (issue 24): keyframes at the true pose.

    python -m bench.uav_known_poses                          # intel, csail, fr079 × seeds 0-2, 60 s
    python -m bench.uav_known_poses --seeds 1 --variants defaults before
    python -m bench.uav_known_poses --seeds 1 --conditions ideal --variants defaults voxel_0 --name uav_known_poses_ideal

The estimator runs block by block (:mod:`posekit.uav.pipeline`) as ``run_estimator`` does, with
one change: a keyframe of the ground floor is placed at the simulator's true pose instead of
the estimate (mapping with known poses).  The map then carries no drift, and what is left is the
matcher's own error: the scan match's yaw against the truth, scan by scan, and the filter's.
That error, baked into each keyframe of a normal run, is the step of the heading random walk the
scorecard shows (``docs/uav_worlds.md``).  Each flight is simulated once per condition
(``scorecard``: people, glass and every artefact on, as ``bench.uav``; ``gaussian``: the laser's
Gaussian noise and the IMU's noise and biases, no artefacts, nobody walking; ``ideal``: nobody
walking and no sensor noise at all, laser or IMU, so that what is left is the matcher's and the
world's geometry, and every seed gives the same flight) and every variant of :data:`VARIANTS`
runs on that log.

Columns (ground-floor scans with an accepted match): ``icp_yaw_sd_deg`` and ``ekf_yaw_sd_deg``,
the standard deviation of the match's and the filter's yaw error (degrees); ``icp_lag1`` the
correlation of the match's yaw error with the next scan's; ``smoothed_yaw_sd_deg`` the filter's
yaw after the mean match-minus-filter offset of the 41 scans centred on each (what a fixed-lag
smoother of ±0.5 s could give a keyframe); ``ekf_xy_rms_cm``.  A diagnostic built here, not a
headline: the headline is the scorecard's ATE against the true trajectory.
"""

from __future__ import annotations

import argparse
import logging
import statistics
from multiprocessing import Pool

import numpy as np

from bench.harness import BenchTable
from bench.uav_screen import BEFORE, FOURTH
from posekit.apps.uav_mission import MissionSettings, mission_flight, simulate_mission
from posekit.cli.common import parse_set_items
from posekit.config import override
from posekit.geometry.euler import euler_zyx_from_matrix
from posekit.geometry.se2 import xytheta_between
from posekit.geometry.so2 import wrap_angle
from posekit.sim.uav_sensors import SensorConfig, simulate_sensors
from posekit.types.uav_log import UavLog
from posekit.uav import pipeline as blocks
from posekit.uav.pipeline import EstimatorConfig, ScanOutcome

#: name -> the ``--set KEY=VALUE`` items of the variant (``posekit demo --set`` syntax).
VARIANTS: dict[str, list[str]] = {
    "defaults": [],  # nearest means, 3 cm Cauchy kernel, the map's points weighed by their returns
    "fourth_wave": FOURTH,  # a 5 cm grid over the map, no count weights: issue 24's 4th wave
    "before": BEFORE,  # first returns, 5 cm kernel: until issue 24's 4th wave
    "first_return": [*FOURTH, "scan_map.map_point=first"],
    "voxel_mean": [*FOURTH, "scan_map.map_point=mean"],
    "kernel_0.05": [*FOURTH, "scan_map.icp.minimizer.kernel_scale=0.05"],
    "normals_9": [*FOURTH, "scan_map.icp.preprocess.normal_neighbors=9"],
    # issue 24's eighth wave: the matcher, the filter's trust in it, and its IMU model
    "kernel_0.015": ["scan_map.icp.minimizer.kernel_scale=0.015"],
    "tukey_0.06": ["scan_map.icp.minimizer.kernel=tukey", "scan_map.icp.minimizer.kernel_scale=0.06"],
    "voxel_0": ["scan_map.icp.preprocess.voxel_size=0.0"],
    "voxel_0.05_tukey_0.06": ["scan_map.icp.preprocess.voxel_size=0.05", "scan_map.icp.minimizer.kernel=tukey",
                              "scan_map.icp.minimizer.kernel_scale=0.06"],
    "yaw_floor_0.05deg": ["min_icp_sigma_yaw=0.000873"],
    "yaw_floor_0.8deg": ["min_icp_sigma_yaw=0.013963"],
    "gyro_noise_0.005": ["ekf.gyro_noise=0.005"],
    "gyro_noise_0.02": ["ekf.gyro_noise=0.02"],
    "gyro_bias_walk_1e-4": ["ekf.gyro_bias_walk=1e-4"],
}

#: The variants a run without ``--variants`` compares: those until issue 24's eighth wave.
DEFAULT_VARIANTS = ["defaults", "fourth_wave", "before", "first_return", "voxel_mean", "kernel_0.05", "normals_9"]

#: name -> the MissionSettings switches of the simulated condition.
CONDITIONS: dict[str, dict[str, bool]] = {
    "scorecard": {"people": True, "artefacts": True},
    "gaussian": {"people": False, "artefacts": False},
    "ideal": {"people": False, "artefacts": False},  # and no sensor noise: simulate_condition
}

#: The sensors of the ``ideal`` condition: no range noise or dropouts, an IMU without noise or bias.
IDEAL_SENSORS = SensorConfig(laser_sigma=0.0, laser_dropout=0.0, gyro_sigma=0.0, accel_sigma=0.0, gyro_bias_sigma=0.0,
                             accel_bias_sigma=0.0, gyro_bias_walk=0.0, accel_bias_walk=0.0)


def simulate_condition(world: str, seed: int, duration: float, condition: str) -> UavLog:
    """The log of the first ``duration`` s of ``world``'s mission, seed ``seed``, under ``condition``."""
    mission = MissionSettings(world=world, seed=seed, duration=duration, **CONDITIONS[condition])
    if condition != "ideal":
        return simulate_mission(mission)[0]
    plan, flight = mission_flight(mission)
    return simulate_sensors(plan, flight, config=IDEAL_SENSORS, seed=seed)

_SMOOTH_HALF = 20  # scans on each side of the centred mean (±0.5 s at 40 Hz)


def true_poses(log: UavLog) -> np.ndarray:
    """``(K, 3)`` true ``(x, y, ψ)`` of the body at the scan times in the estimator's take-off
    frame (the frame :func:`posekit.uav.evaluate.aligned_estimate` maps back)."""
    assert log.ground_truth is not None, "a simulated log holds its ground truth"
    gt = log.ground_truth.interpolate(log.scan_times)
    poses = np.column_stack([gt.positions[:, :2], euler_zyx_from_matrix(gt.rotations)[2]])
    return xytheta_between(poses[0], poses)


def run_with_known_poses(log: UavLog, cfg: EstimatorConfig, truth: np.ndarray) -> dict[str, np.ndarray]:
    """The estimator's blocks over ``log``, ground-floor keyframes at ``truth`` ``(K, 3)``; per
    scan the match's pose, the filter's ``(x, y, ψ)``, and whether it was a matched ground-floor scan."""
    state = blocks.start_estimator(log, cfg)
    n = len(log.scan_times)
    icp, ekf_pose, used_rows = np.full((n, 3), np.nan), np.full((n, 3), np.nan), np.zeros(n, dtype=bool)
    for k, t in enumerate(log.scan_times):
        ranges = log.ranges[k]
        R_tilt = blocks.predict_with_imu(state, t)
        alt = blocks.measure_altitude(state, t, ranges, R_tilt)
        ekf = blocks.fuse_altitude(state, t, alt)
        floor = blocks.track_storey(state, t, alt, ekf)
        pts = blocks.project_scan(state, ranges, R_tilt, alt, floor, ekf)
        match = blocks.match_scan(state, k, pts, ekf)
        used = blocks.fuse_scan_match(state, t, match, ekf)
        scan_map = state.scan_map
        if scan_map.current != 0:
            keyframe = blocks.insert_keyframe(state, k, pts, match, used, ekf)
        else:
            first = scan_map.active.target is None
            keyframe = (first or match.accepted) and scan_map.maybe_insert(pts, truth[k], force=first)
            used_rows[k] = match.accepted
        icp[k], ekf_pose[k] = match.xytheta, (ekf.p[0], ekf.p[1], ekf.yaw)
        state.diagnostics.store(k, ekf, ScanOutcome(altitude=alt, match=match, used=used, keyframe=keyframe,
                                                    n_points=len(pts), level=scan_map.current))
    return {"icp": icp[used_rows], "ekf": ekf_pose[used_rows], "truth": truth[used_rows]}


def precision(run: dict[str, np.ndarray]) -> dict[str, float]:
    """The columns of one run (see the module docstring)."""
    icp, ekf, truth = run["icp"], run["ekf"], run["truth"]
    e_icp = np.degrees(wrap_angle(icp[:, 2] - truth[:, 2]))
    e_ekf = np.degrees(wrap_angle(ekf[:, 2] - truth[:, 2]))
    offset = wrap_angle(icp[:, 2] - ekf[:, 2])
    kernel = np.ones(2 * _SMOOTH_HALF + 1)
    counts = np.convolve(np.ones(len(offset)), kernel, mode="same")
    smoothed = np.degrees(wrap_angle(ekf[:, 2] + np.convolve(offset, kernel, mode="same") / counts - truth[:, 2]))
    centred = e_icp - e_icp.mean()
    return {"scans": len(e_icp), "icp_yaw_sd_deg": round(float(e_icp.std()), 4),
            "icp_lag1": round(float(np.corrcoef(centred[:-1], centred[1:])[0, 1]), 3),
            "ekf_yaw_sd_deg": round(float(e_ekf.std()), 4), "smoothed_yaw_sd_deg": round(float(smoothed.std()), 4),
            "ekf_xy_rms_cm": round(100 * float(np.sqrt(np.mean(np.sum((ekf[:, :2] - truth[:, :2]) ** 2, axis=1)))), 3)}


def _flight(job: tuple[str, int, float, str, list[str]]) -> list[dict]:
    world, seed, duration, condition, names = job
    log = simulate_condition(world, seed, duration, condition)
    truth = true_poses(log)
    rows = []
    for name in names:
        items = VARIANTS[name]
        cfg = override(EstimatorConfig(), parse_set_items(items)) if items else EstimatorConfig()
        rows.append({"world": world, "seed": seed, "condition": condition, "variant": name,
                     "settings": " ".join(items) or "defaults", **precision(run_with_known_poses(log, cfg, truth))})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", nargs="+", default=["intel", "csail", "fr079"])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--duration", type=float, default=60.0, help="s of each flight")
    parser.add_argument("--conditions", nargs="+", choices=list(CONDITIONS), default=["scorecard", "gaussian"])
    parser.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=DEFAULT_VARIANTS)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--name", default="uav_known_poses", help="the table's name: bench/out/NAME.json")
    args = parser.parse_args()
    logging.disable(logging.WARNING)
    jobs = [(w, s, args.duration, c, args.variants) for c in args.conditions for w in args.worlds
            for s in range(args.seeds)]
    with Pool(args.jobs) as pool:
        rows = [row for flight in pool.map(_flight, jobs, chunksize=1) for row in flight]
    table = BenchTable(args.name, description="UAV scan-match precision with keyframes at the true "
                       f"pose, first {args.duration:.0f} s of each flight (issue 24)")
    for row in rows:
        table.add(f"{row['world']} seed {row['seed']} {row['condition']} {row['variant']}", "posekit", **row)
    table.finish()
    logging.disable(logging.NOTSET)
    columns = ("icp_yaw_sd_deg", "icp_lag1", "ekf_yaw_sd_deg", "smoothed_yaw_sd_deg", "ekf_xy_rms_cm")
    print("condition  variant            " + "  ".join(columns) + "   (mean over flights)")
    for condition in args.conditions:
        for name in args.variants:
            mine = [r for r in rows if r["condition"] == condition and r["variant"] == name]
            print(f"{condition:10s} {name:18s} " + "  ".join(f"{statistics.mean(r[c] for r in mine):{len(c)}.4f}"
                                                         for c in columns))


if __name__ == "__main__":
    main()
