"""ICP step 7: the loop — the seven steps of the UAV design wired together.

1. preprocess both clouds (:mod:`.preprocess`), 2. match each source point to its nearest
target point (:mod:`.search_boxing`, :mod:`.search_kdtree`, :mod:`.search_brute`), 3. weight
the pairs (:mod:`.weighting`), 4. reject pairs (:mod:`.rejection`), 5. compute the error of
each pair (:mod:`.residuals`), 6. minimise (:mod:`.minimize`), 7. loop until a convergence
criterion holds; then the Censi covariance (:mod:`.covariance`).

The numpy code here is the reference engine. With ``IcpConfig.engine`` resolving to numba
(extra ``fast``), the same loop for 2D point-to-line / point-to-point on a boxing target, its
end (fitness, covariance) and the GICP normal equations run as compiled kernels of
:mod:`.compiled`, giving the same answers to rounding.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from posekit.errors import ConfigError, DataError
from posekit.registration import compiled
from posekit.registration.compiled import use_compiled
from posekit.registration.config import IcpConfig
from posekit.registration.covariance import censi_covariance, inflate_degenerate
from posekit.registration.minimize import (
    apply_increment,
    closed_form_step,
    gauss_newton_step,
    kernel_weights,
    remap_degenerate,
)
from posekit.registration.preprocess import (
    angular_downsample,
    as_points,
    estimate_normals,
    range_gate,
    valid_points,
    voxel_downsample,
)
from posekit.registration.rejection import rejection_threshold
from posekit.registration.residuals import gicp_normal_equations, linearize, pair_residuals, plane_covariances
from posekit.registration.result import IcpResult
from posekit.registration.target import Target, build_target
from posekit.registration.weighting import pair_weights

__all__ = ["icp_2d", "icp_3d", "register"]

log = logging.getLogger(__name__)


def icp_2d(points_source: Any, target: Any, T_target_source_init: np.ndarray | None = None,
           config: IcpConfig | None = None, *, rejection_sigma: float | None = None) -> IcpResult:
    """Register a planar scan to a target scan or map.

    Parameters
    ----------
    points_source
        ``(N, 2)`` source points in the source (sensor) frame (m), or a ``LaserScan``.
    target
        ``(M, 2)`` target points (target frame, m), a ``LaserScan``, or a :class:`Target`
        from :func:`build_target` (reused; its search settings win over ``config``).
    T_target_source_init
        ``(3, 3)`` initial guess of the source pose in the target frame; ``None``: identity.
    config
        Settings (default :class:`IcpConfig`: point-to-line, Gauss–Newton).
    rejection_sigma
        σ (m) for ``rejection.kind="adaptive"`` (from an
        :class:`~posekit.registration.rejection.AdaptiveThreshold`).

    Returns
    -------
    IcpResult
        ``T_target_source`` (3, 3); falsy with a ``reason`` when it did not converge.

    Raises
    ------
    DataError
        Wrong shapes, a non-finite or non-rigid initial guess, or fewer valid points than
        ``config.preprocess.min_points``.

    Example
    -------
    >>> import numpy as np
    >>> t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    >>> room = np.column_stack([4 * np.cos(t), 2 * np.sin(t)])
    >>> T = np.array([[np.cos(0.1), -np.sin(0.1), 0.2], [np.sin(0.1), np.cos(0.1), -0.1], [0, 0, 1]])
    >>> moved = (room - T[:2, 2]) @ T[:2, :2]   # room seen from pose T
    >>> res = icp_2d(moved, room)
    >>> bool(res), np.allclose(res.T_target_source, T, atol=1e-6)
    (True, True)
    """
    return register(points_source, target, T_target_source_init, config, dim=2, rejection_sigma=rejection_sigma)


def icp_3d(points_source: Any, target: Any, T_target_source_init: np.ndarray | None = None,
           config: IcpConfig | None = None, *, rejection_sigma: float | None = None) -> IcpResult:
    """Register a 3D cloud to a target cloud; as :func:`icp_2d` with ``(N, 3)`` points and a
    ``(4, 4)`` pose. The default metric is point-to-plane; set
    ``config.preprocess.voxel_size`` (e.g. 0.25 m for outdoor LiDAR) so normals are planar.
    """
    return register(points_source, target, T_target_source_init, config, dim=3, rejection_sigma=rejection_sigma)


def _metric(cfg: IcpConfig, dim: int) -> str:
    metric = cfg.metric
    if metric == "auto":
        return "point_to_line" if dim == 2 else "point_to_plane"
    if dim == 2 and metric == "point_to_plane":
        return "point_to_line"  # the same error in the plane
    if dim == 3 and metric == "point_to_line":
        raise ConfigError("metric point_to_line is the 2D error; use point_to_plane or point_to_point in 3D")
    if dim == 2 and metric == "gicp":
        raise ConfigError("metric gicp is implemented in 3D only; use point_to_line in 2D")
    return metric


def _initial(T0: np.ndarray | None, dim: int) -> np.ndarray:
    if T0 is None:
        return np.eye(dim + 1)
    T = np.array(T0, dtype=np.float64)
    if T.shape != (dim + 1, dim + 1):
        raise DataError(f"T_target_source_init: expected shape ({dim + 1}, {dim + 1}), got {T.shape}")
    if not np.isfinite(T).all():
        raise DataError("T_target_source_init contains NaN or Inf")
    R = T[:dim, :dim]
    if np.abs(R.T @ R - np.eye(dim)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise DataError("T_target_source_init: the rotation block is not a rotation matrix")
    return T


def _prepare_source(points_source: Any, cfg: IcpConfig, dim: int) -> np.ndarray:
    pre = cfg.preprocess
    src = valid_points(as_points(points_source, dim, name="source points"), name="source points")
    src = range_gate(src, pre.min_range, pre.max_range)
    src = angular_downsample(src, pre.angular_step)
    src = voxel_downsample(src, pre.voxel_size)
    if len(src) < pre.min_points:
        raise DataError(f"source has {len(src)} valid points after preprocessing, need at least {pre.min_points}")
    return np.ascontiguousarray(src)


def register(points_source: Any, target: Any, T_target_source_init: np.ndarray | None,
             config: IcpConfig | None, *, dim: int, rejection_sigma: float | None = None) -> IcpResult:
    """The ICP loop for ``dim`` = 2 or 3 (use :func:`icp_2d` / :func:`icp_3d`)."""
    cfg = config or IcpConfig()
    metric = _metric(cfg, dim)
    T = _initial(T_target_source_init, dim)
    src = _prepare_source(points_source, cfg, dim)
    if not isinstance(target, Target):
        target = build_target(target, dim=dim, config=cfg)
    elif target.dim != dim:
        raise DataError(f"target was built for {target.dim}D points, registration is {dim}D")
    conv = cfg.convergence
    engine_compiled = use_compiled(cfg.engine)
    use_normals = metric != "point_to_point"
    gicp = metric == "gicp"
    if cfg.minimizer.method == "svd" and metric != "point_to_point":
        raise ConfigError("minimizer svd (closed form) solves point_to_point only; use gauss_newton")
    closed_form = metric == "point_to_point" and cfg.minimizer.method in ("auto", "svd")
    # Target arrays with one padding row: the search's "no neighbour" index (-1 or M) reads it.
    tp = target.points_ext
    tn = None
    if use_normals or cfg.weighting.kind == "normal_compatibility":
        tn = target.normals_ext
    usable = target.normal_ok_ext if use_normals else target.found_ext
    src_normals = None
    if cfg.weighting.kind == "normal_compatibility" or gicp:
        src_normals, src_ok = estimate_normals(src, cfg.preprocess.normal_neighbors, cfg.preprocess.normal_radius,
                                               workers=cfg.search.workers, compiled=engine_compiled, keep_all=gicp)
    if gicp:
        # every point's covariance is plane-regularised about its PCA normal (Segal et al., as
        # small_gicp), planar or not; only points without neighbours keep an isotropic one
        C_src = plane_covariances(src_normals)
        if cfg.weighting.kind == "normal_compatibility":
            src_normals = np.where(src_ok[:, None], src_normals, 0.0)
        C_tgt = target.plane_covariances_ext
        usable = target.found_ext
    query = target.index.query_ext
    reach = target.max_distance
    rej = cfg.rejection
    plain_rejection = rej.kind == "none" or (rej.kind == "fixed" and rej.max_distance >= reach)
    kernel, kscale = cfg.minimizer.kernel, cfg.minimizer.kernel_scale
    plain_weights = cfg.weighting.kind == "uniform"
    ttol, rtol = conv.translation_tol, conv.rotation_tol
    cycle_tol = 10.0 * min(ttol, rtol)
    n_src = len(src)
    scale = np.ones(3 if dim == 2 else 6)
    scale[dim:] = 1.0 / max(math.sqrt(float(np.einsum("ij,ij->", src, src)) / n_src), 1e-9)
    remap_ratio = conv.degeneracy_ratio
    reason = ""
    converged = False
    sel = j = np.empty(0, dtype=np.int64)
    w = None
    prev_cost = math.inf
    prev_pairs: np.ndarray | None = None
    history: list[np.ndarray] = []  # the last poses, to detect correspondence cycles
    it = 0
    fast = engine_compiled and compiled.covers(cfg, metric, dim, target.backend)
    compiled_gicp = engine_compiled and gicp
    if fast:  # the same loop, compiled (posekit.registration.compiled)
        T, code, it, step, dist, idx, keep = compiled.icp_loop_2d(src, T, target, cfg, metric, rejection_sigma,
                                                                  plain_rejection, cycle_tol)
        sel = np.flatnonzero(keep)
        j = idx[sel]
        converged, reason = compiled.stop_reason(compiled.kernels(), code, step, len(sel), cfg)
        w = None if plain_weights else pair_weights(cfg.weighting, dist[sel], reach)
        if closed_form:
            kw = kernel_weights(kernel, dist[sel], kscale)
            if kw is not None:
                w = kw if w is None else w * kw
    else:
        for it in range(1, conv.max_iterations + 1):
            p = src @ T[:dim, :dim].T + T[:dim, dim]
            dist, idx = query(p)
            keep = usable[idx]
            if not plain_rejection:
                th = rejection_threshold(rej, dist[keep], reach, rejection_sigma)
                keep &= dist <= th
            sel = np.flatnonzero(keep)
            j = idx[sel]
            if len(sel) < conv.min_pairs:
                reason = f"too few pairs: {len(sel)} < {conv.min_pairs} within reach"
                break
            ps, q = p[sel], tp.take(j, axis=0)
            w = None if plain_weights else pair_weights(
                cfg.weighting, dist[sel], reach,
                None if src_normals is None else src_normals[sel] @ T[:dim, :dim].T,
                None if tn is None else tn.take(j, axis=0))
            if gicp:
                if compiled_gicp:  # the same normal equations, compiled
                    H, g, cost = compiled.gicp_normal_equations(p, sel, j, tp, C_src, C_tgt, T[:3, :3], w,
                                                                kernel, kscale)
                else:
                    R = T[:3, :3]
                    Cs = np.matmul(np.matmul(R, C_src[sel]), R.T)
                    H, g, cost, maha = gicp_normal_equations(ps, q, Cs, C_tgt.take(j, axis=0), w)
                    if kernel != "none":
                        kw = kernel_weights(kernel, maha, kscale)  # Mahalanobis error, ~metres (C ~ I)
                        H, g, cost, _ = gicp_normal_equations(ps, q, Cs, C_tgt.take(j, axis=0),
                                                              kw if w is None else w * kw)
                try:
                    delta = -np.linalg.solve(H, g)
                except np.linalg.LinAlgError:
                    reason = "degenerate: singular normal equations (the pairs do not constrain the pose)"
                    break
                T = apply_increment(T, delta)
                dt = math.hypot(*delta[:3])
                dr = math.hypot(*delta[3:])
            elif closed_form:
                kw = kernel_weights(kernel, dist[sel], kscale)
                if kw is not None:
                    w = kw if w is None else w * kw
                if w is not None and not w.sum() > 0:
                    reason = "all pair weights are zero"
                    break
                step = closed_form_step(ps, q, w)
                dt = float(np.hypot.reduce(step[:dim, dim]))
                c = (np.trace(step[:dim, :dim]) - (dim - 2)) / 2.0
                dr = math.acos(min(1.0, max(-1.0, c)))
                e2 = np.einsum("ij,ij->i", ps - q, ps - q)
                cost = float(e2.sum() if w is None else w @ e2)
                T = step @ T
            else:
                r, Jm = linearize(metric, ps, q, tn.take(j, axis=0) if use_normals else None)
                ww = w if (w is None or use_normals) else np.repeat(w, dim)
                kw = kernel_weights(kernel, r if use_normals else np.repeat(dist[sel], dim), kscale)
                if kw is not None:
                    ww = kw if ww is None else ww * kw
                try:
                    delta, H, g, cost = gauss_newton_step(r, Jm, ww)
                    if remap_ratio > 0:
                        delta, _ = remap_degenerate(H, g, scale, remap_ratio)
                except np.linalg.LinAlgError:
                    reason = "degenerate: singular normal equations (the pairs do not constrain the pose)"
                    break
                if not np.isfinite(delta).all():
                    reason = "degenerate: non-finite update"
                    break
                T = apply_increment(T, delta)
                dt = math.hypot(*delta[:dim])
                dr = abs(float(delta[2])) if dim == 2 else math.hypot(*delta[3:])
            if dt < ttol and dr < rtol:
                converged, reason = True, "converged: update below tolerance"
                break
            if (conv.relative_cost_tol > 0 and prev_pairs is not None and dt < 100 * ttol and dr < 100 * rtol
                    and prev_cost - cost <= conv.relative_cost_tol * prev_cost and np.array_equal(prev_pairs, j)):
                converged, reason = True, "converged: relative cost decrease below tolerance"
                break
            # A pose seen 2-4 iterations ago again: the correspondences cycle; no iteration helps.
            step = max(dt, dr)
            if step < conv.max_oscillation:
                for back_T in history[:-1]:
                    if np.abs(T - back_T).max() < cycle_tol:
                        converged, reason = True, f"converged: correspondences cycle (step {step:.2g})"
                        break
                if converged:
                    break
            prev_cost, prev_pairs = cost, j
            history.append(T)
            if len(history) > 4:
                history.pop(0)
        else:
            reason = f"max_iterations ({conv.max_iterations}) reached"
    n_pairs = len(sel)
    fitness = 0.0
    rmse = math.inf
    covariance = hessian = None
    degenerate = False
    ccfg = cfg.covariance
    if fast and metric == "point_to_line" and n_pairs >= 1 and (not ccfg.enabled or ccfg.noise_model == "range"):
        # the same end, compiled: fitness, RMSE, Censi covariance
        n_in, se2, length, state, cov_c, hess_c = compiled.finish_line_2d(
            src, sel, j, T, target, cfg, w, converged and ccfg.enabled)
        fitness = n_in / n_src
        rmse = math.sqrt(se2 / n_in) if n_in else math.inf
        if converged and fitness < conv.min_fitness:
            converged = False
            reason = f"fitness {fitness:.3f} below min_fitness {conv.min_fitness} (after: {reason})"
        if state == 2:
            converged = False
            reason = "degenerate: singular Hessian at the solution"
        elif state == 1:
            var = ccfg.degenerate_variance if ccfg.degenerate_variance is not None else reach**2
            covariance, weak = inflate_degenerate(cov_c, hess_c, length, ccfg.degeneracy_ratio, var)
            hessian = hess_c
            if weak:
                degenerate = True
                reason += f"; degenerate: {weak} unobservable direction(s), covariance inflated"
    elif n_pairs >= 1 and len(j) == n_pairs:
        R, t = T[:dim, :dim], T[:dim, dim]
        ps = src[sel] @ R.T + t
        q = tp.take(j, axis=0)
        nn = tn.take(j, axis=0) if use_normals else None
        if gicp:  # normal distance where the partner has a plane, distance otherwise
            e = np.where(target.normal_ok_ext.take(j), pair_residuals("point_to_plane", ps, q, tn.take(j, axis=0)),
                         pair_residuals("point_to_point", ps, q, None))
        else:
            e = pair_residuals(metric, ps, q, nn)
        inl = np.abs(e) <= conv.inlier_distance
        n_in = int(inl.sum())
        fitness = n_in / n_src
        rmse = float(np.sqrt(np.mean(e[inl] ** 2))) if n_in else math.inf
        if converged and fitness < conv.min_fitness:
            converged = False
            reason = f"fitness {fitness:.3f} below min_fitness {conv.min_fitness} (after: {reason})"
        if converged and cfg.covariance.enabled and not gicp:
            wc = w
            if kernel != "none":
                kw = kernel_weights(kernel, e, kscale)
                wc = kw if wc is None else wc * kw
            try:
                covariance, hessian = censi_covariance(metric, ps, src[sel], R, q, nn, j, wc,
                                                       cfg.covariance.sigma, cfg.covariance.noise_model)
            except np.linalg.LinAlgError:
                converged = False
                reason = "degenerate: singular Hessian at the solution"
            else:
                var = ccfg.degenerate_variance if ccfg.degenerate_variance is not None else reach**2
                length = math.sqrt(float(np.mean(np.einsum("ij,ij->i", ps - t, ps - t))))
                covariance, weak = inflate_degenerate(covariance, hessian, length, ccfg.degeneracy_ratio, var)
                if weak:
                    degenerate = True
                    reason += f"; degenerate: {weak} unobservable direction(s), covariance inflated"
    if not converged:
        log.debug("ICP did not converge: %s", reason)
    return IcpResult(T, converged, reason, fitness, rmse, n_pairs, it, covariance, hessian, metric, degenerate)
