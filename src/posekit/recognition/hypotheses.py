"""Pose hypotheses of one cluster from many training views at once, ranked per object.

The descriptor names the object well but its viewpoint poorly: on the LM-O table scenes the
view of the true object nearest in descriptor space was often 60–100° from the true
viewpoint, while the views within 15° ranked 80th–190th of 640 — yet coarse-to-fine ICP
converges from 30–40° (measured from perturbed true poses). So the views that seed ICP are
not left to the descriptor alone: for each candidate object, **every** view gives
hypotheses — its CRH roll peaks (:func:`roll_peaks`, all views in one FFT) each give an
initial pose (:func:`initial_poses`, centroid + roll-axis alignment, as
:func:`~posekit.recognition.pose.initial_pose`) — and a cheap geometric prescore ranks them
within the object (:func:`prescore`): the mean truncated distance of a few view points to
the cluster and of a few cluster points to the fused model, both read from precomputed
distance grids (:class:`DistanceGrid`), so thousands of hypotheses cost a few milliseconds.

The initial poses put the view's centroid on the cluster's, centimetres off when the cluster
shows less (or more) of the object than the view; so the best by that prescore get a few
batched point-to-point ICP iterations (:func:`align_batch`) and are ranked again, which
brings the right viewpoint ahead of the 180° flips an elongated object allows.

Ranking within each object, not across objects: a small object's view fits inside any
larger cluster, so across objects the truncated distances favour the smallest object (the
ape ranked first on every cluster we looked at), while within one object the hypotheses
within 25° of the truth ranked 1st–6th of 240.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt, maximum_filter1d
from scipy.spatial import cKDTree

from posekit.recognition.crh import CRH_SIZE
from posekit.recognition.describe import axis_rotation

__all__ = ["DistanceGrid", "ViewTable", "align_batch", "initial_poses", "prescore", "roll_peaks"]


class DistanceGrid:
    """Distances (m) to the nearest of a set of points, on a regular grid, truncated at ``cap``.

    Parameters
    ----------
    points
        ``(N, 3)`` points (any frame, m).
    cell
        Grid cell (m); a lookup is exact to about ``cell`` (nearest cell centre, occupied-cell
        centres as the points).
    cap
        Truncation distance (m); lookups outside the grid give ``cap``.
    """

    def __init__(self, points: np.ndarray, cell: float, cap: float) -> None:
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        self.cell, self.cap = float(cell), float(cap)
        margin = self.cap + self.cell
        self.origin = p.min(axis=0) - margin
        shape = np.ceil((p.max(axis=0) + margin - self.origin) / self.cell).astype(np.int64) + 1
        self.shape = shape
        self._strides = np.array([shape[1] * shape[2], shape[2], 1], dtype=np.int64)
        idx = np.floor((p - self.origin) / self.cell).astype(np.int64)
        free = np.ones(tuple(shape), dtype=bool)
        free[idx[:, 0], idx[:, 1], idx[:, 2]] = False
        self.values = np.minimum(distance_transform_edt(free) * self.cell, self.cap).astype(np.float32).ravel()

    def lookup(self, points: np.ndarray) -> np.ndarray:
        """Truncated distances of ``(..., 3)`` points (same frame as the grid's points)."""
        p = np.asarray(points, dtype=np.float64)
        flat = np.zeros(p.shape[:-1], dtype=np.int64)
        for a in range(3):  # the outer cells hold ``cap`` (the margin), so clipping is exact
            i = np.floor((p[..., a] - self.origin[a]) * (1.0 / self.cell)).astype(np.int64)
            np.clip(i, 0, self.shape[a] - 1, out=i)
            flat += i * self._strides[a]
        return self.values[flat]


def roll_peaks(h_scene: np.ndarray, h_views: np.ndarray, *, max_peaks: int = 3, peak_ratio: float = 0.8,
               min_separation_deg: float = 10.0, phase_only: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """CRH roll peaks of one scene histogram against ``(V, 90)`` view histograms at once.

    The same circular cross-correlation as :func:`~posekit.recognition.crh.roll_hypotheses`
    (zero-padded FFT, 2° per sample); a peak is a sample that is the maximum within
    ± ``min_separation_deg`` and at least ``peak_ratio`` × the view's best (``phase_only``:
    every harmonic normalised to unit modulus, as PCL). Returns
    ``rolls`` ``(V, max_peaks)`` (rad, best first) and ``valid`` ``(V, max_peaks)`` bool.
    """
    Hs = np.fft.rfft(np.asarray(h_scene, dtype=np.float64))
    Hv = np.fft.rfft(np.asarray(h_views, dtype=np.float64), axis=1)
    X = Hs[None, :] * np.conj(Hv)
    if phase_only:
        mag = np.abs(X)
        X = np.where(mag > 1e-15, X / np.where(mag > 1e-15, mag, 1.0), 0.0)
    n_up = 2 * CRH_SIZE
    corr = np.fft.irfft(X, n=n_up, axis=1)
    step = 360.0 / n_up
    half = max(int(min_separation_deg // step), 1)
    local = corr >= maximum_filter1d(corr, size=2 * half + 1, axis=1, mode="wrap")
    score = np.where(local, corr, -np.inf)
    k = min(max_peaks, n_up)
    order = np.argsort(-score, axis=1, kind="stable")[:, :k]
    top = np.take_along_axis(score, order, axis=1)
    valid = np.isfinite(top) & (top >= peak_ratio * corr.max(axis=1, keepdims=True))
    valid[:, 0] = True
    return np.radians(order * step), valid


def _rotation_z(angles: np.ndarray) -> np.ndarray:
    c, s = np.cos(angles), np.sin(angles)
    R = np.zeros(angles.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1.0
    return R


def initial_poses(c_scene: np.ndarray, R_scene_axis: np.ndarray, c_views: np.ndarray, R_view_axes: np.ndarray,
                  rolls: np.ndarray, T_view_model: np.ndarray) -> np.ndarray:
    """``(H, 4, 4)`` ``T_camera_object`` of ``H`` hypotheses (the batched
    :func:`~posekit.recognition.pose.initial_pose`): ``c_views`` ``(H, 3)``, ``R_view_axes``
    ``(H, 3, 3)``, ``rolls`` ``(H,)`` rad, ``T_view_model`` ``(H, 4, 4)``."""
    R = R_scene_axis.T @ _rotation_z(rolls) @ R_view_axes
    T = np.zeros((len(rolls), 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = c_scene[None, :] - (R @ c_views[:, :, None])[:, :, 0]
    T[:, 3, 3] = 1.0
    return T @ T_view_model


def prescore(T: np.ndarray, probes_object: np.ndarray, cluster_probe: np.ndarray, cluster_grid: DistanceGrid,
             model_grid: DistanceGrid) -> np.ndarray:
    """``(H,)`` prescore (m, lower is better) of hypotheses ``T`` ``(H, 4, 4)``: half the mean
    truncated distance of each hypothesis' view probe points ``(H, P, 3)`` (object frame) to
    the cluster, plus half that of the ``(Q, 3)`` cluster probe points (camera frame) to the
    model (``model_grid`` in the object frame)."""
    R, t = T[:, :3, :3], T[:, :3, 3]
    fwd = cluster_grid.lookup(probes_object @ R.transpose(0, 2, 1) + t[:, None, :]).mean(axis=1)
    back = model_grid.lookup((cluster_probe[None, :, :] - t[:, None, :]) @ R).mean(axis=1)
    return 0.5 * (fwd + back)


def align_batch(T: np.ndarray, probes_object: np.ndarray, tree: cKDTree, reach: float, iterations: int) -> np.ndarray:
    """A few point-to-point ICP iterations of many hypotheses at once: ``(H, 4, 4)`` poses,
    each moving its ``(H, P, 3)`` probe points (object frame) onto the points of ``tree``
    (camera frame); pairs beyond ``reach`` (m) are left out, a hypothesis with fewer than 3
    pairs keeps its pose. One k-d tree query and one batched SVD per iteration (exact
    nearest points: pairing with a point of the nearest occupied 5 mm cell of the distance
    grid instead lost the cat's pose at −45° on the LM-O scenes).

    The prescore of an initial pose is only as good as the centroid alignment behind it — a
    partial cluster's centroid is off its view's by centimetres — so ranking after this
    short alignment is far more faithful: on the LM-O scenes the hypotheses within 25° of
    the truth moved from rank 4–35 to rank 0–8 of their object, ahead of the 180° flips an
    elongated object's silhouette allows. (A symmetric variant, the cluster's probe points
    also paired with the fused model, changed no result on 120 objects and cost 50 % more.)"""
    T = np.array(T, dtype=np.float64)
    R, t = T[:, :3, :3].copy(), T[:, :3, 3].copy()
    H, P = probes_object.shape[:2]
    data = tree.data
    for _ in range(int(iterations)):
        src = probes_object @ R.transpose(0, 2, 1) + t[:, None, :]  # posed probe points (camera)
        d, j = tree.query(src.reshape(-1, 3), k=1, distance_upper_bound=reach)
        w = (d < reach).reshape(H, P).astype(np.float64)
        dst = data[np.minimum(j, len(data) - 1)].reshape(H, P, 3)
        nw = w.sum(axis=1)
        ok = nw >= 3
        if not ok.any():
            break
        nw = np.maximum(nw, 1.0)
        cp = (w[:, :, None] * src).sum(axis=1) / nw[:, None]
        cq = (w[:, :, None] * dst).sum(axis=1) / nw[:, None]
        M = (w[:, :, None] * (src - cp[:, None, :])).transpose(0, 2, 1) @ (dst - cq[:, None, :])
        U, _, Vt = np.linalg.svd(M)
        dR = Vt.transpose(0, 2, 1) @ U.transpose(0, 2, 1)
        neg = np.linalg.det(dR) < 0
        if neg.any():  # reflections: flip the axis of the smallest singular value
            Vt[neg, 2, :] *= -1
            dR[neg] = Vt[neg].transpose(0, 2, 1) @ U[neg].transpose(0, 2, 1)
        dt = cq - (dR @ cp[:, :, None])[:, :, 0]
        dR[~ok], dt[~ok] = np.eye(3), 0.0
        R, t = dR @ R, (dR @ t[:, :, None])[:, :, 0] + dt
    T[:, :3, :3], T[:, :3, 3] = R, t
    return T


@dataclass(frozen=True)
class ViewTable:
    """Per view of a database, what the batched hypotheses need: the view centroid ``(V, 3)``
    (view frame), the rotations taking each roll axis onto +z ``(V, 3, 3)`` (``axes[kind]``,
    kind ``view_ray`` / ``mean_normal``, see :func:`~posekit.recognition.describe.axis_rotation`),
    ``probes`` ``(V, P, 3)`` (object frame; views with fewer points repeat some)."""

    centroid: np.ndarray
    axes: dict[str, np.ndarray]
    probes: np.ndarray

    @classmethod
    def build(cls, view_clouds: list[tuple[np.ndarray, np.ndarray]], T_view_model: np.ndarray,
              n_probe: int) -> ViewTable:
        V = len(view_clouds)
        cen, probes = np.zeros((V, 3)), np.zeros((V, max(n_probe, 1), 3))
        axes = {"view_ray": np.zeros((V, 3, 3)), "mean_normal": np.zeros((V, 3, 3))}
        for v, (p, n) in enumerate(view_clouds):
            cen[v] = p.mean(axis=0)
            m = n[np.isfinite(n).all(axis=1)].mean(axis=0)
            for kind, rot in axes.items():
                rot[v] = axis_rotation(cen[v], m / np.linalg.norm(m), kind)
            sel = p[np.linspace(0, len(p) - 1, probes.shape[1]).round().astype(np.int64)]
            Ti = np.linalg.inv(T_view_model[v])
            probes[v] = sel @ Ti[:3, :3].T + Ti[:3, 3]
        return cls(cen, axes, probes)
