"""Numba kernels of the ICP loop (optional extra ``fast``); import through :mod:`.compiled`.

Each kernel repeats, operation for operation, the numpy code of the step it replaces, so both
engines give the same answers (to rounding; ``tests/test_registration_compiled.py`` checks
1e-9 on real scans):

* :func:`icp_loop_2d` — steps 2–7 of :func:`.icp.register` for point-to-line (Gauss–Newton)
  and point-to-point (closed form) in 2D: boxing search, weighting, rejection, kernel
  weights, normal equations, the 3×3 solve, the increment and the stop rules; one small
  helper per step (:func:`_accept_pairs`, :func:`_line_step`, :func:`_point_step`,
  :func:`_cycles` …), inlined by numba (``inline="always"``) so the loop runs as fast as one
  function;
* :func:`finish_line_2d` + :func:`censi_line_range_2d` / :func:`censi_line_isotropic_2d` — the
  end of the 2D point-to-line registration: fitness, RMSE and
  :func:`.covariance.censi_covariance` with range or isotropic noise;
* :func:`gicp_normal_equations` — :func:`.residuals.gicp_normal_equations` with the source
  covariances rotated and the robust kernel applied in one pass.

The search and normal kernels live in :mod:`.compiled_search`, voxel downsampling in
:mod:`.compiled_preprocess` (re-exported here). Kernels are
compiled on first use and cached on disk (``cache=True``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from posekit.registration.compiled_preprocess import voxel_centroids  # noqa: F401  (re-exported)
from posekit.registration.compiled_search import (  # noqa: F401  (re-exported for compiled.py)
    boxing_build,
    boxing_query_2d,
    boxing_query_3d,
    knn_boxing_2d,
    knn_boxing_2d_rows,
    mark_affected_2d,
    mark_affected_rows_2d,
    match_voxel_sorted_2d,
    pca_normals_2d,
    pca_normals_3d,
)

# Codes shared with compiled.py (small ints instead of strings inside the kernels).
REJ_NONE, REJ_FIXED, REJ_TRIMMED, REJ_MEDIAN, REJ_ADAPTIVE = 0, 1, 2, 3, 4
KER_NONE, KER_HUBER, KER_CAUCHY, KER_TUKEY = 0, 1, 2, 3
W_UNIFORM, W_DISTANCE = 0, 1
# Stop codes of icp_loop_2d
STOP_MAX_ITER, STOP_UPDATE, STOP_COST, STOP_CYCLE, STOP_FEW_PAIRS, STOP_ZERO_WEIGHTS, STOP_SINGULAR, \
    STOP_NONFINITE = 0, 1, 2, 3, 4, 5, 6, 7


@njit(cache=True)
def _kernel_weight(kind, r, scale):
    if kind == KER_CAUCHY:
        return 1.0 / (1.0 + r * r * (1.0 / (scale * scale)))
    a = abs(r)
    if kind == KER_HUBER:
        return min(1.0, scale / max(a, 1e-300))
    if kind == KER_TUKEY:
        u = min(a / scale, 1.0)
        return (1.0 - u * u) ** 2
    return 1.0


@njit(cache=True)
def _threshold(kind, dist, keep, reach, max_distance, trim_fraction, median_factor, min_distance, sigma):
    """rejection.rejection_threshold over the distances of the usable pairs."""
    if kind == REJ_NONE:
        return reach
    cnt = 0
    for i in range(dist.shape[0]):
        if keep[i]:
            cnt += 1
    if cnt == 0:
        return reach
    if kind == REJ_FIXED:
        th = max_distance
    elif kind == REJ_ADAPTIVE:
        th = 3.0 * sigma
    else:
        d = np.empty(cnt)
        c = 0
        for i in range(dist.shape[0]):
            if keep[i]:
                d[c] = dist[i]
                c += 1
        d.sort()
        if kind == REJ_TRIMMED:
            kk = max(1, math.ceil(trim_fraction * cnt))
            th = d[kk - 1] if kk < cnt else d[cnt - 1]
        else:
            med = d[cnt // 2] if cnt % 2 == 1 else (d[cnt // 2 - 1] + d[cnt // 2]) / 2.0
            th = max(median_factor * med, min_distance)
    return min(th, reach)


@njit(cache=True)
def _left_multiply_se2(T, cs, sn, tx, ty):
    """``[[cs, -sn, tx], [sn, cs, ty], [0, 0, 1]] @ T`` for a (3, 3) SE(2) matrix ``T``."""
    Tn = np.empty((3, 3))
    for col in range(3):
        u, v, z = T[0, col], T[1, col], T[2, col]
        Tn[0, col] = cs * u - sn * v + tx * z
        Tn[1, col] = sn * u + cs * v + ty * z
        Tn[2, col] = z
    return Tn


@njit(cache=True, inline="always")
def _move_points(src, T, p):
    """``p = R src + t`` for every source point (step 2's query points)."""
    r00, r01, t0 = T[0, 0], T[0, 1], T[0, 2]
    r10, r11, t1 = T[1, 0], T[1, 1], T[1, 2]
    for i in range(src.shape[0]):
        x, y = src[i, 0], src[i, 1]
        p[i, 0] = x * r00 + y * r01 + t0
        p[i, 1] = x * r10 + y * r11 + t1


@njit(cache=True, inline="always")
def _accept_pairs(dist, idx, usable, reach, rej_kind, plain_rejection, rej_params, keep):
    """Step 4: ``keep`` the usable pairs within the rejection threshold; returns their count."""
    n = dist.shape[0]
    for i in range(n):
        keep[i] = usable[idx[i]]
    if not plain_rejection:
        th = _threshold(rej_kind, dist, keep, reach, rej_params[0], rej_params[1], rej_params[2],
                        rej_params[3], rej_params[4])
        for i in range(n):
            keep[i] = keep[i] and dist[i] <= th
    n_sel = 0
    for i in range(n):
        if keep[i]:
            n_sel += 1
    return n_sel


@njit(cache=True, inline="always")
def _pair_weight(w_kind, d, reach):
    """weighting.pair_weights of one pair: 1 (uniform) or the distance weight."""
    if w_kind == W_DISTANCE:
        return min(max(1.0 - d / reach, 0.0), 1.0)
    return 1.0


@njit(cache=True, inline="always")
def _line_step(p, tp, tn, dist, idx, keep, reach, w_kind, k_kind, kscale, tw, use_tw):
    """Steps 3, 5, 6 of point-to-line: weights (times the target weights ``tw`` when
    ``use_tw``), kernel, normal equations, the 3×3 solve by Cramer's rule (as
    minimize.solve_small). Returns ``(code, cos, sin, tx, ty, dt, dr,
    cost)`` of the increment; ``code`` is 0 or the stop code of a failed solve."""
    h00 = h01 = h02 = h11 = h12 = h22 = 0.0
    g0 = g1 = g2 = 0.0
    cost = 0.0
    for i in range(p.shape[0]):
        if not keep[i]:
            continue
        j = idx[i]
        nx, ny = tn[j, 0], tn[j, 1]
        px, py = p[i, 0], p[i, 1]
        r = (px - tp[j, 0]) * nx + (py - tp[j, 1]) * ny
        ww = _pair_weight(w_kind, dist[i], reach) * _kernel_weight(k_kind, r, kscale)
        if use_tw:
            ww *= tw[j]
        j2 = px * ny - py * nx
        h00 += ww * nx * nx
        h01 += ww * nx * ny
        h02 += ww * nx * j2
        h11 += ww * ny * ny
        h12 += ww * ny * j2
        h22 += ww * j2 * j2
        g0 += ww * nx * r
        g1 += ww * ny * r
        g2 += ww * j2 * r
        cost += r * (ww * r)
    a, b, c, d, e, f, gg, h, ii = h00, h01, h02, h01, h11, h12, h02, h12, h22
    A, B, C = e * ii - f * h, f * gg - d * ii, d * h - e * gg
    det = a * A + b * B + c * C
    sc = abs(a) + abs(e) + abs(ii)
    if not abs(det) > 1e-14 * sc**3:
        return STOP_SINGULAR, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, cost
    inv = 1.0 / det
    dx = -((A * g0 + (c * h - b * ii) * g1 + (b * f - c * e) * g2) * inv)
    dy = -((B * g0 + (a * ii - c * gg) * g1 + (c * d - a * f) * g2) * inv)
    dth = -((C * g0 + (b * gg - a * h) * g1 + (a * e - b * d) * g2) * inv)
    if not (math.isfinite(dx) and math.isfinite(dy) and math.isfinite(dth)):
        return STOP_NONFINITE, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, cost
    return 0, math.cos(dth), math.sin(dth), dx, dy, math.hypot(dx, dy), abs(dth), cost


@njit(cache=True, inline="always")
def _point_step(p, tp, dist, idx, keep, reach, w_kind, k_kind, kscale, tw, use_tw, w):
    """Steps 3, 5, 6 of point-to-point: weights with the kernel on the distance (kept in
    ``w``) and the closed-form transform (minimize.closed_form_step). Returns ``(code, cos,
    sin, tx, ty, dt, dr, cost)``; ``code`` is 0 or STOP_ZERO_WEIGHTS."""
    sw = 0.0
    spx = spy = sqx = sqy = 0.0
    for i in range(p.shape[0]):
        if not keep[i]:
            continue
        j = idx[i]
        wi = _pair_weight(w_kind, dist[i], reach)
        wi *= _kernel_weight(k_kind, dist[i], kscale)
        if use_tw:
            wi *= tw[j]
        w[i] = wi
        sw += wi
        spx += wi * p[i, 0]
        spy += wi * p[i, 1]
        sqx += wi * tp[j, 0]
        sqy += wi * tp[j, 1]
    if not sw > 0:
        return STOP_ZERO_WEIGHTS, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    cpx, cpy, cqx, cqy = spx / sw, spy / sw, sqx / sw, sqy / sw
    sxx = 0.0
    sxy = 0.0
    cost = 0.0
    for i in range(p.shape[0]):
        if not keep[i]:
            continue
        j = idx[i]
        ax, ay = (p[i, 0] - cpx) * w[i], (p[i, 1] - cpy) * w[i]
        bx, by = tp[j, 0] - cqx, tp[j, 1] - cqy
        sxx += ax * bx + ay * by
        sxy += ax * by - ay * bx
        ex, ey = p[i, 0] - tp[j, 0], p[i, 1] - tp[j, 1]
        cost += w[i] * (ex * ex + ey * ey)
    th_ = math.atan2(sxy, sxx)
    cs, sn = math.cos(th_), math.sin(th_)
    sx_ = cqx - (cs * cpx - sn * cpy)
    sy_ = cqy - (sn * cpx + cs * cpy)
    return 0, cs, sn, sx_, sy_, math.hypot(sx_, sy_), math.acos(min(1.0, max(-1.0, (cs + cs) / 2.0))), cost


@njit(cache=True, inline="always")
def _same_pairs(prev_j, idx, keep):
    """Whether the accepted pairs' target indices equal ``prev_j`` (same count checked before)."""
    c_ = 0
    for i in range(idx.shape[0]):
        if keep[i]:
            if prev_j[c_] != idx[i]:
                return False
            c_ += 1
    return True


@njit(cache=True, inline="always")
def _cycles(T, hist, n_hist, cycle_tol):
    """Whether ``T`` is within ``cycle_tol`` (every entry) of a remembered pose but the last."""
    for hh in range(n_hist - 1):
        m = 0.0
        for a_ in range(3):
            for b_ in range(3):
                m = max(m, abs(T[a_, b_] - hist[hh, a_, b_]))
        if m < cycle_tol:
            return True
    return False


@njit(cache=True, inline="always")
def _remember(T, idx, keep, prev_j, hist, n_hist):
    """Keep this iteration's pairs in ``prev_j`` and ``T`` in the pose history; returns its length."""
    c_ = 0
    for i in range(idx.shape[0]):
        if keep[i]:
            prev_j[c_] = idx[i]
            c_ += 1
    L = hist.shape[0]
    if n_hist == L:
        for hh in range(L - 1):
            hist[hh] = hist[hh + 1]
        n_hist = L - 1
    hist[n_hist] = T
    return n_hist + 1


@njit(cache=True)
def icp_loop_2d(src, T0, first, L2, order, ox, oy, size, stride0, hi0, hi1, tp, tn, usable,
                metric_line, reach, rej_kind, plain_rejection, rej_params, w_kind, k_kind, kscale, tw, use_tw,
                max_iterations, ttol, rtol, rel_cost_tol, max_oscillation, min_pairs, cycle_tol,
                dist, idx, keep):
    """Steps 2–7 of the 2D ICP loop (see :func:`posekit.registration.icp.register`).

    ``tp``/``tn``/``usable``: target points, normals, usable flags with the padding row at
    index M (the "no neighbour" index). Fills ``dist``, ``idx`` and ``keep`` with the last
    iteration's search and accepted pairs; ``tw`` (target weights, padding row included)
    multiplies each pair's weight when ``use_tw``. Returns ``(T, stop code, iterations, n_pairs,
    last step)``.
    """
    n = src.shape[0]
    missing = tp.shape[0] - 1
    max_d2 = reach * reach
    T = T0.copy()
    p = np.empty((n, 2))
    w = np.ones(n)
    prev_j = np.empty(n, dtype=np.int64)
    prev_len = -1
    prev_cost = np.inf
    hist = np.empty((4, 3, 3))  # poses remembered: cycles of 2-4 iterations are detected
    n_hist = 0
    code = STOP_MAX_ITER
    it = 0
    n_sel = 0
    step = 0.0
    for it in range(1, max_iterations + 1):
        _move_points(src, T, p)
        boxing_query_2d(p, first, L2, order, ox, oy, size, stride0, hi0, hi1, max_d2, missing, dist, idx)
        n_sel = _accept_pairs(dist, idx, usable, reach, rej_kind, plain_rejection, rej_params, keep)
        if n_sel < min_pairs:
            code = STOP_FEW_PAIRS
            break
        if metric_line:
            fail, cs, sn, tx, ty, dt, dr, cost = _line_step(p, tp, tn, dist, idx, keep, reach, w_kind, k_kind,
                                                            kscale, tw, use_tw)
        else:
            fail, cs, sn, tx, ty, dt, dr, cost = _point_step(p, tp, dist, idx, keep, reach, w_kind, k_kind,
                                                             kscale, tw, use_tw, w)
        if fail:
            code = fail
            break
        T = _left_multiply_se2(T, cs, sn, tx, ty)
        # step 7: stop rules
        if dt < ttol and dr < rtol:
            code = STOP_UPDATE
            break
        if rel_cost_tol > 0 and prev_len >= 0 and dt < 100 * ttol and dr < 100 * rtol \
                and prev_cost - cost <= rel_cost_tol * prev_cost and prev_len == n_sel \
                and _same_pairs(prev_j, idx, keep):
            code = STOP_COST
            break
        step = max(dt, dr)
        if step < max_oscillation and _cycles(T, hist, n_hist, cycle_tol):
            code = STOP_CYCLE
            break
        prev_cost = cost
        n_hist = _remember(T, idx, keep, prev_j, hist, n_hist)
        prev_len = n_sel
    return T, code, it, n_sel, step


@njit(cache=True, inline="always")
def _line_pair_jacobian(p, q, n, i, Jk):
    """Point-to-line pair ``i``: its residual ``nᵀ(p - q)`` (m), and ``Jk`` (3,) filled with the
    residual's derivative by ``(x, y, θ)`` (the turn about the target frame's origin)."""
    nx, ny = n[i, 0], n[i, 1]
    Jk[0] = nx
    Jk[1] = ny
    Jk[2] = p[i, 0] * ny - p[i, 1] * nx
    return (p[i, 0] - q[i, 0]) * nx + (p[i, 1] - q[i, 1]) * ny


@njit(cache=True)
def censi_line_range_2d(p, p_source, R, q, n, target_index, w, sigma, cov, H):
    """covariance._line_plane_range in 2D (point-to-line, range noise): fills ``cov`` and ``H``
    (3, 3); returns False when ``H`` is singular."""
    K = p.shape[0]
    kmin = target_index.min()
    acc = np.zeros((target_index.max() - kmin + 1, 3))
    h = np.zeros((3, 3))
    s = np.zeros((3, 3))
    Jk = np.empty(3)
    sk = np.empty(3)
    for i in range(K):
        nx, ny = n[i, 0], n[i, 1]
        r = _line_pair_jacobian(p, q, n, i, Jk)
        wi = w[i]
        norm = math.sqrt(p_source[i, 0] * p_source[i, 0] + p_source[i, 1] * p_source[i, 1])
        ux0, uy0 = p_source[i, 0] / norm, p_source[i, 1] / norm
        ux = ux0 * R[0, 0] + uy0 * R[0, 1]
        uy = ux0 * R[1, 0] + uy0 * R[1, 1]
        dr = ux * nx + uy * ny
        for a in range(3):
            sk[a] = Jk[a] * dr
        sk[2] += r * (ux * ny - uy * nx)
        qn = math.sqrt(q[i, 0] * q[i, 0] + q[i, 1] * q[i, 1])
        coef = -2.0 * wi * ((q[i, 0] / qn) * nx + (q[i, 1] / qn) * ny)
        row = target_index[i] - kmin
        for a in range(3):
            sk[a] *= 2.0 * wi
            acc[row, a] += coef * Jk[a]
        for a in range(3):
            for b in range(3):
                h[a, b] += (Jk[a] * wi) * Jk[b]
                s[a, b] += sk[a] * sk[b]
    for m in range(acc.shape[0]):
        for a in range(3):
            for b in range(3):
                s[a, b] += acc[m, a] * acc[m, b]
    return _sandwich_3x3(h, s, sigma, cov, H)


@njit(cache=True, inline="always")
def _sandwich_3x3(h, s, sigma, cov, H):
    """``H = 2 h`` and ``cov = σ² H⁻¹ s H⁻¹`` (symmetrised) of the 2D Censi covariance, with
    ``s = Zᵀ Z``; False (``cov`` untouched) when ``H`` is singular."""
    for a in range(3):
        for b in range(3):
            H[a, b] = 2.0 * h[a, b]
    # inverse by the adjugate
    a_, b_, c_ = H[0, 0], H[0, 1], H[0, 2]
    d_, e_, f_ = H[1, 0], H[1, 1], H[1, 2]
    g_, h_, i_ = H[2, 0], H[2, 1], H[2, 2]
    co = np.empty((3, 3))
    co[0, 0] = e_ * i_ - f_ * h_
    co[0, 1] = c_ * h_ - b_ * i_
    co[0, 2] = b_ * f_ - c_ * e_
    co[1, 0] = f_ * g_ - d_ * i_
    co[1, 1] = a_ * i_ - c_ * g_
    co[1, 2] = c_ * d_ - a_ * f_
    co[2, 0] = d_ * h_ - e_ * g_
    co[2, 1] = b_ * g_ - a_ * h_
    co[2, 2] = a_ * e_ - b_ * d_
    det = a_ * co[0, 0] + b_ * co[1, 0] + c_ * co[2, 0]
    if det == 0.0 or not math.isfinite(det):
        return False
    Hinv = co / det
    T = np.zeros((3, 3))
    for a in range(3):
        for b in range(3):
            for c in range(3):
                T[a, b] += Hinv[a, c] * s[c, b]
    M = np.zeros((3, 3))
    for a in range(3):
        for b in range(3):
            for c in range(3):
                M[a, b] += T[a, c] * Hinv[c, b]
    s2 = sigma * sigma
    for a in range(3):
        for b in range(3):
            cov[a, b] = 0.5 * (s2 * M[a, b] + s2 * M[b, a])
    return True


@njit(cache=True)
def censi_line_isotropic_2d(p, R, q, n, target_index, w, sigma, cov, H):
    """covariance._censi_general for 2D point-to-line with isotropic noise (σ on both
    coordinates of every source and target point): fills ``cov`` and ``H`` (3, 3); returns
    False when ``H`` is singular.

    Source point k, noise axis s (the column ``R[:, s]`` in the target frame): the row
    ``2 w (u·n J + r (perp(u)·n) e_θ)``; target point m, axis s: the sum over the pairs using
    it of ``-2 w n_s J`` (a target point shared by pairs is one measurement)."""
    K = p.shape[0]
    kmin = target_index.min()
    acc = np.zeros((target_index.max() - kmin + 1, 2, 3))
    h = np.zeros((3, 3))
    s = np.zeros((3, 3))
    Jk = np.empty(3)
    sk = np.empty(3)
    for i in range(K):
        nx, ny = n[i, 0], n[i, 1]
        r = _line_pair_jacobian(p, q, n, i, Jk)
        wi = w[i]
        row = target_index[i] - kmin
        for ax in range(2):
            ux, uy = R[0, ax], R[1, ax]
            dr = ux * nx + uy * ny
            for a in range(3):
                sk[a] = Jk[a] * dr
            sk[2] += r * (-uy * nx + ux * ny)
            for a in range(3):
                sk[a] *= 2.0 * wi
            for a in range(3):
                for b in range(3):
                    s[a, b] += sk[a] * sk[b]
        coef = -2.0 * wi
        for a in range(3):
            acc[row, 0, a] += coef * nx * Jk[a]
            acc[row, 1, a] += coef * ny * Jk[a]
        for a in range(3):
            for b in range(3):
                h[a, b] += (Jk[a] * wi) * Jk[b]
    for m in range(acc.shape[0]):
        for ax in range(2):
            for a in range(3):
                for b in range(3):
                    s[a, b] += acc[m, ax, a] * acc[m, ax, b]
    return _sandwich_3x3(h, s, sigma, cov, H)


@njit(cache=True)
def gicp_normal_equations(p, sel, j, tp, C_src, C_tgt, R, w, use_w, k_kind, kscale, H, g):
    """residuals.gicp_normal_equations of the pairs ``(sel[k], j[k])`` with the source
    covariances rotated in place (``R C Rᵀ``) and the robust kernel (on the Mahalanobis
    error) applied as the numpy loop's second pass does. Fills ``H (6, 6)``, ``g (6,)``;
    returns the cost."""
    for a in range(6):
        g[a] = 0.0
        for b in range(6):
            H[a, b] = 0.0
    cost = 0.0
    C = np.empty((3, 3))
    RC = np.empty((3, 3))
    M = np.empty((3, 3))
    A = np.empty((3, 3))
    MA = np.empty((3, 3))
    e = np.empty(3)
    Me = np.empty(3)
    for k in range(sel.shape[0]):
        i = sel[k]
        jj = j[k]
        Cs = C_src[i]
        for a in range(3):
            for b in range(3):
                RC[a, b] = R[a, 0] * Cs[0, b] + R[a, 1] * Cs[1, b] + R[a, 2] * Cs[2, b]
        for a in range(3):
            for b in range(3):
                C[a, b] = (RC[a, 0] * R[b, 0] + RC[a, 1] * R[b, 1] + RC[a, 2] * R[b, 2]) + C_tgt[jj, a, b]
        a_, b_, c_ = C[0, 0], C[0, 1], C[0, 2]
        d_, e_, f_ = C[1, 0], C[1, 1], C[1, 2]
        g_, h_, i_ = C[2, 0], C[2, 1], C[2, 2]
        M[0, 0] = e_ * i_ - f_ * h_
        M[0, 1] = c_ * h_ - b_ * i_
        M[0, 2] = b_ * f_ - c_ * e_
        M[1, 0] = f_ * g_ - d_ * i_
        M[1, 1] = a_ * i_ - c_ * g_
        M[1, 2] = c_ * d_ - a_ * f_
        M[2, 0] = d_ * h_ - e_ * g_
        M[2, 1] = b_ * g_ - a_ * h_
        M[2, 2] = a_ * e_ - b_ * d_
        det = a_ * M[0, 0] + b_ * M[1, 0] + c_ * M[2, 0]
        px, py, pz = p[i, 0], p[i, 1], p[i, 2]
        e[0] = px - tp[jj, 0]
        e[1] = py - tp[jj, 1]
        e[2] = pz - tp[jj, 2]
        m2 = 0.0
        for a in range(3):
            for b in range(3):
                M[a, b] /= det
        for a in range(3):
            Me[a] = M[a, 0] * e[0] + M[a, 1] * e[1] + M[a, 2] * e[2]
            m2 += e[a] * Me[a]
        ww = w[k] if use_w else 1.0
        if k_kind != KER_NONE:
            ww *= _kernel_weight(k_kind, math.sqrt(max(m2, 0.0)), kscale)
        cost += ww * m2
        # J = [I, A] with A = -[p]x
        A[0, 0], A[0, 1], A[0, 2] = 0.0, pz, -py
        A[1, 0], A[1, 1], A[1, 2] = -pz, 0.0, px
        A[2, 0], A[2, 1], A[2, 2] = py, -px, 0.0
        for a in range(3):
            for b in range(3):
                MA[a, b] = M[a, 0] * A[0, b] + M[a, 1] * A[1, b] + M[a, 2] * A[2, b]
        for a in range(3):
            g[a] += ww * Me[a]
            g[3 + a] += ww * (A[0, a] * Me[0] + A[1, a] * Me[1] + A[2, a] * Me[2])
            for b in range(3):
                H[a, b] += ww * M[a, b]
                H[a, 3 + b] += ww * MA[a, b]
                H[3 + a, 3 + b] += ww * (A[0, a] * MA[0, b] + A[1, a] * MA[1, b] + A[2, a] * MA[2, b])
    for a in range(3):
        for b in range(3):
            H[3 + b, a] = H[a, 3 + b]
    return cost


@njit(cache=True)
def finish_line_2d(src, sel, j, T, tp, tn, inlier_distance, k_kind, kscale, w, use_w, want_cov, n_src,
                   min_fitness, sigma, isotropic, cov, H):
    """The end of :func:`.icp.register` for 2D point-to-line: inlier count and squared error
    sum (fitness, RMSE) of the final pairs, the RMS length of the moved source points, and —
    when ``want_cov`` and the fitness passes — the Censi covariance with the robust kernel
    of the final errors (range noise, or ``isotropic`` noise on every coordinate). Returns
    ``(n_inliers, sum e² of inliers, length, state)`` with state 0: no covariance computed,
    1: ``cov``/``H`` filled, 2: singular Hessian."""
    K = sel.shape[0]
    ps = np.empty((K, 2))
    psrc = np.empty((K, 2))
    q = np.empty((K, 2))
    nn = np.empty((K, 2))
    wc = np.empty(K)
    n_in = 0
    se2 = 0.0
    len2 = 0.0
    for k in range(K):
        i = sel[k]
        jj = j[k]
        x, y = src[i, 0], src[i, 1]
        px = x * T[0, 0] + y * T[0, 1] + T[0, 2]
        py = x * T[1, 0] + y * T[1, 1] + T[1, 2]
        ps[k, 0], ps[k, 1] = px, py
        psrc[k, 0], psrc[k, 1] = x, y
        q[k, 0], q[k, 1] = tp[jj, 0], tp[jj, 1]
        nn[k, 0], nn[k, 1] = tn[jj, 0], tn[jj, 1]
        e = (px - q[k, 0]) * nn[k, 0] + (py - q[k, 1]) * nn[k, 1]
        if abs(e) <= inlier_distance:
            n_in += 1
            se2 += e * e
        wc[k] = (w[k] if use_w else 1.0) * _kernel_weight(k_kind, e, kscale)
        dx = px - T[0, 2]
        dy = py - T[1, 2]
        len2 += dx * dx + dy * dy
    state = 0
    if want_cov and not n_in / n_src < min_fitness:
        R = np.empty((2, 2))
        R[0, 0], R[0, 1], R[1, 0], R[1, 1] = T[0, 0], T[0, 1], T[1, 0], T[1, 1]
        if isotropic:
            good = censi_line_isotropic_2d(ps, R, q, nn, j, wc, sigma, cov, H)
        else:
            good = censi_line_range_2d(ps, psrc, R, q, nn, j, wc, sigma, cov, H)
        state = 1 if good else 2
    return n_in, se2, math.sqrt(len2 / K), state
