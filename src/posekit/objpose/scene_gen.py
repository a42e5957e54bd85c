"""Rendered scenes with exact ground truth: coloured boxes and cups on rough ground.

A pinhole camera looks down at a rough ground height field ``z = h(x, y)`` (world frame, z up)
with rocks (grey spheres) as clutter and occluders. Every pixel ray is intersected exactly
with the boxes (slabs), cylinders (quadric + caps) and spheres, and with the ground by a
fixed-point iteration on the height field. Colour is Lambertian shading of a per-object colour
plus sensor noise; depth (m, along the optical axis, 0 = hole) gets range-dependent noise and
random dropouts.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from posekit.errors import DataError
from posekit.geometry.euler import matrix_from_euler_zyx
from posekit.geometry.se3 import se3_inverse
from posekit.objpose.models import BoxModel, CylinderModel, ObjectModel
from posekit.types.camera import CameraIntrinsics

__all__ = ["Ellipsoid", "Scene", "SceneConfig", "SceneObject", "default_camera", "generate_scene"]


@dataclass(frozen=True)
class Ellipsoid:
    """A distractor shape (a bag, a lump) with semi-axes ``(a, b, c)`` (m); not a pose model."""

    semi_axes: tuple[float, float, float]

    @property
    def radius(self) -> float:
        return float(max(self.semi_axes))


@dataclass(frozen=True, kw_only=True)
class SceneObject:
    """An object placed in the scene (an :class:`Ellipsoid` is a distractor): ``T_world_model``
    (4, 4), ``rgb`` colour in [0, 1]."""

    name: str
    model: ObjectModel | Ellipsoid
    T_world_model: np.ndarray
    rgb: tuple[float, float, float]


@dataclass(kw_only=True)
class Scene:
    """``rgb`` (H, W, 3) uint8, ``depth`` (H, W) m (0 = no return), ``labels`` (H, W) int
    (0 ground/clutter, k = ``objects[k-1]``), ``T_world_camera`` (4, 4) and ground truth
    ``T_camera_model(k)``."""

    rgb: np.ndarray
    depth: np.ndarray
    labels: np.ndarray
    camera: CameraIntrinsics
    T_world_camera: np.ndarray
    objects: list[SceneObject] = field(default_factory=list)

    def T_camera_model(self, index: int) -> np.ndarray:
        return se3_inverse(self.T_world_camera) @ self.objects[index].T_world_model


@dataclass(frozen=True)
class SceneConfig:
    """Settings of :func:`generate_scene` (m, rad).

    The ground is ``z = ground_roughness × (sin(f₀ x + φ₀) cos(f₁ y + φ₁) + a sin(f₂ x + f₃ y + φ₂))``
    with ``ground_waves = (f₀, f₁, f₂, f₃, a)`` and random phases, intersected by
    ``ground_iterations`` fixed-point steps, its normals by central differences of
    ``ground_normal_step``; its colour ``ground_rgb`` × a per-pixel texture factor uniform in
    ``ground_texture = (low, low + span)``. Rocks: centres uniform within ± ``rock_spread`` of
    the scene centre, radii uniform in ``rock_radius``, centres ``rock_height_factor`` × the
    radius above the ground, colour ``rock_rgb``; the occluder rock lies ``occluder_along``
    of the way from the camera to the first object, ``occluder_offset`` to the camera's
    right, radius ``occluder_radius``. An ellipsoid's centre rests ``ellipsoid_rest`` × its
    vertical semi-axis above the ground. Shading: ``ambient + diffuse × max(n · l, 0)`` with
    ``l`` along ``light_direction`` (world frame).
    """

    camera_height: float = 0.75
    camera_distance: float = 0.45      #: horizontal offset of the camera from the scene centre
    ground_roughness: float = 0.01     #: amplitude of the height-field bumps
    rocks: int = 6
    depth_noise: float = 0.0015        #: sigma at 1 m; grows with range squared
    dropout: float = 0.01              #: fraction of depth pixels lost
    colour_noise: float = 0.03
    ground_waves: tuple[float, float, float, float, float] = (7.1, 5.3, 17.0, 13.0, 0.5)
    ground_iterations: int = 6
    ground_normal_step: float = 1e-3
    ground_rgb: tuple[float, float, float] = (0.45, 0.38, 0.30)
    ground_texture: tuple[float, float] = (0.85, 0.3)
    rock_spread: float = 0.35
    rock_radius: tuple[float, float] = (0.02, 0.05)
    rock_height_factor: float = 0.4
    rock_rgb: tuple[float, float, float] = (0.5, 0.5, 0.52)
    occluder_along: float = 0.7
    occluder_offset: float = 0.03
    occluder_radius: float = 0.04
    ellipsoid_rest: float = 0.8
    light_direction: tuple[float, float, float] = (0.3, -0.2, 1.0)
    ambient: float = 0.35
    diffuse: float = 0.65


def default_camera(width: int = 640, height: int = 480) -> CameraIntrinsics:
    """A Kinect-like camera: 525 px focal length at 640x480."""
    f = 525.0 * width / 640.0
    return CameraIntrinsics(f, f, (width - 1) / 2.0, (height - 1) / 2.0, width=width, height=height)


@dataclass(frozen=True)
class _Ground:
    """The rough ground height field of one scene (see :class:`SceneConfig`)."""

    amplitude: float
    waves: tuple[float, float, float, float, float]
    phase: np.ndarray

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        f0, f1, f2, f3, a2 = self.waves
        return self.amplitude * (np.sin(f0 * x + self.phase[0]) * np.cos(f1 * y + self.phase[1])
                                 + a2 * np.sin(f2 * x + f3 * y + self.phase[2]))

    def intersect(self, c: np.ndarray, o: np.ndarray, d: np.ndarray, iterations: int) -> np.ndarray:
        """Ray parameters of the ground hits of rays ``o + t d`` from camera centre ``c``
        (fixed-point iteration on the height field; ``inf`` for rays that miss it)."""
        t = (0 - c[2]) / d[:, 2]
        for _ in range(iterations):
            p = o + t[:, None] * d
            t = (self.height(p[:, 0], p[:, 1]) - c[2]) / d[:, 2]
        return np.where(t > 0, t, np.inf)

    def normals(self, p: np.ndarray, eps: float) -> np.ndarray:
        """Unit upward normals at ground points ``p`` (central differences of step ``eps``)."""
        hx = (self.height(p[:, 0] + eps, p[:, 1]) - self.height(p[:, 0] - eps, p[:, 1])) / (2 * eps)
        hy = (self.height(p[:, 0], p[:, 1] + eps) - self.height(p[:, 0], p[:, 1] - eps)) / (2 * eps)
        normal = np.stack([-hx, -hy, np.ones_like(hx)], axis=1)
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        return normal


def _hit_box(o: np.ndarray, d: np.ndarray, half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1, t2 = (-half - o) * inv, (half - o) * inv
    tmin, tmax = np.minimum(t1, t2), np.maximum(t1, t2)
    tn, tf = np.nanmax(tmin, axis=1), np.nanmin(tmax, axis=1)
    hit = (tn <= tf) & (tn > 0)
    axis = np.argmax(tmin, axis=1)
    n = np.zeros_like(d)
    n[np.arange(len(d)), axis] = -np.sign(d[np.arange(len(d)), axis])
    return np.where(hit, tn, np.inf), n


def _hit_cylinder(o: np.ndarray, d: np.ndarray, r: float, h: float,
                  closed_top: bool = True) -> tuple[np.ndarray, np.ndarray]:
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    b = 2 * (o[:, 0] * d[:, 0] + o[:, 1] * d[:, 1])
    c = o[:, 0] ** 2 + o[:, 1] ** 2 - r * r
    disc = b * b - 4 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        tw = (-b - np.sqrt(disc)) / (2 * a)
        zw = o[:, 2] + tw * d[:, 2]
        tw = np.where((disc >= 0) & (np.abs(zw) <= h / 2) & (tw > 0), tw, np.inf)
        tc = (np.sign(o[:, 2]) * h / 2 - o[:, 2]) / d[:, 2]
        pc = o + tc[:, None] * d
        tc = np.where((tc > 0) & (pc[:, 0] ** 2 + pc[:, 1] ** 2 <= r * r), tc, np.inf)
    if not closed_top:
        # through the open top: the inside of the far wall, or the inside of the bottom
        top = np.isfinite(tc) & (o[:, 2] > 0)
        with np.errstate(invalid="ignore", divide="ignore"):
            tin = (-b + np.sqrt(disc)) / (2 * a)
            zin = o[:, 2] + tin * d[:, 2]
            tbot = (-h / 2 - o[:, 2]) / d[:, 2]
        inner = np.where(zin >= -h / 2, tin, tbot)
        tc = np.where(top, np.inf, tc)
        tw = np.where(top & ~np.isfinite(tw), inner, tw)
    t = np.minimum(tw, tc)
    p = o + np.where(np.isfinite(t), t, 0)[:, None] * d
    n = np.stack([p[:, 0], p[:, 1], np.zeros(len(p))], axis=1) / r
    n[tc < tw] = np.stack([np.zeros((tc < tw).sum()), np.zeros((tc < tw).sum()), np.sign(o[tc < tw, 2])], axis=1)
    return t, n


def _hit_sphere(o: np.ndarray, d: np.ndarray, centre: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    oc = o - centre
    a = (d * d).sum(1)                     # 1 for unit rays; not for rays scaled into an ellipsoid
    b = (oc * d).sum(1)
    c = (oc * oc).sum(1) - r * r
    disc = b * b - a * c
    with np.errstate(invalid="ignore"):
        t = (-b - np.sqrt(disc)) / a
    t = np.where((disc >= 0) & (t > 0), t, np.inf)
    p = o + np.where(np.isfinite(t), t, 0)[:, None] * d
    return t, (p - centre) / r


def _hit_ellipsoid(o: np.ndarray, d: np.ndarray, semi_axes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An ellipsoid at the origin: the unit sphere in coordinates scaled by ``semi_axes``."""
    tt, nm = _hit_sphere(o / semi_axes, d / semi_axes, np.zeros(3), 1.0)
    nm = nm / semi_axes
    nm /= np.linalg.norm(nm, axis=1, keepdims=True)
    return tt, nm


