"""SeqSLAM sequence matching (Milford & Wyeth, ICRA 2012) on any similarity matrix.

Input is a query × reference similarity matrix ``S`` ``(Q, R)`` (higher: more alike; NaN: not a
candidate, e.g. the recent images of a loop).  The steps of the paper:

1. **Difference matrix** ``D = −S`` (any decreasing map works: only differences within a
   query row are used after step 2).
2. **Local contrast normalisation**: each entry becomes ``(D − μ) / σ`` with ``μ`` and ``σ`` the
   mean and standard deviation of the query's differences to the references within
   ``± contrast_window`` of it, so every stretch of the route competes on equal terms.
3. **Trajectory search**: for query ``q`` and reference ``r`` the score is the mean normalised
   difference along a straight line through ``(q, r)`` covering ``length`` queries, with
   reference index advancing ``v`` frames per query frame for ``n_velocities`` velocities
   ``v ∈ [v_min, v_max]``; the best (lowest) velocity wins.  ``alignment="trailing"`` uses
   the ``length`` queries ending at ``q`` (online, as in the paper); ``"centered"`` the ones
   around ``q`` (offline, as sequence-matching evaluations do).  With ``reverse`` the negated
   velocities are searched too (a query traverse that runs the route the other way).  Lines are
   clipped at the ends of both sequences and skip NaN entries.

The result is again a similarity matrix (the negated trajectory score) of the same shape, so
the same metrics and the precision gate apply.  ``length`` 0 or 1 returns ``S`` unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import uniform_filter1d

from posekit.errors import ConfigError

__all__ = ["SeqSlamConfig", "contrast_normalise", "seqslam_similarity"]


@dataclass(frozen=True, kw_only=True)
class SeqSlamConfig:
    """SeqSLAM settings (frames).

    Attributes
    ----------
    length : queries in a sequence (0 or 1: off).
    v_min, v_max : reference frames per query frame, the range of velocities searched.
    n_velocities : velocities tried in that range (evenly spaced).
    contrast_window : half-width of the local contrast normalisation along the reference axis.
    alignment : ``"centered"`` (offline) or ``"trailing"`` (online) sequences.
    reverse : also search the negated velocities (the query traverse runs the route backwards).
    """

    length: int = 0
    v_min: float = 0.8
    v_max: float = 1.25
    n_velocities: int = 5
    contrast_window: int = 10
    alignment: Literal["centered", "trailing"] = "centered"
    reverse: bool = False

    def check(self) -> None:
        """Raise :class:`ConfigError` for settings that cannot work."""
        if self.length < 0 or self.n_velocities < 1 or self.contrast_window < 1:
            raise ConfigError(f"SeqSLAM length ≥ 0, n_velocities ≥ 1 and contrast_window ≥ 1 are needed, got {self}")
        if not 0 < self.v_min <= self.v_max:
            raise ConfigError(f"SeqSLAM needs 0 < v_min ≤ v_max, got {self.v_min}, {self.v_max}")
        if self.alignment not in ("centered", "trailing"):
            raise ConfigError(f"SeqSLAM alignment must be centered or trailing, got {self.alignment!r}")


def contrast_normalise(D: NDArray[np.float64], window: int) -> NDArray[np.float64]:
    """Local contrast normalisation of a difference matrix ``(Q, R)`` along the reference axis.

    NaN entries stay NaN and do not count in the local means.  ``σ`` is floored at 1e-3 of the
    matrix's overall standard deviation, so a window of (nearly) equal differences, e.g. a blank
    stretch of images, normalises to ≈ 0 instead of amplifying rounding noise.
    """
    valid = np.isfinite(D)
    filled = np.where(valid, D, 0.0)
    size = 2 * window + 1
    count = uniform_filter1d(valid.astype(np.float64), size, axis=1, mode="constant")
    total = uniform_filter1d(filled, size, axis=1, mode="constant")
    squares = uniform_filter1d(filled * filled, size, axis=1, mode="constant")
    with np.errstate(divide="ignore", invalid="ignore"):
        mean = total / count
        var = np.maximum(squares / count - mean * mean, 0.0)
    spread = float(np.std(D[valid])) if valid.any() else 0.0
    out = (D - mean) / np.maximum(np.sqrt(var), max(1e-3 * spread, 1e-12))
    return np.where(valid, out, np.nan)


def _offsets(cfg: SeqSlamConfig) -> NDArray[np.int64]:
    if cfg.alignment == "trailing":
        return np.arange(-(cfg.length - 1), 1)
    half = cfg.length // 2
    return np.arange(-half, cfg.length - half)


def seqslam_similarity(S: NDArray[np.float64], config: SeqSlamConfig | None = None) -> NDArray[np.float64]:
    """Sequence-matched similarity ``(Q, R)`` of the similarity matrix ``S`` ``(Q, R)`` (see module notes)."""
    cfg = config or SeqSlamConfig()
    cfg.check()
    S = np.asarray(S, dtype=np.float64)
    if S.ndim != 2:
        raise ConfigError(f"SeqSLAM needs a 2-D similarity matrix, got shape {S.shape}")
    if cfg.length <= 1:
        return S.copy()
    Dn = contrast_normalise(-S, cfg.contrast_window)
    n_q, n_r = Dn.shape
    valid = np.isfinite(Dn)
    filled = np.where(valid, Dn, 0.0)
    best = np.full((n_q, n_r), np.inf)
    velocities = np.linspace(cfg.v_min, cfg.v_max, cfg.n_velocities)
    if cfg.reverse:
        velocities = np.r_[velocities, -velocities]
    for v in velocities:
        total = np.zeros((n_q, n_r))
        count = np.zeros((n_q, n_r))
        for t in _offsets(cfg):
            s = round(float(v) * int(t))
            q0, q1 = max(0, -t), min(n_q, n_q - t)  # rows q with q + t inside
            r0, r1 = max(0, -s), min(n_r, n_r - s)
            if q1 <= q0 or r1 <= r0:
                continue
            total[q0:q1, r0:r1] += filled[q0 + t: q1 + t, r0 + s: r1 + s]
            count[q0:q1, r0:r1] += valid[q0 + t: q1 + t, r0 + s: r1 + s]
        with np.errstate(divide="ignore", invalid="ignore"):
            mean = np.where(count > 0, total / count, np.inf)
        best = np.minimum(best, mean)
    out = -best
    out[~np.isfinite(S) | ~np.isfinite(out)] = np.nan
    return out
