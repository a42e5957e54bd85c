"""Raw-scan evidence on loop closures that disagree with the reference, as a test and a figure.

For a closure, the raw scans around its two places (the reference keyframes nearest the
closure's nodes, ``± span`` scans) are drawn twice in the frame of the first place: placed by the
GMapping reference (its keyframe pose composed with the SLAM's local odometry to the neighbouring
scans) and placed by the SLAM's final scan poses.  Where one of the two shows doubled walls and
the other single ones, the scans side with the latter.  The title of each panel gives the
fraction of the second place's points within 3 cm of the first place's (a number to go with the
picture).  :func:`placement_verdict` turns it into the third test of
:func:`~posekit.slam.evaluate.closure_truth`: the reference is disputed when the final trajectory
follows the closure and, placed by it, the scans overlap clearly better than placed by GMapping.
"""

from __future__ import annotations

from os import PathLike

import numpy as np
from scipy.spatial import cKDTree

from posekit.errors import DataError
from posekit.geometry.se2 import (
    se2_from_xytheta,
    se2_inverse,
    transform_points_2d,
    xytheta_between,
    xytheta_compose,
    xytheta_from_se2,
    xytheta_inverse,
)
from posekit.registration import build_target, icp_2d
from posekit.slam.config import refinement_icp_config
from posekit.util.figures import save_figure

__all__ = ["closure_measurement", "closure_placements", "pair_verdict", "placement_verdict", "plot_closure_checks"]


def closure_measurement(result, candidate: int, new: int) -> np.ndarray | None:
    """``(3,)`` measured relative pose of verified closure ``(candidate, new)`` (its last
    attempt), or ``None`` when there is no such closure."""
    att = [a for a in result.attempts if a.verified and a.candidate == candidate and a.new == new]
    return xytheta_from_se2(att[-1].T_candidate_new) if att else None


def closure_placements(result, ref, scans, scan_a: int, scan_b: int, *, span: int = 6, step: int = 2,
                       overlap_radius: float = 0.03) -> dict[str, tuple[np.ndarray, np.ndarray, float]]:
    """Raw-scan points around ``scan_a`` and ``scan_b`` in ``scan_a``'s frame, per placement.

    Returns ``{"reference": (A, B, overlap), "slam": (A, B, overlap)}`` with ``A``, ``B``
    ``(N, 2)`` points (m) and ``overlap`` the fraction of ``B`` within ``overlap_radius`` (m,
    3 cm by default) of ``A``.
    """
    odo, slam = result.odometry_xytheta, result.poses_xytheta
    n = len(slam)
    ka = int(np.argmin(np.abs(ref.raw_index - scan_a)))
    kb = int(np.argmin(np.abs(ref.raw_index - scan_b)))

    def window(k: int, pose_of) -> np.ndarray:
        s0 = int(ref.raw_index[k])
        return np.concatenate([transform_points_2d(se2_from_xytheta(pose_of(k, s)), scans[s].points())
                               for s in range(max(0, s0 - span), min(n - 1, s0 + span) + 1, step)])

    def by_reference(k: int, s: int) -> np.ndarray:
        return xytheta_compose(ref.poses_xytheta[k], xytheta_between(odo[int(ref.raw_index[k])], odo[s]))

    def by_slam(k: int, s: int) -> np.ndarray:
        return slam[s]

    out = {}
    for name, pose_of in (("reference", by_reference), ("slam", by_slam)):
        T_a = se2_inverse(se2_from_xytheta(pose_of(ka, int(ref.raw_index[ka]))))
        A = transform_points_2d(T_a, window(ka, pose_of))
        B = transform_points_2d(T_a, window(kb, pose_of))
        if len(A) == 0 or len(B) == 0:  # windows of empty scans: nothing overlaps
            out[name] = (A, B, 0.0)
            continue
        d, _ = cKDTree(A).query(B, distance_upper_bound=overlap_radius)
        out[name] = (A, B, float(np.mean(np.isfinite(d))))
    return out


def placement_verdict(result, ref, scans, candidate: int, new: int, *, tol_xy: float, tol_theta: float,
                      min_overlap: float = 0.15, min_ratio: float = 1.5) -> dict:
    """Does the raw data side with closure ``(candidate, new)`` against the reference?

    Yes (``reference_disputed``) when the final trajectory follows the closure's measurement
    (its relative pose of the two keyframes within half of ``tol_xy`` / ``tol_theta`` of it, so a
    closure the back-end ignored is not judged by poses it did not shape) and, placed by the
    final scan poses, the raw scans around the two places (:func:`closure_placements`) overlap at
    least ``min_overlap`` and ``min_ratio`` times as much as placed by the reference.
    """
    meas = closure_measurement(result, candidate, new)
    if meas is None or result.graph is None:
        return {}
    key = xytheta_from_se2(result.graph.poses)
    d = xytheta_between(meas, xytheta_between(key[candidate], key[new]))
    follows = bool(np.hypot(d[0], d[1]) <= 0.5 * tol_xy and abs(d[2]) <= 0.5 * tol_theta)
    kf = result.keyframes
    placed = closure_placements(result, ref, scans, kf[candidate].scan_index, kf[new].scan_index)
    o_ref, o_slam = placed["reference"][2], placed["slam"][2]
    return {"trajectory_follows_closure": follows, "raw_overlap_reference": o_ref, "raw_overlap_slam": o_slam,
            "reference_disputed": bool(follows and o_slam >= min_overlap and o_slam >= min_ratio * o_ref)}


