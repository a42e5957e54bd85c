"""g2o pose-graph text files (SE(2) and SE(3)), read and write.

Supported tags
--------------
``VERTEX_SE2 id x y theta``; ``EDGE_SE2 i j dx dy dtheta`` + 6 upper-triangle **information**
values (x, y, theta); ``VERTEX_SE3:QUAT id x y z qx qy qz qw``; ``EDGE_SE3:QUAT i j dx dy dz qx
qy qz qw`` + 21 upper-triangle information values ordered (x, y, z, rx, ry, rz);
``EDGE_PRIOR_SE2 id x y theta`` + 6 and ``EDGE_SE3_PRIOR id param x y z qx qy qz qw`` + 21
(absolute priors); ``FIX id`` (node held constant).

Files without ``VERTEX`` lines hold no poses: the graph comes back with identity placeholders
and ``poses_missing=True``; :func:`posekit.graph.init_chain.fill_missing_poses` chains the
edges along a spanning tree (odometry first), as GTSAM's ``readG2o`` does.  Such a graph is
written back without ``VERTEX`` lines.

Conventions
-----------
The information of ``EDGE_SE3:QUAT`` is stored as in the file.  g2o itself applies it to the
quaternion's vector part (about half the rotation angle) while GTSAM/Ceres/SE-Sync apply it to
the rotation vector; :func:`posekit.graph.solver.optimize` lets you choose (``se3_residual``).

Tags that only carry display data (``VERTEX_TAG``, ``ROBOTLASER1``, ``PARAMS_SE3OFFSET``,
``VERTEX_CAM``…) are skipped with one warning per tag; landmark tags (``VERTEX_XY``,
``EDGE_SE2_XY``, ``VERTEX_TRACKXYZ``, ``EDGE_SE3_TRACKXYZ``, …) and any other unknown tag are
a :class:`~posekit.errors.FormatError` unless ``skip_unknown=True``.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from os import PathLike
from pathlib import Path

import numpy as np

from posekit.errors import DataError, FormatError
from posekit.geometry.quaternion import matrix_from_quaternion_xyzw, quaternion_xyzw_from_matrix
from posekit.geometry.se2 import se2_from_xytheta, xytheta_from_se2
from posekit.io.registry import FormatSpec
from posekit.io.textlines import iter_line_chunks
from posekit.types.posegraph import PoseGraph, loop_mask_from_ids
from posekit.util.atomic import atomic_write
from posekit.util.progress import Progress, report

__all__ = ["FORMATS", "INFORMATION_POLICIES", "information_from_upper", "read_g2o", "repair_information",
           "upper_from_information", "write_g2o"]

log = logging.getLogger(__name__)

SAFE_SKIP = {"VERTEX_TAG", "ROBOTLASER1", "PARAMS_SE3OFFSET", "PARAMS_CAMERACALIB", "VERTEX_CAM",
             "VERTEX_ELLIPSE", "EDGE_ELLIPSE"}

# tag -> (dimension, number of values after the tag)
_COUNTS = {
    "VERTEX_SE2": (2, 4), "EDGE_SE2": (2, 2 + 3 + 6), "EDGE_PRIOR_SE2": (2, 1 + 3 + 6),
    "VERTEX_SE3:QUAT": (3, 8), "EDGE_SE3:QUAT": (3, 2 + 7 + 21), "EDGE_SE3_PRIOR": (3, 2 + 7 + 21),
    "FIX": (0, None),
}


def information_from_upper(upper: np.ndarray, size: int) -> np.ndarray:
    """Symmetric ``(M, size, size)`` matrices from row-major upper triangles ``(M, size(size+1)/2)``."""
    upper = np.asarray(upper, dtype=np.float64).reshape(len(upper), size * (size + 1) // 2)
    rows, cols = np.triu_indices(size)
    out = np.zeros((len(upper), size, size))
    out[:, rows, cols] = upper
    out[:, cols, rows] = upper
    return out


def upper_from_information(info: np.ndarray) -> np.ndarray:
    """Row-major upper triangles ``(M, size(size+1)/2)`` of ``(M, size, size)`` matrices."""
    size = info.shape[-1]
    rows, cols = np.triu_indices(size)
    return info[:, rows, cols]


def _numbered_lines(path: Path) -> Iterator[tuple[int, str]]:
    """``(line number, text)`` of a plain, ``.gz`` or ``.bz2`` file (UTF-8, undecodable bytes replaced).

    Streams through :func:`~posekit.io.textlines.iter_line_chunks`: only regular files, a capped
    decompressed size, and long runs of blank lines skipped cheaply.
    """
    for chunk in iter_line_chunks(path):
        for line_no, raw in chunk.numbered():
            yield line_no, raw.decode("utf-8", "replace")


#: Node ids must fit a signed 64-bit integer.
_ID_LIMIT = 1 << 63


def _node_ids(path: Path, line_no: int, tag: str, tokens: list[str]) -> None:
    """Refuse node ids that are not integers (``1.5``, ``1e3``) or do not fit 64 bits, naming the line."""
    for token in tokens:
        try:
            value = int(token)
        except ValueError:
            raise FormatError(path, f"expected an integer node id after {tag}, got {token[:40]!r}",
                              line=line_no) from None
        if not -_ID_LIMIT < value < _ID_LIMIT:
            raise FormatError(path, f"node id {token[:40]} after {tag} does not fit a 64-bit integer",
                              line=line_no)


def _numbers(path: Path, line_no: int, tag: str, fields: list[str], expected: int | None) -> list[float]:
    if expected is not None and len(fields) != expected:
        raise FormatError(path, f"expected {expected} numbers after {tag}, got {len(fields)}", line=line_no)
    try:
        values = [float(v) for v in fields]
    except ValueError:
        bad = next(v for v in fields if not _is_float(v))
        raise FormatError(path, f"non-numeric value {bad!r} after {tag}", line=line_no) from None
    if not all(np.isfinite(values)):
        raise FormatError(path, f"NaN or infinite value after {tag}", line=line_no)
    return values


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


INFORMATION_POLICIES = ("strict", "nearest_pd", "isotropic")


def repair_information(path: Path, info: np.ndarray, lines: np.ndarray, what: str, policy: str) -> np.ndarray:
    """Information matrices ``(M, t, t)`` under ``policy`` (see :func:`read_g2o`).

    ``strict``: unchanged (then :func:`_check_information` refuses a bad block); ``nearest_pd``
    (also read as the older ``nearest-pd``):
    each block that is not positive definite (or not symmetric) is replaced by the nearest
    positive-definite matrix of its symmetric part -- eigenvalues clipped to ``1e-9`` times the
    largest absolute one -- with one warning giving the count and the first lines; ``isotropic``:
    every block becomes SE-Sync's ``diag(τ I_d, 2κ I)`` (``τ = d / tr(Σ_tt)``, ``κ`` from the
    rotation block as SE-Sync reads it; the translation and rotation blocks are inverted
    separately, so a block whose full matrix is indefinite still gives weights).
    """
    policy = policy.replace("-", "_")
    if policy not in INFORMATION_POLICIES:
        raise DataError(f"information policy must be one of {', '.join(INFORMATION_POLICIES)}, got {policy!r}")
    _check_finite(path, info, lines, what)
    if len(info) == 0 or policy == "strict":
        return info
    t = info.shape[1]
    d = 2 if t == 3 else 3
    if policy == "isotropic":
        out = np.zeros_like(info)
        sym = 0.5 * (info + np.swapaxes(info, 1, 2))
        with np.errstate(all="ignore"):
            try:
                tau = d / np.trace(np.linalg.inv(sym[:, :d, :d]), axis1=1, axis2=2)
                if d == 2:
                    kappa = sym[:, 2, 2]
                else:
                    kappa = 3.0 / (2.0 * np.trace(np.linalg.inv(sym[:, 3:, 3:]), axis1=1, axis2=2))
            except np.linalg.LinAlgError as exc:
                raise FormatError(path, f"{what} information: a translation or rotation block is singular ({exc})") from exc
        bad = ~(np.isfinite(tau) & np.isfinite(kappa) & (tau > 0) & (kappa > 0))
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise FormatError(path, f"{what} information gives no positive isotropic weights (tau {tau[k]:.4g}, "
                                    f"kappa {kappa[k]:.4g})", line=int(lines[k]))
        idx = np.arange(d)
        out[:, idx, idx] = tau[:, None]
        rot = np.arange(d, t)
        out[:, rot, rot] = 2.0 * kappa[:, None]
        return out
    sym = 0.5 * (info + np.swapaxes(info, 1, 2))
    asym = np.abs(info - sym).max(axis=(1, 2)) > 1e-9 * np.maximum(np.abs(info).max(axis=(1, 2)), 1e-300)
    try:
        eig, vec = np.linalg.eigh(sym)
    except np.linalg.LinAlgError as exc:
        raise FormatError(path, f"{what} information matrices cannot be decomposed ({exc})",
                          line=int(lines[0])) from None
    scale = np.maximum(np.abs(eig).max(axis=1), 1e-300)
    floor = 1e-9 * scale
    bad = (eig[:, 0] <= 0) | asym  # what strict refuses (tiny positive eigenvalues are legal, if ill-conditioned)
    if not bad.any():
        return info
    clipped = np.maximum(eig[bad], floor[bad, None])
    out = info.copy()
    out[bad] = np.einsum("mij,mj,mkj->mik", vec[bad], clipped, vec[bad])
    first = ", ".join(str(int(v)) for v in lines[np.flatnonzero(bad)[:5]])
    log.warning("%s: %d %s information matrices are not symmetric positive definite (first at lines %s): "
                "replaced by the nearest positive-definite ones (information='nearest_pd'; 'strict' refuses them, "
                "'isotropic' uses SE-Sync's weights)", path, int(bad.sum()), what, first)
    return out


def _check_finite(path: Path, info: np.ndarray, lines: np.ndarray, what: str) -> None:
    """Raise FormatError at the first line whose information matrix overflows (inf or NaN entries,
    e.g. a square-root information of 1e200 squared)."""
    finite = np.isfinite(info).all(axis=(1, 2)) if len(info) else np.ones(0, dtype=bool)
    if not finite.all():
        k = int(np.flatnonzero(~finite)[0])
        raise FormatError(path, f"{what} information matrix has entries too large for float64 (they overflow)",
                          line=int(lines[k]))


def _check_information(path: Path, info: np.ndarray, lines: np.ndarray, what: str) -> None:
    """Raise FormatError at the first line whose information matrix is not positive definite."""
    if len(info) == 0:
        return
    _check_finite(path, info, lines, what)
    try:
        eig = np.linalg.eigvalsh(info)
    except np.linalg.LinAlgError as exc:
        raise FormatError(path, f"{what} information matrices cannot be decomposed ({exc})",
                          line=int(lines[0])) from None
    bad = eig[:, 0] <= 0
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        raise FormatError(path, f"{what} information matrix is not positive definite "
                                f"(smallest eigenvalue {eig[k, 0]:.4g})", line=int(lines[k]))


def _quat_to_matrix(path: Path, q_xyzw: np.ndarray, lines: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(q_xyzw, axis=1)
    bad = np.abs(norm - 1.0) > 1e-2
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        raise FormatError(path, f"quaternion (qx qy qz qw) has norm {norm[k]:.6g}, expected 1",
                          line=int(lines[k]))
    return matrix_from_quaternion_xyzw(q_xyzw / norm[:, None])


def read_g2o(path: str | PathLike[str], *, skip_unknown: bool = False, information: str = "nearest_pd",
             progress: Progress | None = None) -> PoseGraph:
    """Read a g2o SE(2) or SE(3) pose graph.

    Parameters
    ----------
    path
        ``.g2o`` file (optionally ``.gz``/``.bz2``).
    skip_unknown
        Skip unknown tags with a warning instead of raising :class:`FormatError`.
    information
        What to do with edge and prior information matrices that are not symmetric positive
        definite (some published graphs have thousands): ``"nearest_pd"`` (default) repairs them
        with a warning naming the count and the first lines, ``"isotropic"`` replaces every block
        by SE-Sync's isotropic weights, ``"strict"`` refuses the file at the first bad line
        (:func:`repair_information`).

    Returns
    -------
    PoseGraph
        Node ids in file order of their ``VERTEX`` lines (or sorted ids when there are none;
        then ``poses_missing`` is True, see the module notes).

    Raises
    ------
    FormatError
        A malformed line (the error names the file and line).
    DataError
        A file without ``VERTEX`` lines whose graph is not connected.
    """
    path = Path(path)
    if not path.exists():
        raise FormatError(path, "no such file")
    dim = 0
    vertices: dict[int, tuple[list[float], int]] = {}
    edge_vals: list[list[float]] = []
    edge_lines: list[int] = []
    prior_vals: list[list[float]] = []
    prior_lines: list[int] = []
    fixed: list[tuple[int, int]] = []
    warned: set[str] = set()
    for line_no, raw in _numbered_lines(path):
        fields = raw.split()
        if not fields or fields[0].startswith("#"):
            continue
        tag = fields[0]
        spec = _COUNTS.get(tag)
        if spec is None:
            if tag in SAFE_SKIP or skip_unknown:
                if tag not in warned:
                    log.warning("%s:%d: skipping g2o tag %s (not used by pose-graph optimisation)",
                                path, line_no, tag)
                    warned.add(tag)
                continue
            raise FormatError(path, f"unknown g2o tag {tag!r}; posekit reads VERTEX_SE2, EDGE_SE2, "
                                    "VERTEX_SE3:QUAT, EDGE_SE3:QUAT, EDGE_PRIOR_SE2, EDGE_SE3_PRIOR, "
                                    "FIX (pass skip_unknown=True to skip it)", line=line_no)
        tag_dim, count = spec
        if tag == "FIX":
            _node_ids(path, line_no, tag, fields[1:])
            for v in _numbers(path, line_no, tag, fields[1:], None):
                fixed.append((int(v), line_no))
            continue
        if dim and tag_dim != dim:
            raise FormatError(path, f"{tag} is a {tag_dim}D tag in a {dim}D graph", line=line_no)
        dim = tag_dim
        values = _numbers(path, line_no, tag, fields[1:], count)
        _node_ids(path, line_no, tag, fields[1:2] if tag.startswith("VERTEX") or "PRIOR" in tag else fields[1:3])
        if tag.startswith("VERTEX"):
            vid = int(values[0])
            if vid in vertices:
                raise FormatError(path, f"duplicate vertex id {vid} (first defined on line "
                                        f"{vertices[vid][1]})", line=line_no)
            vertices[vid] = (values[1:], line_no)
        elif "PRIOR" in tag:
            if tag == "EDGE_SE3_PRIOR":
                values = values[:1] + values[2:]  # drop the offset parameter id
            prior_vals.append(values)
            prior_lines.append(line_no)
        else:
            if int(values[0]) == int(values[1]):
                raise FormatError(path, f"edge from node {int(values[0])} to itself", line=line_no)
            edge_vals.append(values)
            edge_lines.append(line_no)
        if line_no % 20000 == 0:
            report(progress, line_no, None)
    if dim == 0:
        raise FormatError(path, "no VERTEX or EDGE lines: not a g2o pose graph")
    edges_arr = np.array(edge_vals, dtype=np.float64) if edge_vals else np.zeros((0, 30))
    lines_arr = np.array(edge_lines, dtype=np.int64)
    graph = _build(path, dim, vertices, edges_arr, lines_arr, prior_vals, prior_lines, fixed, information)
    report(progress, 1, 1)
    return graph


def _build(path: Path, dim: int, vertices: dict, edges_arr: np.ndarray, lines_arr: np.ndarray,
           prior_vals: list, prior_lines: list, fixed: list, information: str = "nearest_pd") -> PoseGraph:
    t = 3 if dim == 2 else 6
    has_vertices = bool(vertices)
    if has_vertices:
        ids = np.fromiter(vertices.keys(), dtype=np.int64, count=len(vertices))
    else:
        ids = np.unique(edges_arr[:, :2].astype(np.int64)) if len(edges_arr) else np.zeros(0, np.int64)
    order = np.argsort(ids)
    sorted_ids = ids[order]

    def lookup(node_ids: np.ndarray, lines: np.ndarray, what: str) -> np.ndarray:
        flat = node_ids.reshape(len(node_ids), -1)
        if len(ids) == 0:
            raise FormatError(path, f"{what} refers to node {int(flat[0, 0])}, which has no VERTEX line",
                              line=int(lines[0]))
        pos = np.clip(np.searchsorted(sorted_ids, flat), 0, len(ids) - 1)
        ok = sorted_ids[pos] == flat
        if not np.all(ok):
            r, c = np.argwhere(~ok)[0]
            raise FormatError(path, f"{what} refers to node {int(flat[r, c])}, which has no VERTEX line",
                              line=int(lines[r]))
        return order[pos].reshape(node_ids.shape)

    m = len(edges_arr)
    edge_ids = edges_arr[:, :2].astype(np.int64)
    edges = lookup(edge_ids, lines_arr, "edge") if m else np.zeros((0, 2), np.int64)
    if dim == 2:
        meas = se2_from_xytheta(edges_arr[:, 2:5]) if m else np.zeros((0, 3, 3))
        info = information_from_upper(edges_arr[:, 5:11], 3)
    else:
        meas = np.tile(np.eye(4), (m, 1, 1))
        if m:
            meas[:, :3, :3] = _quat_to_matrix(path, edges_arr[:, 5:9], lines_arr)
            meas[:, :3, 3] = edges_arr[:, 2:5]
        info = information_from_upper(edges_arr[:, 9:30], 6)
    info = repair_information(path, info, lines_arr, "edge", information)
    _check_information(path, info, lines_arr, "edge")

    if has_vertices:
        vals = np.array([vertices[int(i)][0] for i in ids], dtype=np.float64)
        vlines = np.array([vertices[int(i)][1] for i in ids], dtype=np.int64)
        if dim == 2:
            poses = se2_from_xytheta(vals)
        else:
            poses = np.tile(np.eye(4), (len(ids), 1, 1))
            poses[:, :3, :3] = _quat_to_matrix(path, vals[:, 3:7], vlines)
            poses[:, :3, 3] = vals[:, :3]
    else:
        poses = np.tile(np.eye(dim + 1), (len(ids), 1, 1))

    # priors
    pv = np.array(prior_vals, dtype=np.float64) if prior_vals else np.zeros((0, 29))
    pl = np.array(prior_lines, dtype=np.int64)
    if len(pv):
        pn = lookup(pv[:, 0].astype(np.int64), pl, "prior")
        if dim == 2:
            ppose = se2_from_xytheta(pv[:, 1:4])
            pinfo = information_from_upper(pv[:, 4:10], 3)
        else:
            ppose = np.tile(np.eye(4), (len(pv), 1, 1))
            ppose[:, :3, :3] = _quat_to_matrix(path, pv[:, 4:8], pl)
            ppose[:, :3, 3] = pv[:, 1:4]
            pinfo = information_from_upper(pv[:, 8:29], 6)
        pinfo = repair_information(path, pinfo, pl, "prior", information)
        _check_information(path, pinfo, pl, "prior")
    else:
        pn = np.zeros(0, np.int64)
        ppose = np.zeros((0, dim + 1, dim + 1))
        pinfo = np.zeros((0, t, t))
    fixed_idx = np.zeros(0, np.int64)
    if fixed:
        fid = np.array([f[0] for f in fixed], dtype=np.int64)
        fixed_idx = lookup(fid, np.array([f[1] for f in fixed]), "FIX")
    try:
        graph = PoseGraph(dim=dim, ids=ids, poses=poses, edges=edges, measurements=meas, information=info,
                          is_loop=loop_mask_from_ids(ids, edges), prior_nodes=pn, prior_poses=ppose,
                          prior_information=pinfo, fixed_nodes=fixed_idx, poses_missing=not has_vertices)
    except DataError as exc:
        raise FormatError(path, str(exc)) from exc
    if not has_vertices:
        graph.check_connected(str(path))  # the edges alone must tie the nodes together
    return graph


def _fmt_rows(rows: np.ndarray) -> list[str]:
    return [" ".join(repr(v) for v in row.tolist()) for row in rows]


def write_g2o(graph: PoseGraph, path: str | PathLike[str], *, write_vertices: bool | None = None) -> None:
    """Write a pose graph as g2o text (atomically), shortest round-trip float text (exact).

    ``write_vertices``: write ``VERTEX`` lines; ``None`` (default) writes them unless the graph's
    poses are missing (``graph.poses_missing``: its source held none).
    """
    if write_vertices is None:
        write_vertices = not graph.poses_missing
    lines: list[str] = []
    ids = graph.ids
    e_ids = ids[graph.edges]
    if graph.dim == 2:
        if write_vertices:
            vals = np.column_stack([ids, xytheta_from_se2(graph.poses)])
            lines += ["VERTEX_SE2 " + f"{int(r[0])} " + s.split(" ", 1)[1] for r, s in zip(vals, _fmt_rows(vals))]
        body = np.column_stack([xytheta_from_se2(graph.measurements), upper_from_information(graph.information)])
        lines += [f"EDGE_SE2 {a} {b} {s}" for (a, b), s in zip(e_ids, _fmt_rows(body))]
        if len(graph.prior_nodes):
            body = np.column_stack([xytheta_from_se2(graph.prior_poses), upper_from_information(graph.prior_information)])
            lines += [f"EDGE_PRIOR_SE2 {ids[n]} {s}" for n, s in zip(graph.prior_nodes, _fmt_rows(body))]
    else:
        def tq(T: np.ndarray) -> np.ndarray:
            return np.column_stack([T[:, :3, 3], quaternion_xyzw_from_matrix(T[:, :3, :3])])

        if write_vertices:
            vals = tq(graph.poses)
            lines += [f"VERTEX_SE3:QUAT {i} {s}" for i, s in zip(ids, _fmt_rows(vals))]
        body = np.column_stack([tq(graph.measurements), upper_from_information(graph.information)])
        lines += [f"EDGE_SE3:QUAT {a} {b} {s}" for (a, b), s in zip(e_ids, _fmt_rows(body))]
        if len(graph.prior_nodes):
            body = np.column_stack([tq(graph.prior_poses), upper_from_information(graph.prior_information)])
            lines += [f"EDGE_SE3_PRIOR {ids[n]} 0 {s}" for n, s in zip(graph.prior_nodes, _fmt_rows(body))]
    if len(graph.fixed_nodes):
        lines.append("FIX " + " ".join(str(ids[n]) for n in graph.fixed_nodes))
    with atomic_write(path, "w") as handle:
        handle.write("\n".join(lines) + "\n")


def summarize_g2o(path: Path, progress: Progress | None = None) -> dict:
    """Counts and pose bounds of a g2o file (no bounds when it has no ``VERTEX`` lines)."""
    graph = read_g2o(path, progress=progress)
    xyz = graph.poses[:, :graph.dim, graph.dim]
    if graph.poses_missing:  # no VERTEX lines: no positions to bound
        xyz = xyz[:0]
    return {"dimension": f"SE({graph.dim})", "vertices": graph.num_nodes, "edges": graph.num_edges,
            "loop_closures": graph.num_loops, "priors": len(graph.prior_nodes),
            "components": len(graph.components()),
            "bounds_min": xyz.min(axis=0).round(3).tolist() if len(xyz) else [],
            "bounds_max": xyz.max(axis=0).round(3).tolist() if len(xyz) else []}


def _sniff(path: Path, head: bytes) -> bool:
    text = head.decode("utf-8", errors="replace")
    return any(line.split(" ", 1)[0] in _COUNTS for line in text.splitlines()[:20])


FORMATS = [FormatSpec(name="g2o", description="g2o pose graph (SE2/SE3 text)", suffixes=(".g2o", ".g2o.gz"),
                      summarize=summarize_g2o, sniff=_sniff, readers={"posegraph": read_g2o},
                      writers={"posegraph": write_g2o}, priority=1)]
