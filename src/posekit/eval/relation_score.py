"""The Kümmerle et al. (2009) relation metric as a SLAM user reads it: all relations, split into
local (the two poses at most ``window`` seconds apart) and revisit ones (more), the share of
relations off by more than ``threshold`` metres, the worst relations, and a figure of them.

Local relations measure the front end (seconds of scan matching); revisit relations join two
visits of one place minutes apart and measure what a map is for: global consistency.  The
per-relation errors come from :func:`posekit.eval.trajectory_metrics.relation_error`.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass

import numpy as np

from posekit.errors import DataError
from posekit.eval.trajectory_metrics import relation_error
from posekit.mapping.map_io import map_image
from posekit.types.laserlog import PoseRelations
from posekit.types.trajectory import Trajectory
from posekit.util.figures import save_plan_view

__all__ = ["RelationGroup", "RelationScore", "plot_worst_relations", "score_relations"]


@dataclass(frozen=True)
class RelationGroup:
    """Statistics of one group of relations (population std, as the paper).

    Attributes
    ----------
    count
        Relations in the group.
    trans_mean_m, trans_std_m
        Translation error (m).
    rot_mean_deg, rot_std_deg
        Rotation error (degrees).
    share_over
        Fraction (0..1) of the group whose translation error exceeds the score's threshold.
    """

    count: int
    trans_mean_m: float
    trans_std_m: float
    rot_mean_deg: float
    rot_std_deg: float
    share_over: float

    @classmethod
    def of(cls, trans: np.ndarray, rot: np.ndarray, threshold: float) -> RelationGroup | None:
        if len(trans) == 0:
            return None
        deg = np.degrees(rot)
        return cls(len(trans), float(trans.mean()), float(trans.std()), float(deg.mean()), float(deg.std()),
                   float(np.mean(trans > threshold)))


@dataclass(frozen=True)
class RelationScore:
    """Result of :func:`score_relations`.

    Attributes
    ----------
    all, local, revisit
        Statistics of every relation, of those at most ``window_s`` apart and of the rest
        (``None`` when a group is empty).
    window_s, threshold_m
        The local/revisit split (s) and the outlier threshold (m).
    over_threshold
        Relations whose translation error exceeds ``threshold_m``.
    skipped
        Relations without trajectory poses at both times (e.g. a run stopped early).
    worst
        ``(t1, t2, translation error m, rotation error deg)`` of the worst relations, worst first.
    translation_errors, rotation_errors, t1, t2
        Per used relation (m, rad, s, s).
    """

    all: RelationGroup
    local: RelationGroup | None
    revisit: RelationGroup | None
    window_s: float
    threshold_m: float
    over_threshold: int
    skipped: int
    worst: list[tuple[float, float, float, float]]
    translation_errors: np.ndarray
    rotation_errors: np.ndarray
    t1: np.ndarray
    t2: np.ndarray

    def summary(self) -> dict:
        """JSON-friendly dict of the statistics (no per-relation arrays)."""
        out = {"relations": self.all.count, "skipped": self.skipped, "window_s": self.window_s,
               "threshold_m": self.threshold_m, "over_threshold": self.over_threshold,
               "all": asdict(self.all), "local": None if self.local is None else asdict(self.local),
               "revisit": None if self.revisit is None else asdict(self.revisit),
               "worst": [{"t1": a, "t2": b, "trans_m": e, "rot_deg": r} for a, b, e, r in self.worst]}
        return out

    def line(self) -> str:
        """One line for a terminal: mean ± std, local / revisit means and the share over threshold."""
        a = self.all
        parts = [(f"{a.trans_mean_m:.3f} ± {a.trans_std_m:.3f} m, {a.rot_mean_deg:.2f} ± {a.rot_std_deg:.2f}° "
                  f"over {a.count} relations")]
        if self.local is not None:
            parts.append(f"local (≤ {self.window_s:g} s) {self.local.trans_mean_m:.3f} m ({self.local.count})")
        if self.revisit is not None:
            parts.append(f"revisit {self.revisit.trans_mean_m:.3f} m ({self.revisit.count})")
        parts.append(f"{self.over_threshold} above {self.threshold_m:g} m ({100 * a.share_over:.1f} %)")
        return "; ".join(parts)


def score_relations(trajectory: Trajectory, relations: PoseRelations, *, window: float = 20.0,
                    threshold: float = 0.5, worst: int = 20, max_difference: float = 1e-3) -> RelationScore:
    """Score ``trajectory`` (the robot's ``T_world_base``) against Kümmerle relations.

    Parameters
    ----------
    trajectory
        Estimated poses with the relations' time stamps (``ipc_ts`` for CARMEN logs).
    relations
        As read by :func:`posekit.io.relations.read_relations`.
    window
        Relations whose two times are at most this far apart (s) are local, the rest revisits.
    threshold
        Translation error (m) counted as a failure of global consistency.
    worst
        How many of the worst relations to list.
    max_difference
        A relation time matches the nearest trajectory pose within this many seconds; relations
        without a match on both ends are skipped and counted.

    Raises
    ------
    DataError
        No relation matches the trajectory.
    """
    if window < 0 or threshold <= 0:
        raise DataError(f"window must be >= 0 and threshold > 0, got {window} and {threshold}")
    r = relation_error(trajectory, relations, max_difference=max_difference, missing="skip")
    t1 = np.asarray(relations.t1, dtype=np.float64)[r.used]
    t2 = np.asarray(relations.t2, dtype=np.float64)[r.used]
    trans, rot = np.asarray(r.translation_errors), np.asarray(r.rotation_errors)
    local = np.abs(t2 - t1) <= window
    order = np.argsort(-trans, kind="stable")[:max(0, worst)]
    return RelationScore(
        all=RelationGroup.of(trans, rot, threshold),  # type: ignore[arg-type]  # relation_error refuses empty
        local=RelationGroup.of(trans[local], rot[local], threshold),
        revisit=RelationGroup.of(trans[~local], rot[~local], threshold),
        window_s=float(window), threshold_m=float(threshold), over_threshold=int(np.sum(trans > threshold)),
        skipped=len(r.skipped),
        worst=[(float(t1[k]), float(t2[k]), float(trans[k]), float(np.degrees(rot[k]))) for k in order],
        translation_errors=trans, rotation_errors=rot, t1=t1, t2=t2)


def plot_worst_relations(path: str | os.PathLike[str], trajectory: Trajectory, score: RelationScore, *,
                         title: str, grid=None, count: int = 40) -> None:
    """Draw the ``count`` worst relations on the map: each a segment between the estimated poses at
    its two times, coloured by its translation error; the path in grey, the occupancy grid
    (:class:`~posekit.mapping.occupancy_grid.OccupancyGrid`, optional) underneath."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    xy = trajectory.poses[:, :2, -1]
    times = np.asarray(trajectory.timestamps, dtype=np.float64)
    fig, ax = plt.subplots(figsize=(9, 8), dpi=110)
    if grid is not None:
        x0, y0, x1, y1 = grid.extent
        stride = max(1, int(np.ceil(max(grid.shape) / 1500)))  # a figure needs no more pixels (and memory)
        ax.imshow(map_image(grid, trinary=False)[::stride, ::stride], cmap="gray", origin="upper",
                  extent=(x0, x1, y0, y1), vmin=0, vmax=255, interpolation="nearest")
    ax.plot(xy[:, 0], xy[:, 1], color="0.6", lw=0.5, label="estimated path")
    order = np.argsort(-score.translation_errors, kind="stable")[:count]
    if len(order):
        a = np.clip(np.searchsorted(times, score.t1[order]), 0, len(times) - 1)
        b = np.clip(np.searchsorted(times, score.t2[order]), 0, len(times) - 1)
        segs = np.stack([xy[a], xy[b]], axis=1)
        err = score.translation_errors[order]
        # the stub wants a sequence of lines; matplotlib documents an (nlines, npoints, 2) array too
        lc = LineCollection(segs, cmap="plasma", linewidths=1.4)  # type: ignore[arg-type]
        lc.set_array(err)
        lc.set_clim(0.0, max(float(err.max()), score.threshold_m))
        ax.add_collection(lc)
        fig.colorbar(lc, ax=ax, shrink=0.7, label="relation translation error (m)")
        ax.plot([], [], color="tab:purple", lw=1.4, label=f"{len(order)} worst relations (pose at t1 to pose at t2)")
    overall = score.all
    save_plan_view(fig, ax, f"{title}\nKümmerle relations: {overall.trans_mean_m:.3f} ± "
                            f"{overall.trans_std_m:.3f} m, {score.over_threshold} above {score.threshold_m:g} m", path)
