"""People walking through a floor-plan world: vertical cylinders the laser sees.

Each pedestrian walks from one random free cell to another in a straight line (only goals in
line of sight through the walkable cells are taken), at a walking speed drawn per leg, pausing
now and then; it stays on the storey it started on.  :func:`cylinder_hits` ray-casts them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from posekit.errors import DataError

__all__ = ["PedestrianConfig", "PedestrianTracks", "cylinder_hits", "walk_pedestrians"]


@dataclass(frozen=True)
class PedestrianConfig:
    """People per storey, walking speed range (m/s), body radius and height (m), pause (s)."""

    per_storey: int = 3
    speed: tuple[float, float] = (0.6, 1.3)
    radius: float = 0.22
    height: float = 1.75
    max_pause: float = 3.0


@dataclass(frozen=True, kw_only=True)
class PedestrianTracks:
    """Where each person is: ``t`` ``(N,)`` s, ``xy`` ``(N, P, 2)`` m, ``z_floor`` ``(P,)`` m."""

    t: NDArray[np.float64]
    xy: NDArray[np.float64]
    z_floor: NDArray[np.float64]
    radius: float
    height: float

    def at(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        """Positions ``(K, P, 2)`` at times ``t`` ``(K,)`` (linear interpolation)."""
        out = np.empty((len(t), self.xy.shape[1], 2))
        for p in range(self.xy.shape[1]):
            for c in range(2):
                out[:, p, c] = np.interp(t, self.t, self.xy[:, p, c])
        return out


def _line_free(walkable: NDArray[np.bool_], origin: NDArray[np.float64], res: float,
               a: NDArray[np.float64], b: NDArray[np.float64]) -> bool:
    n = max(int(np.hypot(*(b - a)) / (0.5 * res)), 1) + 1
    ij = np.floor((a + np.linspace(0, 1, n)[:, None] * (b - a) - origin) / res).astype(np.int64)
    ok = (ij[:, 0] >= 0) & (ij[:, 0] < walkable.shape[1]) & (ij[:, 1] >= 0) & (ij[:, 1] < walkable.shape[0])
    return bool(ok.all() and walkable[ij[:, 1], ij[:, 0]].all())


def walk_pedestrians(walkable: NDArray[np.bool_], origin_xy: NDArray[np.float64], resolution: float,
                     floors: list[float], duration: float, rng: np.random.Generator,
                     config: PedestrianConfig | None = None, dt: float = 0.1) -> PedestrianTracks:
    """Random straight walks on the ``walkable`` cells ``(ny, nx)`` of every storey in ``floors``.

    Raises
    ------
    DataError
        People are asked for but ``walkable`` has no walkable cell to put them on.
    """
    cfg = config or PedestrianConfig()
    rows, cols = np.nonzero(walkable)
    if len(rows) == 0 and floors and cfg.per_storey > 0:
        raise DataError(f"no walkable cell in the {walkable.shape[0]} x {walkable.shape[1]} grid for the "
                        f"{cfg.per_storey} pedestrian(s) per storey: use no pedestrians in this world")
    cells = origin_xy + (np.column_stack([cols, rows]) + 0.5) * resolution
    t = np.arange(0.0, duration + dt, dt)
    people = [(z, cells[rng.integers(len(cells))]) for z in floors for _ in range(cfg.per_storey)]
    xy = np.empty((len(t), len(people), 2))
    for p, (_, start) in enumerate(people):
        knots_t, knots_xy, here, now = [0.0], [start], start, 0.0
        while now < duration:
            goal = here
            for _ in range(20):
                cand = cells[rng.integers(len(cells))]
                if 1.0 < np.hypot(*(cand - here)) < 12.0 and _line_free(walkable, origin_xy, resolution, here, cand):
                    goal = cand
                    break
            now += max(np.hypot(*(goal - here)) / rng.uniform(*cfg.speed), 0.5)
            knots_t.append(now)
            knots_xy.append(goal)
            now += rng.uniform(0.0, cfg.max_pause)
            knots_t.append(now)
            knots_xy.append(goal)
            here = goal
        kt, kxy = np.array(knots_t), np.array(knots_xy)
        xy[:, p, 0] = np.interp(t, kt, kxy[:, 0])
        xy[:, p, 1] = np.interp(t, kt, kxy[:, 1])
    return PedestrianTracks(t=t, xy=xy, z_floor=np.array([z for z, _ in people]), radius=cfg.radius,
                            height=cfg.height)


def cylinder_hits(o: NDArray[np.float64], d: NDArray[np.float64], centres: NDArray[np.float64],
                  z_floor: NDArray[np.float64], radius: float, height: float) -> NDArray[np.float64]:
    """Distance along each ray ``(R,)`` to the first of its ``P`` vertical cylinders (``+inf``: none).

    Parameters
    ----------
    o, d
        ``(R, 3)`` ray origins (m) and unit directions.
    centres
        ``(R, P, 2)`` axis of each cylinder for each ray (m).
    z_floor
        ``(P,)`` foot height (m); each cylinder spans ``z_floor .. z_floor + height``.
    """
    rel = o[:, None, :2] - centres  # (R, P, 2)
    dxy = d[:, None, :2]
    a = (dxy**2).sum(axis=2)
    b = 2.0 * (rel * dxy).sum(axis=2)
    c = (rel**2).sum(axis=2) - radius**2
    disc = b**2 - 4 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        s = (-b - np.sqrt(disc)) / (2 * a)
    z = o[:, None, 2] + s * d[:, None, 2]
    ok = (disc > 0) & (a > 1e-12) & (s > 1e-6) & (z >= z_floor) & (z <= z_floor + height)
    return np.where(ok, s, np.inf).min(axis=1)
