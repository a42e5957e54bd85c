"""Place recognition over an image sequence: features → words → FAB-MAP (and baselines) → closures."""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from posekit.errors import DataError, FormatError
from posekit.places.chow_liu import learn_chow_liu
from posekit.places.fabmap import FabMap, FabMapConfig
from posekit.places.features import FeatureConfig, ImageFeatures, available_feature, extract, read_gray
from posekit.places.geometric import GeometricCheckConfig, verify_pair
from posekit.places.tfidf import TfIdf
from posekit.places.vocabulary import Vocabulary, build_vocabulary
from posekit.util.progress import Progress, report

__all__ = ["PlacesConfig", "PlacesResult", "read_ground_truth", "run_places", "sorted_images"]

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".pgm", ".ppm", ".tif", ".tiff")


@dataclass(frozen=True)
class PlacesConfig:
    """Settings of the visual-words place recognition (features, vocabulary, FAB-MAP or TF-IDF)."""

    features: FeatureConfig = field(default_factory=FeatureConfig)
    n_words: int = 1000
    vocabulary_method: str = "auto"
    fabmap: FabMapConfig = field(default_factory=FabMapConfig)
    geometric: GeometricCheckConfig = field(default_factory=GeometricCheckConfig)
    accept_probability: float = 0.5  # FAB-MAP posterior needed to try the geometric check
    seed: int = 0


@dataclass
class PlacesResult:
    images: list[Path]
    feature: str
    probabilities: dict[str, NDArray[np.float64]]  # method -> (n, n) score of image i vs earlier image j
    new_place: NDArray[np.float64]
    closures: list[dict]
    vocabulary: Vocabulary
    timings: dict[str, float]


def sorted_images(folder: str | os.PathLike[str]) -> list[Path]:
    """Image files of a folder in natural order (``2.jpg`` before ``10.jpg``)."""
    import re

    folder = Path(folder)
    if not folder.is_dir():
        raise FormatError(folder, "not a folder of images")
    files = [p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES]
    if not files:
        raise FormatError(folder, f"holds no images ({', '.join(IMAGE_SUFFIXES)})")
    key = lambda p: [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name)]
    return sorted(files, key=key)


def read_ground_truth(path: str | os.PathLike[str], n: int) -> NDArray[np.bool_]:
    """Ground-truth loop matrix ``(n, n)`` from an image (non-zero = loop), ``.npy`` or a CSV of 1-based pairs."""
    path = Path(path)
    if not path.exists():
        raise FormatError(path, "no such ground-truth file")
    if path.suffix.lower() == ".npy":
        gt = np.load(path, allow_pickle=False) != 0
    elif path.suffix.lower() in (".csv", ".txt"):
        gt = np.zeros((n, n), dtype=bool)
        for number, line in enumerate(path.read_text().splitlines(), start=1):
            line = line.strip()
            if not line or line.startswith("#") or not line[0].isdigit():
                continue
            parts = line.replace(",", " ").split()
            try:
                i, j = int(parts[0]), int(parts[1])
            except (ValueError, IndexError):
                raise FormatError(path, f"expected 'query,match' image numbers, got {line!r}", line=number) from None
            if not (1 <= i <= n and 1 <= j <= n):
                raise FormatError(path, f"pair {i},{j} is outside images 1..{n}", line=number)
            gt[i - 1, j - 1] = True
    else:
        import cv2

        image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if image is None:
            raise FormatError(path, "not a readable ground-truth image")
        gt = image > 0
    if gt.shape != (n, n):
        raise FormatError(path, f"ground truth is {gt.shape[0]}×{gt.shape[1]} but there are {n} images")
    return gt


def _features(paths: list[Path], cfg: FeatureConfig, progress: Progress | None, offset: int,
              total: int) -> list[ImageFeatures]:
    out = []
    for k, p in enumerate(paths):
        out.append(extract(read_gray(p), cfg))
        report(progress, offset + k + 1, total)
    return out


