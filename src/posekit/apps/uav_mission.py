"""The built-in multi-floor missions: simulate a flight, estimate it, score it.

What ``posekit demo`` and ``posekit simulate-uav`` share (and ``bench/uav.py``): a
:class:`MissionSettings` names the built-in world (and its mission), the simulation seed, a
fault scenario of :data:`FAULT_PRESETS` and where to cut the flight short;
:func:`simulate_mission` turns it into a sensor log, :func:`run_mission` also runs the estimator
on that log and scores it against the simulated ground truth.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Literal

from posekit.errors import ConfigError
from posekit.sim.flight import FlightPath, mission_by_name, plan_flight
from posekit.sim.uav_sensors import Faults, SensorConfig, simulate_sensors
from posekit.sim.world import WORLD_NAMES, world_by_name
from posekit.types.uav_log import UavLog
from posekit.uav.evaluate import FlightErrors, evaluate_flight
from posekit.uav.pipeline import EstimatorConfig, EstimatorResult, run_estimator
from posekit.util.progress import Progress

__all__ = ["FAULT_PRESETS", "FaultName", "MissionOutcome", "MissionSettings", "WorldName", "check_mission",
           "run_mission", "simulate_mission"]

#: The built-in worlds (:data:`posekit.sim.world.WORLD_NAMES`), each with its mission.
WorldName = Literal["office", "warehouse"]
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
    """

    world: WorldName = "office"
    seed: int = 0
    fault: FaultName = "none"
    duration: float | None = None


@dataclass(frozen=True, kw_only=True)
class MissionOutcome:
    """A simulated, estimated and scored flight, and the seconds the simulation took."""

    log: UavLog
    result: EstimatorResult
    errors: FlightErrors
    sim_seconds: float


def check_mission(mission: MissionSettings) -> None:
    """Raise :class:`~posekit.errors.ConfigError` unless the world and the fault are known."""
    if mission.fault not in FAULT_PRESETS:
        raise ConfigError(f"unknown fault '{mission.fault}'; known: {', '.join(FAULT_PRESETS)}")
    if mission.world not in WORLD_NAMES:
        raise ConfigError(f"unknown world '{mission.world}'; built-in worlds: {', '.join(WORLD_NAMES)}")


def _truncate(flight: FlightPath, duration: float | None) -> FlightPath:
    """``flight`` up to the last knot at or before ``duration`` (at least its first two knots)."""
    if duration is None or duration >= flight.duration:
        return flight
    keep = flight.knot_t <= duration
    keep[: 2] = True
    return FlightPath(flight.knot_t[keep], flight.knot_p[keep], flight.knot_v[keep])


def simulate_mission(mission: MissionSettings, progress: Progress | None = None) -> tuple[UavLog, float]:
    """The simulated sensor log of ``mission`` and the seconds the simulation took.

    Raises
    ------
    ConfigError
        An unknown world or fault.
    """
    check_mission(mission)
    world = world_by_name(mission.world)
    flight = _truncate(plan_flight(mission_by_name(mission.world)), mission.duration)
    t0 = time.perf_counter()
    log = simulate_sensors(world, flight, config=SensorConfig(faults=FAULT_PRESETS[mission.fault]),
                           seed=mission.seed, progress=progress)
    log.meta["fault"] = mission.fault
    return log, time.perf_counter() - t0


def run_mission(mission: MissionSettings, estimator: EstimatorConfig | None = None,
                sim_progress: Progress | None = None, est_progress: Progress | None = None) -> MissionOutcome:
    """Simulate ``mission``, run the estimator (settings ``estimator``) on the log and score it."""
    log, sim_seconds = simulate_mission(mission, sim_progress)
    assert log.ground_truth is not None, "a simulated log holds its ground truth"
    result = run_estimator(log, estimator, est_progress)
    errors = evaluate_flight(result, log.ground_truth, world_by_name(mission.world))
    return MissionOutcome(log=log, result=result, errors=errors, sim_seconds=sim_seconds)
