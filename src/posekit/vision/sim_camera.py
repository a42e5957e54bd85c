"""A simulated pinhole camera with lens distortion rendering textured planar scenes.

Scenes are lists of textured rectangles (:class:`TexturedQuad`): box faces, walls, floors and
sign boards.  Rendering warps each texture into the ideal (undistorted) image by the plane's
homography, keeps the nearest surface per pixel with a depth buffer, clips faces against the
near plane, then applies the lens distortion with a remap.  Ground truth is
exact: :meth:`SimScene.raycast` returns, for any distorted pixel, the 3-D point and the quad it
hits.

World frame REP-103 (x forward, y left, z up).  Camera frame OpenCV (x right, y down, z
forward); :func:`T_world_camera_from_position_yaw` builds a level camera looking along a yaw.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from posekit.errors import DataError
from posekit.geometry.se3 import se3_inverse

__all__ = [
    "R_BODY_CAMERA",
    "SimCamera",
    "SimScene",
    "T_world_camera_from_position_yaw",
    "TexturedQuad",
    "box_quads",
    "corridor_sign_scene",
    "design_experiment_scene",
    "random_texture",
    "sign_quad",
    "sign_texture",
]

#: Rotation of the OpenCV camera frame in a REP-103 body frame (camera z = body x).
R_BODY_CAMERA = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def T_world_camera_from_position_yaw(position: npt.ArrayLike, yaw: float = 0.0) -> np.ndarray:
    """(4, 4) pose of a level camera at ``position`` (m) looking along ``yaw`` (rad, about z)."""
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ R_BODY_CAMERA
    T[:3, 3] = np.asarray(position, dtype=np.float64)
    return T


@dataclass(frozen=True)
class TexturedQuad:
    """A planar rectangle with an image on it.

    Attributes
    ----------
    corners_world : (4, 3) corners in order top-left, top-right, bottom-right, bottom-left of the
        texture, metres; they sit on the centres of the texture's corner pixels.
    texture : (h, w) or (h, w, 3) uint8 image spread over the rectangle.
    name : label used for ground truth (e.g. ``"box"``, ``"wall"``).
    """

    corners_world: np.ndarray
    texture: np.ndarray
    name: str = ""


@dataclass(frozen=True)
class SimCamera:
    """Pinhole camera with OpenCV distortion ``(k1, k2, p1, p2, k3)``."""

    K: np.ndarray
    width: int = 640
    height: int = 480
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))
    near: float = 0.05

    def project(self, points_world: np.ndarray, T_world_camera: np.ndarray, *, distort: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) pixels and (N,) depth of world points."""
        import cv2

        T_cw = se3_inverse(T_world_camera)
        pc = np.asarray(points_world, dtype=np.float64) @ T_cw[:3, :3].T + T_cw[:3, 3]
        z = pc[:, 2]
        if distort and np.any(self.dist):
            uv, _ = cv2.projectPoints(pc.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.K, self.dist)
            uv = uv.reshape(-1, 2)
        else:
            with np.errstate(divide="ignore", invalid="ignore"):
                uv = (pc[:, :2] / z[:, None]) * np.diag(self.K)[:2] + self.K[:2, 2]
        return uv, z


