"""The job of ``posekit view RESULTS_DIR`` and of ``--rerun`` / ``--rerun-save`` on every command
that produces geometry: a results folder as a rerun recording.

The folder is converted by :func:`posekit.apps.rerun_log.log_results_folder` (trajectories, maps,
pose graphs, clouds, scans, detections, metrics; entity paths ``world/...``) and sent to one or
more sinks: a ``.rrd`` file (``save``; open it with ``rerun FILE.rrd``), a viewer spawned on this
machine (``spawn``), or a running viewer at a gRPC address (``connect``, e.g.
``rerun+http://127.0.0.1:9876/relay``; the environment variable ``POSEKIT_RERUN_URL`` gives one
too).  rerun (the ``viz`` extra) is imported only here, when asked for.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from posekit.apps.rerun_entities import import_rerun
from posekit.apps.rerun_log import log_results_folder
from posekit.errors import DataError, OutputError, PosekitError, UsageError

__all__ = ["RERUN_URL_VARIABLE", "ViewSettings", "ViewSummary", "run_view"]

#: The environment variable naming a running viewer to stream to (``--rerun`` connects instead of spawning).
RERUN_URL_VARIABLE = "POSEKIT_RERUN_URL"


@dataclass(frozen=True, kw_only=True)
class ViewSettings:
    """What the viewer shows of a results folder.

    Attributes
    ----------
    scans
        Read the laser log named in ``metrics.json`` again and show its scans at the estimated poses
        (``world/scan``; slam and odometry runs), or the 3D scans of the ``input`` of a lidar-odometry run.
    max_scan_points
        At most this many scan points in all (every k-th scan kept above it).
    max_points_per_scan
        At most this many points of one 3D LiDAR scan (every k-th point kept above it).
    max_cloud_points
        At most this many points per cloud (every k-th point kept above it).
    scan_match_tolerance_s
        A scan belongs to the pose whose stamp is within this many seconds of its own.
    application_id
        The rerun application id of the recording.
    """

    scans: bool = True
    max_scan_points: int = 3_000_000
    max_points_per_scan: int = 20_000
    max_cloud_points: int = 1_000_000
    scan_match_tolerance_s: float = 1e-4
    application_id: str = "posekit"

    def __post_init__(self) -> None:
        for name in ("max_scan_points", "max_points_per_scan", "max_cloud_points"):
            if getattr(self, name) < 1:
                raise DataError(f"ViewSettings.{name} must be >= 1, got {getattr(self, name)}")
        if not self.scan_match_tolerance_s >= 0:
            raise DataError(f"ViewSettings.scan_match_tolerance_s must be >= 0, got {self.scan_match_tolerance_s}")


@dataclass(frozen=True, kw_only=True)
class ViewSummary:
    """What :func:`run_view` logged.

    Attributes
    ----------
    folder
        The results folder shown.
    rows
        Entity path → rows logged (poses, points, edges, scans, detections).
    saved
        The ``.rrd`` written, or None.
    sinks
        The sinks, in words (``file …``, ``spawned viewer``, ``viewer at …``).
    seconds
        Wall time of the conversion (s).
    """

    folder: Path
    rows: dict[str, int] = field(default_factory=dict)
    saved: Path | None = None
    sinks: tuple[str, ...] = ()
    seconds: float = 0.0


def _sinks(rr: Any, rec: Any, *, save: Path | None, spawn: bool, connect: str | None) -> tuple[str, ...]:
    """Attach the sinks to ``rec``; returns them in words."""
    sinks: list[Any] = []
    words: list[str] = []
    if save is not None:
        save.parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(save)))
        words.append(f"file {save}")
    if connect:
        sinks.append(rr.GrpcSink(connect))
        words.append(f"viewer at {connect}")
    elif spawn:
        rec.spawn(connect=False)  # the viewer process; the gRPC sink below connects to it
        sinks.append(rr.GrpcSink())
        words.append("spawned viewer")
    if not sinks:
        raise UsageError("posekit view: nothing to send the recording to: give --rerun-save FILE, --rerun or "
                         f"--rerun-connect URL (or set {RERUN_URL_VARIABLE})")
    rec.set_sinks(*sinks)
    return tuple(words)


def run_view(folder: str | os.PathLike[str], *, save: str | os.PathLike[str] | None = None, spawn: bool = False,
             connect: str | None = None, settings: ViewSettings | None = None) -> ViewSummary:
    """Convert a results folder into a rerun recording and send it to the sinks asked for.

    Parameters
    ----------
    folder
        A run folder (``results/slam/latest``, ``results/recognize/<time>``), or a command's folder
        (``results/slam``: its ``latest`` run).
    save
        Write the recording to this ``.rrd`` file.
    spawn
        Start a rerun viewer on this machine and stream to it (ignored when ``connect`` is given).
    connect
        The gRPC URL of a running viewer (default: ``$POSEKIT_RERUN_URL`` when ``spawn`` is asked).
    settings
        What to show (:class:`ViewSettings`).

    Raises
    ------
    DataError
        ``folder`` is not a results folder.
    DependencyError
        rerun is not installed (``pip install 'posekit[viz]'``).
    """
    settings = settings or ViewSettings()
    rr = import_rerun()
    path = Path(folder)
    if not path.is_dir():
        raise DataError(f"{path}: not a folder (expected a results folder such as results/slam/latest)")
    if (path / "latest").is_dir() and not (path / "status.json").is_file():  # results/slam: its latest run
        path = path / "latest"
    if not any((path / name).is_file() for name in ("status.json", "metrics.json", "config.yml")):
        raise DataError(f"{path}: not a posekit results folder (no status.json, metrics.json or config.yml)")
    if connect is None and spawn:
        connect = os.environ.get(RERUN_URL_VARIABLE) or None
    start = time.perf_counter()
    resolved = path.resolve()
    rec = rr.RecordingStream(settings.application_id, recording_id=f"{resolved.parent.name}/{resolved.name}")
    saved = Path(save) if save is not None else None
    sinks: tuple[str, ...] = ("rerun",)
    try:
        sinks = _sinks(rr, rec, save=saved, spawn=spawn, connect=connect)
        rec.send_recording_name(f"{resolved.parent.name} {resolved.name}")
        rows = log_results_folder(rec, path, settings)
        rec.flush()
        rec.disconnect()
    except RuntimeError as exc:  # rerun's sinks: a viewer that cannot be reached, a file that cannot be written
        raise OutputError(f"rerun could not send the recording of {path} to {', '.join(sinks)}: {exc} (without a "
                          "display, write a file with --rerun-save FILE.rrd and open it elsewhere: rerun FILE.rrd)"
                          ) from exc
    except PosekitError:  # a malformed file of the folder: close what was written so far, then say which
        rec.disconnect()
        raise
    if not rows:
        raise DataError(f"{path}: no file posekit can show (trajectories, maps, graphs, clouds, detections)")
    return ViewSummary(folder=path, rows=rows, saved=saved, sinks=sinks, seconds=time.perf_counter() - start)
