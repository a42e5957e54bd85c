"""Typed access to a pose graph's prior arrays.

:class:`~posekit.types.posegraph.PoseGraph` accepts ``None`` for ``prior_poses`` and
``prior_information`` and replaces it by an empty array when it is built, so after
construction both are always arrays; these accessors state that to the type checker and
raise a :class:`~posekit.errors.DataError` if a caller has set one back to ``None``.
"""

from __future__ import annotations

import numpy as np

from posekit.errors import DataError
from posekit.types.posegraph import PoseGraph

__all__ = ["prior_information", "prior_poses"]


def prior_poses(graph: PoseGraph) -> np.ndarray:
    """``(P, d+1, d+1)`` prior poses ``T_world_node`` of ``graph.prior_nodes``.

    Raises
    ------
    DataError
        ``graph.prior_poses`` is ``None`` (set after the graph was built).
    """
    poses = graph.prior_poses
    if poses is None:
        raise DataError("pose graph has no prior_poses array (None); build it through PoseGraph(...)")
    return poses


def prior_information(graph: PoseGraph) -> np.ndarray:
    """``(P, t, t)`` information matrices of the priors (``t`` = 3 in 2D, 6 in 3D).

    Raises
    ------
    DataError
        ``graph.prior_information`` is ``None`` (set after the graph was built).
    """
    info = graph.prior_information
    if info is None:
        raise DataError("pose graph has no prior_information array (None); build it through PoseGraph(...)")
    return info
