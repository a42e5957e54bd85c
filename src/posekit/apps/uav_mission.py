"""The built-in multi-floor missions: simulate a flight, estimate it, score it.

What ``posekit demo`` and ``posekit simulate-uav`` share (and ``bench/uav.py``): a
:class:`MissionSettings` names the built-in world (and its mission), the simulation seed, a
fault scenario of :data:`FAULT_PRESETS` and where to cut the flight short;
:func:`simulate_mission` turns it into a sensor log, :func:`run_mission` also runs the estimator
on that log and scores it against the simulated ground truth.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from posekit.apps.plan_worlds import PLAN_WORLD_NAMES, load_plan_world, plan_log_path
from posekit.errors import ConfigError
from posekit.sim.flight import FlightPath, Waypoint, mission_by_name, plan_flight
from posekit.sim.imu_artefacts import BaroEffects, ImuVibration
from posekit.sim.laser_artefacts import LaserArtefacts
from posekit.sim.pedestrians import walk_pedestrians
from posekit.sim.uav_sensors import Faults, SensorConfig, simulate_sensors
from posekit.sim.world import WORLD_NAMES, World, world_by_name
from posekit.types.uav_log import UavLog
from posekit.uav.evaluate import FlightErrors, evaluate_flight
from posekit.uav.pipeline import EstimatorConfig, EstimatorResult, run_estimator
from posekit.util.progress import Progress

__all__ = ["FAULT_PRESETS", "FaultName", "MissionOutcome", "MissionSettings", "WorldName", "check_mission",
           "mission_flight", "mission_world", "run_mission", "simulate_mission"]

#: The built-in worlds (:data:`posekit.sim.world.WORLD_NAMES`) and the worlds built from real floor
#: plans (:data:`posekit.apps.plan_worlds.PLAN_WORLD_NAMES`), each with its mission.
WorldName = Literal["office", "warehouse", "long_corridor", "intel", "fr079", "csail", "infinite_corridor"]
#: The named fault scenarios of :data:`FAULT_PRESETS`.
FaultName = Literal["none", "laser_dropout", "mirror_occluded", "baro_step", "imu_bias"]

#: Named fault scenarios for ``--fault NAME`` (times in s after take-off).
FAULT_PRESETS: dict[str, Faults] = {
    "none": Faults(),
    "laser_dropout": Faults(laser_dropout=(60.0, 62.0)),
    "mirror_occluded": Faults(mirror_occluded=(40.0, 55.0)),
    "baro_step": Faults(baro_step=(30.0, 2.0), laser_dropout=(80.0, 84.0)),  # the step, then 4 s on the barometer
    "imu_bias": Faults(gyro_bias_step=(50.0, 0.02)),
}


@dataclass(frozen=True, kw_only=True)
class MissionSettings:
    """The simulated flight: what ``config.yml`` of ``posekit simulate-uav`` holds.

    Attributes
    ----------
    world
        Built-in world: ``office`` (2 storeys) or ``warehouse`` (3); its built-in mission is flown.
    seed
        Seed of the sensor simulation.
    fault
        Fault scenario (:data:`FAULT_PRESETS`).
    duration
        Cut the flight after this many seconds (``None``: the whole mission).
    people, artefacts
        Worlds from floor plans only (the built-in worlds stay ideal): pedestrians walking
        (:mod:`posekit.sim.pedestrians`) and the Hokuyo/IMU/barometer artefacts
        (:mod:`posekit.sim.laser_artefacts`, :mod:`posekit.sim.imu_artefacts`).
    """

    world: WorldName = "office"
    seed: int = 0
    fault: FaultName = "none"
    duration: float | None = None
    people: bool = True
    artefacts: bool = True


@dataclass(frozen=True, kw_only=True)
class MissionOutcome:
    """A simulated, estimated and scored flight, and the seconds the simulation took."""

    log: UavLog
    result: EstimatorResult
    errors: FlightErrors
    sim_seconds: float


def check_mission(mission: MissionSettings) -> None:
    """Raise :class:`~posekit.errors.ConfigError` unless the world and the fault are known (and the
    log a floor-plan world is built from is present)."""
    if mission.fault not in FAULT_PRESETS:
        raise ConfigError(f"unknown fault '{mission.fault}'; known: {', '.join(FAULT_PRESETS)}")
    if mission.world not in WORLD_NAMES + PLAN_WORLD_NAMES:
        raise ConfigError(f"unknown world '{mission.world}'; built-in worlds: {', '.join(WORLD_NAMES)}; "
                          f"from floor plans: {', '.join(PLAN_WORLD_NAMES)}")
    if mission.world in PLAN_WORLD_NAMES:
        plan_log_path(mission.world)  # its log must be in the data folder


def mission_world(name: str) -> tuple[World, list[Waypoint]]:
    """The world ``name`` and its mission: built in, or built from a real floor plan (cached)."""
    if name in PLAN_WORLD_NAMES:
        source = load_plan_world(name)
        return source.plan_world.world, source.mission
    return world_by_name(name), mission_by_name(name)


def _truncate(flight: FlightPath, duration: float | None) -> FlightPath:
    """``flight`` up to the last knot at or before ``duration`` (at least its first two knots)."""
    if duration is None or duration >= flight.duration:
        return flight
    keep = flight.knot_t <= duration
    keep[: 2] = True
    return FlightPath(flight.knot_t[keep], flight.knot_p[keep], flight.knot_v[keep])


def mission_flight(mission: MissionSettings) -> tuple[World, FlightPath]:
    """The world of ``mission`` and the path it flies there (cut at ``mission.duration``).

    Raises
    ------
    ConfigError
        An unknown world or fault.
    """
    check_mission(mission)
    world, waypoints = mission_world(mission.world)
    return world, _truncate(plan_flight(waypoints), mission.duration)


def simulate_mission(mission: MissionSettings, progress: Progress | None = None) -> tuple[UavLog, float]:
    """The simulated sensor log of ``mission`` and the seconds the simulation took.

    Raises
    ------
    ConfigError
        An unknown world or fault.
    """
    world, flight = mission_flight(mission)
    t0 = time.perf_counter()
    config = SensorConfig(faults=FAULT_PRESETS[mission.fault])
    people = None
    if mission.world in PLAN_WORLD_NAMES:
        pw = load_plan_world(mission.world).plan_world
        if mission.artefacts:
            config = replace(config, laser_artefacts=LaserArtefacts(), imu_vibration=ImuVibration(),
                             baro_effects=BaroEffects())
        if mission.people:
            people = walk_pedestrians(pw.flyable, pw.plan.origin_xy, pw.plan.resolution,
                                      [level.z_floor for level in world.levels], flight.duration,
                                      np.random.default_rng([mission.seed, 1]))
    log = simulate_sensors(world, flight, config=config, seed=mission.seed, progress=progress,
                           pedestrians=people)
    log.meta["fault"] = mission.fault
    return log, time.perf_counter() - t0


def run_mission(mission: MissionSettings, estimator: EstimatorConfig | None = None,
                sim_progress: Progress | None = None, est_progress: Progress | None = None) -> MissionOutcome:
    """Simulate ``mission``, run the estimator (settings ``estimator``) on the log and score it."""
    log, sim_seconds = simulate_mission(mission, sim_progress)
    assert log.ground_truth is not None, "a simulated log holds its ground truth"
    result = run_estimator(log, estimator, est_progress)
    errors = evaluate_flight(result, log.ground_truth, mission_world(mission.world)[0])
    return MissionOutcome(log=log, result=result, errors=errors, sim_seconds=sim_seconds)