def pair_verdict(result, scans, candidate: int, new: int, truth: np.ndarray, *, tol_xy: float, tol_theta: float,
                 neighbours: int = 2, max_rmse: float = 0.03, agree_xy: float = 0.01,
                 agree_theta: float = 0.005) -> dict:
    """Re-measure closure ``(candidate, new)`` on raw scans of its two keyframes.

    For the keyframes' own scans and their neighbours ``±neighbours`` scans away (3 × 3 pairs),
    point-to-line ICP of the new place's scan against the candidate's, once from the reference
    relative pose ``truth`` (3,) and once from the closure's measurement (each carried to the
    pair by the SLAM's local motion).  A pair whose two runs converge (RMSE below ``max_rmse``)
    to the same pose (within ``agree_xy`` / ``agree_theta``) pins the relative pose down -- the
    test of :func:`~posekit.slam.evaluate.icp_verified_relations` -- and such poses, not the
    reference, judge the closure: its verdict is overturned (``reference_disputed``) when some
    pair pins the pose and the measurement lies within ``tol_xy`` / ``tol_theta`` of every
    pinned pose (the closure and the reference may each be off by less than the tolerance, yet
    disagree by more).
    """
    meas = closure_measurement(result, candidate, new)
    if meas is None:
        return {}
    cfg = refinement_icp_config()
    P = result.poses_xytheta
    si, sj = result.keyframes[candidate].scan_index, result.keyframes[new].scan_index
    offsets = [0, -neighbours, neighbours] if neighbours else [0]
    pinned = []
    for di in offsets:
        a = si + di
        if not 0 <= a < len(P):
            continue
        Ta = xytheta_between(P[si], P[a])
        try:
            target = build_target(scans[a].points(), config=cfg)
        except DataError:
            continue
        for dj in offsets:
            b = sj + dj
            if not 0 <= b < len(P):
                continue
            Tb = xytheta_between(P[sj], P[b])
            starts = [xytheta_compose(xytheta_compose(xytheta_inverse(Ta), x), Tb) for x in (truth, meas)]
            try:
                runs = [icp_2d(scans[b].points(), target, se2_from_xytheta(x), cfg) for x in starts]
            except DataError:
                continue
            poses = [xytheta_from_se2(r.T_target_source) for r in runs]
            d = xytheta_between(poses[0], poses[1])
            if (all(r.converged and r.rmse < max_rmse for r in runs)
                    and np.hypot(d[0], d[1]) <= agree_xy and abs(d[2]) <= agree_theta):
                pinned.append(xytheta_compose(xytheta_compose(Ta, poses[0]), xytheta_inverse(Tb)))

    def within(x: np.ndarray) -> bool:
        e = xytheta_between(x, meas)
        return bool(np.hypot(e[0], e[1]) <= tol_xy and abs(e[2]) <= tol_theta)

    return {"pair_icp": [x.tolist() for x in pinned], "pair_icp_pinned": len(pinned),
            "reference_disputed": bool(pinned) and all(within(x) for x in pinned)}


def plot_closure_checks(result, ref, scans, verdicts: list[dict], path: str | PathLike[str], *,
                        max_closures: int = 6, half_width: float = 5.0) -> int:
    """Write a PNG with one row per closure in ``verdicts`` (as in :func:`~.evaluate.closure_truth`'s
    ``"wrong"`` / ``"disputed"``, at most ``max_closures``); returns the number of rows drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kf_scan = [k.scan_index for k in result.keyframes]
    rows = verdicts[:max_closures]
    if not rows:
        return 0
    fig, axes = plt.subplots(len(rows), 2, figsize=(10, 5 * len(rows)), squeeze=False)
    for r, v in enumerate(rows):
        placed = closure_placements(result, ref, scans, kf_scan[v["candidate"]], kf_scan[v["new"]])
        for c, (name, (A, B, overlap)) in enumerate(placed.items()):
            ax = axes[r, c]
            ax.plot(A[:, 0], A[:, 1], ".", ms=1, color="tab:blue")
            ax.plot(B[:, 0], B[:, 1], ".", ms=1, color="tab:red")
            ax.set_xlim(-half_width, half_width)
            ax.set_ylim(-half_width, half_width)
            ax.set_aspect("equal")
            ax.set_title(f"closure {v['candidate']}-{v['new']} placed by {name}\n"
                         f"{100 * overlap:.0f}% of red within 3 cm of blue; closure off the reference by "
                         f"{v['error_xy']:.3f} m, {v['error_theta']:.3f} rad", fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    return len(rows)
