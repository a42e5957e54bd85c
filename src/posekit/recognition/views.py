"""Training views: viewpoints on a subdivided icosahedron and a virtual depth camera.

Viewpoints (unit directions from the object centre to the camera):

* ``kind="vertices"``: icosahedron vertices after ``level`` midpoint subdivisions, projected
  onto the sphere: 12, 42, 162, 642 … (``10·4^L + 2``);
* ``kind="faces"``: the normalised centres of the faces: 20, 80, 320 … (``20·4^L``), PCL's
  ``render_views_tesselated_sphere`` default (PCL uses Loop subdivision and does not
  normalise; we project onto the sphere so every camera is at the same distance).

**The design's 161 views per object** are reproduced as ``kind="vertices", level=2,
drop_nadir=True``: the 162 vertices minus the one straight below the object (a camera under
the table cannot occur). This is our reading; the thesis does not say how 161 arose.

Rendering is a z-buffer of *splats*: the mesh surface is sampled densely (area-weighted,
seeded), every sample is projected into a pinhole camera, the buffer keeps the smallest
depth per pixel over a 3 × 3 footprint, and a sample is visible when it is within
``depth_tolerance + occlusion_slope · z / f`` of that depth (``z / f`` is the pixel's
footprint at depth z). The slope term lets a surface seen obliquely pass its own splat: a
surface whose depth grows by ``tan θ`` footprints per pixel is self-occluded without it from
θ ≈ 50° on (the silhouettes of every object vanished); the default 6 ≈ tan 80° keeps
surfaces up to 80–85° incidence, the structured-light limit of :mod:`.scene_gen`, while a
back surface seen through a one-pixel hole of the front stays hidden (tested on a 4 mm
plate). One visible sample per pixel (the nearest) forms the view.
Dense point models are rendered the same way from their own points (hidden-point removal by
splatting), so their views are exact subsets of the model points.

Frames: the camera looks along its +z, x right, y down (optical frame); ``T_view_model``
maps model coordinates into the camera frame of the view.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import minimum_filter

from posekit.errors import DataError

__all__ = ["CameraModel", "RenderedView", "camera_pose_looking_at", "icosphere_viewpoints",
           "render_points", "sample_mesh_surface"]


def _icosahedron() -> tuple[np.ndarray, np.ndarray]:
    t = (1 + 5 ** 0.5) / 2
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
                  [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], float)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
                  [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
                  [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])
    return v / np.linalg.norm(v, axis=1, keepdims=True), f


def _subdivide(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    verts = list(map(tuple, v))
    cache: dict[tuple[int, int], int] = {}

    def mid(a: int, b: int) -> int:
        key = (min(a, b), max(a, b))
        if key not in cache:
            m = (np.asarray(verts[a]) + np.asarray(verts[b])) / 2
            verts.append(tuple(m / np.linalg.norm(m)))
            cache[key] = len(verts) - 1
        return cache[key]

    out = []
    for a, b, c in f:
        ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
        out += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
    return np.array(verts), np.array(out)


def icosphere_viewpoints(level: int = 1, kind: str = "faces", *, drop_nadir: bool = False,
                         up: np.ndarray | None = None) -> np.ndarray:
    """``(V, 3)`` unit directions from the object centre to the cameras.

    ``drop_nadir`` removes the one direction closest to ``−up`` (default up = +z of the
    model), e.g. 162 → 161."""
    if level < 0 or level > 5:
        raise DataError(f"icosphere level must be 0..5, got {level}")
    v, f = _icosahedron()
    for _ in range(level):
        v, f = _subdivide(v, f)
    if kind == "vertices":
        dirs = v
    elif kind == "faces":
        c = v[f].mean(axis=1)
        dirs = c / np.linalg.norm(c, axis=1, keepdims=True)
    else:
        raise DataError(f"viewpoint kind must be 'vertices' or 'faces', got {kind!r}")
    if drop_nadir:
        u = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, float) / np.linalg.norm(up)
        dirs = np.delete(dirs, int(np.argmin(dirs @ u)), axis=0)
    return dirs


@dataclass(frozen=True)
class CameraModel:
    """A pinhole depth camera: ``width × height`` pixels, horizontal field of view (deg)."""

    width: int = 150
    height: int = 150
    fov_deg: float = 57.0

    @property
    def focal(self) -> float:
        return self.width / 2 / np.tan(np.radians(self.fov_deg) / 2)


def camera_pose_looking_at(direction: np.ndarray, distance: float,
                           target: np.ndarray | None = None) -> np.ndarray:
    """``T_view_model`` (4, 4) of a camera at ``target + distance · direction`` (model frame,
    m) looking at ``target`` (default the model origin), optical frame (z forward, y down),
    with the model's +z as "up" where possible."""
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    z = -d  # camera looks towards the origin
    up = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.99 else np.array([0.0, 1.0, 0.0])
    x = np.cross(z, up)  # right: -y down means y = z × x
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R_model_view = np.stack([x, y, z], axis=1)
    t_model_view = d * distance + (np.zeros(3) if target is None else np.asarray(target, float))
    T = np.eye(4)
    T[:3, :3] = R_model_view.T
    T[:3, 3] = -R_model_view.T @ t_model_view
    return T


