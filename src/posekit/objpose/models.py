"""Object models with a point-to-surface distance and outward surface normals.

Every model is expressed in its own frame: boxes and cylinders are centred at the origin with
the cylinder axis (and the box's third dimension) along +z. ``surface_distance`` is the exact
unsigned Euclidean distance (m) from points to the model surface; ``closest_normal`` is the
outward normal of the surface point closest to each query point, used to count only
measurements that a camera could actually see on that face (see :mod:`.likelihood`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import cast

import numpy as np
from scipy.spatial import cKDTree

from posekit.errors import ConfigError, DataError, FormatError
from posekit.io.ply import read_ply_mesh
from posekit.objpose.distance_field import DistanceField
from posekit.types.cloud import model_units

__all__ = ["BoxModel", "CylinderModel", "DistanceFieldConfig", "ObjectModel", "PointModel", "model_from_spec"]

log = logging.getLogger(__name__)


class ObjectModel:
    """Interface: ``surface_distance``, ``closest_normal``, ``sample_surface``, ``radius``."""

    #: True when the model is symmetric about its z axis (rotation about z unobservable).
    axially_symmetric: bool = False

    @property
    def radius(self) -> float:  # pragma: no cover - interface
        """Radius (m) of the smallest origin-centred sphere holding the model."""
        raise NotImplementedError

    def surface_distance(self, points: np.ndarray) -> np.ndarray:  # pragma: no cover
        """``(..., 3)`` points in the model frame (m) -> ``(...)`` unsigned distance (m)."""
        raise NotImplementedError

    def closest_normal(self, points: np.ndarray) -> np.ndarray:  # pragma: no cover
        """``(..., 3)`` points (model frame) -> ``(..., 3)`` outward normal of the closest face."""
        raise NotImplementedError

    def distance_and_normal(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Both :meth:`surface_distance` and :meth:`closest_normal` in one pass."""
        return self.surface_distance(points), self.closest_normal(points)

    def distance_and_normal_xyz(self, x: np.ndarray, y: np.ndarray, z: np.ndarray
                                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`distance_and_normal` on coordinate arrays: ``x, y, z`` of one shape (model
        frame, m) -> ``(dist, nx, ny, nz)`` of that shape.

        The likelihood's inner loop: laid out component by component, the elementwise work runs
        on contiguous rows instead of reducing over a short last axis. The default stacks the
        components and calls :meth:`distance_and_normal`; boxes and cylinders override it.
        """
        d, n = self.distance_and_normal(np.stack([x, y, z], axis=-1))
        return d, n[..., 0], n[..., 1], n[..., 2]

    def surface_distance_xyz(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
        """:meth:`surface_distance` on coordinate arrays (see :meth:`distance_and_normal_xyz`)."""
        return self.surface_distance(np.stack([x, y, z], axis=-1))

    def sample_surface(self, n: int, rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``n`` points spread uniformly by area over the surface, with their outward normals."""
        raise NotImplementedError  # pragma: no cover

    def describe(self) -> dict:
        raise NotImplementedError  # pragma: no cover


@dataclass(frozen=True)
class BoxModel(ObjectModel):
    """A box of edge lengths ``size = (sx, sy, sz)`` (m), centred at the origin, axis aligned."""

    size: tuple[float, float, float]

    def __post_init__(self) -> None:
        s = tuple(float(v) for v in self.size)
        if len(s) != 3 or not all(np.isfinite(v) and v > 0 for v in s):
            raise ConfigError(f"box needs 3 positive edge lengths (m), got {self.size}")
        object.__setattr__(self, "size", s)

    @property
    def half(self) -> np.ndarray:
        return 0.5 * np.asarray(self.size)

    @property
    def radius(self) -> float:
        return float(np.linalg.norm(self.half))

    def surface_distance(self, points: np.ndarray) -> np.ndarray:
        q = np.abs(points) - self.half
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
        inside = np.minimum(q.max(axis=-1), 0.0)          # <= 0: minus depth below nearest face
        return outside - inside

    def closest_normal(self, points: np.ndarray) -> np.ndarray:
        return self.distance_and_normal(points)[1]

    def distance_and_normal(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # per component (no reductions over the short last axis: this is the inner loop)
        h = self.half
        x, y, z = points[..., 0], points[..., 1], points[..., 2]
        qx, qy, qz = np.abs(x) - h[0], np.abs(y) - h[1], np.abs(z) - h[2]
        qmax = np.maximum(np.maximum(qx, qy), qz)
        ox, oy, oz = np.maximum(qx, 0.0), np.maximum(qy, 0.0), np.maximum(qz, 0.0)
        dist = np.sqrt(ox * ox + oy * oy + oz * oz) - np.minimum(qmax, 0.0)
        # the face whose plane is nearest (largest q), outside and inside alike
        n = np.empty(points.shape)
        n[..., 0] = np.where(qx == qmax, np.where(x < 0, -1.0, 1.0), 0.0)
        n[..., 1] = np.where(qy == qmax, np.where(y < 0, -1.0, 1.0), 0.0)
        n[..., 2] = np.where(qz == qmax, np.where(z < 0, -1.0, 1.0), 0.0)
        return dist, n

    def distance_and_normal_xyz(self, x, y, z):
        h = self.half
        qx, qy, qz = np.abs(x) - h[0], np.abs(y) - h[1], np.abs(z) - h[2]
        qmax = np.maximum(np.maximum(qx, qy), qz)
        ox, oy, oz = np.maximum(qx, 0.0), np.maximum(qy, 0.0), np.maximum(qz, 0.0)
        dist = np.sqrt(ox * ox + oy * oy + oz * oz) - np.minimum(qmax, 0.0)
        # +-1 on the nearest face's axis (the sign of the coordinate), 0 elsewhere
        nx = np.copysign(qx == qmax, x, dtype=np.float64)
        ny = np.copysign(qy == qmax, y, dtype=np.float64)
        nz = np.copysign(qz == qmax, z, dtype=np.float64)
        return dist, nx, ny, nz

    def surface_distance_xyz(self, x, y, z):
        h = self.half
        qx, qy, qz = np.abs(x) - h[0], np.abs(y) - h[1], np.abs(z) - h[2]
        ox, oy, oz = np.maximum(qx, 0.0), np.maximum(qy, 0.0), np.maximum(qz, 0.0)
        return np.sqrt(ox * ox + oy * oy + oz * oz) - np.minimum(np.maximum(np.maximum(qx, qy), qz), 0.0)

    def sample_surface(self, n: int, rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
        rng = np.random.default_rng(0) if rng is None else rng
        h = self.half
        areas = np.array([h[1] * h[2], h[1] * h[2], h[0] * h[2], h[0] * h[2], h[0] * h[1], h[0] * h[1]])
        face = rng.choice(6, size=n, p=areas / areas.sum())
        pts = rng.uniform(-1, 1, size=(n, 3)) * h
        axis, sign = face // 2, np.where(face % 2 == 0, 1.0, -1.0)
        pts[np.arange(n), axis] = sign * h[axis]
        nrm = np.zeros((n, 3))
        nrm[np.arange(n), axis] = sign
        return pts, nrm

    def describe(self) -> dict:
        return {"kind": "box", "size_m": list(self.size)}


@dataclass(frozen=True)
class CylinderModel(ObjectModel):
    """A closed cylinder of ``radius_m`` and ``height`` (m) about +z, centred at the origin.

    ``closed_top=False`` models a cup: no lid, so nothing is measured on the top disc (the
    inside wall is approximated by the outer wall, thin-walled).
    """

    radius_m: float
    height: float
    closed_top: bool = True
    axially_symmetric = True

    @property
    def two_sided(self) -> bool:
        """An open cup is seen from inside too: the likelihood skips the facing test."""
        return not self.closed_top

    def __post_init__(self) -> None:
        if not (self.radius_m > 0 and self.height > 0 and np.isfinite(self.radius_m) and np.isfinite(self.height)):
            raise ConfigError(f"cylinder needs radius > 0 and height > 0 (m), got {self.radius_m}, {self.height}")

    @property
    def radius(self) -> float:
        return float(np.hypot(self.radius_m, 0.5 * self.height))

    def _parts(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rho = np.hypot(points[..., 0], points[..., 1])
        dr = rho - self.radius_m                      # radial offset from the wall
        dz = np.abs(points[..., 2]) - 0.5 * self.height   # axial offset from the cap planes
        return rho, dr, dz

    def surface_distance(self, points: np.ndarray) -> np.ndarray:
        rho, dr, dz = self._parts(points)
        wall = np.hypot(dr, np.maximum(dz, 0.0))       # to the side wall (finite height)
        cap_r = np.maximum(rho - self.radius_m, 0.0)
        cap = np.hypot(dz, cap_r)                      # to the cap disc
        if not self.closed_top:
            bottom_dz = np.abs(points[..., 2] + 0.5 * self.height)
            cap = np.hypot(bottom_dz, cap_r)
        return np.minimum(wall, cap)

    def closest_normal(self, points: np.ndarray) -> np.ndarray:
        return self.distance_and_normal(points)[1]

    def distance_and_normal(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rho, dr, dz = self._parts(points)
        wall = np.hypot(dr, np.maximum(dz, 0.0))
        cap_r = np.maximum(rho - self.radius_m, 0.0)
        cap = np.hypot(dz, cap_r)
        if not self.closed_top:
            cap = np.hypot(np.abs(points[..., 2] + 0.5 * self.height), cap_r)
        n = np.zeros(points.shape)
        safe = np.maximum(rho, 1e-12)
        n[..., 0] = points[..., 0] / safe
        n[..., 1] = points[..., 1] / safe
        on_cap = cap < wall
        capn = np.zeros(points.shape)
        capn[..., 2] = np.where(points[..., 2] >= 0, 1.0, -1.0) if self.closed_top else -1.0
        return np.minimum(wall, cap), np.where(on_cap[..., None], capn, n)

    def _distance_xyz(self, x, y, z):
        rho = np.sqrt(x * x + y * y)
        dr = rho - self.radius_m
        dz = np.abs(z) - 0.5 * self.height
        dzp = np.maximum(dz, 0.0)
        wall = np.sqrt(dr * dr + dzp * dzp)
        cap_r = np.maximum(dr, 0.0)
        cz = dz if self.closed_top else np.abs(z + 0.5 * self.height)
        cap = np.sqrt(cz * cz + cap_r * cap_r)
        return rho, wall, cap

    def surface_distance_xyz(self, x, y, z):
        _, wall, cap = self._distance_xyz(x, y, z)
        return np.minimum(wall, cap)

    def distance_and_normal_xyz(self, x, y, z):
        rho, wall, cap = self._distance_xyz(x, y, z)
        on_cap = cap < wall
        inv = 1.0 / np.maximum(rho, 1e-12)
        nx = np.where(on_cap, 0.0, x * inv)
        ny = np.where(on_cap, 0.0, y * inv)
        capz = np.where(z >= 0, 1.0, -1.0) if self.closed_top else -1.0
        nz = np.where(on_cap, capz, 0.0)
        return np.minimum(wall, cap), nx, ny, nz

    def sample_surface(self, n: int, rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
        rng = np.random.default_rng(0) if rng is None else rng
        r, h = self.radius_m, self.height
        a_wall, a_cap = 2 * np.pi * r * h, np.pi * r * r
        caps = 2 if self.closed_top else 1
        p = np.array([a_wall] + [a_cap] * caps)
        part = rng.choice(len(p), size=n, p=p / p.sum())
        phi = rng.uniform(0, 2 * np.pi, n)
        rad = np.where(part == 0, r, r * np.sqrt(rng.uniform(0, 1, n)))
        z = np.where(part == 0, rng.uniform(-h / 2, h / 2, n), np.where(part == 1, -h / 2, h / 2))
        pts = np.stack([rad * np.cos(phi), rad * np.sin(phi), z], axis=1)
        nrm = np.stack([np.cos(phi), np.sin(phi), np.zeros(n)], axis=1)
        nrm[part == 1] = [0, 0, -1]
        nrm[part == 2] = [0, 0, 1]
        return pts, nrm

    def describe(self) -> dict:
        return {"kind": "cylinder", "radius_m": self.radius_m, "height_m": self.height,
                "closed_top": self.closed_top}


@dataclass(frozen=True)
class DistanceFieldConfig:
    """A point model's distance field (:meth:`PointModel.distance_field`).

    Attributes
    ----------
    enabled
        The likelihood looks distances up in the field (False: a k-d tree query per point).
    cell_factor, min_cell
        Voxel edge as a fraction of the model radius, and its floor (m).
    margin_factor
        The margin around the samples as a fraction of the radius (at least the widest
        surface width asked for, see :meth:`PointModel.distance_field`).
    """

    enabled: bool = True
    cell_factor: float = 0.02
    min_cell: float = 0.0005
    margin_factor: float = 0.5


@dataclass(frozen=True, eq=False)
class PointModel(ObjectModel):
    """Any mesh or point model, as dense surface samples with normals (model frame, m).

    The distance is to the nearest sample, so it overestimates the true surface distance by at
    most about half the sample spacing; sample densely (``from_mesh(..., n=20000)``).
    """

    points: np.ndarray
    normals: np.ndarray
    name: str = "points"
    field_config: DistanceFieldConfig = field(default_factory=DistanceFieldConfig)
    _tree: cKDTree = field(init=False, repr=False)

    @property
    def use_distance_field(self) -> bool:
        """The likelihood looks distances up in :meth:`distance_field` (``field_config.enabled``)."""
        return self.field_config.enabled

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=np.float64)
        nrm = np.asarray(self.normals, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 4 or not np.isfinite(pts).all():
            raise DataError(f"point model needs >= 4 finite (N, 3) points, got shape {pts.shape}")
        if nrm.shape != pts.shape:
            raise DataError(f"point model normals must match points {pts.shape}, got {nrm.shape}")
        centre = 0.5 * (pts.min(0) + pts.max(0))
        object.__setattr__(self, "points", pts - centre)
        nn = np.linalg.norm(nrm, axis=1, keepdims=True)
        object.__setattr__(self, "normals", nrm / np.maximum(nn, 1e-12))
        object.__setattr__(self, "_tree", cKDTree(self.points))

    @classmethod
    def from_mesh(cls, vertices: np.ndarray, faces: np.ndarray, *, n: int = 20000,
                  rng: np.random.Generator | None = None, name: str = "mesh") -> PointModel:
        """Area-uniform samples of a triangle mesh ``(V, 3)`` vertices (m), ``(F, 3)`` faces.

        The model frame is re-centred on the bounding-box centre of the vertices.
        """
        rng = np.random.default_rng(0) if rng is None else rng
        v = np.asarray(vertices, dtype=np.float64)
        f = np.asarray(faces, dtype=np.int64)
        if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
            raise DataError(f"mesh needs (F, 3) triangle faces, got shape {f.shape}")
        a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        cross = np.cross(b - a, c - a)
        area = 0.5 * np.linalg.norm(cross, axis=1)
        if area.sum() <= 0:
            raise DataError("mesh has zero surface area")
        tri = rng.choice(len(f), size=n, p=area / area.sum())
        u, w = rng.uniform(size=(2, n))
        flip = u + w > 1
        u[flip], w[flip] = 1 - u[flip], 1 - w[flip]
        pts = a[tri] + u[:, None] * (b[tri] - a[tri]) + w[:, None] * (c[tri] - a[tri])
        return cls(pts, cross[tri], name=name)

    @property
    def radius(self) -> float:
        return float(np.linalg.norm(self.points, axis=1).max())

    def surface_distance(self, points: np.ndarray) -> np.ndarray:
        d, _ = self._tree.query(points.reshape(-1, 3))
        return d.reshape(points.shape[:-1])

    def distance_field(self, reach: float = 0.0) -> DistanceField:
        """The model's :class:`~posekit.objpose.distance_field.DistanceField`, built on first
        use: voxels of ``field_config.cell_factor`` × the radius (at least ``min_cell``), over
        the samples grown by ``max(margin_factor × radius, reach)`` plus two voxels. ``reach``
        (m) is the widest surface width the caller tests (the Scaling Series' ``eps``, half
        the radius by default): a cached field narrower than that is rebuilt wider, so a large
        ``eps_initial`` never turns inliers into ``inf``."""
        cfg = self.field_config
        margin = max(cfg.margin_factor * self.radius, float(reach))
        cached: tuple[float, DistanceField] | None = getattr(self, "_field", None)
        if cached is None or cached[0] < margin:
            cell = max(cfg.min_cell, cfg.cell_factor * self.radius)
            cached = (margin, DistanceField.build(self.points, self.normals, margin=margin + 2 * cell, cell=cell))
            object.__setattr__(self, "_field", cached)
        return cached[1]

    def distance_and_normal_xyz(self, x, y, z):
        """The likelihood's lookup from the :meth:`distance_field` (the distance to the disc of
        a sample nearest the point's voxel; ``inf`` beyond the field's margin)."""
        if not self.use_distance_field:
            return super().distance_and_normal_xyz(x, y, z)
        return self.distance_field().query_xyz(x, y, z)

    def surface_distance_xyz(self, x, y, z):
        if not self.use_distance_field:
            return super().surface_distance_xyz(x, y, z)
        return self.distance_field().query_xyz(x, y, z)[0]

    def closest_normal(self, points: np.ndarray) -> np.ndarray:
        return self.distance_and_normal(points)[1]

    def distance_and_normal(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d, i = self._tree.query(points.reshape(-1, 3))
        return d.reshape(points.shape[:-1]), self.normals[i].reshape(points.shape)

    def sample_surface(self, n: int, rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
        rng = np.random.default_rng(0) if rng is None else rng
        i = rng.choice(len(self.points), size=min(n, len(self.points)), replace=False)
        return self.points[i], self.normals[i]

    def describe(self) -> dict:
        return {"kind": "points", "name": self.name, "n_points": len(self.points), "radius_m": self.radius}


def _spec_numbers(spec: str, parts: list[str], n: int) -> list[float]:
    """The ``n`` sizes (m) of a box or cylinder spec; :class:`ConfigError` for anything else."""
    try:
        values = [float(v) for v in parts]
    except ValueError as exc:
        raise ConfigError(f"model spec {spec!r}: expected box:SXxSYxSZ or cylinder:R,H in metres") from exc
    if len(values) != n:
        raise ConfigError(f"model spec {spec!r}: expected box:SXxSYxSZ or cylinder:R,H in metres")
    return values


def _read_mesh(path: Path) -> tuple[np.ndarray, np.ndarray, str | None]:
    """Vertices, faces and the noted units (a PLY's ``comment units ...``; else ``None``) of a mesh file."""
    if path.suffix.lower() == ".ply":
        mesh = read_ply_mesh(path)
        return mesh.vertices, mesh.faces, (mesh.units if mesh.units != "m" else None)
    import trimesh

    try:
        tm = cast("trimesh.Trimesh", trimesh.load(path, force="mesh"))
    except (ValueError, OSError) as exc:
        raise FormatError(path, f"expected a triangle mesh (.ply/.stl/.obj/.off): {exc}") from exc
    return np.asarray(tm.vertices), np.asarray(tm.faces), None


def model_from_spec(spec: str, *, units: str = "auto", auto_mm_above: float = 5.0) -> ObjectModel:
    """Parse ``box:SXxSYxSZ``, ``cylinder:R,H``, ``cup:R,H`` (open top) or a mesh path.

    Parameters
    ----------
    spec
        The model: shape sizes in metres, or a mesh file (.ply/.stl/.obj/.off; PLY read by
        posekit, the others by trimesh).
    units
        A mesh file's units (``m``, ``cm``, ``mm``), or ``auto``: the PLY's ``comment units``
        line, else the rule of ``posekit train`` (mm when the bounding-box diagonal exceeds
        ``auto_mm_above``, else m). The mesh is scaled to metres. Ignored for shapes.
    auto_mm_above
        See ``units``.

    Returns
    -------
    ObjectModel
        The model, in metres.

    Raises
    ------
    ConfigError
        A malformed shape, or a path that does not exist.
    FormatError
        A mesh file that cannot be read.
    """
    kind, _, rest = spec.partition(":")
    kind = kind.lower()
    if kind == "box":
        sx, sy, sz = _spec_numbers(spec, rest.lower().split("x"), 3)
        return BoxModel((sx, sy, sz))
    if kind in ("cylinder", "cup"):
        r, h = _spec_numbers(spec, rest.split(","), 2)
        return CylinderModel(r, h, closed_top=(kind == "cylinder"))
    path = Path(spec)
    if not path.exists():
        raise ConfigError(f"model {spec!r} is neither box:..., cylinder:R,H, cup:R,H nor an existing mesh file")
    vertices, faces, noted = _read_mesh(path)
    scale, found = model_units(vertices, [units, noted], auto_mm_above=auto_mm_above, what=path.name)
    if found != "m":
        log.info("%s: mesh in %s, scaled by %g to metres", path, found, scale)
    return PointModel.from_mesh(np.asarray(vertices, dtype=np.float64) * scale, np.asarray(faces), name=path.name)
