"""Quadrotor flights: smooth waypoint trajectories with the attitude a quadrotor must take.

Positions are quintic Hermite splines through waypoints with zero velocity and acceleration at
the knots: every leg is a straight line flown with a smooth speed profile (peak 1.875 × the
mean), and acceleration — therefore attitude — is continuous.  The
attitude follows from differential flatness: the thrust axis ``z_body`` is parallel to
``a + g e_z`` and yaw is prescribed, giving ``R_world_body`` (Euler ``zyx``) and the body
angular velocity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from posekit.errors import ConfigError
from posekit.geometry.so3 import so3_log
from posekit.types.constants import GRAVITY

__all__ = ["FlightPath", "FlightStates", "Waypoint", "mission_by_name", "plan_flight"]


@dataclass(frozen=True)
class Waypoint:
    """A point to pass through (m), an optional yaw (rad; ``None`` = face the direction of
    travel) and a hover time (s) spent there."""

    x: float
    y: float
    z: float
    yaw: float | None = None
    hover: float = 0.0


@dataclass(frozen=True, kw_only=True)
class FlightStates:
    """Ground-truth states sampled at times ``t`` ``(N,)``.

    ``position``/``velocity``/``acceleration`` ``(N, 3)`` world frame; ``R_world_body``
    ``(N, 3, 3)``; ``omega_body`` ``(N, 3)`` rad/s.
    """

    t: NDArray[np.float64]
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    acceleration: NDArray[np.float64]
    R_world_body: NDArray[np.float64]
    omega_body: NDArray[np.float64]


def _quintic(p0, v0, p1, v1, T, s):
    """Quintic Hermite with zero end accelerations: value, 1st and 2nd derivative at s in [0, T]."""
    tau = s / T
    h = np.stack([1 - 10 * tau**3 + 15 * tau**4 - 6 * tau**5,
                  tau - 6 * tau**3 + 8 * tau**4 - 3 * tau**5,
                  10 * tau**3 - 15 * tau**4 + 6 * tau**5,
                  -4 * tau**3 + 7 * tau**4 - 3 * tau**5], axis=0)
    dh = np.stack([-30 * tau**2 + 60 * tau**3 - 30 * tau**4,
                   1 - 18 * tau**2 + 32 * tau**3 - 15 * tau**4,
                   30 * tau**2 - 60 * tau**3 + 30 * tau**4,
                   -12 * tau**2 + 28 * tau**3 - 15 * tau**4], axis=0) / T
    ddh = np.stack([-60 * tau + 180 * tau**2 - 120 * tau**3,
                    -36 * tau + 96 * tau**2 - 60 * tau**3,
                    60 * tau - 180 * tau**2 + 120 * tau**3,
                    -24 * tau + 84 * tau**2 - 60 * tau**3], axis=0) / T**2
    coef = [p0, v0 * T, p1, v1 * T]
    val = sum(h[i][:, None] * coef[i] for i in range(4))
    d1 = sum(dh[i][:, None] * coef[i] for i in range(4))
    d2 = sum(ddh[i][:, None] * coef[i] for i in range(4))
    return val, d1, d2


@dataclass(frozen=True)
class FlightPath:
    """Knot times ``(K,)``, knot values ``(K, 4)`` = x y z yaw (yaw unwrapped) and knot velocities."""

    knot_t: NDArray[np.float64]
    knot_p: NDArray[np.float64]
    knot_v: NDArray[np.float64]

    @property
    def duration(self) -> float:
        return float(self.knot_t[-1])

    def sample(self, t: NDArray[np.float64]) -> FlightStates:
        """States at times ``t`` (clipped to the flight)."""
        t = np.clip(np.asarray(t, dtype=np.float64), 0.0, self.duration)
        seg = np.clip(np.searchsorted(self.knot_t, t, side="right") - 1, 0, len(self.knot_t) - 2)
        val = np.empty((len(t), 4))
        d1 = np.empty((len(t), 4))
        d2 = np.empty((len(t), 4))
        for k in np.unique(seg):
            sel = seg == k
            T = self.knot_t[k + 1] - self.knot_t[k]
            v, a, b = _quintic(self.knot_p[k], self.knot_v[k], self.knot_p[k + 1], self.knot_v[k + 1], T,
                               t[sel] - self.knot_t[k])
            val[sel], d1[sel], d2[sel] = v, a, b
        R = attitude_from_acceleration(d2[:, :3], val[:, 3])
        omega = body_rates(R, t)
        return FlightStates(t=t, position=val[:, :3], velocity=d1[:, :3], acceleration=d2[:, :3],
                            R_world_body=R, omega_body=omega)


def attitude_from_acceleration(acc: NDArray[np.float64], yaw: NDArray[np.float64]) -> NDArray[np.float64]:
    """``R_world_body`` ``(N, 3, 3)`` with thrust axis along ``acc + g e_z`` and heading ``yaw``."""
    thrust = acc + np.array([0.0, 0.0, GRAVITY])
    z_b = thrust / np.linalg.norm(thrust, axis=1, keepdims=True)
    x_c = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=1)
    y_b = np.cross(z_b, x_c)
    y_b /= np.linalg.norm(y_b, axis=1, keepdims=True)
    x_b = np.cross(y_b, z_b)
    return np.stack([x_b, y_b, z_b], axis=2)


def body_rates(R: NDArray[np.float64], t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Body angular velocity ``(N, 3)`` from central differences of the attitude."""
    omega = np.zeros((len(t), 3))
    if len(t) < 2:
        return omega
    rel = np.swapaxes(R[:-1], 1, 2) @ R[1:]
    dt = np.diff(t)
    step = so3_log(rel) / np.where(dt > 0, dt, 1.0)[:, None]
    omega[1:-1] = 0.5 * (step[:-1] + step[1:])
    omega[0], omega[-1] = step[0], step[-1]
    return omega


