"""Numba kernels of the neighbour search and the PCA normals (optional extra ``fast``).

Imported through :mod:`.compiled`; each kernel repeats the numpy code it replaces so both
engines give the same answers (to rounding; ``tests/test_registration_compiled.py``):

* :func:`boxing_build` — the two passes of :class:`.search_boxing.BoxingIndex`, literally;
* :func:`boxing_query_2d` — :meth:`.search_boxing.BoxingIndex.query` (the first candidate in
  the numpy query's order attaining the smallest distance), visiting the 3×3 boxes centre
  first and skipping boxes farther than the best candidate;
* :func:`knn_boxing_2d` + :func:`pca_normals_2d` — :func:`.preprocess.estimate_normals` in
  2D without a radius: the k nearest neighbours from the 3×3 boxes (exact when the k-th lies
  within one box side, otherwise from all points), then the closed-form 2×2 PCA;
* :func:`knn_boxing_2d_rows`, :func:`match_voxel_sorted_2d`, :func:`mark_affected_2d`,
  :func:`mark_affected_rows_2d` — the
  update of a target's 2D normals after points were added and removed
  (:func:`.target.build_target` with ``previous``): which points kept their neighbours, and the
  neighbours of the others;
* :func:`pca_normals_3d` — the 3D PCA of :func:`.preprocess.estimate_normals` after the k-d
  tree query.

Kernels are compiled on first use and cached on disk (``cache=True``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# The 3x3x3 boxes (offsets along x, y, z), centre first, then by distance class.
_ORDER27 = np.array(sorted([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)],
                           key=lambda o: abs(o[0]) + abs(o[1]) + abs(o[2])), dtype=np.int64)
# The 3x3 boxes (row offset, column offset), centre first.
_ORDER9 = np.array([(0, 0), (0, -1), (0, 1), (-1, 0), (1, 0), (-1, -1), (-1, 1), (1, -1), (1, 1)], dtype=np.int64)


@njit(cache=True)
def _query_one(x, y, first, L2, ox, oy, size, stride0, hi0, hi1):
    """(d², k in L2) of the nearest candidate of point (x, y); k = -1 when no candidate.

    The 3×3 boxes are visited centre first and a box is skipped when its nearest edge is
    farther than the best candidate so far; among equal distances the smallest ``k`` wins,
    which is the first in the numpy query's candidate order (rows, then ``L2`` order).
    """
    fx = np.floor((x - ox) / size)
    fy = np.floor((y - oy) / size)
    if not (fx >= 1.0 and fy >= 1.0 and fx <= hi0 and fy <= hi1):  # also catches NaN
        return np.inf, -1
    bx, by = int(fx), int(fy)
    flat = bx * stride0 + by
    # squared distances to the lower / upper edge of the centre box along each axis
    gx_lo = x - (ox + bx * size)
    gx_hi = (ox + (bx + 1) * size) - x
    gy_lo = y - (oy + by * size)
    gy_hi = (oy + (by + 1) * size) - y
    best = np.inf
    bestk = -1
    for a in range(9):
        i = _ORDER9[a, 0]
        j = _ORDER9[a, 1]
        gx = 0.0 if i == 0 else (gx_lo if i < 0 else gx_hi)
        gy = 0.0 if j == 0 else (gy_lo if j < 0 else gy_hi)
        if gx * gx + gy * gy > best:
            continue
        box = flat + i * stride0 + j
        for k in range(first[box], first[box + 1]):
            dx = L2[k, 0] - x
            dy = L2[k, 1] - y
            d2 = dx * dx + dy * dy
            if d2 < best or (d2 == best and k < bestk):
                best = d2
                bestk = k
    return best, bestk


@njit(cache=True)
def boxing_query_2d(q, first, L2, order, ox, oy, size, stride0, hi0, hi1, max_d2, missing, dist, index):
    """Nearest target point within reach of each query; fills ``dist`` (inf) and ``index`` (``missing``)."""
    for i in range(q.shape[0]):
        best, k = _query_one(q[i, 0], q[i, 1], first, L2, ox, oy, size, stride0, hi0, hi1)
        if k >= 0 and best <= max_d2:
            dist[i] = math.sqrt(best)
            index[i] = order[k]
        else:
            dist[i] = np.inf
            index[i] = missing


@njit(cache=True)
def _insert(bd, bi, m, k, d2, c):
    """Insert candidate ``c`` at squared distance ``d2`` into the sorted buffers; new size."""
    if m == k and d2 >= bd[k - 1]:
        return m
    j = m if m < k else k - 1
    while j > 0 and bd[j - 1] > d2:
        bd[j] = bd[j - 1]
        bi[j] = bi[j - 1]
        j -= 1
    bd[j] = d2
    bi[j] = c
    return m + 1 if m < k else m


@njit(cache=True, inline="always")
def _knn_one(points, i, k, first, L2, ox, oy, size, stride0, bd, bi):
    """The k nearest candidates of point ``i`` into the sorted buffers ``bd`` (d²) / ``bi``
    (positions in ``L2``); returns how many were found (< k only when the cloud is smaller)."""
    lim = size * size
    x, y = points[i, 0], points[i, 1]
    bx = int(np.floor((x - ox) / size))
    by = int(np.floor((y - oy) / size))
    flat = bx * stride0 + by
    gx_lo = x - (ox + bx * size)
    gx_hi = (ox + (bx + 1) * size) - x
    gy_lo = y - (oy + by * size)
    gy_hi = (oy + (by + 1) * size) - y
    m = 0
    for a in range(9):
        ii = _ORDER9[a, 0]
        jj = _ORDER9[a, 1]
        gx = 0.0 if ii == 0 else (gx_lo if ii < 0 else gx_hi)
        gy = 0.0 if jj == 0 else (gy_lo if jj < 0 else gy_hi)
        if m == k and gx * gx + gy * gy > bd[k - 1]:
            continue
        box = flat + ii * stride0 + jj
        for c in range(first[box], first[box + 1]):
            dx = L2[c, 0] - x
            dy = L2[c, 1] - y
            m = _insert(bd, bi, m, k, dx * dx + dy * dy, c)
    if m < k or bd[k - 1] > lim:  # not provably exact: all points
        m = 0
        for c in range(L2.shape[0]):
            dx = L2[c, 0] - x
            dy = L2[c, 1] - y
            m = _insert(bd, bi, m, k, dx * dx + dy * dy, c)
    return m


@njit(cache=True)
def knn_boxing_2d(points, k, first, L2, order, ox, oy, size, stride0, hi0, hi1, idx):
    """k nearest neighbours (the point included) of every target point, sorted by distance.

    From the 3×3 boxes around the point (exact when the k-th is within one box side, since
    the block reaches at least one side in every direction); otherwise from all points.
    Fills ``idx (n, k)``.
    """
    n = points.shape[0]
    bd = np.empty(k)
    bi = np.empty(k, dtype=np.int64)
    for i in range(n):
        m = _knn_one(points, i, k, first, L2, ox, oy, size, stride0, bd, bi)
        for j in range(m):
            idx[i, j] = order[bi[j]]
        for j in range(m, k):
            idx[i, j] = i


@njit(cache=True)
def knn_boxing_2d_rows(points, rows, k, first, L2, order, ox, oy, size, stride0, idx, kth_d2):
    """:func:`knn_boxing_2d` for the points ``rows`` only (the same neighbours, in the same
    order): fills ``idx (len(rows), k)`` and ``kth_d2 (len(rows),)``, the squared distance of
    each point's k-th neighbour (``inf`` when the cloud has fewer than k points)."""
    bd = np.empty(k)
    bi = np.empty(k, dtype=np.int64)
    for r in range(rows.shape[0]):
        i = rows[r]
        m = _knn_one(points, i, k, first, L2, ox, oy, size, stride0, bd, bi)
        for j in range(m):
            idx[r, j] = order[bi[j]]
        for j in range(m, k):
            idx[r, j] = i
        kth_d2[r] = bd[k - 1] if m == k else np.inf


