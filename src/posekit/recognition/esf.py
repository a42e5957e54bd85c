"""Ensemble of Shape Functions (Wohlkinger & Vincze 2011), 640 bins, PCL's layout.

The cloud is centred on its centroid, scaled so the farthest point lies at radius 32 and
voxelised into a 64³ grid (index ``floor(x) + 32`` for x < 0, ``ceil(x) + 31`` otherwise, as
PCL); every point marks its voxel and the 26 neighbours. Random point triplets (``n_samples``,
20 000 as PCL, drawn from the given ``rng`` — PCL seeds with the clock, so it is not
reproducible) give, per triplet:

* D2: the three pair distances; each pair's 3-D line (DDA/Bresenham through the grid) is IN
  when at most one voxel on it is empty, OUT when at most 7 are occupied, otherwise MIX, and
  MIX also records the occupied ratio;
* A3: the three triangle angles in [0, π/2] (from ``|cos|`` as PCL), classified by the line
  of the opposite edge;
* D3: ``sqrt(area)``, OUT when the three lines hold ≤ 21 occupied voxels together, IN when
  fewer than 4 of their voxels are empty, otherwise MIX.

Blocks (64 bins each), in order, with PCL's weights: A3 in/out/mix, D3 in/out (×0.5 each),
D3 mix (×1), D2 in (×0.5), D2 out (×2), D2 mix (×2), D2 ratio (×1); the whole vector sums
to 1. Distances and areas are binned relative to their largest sampled value (scale
invariant, as PCL). Deviation: every A3 angle adds 1 (PCL adds a voxel-count weight).
"""

from __future__ import annotations

import numpy as np

from posekit.errors import DataError, DependencyError
from posekit.recognition.filters import finite_rows
from posekit.util.optional import require

__all__ = ["ESF_SIZE", "esf", "line_counts"]

ESF_SIZE = 640
_G = 64
_H = 32


def _grid(p: np.ndarray) -> np.ndarray:
    """Voxel coordinates (int, 0..63) of scaled points, PCL's rounding."""
    idx = np.where(p < 0, np.floor(p) + _H, np.ceil(p) + _H - 1)
    return np.clip(idx, 0, _G - 1).astype(np.int64)


def _occupancy(vox: np.ndarray) -> np.ndarray:
    occ = np.zeros((_G + 2, _G + 2, _G + 2), dtype=bool)
    v = vox + 1
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                occ[v[:, 0] + dx, v[:, 1] + dy, v[:, 2] + dz] = True
    return occ[1:-1, 1:-1, 1:-1]


_KERNELS: dict[str, object] = {}


def _kernel(name: str = "line_counts"):
    """A numba kernel of :mod:`._esf_kernels` (``line_counts`` or ``esf_histogram``), or
    ``None`` without numba (the numpy code runs instead)."""
    if name not in _KERNELS:
        try:
            require("numba", extra="fast", purpose="the compiled ESF line tracing")
        except DependencyError:
            _KERNELS[name] = None
        else:
            from posekit.recognition import _esf_kernels

            _KERNELS[name] = getattr(_esf_kernels, name)
    return _KERNELS[name]


def line_counts(occ: np.ndarray, a: np.ndarray, b: np.ndarray, *, engine: str = "auto",
                ) -> tuple[np.ndarray, np.ndarray]:
    """Occupied and total voxels on the 3-D DDA lines from voxels ``a`` to ``b`` ((M, 3) int)
    of the 64³ occupancy grid ``occ``. ``engine``: ``"numpy"``, ``"numba"`` (extra ``fast``)
    or ``"auto"`` (numba when it imports); both give identical counts."""
    k = _kernel() if engine in ("auto", "numba") else None
    if engine == "numba" and k is None:
        require("numba", extra="fast", purpose="the compiled ESF line tracing")
    if k is None:
        return _line_counts_numpy(occ, a, b)
    hits = np.empty(len(a), dtype=np.int64)
    total = np.empty(len(a), dtype=np.int64)
    k(np.ascontiguousarray(occ).ravel(), np.ascontiguousarray(a, dtype=np.int64),
      np.ascontiguousarray(b, dtype=np.int64), _G, hits, total)
    return hits, total


