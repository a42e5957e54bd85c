"""Point clouds and triangle meshes.

:class:`PointCloud` holds ``xyz`` (N, 3) float64 plus optional per-point attributes and, for
clouds from depth cameras, the organized ``width × height`` grid (row-major: point
``r * width + c`` is pixel row ``r``, column ``c``).  Invalid pixels keep NaN coordinates so
the grid stays intact; :meth:`PointCloud.finite` drops them.  Every operation returns a new
object; the arrays given to the constructor are copied, never modified.

:class:`TriangleMesh` holds vertices (V, 3), triangles (F, 3) and optional per-vertex normals,
colours and extra fields, with a ``units`` note ("m" or "mm"; BOP models are in mm).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from posekit.errors import ArgumentError, ArgumentTypeError, DataError
from posekit.geometry.quaternion import matrix_from_quaternion_wxyz, quaternion_wxyz_from_matrix

__all__ = ["UNIT_SCALE_TO_M", "PointCloud", "TriangleMesh", "Viewpoint", "model_units"]

UNIT_SCALE_TO_M = {"m": 1.0, "cm": 0.01, "mm": 0.001}


def model_units(points: np.ndarray, choices: Sequence[str | None], *, auto_mm_above: float = 5.0,
                what: str = "model") -> tuple[float, str]:
    """The units of a model's coordinates and their scale to metres (the rule of ``posekit train``).

    Parameters
    ----------
    points
        (N, 3) model points or mesh vertices, in the file's units.
    choices
        Units in order of precedence (an override, the file's note, a setting); the first that
        is neither ``None`` nor ``"auto"`` wins.
    auto_mm_above
        With no choice: ``"mm"`` when the bounding-box diagonal exceeds this, else ``"m"``.
    what
        The model's name in error messages.

    Returns
    -------
    tuple of (float, str)
        Metres per unit, and the units.

    Raises
    ------
    DataError
        A chosen unit other than ``m``, ``cm`` or ``mm``.
    """
    units = next((u for u in choices if u is not None and u != "auto"), None)
    if units is None:
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        diag = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0))) if len(pts) else 0.0
        units = "mm" if diag > auto_mm_above else "m"
    if units not in UNIT_SCALE_TO_M:
        raise DataError(f"model {what}: unknown units {units!r}; use m, cm or mm")
    return UNIT_SCALE_TO_M[units], units


def _as_points(name: str, value: Any, n: int | None) -> np.ndarray:
    arr = np.array(value, dtype=np.float64, copy=True)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ArgumentError(f"{name} must have shape (N, 3), got {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise ArgumentError(f"{name} has {arr.shape[0]} rows, expected {n}")
    return arr


def _per_point(name: str, value: Any, n: int, dtype: Any | None = None) -> np.ndarray:
    arr = np.array(value, dtype=dtype, copy=True)
    if arr.ndim == 0 or arr.shape[0] != n:
        raise ArgumentError(f"{name} must have one entry per point ({n}), got shape {arr.shape}")
    return arr


@dataclass(frozen=True, eq=False)
class Viewpoint:
    """The sensor pose a cloud was acquired from: ``T_cloud_sensor``.

    Attributes
    ----------
    origin
        (3,) sensor origin in the cloud frame, metres.
    quat_wxyz
        (4,) unit quaternion (w, x, y, z) of the sensor orientation in the cloud frame.
        PCD files store ``VIEWPOINT tx ty tz qw qx qy qz`` in this order.
    """

    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))
    quat_wxyz: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))

    def __post_init__(self) -> None:
        origin = np.array(self.origin, dtype=np.float64).reshape(-1)
        quat = np.array(self.quat_wxyz, dtype=np.float64).reshape(-1)
        if origin.shape != (3,) or quat.shape != (4,):
            raise ArgumentError(f"viewpoint needs a (3,) origin and a (4,) quat_wxyz, got {origin.shape}, {quat.shape}")
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "quat_wxyz", quat)

    @property
    def is_identity(self) -> bool:
        return bool(np.all(self.origin == 0) and np.all(self.quat_wxyz == [1, 0, 0, 0]))

    def equals(self, other: Viewpoint, atol: float = 1e-9) -> bool:
        return bool(np.allclose(self.origin, other.origin, atol=atol)
                    and np.allclose(self.quat_wxyz, other.quat_wxyz, atol=atol))


@dataclass(frozen=True, eq=False)
class PointCloud:
    """A set of 3-D points with optional per-point attributes.

    Attributes
    ----------
    xyz
        (N, 3) float64 coordinates in the cloud frame, metres unless the source says otherwise.
        Organized clouds keep NaN rows for invalid pixels.
    normals
        (N, 3) float64 unit normals, or None.
    colors
        (N, 3) RGB or (N, 4) RGBA: ``uint8`` 0–255, or float in [0, 1]; or None.
    labels
        (N,) int64 segment/class labels, or None.
    intensities
        (N,) float64 return intensities (sensor units), or None.
    fields
        Any other named per-point arrays, each (N,) or (N, k), dtype kept as read
        (e.g. PCD ``curvature``).
    width, height
        Organized size: ``height > 1`` means the points form a ``height × width`` image
        (row-major).  Unorganized clouds have ``height == 1`` and ``width == N``.
    viewpoint
        Sensor pose the cloud was acquired from (:class:`Viewpoint`).
    """

    xyz: np.ndarray
    normals: np.ndarray | None = None
    colors: np.ndarray | None = None
    labels: np.ndarray | None = None
    intensities: np.ndarray | None = None
    fields: Mapping[str, np.ndarray] = field(default_factory=dict)
    width: int | None = None
    height: int = 1
    viewpoint: Viewpoint = field(default_factory=Viewpoint)

    def __post_init__(self) -> None:
        xyz = _as_points("xyz", self.xyz, None)
        n = xyz.shape[0]
        object.__setattr__(self, "xyz", xyz)
        if self.normals is not None:
            object.__setattr__(self, "normals", _as_points("normals", self.normals, n))
        if self.colors is not None:
            colors = np.array(self.colors, copy=True)
            if colors.ndim != 2 or colors.shape[0] != n or colors.shape[1] not in (3, 4):
                raise ArgumentError(f"colors must have shape (N, 3) or (N, 4) with N={n}, got {colors.shape}")
            if colors.dtype != np.uint8:
                if not np.issubdtype(colors.dtype, np.floating):
                    raise ArgumentError(f"colors must be uint8 (0-255) or float (0-1), got {colors.dtype}")
                colors = colors.astype(np.float64)
            object.__setattr__(self, "colors", colors)
        if self.labels is not None:
            labels = _per_point("labels", self.labels, n)
            if not np.issubdtype(labels.dtype, np.integer):
                raise ArgumentError(f"labels must be integers, got {labels.dtype}")
            object.__setattr__(self, "labels", labels.astype(np.int64).reshape(n))
        if self.intensities is not None:
            object.__setattr__(self, "intensities",
                               _per_point("intensities", self.intensities, n, np.float64).reshape(n))
        extra = {}
        for name, value in dict(self.fields).items():
            if name in ("x", "y", "z"):
                raise ArgumentError(f"extra field name {name!r} clashes with xyz")
            extra[str(name)] = _per_point(f"field {name!r}", value, n)
        object.__setattr__(self, "fields", extra)
        width = n if self.width is None else int(self.width)
        height = int(self.height)
        if width * height != n:
            raise ArgumentError(f"organized size {width} x {height} = {width * height} does not match {n} points")
        object.__setattr__(self, "width", width)
        object.__setattr__(self, "height", height)
        if not isinstance(self.viewpoint, Viewpoint):
            raise ArgumentTypeError("viewpoint must be a Viewpoint")

    # ------------------------------------------------------------------ properties
    def __len__(self) -> int:
        return int(self.xyz.shape[0])

    @property
    def num_points(self) -> int:
        return len(self)

    @property
    def is_organized(self) -> bool:
        """True when the points form a ``height × width`` grid (``height > 1``, as in PCL)."""
        return self.height > 1

    def finite_mask(self) -> np.ndarray:
        """(N,) bool: the points whose three coordinates are all finite."""
        return np.isfinite(self.xyz).all(axis=1)

    @property
    def num_finite(self) -> int:
        return int(self.finite_mask().sum())

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(min, max) corners (3,) over the finite points; raises ValueError when there are none."""
        finite = self.xyz[self.finite_mask()]
        if finite.shape[0] == 0:
            raise ArgumentError("the cloud has no finite points")
        return finite.min(axis=0), finite.max(axis=0)

    def grid(self, values: np.ndarray | None = None) -> np.ndarray:
        """``values`` (default ``xyz``) reshaped to the organized grid ``(height, width, ...)``."""
        values = self.xyz if values is None else values
        width = self.xyz.shape[0] if self.width is None else self.width  # __post_init__ has filled it in
        return values.reshape((self.height, width) + values.shape[1:])

    def attribute_names(self) -> list[str]:
        """Names of the attributes present besides xyz (``normals``, ``colors``, ... then extras)."""
        names = [n for n in ("normals", "colors", "labels", "intensities") if getattr(self, n) is not None]
        return names + list(self.fields)

    # ------------------------------------------------------------------ new clouds
    def select(self, index: np.ndarray) -> PointCloud:
        """A new unorganized cloud of the points selected by a bool mask or an index array."""
        index = np.asarray(index)
        if index.dtype == bool and index.shape != (len(self),):
            raise ArgumentError(f"mask must have shape ({len(self)},), got {index.shape}")
        pick = (lambda a: None if a is None else a[index])
        xyz = self.xyz[index]
        return PointCloud(xyz=xyz, normals=pick(self.normals), colors=pick(self.colors),
                          labels=pick(self.labels), intensities=pick(self.intensities),
                          fields={k: v[index] for k, v in self.fields.items()},
                          width=xyz.shape[0], height=1, viewpoint=self.viewpoint)

    def finite(self) -> PointCloud:
        """A new unorganized cloud without the points that have a NaN/Inf coordinate."""
        return self.select(self.finite_mask())

    def transform(self, T_new_cloud: np.ndarray) -> PointCloud:
        """The cloud expressed in another frame: ``p_new = R p + t`` for ``T_new_cloud`` (4, 4).

        Normals are rotated, the viewpoint is moved with the points, the organized grid and
        every other attribute are kept.  The input is not modified.
        """

        T = np.asarray(T_new_cloud, dtype=np.float64)
        if T.shape != (4, 4):
            raise ArgumentError(f"T_new_cloud must be a (4, 4) matrix, got {T.shape}")
        R, t = T[:3, :3], T[:3, 3]
        xyz = self.xyz @ R.T + t
        normals = None if self.normals is None else self.normals @ R.T
        R_vp = R @ matrix_from_quaternion_wxyz(self.viewpoint.quat_wxyz)
        viewpoint = Viewpoint(origin=R @ self.viewpoint.origin + t, quat_wxyz=quaternion_wxyz_from_matrix(R_vp))
        return replace(self, xyz=xyz, normals=normals, viewpoint=viewpoint)

    def with_fields(self, **changes: Any) -> PointCloud:
        """A copy with some attributes replaced (``dataclasses.replace`` with validation)."""
        return replace(self, **changes)

    # ------------------------------------------------------------------ comparison
    def allclose(self, other: PointCloud, *, atol: float = 0.0, rtol: float = 0.0) -> bool:
        """True when both clouds hold the same points, attributes, grid and viewpoint.

        NaN compares equal to NaN (organized clouds).  Floats are compared with
        ``atol``/``rtol``; integer attributes exactly.
        """
        if (self.width, self.height) != (other.width, other.height):
            return False
        if not self.viewpoint.equals(other.viewpoint, atol=max(atol, 1e-12)):
            return False
        if set(self.fields) != set(other.fields):
            return False
        pairs = [(self.xyz, other.xyz)]
        for name in ("normals", "colors", "labels", "intensities"):
            a, b = getattr(self, name), getattr(other, name)
            if (a is None) != (b is None):
                return False
            if a is not None:
                pairs.append((a, b))
        pairs += [(self.fields[k], other.fields[k]) for k in self.fields]
        for a, b in pairs:
            if a.shape != b.shape:
                return False
            if np.issubdtype(a.dtype, np.floating) or np.issubdtype(b.dtype, np.floating):
                if not np.allclose(a.astype(np.float64), b.astype(np.float64), atol=atol, rtol=rtol, equal_nan=True):
                    return False
            elif not np.array_equal(a, b):
                return False
        return True

    def __repr__(self) -> str:
        grid = f", organized {self.width}x{self.height}" if self.is_organized else ""
        attrs = ", ".join(self.attribute_names())
        return f"PointCloud({len(self)} points{grid}{', ' + attrs if attrs else ''})"


@dataclass(frozen=True, eq=False)
class TriangleMesh:
    """A triangle mesh.

    Attributes
    ----------
    vertices
        (V, 3) float64 vertex positions, in ``units``.
    faces
        (F, 3) int64 vertex indices of each triangle (counter-clockwise seen from outside
        when the source follows that convention).  May be empty (a vertex-only file).
    vertex_normals
        (V, 3) float64, or None.
    vertex_colors
        (V, 3) / (V, 4) uint8 or float in [0, 1], or None.
    vertex_fields
        Other named per-vertex arrays (e.g. PLY ``confidence``, ``intensity``).
    lines
        (L, 2) int64 line segments (VTK ``LINES``), or None.
    units
        Length unit of ``vertices``: ``"m"`` (default), ``"mm"`` or ``"cm"``.  Files carry no
        unit; readers take it as an argument.  :meth:`to_metres` converts.
    """

    vertices: np.ndarray
    faces: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.int64))
    vertex_normals: np.ndarray | None = None
    vertex_colors: np.ndarray | None = None
    vertex_fields: Mapping[str, np.ndarray] = field(default_factory=dict)
    lines: np.ndarray | None = None
    units: str = "m"

    def __post_init__(self) -> None:
        vertices = _as_points("vertices", self.vertices, None)
        v = vertices.shape[0]
        object.__setattr__(self, "vertices", vertices)
        faces = np.array(self.faces, dtype=np.int64, copy=True).reshape(-1, 3) if np.size(self.faces) else \
            np.zeros((0, 3), dtype=np.int64)
        if faces.size and (faces.min() < 0 or faces.max() >= v):
            raise ArgumentError(f"face indices must lie in [0, {v}), got [{faces.min()}, {faces.max()}]")
        object.__setattr__(self, "faces", faces)
        if self.vertex_normals is not None:
            object.__setattr__(self, "vertex_normals", _as_points("vertex_normals", self.vertex_normals, v))
        if self.vertex_colors is not None:
            colors = np.array(self.vertex_colors, copy=True)
            if colors.ndim != 2 or colors.shape[0] != v or colors.shape[1] not in (3, 4):
                raise ArgumentError(f"vertex_colors must have shape (V, 3) or (V, 4) with V={v}, got {colors.shape}")
            if colors.dtype != np.uint8:
                colors = colors.astype(np.float64)
            object.__setattr__(self, "vertex_colors", colors)
        object.__setattr__(self, "vertex_fields",
                           {str(k): _per_point(f"vertex field {k!r}", a, v) for k, a in dict(self.vertex_fields).items()})
        if self.lines is not None:
            lines = np.array(self.lines, dtype=np.int64, copy=True).reshape(-1, 2)
            if lines.size and (lines.min() < 0 or lines.max() >= v):
                raise ArgumentError(f"line indices must lie in [0, {v})")
            object.__setattr__(self, "lines", lines)
        if self.units not in UNIT_SCALE_TO_M:
            raise ArgumentError(f"units must be one of {sorted(UNIT_SCALE_TO_M)}, got {self.units!r}")

    @property
    def num_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def num_faces(self) -> int:
        return int(self.faces.shape[0])

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(min, max) corners (3,) of the vertices, in ``units``."""
        if self.num_vertices == 0:
            raise ArgumentError("the mesh has no vertices")
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    def to_units(self, units: str) -> TriangleMesh:
        """The same mesh with vertices expressed in ``units`` (``"m"``, ``"cm"``, ``"mm"``)."""
        if units not in UNIT_SCALE_TO_M:
            raise ArgumentError(f"units must be one of {sorted(UNIT_SCALE_TO_M)}, got {units!r}")
        factor = UNIT_SCALE_TO_M[self.units] / UNIT_SCALE_TO_M[units]
        if math.isclose(factor, 1.0):
            return replace(self, units=units)
        return replace(self, vertices=self.vertices * factor, units=units)

    def to_metres(self) -> TriangleMesh:
        """The same mesh in metres."""
        return self.to_units("m")

    def transform(self, T_new_mesh: np.ndarray) -> TriangleMesh:
        """Vertices mapped by ``T_new_mesh`` (4, 4) (translation in the mesh's ``units``); normals rotated."""
        T = np.asarray(T_new_mesh, dtype=np.float64)
        if T.shape != (4, 4):
            raise ArgumentError(f"T_new_mesh must be a (4, 4) matrix, got {T.shape}")
        R, t = T[:3, :3], T[:3, 3]
        normals = None if self.vertex_normals is None else self.vertex_normals @ R.T
        return replace(self, vertices=self.vertices @ R.T + t, vertex_normals=normals)

    def as_point_cloud(self) -> PointCloud:
        """The vertices (with normals, colours and extra fields) as an unorganized cloud.

        Vertex fields named ``intensity``/``intensities`` and ``label``/``labels`` fill the
        cloud's ``intensities``/``labels``.
        """
        extra = dict(self.vertex_fields)
        intensities = extra.pop("intensity", extra.pop("intensities", None))
        labels = extra.pop("label", extra.pop("labels", None))
        if labels is not None and not np.issubdtype(np.asarray(labels).dtype, np.integer):
            extra["label"] = labels
            labels = None
        return PointCloud(xyz=self.vertices, normals=self.vertex_normals, colors=self.vertex_colors,
                          labels=labels, intensities=intensities, fields=extra)

    def allclose(self, other: TriangleMesh, *, atol: float = 0.0, rtol: float = 0.0) -> bool:
        """True when both meshes hold the same geometry, topology and attributes."""
        if self.units != other.units or not np.array_equal(self.faces, other.faces):
            return False
        if (self.lines is None) != (other.lines is None) or (
                self.lines is not None and other.lines is not None
                and not np.array_equal(self.lines, other.lines)):
            return False
        if set(self.vertex_fields) != set(other.vertex_fields):
            return False
        pairs = [(self.vertices, other.vertices)]
        for name in ("vertex_normals", "vertex_colors"):
            a, b = getattr(self, name), getattr(other, name)
            if (a is None) != (b is None):
                return False
            if a is not None:
                pairs.append((a, b))
        pairs += [(self.vertex_fields[k], other.vertex_fields[k]) for k in self.vertex_fields]
        return all(a.shape == b.shape and np.allclose(a.astype(np.float64), b.astype(np.float64),
                                                     atol=atol, rtol=rtol, equal_nan=True) for a, b in pairs)

    def __repr__(self) -> str:
        return f"TriangleMesh({self.num_vertices} vertices, {self.num_faces} faces, units={self.units!r})"
