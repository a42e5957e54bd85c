"""The optional compiled engine: numba kernels for the ICP inner loops (extra ``fast``).

``IcpConfig.engine`` chooses: ``"numpy"`` (the reference implementation, always present),
``"numba"`` (the kernels of :mod:`.compiled_kernels`; :class:`~posekit.errors.DependencyError`
when numba is not installed) or ``"auto"`` (numba when it imports, numpy otherwise). Both give
the same answers to rounding (``tests/test_registration_compiled.py`` checks 1e-9 on real data).

What the compiled engine covers (everything else runs the numpy code whatever the setting):

* the boxing build and search in 2D, which makes boxing the faster 2D backend and so the
  ``auto`` default (:data:`posekit.registration.target.DEFAULT_SEARCH_COMPILED`);
* PCA normals: in 2D on a boxing target from its grid, otherwise (2D and 3D) the PCA after
  the k-d tree query (both without ``normal_radius``);
* the 2D ICP loop (steps 2–7) on a boxing target for point-to-line (Gauss–Newton) and
  point-to-point (closed form), with uniform or distance weights, every rejection rule and
  robust kernel, and ``degeneracy_ratio = 0``; the Censi covariance of point-to-line with
  range or isotropic noise;
* the GICP normal equations in 3D (the search stays the k-d tree).

The kernels compile on first use (tens of seconds, once: numba caches them on disk next to
the module, or in the user cache when that folder is read-only).
"""

from __future__ import annotations

import logging
import math
from types import ModuleType
from typing import Any, Literal, overload

import numpy as np

from posekit.errors import ArgumentError, DependencyError
from posekit.util.optional import require

__all__ = ["available", "boxing_query", "boxing_query_2d", "finish_line_2d", "gicp_normal_equations", "icp_loop_2d", "kernels",
           "mark_affected", "mark_affected_rows", "match_voxel_sorted", "normals_2d", "normals_2d_rows", "pca_normals", "use_compiled"]

log = logging.getLogger(__name__)

_state: dict[str, Any] = {"tried": False, "module": None, "error": None}


@overload
def kernels(required: Literal[True]) -> ModuleType: ...


@overload
def kernels(required: bool = False) -> ModuleType | None: ...


def kernels(required: bool = False) -> ModuleType | None:
    """The kernel module, or ``None`` when numba is missing (``required``: raise instead).

    Raises
    ------
    DependencyError
        ``required`` and numba is not installed.
    ImportError
        ``required`` and numba is installed but does not import.
    """
    if not _state["tried"]:
        _state["tried"] = True
        try:
            require("numba", extra="fast", purpose="the compiled ICP engine (IcpConfig.engine='numba')")
        except DependencyError as exc:
            _state["error"] = exc
        except ImportError as exc:  # numba is installed but broken (e.g. built for another numpy)
            log.warning("numba is installed but does not import (%s); the ICP runs the numpy engine", exc)
            _state["error"] = exc
        else:
            from posekit.registration import compiled_kernels

            _state["module"] = compiled_kernels
    if _state["module"] is None and required:
        raise _state["error"]
    return _state["module"]


def available() -> bool:
    """Whether the compiled engine can run (numba imports)."""
    return kernels() is not None


def use_compiled(engine: str) -> bool:
    """Resolve ``IcpConfig.engine``: True for the numba kernels."""
    if engine == "numpy":
        return False
    if engine == "numba":
        kernels(required=True)
        return True
    return available()


def _grid(index: Any) -> tuple:
    """The boxing arrays in the kernels' argument order."""
    return (index._first, index.L2, index.order, float(index.origin[0]), float(index.origin[1]),
            float(index.box_size), int(index.shape[1]), int(index._hi[0]), int(index._hi[1]))


def boxing_query(index: Any, queries: np.ndarray, missing: int = -1) -> tuple[np.ndarray, np.ndarray]:
    """:meth:`BoxingIndex.query <posekit.registration.search_boxing.BoxingIndex.query>` (2D or
    3D), compiled; ``missing`` is the index returned when no point is within reach."""
    k = kernels(required=True)
    q = np.ascontiguousarray(queries, dtype=np.float64)
    dist = np.empty(len(q))
    idx = np.empty(len(q), dtype=np.int64)
    if index.dim == 2:
        k.boxing_query_2d(q, *_grid(index), index._max_d2, missing, dist, idx)
    else:
        k.boxing_query_3d(q, index._first, index.L2, index.order, index.origin, float(index.box_size),
                          index._strides, index._hi, index._max_d2, missing, dist, idx)
    return dist, idx


boxing_query_2d = boxing_query


