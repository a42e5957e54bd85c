"""The jobs the batch layer can run by name: command → job function and its settings class.

A job is the programmatic form of a command (:mod:`posekit.apps`, or a batch job here): its
function takes ``settings`` (an instance of the settings class, what ``config.yml`` holds),
``output`` (the results root), the command's inputs as keyword arguments, and returns a summary
whose ``results`` is the run's folder.  ``posekit sweep`` runs trials through this table, never
through the command-line parser.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from posekit.batch.executor import resolve_function
from posekit.config import commented_config
from posekit.errors import ConfigError

__all__ = ["JOBS", "JobSpec", "default_settings_text", "job_spec"]


@dataclass(frozen=True, kw_only=True)
class JobSpec:
    """One command's job, named by import path (resolved when first used)."""

    command: str
    function: str  # "package.module:function"
    settings: str  # "package.module:SettingsClass"

    def resolve(self) -> tuple[Callable[..., Any], type]:
        """The job function and the settings class."""
        settings = resolve_function(self.settings)
        if not isinstance(settings, type):
            raise ConfigError(f"{self.settings}: not a settings class")
        return resolve_function(self.function), settings

    def inputs(self) -> dict[str, inspect.Parameter]:
        """The job's input keywords: its parameters but the settings, the results root and how it
        runs (progress, executor, retries, resume, Ctrl-C handling)."""
        fn = resolve_function(self.function)
        return {n: p for n, p in inspect.signature(fn).parameters.items()
                if n not in NOT_INPUTS and p.kind is not p.VAR_KEYWORD}

    def check_call(self, inputs: dict[str, Any], where: str) -> None:
        """ConfigError unless the job can be called with ``inputs`` (a required one missing)."""
        fn = resolve_function(self.function)
        try:
            inspect.signature(fn).bind(settings=None, output=".", **inputs)
        except TypeError as exc:
            raise ConfigError(f"{where}: the {self.command} job cannot run with inputs {sorted(inputs)}: {exc}; "
                              f"it takes {sorted(self.inputs())}") from exc


#: Parameters of a job that say how it runs, not what it works on.
NOT_INPUTS = frozenset({"settings", "output", "bars", "executor", "workers", "retries", "resume", "on_update", "stop",
                        "graceful"})

JOBS: dict[str, JobSpec] = {spec.command: spec for spec in (
    JobSpec(command="slam", function="posekit.apps.slam:run_slam", settings="posekit.slam:SlamConfig"),
    JobSpec(command="eval-slam", function="posekit.batch.eval_slam:run_eval_slam", settings="posekit.slam:SlamConfig"),
    JobSpec(command="odometry", function="posekit.apps.odometry:run_odometry",
            settings="posekit.odometry:OdometryConfig"),
    JobSpec(command="optimize", function="posekit.apps.optimize:run_optimize",
            settings="posekit.apps.optimize:OptimizeSettings"),
    JobSpec(command="fly", function="posekit.apps.fly:run_fly", settings="posekit.uav.pipeline:EstimatorConfig"),
    JobSpec(command="demo", function="posekit.apps.demo:run_demo", settings="posekit.uav.pipeline:EstimatorConfig"),
    JobSpec(command="places", function="posekit.apps.places:run_places", settings="posekit.apps.places:PlacesSettings"),
    JobSpec(command="calibrate", function="posekit.apps.calibrate:run_calibrate",
            settings="posekit.apps.calibrate:CalibrateSettings"),
    JobSpec(command="signs", function="posekit.apps.signs:run_signs", settings="posekit.apps.signs:SignsSettings"),
    JobSpec(command="objpose", function="posekit.apps.objpose:run_objpose",
            settings="posekit.apps.objpose:ObjposeSettings"),
    JobSpec(command="obstacles", function="posekit.apps.obstacles:run_obstacles",
            settings="posekit.apps.obstacles:ObstaclesSettings"),
    JobSpec(command="recognize", function="posekit.apps.recognize:run_recognize",
            settings="posekit.recognition.pipeline_config:RecognitionConfig"),
    JobSpec(command="eval-recognition", function="posekit.batch.eval_recognition:run_eval_recognition",
            settings="posekit.recognition.pipeline_config:RecognitionConfig"),
    JobSpec(command="lidar-odometry", function="posekit.apps.lidar_odometry:run_lidar_odometry",
            settings="posekit.apps.lidar_odometry:LidarOdometrySettings"),
    JobSpec(command="lidar-map", function="posekit.apps.lidar_map:run_lidar_map",
            settings="posekit.apps.lidar_map:LidarMapSettings"),
    JobSpec(command="traj", function="posekit.apps.traj:run_traj", settings="posekit.apps.traj:TrajSettings"),
)}


def job_spec(command: str) -> JobSpec:
    """The job of ``command``; ConfigError lists the commands that have one."""
    if command not in JOBS:
        raise ConfigError(f"command {command!r} has no job to sweep; jobs: {sorted(JOBS)}")
    return JOBS[command]


def default_settings_text(command: str) -> str:
    """The default settings of ``command`` as commented YAML (``posekit config COMMAND``): a valid
    ``--config`` of that command, each setting under the first sentence of its documentation."""
    _, settings = job_spec(command).resolve()
    return f"# posekit {command}: default settings (posekit config {command})\n" + commented_config(settings())
