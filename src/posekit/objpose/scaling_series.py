"""Scaling Series (Petrovskaya & Khatib, T-RO 2011) over 6-D object poses, as design 003 §5.2.

The state is ``(t, R)``; a neighbourhood of radius ``delta`` is a ball in the 6-D tangent space
``u = (dt / translation_scale, rotvec / rotation_scale)``. Round ``n`` shrinks the ball by
``zoom = 2^(-1/6)`` (the volume halves), anneals the surface width ``eps`` geometrically from
``eps_initial`` to ``eps_final``, draws ``per_ball`` samples uniformly in the ball around each
surviving particle, weights them by the inlier-fraction likelihood (optionally tempered by
``tau = (delta/delta_final)^2`` as in the paper) and importance-resamples ``particles`` of them.
A final importance-sampling step at the target resolution, ``tau = 1`` and ``eps_final``
ranks the particles on all the points (not only the ``max_points`` subset); the best one is returned (the pipeline refines it by ICP).

Sensor-rate budget: the rounds score a voxel-stratified subset of ``max_points`` points
(:func:`~posekit.objpose.subsample.stratified_subset`, even over the visible surface), and the
series can stop early once the posterior has collapsed (``early_stop``): after
``min_rounds``, when every surviving particle lies within ``collapse_translation`` and
``collapse_rotation`` of the best one, the final step runs at once at the current ball. It is
off by default: on generated box scenes the particle set often collapses onto one particle
at a coarse resolution (systematic resampling of a peaked likelihood), and stopping there
raised the mean position error from 0.9 to 2.7 mm with no time saved (more restarts). Mesh models
look distances up in a precomputed field (:class:`~posekit.objpose.distance_field.DistanceField`).

Deviations (documented): the paper's likelihood is Gaussian in point-to-surface distance; here
it is the inlier fraction of the design. The even-density cover of the union of balls is
approximated by ``per_ball`` samples per resampled particle (duplicates thin naturally because
resampling keeps at most ``particles`` particles).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from posekit.geometry.so3 import so3_exp
from posekit.objpose.likelihood import FreeSpace, inlier_fractions, log_likelihood
from posekit.objpose.models import ObjectModel
from posekit.objpose.subsample import stratified_subset

__all__ = ["ScalingSeriesConfig", "ScalingSeriesResult", "scaling_series"]


@dataclass(frozen=True)
class ScalingSeriesConfig:
    """Settings of :func:`scaling_series` (lengths in m, angles in rad)."""

    initial_particles: int = 500     #: even cover of the initial region V0
    particles: int = 40              #: kept after each resampling
    per_ball: int = 6                #: samples drawn in each particle's delta-ball
    delta_final: float = 0.04        #: target resolution, in units of the initial radius
    translation_scale: float | None = None  #: m per unit radius; default: model radius
    rotation_scale: float = np.pi    #: rad per unit radius (pi: the whole of SO(3))
    eps_initial: float | None = None  #: default: 0.5 * model radius
    eps_final: float = 0.006
    mu: float = 1.0                  #: expected inlier fraction at the true pose
    sigma: float = 0.05
    temper: bool = False             #: also divide the log-likelihood by tau = (delta/delta*)^2
    max_points: int = 120            #: foreground points scored by the rounds (voxel-stratified subset)
    early_stop: bool = False         #: stop once the posterior has collapsed (off: see the module notes)
    collapse_translation: float = 0.004  #: m; the posterior has collapsed when every particle is this close ...
    collapse_rotation: float = 0.05      #: rad (3°); ... and this little turned from the best
    min_rounds: int = 8              #: rounds before the collapse test applies
    free_space_samples: int = 150    #: model samples checked against the depth image
    free_space_weight: float = 1.0   #: score = inlier fraction - weight * violation fraction


@dataclass(frozen=True, kw_only=True)
class ScalingSeriesResult:
    """Best particle ``T_camera_model`` (4, 4) with its inlier fraction at ``eps_final``;
    ``rounds`` run (fewer than the schedule's when the posterior collapsed: ``collapsed``)."""

    T_camera_model: np.ndarray
    inlier_fraction: float
    rounds: int
    evaluations: int
    particles_R: np.ndarray   #: (P, 3, 3) final particle set
    particles_t: np.ndarray   #: (P, 3)
    collapsed: bool = False


def _spread(R: np.ndarray, t: np.ndarray, best: int) -> tuple[float, float]:
    """Largest distance (m) and turn (rad) of a particle from particle ``best``."""
    rot = Rotation.from_matrix(np.swapaxes(R, 1, 2) @ R[best]).magnitude()
    return float(np.linalg.norm(t - t[best], axis=1).max()), float(rot.max())


def _ball(n: int, dim: int, rng: np.random.Generator) -> np.ndarray:
    g = rng.standard_normal((n, dim))
    g /= np.linalg.norm(g, axis=1, keepdims=True)
    return g * rng.uniform(size=(n, 1)) ** (1.0 / dim)


def _perturb(R: np.ndarray, t: np.ndarray, delta: float, per_ball: int, ts: float, rs: float,
             rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    u = _ball(len(R) * per_ball, 6, rng) * delta
    Rr = np.repeat(R, per_ball, axis=0)
    tr = np.repeat(t, per_ball, axis=0)
    dR = so3_exp(u[:, 3:] * rs)
    return dR @ Rr, tr + u[:, :3] * ts


def _systematic(weights: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    c = np.cumsum(weights)
    c[-1] = 1.0
    return np.searchsorted(c, (rng.uniform() + np.arange(n)) / n)


def _normalised(logw: np.ndarray) -> np.ndarray:
    w = np.exp(logw - logw.max())
    return w / w.sum()


def scaling_series(model: ObjectModel, points_camera: np.ndarray, t_initial: np.ndarray,
                   config: ScalingSeriesConfig | None = None, *, free_space: FreeSpace | None = None,
                   rng: np.random.Generator | None = None) -> ScalingSeriesResult:
    """Sample the 6-D pose of ``model`` that explains ``points_camera``.

    Parameters
    ----------
    points_camera
        ``(N, 3)`` foreground points (camera frame, m).
    t_initial
        ``(3,)`` rough object centre (camera frame, m); the initial region is the ball of
        radius ``translation_scale`` about it times the whole rotation group.
    free_space
        Optional depth-image check (:class:`~posekit.objpose.likelihood.FreeSpace`); the score
        is then ``r_eps - free_space_weight * violations`` in place of ``r_eps``.
    """
    cfg = config or ScalingSeriesConfig()
    rng = np.random.default_rng(0) if rng is None else rng
    z = z_all = np.asarray(points_camera, dtype=np.float64)
    if len(z) > cfg.max_points:
        z = z[stratified_subset(z, cfg.max_points, rng)]
    ts = cfg.translation_scale if cfg.translation_scale is not None else model.radius
    rs = cfg.rotation_scale
    eps0 = cfg.eps_initial if cfg.eps_initial is not None else 0.5 * model.radius
    eps1 = min(cfg.eps_final, eps0)
    zoom = 2.0 ** (-1.0 / 6.0)
    if free_space is not None:
        fs_pts, fs_nrm = model.sample_surface(cfg.free_space_samples, rng)

    def score(R: np.ndarray, t: np.ndarray, eps: float, pts: np.ndarray = z) -> np.ndarray:
        r = inlier_fractions(model, pts, R, t, eps)
        if free_space is not None:
            r = r - cfg.free_space_weight * free_space.violations(fs_pts, fs_nrm, R, t)
        return r

    rounds = max(1, int(np.ceil(6 * np.log2(1.0 / cfg.delta_final))))

    # X0: even-density cover of V0 (uniform rotations, uniform translations in the ball)
    R = Rotation.random(cfg.initial_particles, random_state=rng).as_matrix()
    t = np.asarray(t_initial, dtype=np.float64) + _ball(cfg.initial_particles, 3, rng) * ts
    evals = 0
    delta = 1.0
    collapsed = False
    n = 0
    for n in range(1, rounds + 1):
        delta *= zoom
        eps = eps0 * (eps1 / eps0) ** (n / rounds)
        if n > 1:
            R, t = _perturb(R, t, delta, cfg.per_ball, ts, rs, rng)
        r = score(R, t, eps)
        evals += len(R)
        logw = log_likelihood(r, cfg.mu, cfg.sigma)
        if cfg.temper:
            logw = logw / max(1.0, (delta / cfg.delta_final) ** 2)
        keep = _systematic(_normalised(logw), cfg.particles - 1, rng)
        best = int(np.argmax(logw))
        keep = np.concatenate([[best], keep])          # never lose the best hypothesis
        R, t = R[keep], t[keep]
        if cfg.early_stop and cfg.min_rounds <= n < rounds:
            dt, dr = _spread(R, t, 0)
            if dt < cfg.collapse_translation and dr < cfg.collapse_rotation:  # one mode left, within ICP's reach
                collapsed = True
                break
    # final importance sampling at the target resolution with tau = 1
    R, t = _perturb(R, t, delta, cfg.per_ball, ts, rs, rng)
    r = score(R, t, eps1, z_all)   # all points: small parts (a cup's rim) decide the last mm
    evals += len(R)
    best = int(np.argmax(r))
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R[best], t[best]
    order = np.argsort(-r)[: cfg.particles]
    return ScalingSeriesResult(T_camera_model=T, inlier_fraction=float(r[best]), rounds=n, evaluations=evals,
                               particles_R=R[order], particles_t=t[order], collapsed=collapsed)