def plan_flight(waypoints: list[Waypoint], *, speed: float = 0.8, vertical_speed: float = 0.4,
                yaw_rate: float = 0.6) -> FlightPath:
    """Knots through ``waypoints``: time per leg from distance and speed, pauses for hover."""
    if len(waypoints) < 2:
        raise ConfigError("a flight needs at least two waypoints")
    pts = np.array([[w.x, w.y, w.z] for w in waypoints])
    yaw_list: list[float] = []
    for i, w in enumerate(waypoints):
        if w.yaw is not None:
            yaw_list.append(w.yaw)
            continue
        j = i + 1
        while j < len(pts) and np.hypot(*(pts[j, :2] - pts[i, :2])) < 0.3:
            j += 1
        if j < len(pts):
            d = pts[j, :2] - pts[i, :2]
            yaw_list.append(float(np.arctan2(d[1], d[0])))
        else:
            yaw_list.append(yaw_list[-1] if yaw_list else 0.0)
    yaws = np.unwrap(np.array(yaw_list))
    times: list[float] = [0.0]
    poses = [np.r_[pts[0], yaws[0]]]
    if waypoints[0].hover > 0:
        times.append(waypoints[0].hover)
        poses.append(np.r_[pts[0], yaws[0]])
    for i in range(1, len(pts)):
        horiz = np.hypot(*(pts[i, :2] - pts[i - 1, :2]))
        vert = abs(pts[i, 2] - pts[i - 1, 2])
        turn = abs(yaws[i] - yaws[i - 1])
        dt = max(horiz / speed, vert / vertical_speed, turn / yaw_rate, 1.0)
        times.append(times[-1] + dt)
        poses.append(np.r_[pts[i], yaws[i]])
        if waypoints[i].hover > 0:
            times.append(times[-1] + waypoints[i].hover)
            poses.append(np.r_[pts[i], yaws[i]])
    knot_t = np.array(times)
    knot_p = np.array(poses)
    # Zero velocity at every knot: each leg is then an exact straight line (no corner cutting
    # through walls), flown with a smooth minimum-jerk-like speed profile.
    vel = np.zeros_like(knot_p)
    return FlightPath(knot_t=knot_t, knot_p=knot_p, knot_v=vel)