@njit(cache=True)
def match_voxel_sorted_2d(old, new, inv_size, old_of_new):
    """Pair the points of two clouds sorted by voxel (x-major, as ``voxel_downsample`` writes
    them, voxel side ``1 / inv_size``): ``old_of_new[j]`` is the row of ``old`` with exactly the
    coordinates of ``new[j]`` in the same voxel, ``-1`` when there is none. One merge pass; an
    unsorted input only pairs fewer points (every pair found is exact)."""
    n_old = old.shape[0]
    i = 0
    for j in range(new.shape[0]):
        x, y = new[j, 0], new[j, 1]
        kx, ky = np.floor(x * inv_size), np.floor(y * inv_size)
        old_of_new[j] = -1
        while i < n_old:
            ax, ay = np.floor(old[i, 0] * inv_size), np.floor(old[i, 1] * inv_size)
            if ax < kx or (ax == kx and ay < ky):
                i += 1  # a voxel of old that new does not hold
            else:
                break
        if i < n_old and old[i, 0] == x and old[i, 1] == y:
            old_of_new[j] = i
            i += 1


@njit(cache=True)
def mark_affected_2d(changed, kth_d2, first, L2, order, ox, oy, size, stride0, affected):
    """Set ``affected[i]`` for every point ``i`` of the grid with a point of ``changed``
    ``(c, 2)`` (added or removed points) within its k-th-neighbour distance
    (``|c - p_i|² <= kth_d2[i]``), searched in the 3×3 boxes around each changed point; exact
    for the points whose k-th neighbour lies within one box side (the caller marks the rest)."""
    shape0 = (first.shape[0] - 1) // stride0
    for c in range(changed.shape[0]):
        x, y = changed[c, 0], changed[c, 1]
        fx = np.floor((x - ox) / size)
        fy = np.floor((y - oy) / size)
        if not (fx >= -1.0 and fy >= -1.0 and fx <= shape0 and fy <= stride0):
            continue  # more than one box outside the grid: no point within one box side
        bx, by = int(fx), int(fy)
        for ii in range(bx - 1, bx + 2):
            if ii < 0 or ii >= shape0:
                continue
            for jj in range(by - 1, by + 2):
                if jj < 0 or jj >= stride0:
                    continue
                box = ii * stride0 + jj
                for t in range(first[box], first[box + 1]):
                    o = order[t]
                    if affected[o]:
                        continue
                    dx = L2[t, 0] - x
                    dy = L2[t, 1] - y
                    if dx * dx + dy * dy <= kth_d2[o]:
                        affected[o] = True


