"""Signs (patterns of interest) found and ranged in rectified stereo (design 002 §IV).

Detection: SIFT features of each template are matched (Lowe ratio) to the left and to the
right image; a template feature matched in both images forms a stereo pair only if it obeys

* the disparity constraint — same row within ``row_tolerance_px`` (rectified epipolar lines)
  and disparity ``x_L − x_R`` in ``[min_disparity, max_disparity]``;
* the orientation constraint — keypoint angles differ by at most ``max_angle_deg``;
* the scale constraint — keypoint sizes differ by at most the factor ``max_scale_ratio``.

Beyond the design, the template→left matches must also agree on one homography (RANSAC,
``homography_threshold_px``), which removes template features matched to look-alike texture
elsewhere in the image; set it to ``None`` to use the design's constraints only.

Range (eq. 12), with the reference image the left one, ``(c, r)`` column/row of the keypoint,
``(c0, r0)`` the principal point, ``b`` the baseline and ``f`` the focal length (pixels)::

    X = b (c − c0) / d,   Y = b (r − r0) / d,   Z = f b / d        (camera frame, OpenCV axes)

and its covariance (eq. 13) ``Σ = J diag(σ_c², σ_r², σ_d²) Jᵀ`` with J the Jacobian of (12)
with respect to ``(c, r, d)``.

Repeated estimates of one sign are fused by :func:`fuse_sign_estimates`: Covariance
Intersection when they are mutually consistent (chi-square gate), Covariance Union (the
minimum-volume ellipsoid containing every input) when one disagrees.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from posekit.errors import DataError
from posekit.fusion import covariance_intersection, covariance_union
from posekit.fusion.intersection import Method as CiMethod
from posekit.vision.features import Features, detect_features

__all__ = [
    "SignConstraints",
    "SignDetection",
    "camera_to_world",
    "detect_signs",
    "ellipse_2d",
    "fuse_sign_estimates",
    "stereo_feature_pairs",
    "stereo_range",
    "stereo_range_covariance",
]


@dataclass(frozen=True)
class SignConstraints:
    """Constraints and noise model of :func:`detect_signs` (defaults suit 640×480 pairs)."""

    ratio: float = 0.8
    row_tolerance_px: float = 2.0
    min_disparity: float = 1.0
    max_disparity: float = 400.0
    max_angle_deg: float = 15.0
    max_scale_ratio: float = 1.3
    min_pairs: int = 4
    homography_threshold_px: float | None = 4.0
    sigma_c: float = 0.5
    sigma_r: float = 0.5
    sigma_d: float = 0.7


@dataclass(frozen=True, kw_only=True)
class SignDetection:
    """One sign found in a stereo pair.

    Attributes
    ----------
    name : template name.
    position_camera : (3,) the sign's centre in the left camera frame, metres: the template
        centre mapped by the template→image homographies when both exist (``extra["centre"]``
        says which), otherwise the median column, row and disparity of the stereo pairs.
    covariance_camera : (3, 3) eq. 13 covariance, m².
    pixels_left, pixels_right : (P, 2) the stereo feature pairs that passed the constraints.
    points_camera : (P, 3) eq. 12 per pair.
    n_template_matches : template features matched in the left image before the constraints.
    """

    name: str
    position_camera: np.ndarray
    covariance_camera: np.ndarray
    pixels_left: np.ndarray
    pixels_right: np.ndarray
    points_camera: np.ndarray
    n_template_matches: int = 0
    extra: dict = field(default_factory=dict)


def stereo_range(c: np.ndarray, r: np.ndarray, d: np.ndarray, f: float, b: float, c0: float, r0: float) -> np.ndarray:
    """Eq. 12: (N, 3) points ``(X, Y, Z)`` in the left camera frame (metres) from column ``c``,
    row ``r`` and disparity ``d`` (pixels).  Non-positive disparities give NaN."""
    c, r, d = (np.asarray(v, dtype=np.float64) for v in (c, r, d))
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.stack([b * (c - c0) / d, b * (r - r0) / d, f * b / d], axis=-1)
    out[~(d > 0)] = np.nan
    return out


def stereo_range_covariance(
    c: np.ndarray, r: np.ndarray, d: np.ndarray, f: float, b: float, c0: float, r0: float,
    sigma_c: float, sigma_r: float, sigma_d: float, *, cov_cd: float = 0.0,
) -> np.ndarray:
    """Eq. 13: (N, 3, 3) first-order covariance of eq. 12.

    ``cov_cd`` is the covariance of column and disparity (0 in the design's model; ``σ_c²``
    when ``d = c_L − c_R`` is formed from independent left/right columns and ``c = c_L``).
    """
    c, r, d = (np.atleast_1d(np.asarray(v, dtype=np.float64)) for v in (c, r, d))
    J = np.zeros(c.shape + (3, 3))
    J[..., 0, 0] = b / d
    J[..., 0, 2] = -b * (c - c0) / d**2
    J[..., 1, 1] = b / d
    J[..., 1, 2] = -b * (r - r0) / d**2
    J[..., 2, 2] = -f * b / d**2
    S = np.diag([sigma_c**2, sigma_r**2, sigma_d**2])
    S[0, 2] = S[2, 0] = cov_cd
    return J @ S @ np.swapaxes(J, -1, -2)


def _ratio_matches(t: Features, img: Features, ratio: float) -> dict[int, int]:
    import cv2

    if len(t) == 0 or len(img) < 2:
        return {}
    bf = cv2.BFMatcher(cv2.NORM_L2)
    out = {}
    for pair in bf.knnMatch(t.descriptors, img.descriptors, k=2):
        if len(pair) == 2 and pair[0].distance < ratio * pair[1].distance:
            out[pair[0].queryIdx] = pair[0].trainIdx
    return out


def _apply_h(H: np.ndarray, p: np.ndarray) -> np.ndarray:
    q = H @ np.array([p[0], p[1], 1.0])
    return q[:2] / q[2]


def _homography_inliers(ft: Features, fi: Features, m: dict[int, int], threshold: float):
    """RANSAC homography template -> image on the matches ``m``; (H or None, inlier matches)."""
    import cv2

    if len(m) < 4:
        return None, m
    keys = np.array(sorted(m))
    src = ft.pixels[keys].astype(np.float32)
    dst = fi.pixels[[m[int(k)] for k in keys]].astype(np.float32)
    cv2.setRNGSeed(0)
    H, mask = cv2.findHomography(src, dst, cv2.RANSAC, threshold)
    if H is None or mask is None or int(mask.sum()) < 4:
        return None, m
    return H, {int(k): m[int(k)] for k in keys[mask.ravel().astype(bool)]}


def _constraint_mask(fl: Features, il: np.ndarray, fr: Features, ir: np.ndarray, cfg: SignConstraints) -> np.ndarray:
    pl, pr = fl.pixels[il], fr.pixels[ir]
    d = pl[:, 0] - pr[:, 0]
    dang = np.abs((fl.angle_deg[il] - fr.angle_deg[ir] + 180.0) % 360.0 - 180.0)
    sratio = np.maximum(fl.size[il], fr.size[ir]) / np.maximum(np.minimum(fl.size[il], fr.size[ir]), 1e-9)
    return (
        (np.abs(pl[:, 1] - pr[:, 1]) <= cfg.row_tolerance_px)
        & (d >= cfg.min_disparity) & (d <= cfg.max_disparity)
        & (dang <= cfg.max_angle_deg) & (sratio <= cfg.max_scale_ratio)
    )


def stereo_feature_pairs(features_left: Features, features_right: Features,
                         constraints: SignConstraints | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Left/right SIFT pairs (ratio test) that obey the disparity, orientation and scale constraints.

    Returns
    -------
    (P, 2) left pixels and (P, 2) right pixels.
    """
    cfg = constraints or SignConstraints()
    m = _ratio_matches(features_left, features_right, cfg.ratio)
    if not m:
        return np.zeros((0, 2)), np.zeros((0, 2))
    il = np.array(list(m.keys()))
    ir = np.array(list(m.values()))
    ok = _constraint_mask(features_left, il, features_right, ir, cfg)
    return features_left.pixels[il[ok]], features_right.pixels[ir[ok]]


