"""Seeded generator of false loop closures for robustness experiments.

Policy "random" (Sünderhauf & Protzel 2012): each false closure links two random nodes at least
``min_gap`` ids apart with a random relative pose (translation uniform in a box of
``+-translation_range`` metres, rotation uniform in angle), and the information matrix of a
randomly chosen true loop closure, so that it looks like a real one.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from posekit.errors import DataError
from posekit.geometry.quaternion import matrix_from_quaternion_wxyz
from posekit.geometry.so2 import so2_from_angle
from posekit.types.posegraph import PoseGraph

__all__ = ["add_false_loop_closures"]


def add_false_loop_closures(graph: PoseGraph, fraction: float, *, rng: np.random.Generator | None = None,
                            min_gap: int = 10, translation_range: float = 10.0) -> tuple[PoseGraph, np.ndarray]:
    """A copy of ``graph`` with ``round(fraction * loops)`` false loop closures appended.

    Parameters
    ----------
    fraction
        Number of false closures relative to the graph's (correct) loop closures, e.g. 0.5.
    rng
        Random generator (default ``np.random.default_rng(0)``).

    Returns
    -------
    graph, is_outlier
        The new graph (false edges appended, flagged ``is_loop``) and an ``(M',)`` bool mask of
        the false edges.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    n_loops = graph.num_loops
    if n_loops == 0:
        raise DataError("the graph has no loop closures to take the information matrices from")
    count = round(fraction * n_loops)
    n = graph.num_nodes
    i = rng.integers(0, n, size=4 * count + 16)
    j = rng.integers(0, n, size=4 * count + 16)
    ok = np.abs(i - j) >= min_gap
    i, j = i[ok][:count], j[ok][:count]
    if len(i) < count:
        raise DataError(f"graph too small for {count} false closures with min_gap {min_gap}")
    d = graph.dim
    loop_info = graph.information[graph.is_loop]
    info = loop_info[rng.integers(0, len(loop_info), size=count)]
    meas = np.tile(np.eye(d + 1), (count, 1, 1))
    meas[:, :d, d] = rng.uniform(-translation_range, translation_range, size=(count, d))
    if d == 2:
        meas[:, :2, :2] = so2_from_angle(rng.uniform(-np.pi, np.pi, size=count))
    else:
        q = rng.normal(size=(count, 4))
        meas[:, :3, :3] = matrix_from_quaternion_wxyz(q / np.linalg.norm(q, axis=1, keepdims=True))
    out = replace(graph, edges=np.concatenate([graph.edges, np.column_stack([i, j])]),
                  measurements=np.concatenate([graph.measurements, meas]),
                  information=np.concatenate([graph.information, info]),
                  is_loop=np.concatenate([graph.is_loop, np.ones(count, bool)]))
    is_outlier = np.concatenate([np.zeros(graph.num_edges, bool), np.ones(count, bool)])
    return out, is_outlier
