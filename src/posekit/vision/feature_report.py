"""Detector comparison in the style of the design's Tables 4.1/4.2 and Figure 4.9.

For each image and detector: the number of keypoints, the detection + description time and
the distribution of keypoint radii (``size / 2``, pixels); optionally the number of matches
between consecutive images after the filters.  Detectors missing from the OpenCV build are
listed with the reason instead of failing the report.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from posekit.errors import DependencyError
from posekit.util.progress import report
from posekit.vision.features import detect_features
from posekit.vision.matching import MatchConfig, match_features

__all__ = ["DetectorRow", "compare_detectors", "format_table", "radius_histogram_png"]


@dataclass(frozen=True)
class DetectorRow:
    """One (image, detector) cell of the comparison."""

    image: str
    detector: str
    n_features: int
    seconds: float
    radius_px: np.ndarray = field(repr=False)
    n_matches_to_next: int | None = None


def compare_detectors(
    images: Mapping[str, np.ndarray],
    detectors: Sequence[str] = ("brisk", "surf", "sift", "orb", "akaze"),
    *,
    max_features: int = 0,
    match_config: MatchConfig | None = None,
    progress=None,
) -> tuple[list[DetectorRow], dict[str, str]]:
    """Run every detector on every image (in the given order).

    Returns
    -------
    rows : one :class:`DetectorRow` per image and available detector.
    unavailable : ``{detector: reason}`` for detectors this OpenCV lacks.
    """

    rows: list[DetectorRow] = []
    unavailable: dict[str, str] = {}
    names = list(images)
    total = len(names) * len(detectors)
    done = 0
    for det in detectors:
        prev = None
        for name in names:
            done += 1
            if det in unavailable:
                continue
            try:
                feats = detect_features(images[name], det, max_features=max_features)
            except DependencyError as exc:
                unavailable[det] = str(exc)
                continue
            if prev is not None:
                m = match_features(prev[1], feats, match_config or MatchConfig(epipolar=False))
                last = rows[-1]
                rows[-1] = DetectorRow(last.image, last.detector, last.n_features, last.seconds, last.radius_px,
                                       len(m) if m.valid else 0)
            rows.append(DetectorRow(name, det, len(feats), feats.seconds, feats.size / 2.0))
            prev = (name, feats)
            report(progress, done, total)
    return rows, unavailable


def format_table(rows: Sequence[DetectorRow]) -> str:
    """Plain-text table: detectors as rows, images as column pairs (#features, time)."""
    images = list(dict.fromkeys(r.image for r in rows))
    detectors = list(dict.fromkeys(r.detector for r in rows))
    cell = {(r.detector, r.image): r for r in rows}
    head = f"{'detector':<10}" + "".join(f"{img[:18]:>22}" for img in images)
    sub = f"{'':<10}" + "".join(f"{'#features':>12}{'time (s)':>10}" for _ in images)
    lines = [head, sub]
    for det in detectors:
        line = f"{det.upper():<10}"
        for img in images:
            r = cell.get((det, img))
            line += f"{r.n_features:>12d}{r.seconds:>10.3f}" if r else f"{'-':>12}{'-':>10}"
        lines.append(line)
    return "\n".join(lines) + "\n"


def radius_histogram_png(rows: Sequence[DetectorRow], *, bins: np.ndarray | None = None) -> bytes:
    """PNG bytes of the keypoint-radius histograms (one panel per detector, images pooled)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    detectors = list(dict.fromkeys(r.detector for r in rows))
    bins = bins if bins is not None else np.arange(0, 62, 2)
    fig, axes = plt.subplots(1, max(len(detectors), 1), figsize=(4 * max(len(detectors), 1), 3.2), squeeze=False)
    for ax, det in zip(axes[0], detectors):
        radii = np.concatenate([r.radius_px for r in rows if r.detector == det] or [np.zeros(0)])
        ax.hist(np.clip(radii, bins[0], bins[-1]), bins=bins, color="tab:blue")
        ax.set_title(f"{det.upper()} ({radii.size} keypoints)")
        ax.set_xlabel("keypoint radius (px)")
        ax.set_ylabel("count")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()