#: ray casters per shape (model frame): ``(o, d, shape) -> (t, normal)``, the shape of the kind
#: it is paired with (hence ``Any``)
_HITS: tuple[tuple[type, Callable[[np.ndarray, np.ndarray, Any], tuple[np.ndarray, np.ndarray]]], ...] = (
    (BoxModel, lambda o, d, m: _hit_box(o, d, m.half)),
    (CylinderModel, lambda o, d, m: _hit_cylinder(o, d, m.radius_m, m.height, m.closed_top)),
    (Ellipsoid, lambda o, d, m: _hit_ellipsoid(o, d, np.asarray(m.semi_axes))),
)


def _hit_object(obj: SceneObject, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ray parameters and world-frame normals of the rays ``o + t d`` (world) on ``obj``."""
    Rw, tw = obj.T_world_model[:3, :3], obj.T_world_model[:3, 3]
    om, dm = (o - tw) @ Rw, d @ Rw
    for kind, hit in _HITS:
        if isinstance(obj.model, kind):
            tt, nm = hit(om, dm, obj.model)
            return tt, nm @ Rw.T
    raise DataError(f"scene_gen renders boxes, cylinders and ellipsoids, not {type(obj.model).__name__}")


def _camera_pose(cfg: SceneConfig, camera_yaw: float) -> np.ndarray:
    """``T_world_camera``: looking at the origin from (−distance, height) turned by ``camera_yaw``
    (camera x right, y down, z forward)."""
    c = np.array([-cfg.camera_distance * np.cos(camera_yaw), -cfg.camera_distance * np.sin(camera_yaw),
                  cfg.camera_height])
    fwd = -c / np.linalg.norm(c)
    right = np.cross(fwd, [0, 0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    T_wc = np.eye(4)
    T_wc[:3, :3] = np.stack([right, down, fwd], axis=1)
    T_wc[:3, 3] = c
    return T_wc


def _rest_height(model: ObjectModel | Ellipsoid, cfg: SceneConfig) -> float:
    """Height of a model's origin above the ground it rests on."""
    if isinstance(model, BoxModel):
        return model.size[2] / 2
    if isinstance(model, CylinderModel):
        return model.height / 2
    if isinstance(model, Ellipsoid):
        return cfg.ellipsoid_rest * model.semi_axes[2]
    return model.radius


def _place_objects(objects: list[tuple[str, ObjectModel | Ellipsoid, float, float, float, tuple[float, float, float]]],
                   cfg: SceneConfig, ground: _Ground) -> list[SceneObject]:
    """The objects resting on the ground at their positions and headings."""
    placed: list[SceneObject] = []
    for name, model, x, y, yaw, rgb in objects:
        T = np.eye(4)
        T[:3, :3] = matrix_from_euler_zyx(0.0, 0.0, yaw)
        T[:3, 3] = [x, y, _rest_height(model, cfg) + float(ground.height(np.array(x), np.array(y)))]
        placed.append(SceneObject(name=name, model=model, T_world_model=T,
                                  rgb=cast("tuple[float, float, float]", tuple(rgb))))
    return placed


def _image_size(cam: CameraIntrinsics) -> tuple[int, int]:
    """``(width, height)`` of the rendered image: the camera's, which it must have."""
    if cam.width is None or cam.height is None:
        raise DataError("the scene camera needs an image size (width and height) to render")
    return cam.width, cam.height


def _pixel_rays(cam: CameraIntrinsics, T_wc: np.ndarray) -> np.ndarray:
    """Unit world-frame directions of the rays through every pixel, row by row."""
    width, height = _image_size(cam)
    u, v = np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))
    rays_c = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones_like(u)], axis=-1).reshape(-1, 3)
    d = rays_c @ T_wc[:3, :3].T
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return d


