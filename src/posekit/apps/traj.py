"""The ``posekit traj`` job: APE or RPE of one or more estimates against a reference, as evo does.

Reads the reference and every estimate (any trajectory posekit reads:
:func:`posekit.apps.trajectory_files.read_trajectory`), pairs each estimate's poses with the
reference's by time stamp (nearest within ``max_diff`` seconds, greedily, each pose used once:
evo's ``--t_max_diff``, with ``t_offset`` added to the estimate's stamps), aligns it
(``none``/``origin``/``se2``/``se3``/``sim3``) and takes APE or RPE under a pose relation
(:mod:`posekit.eval.trajectory_compare`, equal to evo's numbers).  The run folder holds
``config.yml``, ``metrics.json`` (the statistics of every estimate, with units), one
``errors_<name>.csv`` per estimate (time and error of every pose or pair), ``trajectories.png``
(every aligned estimate over the reference), ``errors.png`` (errors over time) and ``report.md``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from posekit.apps.run_folder import ProgressFactory, finish_run, no_progress, recorded_run
from posekit.apps.traj_report import estimate_names, write_traj_results
from posekit.apps.trajectory_files import read_trajectory
from posekit.errors import ConfigError, DataError
from posekit.eval.trajectory_compare import (
    ALIGN_METHODS,
    DELTA_UNIT_NAMES,
    POSE_RELATIONS,
    PoseErrors,
    ape,
    rpe,
)
from posekit.types.trajectory import Trajectory

__all__ = ["TrajSettings", "TrajSummary", "run_traj"]


@dataclass(frozen=True, kw_only=True)
class TrajSettings:
    """How ``posekit traj`` compares trajectories (the names of evo's options in brackets).

    Attributes
    ----------
    metric
        ``ape`` (``evo_ape``) or ``rpe`` (``evo_rpe``).
    pose_relation
        ``trans_part`` (m), ``rot_part`` (unit-less), ``angle_deg``, ``angle_rad``, ``full``
        (unit-less) (``-r``).
    align
        ``none`` (evo's default), ``origin`` (``--align_origin``), ``se2``, ``se3`` (``-a``),
        ``sim3`` (``-as``).
    n_align
        Fit the alignment on the first ``n_align`` matched poses; 0: all (``--n_to_align``).
    delta, delta_unit
        RPE pair spacing: frames ``f``, metres ``m`` or seconds ``s`` (``-d``, ``-u``).
    all_pairs
        RPE: a pair from every pose, not consecutive segments (``--all_pairs``).
    pairs_from
        RPE: ``estimate`` (evo's default) or ``reference`` measures ``delta``
        (``--pairs_from_reference``).
    max_diff
        Largest time difference (s) of a matched pose pair (``--t_max_diff``).
    t_offset
        Seconds added to the estimates' stamps before matching (``--t_offset``).
    """

    metric: str = "ape"
    pose_relation: str = "trans_part"
    align: str = "none"
    n_align: int = 0
    delta: float = 1.0
    delta_unit: str = "f"
    all_pairs: bool = False
    pairs_from: str = "estimate"
    max_diff: float = 0.01
    t_offset: float = 0.0

    def check(self) -> None:
        """Raise :class:`ConfigError` naming the first setting out of its range."""
        choices = {"metric": ("ape", "rpe"), "pose_relation": POSE_RELATIONS, "align": ALIGN_METHODS,
                   "delta_unit": tuple(DELTA_UNIT_NAMES), "pairs_from": ("estimate", "reference")}
        for key, allowed in choices.items():
            if getattr(self, key) not in allowed:
                raise ConfigError(f"{key}: expected one of {list(allowed)}, got {getattr(self, key)!r}")
        if self.n_align < 0:
            raise ConfigError(f"n_align: expected >= 0 (0: all poses), got {self.n_align}")
        if self.max_diff < 0:
            raise ConfigError(f"max_diff: expected >= 0 s, got {self.max_diff}")
        if not self.delta > 0:
            raise ConfigError(f"delta: expected > 0, got {self.delta}")


@dataclass(frozen=True, kw_only=True)
class TrajSummary:
    """What a run measured; ``metrics`` is what ``metrics.json`` holds.

    Attributes
    ----------
    results
        The run folder.
    unit
        The unit of every error (``m``, ``deg``, ``rad`` or ``""``).
    stats
        ``{estimate name: {"rmse": ..., "mean": ..., ..., "n": ...}}`` in :attr:`unit`.
    errors
        ``{estimate name: PoseErrors}``, the per-pose errors.
    """

    results: Path
    unit: str
    stats: dict[str, dict[str, float | int]]
    errors: dict[str, PoseErrors]
    metrics: dict[str, Any]


def compare(settings: TrajSettings, reference: Trajectory, estimate: Trajectory) -> PoseErrors:
    """Associate ``estimate`` with ``reference`` by time and take the metric of ``settings``.

    Raises
    ------
    DataError
        No pose pair lies within ``max_diff``, or the metric finds nothing to compare.
    """
    ref, est = reference.associate(estimate, max_difference=settings.max_diff, offset=settings.t_offset)
    n_align = settings.n_align or None
    if settings.metric == "ape":
        return ape(ref, est, pose_relation=settings.pose_relation, align=settings.align, n_align=n_align)
    return rpe(ref, est, pose_relation=settings.pose_relation, delta=settings.delta,
               delta_unit=settings.delta_unit, all_pairs=settings.all_pairs, pairs_from=settings.pairs_from,
               align=settings.align, n_align=n_align)


def run_traj(settings: TrajSettings | None = None, *, truth: str | os.PathLike[str],
             estimates: list[str | os.PathLike[str]] | tuple[str | os.PathLike[str], ...], fmt: str | None = None,
             output: str | os.PathLike[str] = Path("results"), bars: ProgressFactory = no_progress,
             plot: bool = True) -> TrajSummary:
    """APE/RPE of every file in ``estimates`` against ``truth``; writes ``output/traj/<time>/``.

    Parameters
    ----------
    settings
        The comparison (default :class:`TrajSettings`: APE, translation, no alignment).
    truth, estimates
        The reference trajectory and one or more estimates (any format posekit reads as a
        trajectory or a pose graph).
    fmt
        A format name for every input, to skip detection.
    output, bars, plot
        The results root, the progress factory, and whether to draw the figures.
    """
    settings = settings or TrajSettings()
    settings.check()
    if not estimates:
        raise DataError("give at least one estimate to compare with the reference")
    paths = [Path(p) for p in estimates]
    _, reference = read_trajectory(truth, fmt=fmt)
    read = [read_trajectory(p, fmt=fmt)[1] for p in paths]
    names = estimate_names(paths)
    with recorded_run(output, "traj", settings) as results:
        errors: dict[str, PoseErrors] = {}
        with bars(f"{settings.metric} of {len(paths)} estimate(s)") as bar:
            for k, (name, path, estimate) in enumerate(zip(names, paths, read)):
                try:
                    errors[name] = compare(settings, reference, estimate)
                except DataError as exc:
                    raise DataError(f"{path} against {truth}: {exc}") from None
                bar.update(k + 1, len(paths))
        metrics = write_traj_results(results, settings, truth=Path(truth), reference=reference,
                                     paths=dict(zip(names, paths)), estimates=dict(zip(names, read)),
                                     errors=errors, plot=plot)
        finish_run(results, metrics)
    unit = next(iter(errors.values())).unit
    return TrajSummary(results=results.path, unit=unit, stats={n: e.stats.as_dict() for n, e in errors.items()},
                       errors=errors, metrics=metrics)
