"""The job of ``posekit signs``: template signs found and ranged in rectified stereo pairs.

Each template's SIFT features are matched into the left and right image under the disparity,
orientation and scale constraints, the sign is ranged by ``Z = f b / d`` with its first-order
covariance and, with the body poses of the pairs, placed in the world, where repeated sightings
are fused (Covariance Intersection, or Covariance Union when they disagree).  The results folder
holds ``signs.json``, one annotated ``signs_<k>.png`` per pair, ``metrics.json``, ``config.yml``
and ``status.json``.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from posekit.apps.camera_poses import PoseFrame, read_camera_poses
from posekit.apps.run_folder import ProgressFactory, finish_run, no_progress, recorded_run
from posekit.errors import DataError
from posekit.io.image_files import read_image
from posekit.io.opencv_calibration import read_camera_calibration, read_stereo_calibration
from posekit.io.opencv_yaml import read_opencv_storage
from posekit.util.atomic import atomic_write_bytes
from posekit.vision.annotate import draw_signs, encode_png
from posekit.vision.features import Features, detect_features
from posekit.vision.stereo_rectify import RectifiedStereo, StereoRig, rectify_stereo
from posekit.vision.stereo_signs import (
    SignConstraints,
    SignDetection,
    camera_to_world,
    detect_signs,
    ellipse_2d,
    fuse_sign_estimates,
)

__all__ = ["FusedSign", "SignSighting", "SignsSettings", "SignsSummary", "run_signs"]

#: The image files of a templates folder.
_TEMPLATE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")
#: The templates' features: :func:`detect_signs` matches SIFT descriptors.
_TEMPLATE_FEATURES = "sift"


@dataclass(frozen=True, kw_only=True)
class SignsSettings:
    """What ``config.yml`` of a signs run holds.

    Attributes
    ----------
    baseline_m : stereo baseline in metres; ``None``: ``|T|`` of the stereo calibration.
    pose_frame : what the poses file holds, ``body`` or ``camera`` poses.
    rectify : rectify the pairs first with the calibration's ``M1 D1 M2 D2 R T`` (positions
        stay in the original left camera frame).
    constraints : the stereo constraints and noise model of the detection.
    """

    baseline_m: float | None = None
    pose_frame: PoseFrame = "body"
    rectify: bool = False
    constraints: SignConstraints = field(default_factory=SignConstraints)


@dataclass(frozen=True, kw_only=True)
class SignSighting:
    """One sign found in one pair, at ``range_m`` along the left camera's optical axis."""

    name: str
    range_m: float


@dataclass(frozen=True, kw_only=True)
class FusedSign:
    """One sign placed in the world from ``sightings`` sightings fused by ``fusion`` (ci or cu)."""

    name: str
    position_world: np.ndarray
    fusion: str
    sightings: int


@dataclass(frozen=True, kw_only=True)
class SignsSummary:
    """What a signs run found: the sightings of each pair and the fused signs."""

    pairs: tuple[tuple[SignSighting, ...], ...]
    signs: tuple[FusedSign, ...]
    baseline_m: float
    focal_px: float
    signs_file: Path
    results: Path


@dataclass(frozen=True, kw_only=True)
class _StereoCamera:
    """The ranging geometry of the calibration, and the rig to rectify with (``None``: no rectification)."""

    f: float
    baseline: float
    c0: float
    r0: float
    rig: StereoRig | None


