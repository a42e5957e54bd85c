"""A global line-segment map (the service-robot design, §III.B-C).

Frames' segments are transformed by their pose, associated with the global segments by the
segment distance criterion (:mod:`posekit.mapping.segment_association`, eq. 8) and either
extend the segment they map to or enter the map as new landmarks.  The global fitness of a
pose (eq. 9) is the sum, over the associated segments, of the distances of both end points to
the global segment's line:

``fitness = sum_i (|a_i x_i1 + b_i y_i1 + c_i| + |a_i x_i2 + b_i y_i2 + c_i|) / sqrt(a_i^2 + b_i^2)``

and :func:`align_pose` minimises it over the pose with a particle swarm
(:mod:`posekit.mapping.pso`) started from a given pose estimate.

A global segment's line is the total-least-squares line of all end points associated with it
(kept as running sums), its extent the hull of their projections.
"""

from __future__ import annotations

import functools
import json
import math
import os
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from posekit.errors import DataError, FormatError
from posekit.fusion.intersection import covariance_intersection
from posekit.geometry.so2 import wrap_angle
from posekit.mapping.line_segments import LineSegments
from posekit.mapping.map_io import encode_png
from posekit.mapping.pso import PsoConfig, PsoResult, pso_minimize
from posekit.mapping.segment_association import AssociationConfig, associate_segments
from posekit.util.atomic import atomic_write_bytes, atomic_write_text

__all__ = ["AlignmentResult", "LineMap", "align_pose", "align_pose_ci", "fitness"]


