"""Descriptors of one object cloud (a training view or a scene cluster), computed the same
way in training and recognition so they are comparable."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from posekit.errors import DataError
from posekit.recognition.crh import crh, rotation_to_z
from posekit.recognition.cvfh import cvfh
from posekit.recognition.esf import ESF_SIZE, esf
from posekit.recognition.vfh import VFH_SIZE, vfh

__all__ = ["ObjectDescription", "axis_rotation", "describe"]


@dataclass(frozen=True)
class ObjectDescription:
    """Descriptors of a cloud in its sensor frame: ``vfh`` (308), ``esf`` (640), the CRH for
    both roll axes (90 each), the centroid (3,) and mean normal (3,)."""

    vfh: np.ndarray
    esf: np.ndarray
    crh_view_ray: np.ndarray
    crh_mean_normal: np.ndarray
    centroid: np.ndarray
    mean_normal: np.ndarray
    cvfh: np.ndarray


def axis_rotation(centroid: np.ndarray, mean_normal: np.ndarray, kind: str) -> np.ndarray:
    """The rotation that takes the roll axis onto +z (``view_ray``: the ray to the centroid;
    ``mean_normal``: the negated mean normal, which also points away from the sensor)."""
    if kind == "view_ray":
        return rotation_to_z(centroid)
    if kind == "mean_normal":
        return rotation_to_z(-mean_normal)
    raise DataError(f"unknown roll axis {kind!r}")


def describe(points: np.ndarray, normals: np.ndarray, *, esf_samples: int = 20000,
             rng: np.random.Generator | None = None, which: tuple[str, ...] = ("vfh", "esf"),
             curvature: np.ndarray | None = None, cvfh_tolerance: float = 0.015,
             ) -> ObjectDescription:
    """Descriptors of ``(N, 3)`` points with normals oriented to the sensor at the origin
    (``which`` among vfh, esf, cvfh; cvfh needs ``curvature``)."""
    ok = np.isfinite(normals).all(axis=1)
    if ok.sum() < 3:
        raise DataError(f"object cloud has {int(ok.sum())} points with normals, need at least 3")
    c = points.mean(axis=0)
    mn = normals[ok].mean(axis=0)
    if np.linalg.norm(mn) == 0:
        raise DataError("object cloud normals cancel out")
    mn = mn / np.linalg.norm(mn)
    d_vfh = vfh(points, normals) if "vfh" in which else np.zeros(VFH_SIZE)
    d_esf = esf(points, n_samples=esf_samples, rng=rng) if "esf" in which else np.zeros(ESF_SIZE)
    if "cvfh" in which:
        if curvature is None:
            raise DataError("cvfh needs the curvature of every point")
        d_cvfh = cvfh(points, normals, curvature, tolerance=cvfh_tolerance)
    else:
        d_cvfh = np.zeros((0, VFH_SIZE))
    return ObjectDescription(d_vfh, d_esf, crh(normals, axis_rotation(c, mn, "view_ray")),
                             crh(normals, axis_rotation(c, mn, "mean_normal")), c, mn, d_cvfh)
