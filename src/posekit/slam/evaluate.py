"""Score SLAM against GMapping-corrected Radish logs: Kümmerle relations and loop-closure truth.

How the reference relations are drawn (the same path as ``bench/eval_odometry.py``, moved here
so that the SLAM bench, the CLI and the tests share it):

* every keyframe of the corrected log is matched to the raw scan with *identical ranges*
  (ranges rounded to 1 cm; the corrected logs are re-written copies of the raw scans), keeping
  the match order monotonic (CSAIL's corrected time stamps have too few digits to be used);
* relations = every pair of matched keyframes ``(a, b)`` with ``0 < t_b - t_a <= window`` s,
  ``T_ab = P_a⁻¹ P_b`` of the corrected poses, with ``t1``/``t2`` the raw scans' ``ipc_ts``.

Note these are GMapping's poses (pseudo ground truth), not the hand-verified relations of
Kümmerle et al. (2009).  :func:`icp_verified_relations` comes closer to their protocol (relations
from scan matching of the two raw scans, kept only where a check confirms them): each relation is
re-measured by point-to-line ICP of the two raw scans started from GMapping's relative pose and
kept, with the ICP pose, only where ICP converges tightly near it and is well constrained.  The
ICP's shift from GMapping's pose on the kept relations measures the reference's own noise.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from posekit.errors import DataError
from posekit.eval.relation_score import plot_worst_relations, score_relations
from posekit.geometry.se2 import (
    se2_from_xytheta,
    se2_inverse,
    transform_points_2d,
    xytheta_between,
    xytheta_compose,
    xytheta_from_se2,
)
from posekit.io.relations import read_relations
from posekit.registration import build_target, icp_2d
from posekit.slam.closure_evidence import closure_measurement, pair_verdict, placement_verdict
from posekit.slam.config import refinement_icp_config
from posekit.types.laserlog import PoseRelations

__all__ = ["ReferencePoses", "VerifiedRelations", "closure_truth", "icp_verified_relations", "match_keyframes",
           "reference_from_corrected", "score_kummerle"]


def _range_keys(scans) -> list[bytes]:
    keys = []
    for s in scans:
        r = np.asarray(s.ranges, dtype=np.float64)
        code = np.where(np.isfinite(r), np.round(r * 100.0), -1.0)
        code[np.isposinf(r)] = -2.0
        keys.append(code.astype(np.int32).tobytes())
    return keys


def match_keyframes(raw_scans, key_scans) -> np.ndarray:
    """Index into ``raw_scans`` of each of ``key_scans`` (identical 1 cm ranges, monotonic), -1 if none."""
    where: dict[bytes, list[int]] = {}
    for i, k in enumerate(_range_keys(raw_scans)):
        where.setdefault(k, []).append(i)
    out = np.full(len(key_scans), -1, dtype=np.int64)
    last = -1
    for j, k in enumerate(_range_keys(key_scans)):
        cands = [i for i in where.get(k, []) if i > last]
        if cands:
            out[j] = last = cands[0]
    return out


@dataclass(frozen=True, kw_only=True)
class ReferencePoses:
    """Corrected poses at raw scan indices, and the relations drawn from them.

    Attributes
    ----------
    raw_index
        ``(K,)`` raw scan index of each matched corrected keyframe (increasing).
    poses_xytheta
        ``(K, 3)`` GMapping-corrected laser poses there.
    times
        ``(K,)`` raw scan times (s).
    relations
        ``(t1, t2, T_1_2)`` triples for :func:`posekit.eval.trajectory_metrics.relation_error`.
    window
        Time window (s) the relations were drawn with.
    """

    raw_index: np.ndarray
    poses_xytheta: np.ndarray
    times: np.ndarray
    relations: list
    window: float


def reference_from_corrected(raw_scans, raw_times: np.ndarray, corrected_log, *, window: float = 20.0) -> ReferencePoses:
    """Match a corrected Radish log to the raw scans and draw relations (see the module text)."""
    key = corrected_log.scans
    match = match_keyframes(raw_scans, [k.scan for k in key])
    ok = match >= 0
    truth = np.stack([k.laser_pose_xytheta for k in key])[ok]
    idx = match[ok]
    t_raw = np.asarray(raw_times, dtype=np.float64)[idx]
    rels = []
    for a in range(len(idx)):
        for b in range(a + 1, len(idx)):
            if t_raw[b] - t_raw[a] > window:
                break
            if t_raw[b] > t_raw[a]:
                rels.append((t_raw[a], t_raw[b], se2_from_xytheta(xytheta_between(truth[a], truth[b]))))
    return ReferencePoses(raw_index=idx, poses_xytheta=truth, times=t_raw, relations=rels, window=window)


@dataclass(frozen=True, kw_only=True)
class VerifiedRelations:
    """Relations re-measured by scan matching (:func:`icp_verified_relations`).

    Attributes
    ----------
    relations
        ``(t1, t2, T_1_2)`` triples: the ICP relative pose of the two raw scans.
    tried
        Relations registered (a seeded sample of the reference's when it has more).
    reference_shift_xy, reference_shift_theta
        ``(K,)`` difference (m, rad) between GMapping's relative pose and the ICP pose of each
        kept relation (the reference's own error, as far as ICP can tell).
    ambiguous
        Relations that passed every other test but that ICP from a nearby start put elsewhere
        (dropped: the scans do not fix the pose).
    """

    relations: list
    tried: int
    reference_shift_xy: np.ndarray
    reference_shift_theta: np.ndarray
    ambiguous: int = 0

    def summary(self) -> dict:
        """Counts and the reference's mean / RMS shift (JSON-ready)."""
        n = len(self.relations)
        return {"tried": self.tried, "kept": n, "ambiguous": self.ambiguous,
                "reference_shift_xy_mean": float(self.reference_shift_xy.mean()) if n else None,
                "reference_shift_xy_rms": float(np.sqrt(np.mean(self.reference_shift_xy**2))) if n else None,
                "reference_shift_theta_mean": float(self.reference_shift_theta.mean()) if n else None}


def icp_verified_relations(ref: ReferencePoses, scans, *, max_relations: int = 4000, max_shift_xy: float = 0.15,
                           max_shift_theta: float = 0.05, max_rmse: float = 0.02, min_fitness: float = 0.7,
                           basin_xy: float = 0.1, basin_theta: float = 0.03, basin_tol_xy: float = 0.01,
                           basin_tol_theta: float = 0.003, rng: np.random.Generator | None = None,
                           target_cache: int = 64) -> VerifiedRelations:
    """Relations of ``ref`` re-measured by ICP of the raw scans (see the module text).

    A relation ``(a, b)`` is kept when point-to-line ICP of scan ``b`` against scan ``a``
    (:func:`~posekit.slam.config.refinement_icp_config`), started from GMapping's relative
    pose, converges with an inlier fraction of at least ``min_fitness``, an RMSE of at most
    ``max_rmse`` (m), a non-degenerate Hessian, and lands within ``max_shift_xy`` (m) /
    ``max_shift_theta`` (rad) of the start (larger moves mean a different local minimum, not a
    correction).  The scans must pin the pose down: ICP started from two more poses, GMapping's
    moved by ``±(basin_xy, basin_xy, basin_theta)``, must come back within ``basin_tol_xy`` (m) /
    ``basin_tol_theta`` (rad) of the first result -- in a corridor ICP stays wherever it starts
    along it, and such a "verification" would only copy GMapping's guess (``basin_xy=0`` turns the
    test off).  Its relative pose is then the ICP pose.

    Parameters
    ----------
    ref
        Reference from :func:`reference_from_corrected`.
    scans
        The raw scans (``ref.raw_index`` indexes them).
    max_relations
        At most this many relations are tried (a seeded random sample, in time order).
    rng
        Sampling generator (default ``np.random.default_rng(0)``).
    target_cache
        ICP targets of more than this many scans are not kept (the cache is cleared; memory only).
    """
    rng = rng or np.random.default_rng(0)
    cfg = refinement_icp_config()
    pairs = []
    t = ref.times
    for a in range(len(t)):
        for b in range(a + 1, len(t)):
            if t[b] - t[a] > ref.window:
                break
            if t[b] > t[a]:
                pairs.append((a, b))
    if len(pairs) > max_relations:
        keep = np.sort(rng.choice(len(pairs), size=max_relations, replace=False))
        pairs = [pairs[k] for k in keep]
    targets: dict[int, object] = {}
    rels, sxy, sth = [], [], []
    ambiguous = 0
    for a, b in pairs:
        T_ref = se2_from_xytheta(xytheta_between(ref.poses_xytheta[a], ref.poses_xytheta[b]))
        ia, ib = int(ref.raw_index[a]), int(ref.raw_index[b])
        try:
            if ia not in targets:
                if len(targets) > target_cache:
                    targets.clear()
                targets[ia] = build_target(scans[ia].points(), config=cfg)
            icp = icp_2d(scans[ib].points(), targets[ia], T_ref, cfg)
        except DataError:  # too few points in one of the scans
            continue
        if not icp or icp.degenerate or icp.fitness < min_fitness or icp.rmse > max_rmse:
            continue
        d = xytheta_from_se2(se2_inverse(T_ref) @ icp.T_target_source)
        if np.hypot(d[0], d[1]) > max_shift_xy or abs(d[2]) > max_shift_theta:
            continue
        if basin_xy > 0 and not _same_basin(scans[ib].points(), targets[ia], T_ref, icp.T_target_source, cfg,
                                            (basin_xy, basin_theta), (basin_tol_xy, basin_tol_theta)):
            ambiguous += 1
            continue
        rels.append((float(t[a]), float(t[b]), icp.T_target_source))
        sxy.append(float(np.hypot(d[0], d[1])))
        sth.append(float(abs(d[2])))
    return VerifiedRelations(relations=rels, tried=len(pairs), reference_shift_xy=np.array(sxy),
                             reference_shift_theta=np.array(sth), ambiguous=ambiguous)


def _same_basin(points: np.ndarray, target, T_ref: np.ndarray, T_found: np.ndarray, cfg, offset: tuple[float, float],
                tol: tuple[float, float]) -> bool:
    """ICP from ``T_ref`` moved by ``+offset`` and by ``-offset`` both end within ``tol`` of ``T_found``."""
    dxy, dth = offset
    for sign in (1.0, -1.0):
        start = T_ref @ se2_from_xytheta([sign * dxy, sign * dxy, sign * dth])
        icp = icp_2d(points, target, start, cfg)
        d = xytheta_from_se2(se2_inverse(T_found) @ icp.T_target_source)
        if not icp or np.hypot(d[0], d[1]) > tol[0] or abs(d[2]) > tol[1]:
            return False
    return True


def closure_truth(result, ref: ReferencePoses, *, tol_xy: float = 0.3, tol_theta: float = 0.05,
                  revisit_radius: float = 1.5, min_node_gap: int = 20, scans=None) -> dict:
    """Precision and recall of the loop closures of a :class:`~posekit.slam.pipeline.SlamResult`.

    Each keyframe's reference pose is the corrected pose of the nearest matched keyframe
    composed with the SLAM's own motion between the two scans (a few cm at most).  A closure is
    *correct* when its measured relative pose agrees with the reference relative pose within
    ``tol_xy`` (m) and ``tol_theta`` (rad).  Recall = keyframes with a correct closure in the
    graph / keyframes that truly revisit a place (an older keyframe at least ``min_node_gap``
    nodes back within ``revisit_radius`` m).

    With ``scans`` (the raw scans), each closure that disagrees with the reference is
    *adjudicated*: the raw scans of the two reference keyframes nearest its nodes are registered
    by ICP started from the *reference* relative pose; when ICP converges tightly (RMSE < 3 cm) to
    the SLAM estimate (within the tolerances) and away from the reference, the reference is
    disputed there (GMapping's pose is off), and the closure is listed under ``disputed``
    instead of ``wrong``.  A closure is disputed too when the keyframes' own scans say so: ICP of
    the new keyframe's scans (joined with the ``source_nodes`` before it) against the candidate's
    submap (the keyframes within ``submap_nodes`` of it), all placed by the final poses, started from the measured closure, converges tightly (RMSE < 3 cm) near it, and the
    scans overlap (fraction of points within 5 cm, no re-fitting) at least 1.5 times better
    there than at the reference relative pose.  Third, the raw scans around the two places, placed
    by the final trajectory where it follows the closure, overlap at least 1.5 times better than
    placed by the reference (:func:`~posekit.slam.closure_evidence.placement_verdict`; the same
    placements are drawn by :func:`~posekit.slam.closure_evidence.plot_closure_checks`).  Fourth,
    ICP of the two keyframes' raw scans (and their neighbours) from the reference and from the
    measurement lands on one pose, and the measurement is within the tolerances of every such pose
    (:func:`~posekit.slam.closure_evidence.pair_verdict`).  ``precision_adjudicated`` counts
    disputed closures as correct.
    """
    kf_scan = np.array([k.scan_index for k in result.keyframes])
    nearest = np.clip(np.searchsorted(ref.raw_index, kf_scan), 0, len(ref.raw_index) - 1)
    alt = np.clip(nearest - 1, 0, len(ref.raw_index) - 1)
    closer = np.abs(ref.raw_index[alt] - kf_scan) < np.abs(ref.raw_index[nearest] - kf_scan)
    nearest = np.where(closer, alt, nearest)
    odo = result.odometry_xytheta
    ref_kf = np.array([xytheta_compose(ref.poses_xytheta[n], xytheta_between(odo[ref.raw_index[n]], odo[s]))
                       for n, s in zip(nearest, kf_scan)])
    verdicts = []
    for a in result.attempts:
        if not a.verified:
            continue
        truth = xytheta_between(ref_kf[a.candidate], ref_kf[a.new])
        meas = xytheta_from_se2(a.T_candidate_new)
        d = xytheta_between(truth, meas)
        ok = bool(np.hypot(d[0], d[1]) <= tol_xy and abs(d[2]) <= tol_theta)
        verdicts.append({"candidate": a.candidate, "new": a.new, "correct": ok, "in_graph": a.in_graph,
                         "error_xy": float(np.hypot(d[0], d[1])), "error_theta": float(abs(d[2]))})
    n = len(ref_kf)
    revisits = 0
    for i in range(min_node_gap, n):
        d = np.hypot(*(ref_kf[: i - min_node_gap + 1, :2] - ref_kf[i, :2]).T)
        revisits += bool((d <= revisit_radius).any())
    in_graph = [v for v in verdicts if v["in_graph"]]
    correct_new = {v["new"] for v in in_graph if v["correct"]}
    wrong = [v for v in in_graph if not v["correct"]]
    disputed = []
    if scans is not None:
        for v in wrong:
            check = _adjudicate(result, ref, scans, nearest[v["candidate"]], nearest[v["new"]], tol_xy, tol_theta)
            if not check["reference_disputed"]:
                check.update(_adjudicate_keyframes(result, v["candidate"], v["new"],
                                                   xytheta_between(ref_kf[v["candidate"]], ref_kf[v["new"]]),
                                                   tol_xy, tol_theta))
            if not check["reference_disputed"]:
                check.update(placement_verdict(result, ref, scans, v["candidate"], v["new"], tol_xy=tol_xy,
                                               tol_theta=tol_theta))
            if not check["reference_disputed"]:
                check.update(pair_verdict(result, scans, v["candidate"], v["new"],
                                          xytheta_between(ref_kf[v["candidate"]], ref_kf[v["new"]]),
                                          tol_xy=tol_xy, tol_theta=tol_theta))
            v.update(check)
            if check["reference_disputed"]:
                disputed.append(v)
        wrong = [v for v in wrong if not v.get("reference_disputed")]
    return {
        "verified": len(verdicts), "verified_correct": sum(v["correct"] for v in verdicts),
        "accepted": len(in_graph), "accepted_correct": sum(v["correct"] for v in in_graph),
        "precision": (sum(v["correct"] for v in in_graph) / len(in_graph)) if in_graph else None,
        "revisit_keyframes": revisits, "keyframes_with_correct_closure": len(correct_new),
        "recall": len(correct_new) / revisits if revisits else None,
        "wrong": wrong, "disputed": disputed,
        "precision_adjudicated": ((sum(v["correct"] for v in in_graph) + len(disputed)) / len(in_graph)
                                  if in_graph and scans is not None else None),
        "tolerance": {"xy_m": tol_xy, "theta_rad": tol_theta, "revisit_radius_m": revisit_radius},
        "error_percentiles": _error_percentiles(in_graph),
    }


def _error_percentiles(verdicts: list[dict]) -> dict | None:
    """50th / 95th / 99th percentile and maximum of the closures' disagreement with the reference."""
    if not verdicts:
        return None
    out = {}
    for key in ("error_xy", "error_theta"):
        e = np.array([v[key] for v in verdicts])
        out[key] = {"p50": float(np.median(e)), "p95": float(np.percentile(e, 95)),
                    "p99": float(np.percentile(e, 99)), "max": float(e.max())}
    return out



def _adjudicate(result, ref: ReferencePoses, scans, ka: int, kb: int, tol_xy: float, tol_theta: float, *,
                max_rmse: float = 0.03) -> dict:
    """Independent ICP of the raw scans of reference keyframes ``ka``, ``kb`` from the reference pose
    (disputed when it converges below ``max_rmse`` (m) near the SLAM estimate and away from the reference)."""
    cfg = refinement_icp_config()
    sa, sb = int(ref.raw_index[ka]), int(ref.raw_index[kb])
    gt = xytheta_between(ref.poses_xytheta[ka], ref.poses_xytheta[kb])
    slam = xytheta_between(result.poses_xytheta[sa], result.poses_xytheta[sb])
    out = {"reference_disputed": False, "scans": (sa, sb)}
    try:
        icp = icp_2d(scans[sb].points(), build_target(scans[sa].points(), config=cfg), se2_from_xytheta(gt), cfg)
    except DataError as exc:  # too few points: not adjudicated
        out["icp"] = f"failed: {exc}"
        return out
    x = xytheta_from_se2(icp.T_target_source)

    def close(a, b):
        d = xytheta_between(a, b)
        return bool(np.hypot(d[0], d[1]) <= tol_xy and abs(d[2]) <= tol_theta)

    near_slam = close(x, slam) and abs(xytheta_between(x, slam)[2]) < 0.5 * tol_theta
    disputed = bool(icp.converged and icp.rmse < max_rmse and near_slam and not close(x, gt))
    out.update({"icp_from_reference": x.tolist(), "icp_rmse": icp.rmse, "reference_relative": gt.tolist(),
                "slam_relative": slam.tolist()})
    out["reference_disputed"] = disputed
    return out


def _adjudicate_keyframes(result, i: int, j: int, truth: np.ndarray, tol_xy: float, tol_theta: float, *,
                          submap_nodes: int = 6, source_nodes: int = 2, max_rmse: float = 0.03,
                          min_overlap: float = 0.3, min_ratio: float = 1.5) -> dict:
    """Second test of a closure ``(i, j)`` that disagrees with the reference relative pose ``truth``: disputed
    when ICP converges below ``max_rmse`` (m) near the closure and the scans overlap there at least
    ``min_overlap`` and ``min_ratio`` times as much as at the reference."""
    meas = closure_measurement(result, i, j)
    if meas is None or result.graph is None:
        return {}
    key = xytheta_from_se2(result.graph.poses)

    def joined(frame: int, nodes: range) -> np.ndarray:
        return np.concatenate([transform_points_2d(se2_from_xytheta(xytheta_between(key[frame], key[n])),
                                                   result.keyframes[n].points) for n in nodes])

    pts_i = joined(i, range(max(0, i - submap_nodes), min(j - 1, i + submap_nodes) + 1))
    pts_j = joined(j, range(max(i + submap_nodes + 1, j - source_nodes), j + 1))
    cfg = refinement_icp_config()
    try:
        icp = icp_2d(pts_j, build_target(pts_i, config=cfg), se2_from_xytheta(meas), cfg)
    except DataError as exc:
        return {"keyframe_icp": f"failed: {exc}"}
    x = xytheta_from_se2(icp.T_target_source)
    d_meas, d_ref = xytheta_between(meas, x), xytheta_between(truth, x)
    at_meas, at_ref = _overlap(pts_i, pts_j, x), _overlap(pts_i, pts_j, truth)
    stays = np.hypot(d_meas[0], d_meas[1]) <= 0.5 * tol_xy and abs(d_meas[2]) <= 0.5 * tol_theta
    away = np.hypot(d_ref[0], d_ref[1]) > tol_xy or abs(d_ref[2]) > tol_theta
    return {"keyframe_icp": x.tolist(), "keyframe_icp_rmse": icp.rmse, "overlap_at_closure": at_meas,
            "overlap_at_reference": at_ref,
            "reference_disputed": bool(icp.converged and icp.rmse < max_rmse and stays and away
                                       and at_meas >= min_overlap and at_meas >= min_ratio * at_ref)}


def _overlap(points_a: np.ndarray, points_b: np.ndarray, T_ab_xytheta: np.ndarray, radius: float = 0.05) -> float:
    """Fraction of ``points_b`` ``(N, 2)`` within ``radius`` (m) of ``points_a`` once moved by ``T_ab``."""
    if len(points_a) == 0 or len(points_b) == 0:
        return 0.0
    d, _ = cKDTree(points_a).query(transform_points_2d(se2_from_xytheta(T_ab_xytheta), points_b),
                                   distance_upper_bound=radius)
    return float(np.mean(np.isfinite(d)))


def score_kummerle(result, relations: PoseRelations | str | os.PathLike[str], *, window: float = 20.0,
                   source: str | None = None, figure: str | os.PathLike[str] | None = None, grid=None,
                   title: str = "") -> dict[str, Any]:
    """The field's reference score of a :class:`~posekit.slam.pipeline.SlamResult`: Kümmerle et al.
    (2009) relations (a ``.relations`` file or relations already read) against the robot
    (``base``) trajectory -- all / local (≤ ``window`` s) / revisit, the share above 0.5 m and the
    worst relations (:func:`posekit.eval.relation_score.score_relations`); with ``figure``, the
    worst relations drawn on the map (``grid``, optional) there.  ``source`` names the relations in
    the summary (default: the file's path)."""
    if not isinstance(relations, PoseRelations):
        source = source or str(relations)
        relations = read_relations(relations)
    source = source or "relations"
    trajectory = result.trajectory("base")
    score = score_relations(trajectory, relations, window=window)
    if figure is not None:
        plot_worst_relations(figure, trajectory, score, title=title or os.path.basename(source), grid=grid)
    return {"relations_file": source, "frame": "base", **score.summary(), "line": score.line()}