def _transform_endpoints(endpoints: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """``(K, 2, 2)`` end points in the sensor frame -> ``(P, K, 2, 2)`` in the world for ``(P, 3)`` poses."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    x, y = endpoints[..., 0], endpoints[..., 1]
    wx = c[:, None, None] * x[None] - s[:, None, None] * y[None] + poses[:, 0, None, None]
    wy = s[:, None, None] * x[None] + c[:, None, None] * y[None] + poses[:, 1, None, None]
    return np.stack((wx, wy), axis=-1)


def fitness(lines: np.ndarray, endpoints_sensor: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Eq. 9 for many poses at once.

    Parameters
    ----------
    lines
        ``(K, 3)`` world lines ``(a, b, c)`` of the global segments associated with each data segment.
    endpoints_sensor
        ``(K, 2, 2)`` end points of the data segments in the sensor frame (m).
    poses
        ``(P, 3)`` or ``(3,)`` candidate sensor poses ``(x, y, theta)``.

    Returns
    -------
    ``(P,)`` (or scalar) sum of end-point-to-line distances (m).
    """
    poses = np.asarray(poses, dtype=np.float64)
    single = poses.ndim == 1
    p = _transform_endpoints(endpoints_sensor, poses.reshape(-1, 3))  # (P, K, 2, 2)
    a, b, c = lines[:, 0], lines[:, 1], lines[:, 2]
    d = np.abs(a[None, :, None] * p[..., 0] + b[None, :, None] * p[..., 1] + c[None, :, None])
    total = (d / np.hypot(a, b)[None, :, None]).sum(axis=(1, 2))
    return total[0] if single else total


@dataclass
class LineMap:
    """Global line segments with their association statistics (world frame, m).

    Attributes
    ----------
    association
        Gates used when frames are added.
    """

    association: AssociationConfig = field(default_factory=AssociationConfig)
    _sum: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    _outer: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 2)))
    _count: np.ndarray = field(default_factory=lambda: np.zeros(0))
    _ends: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 2)))
    _lines: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    observations: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    frames: int = 0

    def __len__(self) -> int:
        return int(self._lines.shape[0])

    @property
    def lines(self) -> np.ndarray:
        """``(M, 3)`` world lines ``(a, b, c)``, unit normals."""
        return self._lines.copy()

    @property
    def endpoints(self) -> np.ndarray:
        """``(M, 2, 2)`` world end points of the global segments."""
        n = self._lines[:, :2]
        direction = np.column_stack((-n[:, 1], n[:, 0]))
        foot = -self._lines[:, 2:3] * n
        t = np.einsum("mpd,md->mp", self._ends, direction)
        return foot[:, None, :] + t[:, :, None] * direction[:, None, :]

    def segments(self) -> LineSegments:
        """The global segments as :class:`LineSegments` (point ranges -1, rms 0)."""
        m = len(self)
        return LineSegments(self.endpoints, self.lines, np.full((m, 2), -1, dtype=np.int64), np.zeros(m))

    def _refit(self, idx: np.ndarray) -> None:
        for i in idx:
            mean = self._sum[i] / self._count[i]
            cov = self._outer[i] / self._count[i] - np.outer(mean, mean)
            _, vecs = np.linalg.eigh(cov)
            n = vecs[:, 0]
            old = self._lines[i, :2]
            if old @ n < 0:
                n = -n
            self._lines[i] = (n[0], n[1], -n @ mean)

    def _add_points(self, i: int, pts: np.ndarray) -> None:
        self._sum[i] += pts.sum(axis=0)
        self._outer[i] += pts.T @ pts
        self._count[i] += pts.shape[0]

    def add_frame(self, segments_sensor: LineSegments, pose_world_sensor: np.ndarray) -> np.ndarray:
        """Add one frame's segments seen from ``pose_world_sensor`` ``(x, y, theta)``.

        Returns
        -------
        ``(K,)`` int64: the global segment each frame segment was associated with (before this
        frame), -1 where it started a new global segment.
        """
        world = segments_sensor.transformed(np.asarray(pose_world_sensor, dtype=np.float64))
        assoc = associate_segments(self.segments(), world, self.association) if len(self) else \
            np.full(len(world), -1, dtype=np.int64)
        candidates: dict[int, list[np.ndarray]] = {}
        for k in range(len(world)):
            e = world.endpoints[k]
            if assoc[k] >= 0:
                i = int(assoc[k])
                self.observations[i] += 1
            else:
                i = len(self)
                self._sum = np.vstack((self._sum, np.zeros((1, 2))))
                self._outer = np.concatenate((self._outer, np.zeros((1, 2, 2))))
                self._count = np.append(self._count, 0.0)
                self._ends = np.concatenate((self._ends, e[None]))
                self._lines = np.vstack((self._lines, world.lines[k]))
                self.observations = np.append(self.observations, 1)
            self._add_points(i, e)
            candidates.setdefault(i, []).append(e)
        idx = np.array(sorted(candidates), dtype=np.int64)
        self._refit(idx)
        for i in idx:
            # the extent is the hull, along the refitted line, of the previous extreme points
            # and this frame's end points
            pts = np.concatenate([self._ends[i]] + candidates[int(i)])
            n = self._lines[i, :2]
            t = pts @ np.array([-n[1], n[0]])
            self._ends[i] = pts[[int(np.argmin(t)), int(np.argmax(t))]]
        self.frames += 1
        return assoc

    # ------------------------------------------------------------------ output
    def to_dict(self) -> dict:
        """Plain data for JSON: segments with end points, line, observation count."""
        ends = self.endpoints
        return {"frames": self.frames, "segments": [
            {"endpoints": ends[i].tolist(), "line_abc": self._lines[i].tolist(),
             "observations": int(self.observations[i])} for i in range(len(self))]}

    def write_json(self, path: str | os.PathLike[str]) -> None:
        """Write :meth:`to_dict` as JSON."""
        atomic_write_text(path, json.dumps(self.to_dict(), indent=1) + "\n")

    @staticmethod
    def read_json_segments(path: str | os.PathLike[str]) -> LineSegments:
        """The segments of a line-map JSON file (as written by :meth:`write_json`)."""
        try:
            with open(path, encoding="utf-8") as handle:
                data = json.load(handle)
            ends = np.array([s["endpoints"] for s in data["segments"]], dtype=np.float64).reshape(-1, 2, 2)
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
            raise FormatError(path, f"expected a line map JSON with segments[].endpoints: {exc}") from exc
        return LineSegments.from_endpoints(ends)

    def _bounds(self, margin: float) -> tuple[float, float, float, float]:
        if len(self) == 0:
            raise DataError("the line map is empty: nothing to draw")
        e = self.endpoints.reshape(-1, 2)
        lo, hi = e.min(axis=0) - margin, e.max(axis=0) + margin
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    def to_svg(self, *, scale: float = 20.0, margin: float = 1.0, stroke: float = 1.5,
               trajectory: np.ndarray | None = None) -> str:
        """SVG text, ``scale`` pixels per metre, north up; optional ``(N, 2)`` trajectory in grey."""
        x0, y0, x1, y1 = self._bounds(margin)
        w, h = (x1 - x0) * scale, (y1 - y0) * scale

        def px(p: np.ndarray) -> tuple[float, float]:
            return (p[0] - x0) * scale, (y1 - p[1]) * scale

        out = [(f'<svg xmlns="http://www.w3.org/2000/svg" width="{w:.0f}" height="{h:.0f}" '
                f'viewBox="0 0 {w:.1f} {h:.1f}">'), '<rect width="100%" height="100%" fill="white"/>']
        if trajectory is not None and len(trajectory) > 1:
            pts = " ".join("{:.1f},{:.1f}".format(*px(p)) for p in np.asarray(trajectory)[:, :2])
            out.append(f'<polyline points="{pts}" fill="none" stroke="#aaaaaa" stroke-width="1"/>')
        for e in self.endpoints:
            (ax, ay), (bx, by) = px(e[0]), px(e[1])
            out.append(f'<line x1="{ax:.1f}" y1="{ay:.1f}" x2="{bx:.1f}" y2="{by:.1f}" '
                       f'stroke="black" stroke-width="{stroke}"/>')
        out.append("</svg>")
        return "\n".join(out) + "\n"

    def write_svg(self, path: str | os.PathLike[str], **options: object) -> None:
        """Write :meth:`to_svg`."""
        atomic_write_text(path, self.to_svg(**options))  # type: ignore[arg-type]

    def render(self, *, resolution: float = 0.05, margin: float = 1.0,
               trajectory: np.ndarray | None = None) -> np.ndarray:
        """``(H, W, 3)`` uint8 RGB image of the segments (black on white), north up."""
        import cv2

        x0, y0, x1, y1 = self._bounds(margin)
        w = int(np.ceil((x1 - x0) / resolution))
        h = int(np.ceil((y1 - y0) / resolution))
        img = np.full((h, w, 3), 255, dtype=np.uint8)

        def px(p: np.ndarray) -> np.ndarray:
            return np.column_stack(((p[:, 0] - x0) / resolution, (y1 - p[:, 1]) / resolution)).round().astype(np.int32)

        if trajectory is not None and len(trajectory) > 1:
            cv2.polylines(img, [px(np.asarray(trajectory)[:, :2])], False, (170, 170, 170), 1)
        for e in self.endpoints:
            a, b = px(e)
            cv2.line(img, tuple(int(v) for v in a), tuple(int(v) for v in b), (0, 0, 0), 1, cv2.LINE_AA)
        return img

    def write_png(self, path: str | os.PathLike[str], **options: object) -> None:
        """Write :meth:`render` as PNG."""
        atomic_write_bytes(path, encode_png(self.render(**options)))  # type: ignore[arg-type]


