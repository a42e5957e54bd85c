"""The job of ``posekit places``: appearance-based loop closure over an image sequence.

Local features are quantised into visual words, a Chow-Liu tree is learned on the training
images, FAB-MAP (and the naive-Bayes and TF-IDF baselines) score every image against the
earlier ones, and the best FAB-MAP match of each image is verified by a fundamental-matrix
check.  The results folder holds what :mod:`posekit.apps.places_report` writes, plus
``metrics.json``, ``config.yml`` and ``status.json``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from posekit.apps.places_report import write_places_results
from posekit.apps.run_folder import ProgressFactory, finish_run, no_progress, recorded_run
from posekit.places import pipeline
from posekit.places.features import available_feature
from posekit.places.pipeline import PlacesConfig, read_ground_truth, sorted_images
from posekit.places.vocabulary import Vocabulary

__all__ = ["PlacesMethod", "PlacesSettings", "PlacesSummary", "run_places"]

#: The score matrix a run writes and draws: FAB-MAP with the Chow-Liu tree, FAB-MAP with naive
#: Bayes, or TF-IDF.
PlacesMethod = Literal["fabmap", "naive_bayes", "tfidf"]

#: The key of each method's matrix in :attr:`posekit.places.pipeline.PlacesResult.probabilities`.
_MATRIX_OF = {"fabmap": "fabmap_chow_liu", "naive_bayes": "fabmap_naive_bayes", "tfidf": "tfidf"}


@dataclass(frozen=True, kw_only=True)
class PlacesSettings:
    """What ``config.yml`` of a places run holds.

    Attributes
    ----------
    method : the score matrix written and drawn (see :data:`PlacesMethod`).
    pipeline : features, vocabulary size, FAB-MAP, the geometric check, the posterior needed for
        a closure (``accept_probability``) and the seed.
    """

    method: PlacesMethod = "fabmap"
    pipeline: PlacesConfig = field(default_factory=PlacesConfig)


@dataclass(frozen=True, kw_only=True)
class PlacesSummary:
    """What a places run found: per method, closures accepted and recall at precision 1 (with truth)."""

    images: Path
    feature: str
    words: int
    methods: dict[str, dict]
    results: Path


def _training_images(train: str | os.PathLike[str] | None, train_first: int | None,
                     images: list[Path]) -> list[Path] | None:
    if train is not None:
        return sorted_images(train)
    return images[:train_first] if train_first else None


def run_places(images: str | os.PathLike[str], *, train: str | os.PathLike[str] | None = None,
               train_first: int | None = None, truth: str | os.PathLike[str] | None = None,
               vocabulary: str | os.PathLike[str] | None = None, settings: PlacesSettings | None = None,
               output: str | os.PathLike[str] = Path("results"), bars: ProgressFactory = no_progress,
               plot: bool = True) -> PlacesSummary:
    """Loop closures of the image sequence in the folder ``images``; write ``output/places/<time>/``.

    Parameters
    ----------
    images
        Folder of the image sequence (natural order of the file names).
    train
        Folder of training images; ``None``: the first ``train_first`` images of the sequence,
        or its first half.
    train_first
        Train on the first N images of the sequence (when ``train`` is ``None``).
    truth
        Ground-truth loop matrix (image, ``.npy``) or CSV of 1-based pairs.
    vocabulary
        Load the vocabulary from this file, or save it there when the file is absent.
    settings, output, bars, plot
        Method and pipeline settings (defaults: :class:`PlacesSettings`); the results root; the
        progress factory; draw ``probabilities.png``.  The algorithm is
        :func:`posekit.places.pipeline.run_places`.

    Raises
    ------
    FormatError
        A folder holds no images, or the ground truth or vocabulary cannot be read.
    DataError
        Fewer than 2 images, or a vocabulary of another feature type.
    """
    settings = settings or PlacesSettings()
    config = settings.pipeline
    vocabulary = Path(vocabulary) if vocabulary is not None else None
    sequence = sorted_images(images)
    train_images = _training_images(train, train_first, sequence)
    truth_matrix = read_ground_truth(truth, len(sequence)) if truth else None
    words = None
    if vocabulary and vocabulary.exists():
        words = Vocabulary.load(vocabulary, feature=available_feature(config.features.kind))
    with recorded_run(output, "places", settings) as results:
        with bars("features") as bar:
            result = pipeline.run_places(sequence, train_images, config, words, bar)
        if vocabulary and not vocabulary.exists():
            result.vocabulary.save(vocabulary)
        metrics = write_places_results(results, result, _MATRIX_OF[settings.method], truth_matrix, plot=plot)
        finish_run(results, metrics)
    return PlacesSummary(images=Path(images), feature=result.feature, words=result.vocabulary.size,
                         methods=metrics["methods"], results=results.path)