def _rocks(cfg: SceneConfig, placed: list[SceneObject], T_wc: np.ndarray, occluder: bool,
           rng: np.random.Generator) -> list[tuple[np.ndarray, float]]:
    """Rock centres (z still 0) and radii: clutter and, optionally, an occluder in front of the
    first object."""
    rocks = [(np.r_[rng.uniform(-cfg.rock_spread, cfg.rock_spread, 2), 0.0], rng.uniform(*cfg.rock_radius))
             for _ in range(cfg.rocks)]
    if occluder and placed:
        c, right = T_wc[:3, 3], T_wc[:3, 0]
        target = placed[0].T_world_model[:3, 3]
        along = c + cfg.occluder_along * (target - c)
        rocks.append((np.array([along[0], along[1], 0.0]) + cfg.occluder_offset * right, cfg.occluder_radius))
    return rocks


def _surfaces(cfg: SceneConfig, ground: _Ground, rocks: list[tuple[np.ndarray, float]], placed: list[SceneObject],
              o: np.ndarray, d: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, int]]:
    """Per rock and object: ray parameters, normals, colour and label (0 for rocks)."""
    surfaces: list[tuple[np.ndarray, np.ndarray, np.ndarray, int]] = []
    for centre, r in rocks:
        centre = centre.copy()
        centre[2] = float(ground.height(centre[:1], centre[1:2])[0]) + cfg.rock_height_factor * r
        tr, nr = _hit_sphere(o, d, centre, r)
        surfaces.append((tr, nr, np.array(cfg.rock_rgb), 0))
    for k, obj in enumerate(placed, start=1):
        tt, nn = _hit_object(obj, o, d)
        surfaces.append((tt, nn, np.asarray(obj.rgb), k))
    return surfaces


