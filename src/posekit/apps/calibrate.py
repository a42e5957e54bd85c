"""The job of ``posekit calibrate``: chessboard calibration of one camera into a results folder.

The folder holds ``camera.yml`` (OpenCV calibration layout, per-view board poses and errors),
``metrics.json`` (camera matrix, distortion, per-view RMS, rejected images), ``config.yml`` and
``status.json``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from posekit.apps.run_folder import ProgressFactory, finish_run, no_progress, recorded_run
from posekit.io.image_files import read_image
from posekit.io.opencv_calibration import CameraCalibration, write_camera_calibration
from posekit.types.camera import CameraIntrinsics
from posekit.vision.calibration import CalibrationResult, calibrate_chessboard

__all__ = ["CalibrateSettings", "CalibrateSummary", "run_calibrate"]


@dataclass(frozen=True, kw_only=True)
class CalibrateSettings:
    """What ``config.yml`` of a calibration holds.

    Attributes
    ----------
    board : ``(columns, rows)`` of the chessboard's inner corners.
    square_m : side of one square in metres (the unit of the board poses).
    fix_aspect_ratio : keep ``fx = fy`` (OpenCV ``CALIB_FIX_ASPECT_RATIO``).
    zero_tangential, fix_k3 : a reduced distortion model (``p1 = p2 = 0``; ``k3 = 0``).
    min_view_change_px : views whose board corners lie within this RMS distance (px) of an
        earlier view's are copies and left out (five copies of one image do not calibrate).
    """

    board: tuple[int, int] = (9, 6)
    square_m: float = 0.025
    fix_aspect_ratio: bool = False
    zero_tangential: bool = False
    fix_k3: bool = False
    min_view_change_px: float = 2.0


@dataclass(frozen=True, kw_only=True)
class CalibrateSummary:
    """What a calibration found: the camera and how well it explains each view.

    Attributes
    ----------
    K : (3, 3) camera matrix.  distortion : (5,) ``k1 k2 p1 p2 k3``.
    rms_px : RMS reprojection error over all used views (px).
    views : names of the images that showed the board, in input order.
    per_view_rms_px : (len(views),) RMS error of each of them (px).
    rejected : ``(image name, why)`` of each image that was not used.
    camera_file : the written ``camera.yml``.  results : the run folder.
    """

    K: np.ndarray
    distortion: np.ndarray
    rms_px: float
    views: tuple[str, ...]
    per_view_rms_px: np.ndarray
    rejected: tuple[tuple[str, str], ...]
    camera_file: Path
    results: Path

    @property
    def worst_view(self) -> tuple[str, float]:
        """Name and RMS error (px) of the view the calibration explains worst."""
        worst = int(np.argmax(self.per_view_rms_px))
        return self.views[worst], float(self.per_view_rms_px[worst])


@dataclass(frozen=True, kw_only=True)
class _Calibration:
    """A calibration result with the image names it refers to."""

    result: CalibrationResult
    names: tuple[str, ...]
    rejected: tuple[tuple[str, str], ...]


def _metrics(cal: _Calibration, settings: CalibrateSettings) -> dict:
    res = cal.result
    return {
        "K": res.K, "distortion_k1_k2_p1_p2_k3": res.dist, "rms_reprojection_px": res.rms_px,
        "per_view_rms_px": dict(zip(cal.names, res.per_view_rms_px.tolist())),
        "rejected": dict(cal.rejected),
        "board": list(settings.board), "square_m": settings.square_m,
    }


def _camera_calibration(res: CalibrationResult) -> CameraCalibration:
    intrinsics = CameraIntrinsics.from_matrix(res.K, distortion=res.dist, width=res.image_size[0],
                                              height=res.image_size[1])
    return CameraCalibration(intrinsics=intrinsics, T_camera_board=res.T_camera_board,
                             per_view_errors=res.per_view_rms_px, reprojection_error=res.rms_px)


def run_calibrate(images: Sequence[str | os.PathLike[str]], *, settings: CalibrateSettings | None = None,
                  output: str | os.PathLike[str] = Path("results"),
                  bars: ProgressFactory = no_progress) -> CalibrateSummary:
    """Calibrate one camera from chessboard ``images`` and write ``output/calibrate/<time>/``.

    Parameters
    ----------
    images
        Image files of one camera, all the same size.
    settings
        Board geometry and the distortion model (defaults: :class:`CalibrateSettings`).
    output
        The results root.
    bars
        Progress factory (the CLI's bars; nothing drawn by default).

    Raises
    ------
    FormatError
        An image cannot be read.
    DataError
        The images differ in size or fewer than 3 of them show the board.
    """
    settings = settings or CalibrateSettings()
    paths = [Path(p) for p in images]
    with recorded_run(output, "calibrate", settings) as results:
        gray = [read_image(p, gray=True) for p in paths]
        with bars("finding corners") as bar:
            res = calibrate_chessboard(gray, settings.board, settings.square_m,
                                       fix_aspect_ratio=settings.fix_aspect_ratio,
                                       zero_tangential=settings.zero_tangential, fix_k3=settings.fix_k3,
                                       min_view_change_px=settings.min_view_change_px, progress=bar)
        cal = _Calibration(result=res, names=tuple(paths[i].name for i in res.used),
                           rejected=tuple((paths[i].name, why) for i, why in res.rejected.items()))
        camera_file = results.file("camera.yml")
        write_camera_calibration(camera_file, _camera_calibration(res))
        finish_run(results, _metrics(cal, settings))
    return CalibrateSummary(K=res.K, distortion=res.dist, rms_px=float(res.rms_px), views=cal.names,
                            per_view_rms_px=res.per_view_rms_px, rejected=cal.rejected,
                            camera_file=camera_file, results=results.path)
