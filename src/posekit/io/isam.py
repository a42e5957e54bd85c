"""iSAM / TORO-style pose-graph text (edges only), read and write.

Lines
-----
``ODOMETRY i j dx dy dtheta r11 r12 r13 r22 r23 r33`` (``EDGE2`` is a synonym) and
``EDGE3 i j dx dy dz roll pitch yaw`` + 21 upper-triangle values (x, y, z, roll, pitch, yaw).

The 6 / 21 numbers are the upper triangle of the **square-root information** matrix ``R``
(``Omega = R^T R``), as iSAM writes them.  Some published files store the information itself
(the staged ``sphere2500_isam.txt``: its values match the g2o file's information, not its
square root); read those with ``information="full"``.  The 3D rotation order is
``R = Rz(yaw) Ry(pitch) Rx(roll)`` and the rotation block of ``R``/``Omega`` is converted to
posekit's rotation-vector order (rx, ry, rz) by reversing (roll, pitch, yaw) -> (x, y, z) axes
one to one (small-angle identity: roll~rx, pitch~ry, yaw~rz).

The text holds no poses: graphs come back with identity placeholders and ``poses_missing=True``
(:func:`posekit.graph.init_chain.fill_missing_poses` chains the edges).  ``LANDMARK``/``POINT``
lines are a :class:`~posekit.errors.FormatError` (pose graphs only); comments start with ``#``.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path
from typing import Literal

import numpy as np

from posekit.errors import DataError, FormatError
from posekit.geometry.euler import euler_zyx_from_matrix, matrix_from_euler_zyx
from posekit.geometry.se2 import se2_from_xytheta, xytheta_from_se2
from posekit.io.g2o import (
    _check_information,
    _node_ids,
    _numbered_lines,
    _numbers,
    information_from_upper,
    upper_from_information,
)
from posekit.io.registry import FormatSpec
from posekit.types.posegraph import PoseGraph, loop_mask_from_ids
from posekit.util.atomic import atomic_write
from posekit.util.progress import Progress, report

__all__ = ["FORMATS", "read_isam", "write_isam"]

_TAGS = {"ODOMETRY": (2, 11), "EDGE2": (2, 11), "EDGE3": (3, 2 + 6 + 21)}


def read_isam(path: str | PathLike[str], *, information: Literal["sqrt", "full"] = "sqrt",
              progress: Progress | None = None) -> PoseGraph:
    """Read an iSAM text pose graph (see module docstring); its poses are missing.

    Raises
    ------
    FormatError
        A malformed line (the error names the file and line).
    DataError
        A graph that is not connected.
    """
    if information not in ("sqrt", "full"):
        raise DataError(f"information must be 'sqrt' or 'full', got {information!r}")
    path = Path(path)
    if not path.exists():
        raise FormatError(path, "no such file")
    rows: list[list[float]] = []
    lines: list[int] = []
    dim = 0
    for line_no, raw in _numbered_lines(path):
        fields = raw.split()
        if not fields or fields[0].startswith("#"):
            continue
        spec = _TAGS.get(fields[0])
        if spec is None:
            raise FormatError(path, f"unknown iSAM line {fields[0]!r}; posekit reads ODOMETRY, EDGE2 and "
                                    "EDGE3 (pose graphs without landmarks)", line=line_no)
        if dim and spec[0] != dim:
            raise FormatError(path, f"{fields[0]} is a {spec[0]}D line in a {dim}D graph", line=line_no)
        dim = spec[0]
        values = _numbers(path, line_no, fields[0], fields[1:], spec[1])
        _node_ids(path, line_no, fields[0], fields[1:3])
        if int(values[0]) == int(values[1]):
            raise FormatError(path, f"edge from node {int(values[0])} to itself", line=line_no)
        rows.append(values)
        lines.append(line_no)
    if not rows:
        raise FormatError(path, "no ODOMETRY/EDGE2/EDGE3 lines: not an iSAM pose graph")
    arr = np.array(rows)
    line_arr = np.array(lines)
    size = 3 if dim == 2 else 6
    upper = information_from_upper(arr[:, 2 + size:], size)
    if information == "sqrt":
        tri = np.triu(upper)
        with np.errstate(over="ignore", invalid="ignore"):  # overflow is refused by _check_information
            info = np.matmul(np.swapaxes(tri, 1, 2), tri)
    else:
        info = upper
    _check_information(path, info, line_arr, "edge")
    ids = np.unique(arr[:, :2].astype(np.int64))
    edges = np.searchsorted(ids, arr[:, :2].astype(np.int64))
    if dim == 2:
        meas = se2_from_xytheta(arr[:, 2:5])
    else:
        meas = np.tile(np.eye(4), (len(arr), 1, 1))
        meas[:, :3, :3] = matrix_from_euler_zyx(arr[:, 5], arr[:, 6], arr[:, 7])
        meas[:, :3, 3] = arr[:, 2:5]
    graph = PoseGraph(dim=dim, ids=ids, poses=np.tile(np.eye(dim + 1), (len(ids), 1, 1)), edges=edges,
                      measurements=meas, information=info, is_loop=loop_mask_from_ids(ids, edges),
                      poses_missing=True)
    graph.check_connected(str(path))  # the edges alone must tie the nodes together
    report(progress, 1, 1)
    return graph


def write_isam(graph: PoseGraph, path: str | PathLike[str]) -> None:
    """Write edges as iSAM text with square-root information (atomically)."""
    if len(graph.prior_nodes) or len(graph.fixed_nodes):
        raise DataError("iSAM text has no priors or fixed nodes; write g2o instead")
    sqrt_info = np.swapaxes(np.linalg.cholesky(graph.information), 1, 2)  # Omega = R^T R, R upper
    e_ids = graph.ids[graph.edges]
    if graph.dim == 2:
        body = np.column_stack([xytheta_from_se2(graph.measurements), upper_from_information(sqrt_info)])
        tag = "EDGE2"
    else:
        roll, pitch, yaw = euler_zyx_from_matrix(graph.measurements[:, :3, :3])
        body = np.column_stack([graph.measurements[:, :3, 3], roll, pitch, yaw, upper_from_information(sqrt_info)])
        tag = "EDGE3"
    with atomic_write(path, "w") as handle:
        for (a, b), row in zip(e_ids, body):
            handle.write(f"{tag} {a} {b} " + " ".join(repr(v) for v in row.tolist()) + "\n")


def _summarize(path: Path, progress: Progress | None = None) -> dict:
    graph = read_isam(path, progress=progress)
    return {"dimension": f"SE({graph.dim})", "vertices": graph.num_nodes, "edges": graph.num_edges,
            "loop_closures": graph.num_loops, "information": "square root (iSAM)"}


def _sniff(path: Path, head: bytes) -> bool:
    text = head.decode("utf-8", errors="replace")
    first = [ln.split(" ", 1)[0] for ln in text.splitlines()[:10] if ln.strip()]
    return bool(first) and first[0] in _TAGS


FORMATS = [FormatSpec(name="isam", description="iSAM/TORO pose-graph text (square-root information)",
                      suffixes=("_isam.txt", ".isam", ".isam.txt"), summarize=_summarize, sniff=_sniff,
                      readers={"posegraph": read_isam}, writers={"posegraph": write_isam})]
