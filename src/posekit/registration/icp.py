"""ICP step 7: the loop — the seven steps of the UAV design wired together.

1. preprocess both clouds (:mod:`.preprocess`), 2. match each source point to its nearest
target point (:mod:`.search_boxing`, :mod:`.search_kdtree`, :mod:`.search_brute`), 3. weight
the pairs (:mod:`.weighting`), 4. reject pairs (:mod:`.rejection`), 5. compute the error of
each pair (:mod:`.residuals`), 6. minimise (:mod:`.minimize`), 7. loop until a convergence
criterion holds; then the Censi covariance (:mod:`.covariance`). Steps 5–6 of each metric are
one strategy of :mod:`.metric_steps`, chosen once before the loop.

The numpy code here is the reference engine. With ``IcpConfig.engine`` resolving to numba
(extra ``fast``), the same loop for 2D point-to-line / point-to-point on a boxing target, its
end (fitness, covariance) and the GICP normal equations run as compiled kernels of
:mod:`.compiled`, giving the same answers to rounding.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from posekit.errors import ConfigError, DataError
from posekit.registration import compiled
from posekit.registration.compiled import use_compiled
from posekit.registration.config import ConvergenceConfig, IcpConfig
from posekit.registration.covariance import censi_covariance, inflate_degenerate
from posekit.registration.metric_steps import MetricStep, Pairs, StepResult, choose_metric_step
from posekit.registration.minimize import kernel_weights
from posekit.registration.pose_prior import PosePrior
from posekit.registration.preprocess import (
    angular_downsample,
    as_points,
    estimate_normals,
    range_gate,
    valid_points,
    voxel_downsample,
)
from posekit.registration.rejection import rejection_threshold
from posekit.registration.residuals import plane_covariances
from posekit.registration.result import IcpResult
from posekit.registration.target import Target, build_target
from posekit.registration.weighting import pair_weights

__all__ = ["icp_2d", "icp_3d", "register"]

log = logging.getLogger(__name__)

_SINGULAR_HESSIAN = "degenerate: singular Hessian at the solution"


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
           config: IcpConfig | None = None, *, rejection_sigma: float | None = None,
           prior: PosePrior | None = None) -> IcpResult:
    """Register a 3D cloud to a target cloud; as :func:`icp_2d` with ``(N, 3)`` points and a
    ``(4, 4)`` pose. The default metric is point-to-plane; set
    ``config.preprocess.voxel_size`` (e.g. 0.25 m for outdoor LiDAR) so normals are planar.

    ``prior`` (:class:`~posekit.registration.pose_prior.PosePrior`, Gauss–Newton metrics only)
    adds a Gaussian term on the pose to every step: the result is the MAP of the pairs and the
    prior (``None``: the pairs alone, unchanged).  The covariance and fitness remain the pairs'.
    """
    return register(points_source, target, T_target_source_init, config, dim=3, rejection_sigma=rejection_sigma,
                    prior=prior)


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
    if dim == 2:  # the same test in scalars (it runs once per registration: 40 Hz in the UAV pipeline)
        (a, b), (c, d) = R.tolist()
        off = max(abs(a * a + c * c - 1.0), abs(b * b + d * d - 1.0), abs(a * b + c * d))
        bad = off > 1e-6 or a * d - b * c < 0
    else:
        bad = bool(np.abs(R.T @ R - np.eye(dim)).max() > 1e-6 or np.linalg.det(R) < 0)
    if bad:
        raise DataError("T_target_source_init: the rotation block is not a rotation matrix")
    return T


def _prepare_source(points_source: Any, cfg: IcpConfig, dim: int, compiled: bool = False) -> np.ndarray:
    pre = cfg.preprocess
    src = valid_points(as_points(points_source, dim, name="source points"), name="source points")
    src = range_gate(src, pre.min_range, pre.max_range)
    src = angular_downsample(src, pre.angular_step)
    src = voxel_downsample(src, pre.voxel_size, compiled=compiled)
    if len(src) < pre.min_points:
        raise DataError(f"source has {len(src)} valid points after preprocessing, need at least {pre.min_points}")
    return np.ascontiguousarray(src)


@dataclass(frozen=True, kw_only=True)
class _Problem:
    """What every iteration of one registration reads: the source, the target's padded
    arrays (one padding row: the search's "no neighbour" index -1 or M reads it) and the
    settings of steps 2–4 and 7."""

    src: np.ndarray
    dim: int
    target: Target
    target_points: np.ndarray
    target_normals: np.ndarray | None
    usable: np.ndarray
    source_normals: np.ndarray | None
    cfg: IcpConfig
    plain_rejection: bool
    rejection_sigma: float | None
    cycle_tol: float
    count_weights: np.ndarray | None  # (M+1,) target-count pair weights (WeightingConfig.target_count_prior)


@dataclass(frozen=True, kw_only=True)
class _LoopOutcome:
    """How the loop ended: the last pose, the last accepted pairs and their kept weights."""

    T: np.ndarray
    converged: bool
    reason: str
    iterations: int
    sel: np.ndarray
    j: np.ndarray
    weights: np.ndarray | None


@dataclass(frozen=True, kw_only=True)
class _Quality:
    """The end of a registration: fitness, RMSE, covariance and the final verdict."""

    converged: bool
    reason: str
    fitness: float = 0.0
    rmse: float = math.inf
    covariance: np.ndarray | None = None
    hessian: np.ndarray | None = None
    degenerate: bool = False


class _StopRules:
    """Step 7: the stop rules after an update, with the state they remember."""

    def __init__(self, conv: ConvergenceConfig, cycle_tol: float) -> None:
        self.conv = conv
        self.cycle_tol = cycle_tol
        self.prev_cost = math.inf
        self.prev_pairs: np.ndarray | None = None
        self.history: list[np.ndarray] = []  # the last poses, to detect correspondence cycles

    def check(self, T: np.ndarray, step: StepResult, j: np.ndarray) -> str:
        """The reason to stop (converged) after ``step`` moved the pose to ``T``, else ``""``."""
        conv = self.conv
        ttol, rtol = conv.translation_tol, conv.rotation_tol
        dt, dr, cost = step.translation, step.rotation, step.cost
        if dt < ttol and dr < rtol:
            return "converged: update below tolerance"
        if (conv.relative_cost_tol > 0 and self.prev_pairs is not None and dt < 100 * ttol and dr < 100 * rtol
                and self.prev_cost - cost <= conv.relative_cost_tol * self.prev_cost
                and np.array_equal(self.prev_pairs, j)):
            return "converged: relative cost decrease below tolerance"
        # A pose seen 2-4 iterations ago again: the correspondences cycle; no iteration helps.
        size = max(dt, dr)
        if size < conv.max_oscillation and any(np.abs(T - back_T).max() < self.cycle_tol
                                               for back_T in self.history[:-1]):
            return f"converged: correspondences cycle (step {size:.2g})"
        self.prev_cost, self.prev_pairs = cost, j
        self.history.append(T)
        if len(self.history) > 4:
            self.history.pop(0)
        return ""


def _source_normals(src: np.ndarray, cfg: IcpConfig, gicp: bool,
                    engine_compiled: bool) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Source normals for ``normal_compatibility`` weights and the GICP source covariances."""
    if not (cfg.weighting.kind == "normal_compatibility" or gicp):
        return None, None
    src_normals, src_ok = estimate_normals(src, cfg.preprocess.normal_neighbors, cfg.preprocess.normal_radius,
                                           workers=cfg.search.workers, compiled=engine_compiled,
                                           keep_all=gicp)
    if not gicp:
        return src_normals, None
    # every point's covariance is plane-regularised about its PCA normal (Segal et al., as
    # small_gicp), planar or not; only points without neighbours keep an isotropic one
    C_src = plane_covariances(src_normals)
    if cfg.weighting.kind == "normal_compatibility":
        src_normals = np.where(src_ok[:, None], src_normals, 0.0)
    return src_normals, C_src


def _problem(src: np.ndarray, target: Target, cfg: IcpConfig, metric: str, dim: int,
             source_normals: np.ndarray | None, rejection_sigma: float | None) -> _Problem:
    use_normals = metric != "point_to_point"
    tn = target.normals_ext if use_normals or cfg.weighting.kind == "normal_compatibility" else None
    # GICP pairs every found point (its covariance stands in for the normal)
    usable = target.normal_ok_ext if use_normals and metric != "gicp" else target.found_ext
    rej = cfg.rejection
    conv = cfg.convergence
    plain = rej.kind == "none" or (rej.kind == "fixed" and rej.max_distance >= target.max_distance)
    return _Problem(src=src, dim=dim, target=target, target_points=target.points_ext, target_normals=tn,
                    usable=usable, source_normals=source_normals, cfg=cfg, plain_rejection=plain,
                    rejection_sigma=rejection_sigma,
                    cycle_tol=10.0 * min(conv.translation_tol, conv.rotation_tol),
                    count_weights=target.count_weights_ext(cfg.weighting.target_count_prior))


def _match(prob: _Problem, T: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Steps 2 and 4: move the source, find partners, reject; ``(moved, dist, sel, j)``."""
    d = prob.dim
    p = prob.src @ T[:d, :d].T + T[:d, d]
    dist, idx = prob.target.index.query_ext(p)
    keep = prob.usable[idx]
    if not prob.plain_rejection:
        th = rejection_threshold(prob.cfg.rejection, dist[keep], prob.target.max_distance,
                                 prob.rejection_sigma)
        keep &= dist <= th
    sel = np.flatnonzero(keep)
    return p, dist, sel, idx[sel]


def _pairs(prob: _Problem, T: np.ndarray, p: np.ndarray, dist: np.ndarray, sel: np.ndarray,
           j: np.ndarray) -> Pairs:
    """The accepted pairs with their step-3 weights."""
    d = prob.dim
    tn, src_normals = prob.target_normals, prob.source_normals
    w = None if prob.cfg.weighting.kind == "uniform" else pair_weights(
        prob.cfg.weighting, dist[sel], prob.target.max_distance,
        None if src_normals is None else src_normals[sel] @ T[:d, :d].T,
        None if tn is None else tn.take(j, axis=0))
    return Pairs(moved=p, sel=sel, j=j, dist=dist[sel], p=p[sel], q=prob.target_points.take(j, axis=0),
                 weights=_with_counts(w, prob.count_weights, j))


def _with_counts(w: np.ndarray | None, count_weights: np.ndarray | None, j: np.ndarray) -> np.ndarray | None:
    """The pair weights ``w`` times the target-count weights of the paired points ``j``."""
    if count_weights is None:
        return w
    cw = count_weights[j]
    return cw if w is None else w * cw


def _iterate(prob: _Problem, metric_step: MetricStep, T: np.ndarray) -> _LoopOutcome:
    """Steps 2–7, numpy: match, weight, reject, update, until a stop rule holds."""
    conv = prob.cfg.convergence
    rules = _StopRules(conv, prob.cycle_tol)
    w = None
    it = 0
    sel = j = np.empty(0, dtype=np.int64)
    for it in range(1, conv.max_iterations + 1):
        p, dist, sel, j = _match(prob, T)
        if len(sel) < conv.min_pairs:
            reason = f"too few pairs: {len(sel)} < {conv.min_pairs} within reach"
            return _LoopOutcome(T=T, converged=False, reason=reason, iterations=it, sel=sel, j=j, weights=w)
        step = metric_step.step(T, _pairs(prob, T, p, dist, sel, j))
        w = step.weights
        if step.failure:
            return _LoopOutcome(T=T, converged=False, reason=step.failure, iterations=it, sel=sel, j=j,
                                weights=w)
        T = step.T
        reason = rules.check(T, step, j)
        if reason:
            return _LoopOutcome(T=T, converged=True, reason=reason, iterations=it, sel=sel, j=j, weights=w)
    return _LoopOutcome(T=T, converged=False, reason=f"max_iterations ({conv.max_iterations}) reached",
                        iterations=it, sel=sel, j=j, weights=w)


def _iterate_compiled(prob: _Problem, metric_step: MetricStep, T: np.ndarray) -> _LoopOutcome:
    """Steps 2–7 as one compiled kernel (:func:`.compiled.icp_loop_2d`), the same loop."""
    cfg = prob.cfg
    T, code, it, step, dist, idx, keep = compiled.icp_loop_2d(
        prob.src, T, prob.target, cfg, metric_step.metric, prob.rejection_sigma, prob.plain_rejection,
        prob.cycle_tol, prob.count_weights)
    sel = np.flatnonzero(keep)
    j = idx[sel]
    converged, reason = compiled.stop_reason(compiled.kernels(required=True), code, step, len(sel), cfg)
    w = None
    if cfg.weighting.kind != "uniform":
        w = pair_weights(cfg.weighting, dist[sel], prob.target.max_distance)
    w = _with_counts(w, prob.count_weights, j)
    return _LoopOutcome(T=T, converged=converged, reason=reason, iterations=it, sel=sel, j=j,
                        weights=metric_step.kept_weights(w, dist[sel]))


def _fitness_verdict(converged: bool, reason: str, fitness: float,
                     conv: ConvergenceConfig) -> tuple[bool, str]:
    """A converged result with too few inliers is a wrong local minimum: not converged."""
    if converged and fitness < conv.min_fitness:
        return False, f"fitness {fitness:.3f} below min_fitness {conv.min_fitness} (after: {reason})"
    return converged, reason


def _inflate(covariance: np.ndarray, hessian: np.ndarray, length: float, prob: _Problem,
             reason: str) -> tuple[np.ndarray, bool, str]:
    """Covariance inflated along unobservable directions; ``(covariance, degenerate, reason)``."""
    ccfg = prob.cfg.covariance
    var = ccfg.degenerate_variance if ccfg.degenerate_variance is not None else prob.target.max_distance**2
    covariance, weak = inflate_degenerate(covariance, hessian, length, ccfg.degeneracy_ratio, var)
    if weak:
        reason += f"; degenerate: {weak} unobservable direction(s), covariance inflated"
        return covariance, True, reason
    return covariance, False, reason


def _finish_compiled_line(prob: _Problem, out: _LoopOutcome) -> _Quality:
    """Fitness, RMSE and Censi covariance of 2D point-to-line, compiled."""
    cfg = prob.cfg
    n_in, se2, length, state, cov_c, hess_c = compiled.finish_line_2d(
        prob.src, out.sel, out.j, out.T, prob.target, cfg, out.weights,
        out.converged and cfg.covariance.enabled)
    fitness = n_in / len(prob.src)
    rmse = math.sqrt(se2 / n_in) if n_in else math.inf
    converged, reason = _fitness_verdict(out.converged, out.reason, fitness, cfg.convergence)
    if state == 2:
        return _Quality(converged=False, reason=_SINGULAR_HESSIAN, fitness=fitness, rmse=rmse)
    if state == 1:
        covariance, degenerate, reason = _inflate(cov_c, hess_c, length, prob, reason)
        return _Quality(converged=converged, reason=reason, fitness=fitness, rmse=rmse, covariance=covariance,
                        hessian=hess_c, degenerate=degenerate)
    return _Quality(converged=converged, reason=reason, fitness=fitness, rmse=rmse)


def _finish(prob: _Problem, metric_step: MetricStep, out: _LoopOutcome) -> _Quality:
    """Fitness, RMSE (inliers of the final pairs) and, when converged, the Censi covariance."""
    cfg, d, sel, j = prob.cfg, prob.dim, out.sel, out.j
    R, t = out.T[:d, :d], out.T[:d, d]
    ps = prob.src[sel] @ R.T + t
    q = prob.target_points.take(j, axis=0)
    e = metric_step.final_errors(ps, q, j)
    inl = np.abs(e) <= cfg.convergence.inlier_distance
    n_in = int(inl.sum())
    fitness = n_in / len(prob.src)
    rmse = float(np.sqrt(np.mean(e[inl] ** 2))) if n_in else math.inf
    converged, reason = _fitness_verdict(out.converged, out.reason, fitness, cfg.convergence)
    if not (converged and cfg.covariance.enabled and metric_step.has_covariance):
        return _Quality(converged=converged, reason=reason, fitness=fitness, rmse=rmse)
    kernel, kscale = cfg.minimizer.kernel, cfg.minimizer.kernel_scale
    wc = out.weights
    if kernel != "none":
        kw = kernel_weights(kernel, e, kscale)
        wc = kw if wc is None else wc * kw
    tn = prob.target_normals  # set whenever the metric is not point-to-point (see _problem)
    nn = tn.take(j, axis=0) if metric_step.metric != "point_to_point" and tn is not None else None
    try:
        covariance, hessian = censi_covariance(metric_step.metric, ps, prob.src[sel], R, q, nn, j, wc,
                                               cfg.covariance.sigma, cfg.covariance.noise_model)
    except np.linalg.LinAlgError:
        return _Quality(converged=False, reason=_SINGULAR_HESSIAN, fitness=fitness, rmse=rmse)
    length = math.sqrt(float(np.mean(np.einsum("ij,ij->i", ps - t, ps - t))))
    covariance, degenerate, reason = _inflate(covariance, hessian, length, prob, reason)
    return _Quality(converged=converged, reason=reason, fitness=fitness, rmse=rmse, covariance=covariance,
                    hessian=hessian, degenerate=degenerate)


def _as_target(target: Any, dim: int, cfg: IcpConfig) -> Target:
    if not isinstance(target, Target):
        return build_target(target, dim=dim, config=cfg)
    if target.dim != dim:
        raise DataError(f"target was built for {target.dim}D points, registration is {dim}D")
    return target


def register(points_source: Any, target: Any, T_target_source_init: np.ndarray | None,
             config: IcpConfig | None, *, dim: int, rejection_sigma: float | None = None,
             prior: PosePrior | None = None) -> IcpResult:
    """The ICP loop for ``dim`` = 2 or 3 (use :func:`icp_2d` / :func:`icp_3d`).

    The metric's strategy (:func:`.metric_steps.choose_metric_step`) and the engine of the
    loop (numpy or the compiled 2D kernel) are chosen once; then the loop of steps 2–7 runs
    and the result is graded (fitness, RMSE, Censi covariance).
    """
    cfg = config or IcpConfig()
    metric = _metric(cfg, dim)
    T = _initial(T_target_source_init, dim)
    engine_compiled = use_compiled(cfg.engine)
    src = _prepare_source(points_source, cfg, dim, engine_compiled)
    target = _as_target(target, dim, cfg)
    if cfg.minimizer.method == "svd" and metric != "point_to_point":
        raise ConfigError("minimizer svd (closed form) solves point_to_point only; use gauss_newton")
    src_normals, C_src = _source_normals(src, cfg, metric == "gicp", engine_compiled)
    prob = _problem(src, target, cfg, metric, dim, src_normals, rejection_sigma)
    metric_step = choose_metric_step(metric, dim, cfg.minimizer, source=src, target=target,
                                     source_covariances=C_src, remap_ratio=cfg.convergence.degeneracy_ratio,
                                     engine_compiled=engine_compiled, prior=prior)
    fast = prior is None and engine_compiled and compiled.covers(cfg, metric, dim, target.backend)
    out = (_iterate_compiled if fast else _iterate)(prob, metric_step, T)
    ccfg = cfg.covariance
    if len(out.sel) == 0:
        quality = _Quality(converged=out.converged, reason=out.reason)
    elif fast and metric == "point_to_line" and (not ccfg.enabled or ccfg.noise_model in ("range", "isotropic")):
        quality = _finish_compiled_line(prob, out)
    else:
        quality = _finish(prob, metric_step, out)
    if not quality.converged:
        log.debug("ICP did not converge: %s", quality.reason)
    return IcpResult(T_target_source=out.T, converged=quality.converged, reason=quality.reason,
                     fitness=quality.fitness, rmse=quality.rmse, n_pairs=len(out.sel),
                     iterations=out.iterations, covariance=quality.covariance, hessian=quality.hessian,
                     metric=metric, degenerate=quality.degenerate)