def detect_signs(
    left: np.ndarray,
    right: np.ndarray,
    templates: Mapping[str, np.ndarray | Features],
    f: float,
    baseline: float,
    c0: float,
    r0: float,
    constraints: SignConstraints | None = None,
) -> tuple[list[SignDetection], dict[str, str]]:
    """Find and range each template in a rectified stereo pair.

    Parameters
    ----------
    left, right : rectified images of the same size.
    templates : name -> template image (or precomputed SIFT :class:`Features`).
    f : focal length (px).  baseline : metres (> 0).  c0, r0 : principal point (px).

    Returns
    -------
    detections : one :class:`SignDetection` per template found.
    missed : ``{name: reason}`` for the templates not found.

    Raises
    ------
    DataError
        Images of different sizes or a non-positive baseline.
    """
    cfg = constraints or SignConstraints()
    if left.shape[:2] != right.shape[:2]:
        raise DataError(f"left and right images differ in size: {left.shape[:2]} vs {right.shape[:2]}")
    if not baseline > 0:
        raise DataError(f"stereo baseline must be positive, got {baseline}")
    fl = detect_features(left, "sift")
    fr = detect_features(right, "sift")
    detections, missed = [], {}
    for name, tmpl in templates.items():
        ft = tmpl if isinstance(tmpl, Features) else detect_features(tmpl, "sift")
        ml = _ratio_matches(ft, fl, cfg.ratio)
        mr = _ratio_matches(ft, fr, cfg.ratio)
        H_left = H_right = None
        if cfg.homography_threshold_px is not None:
            H_left, ml = _homography_inliers(ft, fl, ml, cfg.homography_threshold_px)
            H_right, mr = _homography_inliers(ft, fr, mr, cfg.homography_threshold_px)
            if H_left is None:
                missed[name] = f"the template matches in the left image agree on no homography ({len(ml)} matches)"
                continue
        common = sorted(set(ml) & set(mr))
        if not common:
            missed[name] = f"no template feature matched in both images ({len(ml)} left, {len(mr)} right)"
            continue
        il = np.array([ml[k] for k in common])
        ir = np.array([mr[k] for k in common])
        pl, pr = fl.pixels[il], fr.pixels[ir]
        d = pl[:, 0] - pr[:, 0]
        ok = _constraint_mask(fl, il, fr, ir, cfg)
        if ok.sum() < cfg.min_pairs:
            missed[name] = (f"{int(ok.sum())} stereo pairs passed the disparity/orientation/scale constraints "
                            f"(of {len(common)}), need {cfg.min_pairs}")
            continue
        pl, pr, d = pl[ok], pr[ok], d[ok]
        method = "median"
        c, r, dm = np.median(pl[:, 0]), np.median(pl[:, 1]), np.median(d)
        if H_left is not None and H_right is not None:
            # the template's centre mapped into both images: the same physical point every time
            w, h = ft.image_size
            cl = _apply_h(H_left, np.array([w / 2, h / 2]))
            cr = _apply_h(H_right, np.array([w / 2, h / 2]))
            if abs(cl[1] - cr[1]) <= cfg.row_tolerance_px and cfg.min_disparity <= cl[0] - cr[0] <= cfg.max_disparity:
                c, r, dm, method = cl[0], cl[1], cl[0] - cr[0], "template centre"
        pos = stereo_range(c, r, dm, f, baseline, c0, r0)
        cov = stereo_range_covariance(c, r, dm, f, baseline, c0, r0, cfg.sigma_c, cfg.sigma_r, cfg.sigma_d)[0]
        pts = stereo_range(pl[:, 0], pl[:, 1], d, f, baseline, c0, r0)
        detections.append(SignDetection(
            name=name, position_camera=pos, covariance_camera=cov, pixels_left=pl, pixels_right=pr,
            points_camera=pts, n_template_matches=len(ml),
            extra={"centre_pixel": [float(c), float(r)], "disparity": float(dm), "centre": method}))
    return _exclusive(detections, missed)


