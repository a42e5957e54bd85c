"""Missions planned on the free space of a floor-plan world: a collision-checked waypoint tour.

The roadmap is a lattice of nodes on the flyable cells (:attr:`PlanWorld.flyable`) with at least
:attr:`TourConfig.node_clearance` to the nearest wall, joined where the straight line between two
nodes keeps :attr:`TourConfig.line_clearance` all along.  A storey's tour goes greedily to the
nearest (by roadmap distance) node not yet seen, until its length budget is spent, then to the
shaft; every leg is a roadmap path shortened by line of sight (string pulling), so each straight
leg the flight flies is collision-checked against the walls.

The mission: take off near where the recording robot started, tour the ground floor, climb the
shaft, tour the upper floor (nodes unseen below first), come down and land where it took off.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

from posekit.errors import DataError
from posekit.sim.flight import Waypoint
from posekit.sim.world_from_floor_plan import PlanWorld

__all__ = ["TourConfig", "plan_tour"]


@dataclass(frozen=True)
class TourConfig:
    """Settings of the tour (m).

    Attributes
    ----------
    node_spacing
        Lattice spacing of the roadmap nodes.
    node_clearance, line_clearance
        Distance to the nearest wall a node needs, and a straight leg needs all along.
    link_distance
        Longest roadmap edge.
    seen_radius
        A node this close to a visited node counts as seen.
    storey_budget
        Length of each storey's tour before heading to the shaft.
    flight_height
        Flight height above each storey's floor.
    """

    node_spacing: float = 1.0
    node_clearance: float = 0.5
    line_clearance: float = 0.35
    link_distance: float = 3.5
    seen_radius: float = 3.0
    storey_budget: float = 70.0
    flight_height: float = 1.2


def _block_maxima(value: NDArray[np.float64], step: int,
                  least: float) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Row and column of the largest ``value`` in each ``step × step`` block, where it is ≥ ``least``."""
    ny, nx = value.shape
    by, bx = -(-ny // step), -(-nx // step)
    padded = np.zeros((by * step, bx * step))
    padded[:ny, :nx] = value
    blocks = padded.reshape(by, step, bx, step).transpose(0, 2, 1, 3).reshape(by, bx, step * step)
    arg = blocks.argmax(axis=2)
    best = np.take_along_axis(blocks, arg[..., None], axis=2)[..., 0]
    bi, bj = np.nonzero(best >= least)
    k = arg[bi, bj]
    return bi * step + k // step, bj * step + k % step


class _Roadmap:
    def __init__(self, pw: PlanWorld, cfg: TourConfig) -> None:
        plan = pw.plan
        self.cfg = cfg
        self.res = plan.resolution
        self.origin = plan.origin_xy
        clear = plan.clearance()
        self.safe = pw.flyable & (clear >= cfg.line_clearance)
        self.safe_free = plan.free & (clear >= cfg.line_clearance)  # the shaft area included
        step = max(round(cfg.node_spacing / self.res), 1)
        rows, cols = _block_maxima(np.where(pw.flyable, clear, 0.0), step, cfg.node_clearance)
        self.nodes = plan.cell_centre(rows, cols)
        if len(self.nodes) < 2:
            raise DataError(f"floor plan '{plan.name}': no free space to plan a flight in")
        self.graph = self._edges()
        # the largest connected part of the roadmap is what is flown
        _, label = connected_components(self.graph, directed=False)
        main = label == np.argmax(np.bincount(label))
        self.nodes = self.nodes[main]
        self.graph = self.graph[main][:, main]

    def clear_line(self, a: NDArray[np.float64], b: NDArray[np.float64], *, shaft: bool = False) -> bool:
        """Whether the straight leg a–b keeps the line clearance all along."""
        mask = self.safe_free if shaft else self.safe
        n = max(int(np.hypot(*(b - a)) / (0.25 * self.res)), 1) + 1
        pts = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
        ij = np.floor((pts - self.origin) / self.res).astype(np.int64)
        ok = (ij[:, 0] >= 0) & (ij[:, 0] < mask.shape[1]) & (ij[:, 1] >= 0) & (ij[:, 1] < mask.shape[0])
        return bool(ok.all() and mask[ij[:, 1], ij[:, 0]].all())

    def _edges(self) -> csr_matrix:
        p = self.nodes
        pairs = cKDTree(p).query_pairs(self.cfg.link_distance, output_type="ndarray")
        keep = np.array([self.clear_line(p[a], p[b]) for a, b in pairs], dtype=bool).reshape(-1)
        i, j = pairs[keep, 0], pairs[keep, 1]
        w = np.hypot(*(p[i] - p[j]).T)
        n = len(p)
        return csr_matrix((np.r_[w, w], (np.r_[i, j], np.r_[j, i])), shape=(n, n))

    def nearest_node(self, xy: NDArray[np.float64], *, shaft: bool = False) -> int:
        order = np.argsort(np.hypot(*(self.nodes - xy).T))
        for k in order[:200]:
            if self.clear_line(xy, self.nodes[k], shaft=shaft):
                return int(k)
        raise DataError(f"no roadmap node in line of sight of ({xy[0]:.1f}, {xy[1]:.1f})")

    def path(self, a: int, b: int, pred: NDArray[np.int64]) -> list[int]:
        out = [b]
        while out[-1] != a:
            nxt = int(pred[out[-1]])
            if nxt < 0:
                raise DataError("the roadmap is not connected between the tour's nodes")
            out.append(nxt)
        return out[::-1]

    def pulled(self, route: list[int]) -> list[NDArray[np.float64]]:
        """The route's node positions, shortened by line of sight."""
        pts = [self.nodes[k] for k in route]
        out = [pts[0]]
        i = 0
        while i < len(pts) - 1:
            j = len(pts) - 1
            while j > i + 1 and not self.clear_line(pts[i], pts[j]):
                j -= 1
            out.append(pts[j])
            i = j
        return out


def _storey_tour(rm: _Roadmap, start: int, end: int, seen: NDArray[np.bool_]) -> list[NDArray[np.float64]]:
    """Greedy tour from ``start`` over unseen nodes within the budget, ending at ``end``."""
    cfg = rm.cfg
    legs: list[NDArray[np.float64]] = []
    here, length = start, 0.0
    tree = cKDTree(rm.nodes)

    def mark(k: int) -> None:
        seen[tree.query_ball_point(rm.nodes[k], cfg.seen_radius)] = True

    seen = seen.copy()
    mark(start)
    to_end = dijkstra(rm.graph, indices=end)
    while True:
        dist, pred = dijkstra(rm.graph, indices=here, return_predecessors=True)
        cand = np.flatnonzero(~seen & np.isfinite(dist))
        if not len(cand):
            break
        nxt = int(cand[np.argmin(dist[cand])])
        if length + dist[nxt] + to_end[nxt] > cfg.storey_budget:
            break
        route = rm.path(here, nxt, pred)
        legs += rm.pulled(route)[1:]
        for k in route:
            mark(k)
        length += float(dist[nxt])
        here = nxt
    _, pred = dijkstra(rm.graph, indices=here, return_predecessors=True)
    if here != end:
        legs += rm.pulled(rm.path(here, end, pred))[1:]
    return legs


def plan_tour(pw: PlanWorld, config: TourConfig | None = None) -> list[Waypoint]:
    """The two-storey mission of a floor-plan world (see the module docstring).

    Raises
    ------
    DataError
        No flyable space, or the take-off point and the shaft are not connected.
    """
    cfg = config or TourConfig()
    rm = _Roadmap(pw, cfg)
    world = pw.world
    x0, y0, x1, y1 = world.shaft
    shaft_xy = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    home = int(np.argmin(np.hypot(*(rm.nodes - pw.plan.path_xy[0]).T)))  # take off at the node nearest the start
    at_shaft = rm.nearest_node(shaft_xy, shaft=True)
    h0 = world.levels[0].z_floor + cfg.flight_height
    h1 = world.levels[1].z_floor + cfg.flight_height
    seen = np.zeros(len(rm.nodes), dtype=bool)
    lower = _storey_tour(rm, home, at_shaft, seen)
    seen_lower = np.zeros(len(rm.nodes), dtype=bool)
    for p in lower:
        seen_lower |= np.hypot(*(rm.nodes - p).T) <= cfg.seen_radius
    upper = _storey_tour(rm, at_shaft, at_shaft, seen_lower)
    _, pred = dijkstra(rm.graph, indices=at_shaft, return_predecessors=True)
    back = rm.pulled(rm.path(at_shaft, home, pred))[1:]
    W = Waypoint
    hx, hy = rm.nodes[home]
    sx, sy = shaft_xy
    out = [W(hx, hy, 0.25, yaw=0.0), W(hx, hy, h0, yaw=0.0, hover=2.0)]
    out += [W(float(p[0]), float(p[1]), h0) for p in lower]
    out += [W(sx, sy, h0, hover=2.0), W(sx, sy, h1, hover=3.0)]
    out += [W(float(p[0]), float(p[1]), h1) for p in [rm.nodes[at_shaft], *upper]]
    out += [W(sx, sy, h1, hover=2.0), W(sx, sy, h0, hover=3.0)]
    out += [W(float(p[0]), float(p[1]), h0) for p in [rm.nodes[at_shaft], *back]]
    out += [W(hx, hy, h0, hover=2.0), W(hx, hy, 0.25)]
    return out
