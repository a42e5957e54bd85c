"""ICP steps 5–6 as one strategy per error metric: linearise the pairs, solve one update.

:func:`choose_metric_step` picks the strategy once, before the loop of
:func:`~posekit.registration.icp.register`; every iteration then calls its
:meth:`MetricStep.step` on the accepted pairs:

* :class:`ClosedFormPointToPoint` — point-to-point solved exactly (Umeyama/Kabsch), the robust
  kernel on the pair distance folded into the pair weights;
* :class:`GaussNewtonStep` — one robust Gauss–Newton step on the point-to-point,
  point-to-line (2D) or point-to-plane (3D) residuals, optionally restricted to the
  well-constrained directions (``degeneracy_ratio``);
* :class:`GicpStep` / :class:`CompiledGicpStep` — the GICP normal equations (numpy or the
  compiled kernel), robust kernel on the Mahalanobis error, and their solve.

Each strategy also gives the final per-pair error used for fitness and RMSE
(:meth:`MetricStep.final_errors`) and says whether the Censi covariance applies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from posekit.errors import ConfigError, DataError
from posekit.registration import compiled
from posekit.registration.config import MinimizerConfig
from posekit.registration.minimize import (
    apply_increment,
    closed_form_step,
    gauss_newton_step,
    kernel_weights,
    remap_degenerate,
)
from posekit.registration.pose_prior import PosePrior
from posekit.registration.residuals import gicp_normal_equations, linearize, pair_residuals

__all__ = [
    "ClosedFormPointToPoint",
    "CompiledGicpStep",
    "GaussNewtonStep",
    "GicpStep",
    "MetricStep",
    "Pairs",
    "StepResult",
    "choose_metric_step",
]

SINGULAR = "degenerate: singular normal equations (the pairs do not constrain the pose)"
NON_FINITE = "degenerate: non-finite update"
ZERO_WEIGHTS = "all pair weights are zero"


@dataclass(frozen=True, kw_only=True)
class Pairs:
    """The accepted pairs of one iteration.

    Attributes
    ----------
    moved
        ``(N, d)`` every source point moved into the target frame by the current pose.
    sel
        ``(K,)`` indices of the paired source points.
    j
        ``(K,)`` indices of their target partners (into the target's padded arrays).
    dist
        ``(K,)`` pair distances (m).
    p, q
        ``(K, d)`` the paired source points (moved) and target points (m).
    weights
        ``(K,)`` pair weights of step 3, or ``None`` (uniform).
    """

    moved: np.ndarray
    sel: np.ndarray
    j: np.ndarray
    dist: np.ndarray
    p: np.ndarray
    q: np.ndarray
    weights: np.ndarray | None


@dataclass(frozen=True, kw_only=True)
class StepResult:
    """One update of the pose.

    Attributes
    ----------
    T
        The updated pose (the input pose when ``failure`` is set).
    translation, rotation
        Size of the update (m, rad).
    cost
        The weighted cost of the pairs before the update.
    weights
        The pair weights the result keeps (with the kernel folded in for closed form).
    failure
        Why no update was possible (the loop stops, not converged); ``""`` otherwise.
    """

    T: np.ndarray
    translation: float = math.inf
    rotation: float = math.inf
    cost: float = math.inf
    weights: np.ndarray | None = None
    failure: str = ""


class MetricStep(Protocol):
    """One error metric with its minimiser (steps 5–6 of the ICP loop)."""

    metric: str
    """The metric's name as reported in ``IcpResult.metric``."""
    has_covariance: bool
    """Whether the Censi covariance is computed for this metric."""

    def step(self, T: np.ndarray, pairs: Pairs) -> StepResult:
        """Update ``T`` from the accepted ``pairs``."""
        ...

    def kept_weights(self, weights: np.ndarray | None, dist: np.ndarray) -> np.ndarray | None:
        """The pair weights a result keeps for its covariance, from the step-3 ``weights``."""
        ...

    def final_errors(self, p: np.ndarray, q: np.ndarray, j: np.ndarray) -> np.ndarray:
        """``(K,)`` scalar error of each final pair (for fitness and RMSE)."""
        ...


def _combine(weights: np.ndarray | None, kw: np.ndarray | None) -> np.ndarray | None:
    """Pair weights times kernel weights (``None`` means all 1)."""
    if kw is None:
        return weights
    return kw if weights is None else weights * kw


class ClosedFormPointToPoint:
    """Point-to-point solved in closed form; the kernel acts on the pair distance.

    Parameters
    ----------
    dim
        2 or 3.
    minimizer
        The kernel and its scale.
    """

    metric = "point_to_point"
    has_covariance = True

    def __init__(self, dim: int, minimizer: MinimizerConfig) -> None:
        self.dim = dim
        self.kernel = minimizer.kernel
        self.kernel_scale = minimizer.kernel_scale

    def kept_weights(self, weights: np.ndarray | None, dist: np.ndarray) -> np.ndarray | None:
        """Step-3 weights times the kernel weights of the pair distances."""
        return _combine(weights, kernel_weights(self.kernel, dist, self.kernel_scale))

    def step(self, T: np.ndarray, pairs: Pairs) -> StepResult:
        """The weighted Umeyama transform of the pairs, applied on the left of ``T``."""
        w = self.kept_weights(pairs.weights, pairs.dist)
        if w is not None and not w.sum() > 0:
            return StepResult(T=T, weights=w, failure=ZERO_WEIGHTS)
        d = self.dim
        ps, q = pairs.p, pairs.q
        step = closed_form_step(ps, q, w)
        dt = float(np.hypot.reduce(step[:d, d]))
        c = (np.trace(step[:d, :d]) - (d - 2)) / 2.0
        dr = math.acos(min(1.0, max(-1.0, c)))
        e2 = np.einsum("ij,ij->i", ps - q, ps - q)
        cost = float(e2.sum() if w is None else w @ e2)
        return StepResult(T=step @ T, translation=dt, rotation=dr, cost=cost, weights=w)

    def final_errors(self, p: np.ndarray, q: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Pair distances."""
        return pair_residuals("point_to_point", p, q, None)


class GaussNewtonStep:
    """One robust Gauss–Newton step on the stacked residuals of ``metric``.

    Parameters
    ----------
    metric
        ``point_to_point``, ``point_to_line`` (2D) or ``point_to_plane`` (3D).
    dim
        2 or 3.
    minimizer
        The kernel and its scale.
    target_normals
        The target's padded normals (line/plane metrics), else ``None``.
    scale
        ``(dof,)`` scaling of the Hessian to metres, for the degenerate-direction remap.
    remap_ratio
        ``ConvergenceConfig.degeneracy_ratio``; 0 takes the plain Gauss–Newton step.
    prior
        A Gaussian prior on the pose (3D) added to the normal equations, or ``None``.
    """

    has_covariance = True

    def __init__(self, metric: str, dim: int, minimizer: MinimizerConfig, target_normals: np.ndarray | None,
                 scale: np.ndarray, remap_ratio: float, prior: PosePrior | None = None) -> None:
        self.metric = metric
        self.dim = dim
        self.use_normals = metric != "point_to_point"
        self.kernel = minimizer.kernel
        self.kernel_scale = minimizer.kernel_scale
        self.target_normals = target_normals
        self.scale = scale
        self.remap_ratio = remap_ratio
        self.prior = prior

    def kept_weights(self, weights: np.ndarray | None, dist: np.ndarray) -> np.ndarray | None:
        """The step-3 weights (the kernel acts on the residuals, per iteration)."""
        return weights

    def _normals(self, j: np.ndarray) -> np.ndarray | None:
        """The target normals of the partners ``j`` (line/plane metrics), else ``None``."""
        if not self.use_normals:
            return None
        if self.target_normals is None:
            raise DataError(f"the {self.metric} metric needs the target's normals, got None")
        return self.target_normals.take(j, axis=0)

    def linearise(self, pairs: Pairs) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Residuals ``r (m,)``, Jacobian ``J (m, dof)`` and IRLS weights ``(m,)`` or ``None``."""
        r, J = linearize(self.metric, pairs.p, pairs.q, self._normals(pairs.j))
        w = pairs.weights
        ww = w if (w is None or self.use_normals) else np.repeat(w, self.dim)
        on = r if self.use_normals else np.repeat(pairs.dist, self.dim)
        kw = kernel_weights(self.kernel, on, self.kernel_scale)
        return r, J, _combine(ww, kw)

    def solve_step(self, r: np.ndarray, J: np.ndarray, w: np.ndarray | None,
                   T: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """The increment ``δ`` and the cost before it (with the prior's terms at ``T`` when set).

        Raises
        ------
        numpy.linalg.LinAlgError
            Singular normal equations.
        """
        if self.prior is not None and T is not None:
            Jw = J if w is None else J * w[:, None]
            Hp, gp, cost_p = self.prior.normal_terms(T)
            H, g = Jw.T @ J + Hp, Jw.T @ r + gp
            cost = float(r @ r if w is None else r @ (w * r)) + cost_p
            if self.remap_ratio > 0:
                delta, _ = remap_degenerate(H, g, self.scale, self.remap_ratio)
                return delta, cost
            return -np.linalg.solve(H, g), cost
        delta, H, g, cost = gauss_newton_step(r, J, w)
        if self.remap_ratio > 0:
            delta, _ = remap_degenerate(H, g, self.scale, self.remap_ratio)
        return delta, cost

    def step(self, T: np.ndarray, pairs: Pairs) -> StepResult:
        """Linearise, solve, apply the left increment."""
        r, J, ww = self.linearise(pairs)
        try:
            delta, cost = self.solve_step(r, J, ww, T)
        except np.linalg.LinAlgError:
            return StepResult(T=T, weights=pairs.weights, failure=SINGULAR)
        if not np.isfinite(delta).all():
            return StepResult(T=T, weights=pairs.weights, failure=NON_FINITE)
        d = self.dim
        dt = math.hypot(*delta[:d])
        dr = abs(float(delta[2])) if d == 2 else math.hypot(*delta[3:])
        return StepResult(T=apply_increment(T, delta), translation=dt, rotation=dr, cost=cost,
                          weights=pairs.weights)

    def final_errors(self, p: np.ndarray, q: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Distances (point-to-point) or signed normal distances."""
        return pair_residuals(self.metric, p, q, self._normals(j))


class GicpStep:
    """GICP (3D): the Mahalanobis normal equations of the pairs and their Newton step.

    Parameters
    ----------
    minimizer
        The kernel (on the Mahalanobis error) and its scale.
    source_covariances
        ``(N, 3, 3)`` plane-regularised covariances of the source points (source frame).
    target_covariances
        ``(M + 1, 3, 3)`` the target's padded covariances.
    target_normals, target_normal_ok
        The target's padded normals and normal flags (for the final errors).
    prior
        A Gaussian prior on the pose added to the normal equations, or ``None``.
    """

    metric = "gicp"
    has_covariance = False

    def __init__(self, minimizer: MinimizerConfig, source_covariances: np.ndarray,
                 target_covariances: np.ndarray, target_normals: np.ndarray,
                 target_normal_ok: np.ndarray, prior: PosePrior | None = None) -> None:
        self.kernel = minimizer.kernel
        self.kernel_scale = minimizer.kernel_scale
        self.C_src = source_covariances
        self.C_tgt = target_covariances
        self.target_normals = target_normals
        self.target_normal_ok = target_normal_ok
        self.prior = prior

    def kept_weights(self, weights: np.ndarray | None, dist: np.ndarray) -> np.ndarray | None:
        """The step-3 weights."""
        return weights

    def normal_equations(self, T: np.ndarray, pairs: Pairs) -> tuple[np.ndarray, np.ndarray, float]:
        """``(H, g, cost)``; a second pass with the kernel weights unless ``kernel == "none"``."""
        R = T[:3, :3]
        Cs = np.matmul(np.matmul(R, self.C_src[pairs.sel]), R.T)
        Ct = self.C_tgt.take(pairs.j, axis=0)
        w = pairs.weights
        H, g, cost, maha = gicp_normal_equations(pairs.p, pairs.q, Cs, Ct, w)
        if self.kernel != "none":
            kw = kernel_weights(self.kernel, maha, self.kernel_scale)  # Mahalanobis error, ~metres (C ~ I)
            H, g, cost, _ = gicp_normal_equations(pairs.p, pairs.q, Cs, Ct, kw if w is None else w * kw)
        return H, g, cost

    def step(self, T: np.ndarray, pairs: Pairs) -> StepResult:
        """Solve the normal equations, apply the left increment."""
        H, g, cost = self.normal_equations(T, pairs)
        if self.prior is not None:
            Hp, gp, cost_p = self.prior.normal_terms(T)
            H, g, cost = H + Hp, g + gp, cost + cost_p
        try:
            delta = -np.linalg.solve(H, g)
        except np.linalg.LinAlgError:
            return StepResult(T=T, weights=pairs.weights, failure=SINGULAR)
        return StepResult(T=apply_increment(T, delta), translation=math.hypot(*delta[:3]),
                          rotation=math.hypot(*delta[3:]), cost=cost, weights=pairs.weights)

    def final_errors(self, p: np.ndarray, q: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Normal distance where the partner has a plane, distance otherwise."""
        return np.where(self.target_normal_ok.take(j),
                        pair_residuals("point_to_plane", p, q, self.target_normals.take(j, axis=0)),
                        pair_residuals("point_to_point", p, q, None))


class CompiledGicpStep(GicpStep):
    """:class:`GicpStep` with the normal equations of the compiled kernel (same numbers to rounding).

    Parameters
    ----------
    target_points
        The target's padded points.
    **kwargs
        As :class:`GicpStep`.
    """

    def __init__(self, target_points: np.ndarray, **kwargs) -> None:
        super().__init__(**kwargs)
        self.target_points = target_points

    def normal_equations(self, T: np.ndarray, pairs: Pairs) -> tuple[np.ndarray, np.ndarray, float]:
        """The same normal equations in one compiled pass."""
        return compiled.gicp_normal_equations(pairs.moved, pairs.sel, pairs.j, self.target_points,
                                              self.C_src, self.C_tgt, T[:3, :3], pairs.weights, self.kernel,
                                              self.kernel_scale)


def choose_metric_step(metric: str, dim: int, minimizer: MinimizerConfig, *, source: np.ndarray, target,
                       source_covariances: np.ndarray | None, remap_ratio: float,
                       engine_compiled: bool, prior: PosePrior | None = None) -> MetricStep:
    """The strategy of ``metric`` (resolved, see :func:`.icp.register`) and ``minimizer.method``.

    Parameters
    ----------
    metric
        ``point_to_point``, ``point_to_line``, ``point_to_plane`` or ``gicp``.
    dim
        2 or 3.
    minimizer
        Method, kernel and kernel scale.
    source
        ``(N, d)`` preprocessed source points (their RMS range scales the degeneracy remap).
    target
        The :class:`~posekit.registration.target.Target`.
    source_covariances
        GICP: the source covariances; else ``None``.
    remap_ratio
        ``ConvergenceConfig.degeneracy_ratio``.
    engine_compiled
        Whether the numba engine runs (GICP normal equations).
    prior
        A Gaussian prior on the pose (3D Gauss–Newton and GICP only), or ``None``.

    Raises
    ------
    ConfigError
        A prior with the closed-form point-to-point minimiser or in 2D.
    """
    if prior is not None and (dim != 3 or (metric == "point_to_point" and minimizer.method in ("auto", "svd"))):
        raise ConfigError("a pose prior needs a 3D Gauss-Newton metric (point_to_plane, gicp, or "
                          "point_to_point with minimizer.method=gauss_newton)")
    if metric == "gicp":
        kwargs = {"minimizer": minimizer, "source_covariances": source_covariances,
                  "target_covariances": target.plane_covariances_ext, "target_normals": target.normals_ext,
                  "target_normal_ok": target.normal_ok_ext, "prior": prior}
        if engine_compiled:
            return CompiledGicpStep(target_points=target.points_ext, **kwargs)
        return GicpStep(**kwargs)
    if metric == "point_to_point" and minimizer.method in ("auto", "svd"):
        return ClosedFormPointToPoint(dim, minimizer)
    scale = np.ones(3 if dim == 2 else 6)
    scale[dim:] = 1.0 / max(math.sqrt(float(np.einsum("ij,ij->", source, source)) / len(source)), 1e-9)
    normals = None if metric == "point_to_point" else target.normals_ext
    return GaussNewtonStep(metric, dim, minimizer, normals, scale, remap_ratio, prior)