def _stereo_camera(path: str | os.PathLike[str], settings: SignsSettings) -> _StereoCamera:
    """Focal length, baseline and principal point of the left camera (and the rig for --rectify)."""
    stereo = read_stereo_calibration(path) if "M1" in read_opencv_storage(path) else None
    intr = stereo.left if stereo is not None else read_camera_calibration(path).intrinsics
    baseline = settings.baseline_m
    if baseline is None and stereo is not None and stereo.T_right_left is not None:
        baseline = float(np.linalg.norm(stereo.T_right_left[:3, 3]))
    if baseline is None:
        raise DataError(f"{path}: no R/T in the calibration; give the baseline (baseline_m, --baseline)")
    rig = None
    if settings.rectify:
        if stereo is None or stereo.T_right_left is None:
            raise DataError(f"{path}: rectify needs M1 D1 M2 D2 R T (a stereo calibration)")
        rig = StereoRig(stereo.left.K, np.asarray(stereo.left.distortion_coeffs, float), stereo.right.K,
                        np.asarray(stereo.right.distortion_coeffs, float), stereo.T_right_left, (0, 0))
    return _StereoCamera(f=intr.fx, baseline=baseline, c0=intr.cx, r0=intr.cy, rig=rig)


class _PairRanging:
    """Ranges the signs of each pair: as given, or rectified by the rectification of the first
    pair's image size (the ranging geometry then is the rectified camera's)."""

    def __init__(self, camera: _StereoCamera, templates: dict[str, Features], constraints: SignConstraints):
        self.f, self.baseline, self.c0, self.r0 = camera.f, camera.baseline, camera.c0, camera.r0
        self._rig = camera.rig
        self._rectified: RectifiedStereo | None = None
        self._templates = templates
        self._constraints = constraints

    def _rectify(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self._rig is None:
            return left, right
        if self._rectified is None:
            self._rectified = rectify_stereo(dataclasses.replace(self._rig, image_size=(left.shape[1], left.shape[0])))
            r = self._rectified
            self.f, self.baseline, self.c0, self.r0 = r.f, r.baseline, r.c0, r.r0
        return self._rectified.rectify(left, right)

    def _to_left_camera(self, found: list[SignDetection]) -> list[SignDetection]:
        """Detections back from the rectified to the original left camera frame."""
        if self._rectified is None:
            return found
        R1 = self._rectified.R1
        return [dataclasses.replace(d, position_camera=R1.T @ d.position_camera,
                                    covariance_camera=R1.T @ d.covariance_camera @ R1) for d in found]

    def __call__(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, list[SignDetection], dict]:
        """The left image the signs were found in, the signs (original left camera frame), the missed ones."""
        left, right = self._rectify(left, right)
        found, missed = detect_signs(left, right, self._templates, self.f, self.baseline, self.c0, self.r0,
                                     self._constraints)
        return left, self._to_left_camera(found), missed


def _read_templates(folder: str | os.PathLike[str]) -> dict[str, Features]:
    folder = Path(folder)
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in _TEMPLATE_SUFFIXES)
    if not files:
        raise DataError(f"{folder}: no template images (.png/.jpg) found")
    return {p.stem: detect_features(read_image(p, gray=True), _TEMPLATE_FEATURES) for p in files}


def _camera_poses(path: str | os.PathLike[str] | None, n_pairs: int, frame: PoseFrame) -> np.ndarray | None:
    if path is None:
        return None
    poses = read_camera_poses(path, frame)
    if len(poses) != n_pairs:
        raise DataError(f"{path}: {len(poses)} poses for {n_pairs} image pairs")
    return poses


def _pair_entry(left: Path, right: Path, found: list[SignDetection], missed: dict, T_world_camera: np.ndarray | None,
                sightings: dict[str, list]) -> dict:
    """The ``signs.json`` entry of one pair; world sightings are added to ``sightings``."""
    detections: list[dict] = []
    entry = {"left": str(left), "right": str(right), "missed": missed, "detections": detections}
    for det in found:
        d = {"name": det.name, "position_camera": det.position_camera, "covariance_camera": det.covariance_camera,
             "pairs": len(det.pixels_left), **det.extra}
        if T_world_camera is not None:
            x, P = camera_to_world(det.position_camera, det.covariance_camera, T_world_camera)
            d.update(position_world=x, covariance_world=P)
            sightings.setdefault(det.name, []).append((x, P))
        detections.append(d)
    return entry


