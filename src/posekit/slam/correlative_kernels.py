"""Numba kernel of the branch-and-bound correlative search (optional extra ``fast``).

:func:`branch_and_bound` repeats, step for step, the search loop of
:func:`posekit.slam.correlative.correlative_match` (coarse lattice per angle, candidates sorted by
score, depth-first expansion of the best child first, pruning by the best leaf so far): the
numpy loop spends most of a loop closure's time in Python overhead (0.9 M small ``score_flat``
calls on the intel log).  Scores are summed in order rather than pairwise, so a leaf may differ
from the numpy engine's only where two poses score the same to rounding
(``tests/test_slam_correlative.py`` checks both engines on real submaps).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _score(level, cells, count, off, n_pts):
    s = 0.0
    for i in range(count):
        s += level[cells[i] + off]
    return s / n_pts


@njit(cache=True)
def _lattice_size(w, coarse):
    """Number of coarse offsets ``-w, -w + coarse, ... <= w`` per axis."""
    n_axis = 0
    v = -w
    while v <= w:
        n_axis += 1
        v += coarse
    return n_axis


@njit(cache=True)
def _seed(levels, cells, counts, n_pts, w, depth, nx, min_score, s_score, s_k, s_x, s_y, s_h):
    """Push every coarse-lattice node of every angle scoring at least ``min_score``, sorted by
    ascending score (stable, so the best is popped first); returns ``(top, expanded)``."""
    coarse = 1 << depth
    n_axis = _lattice_size(w, coarse)
    top = 0
    expanded = 0
    for k in range(cells.shape[0]):
        for iy in range(n_axis):
            oy = -w + iy * coarse
            for ix in range(n_axis):
                ox = -w + ix * coarse
                sc = _score(levels[depth], cells[k], counts[k], oy * nx + ox, n_pts)
                expanded += 1
                if sc >= min_score:
                    s_score[top] = sc
                    s_k[top] = k
                    s_x[top] = ox
                    s_y[top] = oy
                    s_h[top] = depth
                    top += 1
    order = np.argsort(s_score[:top], kind="mergesort")  # ascending, stable: best popped first
    s_score[:top] = s_score[:top][order]
    s_k[:top] = s_k[:top][order]
    s_x[:top] = s_x[:top][order]
    s_y[:top] = s_y[:top][order]
    s_h[:top] = s_h[:top][order]
    return top, expanded


@njit(cache=True)
def _children(levels, cells, counts, n_pts, w, nx, k, x, y, h, csc, cxs, cys):
    """Score the (up to four) children of node ``(k, x, y, h)`` inside the window into ``csc``,
    ``cxs``, ``cys``; returns their number and their order by ascending score (insertion sort:
    stable, as numpy's for so few)."""
    half = 1 << (h - 1)
    m = 0
    for dy in range(2):
        for dx in range(2):
            cx = x + dx * half
            cy = y + dy * half
            if cx <= w and cy <= w:
                cxs[m] = cx
                cys[m] = cy
                csc[m] = _score(levels[h - 1], cells[k], counts[k], cy * nx + cx, n_pts)
                m += 1
    idx = np.arange(m)
    for i in range(1, m):
        j = i
        while j > 0 and csc[idx[j - 1]] > csc[idx[j]]:
            idx[j - 1], idx[j] = idx[j], idx[j - 1]
            j -= 1
    return m, idx


@njit(cache=True)
def branch_and_bound(levels, cells, counts, n_pts, w, depth, nx, min_score):
    """Exact maximum of the correlative score over the discretised window.

    Parameters
    ----------
    levels
        ``(depth + 1, ny * nx)`` float32 max-pooled likelihood grids (level 0 = the likelihood).
    cells
        ``(A, P)`` int64 flat cell of every kept scan point per discrete angle (first ``counts[a]``
        entries valid).
    counts
        ``(A,)`` kept points per angle.
    n_pts
        Number of scan points (the score's denominator, dropped points included).
    w
        Half-size of the window in cells.
    depth
        Coarsest level.
    nx
        Grid width (cells): flat offset of a shift ``(dx, dy)`` is ``dy * nx + dx``.
    min_score
        Initial pruning bound; nothing below it is reported.

    Returns
    -------
    score, angle, dx, dy, expanded
        Best score (``min_score`` and ``angle = -1`` when nothing reached it), its angle index and
        cell shift, and the number of scored nodes.
    """
    n_axis = _lattice_size(w, 1 << depth)
    cap = cells.shape[0] * n_axis * n_axis + 4 * (depth + 2)
    s_score = np.empty(cap)
    s_k = np.empty(cap, np.int64)
    s_x = np.empty(cap, np.int64)
    s_y = np.empty(cap, np.int64)
    s_h = np.empty(cap, np.int64)
    top, expanded = _seed(levels, cells, counts, n_pts, w, depth, nx, min_score, s_score, s_k, s_x, s_y, s_h)
    best, bk, bx, by = min_score, -1, 0, 0
    csc = np.empty(4)
    cxs = np.empty(4, np.int64)
    cys = np.empty(4, np.int64)
    while top > 0:
        top -= 1
        score, k, x, y, h = s_score[top], s_k[top], s_x[top], s_y[top], s_h[top]
        if score < best or (bk >= 0 and score <= best):
            continue
        if h == 0:
            best, bk, bx, by = score, k, x, y
            continue
        m, idx = _children(levels, cells, counts, n_pts, w, nx, k, x, y, h, csc, cxs, cys)
        expanded += m
        # pushed in ascending score, so that the best child is popped first
        for i in range(m):
            c = idx[i]
            if csc[c] >= best:
                s_score[top] = csc[c]
                s_k[top] = k
                s_x[top] = cxs[c]
                s_y[top] = cys[c]
                s_h[top] = h - 1
                top += 1
    return best, bk, bx, by, expanded