def _office_mission() -> list[Waypoint]:
    h0, h1 = 1.2, 4.2
    W = Waypoint
    return [
        W(1.5, 7.0, 0.25, yaw=0.0), W(1.5, 7.0, h0, yaw=0.0, hover=2.0),  # take-off
        W(2.6, 7.0, h0), W(2.6, 4.5, h0), W(3.8, 1.9, h0), W(6.5, 1.5, h0), W(6.5, 4.5, h0),  # south room 1, over the table
        W(2.6, 4.5, h0), W(2.6, 7.0, h0),
        W(9.6, 7.0, h0), W(9.6, 4.0, h0), W(11.9, 2.5, h0), W(13.8, 4.5, h0), W(9.6, 4.5, h0), W(9.6, 7.0, h0),
        W(12.6, 7.0, h0), W(12.6, 10.0, h0), W(16.8, 10.4, h0), W(18.0, 13.2, h0), W(11.0, 13.2, h0),
        W(11.0, 9.2, h0), W(12.6, 9.2, h0), W(12.6, 7.0, h0),  # north room loop, over a table
        W(16.6, 7.0, h0), W(16.6, 4.0, h0), W(20.0, 2.0, h0), W(22.5, 4.5, h0), W(16.6, 4.5, h0), W(16.6, 7.0, h0),
        W(21.0, 7.0, h0), W(21.0, 11.0, h0, hover=2.0),  # into the shaft
        W(21.0, 11.0, h1, hover=3.0),  # climb to the upper floor
        W(21.0, 7.0, h1), W(13.6, 7.0, h1), W(13.6, 3.0, h1), W(17.5, 2.0, h1), W(22.0, 4.0, h1), W(21.0, 7.0, h1),
        W(9.1, 7.0, h1), W(9.1, 11.0, h1), W(16.0, 12.5, h1), W(11.0, 9.0, h1), W(9.1, 9.0, h1), W(9.1, 7.0, h1),
        W(5.6, 7.0, h1), W(5.6, 3.0, h1), W(2.0, 2.0, h1), W(2.0, 5.0, h1), W(5.6, 5.0, h1), W(5.6, 7.0, h1),
        W(2.6, 7.0, h1), W(2.6, 11.0, h1), W(4.0, 12.5, h1), W(2.8, 10.4, h1), W(2.6, 7.0, h1),  # over a table
        W(21.0, 7.0, h1), W(21.0, 11.0, h1, hover=2.0),
        W(21.0, 11.0, h0, hover=3.0),  # back down
        W(21.0, 7.0, h0), W(1.5, 7.0, h0, yaw=np.pi, hover=2.0), W(1.5, 7.0, 0.25, yaw=np.pi),
    ]


def _warehouse_mission() -> list[Waypoint]:
    W = Waypoint
    levels = (1.3, 4.8, 8.1)
    h0 = levels[0]
    out = [W(3.0, 9.0, 0.25, yaw=0.0), W(3.0, 9.0, h0, yaw=0.0, hover=2.0), W(3.0, 3.7, h0), W(7.5, 3.7, h0),
           W(10.5, 2.2, h0)]
    for k, h in enumerate(levels):
        off = 2.0 * k
        out += [W(15.0, 5.5, h), W(20.0, 4.0, h), W(27.0, 4.5, h), W(27.0, 14.7, h), W(17.0, 14.7, h),
                W(8.7 + off, 16.0, h), W(8.7 + off, 12.5, h), W(12.0, 5.5, h), W(10.0 + off, 2.2, h),
                W(15.0, 5.5, h), W(15.0, 9.0, h, hover=2.0)]
        if k + 1 < len(levels):
            out += [W(15.0, 9.0, levels[k + 1], hover=3.0)]
    out += [W(15.0, 9.0, h0, hover=3.0), W(15.0, 5.5, h0), W(12.0, 5.5, h0), W(7.5, 3.7, h0), W(3.0, 3.7, h0),
            W(3.0, 9.0, h0, hover=2.0), W(3.0, 9.0, 0.25)]
    return out


def _long_corridor_mission() -> list[Waypoint]:
    """Take off in the start room, fly the corridor to 2 m before its end and back, land."""
    W = Waypoint
    h = 1.2
    # the yaw at the far end is given: left to "face the direction of travel" it would be the
    # direction of the leg after the turn (back), and the UAV would turn slowly all the way out
    return [W(-2.0, 1.1, 0.25, yaw=0.0), W(-2.0, 1.1, h, yaw=0.0, hover=2.0), W(-1.0, 1.1, h),
            W(58.0, 1.1, h, yaw=0.0, hover=1.0), W(58.0, 1.1, h, yaw=np.pi), W(-2.0, 1.1, h, yaw=np.pi, hover=2.0),
            W(-2.0, 1.1, 0.25, yaw=np.pi)]


_MISSIONS = {"office": _office_mission, "warehouse": _warehouse_mission, "long_corridor": _long_corridor_mission}


def mission_by_name(name: str) -> list[Waypoint]:
    """The built-in mission for a built-in world."""
    try:
        return _MISSIONS[name]()
    except KeyError:
        raise ConfigError(f"no built-in mission for world '{name}'; known: {', '.join(_MISSIONS)}") from None