def run_places(images: list[Path], train: list[Path] | None = None, config: PlacesConfig | None = None,
               vocabulary: Vocabulary | None = None, progress: Progress | None = None) -> PlacesResult:
    """Loop-closure probabilities of every image against the earlier ones.

    ``train``: images for the vocabulary and the Chow–Liu tree (default: the first half of
    ``images``).  Returns FAB-MAP (Chow–Liu), FAB-MAP (naive Bayes) and TF-IDF score matrices.
    """
    cfg = config or PlacesConfig()
    if len(images) < 2:
        raise DataError(f"place recognition needs at least 2 images, got {len(images)}")
    feature = available_feature(cfg.features.kind)
    train = list(train) if train else list(images[: max(2, len(images) // 2)])
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    total = len(images) + len(train)
    feats = _features(images, cfg.features, progress, 0, total)
    known = [feats[images.index(p)] if p in images else None for p in train]
    missing = [p for p, f in zip(train, known) if f is None]
    extra = iter(_features(missing, cfg.features, progress, len(images), total))
    train_feats = [f if f is not None else next(extra) for f in known]
    timings["features_s"] = time.perf_counter() - t0
    empty = [str(p) for p, f in zip(images, feats) if len(f.descriptors) == 0]
    if empty:
        log.warning("%d of %d images have no %s features and can match nothing (e.g. %s)", len(empty), len(images),
                    feature, ", ".join(empty[:3]))
    t0 = time.perf_counter()
    if vocabulary is None:
        blocks: list[np.ndarray] = [f.descriptors for f in train_feats if len(f.descriptors)]
        descriptors = np.vstack(blocks or [np.empty((0, 128))])
        n_words = min(cfg.n_words, max(len(descriptors) // 4, 2))
        if n_words < cfg.n_words:
            log.warning("only %d training descriptors: vocabulary reduced to %d words", len(descriptors), n_words)
        vocabulary = build_vocabulary(descriptors, n_words, feature=feature, method=cfg.vocabulary_method,
                                      seed=cfg.seed)
    elif vocabulary.feature != feature:
        raise DataError(f"the vocabulary holds {vocabulary.feature} words but {feature} features are extracted")
    timings["vocabulary_s"] = time.perf_counter() - t0
    bags = np.stack([vocabulary.bag(f.descriptors) for f in feats])
    train_bags = np.stack([vocabulary.bag(f.descriptors) for f in train_feats])
    t0 = time.perf_counter()
    tree = learn_chow_liu(train_bags > 0)
    timings["chow_liu_s"] = time.perf_counter() - t0

    n = len(images)
    probs: dict[str, NDArray[np.float64]] = {}
    new_place = np.zeros(n)
    for mode in ("chow_liu", "naive_bayes"):
        fab = FabMap(tree, train_bags > 0, FabMapConfig(**{**vars(cfg.fabmap), "mode": mode}))
        P = np.zeros((n, n))
        t0 = time.perf_counter()
        for i in range(n):
            post, p_new = fab.add(bags[i] > 0)
            P[i, :i] = post
            if mode == cfg.fabmap.mode:
                new_place[i] = p_new
        timings[f"fabmap_{mode}_per_image_ms"] = 1000 * (time.perf_counter() - t0) / n
        probs[f"fabmap_{mode}"] = P
    tfidf = TfIdf(train_bags)
    vectors = np.stack([tfidf.vector(b) for b in bags])
    S = np.zeros((n, n))
    window = cfg.fabmap.exclude_recent
    for i in range(n):
        m = max(0, i - window)
        S[i, :m] = tfidf.score(vectors[i], vectors[:m])
    probs["tfidf"] = S

    closures = []
    main = probs[f"fabmap_{cfg.fabmap.mode}"]
    for i in range(n):
        j = int(np.argmax(main[i]))
        if main[i, j] < cfg.accept_probability:
            continue
        check = verify_pair(feats[i], feats[j], cfg.geometric)
        closures.append({"query": i + 1, "match": j + 1, "probability": float(main[i, j]),
                         "matches": check.matches, "inliers": check.inliers, "accepted": check.accepted,
                         "reason": check.reason})
    return PlacesResult(images=list(images), feature=feature, probabilities=probs, new_place=new_place,
                        closures=closures, vocabulary=vocabulary, timings=timings)