def random_texture(rng: np.random.Generator, size: int = 512, *, text: str | None = None) -> np.ndarray:
    """A textured grey image with multi-scale blobs, shapes and characters (good for SIFT/ORB)."""
    import cv2

    img = np.zeros((size, size), dtype=np.float64)
    for scale in (4, 16, 64):
        noise = rng.standard_normal((size // scale + 2, size // scale + 2))
        img += cv2.resize(noise, (size, size), interpolation=cv2.INTER_CUBIC) * scale**0.5
    img = (img - img.min()) / (np.ptp(img) + 1e-12) * 160 + 40
    img = img.astype(np.uint8)
    for _ in range(25):
        colour = int(rng.integers(0, 256))
        p = rng.integers(0, size, 2)
        if rng.random() < 0.5:
            r = int(rng.integers(size // 40, size // 10))
            cv2.circle(img, (int(p[0]), int(p[1])), r, colour, -1)
        else:
            q = p + rng.integers(size // 30, size // 6, 2)
            cv2.rectangle(img, (int(p[0]), int(p[1])), (int(q[0]), int(q[1])), colour, -1)
    letters = text if text is not None else "".join(chr(int(c)) for c in rng.integers(65, 91, 6))
    for i, ch in enumerate(letters):
        org = (int(size * (0.1 + 0.8 * (i % 3) / 3)), int(size * (0.3 + 0.3 * (i // 3))))
        cv2.putText(img, ch, org, cv2.FONT_HERSHEY_SIMPLEX, size / 200, int(rng.integers(0, 60)), max(2, size // 100))
    return img


def sign_texture(rng: np.random.Generator, text: str, size: tuple[int, int] = (240, 320)) -> np.ndarray:
    """A sign-like grey image: light background, large text and a random pictogram."""
    import cv2

    h, w = size
    img = np.full((h, w), 230, dtype=np.uint8)
    scale = min(3.0, (w - 40) / (22.0 * max(len(text), 1)))
    cv2.putText(img, text, (20, int(h * 0.42)), cv2.FONT_HERSHEY_DUPLEX, scale, 20, 3)
    for _ in range(6):
        p = (int(rng.integers(20, w - 40)), int(rng.integers(int(h * 0.55), h - 30)))
        if rng.random() < 0.5:
            cv2.circle(img, p, int(rng.integers(8, 22)), int(rng.integers(0, 120)), -1)
        else:
            q = (p[0] + int(rng.integers(10, 40)), p[1] + int(rng.integers(8, 25)))
            cv2.rectangle(img, p, q, int(rng.integers(0, 120)), -1)
    return img


def box_quads(centre: np.ndarray, size: np.ndarray, rng: np.random.Generator, name: str = "box") -> list[TexturedQuad]:
    """The five visible faces (no bottom) of an axis-aligned box, each with its own texture."""
    cx, cy, cz = np.asarray(centre, dtype=np.float64)
    sx, sy, sz = np.asarray(size, dtype=np.float64) / 2
    x0, x1, y0, y1, z0, z1 = cx - sx, cx + sx, cy - sy, cy + sy, cz - sz, cz + sz
    faces = {
        "front": [(x0, y1, z1), (x0, y0, z1), (x0, y0, z0), (x0, y1, z0)],  # faces -x
        "back": [(x1, y0, z1), (x1, y1, z1), (x1, y1, z0), (x1, y0, z0)],
        "left": [(x1, y1, z1), (x0, y1, z1), (x0, y1, z0), (x1, y1, z0)],  # faces +y
        "right": [(x0, y0, z1), (x1, y0, z1), (x1, y0, z0), (x0, y0, z0)],
        "top": [(x1, y1, z1), (x1, y0, z1), (x0, y0, z1), (x0, y1, z1)],
    }
    return [TexturedQuad(np.array(c, dtype=np.float64), random_texture(rng), f"{name}") for c in faces.values()]


@dataclass
class SimScene:
    """Textured quads rendered by a :class:`SimCamera`."""

    quads: list[TexturedQuad]
    background: int = 90
    _ideal_map: dict = field(default_factory=dict, repr=False)

    def _distortion_maps(self, cam: SimCamera):
        """For every distorted output pixel, the ideal pixel it shows (cached per camera)."""
        import cv2

        key = (cam.width, cam.height, tuple(np.ravel(cam.K)), tuple(np.ravel(cam.dist)))
        if key not in self._ideal_map:
            u, v = np.meshgrid(np.arange(cam.width, dtype=np.float64), np.arange(cam.height, dtype=np.float64))
            pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
            crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-6)
            ideal = cv2.undistortPoints(pts, cam.K, cam.dist, None, None, cam.K, crit).reshape(cam.height, cam.width, 2)
            self._ideal_map[key] = (ideal[..., 0].astype(np.float32), ideal[..., 1].astype(np.float32))
        return self._ideal_map[key]

    def render(self, cam: SimCamera, T_world_camera: np.ndarray, *, margin: float = 0.25) -> np.ndarray:
        """(H, W) uint8 grey image seen from ``T_world_camera``.

        The ideal image is rendered ``margin`` larger on every side so that the distortion
        remap has content at the borders.
        """
        import cv2

        W, H = cam.width, cam.height
        mx, my = int(W * margin), int(H * margin)
        Wi, Hi = W + 2 * mx, H + 2 * my
        K_big = cam.K.copy()
        K_big[0, 2] += mx
        K_big[1, 2] += my
        T_cw = se3_inverse(T_world_camera)
        ideal = np.full((Hi, Wi), self.background, dtype=np.uint8)
        zbuf = np.full((Hi, Wi), np.inf)
        uu, vv = np.meshgrid(np.arange(Wi, dtype=np.float64), np.arange(Hi, dtype=np.float64))
        rx = (uu - K_big[0, 2]) / K_big[0, 0]
        ry = (vv - K_big[1, 2]) / K_big[1, 1]
        for q in self.quads:
            pc = q.corners_world @ T_cw[:3, :3].T + T_cw[:3, 3]
            poly = _clip_near(pc, cam.near)
            if len(poly) < 3:
                continue
            tex = q.texture if q.texture.ndim == 2 else cv2.cvtColor(q.texture, cv2.COLOR_BGR2GRAY)
            th, tw = tex.shape
            src = np.array([[0, 0], [tw - 1, 0], [tw - 1, th - 1], [0, th - 1]], dtype=np.float64)
            # homography texture -> ideal image of the plane (valid in front of the camera)
            Hp = K_big @ _plane_homography(pc, src)
            mask = np.zeros((Hi, Wi), dtype=np.uint8)
            proj = poly @ K_big.T
            proj = np.clip(proj[:, :2] / proj[:, 2:3], -1e5, 1e5)
            cv2.fillPoly(mask, [np.round(proj * 16).astype(np.int32)], 255, lineType=cv2.LINE_8, shift=4)
            inside = mask > 0
            if not np.any(inside):
                continue
            n = np.cross(pc[1] - pc[0], pc[3] - pc[0])
            with np.errstate(divide="ignore", invalid="ignore"):
                depth = (n @ pc[0]) / (n[0] * rx[inside] + n[1] * ry[inside] + n[2])
            closer = (depth > 0) & (depth < zbuf[inside])
            sel = np.zeros_like(inside)
            sel[inside] = closer
            if not np.any(sel):
                continue
            warped = cv2.warpPerspective(tex, Hp, (Wi, Hi), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            ideal[sel] = warped[sel]
            zbuf[inside] = np.where(closer, depth, zbuf[inside])
        mapx, mapy = self._distortion_maps(cam)
        return cv2.remap(ideal, mapx + mx, mapy + my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    def raycast(self, cam: SimCamera, T_world_camera: np.ndarray, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact 3-D point behind each (distorted) pixel.

        Returns
        -------
        points_world : (N, 3), NaN where the ray hits nothing.
        quad_index : (N,) index into ``quads`` (-1 for nothing).
        """
        import cv2

        px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
        xn = cv2.undistortPoints(px.reshape(-1, 1, 2), cam.K, cam.dist, None, None, None, crit).reshape(-1, 2)
        rays_c = np.column_stack([xn, np.ones(len(xn))])
        R, o = T_world_camera[:3, :3], T_world_camera[:3, 3]
        rays = rays_c @ R.T
        best_t = np.full(len(px), np.inf)
        best_i = np.full(len(px), -1)
        for i, q in enumerate(self.quads):
            c = q.corners_world
            e1, e2 = c[1] - c[0], c[3] - c[0]
            n = np.cross(e1, e2)
            denom = rays @ n
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                t = ((c[0] - o) @ n) / denom
                t = np.where(np.isfinite(t), t, -1.0)
                hit = o + t[:, None] * rays - c[0]
                a = hit @ e1 / (e1 @ e1)
                b = hit @ e2 / (e2 @ e2)
            ok = (t > cam.near) & (a >= 0) & (a <= 1) & (b >= 0) & (b <= 1) & (t < best_t)
            best_t[ok] = t[ok]
            best_i[ok] = i
        pts = np.where(np.isfinite(best_t)[:, None], o + best_t[:, None] * rays, np.nan)
        return pts, best_i


def _plane_homography(corners_camera: np.ndarray, src: np.ndarray) -> np.ndarray:
    """3x3 map from texture pixels to normalised camera coordinates of the plane."""
    p0, p1, p3 = corners_camera[0], corners_camera[1], corners_camera[3]
    w = src[1, 0] - src[0, 0]
    h = src[3, 1] - src[0, 1]
    M = np.column_stack([(p1 - p0) / w, (p3 - p0) / h, p0])
    return M


def _clip_near(poly: np.ndarray, near: float) -> np.ndarray:
    """Sutherland–Hodgman clip of a camera-frame polygon to ``z >= near``."""
    out = []
    n = len(poly)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        ina, inb = a[2] >= near, b[2] >= near
        if ina:
            out.append(a)
        if ina != inb:
            t = (near - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out).reshape(-1, 3)


def design_experiment_scene(rng: np.random.Generator | None = None, *, box_front_x: float = 5.0,
                            box_size: tuple[float, float, float] = (0.5, 0.6, 0.6)) -> SimScene:
    """The design's experiment: a textured box on the floor ahead of a straight 5 m path.

    The box's front face is at ``x = box_front_x`` (the camera starts at the origin, height
    0.5 m, looking along +x), a textured wall stands at x = 9 m, side walls at y = ±3 m and a
    textured floor at z = 0 provide background keypoints.
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    sx, _, sz = box_size
    quads = box_quads(np.array([box_front_x + sx / 2, 0.0, sz / 2]), np.array(box_size), rng, "box")
    wall_x, half_w, top = 9.0, 3.0, 3.0
    quads.append(TexturedQuad(np.array([[wall_x, half_w, top], [wall_x, -half_w, top], [wall_x, -half_w, 0], [wall_x, half_w, 0]]),
                              random_texture(rng, 1024), "wall"))
    for side in (1.0, -1.0):
        y = side * half_w
        quads.append(TexturedQuad(np.array([[-1.0, y, top], [wall_x, y, top], [wall_x, y, 0], [-1.0, y, 0]]),
                                  random_texture(rng, 1024), "side_wall"))
    quads.append(TexturedQuad(np.array([[wall_x, half_w, 0], [wall_x, -half_w, 0], [-1, -half_w, 0], [-1, half_w, 0]]),
                              random_texture(rng, 1024), "floor"))
    return SimScene(quads)


def sign_quad(texture: np.ndarray, centre: np.ndarray, width: float, name: str, *, facing_yaw: float = np.pi) -> TexturedQuad:
    """A flat sign of ``width`` metres centred at ``centre``, its face turned towards ``facing_yaw``.

    ``facing_yaw = π`` (default) faces −x, i.e. a robot driving along +x sees it head-on (a
    "blade" sign standing out from a corridor wall).
    """
    h = width * texture.shape[0] / texture.shape[1]
    c = np.asarray(centre, dtype=np.float64)
    # a viewer in front looks along -normal; the texture's +u axis points to the viewer's right
    right = np.array([-np.sin(facing_yaw), np.cos(facing_yaw), 0.0])
    up = np.array([0.0, 0.0, 1.0])
    corners = [c - right * width / 2 + up * h / 2, c + right * width / 2 + up * h / 2,
               c + right * width / 2 - up * h / 2, c - right * width / 2 - up * h / 2]
    return TexturedQuad(np.array(corners), texture, name)


def corridor_sign_scene(templates: dict[str, np.ndarray], placements: dict[str, tuple[np.ndarray, float]],
                        rng: np.random.Generator | None = None, *, length: float = 12.0, half_width: float = 1.5,
                        height: float = 2.6) -> SimScene:
    """A corridor along +x with textured walls and signs facing the approaching robot.

    Parameters
    ----------
    templates : name -> sign image.
    placements : name -> (centre (3,) world position, width in metres); each sign faces −x.
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    quads = []
    for side in (1.0, -1.0):
        y = side * half_width
        quads.append(TexturedQuad(np.array([[-1.0, y, height], [length, y, height], [length, y, 0], [-1.0, y, 0]]),
                                  random_texture(rng, 1024), "wall"))
    quads.append(TexturedQuad(np.array([[length, half_width, height], [length, -half_width, height],
                                        [length, -half_width, 0], [length, half_width, 0]]), random_texture(rng, 1024), "end_wall"))
    quads.append(TexturedQuad(np.array([[length, half_width, 0], [length, -half_width, 0],
                                        [-1.0, -half_width, 0], [-1.0, half_width, 0]]), random_texture(rng, 1024), "floor"))
    for name, (centre, width) in placements.items():
        if name not in templates:
            raise DataError(f"placement for unknown sign {name!r}")
        quads.append(sign_quad(templates[name], centre, width, name))
    return SimScene(quads)