def _exclusive(detections: list[SignDetection], missed: dict[str, str]) -> tuple[list[SignDetection], dict[str, str]]:
    """Keep one template per image region: a detection whose median pixel lies inside the
    feature bounding box of a detection with more stereo pairs is dropped."""
    kept: list[SignDetection] = []
    for det in sorted(detections, key=lambda d: -len(d.pixels_left)):
        centre = np.median(det.pixels_left, axis=0)
        rival = next((k for k in kept if np.all(centre >= k.pixels_left.min(axis=0)) and
                      np.all(centre <= k.pixels_left.max(axis=0))), None)
        if rival is None:
            kept.append(det)
        else:
            missed[det.name] = (f"its {len(det.pixels_left)} pairs lie on the detection of '{rival.name}' "
                                f"({len(rival.pixels_left)} pairs)")
    return kept, missed


def camera_to_world(position_camera: np.ndarray, covariance_camera: np.ndarray, T_world_camera: np.ndarray,
                    pose_covariance: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Map a camera-frame estimate into the world, adding pose noise to first order.

    ``pose_covariance`` is the (6, 6) right-perturbation covariance of ``T_world_camera``
    (translation first, camera frame).
    """
    R, t = T_world_camera[:3, :3], T_world_camera[:3, 3]
    p = np.asarray(position_camera, dtype=np.float64)
    x = R @ p + t
    P = R @ covariance_camera @ R.T
    if pose_covariance is not None:
        px = np.array([[0, -p[2], p[1]], [p[2], 0, -p[0]], [-p[1], p[0], 0]])
        J = np.hstack([R, -R @ px])
        P = P + J @ pose_covariance @ J.T
    return x, 0.5 * (P + P.T)


def fuse_sign_estimates(means: np.ndarray, covs: np.ndarray, *, gate_probability: float = 0.99,
                        ci_method: CiMethod = "det") -> tuple[np.ndarray, np.ndarray, str]:
    """Fuse K estimates of one sign: CI when consistent, CU when not.

    Consistency: every pair passes ``(a−b)ᵀ (P_a + P_b)⁻¹ (a−b) ≤ χ²_n(gate_probability)``.

    Returns
    -------
    x : (n,), P : (n, n), method : ``"single"``, ``"ci"`` or ``"cu"``.
    """
    from scipy.stats import chi2


    means = np.asarray(means, dtype=np.float64)
    covs = np.asarray(covs, dtype=np.float64)
    if means.ndim != 2 or covs.shape != means.shape + (means.shape[1],):
        raise DataError(f"means must be (K, n) and covs (K, n, n), got {means.shape} and {covs.shape}")
    K, n = means.shape
    if K == 0:
        raise DataError("no estimates to fuse")
    if K == 1:
        return means[0].copy(), covs[0].copy(), "single"
    gate = chi2.ppf(gate_probability, n)
    consistent = True
    for i in range(K):
        for j in range(i + 1, K):
            e = means[i] - means[j]
            if e @ np.linalg.solve(covs[i] + covs[j], e) > gate:
                consistent = False
    if consistent:
        x, P = means[0], covs[0]
        for i in range(1, K):
            x, P, _ = covariance_intersection(x, P, means[i], covs[i], method=ci_method)
        return x, P, "ci"
    x, P = covariance_union(means, covs)
    return x, P, "cu"


def ellipse_2d(mean: np.ndarray, cov: np.ndarray, *, n_sigma: float = 2.0) -> dict:
    """Map-plane (x, y) ellipse of a 3-D estimate: centre, semi-axes (m) and angle (rad)."""
    C = np.asarray(cov, dtype=np.float64)[:2, :2]
    w, V = np.linalg.eigh(C)
    w = np.maximum(w, 0.0)
    return {
        "centre": np.asarray(mean, dtype=np.float64)[:2].tolist(),
        "semi_axes": (n_sigma * np.sqrt(w[::-1])).tolist(),
        "angle": float(np.arctan2(V[1, 1], V[0, 1])),
        "n_sigma": n_sigma,
    }
