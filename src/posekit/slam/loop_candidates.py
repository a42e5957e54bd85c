"""Loop-closure candidates from the graph's pose uncertainty and the estimated distance.

The relative uncertainty of two nodes is approximated along the most certain path between them
(a Dijkstra projection, Olson 2009 / Bosse et al. 2004; Karto and slam_toolbox accumulate
covariance along the shortest path the same way): the path is the one with the smallest sum of
``σ_xy² + (σ_θ·lever)²`` over its edges (translation variance plus the rotation variance seen at
a fixed lever arm, ``LoopClosureConfig.lever_arm``), so the window shrinks after loop closures tie the graph together.  Along that
path :func:`path_uncertainty` then adds up the translation variances ``V_xy``, the rotation
variances ``V_θ`` and the length ``L``: heading errors spread along a path of length ``L`` move
its far end by ``V_θ L² / 12`` (m², the mean squared lever of a loop, ``(L/2)² / 3``), so the
translation uncertainty ``σ² = V_xy + V_θ L² / 12`` grows with the loop as drift does -- a
100-m loop is searched metres wide, a 10-m one centimetres.  An older node is a candidate when
its estimated distance to the new node is within ``search_radius + sigma_gate·σ``; the nearest
ones are verified first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from posekit.slam.config import LoopClosureConfig

__all__ = ["Candidate", "PathUncertainty", "edge_variances", "find_candidates", "path_uncertainty",
           "path_variances"]

@dataclass(frozen=True)
class Candidate:
    """An older node to verify against: its index, estimated distance (m) and relative σ (m)."""

    node: int
    distance: float
    sigma: float


def path_variances(num_nodes: int, edges: np.ndarray, variances: np.ndarray, source: int) -> np.ndarray:
    """``(N,)`` smallest accumulated variance (m²) from ``source`` to every node (inf if unreachable).

    Parameters
    ----------
    edges
        ``(M, 2)`` node indices.
    variances
        ``(M,)`` variance contributed by each edge (m²).
    """
    if len(edges) == 0:
        out = np.full(num_nodes, np.inf)
        out[source] = 0.0
        return out
    w = np.maximum(np.asarray(variances, dtype=np.float64), 1e-12)
    m = csr_matrix((w, (edges[:, 0], edges[:, 1])), shape=(num_nodes, num_nodes))
    return dijkstra(m, directed=False, indices=source)


@dataclass(frozen=True)
class PathUncertainty:
    """Relative uncertainty of every node to one source node (see the module text).

    Attributes
    ----------
    sigma_xy
        ``(N,)`` translation standard deviation (m); inf where unreachable.
    sigma_theta
        ``(N,)`` rotation standard deviation (rad); inf where unreachable.
    """

    sigma_xy: np.ndarray
    sigma_theta: np.ndarray


def _pair_matrix(num_nodes: int, edges: np.ndarray, weight: np.ndarray, values: list[np.ndarray]) -> list[csr_matrix]:
    """Sparse matrices of ``values`` at ``(min, max)`` of each node pair (read as undirected), keeping the
    lowest-``weight`` edge of a pair."""
    a = np.minimum(edges[:, 0], edges[:, 1])
    b = np.maximum(edges[:, 0], edges[:, 1])
    order = np.lexsort((weight, b, a))
    first = np.ones(len(order), bool)
    first[1:] = (a[order][1:] != a[order][:-1]) | (b[order][1:] != b[order][:-1])
    keep = order[first]
    out = []
    for v in values:
        vv = np.maximum(np.asarray(v, dtype=np.float64)[keep], 1e-12)
        out.append(csr_matrix((vv, (a[keep], b[keep])), shape=(num_nodes, num_nodes)))
    return out


def path_uncertainty(num_nodes: int, edges: np.ndarray, var_xy: np.ndarray, var_theta: np.ndarray,
                     lengths: np.ndarray, source: int, *,
                     lever_arm: float = LoopClosureConfig.lever_arm) -> PathUncertainty:
    """Uncertainty of every node relative to ``source`` along its most certain path.

    Parameters
    ----------
    edges
        ``(M, 2)`` node indices.
    var_xy, var_theta
        ``(M,)`` translation (m², mean of the two axes) and rotation (rad²) variance of each edge.
    lengths
        ``(M,)`` length of each edge (m).
    lever_arm
        Distance (m) at which an edge's rotation variance is turned into translation variance for
        the choice of the path (:attr:`~posekit.slam.config.LoopClosureConfig.lever_arm`).
    """
    inf = np.full(num_nodes, np.inf)
    if len(edges) == 0:
        inf[source] = 0.0
        return PathUncertainty(sigma_xy=inf.copy(), sigma_theta=inf)
    edges = np.asarray(edges, dtype=np.int64)
    w = np.asarray(var_xy, dtype=np.float64) + np.asarray(var_theta, dtype=np.float64) * lever_arm**2
    mw, mxy, mth, mlen = _pair_matrix(num_nodes, edges, w, [w, var_xy, var_theta, lengths])
    _, pred = dijkstra(mw, directed=False, indices=source, return_predecessors=True)
    child = np.flatnonzero(pred >= 0)
    parent = pred[child]
    # the shortest-path tree; on a tree every path is unique, so Dijkstra over it sums each quantity
    lo, hi = np.minimum(parent, child), np.maximum(parent, child)  # the pair matrices hold (min, max)
    sums = []
    for m in (mxy, mth, mlen):
        vals = np.asarray(m[lo, hi]).ravel() if len(child) else np.zeros(0)
        tree = csr_matrix((np.maximum(vals, 1e-12), (parent, child)), shape=(num_nodes, num_nodes))
        sums.append(dijkstra(tree, directed=False, indices=source))
    v_xy, v_th, length = sums
    sigma_xy = np.sqrt(v_xy + v_th * length**2 / 12.0)
    return PathUncertainty(sigma_xy=sigma_xy, sigma_theta=np.sqrt(v_th))


def edge_variances(information: np.ndarray) -> tuple[float, float]:
    """Translation (m², mean of the two axes) and rotation (rad²) variance of an edge with ``(3, 3)`` information."""
    cov = np.linalg.inv(information)
    return float(0.5 * (cov[0, 0] + cov[1, 1])), float(cov[2, 2])


def find_candidates(new: int, poses_xytheta: np.ndarray, path_length: np.ndarray, variance: np.ndarray,
                    config: LoopClosureConfig) -> list[Candidate]:
    """Older nodes worth verifying against node ``new``.

    Parameters
    ----------
    new
        Index of the new node.
    poses_xytheta
        ``(N, 3)`` current estimates of all nodes.
    path_length
        ``(N,)`` distance travelled at each node (m).
    variance
        ``(N,)`` relative translation variance to node ``new`` (m², from :func:`path_uncertainty`
        squared, or :func:`path_variances`).
    """
    old = np.arange(0, max(0, new - config.min_node_gap + 1))
    if len(old) == 0:
        return []
    old = old[path_length[new] - path_length[old] >= config.min_path_length]
    if len(old) == 0:
        return []
    d = np.hypot(*(poses_xytheta[old, :2] - poses_xytheta[new, :2]).T)
    sigma = np.sqrt(np.minimum(variance[old], 1e6))
    ok = d <= config.search_radius + config.sigma_gate * np.minimum(sigma, config.max_window_xy)
    old, d, sigma = old[ok], d[ok], sigma[ok]
    out: list[Candidate] = []
    taken: list[int] = []
    for k in np.argsort(d):
        j = int(old[k])
        if any(abs(j - t) <= config.submap_nodes for t in taken):
            continue
        out.append(Candidate(node=j, distance=float(d[k]), sigma=float(sigma[k])))
        taken.append(j)
        if len(out) >= config.max_candidates:
            break
    return out