def sample_mesh_surface(vertices: np.ndarray, faces: np.ndarray, n: int,
                        rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``n`` area-weighted surface samples (m) and their face normals ``(n, 3)``."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0:
        raise DataError("mesh has no faces; cannot render views (give a point model instead)")
    rng = rng if rng is not None else np.random.default_rng(0)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    cr = np.cross(b - a, c - a)
    area = 0.5 * np.linalg.norm(cr, axis=1)
    total = area.sum()
    if not total > 0 or not np.isfinite(total):
        raise DataError("mesh is degenerate: its faces have zero total area")
    fi = rng.choice(len(f), size=n, p=area / total)
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    p = (1 - s)[:, None] * a[fi] + (s * (1 - r2))[:, None] * b[fi] + (s * r2)[:, None] * c[fi]
    nrm = cr[fi] / np.maximum(2 * area[fi], 1e-300)[:, None]
    return p, nrm


@dataclass(frozen=True)
class RenderedView:
    """One partial view: ``points_view`` (K, 3) in the camera frame (m), ``T_view_model``,
    ``index`` (K,) rows of the rendered samples, ``visible_fraction`` (visible samples / all)."""

    points_view: np.ndarray
    T_view_model: np.ndarray
    index: np.ndarray
    visible_fraction: float


def render_points(points_model: np.ndarray, T_view_model: np.ndarray, camera: CameraModel,
                  depth_tolerance: float, *, occlusion_slope: float = 6.0) -> RenderedView:
    """Render surface samples (model frame, m) by a splat z-buffer (see the module notes).

    ``depth_tolerance`` (m) plus ``occlusion_slope`` pixel footprints: how far behind the
    nearest depth of its 3 × 3 neighbourhood a sample may lie and still be visible."""
    pts = np.asarray(points_model, dtype=np.float64)
    pc = pts @ T_view_model[:3, :3].T + T_view_model[:3, 3]
    z = pc[:, 2]
    front = z > 1e-9
    f = camera.focal
    u = np.floor(f * pc[:, 0] / np.where(front, z, 1) + camera.width / 2).astype(np.int64)
    v = np.floor(f * pc[:, 1] / np.where(front, z, 1) + camera.height / 2).astype(np.int64)
    inside = front & (u >= 0) & (u < camera.width) & (v >= 0) & (v < camera.height)
    idx = np.flatnonzero(inside)
    pix = v[idx] * camera.width + u[idx]
    zbuf = np.full(camera.width * camera.height, np.inf)
    np.minimum.at(zbuf, pix, z[idx])
    zsplat = minimum_filter(zbuf.reshape(camera.height, camera.width), size=3, mode="constant",
                            cval=np.inf).ravel()
    zi = z[idx]
    vis = zi <= zsplat[pix] + depth_tolerance + occlusion_slope * zi / f
    idx, pix = idx[vis], pix[vis]
    # one sample per pixel: the nearest
    order = np.lexsort((z[idx], pix))
    idx, pix = idx[order], pix[order]
    first = np.concatenate([[True], pix[1:] != pix[:-1]]) if len(pix) else np.zeros(0, bool)
    idx = np.sort(idx[first])
    return RenderedView(pc[idx], np.array(T_view_model, dtype=np.float64), idx,
                        float(vis.sum()) / max(len(pts), 1))
