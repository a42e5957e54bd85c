"""What a real Hokuyo UTM-30LX does to a range, beyond Gaussian noise.

Applied to the ideal ranges of one batch of scans (:func:`apply_laser_artefacts`), with what
each beam hit (:class:`~posekit.sim.raycast.RayHits`):

- **range noise** growing with distance and incidence: σ = σ₀ + k_r·r, divided by
  max(cos θ, cos_floor)^incidence_power (the UTM-30LX data sheet: ±30 mm to 10 m, ±50 mm to 30 m);
- **glass**: a beam hitting a glass panel gets no return (``+inf``, the max-range reading)
  unless it meets the pane nearly head-on, when the pane itself returns;
- **mixed pixels and beam divergence** at depth edges: where two neighbouring beams differ by
  more than ``edge_jump``, a beam's footprint straddles both surfaces; with probability
  ``mixed_pixel_rate`` it reads a range between them, else with ``divergence_rate`` the nearer one;
- **phantoms** (specular multipath): a few beams on walls met at a grazing angle read farther
  than the wall, as if through it.

Defaults are on for worlds from real floor plans (:func:`posekit.apps.uav_mission`), off for
the built-in ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from posekit.sim.raycast import HIT_GLASS, HIT_WALL

__all__ = ["LaserArtefacts", "apply_laser_artefacts"]


@dataclass(frozen=True)
class LaserArtefacts:
    """Artefact model of the laser (lengths in m, rates per beam).

    Attributes
    ----------
    sigma0, sigma_per_m
        Range noise σ = sigma0 + sigma_per_m · r.
    incidence_power, cos_floor
        σ is divided by max(cos θ, cos_floor) ** incidence_power.
    glass_return_cos
        A glass pane returns only when |cos θ| exceeds this (else ``+inf``).
    edge_jump
        Range difference (m) between neighbouring beams that makes a depth edge.
    mixed_pixel_rate, divergence_rate
        Chance that a beam at a depth edge reads a blend of both ranges / the nearer range.
    phantom_rate, phantom_max_cos
        Chance that a wall return met with |cos θ| below ``phantom_max_cos`` reads farther.
    phantom_extra
        (min, max) m added to a phantom's range.
    """

    sigma0: float = 0.01
    sigma_per_m: float = 0.0012
    incidence_power: float = 0.5
    cos_floor: float = 0.15
    glass_return_cos: float = 0.97
    edge_jump: float = 0.3
    mixed_pixel_rate: float = 0.3
    divergence_rate: float = 0.2
    phantom_rate: float = 0.02
    phantom_max_cos: float = 0.3
    phantom_extra: tuple[float, float] = (0.3, 2.0)


def _edges(r: NDArray[np.float64], jump: float) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """Beams at a depth edge ``(K, B)`` and the range of their farther-differing neighbour."""
    finite = np.where(np.isfinite(r), r, np.nan)
    left = np.full_like(finite, np.nan)
    right = np.full_like(finite, np.nan)
    left[:, 1:] = finite[:, :-1]
    right[:, :-1] = finite[:, 1:]
    with np.errstate(invalid="ignore"):
        dl = np.abs(left - finite)
        dr = np.abs(right - finite)
        use_left = np.nan_to_num(dl, nan=-1.0) >= np.nan_to_num(dr, nan=-1.0)
        other = np.where(use_left, left, right)
        edge = np.where(use_left, dl, dr) > jump
    return edge & np.isfinite(other), other


def apply_laser_artefacts(ranges: NDArray[np.float64], material: NDArray[np.int8], cos_incidence: NDArray[np.float64],
                          cfg: LaserArtefacts, rng: np.random.Generator, *,
                          horizontal: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Ranges ``(K, B)`` of ``K`` scans with the artefacts applied (the input is not changed).

    Parameters
    ----------
    ranges, material, cos_incidence
        ``(K, B)`` ideal ranges (m, ``+inf`` = nothing in range), what each beam hit and |cos θ|.
    horizontal
        ``(B,)`` the beams not deflected by a mirror (edges are looked for among neighbours of these).
    """
    r = ranges.astype(np.float64).copy()
    cos_i = np.clip(np.abs(cos_incidence), cfg.cos_floor, 1.0)
    # glass: no return unless nearly head-on
    glass = material == HIT_GLASS
    r[glass & (np.abs(cos_incidence) < cfg.glass_return_cos)] = np.inf
    # mixed pixels and divergence at depth edges (neighbouring horizontal beams only)
    h = np.flatnonzero(horizontal)
    rh = r[:, h]
    edge, other = _edges(rh, cfg.edge_jump)
    u = rng.random(rh.shape)
    mixed = edge & (u < cfg.mixed_pixel_rate)
    nearer = edge & ~mixed & (u < cfg.mixed_pixel_rate + cfg.divergence_rate)
    w = rng.random(rh.shape)
    rh = np.where(mixed, w * rh + (1.0 - w) * np.nan_to_num(other, nan=0.0), rh)
    rh = np.where(nearer, np.fmin(rh, other), rh)
    r[:, h] = rh
    # phantoms behind walls met at a grazing angle
    finite = np.isfinite(r)
    phantom = finite & (material == HIT_WALL) & (np.abs(cos_incidence) < cfg.phantom_max_cos) \
        & (rng.random(r.shape) < cfg.phantom_rate)
    r[phantom] += rng.uniform(*cfg.phantom_extra, size=int(phantom.sum()))
    # range noise growing with distance and incidence
    finite = np.isfinite(r)
    sigma = (cfg.sigma0 + cfg.sigma_per_m * r[finite]) / cos_i[finite] ** cfg.incidence_power
    r[finite] += rng.normal(0.0, 1.0, size=int(finite.sum())) * sigma
    return r