@njit(cache=True)
def mark_affected_rows_2d(points, rows, changed, kth_d2, affected):
    """:func:`mark_affected_2d` for the points ``rows`` (those whose k-th neighbour lies beyond
    one box side), by testing every changed point."""
    for r in range(rows.shape[0]):
        i = rows[r]
        x, y = points[i, 0], points[i, 1]
        lim = kth_d2[i]
        for c in range(changed.shape[0]):
            dx = x - changed[c, 0]
            dy = y - changed[c, 1]
            if dx * dx + dy * dy <= lim:
                affected[i] = True
                break


@njit(cache=True)
def pca_normals_2d(points, idx, normals, ok):
    """Closed-form 2×2 PCA normals from neighbour indices ``idx (n, k)`` (as estimate_normals)."""
    n, k = idx.shape
    cx = np.empty(k)
    cy = np.empty(k)
    for i in range(n):
        mx = 0.0
        my = 0.0
        for j in range(k):
            cx[j] = points[idx[i, j], 0]
            cy[j] = points[idx[i, j], 1]
            mx += cx[j]
            my += cy[j]
        mx /= k
        my /= k
        sxx = 0.0
        syy = 0.0
        sxy = 0.0
        for j in range(k):
            a = cx[j] - mx
            b = cy[j] - my
            sxx += a * a
            syy += b * b
            sxy += a * b
        half_tr = 0.5 * (sxx + syy)
        rad = math.hypot(0.5 * (sxx - syy), sxy)
        lam_max = half_tr + rad
        lam_min = half_tr - rad
        phi = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
        good = k >= 2 and lam_min <= 0.3 * lam_max and lam_max > 0
        ok[i] = good
        if good:
            normals[i, 0] = -math.sin(phi)
            normals[i, 1] = math.cos(phi)
        else:
            normals[i, 0] = 0.0
            normals[i, 1] = 0.0