def _depth_image(best_t: np.ndarray, d: np.ndarray, T_wc: np.ndarray, cfg: SceneConfig,
                 rng: np.random.Generator) -> np.ndarray:
    """Depth along the optical axis (m) with range-dependent noise and dropouts (0 = hole)."""
    z_cam = best_t * (d @ T_wc[:3, 2])
    sigma = cfg.depth_noise * z_cam ** 2
    depth = np.where(np.isfinite(z_cam), z_cam + rng.normal(0, 1, len(z_cam)) * np.nan_to_num(sigma), 0.0)
    depth[rng.random(len(depth)) < cfg.dropout] = 0.0
    return depth


def generate_scene(objects: list[tuple[str, ObjectModel | Ellipsoid, float, float, float, tuple[float, float, float]]],
                   config: SceneConfig | None = None, *, camera: CameraIntrinsics | None = None,
                   camera_yaw: float = 0.0, occluder: bool = False,
                   rng: np.random.Generator | None = None) -> Scene:
    """Render objects resting on rough ground.

    Parameters
    ----------
    objects
        ``(name, model, x, y, yaw, rgb)`` per object: centre position (m) on the ground and the
        heading about the vertical (rad); boxes rest on their model z face, cylinders stand up,
        ellipsoids (distractors) sink 20 % into the ground.
    config
        Scene settings (default :class:`SceneConfig`).
    camera, camera_yaw
        Intrinsics (default :func:`default_camera`) and the camera's heading about the scene
        centre (rad).
    occluder
        Put a rock between the camera and the first object, hiding part of it.
    rng
        Phases, texture, rocks and noise (default seeded 0).

    Returns
    -------
    Scene
        Colour, depth, labels, camera and ground truth.

    Raises
    ------
    DataError
        An object is neither a box, a cylinder nor an ellipsoid, or the camera has no image size.
    """
    cfg = config or SceneConfig()
    rng = np.random.default_rng(0) if rng is None else rng
    cam = camera or default_camera()
    ground = _Ground(cfg.ground_roughness, cfg.ground_waves, rng.uniform(0, 2 * np.pi, 3))
    T_wc = _camera_pose(cfg, camera_yaw)
    c = T_wc[:3, 3]
    placed = _place_objects(objects, cfg, ground)
    d = _pixel_rays(cam, T_wc)
    o = np.broadcast_to(c, d.shape)
    best_t = ground.intersect(c, o, d, cfg.ground_iterations)
    label = np.zeros(len(best_t), dtype=np.int64)
    normal = ground.normals(o + np.where(np.isfinite(best_t), best_t, 0)[:, None] * d, cfg.ground_normal_step)
    low, span = cfg.ground_texture
    tex = low + span * rng.random(len(best_t))
    albedo = np.array(cfg.ground_rgb)[None, :] * tex[:, None]
    for tt, nn, col, k in _surfaces(cfg, ground, _rocks(cfg, placed, T_wc, occluder, rng), placed, o, d):
        closer = tt < best_t  # labels only where the object is the visible surface
        best_t = np.where(closer, tt, best_t)
        label = np.where(closer, k, label)
        normal[closer] = nn[closer]
        albedo[closer] = col
    light = np.array(cfg.light_direction)
    light /= np.linalg.norm(light)
    shade = cfg.ambient + cfg.diffuse * np.clip(normal @ light, 0, 1)
    rgb = albedo * shade[:, None] + rng.normal(0, cfg.colour_noise, albedo.shape)
    width, height = _image_size(cam)
    rgb = (np.clip(rgb, 0, 1) * 255).astype(np.uint8).reshape(height, width, 3)
    depth = _depth_image(best_t, d, T_wc, cfg, rng)
    return Scene(rgb=rgb, depth=depth.reshape(height, width), labels=label.reshape(height, width), camera=cam,
                 T_world_camera=T_wc, objects=placed)
