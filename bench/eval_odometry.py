"""Accuracy of posekit's scan matching and laser odometry on real logs (issue 3).

Part A — keyframe pairs (``--part pairs``)
    For each of the 12 GMapping-corrected Radish logs: the relative pose between consecutive
    keyframes (``FLASER`` records, whose poses are GMapping's corrected laser poses) is
    estimated by registering the raw scan of keyframe i+1 against that of keyframe i, starting
    from the raw odometry (the log's ``ODOM`` messages; GMapping resets them to the corrected
    pose after each keyframe, so the raw motion is the chain of ODOM increments from the reset
    to the next keyframe, see ``posekit.odometry.pipeline``), and
    compared with the corrected relative pose.  Mean / median translational and rotational
    error per log, for point-to-point vs point-to-line and boxing vs k-d tree, with the raw
    odometry as the baseline.  A failed registration (not converged) counts with the odometry
    guess as its estimate, and the failures are counted.

Part B — odometry drift (``--part drift``)
    Scan-to-local-map odometry over the whole raw logs intel.clf.bz2, fr079.clf.bz2 and
    mit-csail.clf.bz2, scored with the Kümmerle et al. (2009) relation metric against relations
    derived from the corrected Radish poses (intel, freiburg-079, csail):

    * every corrected keyframe is matched to the raw scan with *identical ranges* (ranges
      rounded to 1 cm; the corrected logs are re-written copies of the raw scans; CSAIL's corrected
      time stamps are printed with 6 digits so they cannot be used), keeping the match order
      monotonic;
    * relations = every pair of matched keyframes (i, j) with 0 < t_j − t_i ≤ ``--window`` s
      (default 20 s), ``T_ij = P_i⁻¹ P_j`` of the corrected poses, with t1/t2 the raw scans'
      ``ipc_ts``; also the consecutive-keyframe subset.

    The published "scan matching" column of Kümmerle et al. 2009 (Intel 0.220 ± 0.296 m,
    FR79 0.258 ± 0.427 m, CSAIL 0.106 ± 0.325 m) used their own hand-verified relations, so
    the comparison is indicative, not exact.

Run::

    .venv/bin/python -m bench.eval_odometry --part pairs
    .venv/bin/python -m bench.eval_odometry --part drift
    .venv/bin/python -m bench.eval_odometry --part drift --engine numpy   # the reference engine
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace

import numpy as np

from bench.harness import OUT_DIR, data_file
from posekit.errors import DataError
from posekit.geometry.se2 import se2_from_xytheta, xytheta_between, xytheta_from_se2
from posekit.io.carmen import read_carmen
from posekit.odometry import OdometryConfig, odometry_inputs, run_odometry
from posekit.odometry.step import register
from posekit.registration import build_target
from posekit.slam.evaluate import match_keyframes  # shared with posekit slam

RADISH = ["acapulco", "belgioioso", "csail", "edmonton", "fhw", "freiburg-079", "freiburg-101",
          "freiburg-campus", "infinite-corridor", "intel", "orebro", "seattle"]
DRIFT = {"intel": ("intel.clf.bz2", "intel", (0.220, 0.296)),
         "fr079": ("fr079.clf.bz2", "freiburg-079", (0.258, 0.427)),
         "mit-csail": ("mit-csail.clf.bz2", "csail", (0.106, 0.325))}


def _stats(e: np.ndarray) -> dict:
    return {"mean": float(np.mean(e)), "median": float(np.median(e)), "std": float(np.std(e))}


def pairs_part(max_pairs: int | None, engine: str = "auto") -> dict:
    base = OdometryConfig().icp
    base = replace(base, engine=engine, search=replace(base.search, max_distance=1.0),
                   convergence=replace(base.convergence, max_iterations=50))
    variants = {f"{m}/{b}": replace(base, metric=m, search=replace(base.search, backend=b))
                for m in ("point_to_point", "point_to_line") for b in ("boxing", "kdtree")}
    out: dict = {}
    for name in RADISH:
        path = data_file(f"laser/radish_corrected/{name}-corrected.log.gz")
        laserlog = read_carmen(path)
        inputs = odometry_inputs(laserlog)  # raw ODOM before each keyframe, chained across resets
        truth = np.stack([r.laser_pose_xytheta for r in laserlog.scans])
        n = len(inputs) - 1 if max_pairs is None else min(max_pairs, len(inputs) - 1)
        gt = xytheta_between(truth[:n], truth[1:n + 1])
        odo = xytheta_between(inputs.odometry_xytheta[:n], inputs.odometry_xytheta[1:n + 1])
        row = {"pairs": n, "beams": inputs.scans[0].beam_count}
        e_t = np.hypot(*(odo - gt)[:, :2].T)
        e_r = np.abs(np.angle(np.exp(1j * (odo[:, 2] - gt[:, 2]))))
        row["odometry"] = {"trans": _stats(e_t), "rot_deg": _stats(np.degrees(e_r))}
        points = [s.points() for s in inputs.scans[:n + 1]]
        for vname, cfg in variants.items():
            est = odo.copy()
            wrapper = OdometryConfig(icp=cfg)  # ICP plus the limit-cycle check of the odometry
            failed = 0
            t0 = time.perf_counter()
            for i in range(n):
                try:
                    target = build_target(points[i], search=cfg.search.backend, config=cfg)
                    res = register(points[i + 1], target, se2_from_xytheta(odo[i]), wrapper)
                except DataError:
                    failed += 1
                    continue
                if res.converged:
                    est[i] = xytheta_from_se2(res.T_target_source)
                else:
                    failed += 1
            seconds = time.perf_counter() - t0
            e_t = np.hypot(*(est - gt)[:, :2].T)
            e_r = np.abs(np.angle(np.exp(1j * (est[:, 2] - gt[:, 2]))))
            row[vname] = {"trans": _stats(e_t), "rot_deg": _stats(np.degrees(e_r)), "failed": failed,
                          "ms_per_pair": 1000 * seconds / max(n, 1)}
        out[name] = row
        print(f"{name:18s} n={n:5d} odom {row['odometry']['trans']['median']:.3f} m | " + " | ".join(
            f"{v}: {row[v]['trans']['mean']:.3f}/{row[v]['trans']['median']:.3f} m "
            f"{row[v]['rot_deg']['mean']:.2f}/{row[v]['rot_deg']['median']:.2f} deg f{row[v]['failed']}"
            for v in variants), flush=True)
    return out


def drift_part(window: float, mode: str, logs: list[str] | None = None, engine: str = "auto") -> dict:
    from posekit.eval.trajectory_metrics import relation_error

    out: dict = {}
    for name, (raw_name, radish, published) in DRIFT.items():
        if logs and name not in logs:
            continue
        raw = read_carmen(data_file(f"laser/{raw_name}"))
        corrected = read_carmen(data_file(f"laser/radish_corrected/{radish}-corrected.log.gz"))
        inputs = odometry_inputs(raw)
        key = corrected.scans
        match = match_keyframes(inputs.scans, [k.scan for k in key])
        ok = match >= 0
        truth = np.stack([k.laser_pose_xytheta for k in key])[ok]
        idx = match[ok]
        t_raw = inputs.times[idx]
        rel_all, rel_consecutive = [], []
        for a in range(len(idx)):
            for b in range(a + 1, len(idx)):
                if t_raw[b] - t_raw[a] > window:
                    break
                T = se2_from_xytheta(xytheta_between(truth[a], truth[b]))
                rel_all.append((t_raw[a], t_raw[b], T))
                if b == a + 1:
                    rel_consecutive.append((t_raw[a], t_raw[b], T))
        cfg = OdometryConfig(mode=mode)
        cfg = replace(cfg, icp=replace(cfg.icp, engine=engine))
        t0 = time.perf_counter()
        result = run_odometry(inputs, cfg)
        seconds = time.perf_counter() - t0
        traj = result.trajectory()
        odo_traj = type(result)(inputs.times, inputs.odometry_xytheta, result.steps).trajectory()
        row = {"scans": len(inputs), "keyframes": len(key), "matched_keyframes": int(ok.sum()),
               "relations": len(rel_all), "consecutive_relations": len(rel_consecutive),
               "seconds": seconds, "counts": result.counts(), "published_scan_matching": published}
        for label, rels in (("window", rel_all), ("consecutive", rel_consecutive)):
            for who, tr in (("posekit", traj), ("raw_odometry", odo_traj)):
                r = relation_error(tr, rels, max_difference=1e-6)
                row[f"{who}_{label}"] = {"trans_mean": r.translation.mean, "trans_std": r.translation.std,
                                         "rot_mean_deg": float(np.degrees(r.rotation.mean)),
                                         "rot_std_deg": float(np.degrees(r.rotation.std))}
        out[name] = row
        p = row["posekit_window"]
        print(f"{name:10s} scans {len(inputs)} keyframes {ok.sum()}/{len(key)} relations {len(rel_all)} "
              f"({seconds:.1f} s): posekit {p['trans_mean']:.3f} ± {p['trans_std']:.3f} m, "
              f"{p['rot_mean_deg']:.2f} ± {p['rot_std_deg']:.2f} deg | raw odometry "
              f"{row['raw_odometry_window']['trans_mean']:.3f} ± {row['raw_odometry_window']['trans_std']:.3f} m | "
              f"consecutive: {row['posekit_consecutive']['trans_mean']:.3f} ± "
              f"{row['posekit_consecutive']['trans_std']:.3f} m | published {published[0]} ± {published[1]} m",
              flush=True)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--part", choices=["pairs", "drift", "all"], default="all")
    parser.add_argument("--max-pairs", type=int, default=None, help="limit keyframe pairs per log (quick runs)")
    parser.add_argument("--window", type=float, default=20.0, help="relation time window (s)")
    parser.add_argument("--mode", choices=["scan_to_map", "scan_to_scan"], default="scan_to_map")
    parser.add_argument("--logs", default=None, help="drift part: comma-separated subset of intel,fr079,mit-csail")
    parser.add_argument("--engine", choices=["auto", "numba", "numpy"], default="auto",
                        help="ICP engine (IcpConfig.engine); the output file name says which unless auto")
    args = parser.parse_args()
    report: dict = {}
    if args.part in ("pairs", "all"):
        report["pairs"] = pairs_part(args.max_pairs, args.engine)
    if args.part in ("drift", "all"):
        report["drift"] = drift_part(args.window, args.mode, args.logs.split(",") if args.logs else None,
                                     args.engine)
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    suffix = "" if args.engine == "auto" else f"_{args.engine}"
    path = OUT_DIR / f"eval_odometry_{args.part}_{args.mode}{suffix}.json"
    path.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