def normals_2d(points: np.ndarray, index: Any, neighbors: int | None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`~posekit.registration.preprocess.estimate_normals` in 2D without a radius, with
    the k nearest neighbours found through the boxing grid ``index`` built on ``points``
    (the same neighbour sets as the k-d tree, see :func:`.compiled_kernels.knn_boxing_2d`)."""
    kern = kernels(required=True)
    n = len(points)
    k = neighbors if neighbors is not None else 5
    k = max(min(k, n), 2)
    normals = np.zeros((n, 2))
    ok = np.zeros(n, dtype=bool)
    if n < 2:
        return normals, ok
    idx = np.empty((n, k), dtype=np.int64)
    kern.knn_boxing_2d(points, k, *_grid(index), idx)
    kern.pca_normals_2d(points, idx, normals, ok)
    return normals, ok


def normals_2d_rows(points: np.ndarray, index: Any, neighbors: int | None,
                    rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`normals_2d` of the points ``rows`` ``(r,)`` only (the same normals, bit for bit):
    ``(normals (r, 2), ok (r,), kth_d2 (r,))`` with ``kth_d2`` the squared distance (m²) of
    each point's k-th neighbour (``inf`` when the cloud has fewer than k points)."""
    kern = kernels(required=True)
    n = len(points)
    k = neighbors if neighbors is not None else 5
    k = max(min(k, n), 2)
    r = len(rows)
    normals = np.zeros((r, 2))
    ok = np.zeros(r, dtype=bool)
    kth_d2 = np.full(r, np.inf)
    if n < 2 or r == 0:
        return normals, ok, kth_d2
    idx = np.empty((r, k), dtype=np.int64)
    first, L2, order, ox, oy, size, stride0, _, _ = _grid(index)
    kern.knn_boxing_2d_rows(points, np.ascontiguousarray(rows, dtype=np.int64), k, first, L2, order, ox, oy, size,
                            stride0, idx, kth_d2)
    kern.pca_normals_2d(points, idx, normals, ok)
    return normals, ok, kth_d2


def match_voxel_sorted(old: np.ndarray, new: np.ndarray, voxel_size: float) -> np.ndarray:
    """``(len(new),)`` the row of ``old`` ``(M, 2)`` holding exactly the point ``new[j]``
    (``(N, 2)``, m), ``-1`` where none; both clouds sorted by voxel of side ``voxel_size`` as
    :func:`~posekit.registration.preprocess.voxel_downsample` writes them (one merge pass)."""
    kern = kernels(required=True)
    out = np.empty(len(new), dtype=np.int64)
    kern.match_voxel_sorted_2d(np.ascontiguousarray(old), np.ascontiguousarray(new), 1.0 / voxel_size, out)
    return out


def mark_affected(index: Any, changed: np.ndarray, kth_d2: np.ndarray, affected: np.ndarray) -> None:
    """Set ``affected[i]`` (``(M,)`` bool, in place) for every point ``i`` of the boxing
    ``index`` with a point of ``changed`` ``(c, 2)`` within ``sqrt(kth_d2[i])`` (m); exact for
    the points whose ``kth_d2`` is below the squared box side (the caller marks the others)."""
    kern = kernels(required=True)
    first, L2, order, ox, oy, size, stride0, _, _ = _grid(index)
    kern.mark_affected_2d(np.ascontiguousarray(changed, dtype=np.float64), kth_d2, first, L2, order, ox, oy, size,
                          stride0, affected)


def mark_affected_rows(points: np.ndarray, rows: np.ndarray, changed: np.ndarray, kth_d2: np.ndarray,
                       affected: np.ndarray) -> None:
    """:func:`mark_affected` for the points ``rows`` of ``points`` ``(M, 2)``, whatever their
    ``kth_d2``: each is tested against every point of ``changed`` ``(c, 2)`` (m)."""
    kern = kernels(required=True)
    kern.mark_affected_rows_2d(points, np.ascontiguousarray(rows, dtype=np.int64),
                               np.ascontiguousarray(changed, dtype=np.float64), kth_d2, affected)


def gicp_normal_equations(p: np.ndarray, sel: np.ndarray, j: np.ndarray, target_points: np.ndarray,
                          C_source: np.ndarray, C_target: np.ndarray, R: np.ndarray, w: np.ndarray | None,
                          kernel: str, kernel_scale: float) -> tuple[np.ndarray, np.ndarray, float]:
    """GICP normal equations ``(H (6, 6), g (6,), cost)`` of the pairs ``p[sel]`` ↔
    ``target_points[j]``, compiled: :func:`~posekit.registration.residuals.gicp_normal_equations`
    with ``C_source[sel]`` rotated by ``R`` and, unless ``kernel == "none"``, the robust kernel
    of the Mahalanobis error (the numpy loop's second pass)."""
    kern = kernels(required=True)
    H = np.empty((6, 6))
    g = np.empty(6)
    use_w = w is not None
    cost = kern.gicp_normal_equations(p, sel, j, target_points, C_source, C_target, np.ascontiguousarray(R),
                                      w if use_w else np.empty(0), use_w, _KER[kernel], float(kernel_scale), H, g)
    return H, g, float(cost)


def pca_normals(points: np.ndarray, neighbor_index: np.ndarray, keep_all: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The PCA part of :func:`~posekit.registration.preprocess.estimate_normals` (no radius),
    compiled: ``(normals, ok)`` from the ``(n, k)`` neighbour indices of each point
    (``keep_all``: the normal also where ``ok`` is False, 3D)."""
    kern = kernels(required=True)
    normals = np.empty(points.shape)
    ok = np.empty(len(points), dtype=bool)
    idx = np.ascontiguousarray(neighbor_index, dtype=np.int64)
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if points.shape[1] == 2:
        if keep_all:
            raise ArgumentError("keep_all is implemented for 3D normals only")
        kern.pca_normals_2d(pts, idx, normals, ok)
    else:
        kern.pca_normals_3d(pts, idx, normals, ok, keep_all)
    return normals, ok


def finish_line_2d(src: np.ndarray, sel: np.ndarray, j: np.ndarray, T: np.ndarray, target: Any, cfg: Any,
                   w: np.ndarray | None, want_cov: bool) -> tuple[int, float, float, int, np.ndarray, np.ndarray]:
    """The end of the 2D point-to-line registration, compiled (see
    :func:`.compiled_kernels.finish_line_2d`): ``(n_inliers, sum e² of inliers, length,
    state, covariance, hessian)``."""
    kern = kernels(required=True)
    cov = np.empty((3, 3))
    H = np.empty((3, 3))
    use_w = w is not None
    n_in, se2, length, state = kern.finish_line_2d(
        src, sel, j, T, target.points_ext, target.normals_ext, float(cfg.convergence.inlier_distance),
        _KER[cfg.minimizer.kernel], float(cfg.minimizer.kernel_scale), w if use_w else np.empty(0), use_w,
        bool(want_cov), len(src), float(cfg.convergence.min_fitness), float(cfg.covariance.sigma),
        cfg.covariance.noise_model == "isotropic", cov, H)
    return int(n_in), float(se2), float(length), int(state), cov, H


_REJ = {"none": 0, "fixed": 1, "trimmed": 2, "median": 3, "adaptive": 4}
_KER = {"none": 0, "huber": 1, "cauchy": 2, "tukey": 3}
_W = {"uniform": 0, "distance": 1}


def covers(cfg: Any, metric: str, dim: int, backend: str) -> bool:
    """Whether :func:`icp_loop_2d` implements this configuration."""
    return (dim == 2 and backend == "boxing" and cfg.weighting.kind in _W
            and cfg.convergence.degeneracy_ratio <= 0
            and (metric == "point_to_line" or (metric == "point_to_point" and cfg.minimizer.method in ("auto", "svd"))))


def icp_loop_2d(src: np.ndarray, T0: np.ndarray, target: Any, cfg: Any, metric: str,
                rejection_sigma: float | None, plain_rejection: bool, cycle_tol: float,
                count_weights: np.ndarray | None = None):
    """Run the compiled loop; returns ``(T, code, iterations, step, dist, idx, keep)``.
    ``count_weights``: ``(M+1,)`` weights of the padded target points multiplying each pair's."""
    kern = kernels(required=True)
    use_normals = metric != "point_to_point"
    usable = target.normal_ok_ext if use_normals else target.found_ext
    tn = target.normals_ext if use_normals else target.points_ext
    rej, conv = cfg.rejection, cfg.convergence
    sigma = rej.initial_sigma if rejection_sigma is None else rejection_sigma
    params = np.array([rej.max_distance, rej.trim_fraction, rej.median_factor, rej.min_distance, sigma])
    n = len(src)
    dist = np.empty(n)
    idx = np.empty(n, dtype=np.int64)
    keep = np.empty(n, dtype=bool)
    T, code, it, _n_sel, step = kern.icp_loop_2d(
        src, T0, *_grid(target.index), target.points_ext, tn, usable, use_normals, float(target.max_distance),
        _REJ[rej.kind], plain_rejection, params, _W[cfg.weighting.kind], _KER[cfg.minimizer.kernel],
        float(cfg.minimizer.kernel_scale), count_weights if count_weights is not None else np.empty(0),
        count_weights is not None, int(conv.max_iterations), float(conv.translation_tol),
        float(conv.rotation_tol), float(conv.relative_cost_tol), float(conv.max_oscillation), int(conv.min_pairs),
        float(cycle_tol), dist, idx, keep)
    return T, int(code), int(it), float(step), dist, idx, keep


def stop_reason(kern: ModuleType, code: int, step: float, n_sel: int, cfg: Any) -> tuple[bool, str]:
    """``(converged, reason)`` of a stop code, worded as the numpy loop words it."""
    conv = cfg.convergence
    if code == kern.STOP_UPDATE:
        return True, "converged: update below tolerance"
    if code == kern.STOP_COST:
        return True, "converged: relative cost decrease below tolerance"
    if code == kern.STOP_CYCLE:
        return True, f"converged: correspondences cycle (step {step:.2g})"
    if code == kern.STOP_FEW_PAIRS:
        return False, f"too few pairs: {n_sel} < {conv.min_pairs} within reach"
    if code == kern.STOP_ZERO_WEIGHTS:
        return False, "all pair weights are zero"
    if code == kern.STOP_SINGULAR:
        return False, "degenerate: singular normal equations (the pairs do not constrain the pose)"
    if code == kern.STOP_NONFINITE:
        return False, "degenerate: non-finite update"
    if not math.isfinite(step):  # pragma: no cover - defensive
        log.debug("compiled ICP loop ended with a non-finite step")
    return False, f"max_iterations ({conv.max_iterations}) reached"