def _line_counts_numpy(occ: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`line_counts` in numpy: lines are processed in chunks of similar length (sorted)
    so the padding stays small."""
    occ_flat = occ.ravel()
    d = b - a
    steps = np.abs(d).max(axis=1)
    total = steps + 1
    hits = np.zeros(len(a), dtype=np.int64)
    order = np.argsort(steps, kind="stable")
    chunk = 4096
    for s0 in range(0, len(order), chunk):
        sel = order[s0:s0 + chunk]
        st = steps[sel]
        smax = int(st[-1])
        t = np.arange(smax + 1, dtype=np.float32)[None, :]
        frac = t / np.maximum(st, 1).astype(np.float32)[:, None]
        on = t <= st[:, None]
        flat = np.zeros(frac.shape, dtype=np.int32)
        for ax, mul in ((0, _G * _G), (1, _G), (2, 1)):
            coord = np.rint(a[sel, ax, None].astype(np.float32) + frac * d[sel, ax, None].astype(np.float32))
            flat += np.clip(coord, 0, _G - 1).astype(np.int32) * mul
        hits[sel] = (occ_flat[flat] & on).sum(axis=1)
    return hits, total


def _sq(d: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", d, d)


def esf(points: np.ndarray, *, n_samples: int = 20000, rng: np.random.Generator | None = None,
        engine: str = "auto") -> np.ndarray:
    """ESF of one object cluster.

    Parameters
    ----------
    points
        ``(N, 3)`` points (m, any frame), N ≥ 3, not all collinear.
    n_samples
        Triplets drawn.
    rng
        Random generator (default ``np.random.default_rng(0)``): same seed, same histogram.
    engine
        Line tracing and binning: ``"auto"`` (numba when installed, extra ``fast``),
        ``"numpy"`` or ``"numba"``; the histogram is the same with either.

    Returns
    -------
    ndarray
        ``(640,)`` float64 histogram summing to 1.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise DataError(f"esf needs (N, 3) points, got {pts.shape}")
    pts = pts[finite_rows(pts)]
    if len(pts) < 3:
        raise DataError(f"esf needs at least 3 finite points, got {len(pts)}")
    rng = rng if rng is not None else np.random.default_rng(0)
    c = pts - pts.mean(axis=0)
    r = np.linalg.norm(c, axis=1).max()
    if r == 0:
        raise DataError("esf: all points coincide")
    s = c * (_H / r)
    vox = _grid(s)
    occ = _occupancy(vox)
    # draw triplets, redraw degenerate ones (a few rounds; PCL redraws until valid)
    n = len(s)
    tri = np.zeros((0, 3), dtype=np.int64)
    length = np.zeros((0, 3))  # edge lengths: e0 = (1,2) opposite vertex 0, e1 = (0,2), e2 = (0,1)
    heron = np.zeros(0)
    for _ in range(20):
        need = n_samples - len(tri)
        if need <= 0:
            break
        cand = rng.integers(0, n, size=(int(need * 1.3) + 16, 3))
        cand = cand[(cand[:, 0] != cand[:, 1]) & (cand[:, 1] != cand[:, 2]) & (cand[:, 0] != cand[:, 2])]
        p0, p1, p2 = s[cand[:, 0]], s[cand[:, 1]], s[cand[:, 2]]
        ln = np.sqrt(np.stack([_sq(p1 - p2), _sq(p0 - p2), _sq(p0 - p1)], axis=1))
        hs = 0.5 * ln.sum(axis=1)
        her = hs * (hs - ln[:, 0]) * (hs - ln[:, 1]) * (hs - ln[:, 2])
        ok = her > 0.001
        tri = np.concatenate([tri, cand[ok]])[:n_samples]
        length = np.concatenate([length, ln[ok]])[:n_samples]
        heron = np.concatenate([heron, her[ok]])[:n_samples]
    if len(tri) < n_samples:
        raise DataError("esf: the points are (nearly) collinear; no valid triangles")
    m = len(tri)
    weights = np.array([1, 1, 1, 0.5, 0.5, 1.0, 0.5, 2.0, 2.0, 1.0])
    hist_kernel = _kernel("esf_histogram") if engine in ("auto", "numba") else None
    if engine == "numba" and hist_kernel is None:
        require("numba", extra="fast", purpose="the compiled ESF line tracing")
    if hist_kernel is not None:  # lines, classes and bins in one compiled pass (same counts)
        counts = np.zeros(ESF_SIZE, dtype=np.int64)
        hist_kernel(np.ascontiguousarray(occ).ravel(), vox, tri, np.ascontiguousarray(length), heron, _G, counts)
        out = (counts.reshape(10, 64).astype(np.float64) * weights[:, None]).ravel()
        return out / out.sum()
    # the three edges (1, 2), (0, 2), (0, 1), edge after edge: one gather each end
    va = vox[tri[:, [1, 0, 0]].T.ravel()]
    vb = vox[tri[:, [2, 2, 1]].T.ravel()]
    hits, tot = line_counts(occ, va, vb, engine=engine)
    occ_cnt, tot_cnt = hits.reshape(3, m).T, tot.reshape(3, m).T
    cls = np.where(occ_cnt >= tot_cnt - 1, 0, np.where(occ_cnt <= 7, 1, 2))  # 0 in, 1 out, 2 mix
    ratio = occ_cnt / tot_cnt
    # the angle at vertex k lies between the two edges other than e_k (law of cosines, |cos|)
    sq = length * length
    ang = np.empty((m, 3))
    for k in range(3):
        o1, o2 = [e for e in range(3) if e != k]
        cosang = np.abs(sq[:, o1] + sq[:, o2] - sq[:, k]) / np.maximum(2 * length[:, o1] * length[:, o2], 1e-12)
        ang[:, k] = np.arccos(np.clip(cosang, 0.0, 1.0))
    d3 = np.sqrt(np.sqrt(heron))  # sqrt(area), Heron's area
    occ3, tot3 = occ_cnt.sum(axis=1), tot_cnt.sum(axis=1)
    cls3 = np.where(occ3 <= 21, 1, np.where(tot3 - occ3 < 4, 0, 2))

    def b64(v: np.ndarray, vmax: float) -> np.ndarray:
        return np.clip(np.rint(v / vmax * 63).astype(np.int64), 0, 63) if vmax > 0 else np.zeros(len(v), int)

    rows = [cls.ravel() * 64 + b64(ang.ravel(), np.pi / 2),  # A3 in/out/mix by the opposite edge
            (3 + np.minimum(cls3, 2)) * 64 + b64(d3, d3.max()),  # D3 in/out/mix -> rows 3, 4, 5
            (6 + cls.ravel()) * 64 + b64(length.ravel(), length.max())]  # D2 in/out/mix -> rows 6, 7, 8
    mix = cls.ravel() == 2
    rows.append(9 * 64 + b64(ratio.ravel()[mix], 1.0))
    h = np.bincount(np.concatenate(rows), minlength=640).astype(np.float64).reshape(10, 64)
    out = (h * weights[:, None]).ravel()
    return out / out.sum()