def _fused(sightings: dict[str, list]) -> list[dict]:
    fused = []
    for name, items in sightings.items():
        x, P, how = fuse_sign_estimates(np.array([i[0] for i in items]), np.array([i[1] for i in items]))
        fused.append({"name": name, "position_world": x, "covariance_world": P, "fusion": how,
                      "sightings": len(items), "ellipse_xy": ellipse_2d(x, P)})
    return fused


def _summary(report: dict, signs_file: Path, results: Path) -> SignsSummary:
    pairs = tuple(tuple(SignSighting(name=d["name"], range_m=float(d["position_camera"][2]))
                        for d in entry["detections"]) for entry in report["pairs"])
    signs = tuple(FusedSign(name=s["name"], position_world=s["position_world"], fusion=s["fusion"],
                            sightings=s["sightings"]) for s in report["signs"])
    return SignsSummary(pairs=pairs, signs=signs, baseline_m=report["baseline_m"], focal_px=report["focal_px"],
                        signs_file=signs_file, results=results)


def _metrics(report: dict) -> dict:
    return {"pairs": len(report["pairs"]), "detections": sum(len(e["detections"]) for e in report["pairs"]),
            "signs": len(report["signs"]), "baseline_m": report["baseline_m"], "focal_px": report["focal_px"],
            "rectified": report["rectified"]}


def run_signs(images: Sequence[str | os.PathLike[str]], *, templates: str | os.PathLike[str],
              camera: str | os.PathLike[str], poses: str | os.PathLike[str] | None = None,
              settings: SignsSettings | None = None, output: str | os.PathLike[str] = Path("results"),
              bars: ProgressFactory = no_progress) -> SignsSummary:
    """Find, range and (with poses) place the template signs; write ``output/signs/<time>/``.

    Parameters
    ----------
    images
        ``LEFT RIGHT [LEFT RIGHT ...]`` image pairs.
    templates
        Folder of sign images (the sign's name is the file stem).
    camera
        Stereo calibration (``M1 D1 M2 D2 [R T]``) or one camera's calibration.
    poses
        TUM file, one pose per pair (``None``: the signs stay in the camera frame).
    settings, output, bars
        Baseline, pose frame, rectification and constraints (defaults: :class:`SignsSettings`);
        the results root; the progress factory.

    Raises
    ------
    DataError
        An odd number of images, no baseline, ``rectify`` without a stereo calibration, no
        templates, or a poses file with another number of poses than pairs.
    FormatError
        A file cannot be read.
    """
    settings = settings or SignsSettings()
    images = [Path(p) for p in images]
    with recorded_run(output, "signs", settings) as results:
        if len(images) % 2:
            raise DataError(f"IMAGES must be LEFT RIGHT pairs, got {len(images)} files")
        ranging = _PairRanging(_stereo_camera(camera, settings), _read_templates(templates), settings.constraints)
        n_pairs = len(images) // 2
        T_world_camera = _camera_poses(poses, n_pairs, settings.pose_frame)
        sightings: dict[str, list] = {}
        entries = []
        with bars("stereo pairs") as bar:
            for k in range(n_pairs):
                lp, rp = images[2 * k], images[2 * k + 1]
                left, found, missed = ranging(read_image(lp), read_image(rp))
                entries.append(_pair_entry(lp, rp, found, missed,
                                           None if T_world_camera is None else T_world_camera[k], sightings))
                atomic_write_bytes(results.file(f"signs_{k:03d}.png"), encode_png(draw_signs(left, found)))
                bar.update(k + 1, n_pairs)
        report = {"baseline_m": ranging.baseline, "focal_px": ranging.f, "rectified": bool(settings.rectify),
                  "pairs": entries, "signs": _fused(sightings)}
        signs_file = results.write_json("signs.json", report)
        finish_run(results, _metrics(report))
    return _summary(report, signs_file, results.path)
