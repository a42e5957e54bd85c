"""Where a UAV flight's heading error is made (issue 24): the filter's and the scan match's yaw against the truth.

    python -m bench.uav_heading --worlds intel csail --seeds 5            # whole flights, seeds 0-4
    python -m bench.uav_heading --worlds csail --first-seed 2 --seeds 1 --plot
    python -m bench.uav_heading --worlds intel --seeds 3 --set scan_map.icp.weighting.target_count_prior=6

Each flight is simulated as the scorecard simulates it (people, glass and every sensor artefact
on) and estimated with the default settings (or ``--set KEY=VALUE``).  Per time window of
``--window`` seconds it reports, against the simulator's true heading:

- ``filter_deg``: the mean heading error of the filter (the pose the UAV flies on);
- ``match_minus_filter_deg``: the mean of the scan match's heading minus the filter's, over the
  accepted matches: a filter that lags the matches, or a gyro bias it has wrong, shows here;
- ``match_scatter_deg``: the scan match's scatter about the filter (the noise the filter averages);
- ``filter_fast_deg``: the filter's scatter about its own 0.5 s running mean, the part of its
  error that a short smoother could still take out;
- ``ate_cm``: the horizontal position error, and ``gyro_bias_z_deg_s`` the filter's gyro bias.

Per flight it adds ``keyframe_step_deg``: the standard deviation of the change of the filter's
heading error from one keyframe to the next, the steps of the random walk the map's heading
makes as each keyframe extends it.  Rows go to ``bench/out/uav_heading.json``; ``--plot`` also
draws each flight's heading errors and ATE against time (``bench/out/uav_heading_<world>_<seed>.png``).
"""

from __future__ import annotations

import argparse
import logging
from multiprocessing import Pool

import numpy as np

from bench.harness import OUT_DIR, BenchTable
from posekit.apps.uav_mission import MissionSettings, mission_world, simulate_mission
from posekit.cli.common import parse_set_items
from posekit.config import override
from posekit.geometry.euler import euler_zyx_from_matrix
from posekit.geometry.so2 import wrap_angle
from posekit.uav.evaluate import aligned_estimate, evaluate_flight
from posekit.uav.pipeline import EstimatorConfig, run_estimator

FAST_SCANS = 20  # 0.5 s of scans at 40 Hz: the window of the running mean of filter_fast_deg


def heading_errors(result, truth) -> dict[str, np.ndarray]:
    """Per scan: time, the filter's and the match's heading error (deg; NaN where no match was
    accepted), horizontal error (m), gyro bias (deg/s) and the keyframe flags."""
    pos, yaw, gt_pos, gt_R = aligned_estimate(result, truth)
    _, _, yaw_gt = euler_zyx_from_matrix(gt_R)
    d = result.diagnostics
    to_truth = yaw[0] - d["yaw"][0]  # the estimate's frame is the take-off pose: a fixed turn
    return {"t": d["t"], "filter": np.degrees(wrap_angle(yaw - yaw_gt)),
            "match": np.degrees(wrap_angle(d["icp_yaw"] + to_truth - yaw_gt)),
            "ate": np.linalg.norm(pos[:, :2] - gt_pos[:, :2], axis=1),
            "gyro_bias": np.degrees(d["gyro_bias_z"]), "keyframe": d["keyframe"].astype(bool)}


def _running_mean(x: np.ndarray, n: int) -> np.ndarray:
    kernel = np.ones(n) / n
    return np.convolve(x, kernel, mode="same") / np.convolve(np.ones_like(x), kernel, mode="same")


def window_rows(e: dict[str, np.ndarray], window: float) -> list[dict]:
    """One row per ``window`` seconds of the flight (see the module docstring)."""
    fast = e["filter"] - _running_mean(e["filter"], FAST_SCANS)
    diff = e["match"] - e["filter"]
    rows = []
    t0 = float(e["t"][0])
    for start in np.arange(t0, float(e["t"][-1]), window):
        m = (e["t"] >= start) & (e["t"] < start + window)
        matched = m & np.isfinite(diff)
        rows.append({"from_s": round(start - t0, 1), "to_s": round(min(start + window, e["t"][-1]) - t0, 1),
                     "filter_deg": round(float(e["filter"][m].mean()), 3),
                     "match_minus_filter_deg": round(float(diff[matched].mean()), 4) if matched.any() else None,
                     "match_scatter_deg": round(float(diff[matched].std()), 4) if matched.any() else None,
                     "filter_fast_deg": round(float(fast[m].std()), 4),
                     "ate_cm": round(100 * float(e["ate"][m].mean()), 2),
                     "gyro_bias_z_deg_s": round(float(e["gyro_bias"][m].mean()), 4)})
    return rows


def _plot(e: dict[str, np.ndarray], title: str, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(11, 4.5))
    ax.plot(e["t"] - e["t"][0], e["match"], ",", color="0.6", label="scan match")
    ax.plot(e["t"] - e["t"][0], e["filter"], color="C0", label="filter")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("heading error (°)")
    ax.grid(True, alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(e["t"] - e["t"][0], 100 * e["ate"], color="C3", label="horizontal error")
    ax2.set_ylabel("horizontal error (cm)", color="C3")
    ax.legend(loc="upper left")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _flight(job: tuple[str, int, list[str], float, bool]) -> tuple[list[dict], dict]:
    world, seed, items, window, plot = job
    log, _ = simulate_mission(MissionSettings(world=world, seed=seed))
    assert log.ground_truth is not None, "a simulated log holds its ground truth"
    result = run_estimator(log, override(EstimatorConfig(), parse_set_items(items)) if items else None)
    e = heading_errors(result, log.ground_truth)
    steps = np.diff(e["filter"][e["keyframe"]])
    flight = {"world": world, "seed": seed,
              "ate_cm": round(100 * evaluate_flight(result, log.ground_truth, mission_world(world)[0])
                              .horizontal_ate_rmse, 2),
              "keyframes": int(e["keyframe"].sum()), "keyframe_step_deg": round(float(steps.std()), 4),
              "filter_max_deg": round(float(np.abs(e["filter"]).max()), 3)}
    if plot:
        _plot(e, f"{world} seed {seed}: heading error against the truth", OUT_DIR / f"uav_heading_{world}_{seed}.png")
    return window_rows(e, window), flight


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", nargs="+", default=["intel", "csail", "fr079"])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--window", type=float, default=30.0, help="s per row")
    parser.add_argument("--set", dest="settings", action="append", default=[], metavar="KEY=VALUE",
                        help="an estimator setting (repeatable), as posekit demo --set takes it")
    parser.add_argument("--plot", action="store_true", help="draw each flight's heading errors against time")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    logging.disable(logging.WARNING)
    jobs = [(w, s, args.settings, args.window, args.plot) for w in args.worlds
            for s in range(args.first_seed, args.first_seed + args.seeds)]
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    with Pool(args.jobs) as pool:
        done = pool.map(_flight, jobs, chunksize=1)
    table = BenchTable("uav_heading", description="UAV heading error against the truth, per window and per flight "
                       f"(issue 24; settings: {' '.join(args.settings) or 'defaults'})")
    for rows, flight in done:
        name = f"{flight['world']} seed {flight['seed']}"
        for row in rows:
            table.add(f"{name} {row['from_s']:.0f}-{row['to_s']:.0f} s", "posekit", **row)
        table.add(f"{name} whole flight", "posekit", **{k: v for k, v in flight.items() if k not in ("world", "seed")})
    table.finish()
    logging.disable(logging.NOTSET)


if __name__ == "__main__":
    main()
