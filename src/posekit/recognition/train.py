"""Training (design §4.5): render partial views of each model from an icosphere of virtual
cameras, describe them and build the :class:`~posekit.recognition.database.ViewDatabase`.

Models are meshes (:class:`~posekit.types.cloud.TriangleMesh`, surface sampled) or dense
point models (:class:`~posekit.types.cloud.PointCloud`, rendered from their own points). The
object (model) frame is the model's own frame, so ``T_camera_object`` at recognition time is
directly comparable with ground truth. Units: the model's ``units`` when it is a mesh with
units other than the default, the config's ``units``, or (``auto``) millimetres when the
bounding-box diagonal exceeds ``auto_mm_above``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from posekit.config import config_to_dict
from posekit.errors import DataError
from posekit.recognition.database import ViewDatabase
from posekit.recognition.describe import describe
from posekit.recognition.filters import voxel_grid
from posekit.recognition.normals import estimate_normals
from posekit.recognition.pipeline_config import TrainingConfig
from posekit.recognition.views import (
    CameraModel,
    camera_pose_looking_at,
    icosphere_viewpoints,
    render_points,
    sample_mesh_surface,
)
from posekit.types.cloud import PointCloud, TriangleMesh, model_units
from posekit.util.progress import Progress, report

__all__ = ["ModelSource", "ModelSurface", "ViewRows", "assemble_database", "fuse_model", "model_surface",
           "render_view_batch", "train_database", "view_directions"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ModelSource:
    """A model to train: ``name``, the geometry, an optional unit override and a source note."""

    name: str
    geometry: TriangleMesh | PointCloud
    units: str | None = None
    source: str = ""


def _scale(model: ModelSource, cfg: TrainingConfig, pts: np.ndarray) -> tuple[float, str]:
    g = model.geometry
    noted = g.units if isinstance(g, TriangleMesh) and g.units != "m" else None
    return model_units(pts, [model.units, noted, cfg.units], auto_mm_above=cfg.auto_mm_above, what=model.name)


def _surface(model: ModelSource, cfg: TrainingConfig, rng: np.random.Generator) -> tuple[np.ndarray, str, float]:
    g = model.geometry
    if isinstance(g, TriangleMesh):
        v = np.asarray(g.vertices, dtype=np.float64)
        if len(g.faces) == 0:
            raise DataError(f"model {model.name}: mesh has no faces ({len(v)} vertices); "
                            "give it as a point cloud model (e.g. a .pcd) instead")
        if not np.isfinite(v).all():
            raise DataError(f"model {model.name}: mesh has non-finite vertices")
        scale, units = _scale(model, cfg, v)
        pts, _ = sample_mesh_surface(v * scale, g.faces, cfg.surface_samples, rng)
        return pts, units, scale
    if isinstance(g, PointCloud):
        pts = g.xyz[g.finite_mask()]
        if len(pts) < cfg.min_view_points:
            raise DataError(f"model {model.name}: point model has {len(pts)} finite points, "
                            f"need at least {cfg.min_view_points}")
        scale, units = _scale(model, cfg, pts)
        return pts * scale, units, scale
    raise DataError(f"model {model.name}: expected a TriangleMesh or PointCloud, got {type(g).__name__}")


@dataclass(frozen=True)
class ModelSurface:
    """The sampled surface of model number ``index`` of a training batch, in metres, and the
    camera set-up that follows from its size."""

    index: int
    points: np.ndarray
    units: str
    scale: float
    lo: np.ndarray
    hi: np.ndarray
    centre: np.ndarray
    radius: float
    distance: float
    pixel: float


@dataclass
class ViewRows:
    """The described views ``view_ids`` of one model: per kept view its direction index, pose,
    points, normals and descriptors; ``seen``: indices of surface points any view saw."""

    view_ids: list[int]
    T_view_model: list[np.ndarray]
    points: list[np.ndarray]
    normals: list[np.ndarray]
    descriptors: list
    seen: np.ndarray


def model_surface(model: ModelSource, index: int, config: TrainingConfig) -> ModelSurface:
    """Sample model ``index``'s surface (seeded by ``(config.seed, index)``, so any worker gets
    the same points)."""
    cfg = config
    rng = np.random.default_rng([cfg.seed, index])
    surf, units, scale = _surface(model, cfg, rng)
    lo, hi = surf.min(axis=0), surf.max(axis=0)
    centre = (lo + hi) / 2
    radius = float(np.linalg.norm(surf - centre, axis=1).max())
    if not radius > 0:
        raise DataError(f"model {model.name}: all points coincide")
    distance = cfg.distance_factor * radius
    pixel = distance * 2 * np.tan(np.radians(cfg.fov_deg) / 2) / cfg.width
    return ModelSurface(index, surf, units, scale, lo, hi, centre, radius, distance, pixel)


def view_directions(config: TrainingConfig) -> np.ndarray:
    """The (V, 3) viewing directions of the training config."""
    return icosphere_viewpoints(config.level, config.kind, drop_nadir=config.drop_nadir)


def render_view_batch(surface: ModelSurface, config: TrainingConfig, view_ids: list[int] | range,
                      progress: Progress | None = None, progress_offset: int = 0,
                      progress_total: int | None = None) -> ViewRows:
    """Render and describe views ``view_ids`` of one model (each view is seeded by
    ``(seed, model index, view id)``: independent of which other views are rendered with it)."""
    cfg = config
    dirs = view_directions(cfg)
    cam = CameraModel(cfg.width, cfg.height, cfg.fov_deg)
    j = surface.index
    seen = np.zeros(len(surface.points), dtype=bool)
    out = ViewRows([], [], [], [], [], np.zeros(0, dtype=np.int64))
    for n, i in enumerate(view_ids):
        T = camera_pose_looking_at(dirs[i], surface.distance, surface.centre)
        view = render_points(surface.points, T, cam,
                             depth_tolerance=max(cfg.depth_tolerance * surface.pixel, cfg.min_depth_tolerance))
        seen[view.index] = True
        pts, _ = voxel_grid(view.points_view, cfg.voxel)
        report(progress, progress_offset + n + 1, progress_total)
        if len(pts) < cfg.min_view_points:
            continue
        nrm, curv = estimate_normals(pts, k=cfg.normals.k) if cfg.normals.radius is None else \
            estimate_normals(pts, radius=cfg.normals.radius)
        desc = describe(pts, nrm, esf_samples=cfg.esf_samples, rng=np.random.default_rng([cfg.seed, j, i]),
                        which=("vfh", "esf", "cvfh"), curvature=curv,
                        cvfh_tolerance=cfg.cvfh_tolerance_factor * cfg.voxel)
        out.view_ids.append(int(i))
        out.T_view_model.append(T)
        out.points.append(pts)
        out.normals.append(nrm)
        out.descriptors.append(desc)
    out.seen = np.flatnonzero(seen)
    return out


def fuse_model(model: ModelSource, surface: ModelSurface, seen: np.ndarray, n_views: int,
               config: TrainingConfig) -> tuple[dict, np.ndarray, np.ndarray]:
    """The database entry of a model: its object record and the fused model cloud (surface points
    any view saw, thinned) with outward normals."""
    cfg = config
    if n_views == 0:
        raise DataError(f"model {model.name}: no view had {cfg.min_view_points} points after the "
                        f"{cfg.voxel} m voxel grid (model too small or units wrong?)")
    fused = surface.points[np.asarray(seen, dtype=np.int64)]
    if isinstance(model.geometry, TriangleMesh) or len(fused) > cfg.fuse_thin_above:
        fused, _ = voxel_grid(fused, cfg.voxel / cfg.fused_voxel_divisor)
    fn, _ = estimate_normals(fused, k=cfg.normals.k, viewpoint=surface.centre)
    fn = -fn  # oriented outwards (away from the centre) for visibility culling
    ext = surface.hi - surface.lo
    record = {"name": model.name, "source": model.source, "units": surface.units, "scale_to_m": surface.scale,
              "diameter_m": float(2 * surface.radius), "extent_m": ext.tolist(), "n_views": n_views,
              "kind": type(model.geometry).__name__}
    log.info("trained %s: %d views, %d fused points", model.name, n_views, len(fused))
    return record, fused, fn


def assemble_database(config: TrainingConfig, objects: list[dict], rows: list[tuple],
                      model_pts: list[np.ndarray], model_nrm: list[np.ndarray]) -> ViewDatabase:
    """Build the database from per-view ``rows`` ``(object index, T, points, normals, descriptors)``
    in database order and the fused model clouds."""
    offs = np.concatenate([[0], np.cumsum([len(r[2]) for r in rows])]).astype(np.int64)
    moffs = np.concatenate([[0], np.cumsum([len(p) for p in model_pts])]).astype(np.int64)
    return ViewDatabase(
        objects=objects, training_config=config_to_dict(config),
        view_object=np.array([r[0] for r in rows], dtype=np.int64),
        T_view_model=np.stack([r[1] for r in rows]), view_offsets=offs,
        view_points=np.concatenate([r[2] for r in rows]), view_normals=np.concatenate([r[3] for r in rows]),
        desc_vfh=np.stack([r[4].vfh for r in rows]), desc_esf=np.stack([r[4].esf for r in rows]),
        crh_view_ray=np.stack([r[4].crh_view_ray for r in rows]),
        crh_mean_normal=np.stack([r[4].crh_mean_normal for r in rows]),
        model_offsets=moffs, model_points=np.concatenate(model_pts), model_normals=np.concatenate(model_nrm),
        desc_cvfh=np.concatenate([r[4].cvfh for r in rows]),
        cvfh_view=np.concatenate([np.full(len(r[4].cvfh), k, dtype=np.int64) for k, r in enumerate(rows)]))


def check_model_names(models: list[ModelSource]) -> None:
    if not models:
        raise DataError("no models to train")
    names = [m.name for m in models]
    if len(set(names)) != len(names):
        raise DataError(f"model names must be unique, got {names}")


def train_database(models: list[ModelSource], config: TrainingConfig | None = None,
                   progress: Progress | None = None) -> ViewDatabase:
    """Render, describe and collect the training views of ``models`` (in this process; the batch
    command ``posekit train`` runs the same stages as tasks, see :mod:`posekit.batch.train_tasks`).

    Raises
    ------
    DataError
        A model with no faces and no points, a degenerate mesh, duplicate names, or a model
        none of whose views has ``min_view_points`` points.
    """
    cfg = config or TrainingConfig()
    check_model_names(models)
    n_dirs = len(view_directions(cfg))
    objects, rows, model_pts, model_nrm = [], [], [], []
    for j, model in enumerate(models):
        surface = model_surface(model, j, cfg)
        vr = render_view_batch(surface, cfg, range(n_dirs), progress, j * n_dirs, len(models) * n_dirs)
        rows += [(j, T, p, n, d) for T, p, n, d in zip(vr.T_view_model, vr.points, vr.normals, vr.descriptors)]
        record, fused, fn = fuse_model(model, surface, vr.seen, len(vr.view_ids), cfg)
        objects.append(record)
        model_pts.append(fused)
        model_nrm.append(fn)
    return assemble_database(cfg, objects, rows, model_pts, model_nrm)