@njit(cache=True)
def boxing_build(pts, origin, size, strides, ncell):
    """The two passes of Chetverikov's boxing (search_boxing's docstring), literally.

    Pass 1 counts the points per box (``B``) and fills the index of each box's first point
    (``I``, here ``first`` with a sentinel); pass 2 zeroes ``B`` and writes each point into
    ``L2[I + B]``. Returns ``(B, first, order, L2)`` (flat ``B``; ``L2 = pts[order]``).
    """
    n, d = pts.shape
    box = np.empty(n, dtype=np.int64)
    B = np.zeros(ncell, dtype=np.int64)
    for i in range(n):
        flat = 0
        for a in range(d):
            flat += int(np.floor((pts[i, a] - origin[a]) / size)) * strides[a]
        box[i] = flat
        B[flat] += 1
    first = np.zeros(ncell + 1, dtype=np.int64)
    for c in range(ncell):
        first[c + 1] = first[c] + B[c]
    B[:] = 0
    order = np.empty(n, dtype=np.int64)
    L2 = np.empty((n, d))
    for i in range(n):
        c = box[i]
        k = first[c] + B[c]
        B[c] += 1
        order[k] = i
        for a in range(d):
            L2[k, a] = pts[i, a]
    return B, first, order, L2


@njit(cache=True)
def pca_normals_3d(points, idx, normals, ok, keep_all):
    """preprocess.estimate_normals in 3D without a radius, after the neighbour query: the
    closed-form eigen-decomposition of each 3×3 scatter matrix (_smallest_eigen_sym3) and the
    planarity test, from neighbour indices ``idx (n, k)`` (``keep_all``: the normal of every
    point, also where the test fails)."""
    n, k = idx.shape
    c = np.empty((k, 3))
    for i in range(n):
        m0 = m1 = m2 = 0.0
        for j in range(k):
            for a in range(3):
                c[j, a] = points[idx[i, j], a]
            m0 += c[j, 0]
            m1 += c[j, 1]
            m2 += c[j, 2]
        m0 /= k
        m1 /= k
        m2 /= k
        a00 = a11 = a22 = a01 = a02 = a12 = 0.0
        for j in range(k):
            x, y, z = c[j, 0] - m0, c[j, 1] - m1, c[j, 2] - m2
            a00 += x * x
            a11 += y * y
            a22 += z * z
            a01 += x * y
            a02 += x * z
            a12 += y * z
        q = (a00 + a11 + a22) / 3.0
        p1 = a01 * a01 + a02 * a02 + a12 * a12
        b00, b11, b22 = a00 - q, a11 - q, a22 - q
        p = math.sqrt((b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1) / 6.0)
        safe = p if p > 0 else 1.0
        det = b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02) + a02 * (a01 * a12 - b11 * a02)
        r = min(max(det / (2.0 * safe**3), -1.0), 1.0)
        phi = math.acos(r) / 3.0
        lmax = q + 2.0 * p * math.cos(phi)
        lmin = q + 2.0 * p * math.cos(phi + 2.0 * np.pi / 3.0)
        lmid = 3.0 * q - lmax - lmin
        good = k >= 3 and lmin * 3.0 <= lmid and lmid >= 1e-4 * lmax and lmax > 0
        ok[i] = good
        if not good and not (keep_all and k >= 3):
            normals[i, 0] = normals[i, 1] = normals[i, 2] = 0.0
            continue
        d0, d1, d2 = a00 - lmin, a11 - lmin, a22 - lmin
        c01x, c01y, c01z = a01 * a12 - a02 * d1, a02 * a01 - d0 * a12, d0 * d1 - a01 * a01
        c02x, c02y, c02z = a01 * d2 - a02 * a12, a02 * a02 - d0 * d2, d0 * a12 - a01 * a02
        c12x, c12y, c12z = d1 * d2 - a12 * a12, a12 * a02 - a01 * d2, a01 * a12 - d1 * a02
        n01 = c01x**2 + c01y**2 + c01z**2
        n02 = c02x**2 + c02y**2 + c02z**2
        n12 = c12x**2 + c12y**2 + c12z**2
        vx, vy, vz, best = c01x, c01y, c01z, n01
        if n02 > n01:
            vx, vy, vz, best = c02x, c02y, c02z, n02
        if n12 > best:
            vx, vy, vz, best = c12x, c12y, c12z, n12
        inv = 1.0 / math.sqrt(max(best, 1e-300))
        normals[i, 0] = vx * inv
        normals[i, 1] = vy * inv
        normals[i, 2] = vz * inv


