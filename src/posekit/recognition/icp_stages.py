"""The ICP of the recognition pipeline: the coarse-to-fine refinement of one hypothesis
(:class:`HypothesisRefiner`) and the point-to-plane polish of scene points onto a fused model
(:class:`ModelPolisher`), both set up once per scene from :class:`RecognitionConfig`.

The refinement registers a training view's points (object frame) to the cluster in the stages
of ``icp.schedule`` (see :class:`~posekit.recognition.pipeline_config.IcpStageConfig`): the
probe stage with the full reach, every later one rejecting pairs beyond its own reach on the
same target; point-to-point stages run the lean loop of :mod:`.refine`, point-to-plane ones
:func:`posekit.registration.icp_3d`. The polish registers scene points (camera frame) onto
the fused model (object frame, its registration target built once per database).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import cKDTree

from posekit.config import load_config
from posekit.errors import ConfigError, ConvergenceError, DataError
from posekit.recognition.database import ViewDatabase, derived
from posekit.recognition.pipeline_config import IcpStageConfig, RecognitionConfig
from posekit.recognition.pose import transform
from posekit.recognition.refine import refine_point_to_point
from posekit.registration import IcpConfig, Target, build_target, icp_3d

__all__ = ["HypothesisRefiner", "ModelPolisher", "icp_config"]


def icp_config(max_distance: float, iterations: int, inlier: float, *, tolerance: float, min_pairs: int,
               normal_neighbors: int, metric: str = "point_to_plane") -> IcpConfig:
    """The :func:`~posekit.registration.icp_3d` settings of one recognition ICP stage: k-d
    tree pairs within ``max_distance`` (m), no robust kernel, no covariance, ``iterations``
    at most, ending when a step moves less than ``tolerance`` (m and rad)."""
    return load_config(IcpConfig, {
        "metric": metric,
        "search": {"backend": "kdtree", "max_distance": max_distance},
        "minimizer": {"kernel": "none"},
        "preprocess": {"min_points": min_pairs, "normal_neighbors": normal_neighbors},
        "convergence": {"max_iterations": iterations, "inlier_distance": inlier, "min_fitness": 0.0,
                        "translation_tol": tolerance, "rotation_tol": tolerance},
        "covariance": {"enabled": False},
    })


def _stage_configs(cfg: RecognitionConfig) -> tuple[IcpConfig, ...]:
    """The ICP configs of the coarse-to-fine stages: stage 0 (the probe) with the full reach,
    every later stage rejecting pairs beyond its own reach on the same target."""
    ic, inlier = cfg.icp, cfg.verification.inlier_distance
    factors = ic.schedule or (1.0,)
    if any(not f > 0 for f in factors):
        raise ConfigError(f"icp.schedule factors must be > 0, got {factors}")
    reach = ic.max_distance * max(factors)
    out = []
    for i, f in enumerate(factors):
        c = icp_config(reach, _stage_iterations(ic, i), inlier, metric=ic.probe_metric if i == 0 else ic.metric,
                       tolerance=ic.tolerance, min_pairs=ic.min_pairs, normal_neighbors=ic.normal_neighbors)
        if f * ic.max_distance < reach:
            c = replace(c, rejection=replace(c.rejection, kind="fixed", max_distance=f * ic.max_distance))
        out.append(c)
    return tuple(out)


def _stage_iterations(ic: IcpStageConfig, i: int) -> int:
    """Iterations of stage ``i``: the probe's own, the later stages sharing ``icp.iterations``."""
    n_later = max(len(ic.schedule or (1.0,)) - 1, 1)
    return ic.probe_iterations if i == 0 else max(ic.iterations // n_later, 1)


@dataclass(frozen=True, kw_only=True)
class HypothesisRefiner:
    """Coarse-to-fine ICP of hypotheses against a cluster (see the module notes).

    ``stages``: the :func:`~posekit.registration.icp_3d` settings per stage (stage 0 also
    the cluster's registration target's); ``icp``: the pipeline's ICP settings;
    ``check_distance`` (m) and ``min_close_fraction``: the probe stage's early rejection."""

    icp: IcpStageConfig
    stages: tuple[IcpConfig, ...]
    check_distance: float
    min_close_fraction: float

    @classmethod
    def from_config(cls, cfg: RecognitionConfig) -> HypothesisRefiner:
        """The refiner of ``cfg`` (raises :class:`ConfigError` for a non-positive schedule factor)."""
        ic, vc = cfg.icp, cfg.verification
        return cls(icp=ic, stages=_stage_configs(cfg), check_distance=ic.probe_check_factor * vc.inlier_distance,
                   min_close_fraction=ic.probe_min_inlier_factor * vc.min_inlier_fraction)

    def _point_to_point(self, i: int) -> bool:
        ic = self.icp
        return ic.metric == "point_to_point" and (i > 0 or ic.probe_metric == "point_to_point")

    def refine(self, source: np.ndarray, target: Target, tree: cKDTree, T0: np.ndarray) -> np.ndarray | None:
        """Refine ``T0`` (4, 4) moving ``source`` (object frame) onto the cluster (``target``,
        its registration target, and ``tree``, its k-d tree); ``None`` when the probe stage
        fails or leaves too few source points close to the cluster (early rejection)."""
        ic = self.icp
        T = T0
        for i, f in enumerate(ic.schedule or (1.0,)):
            if self._point_to_point(i):
                r = refine_point_to_point(source, tree, T, [(f * ic.max_distance, _stage_iterations(ic, i))],
                                          tolerance=ic.tolerance, min_pairs=ic.min_pairs)
                if not r.ok:
                    return None if i == 0 else T
                T = r.T_target_source
            else:
                try:
                    T = icp_3d(source, target, T, self.stages[i]).T_target_source
                except (DataError, ConvergenceError):
                    return None if i == 0 else T
            if i == 0 and not self._probe_keeps(source, tree, T):
                return None
        return T

    def _probe_keeps(self, source: np.ndarray, tree: cKDTree, T: np.ndarray) -> bool:
        d1, _ = tree.query(transform(T, source), k=1, distance_upper_bound=self.check_distance)
        return not np.isfinite(d1).mean() < self.min_close_fraction


def _polish_targets(db: ViewDatabase, config: IcpConfig) -> list[Target]:
    """Per object, the fused model as a registration target (object frame, with normals) for
    the point-to-plane polish, built once per database and settings (:func:`~.database.derived`):
    the scene is registered to the model, so no normals are estimated per cluster."""
    return derived(db, "polish_targets", (config.search.max_distance, config.preprocess.normal_neighbors),
                   lambda: [build_target(db.model_cloud(j)[0], "kdtree", dim=3, config=config)
                            for j in range(len(db.objects))])


@dataclass(frozen=True, kw_only=True)
class ModelPolisher:
    """Point-to-plane :func:`~posekit.registration.icp_3d` of scene points (camera frame) onto
    the fused model of an object (object frame): ``config`` its settings (pairs within
    ``icp.fine_max_distance``), ``targets`` the fused models as registration targets, at most
    ``max_points`` scene points (an even stride), at least ``min_points``."""

    config: IcpConfig
    targets: list[Target]
    max_points: int
    min_points: int

    @classmethod
    def from_config(cls, db: ViewDatabase, cfg: RecognitionConfig) -> ModelPolisher:
        ic = cfg.icp
        config = icp_config(ic.fine_max_distance, ic.fine_iterations, cfg.verification.inlier_distance,
                            tolerance=ic.tolerance, min_pairs=ic.min_pairs, normal_neighbors=ic.normal_neighbors)
        return cls(config=config, targets=_polish_targets(db, config), max_points=ic.fine_max_points,
                   min_points=ic.polish_min_points)

    def polish(self, points: np.ndarray, obj: int, T: np.ndarray) -> np.ndarray | None:
        """``T_camera_object`` of object ``obj`` after registering scene ``points`` onto its
        fused model from ``T``; ``None`` if it failed (too few points or pairs, no solution)."""
        if len(points) > self.max_points:
            points = points[:: int(np.ceil(len(points) / self.max_points))]
        if len(points) < self.min_points:
            return None
        try:
            r = icp_3d(points, self.targets[obj], np.linalg.inv(T), self.config)
        except (DataError, ConvergenceError):
            return None
        return np.linalg.inv(r.T_target_source) if r.n_pairs >= self.config.preprocess.min_points else None
