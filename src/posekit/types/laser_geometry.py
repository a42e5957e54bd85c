"""The mirrored laser: beam index ranges deflected up and down, and their virtual lasers.

A plane mirror at 45° in front of some beams of a 2D laser reflects them up (to the ceiling)
or down (to the floor).  Reflection makes each deflected beam a beam of a *virtual laser*: the
mirror image of the real one, at ``o_v = 2 (m·n) n`` with beam directions ``d = h − 2 (h·n) n``
(``m`` a point of the mirror plane, ``n`` its unit normal, ``h`` the undeflected direction, all
in the laser frame).  The endpoint of a deflected beam of measured range ``r`` is then exactly
``o_v + r d`` — the path length to the mirror is part of ``r``.

:class:`LaserGeometry` is part of every UAV log (:class:`~posekit.types.uav_log.UavLog`): the
simulator writes it, the log reader parses it and the estimator's altitude module and 2.5D
projection read it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from posekit.errors import ConfigError

__all__ = ["LaserGeometry", "MirrorConfig", "VirtualLaser"]


@dataclass(frozen=True)
class MirrorConfig:
    """A mirror deflecting beams ``first..last`` (inclusive) ``"up"`` or ``"down"``.

    ``distance`` is how far from the laser centre (m) the mirror plane crosses the central
    deflected beam.
    """

    first: int
    last: int
    direction: str  # "up" | "down"
    distance: float = 0.06


@dataclass(frozen=True, kw_only=True)
class VirtualLaser:
    """Beams of one mirror: ``indices (K,)``, ``origin (3,)`` and ``directions (K, 3)`` in the laser frame."""

    indices: NDArray[np.int64]
    origin: NDArray[np.float64]
    directions: NDArray[np.float64]

    def endpoints(self, ranges: NDArray[np.float64], mask: NDArray[np.bool_] | None = None) -> NDArray[np.float64]:
        """Endpoints of these beams in the laser frame.

        Parameters
        ----------
        ranges
            ``(K,)`` measured ranges (m) of the beams (or of the beams selected by ``mask``).
        mask
            ``(K,)`` selection of the beams the ranges belong to; ``None``: all of them.

        Returns
        -------
        NDArray[np.float64]
            ``(K, 3)`` endpoints (m).
        """
        directions = self.directions if mask is None else self.directions[mask]
        return self.origin + np.asarray(ranges)[..., None] * directions


@dataclass(frozen=True)
class LaserGeometry:
    """Beam layout of the mirrored laser and where it sits on the body.

    Parameters
    ----------
    n_beams, angle_min, angle_max
        Beam count and the angles (rad) of the first and last beam; counter-clockwise, 0 = x_laser.
    mirror_up, mirror_down
        The two mirrors (``None`` to have none).
    t_body_laser
        Translation (m) of the laser in the body (= IMU) frame; the laser is mounted level.
    max_range
        Maximum range (m); farther returns read ``+inf``.
    """

    n_beams: int = 541
    angle_min: float = -0.75 * np.pi
    angle_max: float = 0.75 * np.pi
    mirror_up: MirrorConfig | None = MirrorConfig(first=0, last=24, direction="up")
    mirror_down: MirrorConfig | None = MirrorConfig(first=516, last=540, direction="down")
    t_body_laser: tuple[float, float, float] = (0.0, 0.0, 0.08)
    max_range: float = 30.0

    def __post_init__(self) -> None:
        if self.n_beams < 10:
            raise ConfigError(f"laser needs at least 10 beams, got {self.n_beams}")
        ranges = []
        for mirror in (self.mirror_up, self.mirror_down):
            if mirror is None:
                continue
            if mirror.direction not in ("up", "down"):
                raise ConfigError(f"mirror direction must be 'up' or 'down', got {mirror.direction!r}")
            if not (0 <= mirror.first <= mirror.last < self.n_beams):
                raise ConfigError(
                    f"{mirror.direction} mirror beams {mirror.first}..{mirror.last} do not fit a laser of "
                    f"{self.n_beams} beams (valid indices 0..{self.n_beams - 1})")
            ranges.append((mirror.first, mirror.last))
        if len(ranges) == 2 and not (ranges[0][1] < ranges[1][0] or ranges[1][1] < ranges[0][0]):
            raise ConfigError(f"the two mirrors' beam ranges overlap: {ranges[0]} and {ranges[1]}")

    @property
    def angles(self) -> NDArray[np.float64]:
        """``(n_beams,)`` beam angles (rad) in the laser frame."""
        return np.linspace(self.angle_min, self.angle_max, self.n_beams)

    @property
    def T_body_laser(self) -> NDArray[np.float64]:
        """``(4, 4)`` pose of the laser in the body frame (level mounting)."""
        T = np.eye(4)
        T[:3, 3] = self.t_body_laser
        return T

    def horizontal_indices(self) -> NDArray[np.int64]:
        """Indices of the beams not deflected by a mirror."""
        mask = np.ones(self.n_beams, dtype=bool)
        for mirror in (self.mirror_up, self.mirror_down):
            if mirror is not None:
                mask[mirror.first:mirror.last + 1] = False
        return np.flatnonzero(mask)

    def virtual_laser(self, which: str) -> VirtualLaser | None:
        """The virtual laser of one mirror.

        Parameters
        ----------
        which
            ``"up"`` or ``"down"`` (anything but ``"up"`` reads as ``"down"``).

        Returns
        -------
        VirtualLaser | None
            Its beams, origin and directions in the laser frame; ``None`` without that mirror.
        """
        mirror = self.mirror_up if which == "up" else self.mirror_down
        if mirror is None:
            return None
        idx = np.arange(mirror.first, mirror.last + 1)
        a = self.angles[idx]
        h = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)
        a_c = 0.5 * (self.angles[mirror.first] + self.angles[mirror.last])
        u = np.array([np.cos(a_c), np.sin(a_c), 0.0])
        ez = np.array([0.0, 0.0, 1.0])
        n = u + ez if mirror.direction == "down" else u - ez
        n /= np.linalg.norm(n)
        m = mirror.distance * u
        origin = 2.0 * float(m @ n) * n
        d = h - 2.0 * (h @ n)[:, None] * n
        return VirtualLaser(indices=idx, origin=origin, directions=d)

    def rays_body(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Origins and unit directions ``(n_beams, 3)`` of every beam in the body frame."""
        a = self.angles
        origins = np.zeros((self.n_beams, 3))
        dirs = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)
        for which in ("up", "down"):
            v = self.virtual_laser(which)
            if v is not None:
                origins[v.indices] = v.origin
                dirs[v.indices] = v.directions
        return origins + np.asarray(self.t_body_laser), dirs