@dataclass(frozen=True, kw_only=True)
class AlignmentResult:
    """Outcome of :func:`align_pose`.

    Attributes
    ----------
    pose
        ``(3,)`` aligned pose ``(x, y, theta)``.
    initial_pose
        ``(3,)`` the start.
    fitness, initial_fitness
        Eq. 9 at the aligned and the initial pose (m).
    associated
        Number of frame segments with a global partner.
    pso
        The swarm's result (of the last round).
    """

    pose: np.ndarray
    initial_pose: np.ndarray
    fitness: float
    initial_fitness: float
    associated: int
    pso: PsoResult | None


def align_pose(line_map: LineMap, segments_sensor: LineSegments, initial_pose: np.ndarray,
               search_radius: ArrayLike = (0.3, 0.3, 0.1), *, config: PsoConfig | None = None,
               rounds: int = 3, initial_association: AssociationConfig | None = None,
               rng: np.random.Generator | None = None) -> AlignmentResult:
    """Align a frame's segments to the map by PSO on the global fitness (eq. 9-11).

    Segments are associated at the current pose estimate (first the initial pose, e.g. the
    CI-fused one), the fitness is minimised by :func:`~posekit.mapping.pso.pso_minimize` in the
    box ``pose +- search_radius`` (m, m, rad), and with ``rounds > 1`` the association is redone
    at the new pose and the swarm run again around it.  The first association uses gates
    widened by the search radius (``initial_association``; default: the map's gates plus
    ``hypot(rx, ry)`` on distance and gap and ``r_theta`` on angle), since the start may be off
    by that much; later rounds use the map's own gates.

    Raises
    ------
    DataError
        No frame segment could be associated with the map (nothing to align against).
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    pose = np.asarray(initial_pose, dtype=np.float64).copy()
    start = pose.copy()
    model = line_map.segments()
    result = None
    initial_fitness = math.nan  # set in the first round, which raises when nothing is associated
    n_assoc = 0
    radius = np.broadcast_to(np.asarray(search_radius, dtype=np.float64), (3,))
    base = line_map.association
    wide = initial_association or AssociationConfig(
        max_distance=base.max_distance + float(np.hypot(radius[0], radius[1])),
        max_angle=base.max_angle + float(radius[2]), max_gap=base.max_gap + float(np.hypot(radius[0], radius[1])))
    for round_ in range(max(1, rounds)):
        gates = wide if round_ == 0 else base
        assoc = associate_segments(model, segments_sensor.transformed(pose), gates)
        used = assoc >= 0
        n_assoc = int(used.sum())
        if n_assoc == 0:
            if result is None:
                raise DataError("no segment of the frame matches the line map at the initial pose: "
                                "cannot align (enlarge the association gates or improve the initial pose)")
            break
        lines = model.lines[assoc[used]]
        ends = segments_sensor.endpoints[used]
        if round_ == 0:
            initial_fitness = float(fitness(lines, ends, start))
        result = pso_minimize(functools.partial(fitness, lines, ends), pose, radius, config, rng)
        pose = result.x
    final_assoc = associate_segments(model, segments_sensor.transformed(pose), line_map.association)
    used = final_assoc >= 0
    final = float(fitness(model.lines[final_assoc[used]], segments_sensor.endpoints[used], pose))
    return AlignmentResult(pose=pose, initial_pose=start, fitness=final,
                           initial_fitness=float(initial_fitness), associated=int(used.sum()), pso=result)


def align_pose_ci(line_map: LineMap, segments_sensor: LineSegments, pose_a: np.ndarray, cov_a: np.ndarray,
                  pose_b: np.ndarray, cov_b: np.ndarray, *, sigmas: float = 3.0,
                  min_radius: tuple[float, float, float] = (0.05, 0.05, 0.01), config: PsoConfig | None = None,
                  rng: np.random.Generator | None = None) -> AlignmentResult:
    """The design's pipeline: fuse two pose estimates by Covariance Intersection, then align by PSO.

    Parameters
    ----------
    pose_a, pose_b
        ``(3,)`` pose estimates ``(x, y, theta)`` of the same frame, e.g. odometry and ICP.
    cov_a, cov_b
        ``(3, 3)`` their covariances (m^2, rad^2).
    sigmas
        The swarm searches ``fused +- sigmas * std`` (at least ``min_radius``).
    """
    a = np.asarray(pose_a, dtype=np.float64)
    b = np.asarray(pose_b, dtype=np.float64).copy()
    b[2] = a[2] + wrap_angle(b[2] - a[2])  # fuse the angle next to a's, not across the wrap
    fused, cov, _ = covariance_intersection(a, np.asarray(cov_a, dtype=np.float64), b,
                                            np.asarray(cov_b, dtype=np.float64))
    radius = np.maximum(sigmas * np.sqrt(np.diag(cov)), np.asarray(min_radius, dtype=np.float64))
    return align_pose(line_map, segments_sensor, fused, radius, config=config, rng=rng)
