"""Particle swarm optimisation (Eberhart & Kennedy 1995), as in the service-robot design eq. 10-11.

Each particle ``i`` has a position ``x_i`` and a velocity ``V_i``; per iteration

``V_new = omega * V_old + c1 * rand1 * (pBest_i - x_i) + c2 * rand2 * (gBest - x_i)``  (10)
``x_new = x_old + V_new``                                                          (11)

with ``rand1, rand2`` uniform in [0, 1] per particle and dimension.  The swarm starts in a box
``x0 +- radius`` around a given initial guess (the design starts from the Covariance-Intersection
fused pose), particle 0 sits exactly at ``x0``, so the result is never worse than the start.
Velocities are clamped to ``velocity_clamp * radius`` and positions to the box.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from posekit.errors import ConfigError, DataError

__all__ = ["PsoConfig", "PsoResult", "pso_minimize"]


@dataclass(frozen=True)
class PsoConfig:
    """Swarm settings.

    Attributes
    ----------
    particles
        Swarm size.
    iterations
        Largest number of velocity updates.
    inertia
        ``omega`` of eq. 10.
    c1, c2
        Acceleration towards the particle's own best and the swarm's best.
    velocity_clamp
        Largest speed per dimension, as a fraction of the search radius.
    patience, tolerance
        Stop when the best cost improved by less than ``tolerance`` (relative) during ``patience``
        iterations.
    """

    particles: int = 40
    iterations: int = 80
    inertia: float = 0.7
    c1: float = 1.5
    c2: float = 1.5
    velocity_clamp: float = 0.5
    patience: int = 15
    tolerance: float = 1e-6

    def __post_init__(self) -> None:
        if self.particles < 2 or self.iterations < 1:
            raise ConfigError(f"need particles >= 2 and iterations >= 1, got {self.particles}, {self.iterations}")
        if not (0 <= self.inertia < 1.5 and self.c1 >= 0 and self.c2 >= 0):
            raise ConfigError(f"inertia/c1/c2 out of range: {self.inertia}, {self.c1}, {self.c2}")


@dataclass(frozen=True, kw_only=True)
class PsoResult:
    """Outcome of :func:`pso_minimize`.

    Attributes
    ----------
    x
        ``(D,)`` best position found.
    cost
        Its cost.
    initial_cost
        Cost at the initial guess.
    iterations
        Velocity updates performed.
    evaluations
        Cost evaluations (particles times (iterations + 1)).
    history
        ``(iterations + 1,)`` best cost after each iteration.
    """

    x: np.ndarray
    cost: float
    initial_cost: float
    iterations: int
    evaluations: int
    history: np.ndarray

    @property
    def improved(self) -> bool:
        return self.cost < self.initial_cost


def pso_minimize(cost: Callable[[np.ndarray], np.ndarray], x0: np.ndarray, radius: np.ndarray,
                 config: PsoConfig | None = None, rng: np.random.Generator | None = None) -> PsoResult:
    """Minimise ``cost`` over the box ``x0 +- radius`` with a particle swarm.

    Parameters
    ----------
    cost
        Vectorised cost: ``(P, D)`` positions -> ``(P,)`` costs (non-finite counts as +inf).
    x0
        ``(D,)`` initial guess.
    radius
        ``(D,)`` half-widths of the search box (> 0).
    config
        :class:`PsoConfig`.
    rng
        Random generator; ``np.random.default_rng(0)`` if ``None`` (reproducible).
    """
    cfg = config or PsoConfig()
    rng = rng if rng is not None else np.random.default_rng(0)
    x0 = np.asarray(x0, dtype=np.float64).ravel()
    radius = np.broadcast_to(np.asarray(radius, dtype=np.float64), x0.shape).copy()
    if not np.all(radius > 0):
        raise DataError(f"search radius must be > 0 in every dimension, got {radius}")
    lo, hi = x0 - radius, x0 + radius
    vmax = cfg.velocity_clamp * radius
    P, D = cfg.particles, x0.shape[0]

    def evaluate(x: np.ndarray) -> np.ndarray:
        f = np.asarray(cost(x), dtype=np.float64).reshape(P)
        return np.where(np.isfinite(f), f, np.inf)

    x = lo + rng.random((P, D)) * (hi - lo)
    x[0] = x0
    v = (rng.random((P, D)) * 2 - 1) * vmax
    f = evaluate(x)
    initial = float(f[0])
    pbest, pbest_f = x.copy(), f.copy()
    g = int(np.argmin(pbest_f))
    history = [float(pbest_f[g])]
    it = 0
    for it in range(1, cfg.iterations + 1):
        r1 = rng.random((P, D))
        r2 = rng.random((P, D))
        v = cfg.inertia * v + cfg.c1 * r1 * (pbest - x) + cfg.c2 * r2 * (pbest[g] - x)  # eq. 10
        np.clip(v, -vmax, vmax, out=v)
        x = np.clip(x + v, lo, hi)  # eq. 11
        f = evaluate(x)
        better = f < pbest_f
        pbest[better] = x[better]
        pbest_f[better] = f[better]
        g = int(np.argmin(pbest_f))
        history.append(float(pbest_f[g]))
        if it >= cfg.patience and (history[-1 - cfg.patience] - history[-1]
                                   <= cfg.tolerance * max(abs(history[-1]), 1e-12)):
            break
    return PsoResult(x=pbest[g].copy(), cost=float(pbest_f[g]), initial_cost=initial, iterations=it,
                     evaluations=P * (it + 1), history=np.array(history))