@njit(cache=True)
def boxing_query_3d(q, first, L2, order, origin, size, strides, hi, max_d2, missing, dist, index):
    """:meth:`.search_boxing.BoxingIndex.query` in 3D (the 3×3×3 boxes), as
    :func:`boxing_query_2d`: centre box first, boxes farther than the best candidate skipped,
    the smallest ``L2`` index winning among equal distances (the numpy query's order)."""
    for n in range(q.shape[0]):
        x, y, z = q[n, 0], q[n, 1], q[n, 2]
        fx = np.floor((x - origin[0]) / size)
        fy = np.floor((y - origin[1]) / size)
        fz = np.floor((z - origin[2]) / size)
        if not (fx >= 1.0 and fy >= 1.0 and fz >= 1.0 and fx <= hi[0] and fy <= hi[1] and fz <= hi[2]):
            dist[n] = np.inf
            index[n] = missing
            continue
        bx, by, bz = int(fx), int(fy), int(fz)
        flat = bx * strides[0] + by * strides[1] + bz
        lo_x = x - (origin[0] + bx * size)
        hi_x = (origin[0] + (bx + 1) * size) - x
        lo_y = y - (origin[1] + by * size)
        hi_y = (origin[1] + (by + 1) * size) - y
        lo_z = z - (origin[2] + bz * size)
        hi_z = (origin[2] + (bz + 1) * size) - z
        best = np.inf
        bestk = -1
        for a in range(27):
            i, j, k = _ORDER27[a, 0], _ORDER27[a, 1], _ORDER27[a, 2]
            gx = 0.0 if i == 0 else (lo_x if i < 0 else hi_x)
            gy = 0.0 if j == 0 else (lo_y if j < 0 else hi_y)
            gz = 0.0 if k == 0 else (lo_z if k < 0 else hi_z)
            if gx * gx + gy * gy + gz * gz > best:
                continue
            box = flat + i * strides[0] + j * strides[1] + k
            for c in range(first[box], first[box + 1]):
                dx = L2[c, 0] - x
                dy = L2[c, 1] - y
                dz = L2[c, 2] - z
                d2 = dx * dx + dy * dy + dz * dz
                if d2 < best or (d2 == best and c < bestk):
                    best = d2
                    bestk = c
        if bestk >= 0 and best <= max_d2:
            dist[n] = math.sqrt(best)
            index[n] = order[bestk]
        else:
            dist[n] = np.inf
            index[n] = missing
