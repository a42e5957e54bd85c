"""The job of ``posekit places --reference DIR --query DIR`` (two traverses) and of the
one-sequence loop mode with whole-image methods: visual place recognition with honest scores.

Images are read by :func:`posekit.places.image_set.read_image_set` (bad files skipped and
counted), scored by one method (``hog``, ``cohog``, ``tfidf``, ``fabmap`` or ``fusion``),
sequence-matched by SeqSLAM (``pipeline.seqslam.length``, ``--sequence``) and optionally gated by
the fundamental-matrix check of the top-k references (``pipeline.gate.top_k``, ``--gate``).  The
results folder holds what :mod:`posekit.apps.places_vpr_report` writes, plus ``metrics.json``,
``config.yml`` and ``status.json``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from posekit.apps.places_truth import ALIGNED, read_vpr_truth
from posekit.apps.places_vpr_report import write_vpr_results
from posekit.apps.run_folder import ProgressFactory, finish_run, no_progress, recorded_run
from posekit.errors import ConfigError
from posekit.places.image_set import ImageSet, read_image_set
from posekit.places.traverse import VprConfig, loop_candidates, match_loop, match_traverses

__all__ = ["PlacesVprSettings", "PlacesVprSummary", "run_places_vpr"]


@dataclass(frozen=True, kw_only=True)
class PlacesVprSettings:
    """What ``config.yml`` of a place-recognition run holds.

    Attributes
    ----------
    tolerance : frames a match may be off a ground-truth pair and still be right (VPR-Bench ±2).
    pipeline : method, descriptors, SeqSLAM, the precision gate, loop exclusion
        (:class:`posekit.places.traverse.VprConfig`).
    """

    tolerance: int = 2
    pipeline: VprConfig = field(default_factory=VprConfig)


@dataclass(frozen=True, kw_only=True)
class PlacesVprSummary:
    """What a run found.

    Attributes
    ----------
    mode : ``"traverses"`` (query vs reference folder) or ``"loop"`` (one sequence).
    method, sequence : the method and the SeqSLAM length used (0: off).
    queries, references : usable images of each side (equal in loop mode).
    skipped : unreadable image files skipped, over both folders.
    scores : with truth, ``{"recall_at_1", …, "recall_at_100p", "auc_pr"}``; with the gate also
        ``"gated"``: the same for the gated matches.  None without truth.
    results : the run folder.
    """

    mode: Literal["traverses", "loop"]
    method: str
    sequence: int
    queries: int
    references: int
    skipped: int
    scores: dict | None
    results: Path


def _truth(truth, query: ImageSet, reference: ImageSet, tolerance: int) -> np.ndarray | None:
    if truth is None:
        return None
    n_q = len(query) + len(query.skipped)
    n_r = len(reference) + len(reference.skipped)
    full = read_vpr_truth(truth, n_q, n_r, tolerance=tolerance)
    return full[np.ix_(query.numbers - 1, reference.numbers - 1)]


def run_places_vpr(reference: str | os.PathLike[str], query: str | os.PathLike[str] | None = None, *,
                   truth: str | os.PathLike[str] | None = None, settings: PlacesVprSettings | None = None,
                   output: str | os.PathLike[str] = Path("results"), bars: ProgressFactory = no_progress,
                   plot: bool = True) -> PlacesVprSummary:
    """Match the ``query`` folder against the ``reference`` folder (or, without ``query``, the
    ``reference`` sequence against itself for loop closures); write ``output/places/<time>/``.

    Parameters
    ----------
    reference, query
        Folders of images in natural order of their names; ``query`` None: loop mode.
    truth
        ``aligned``, a CSV of 1-based ``query,reference`` image numbers, or a matrix
        (:func:`posekit.apps.places_truth.read_vpr_truth`); in loop mode only the pairs that
        :func:`~posekit.places.traverse.loop_candidates` allows count.
    settings, output, bars, plot
        Settings (defaults: :class:`PlacesVprSettings`); the results root; the progress factory;
        draw ``pr_curve.png`` and ``similarity.png``.

    Raises
    ------
    FormatError
        A folder holds no usable images (or too few), or the truth cannot be read.
    ConfigError
        An unknown method or impossible setting, or ``truth="aligned"`` in loop mode.
    """
    settings = settings or PlacesVprSettings()
    cfg = settings.pipeline
    cfg.check()
    if settings.tolerance < 0:
        raise ConfigError(f"tolerance must be ≥ 0 frames, got {settings.tolerance}")
    loop = query is None
    if loop and truth is not None and str(truth) == ALIGNED and not Path(truth).exists():
        raise ConfigError(f"--truth {ALIGNED} pairs two frame-aligned traverses; loop mode (one folder) needs a "
                          "CSV of loop pairs or a matrix")
    ref_set = read_image_set(reference, minimum=2 + (cfg.exclude_recent if loop else 0))
    query_set = ref_set if query is None else read_image_set(query, minimum=1)
    truth_matrix = _truth(truth, query_set, ref_set, settings.tolerance)
    if loop and truth_matrix is not None:  # score only the pairs the loop search may return
        truth_matrix &= loop_candidates(len(ref_set), cfg.exclude_recent)
    with recorded_run(output, "places", settings) as results:
        with bars("place recognition", unit="step") as bar:
            bar.update(0, 2)
            result = match_loop(ref_set.images, cfg) if loop else match_traverses(query_set.images, ref_set.images,
                                                                                  cfg)
            bar.update(1, 2)
            metrics = write_vpr_results(results, result, query_set, ref_set, truth_matrix,
                                        method=cfg.method, plot=plot)
            bar.update(2, 2)
        metrics.update(mode="loop" if loop else "traverses", sequence=cfg.seqslam.length,
                       reference_images=ref_set.counts(), query_images=query_set.counts())
        finish_run(results, metrics)
    skipped = len(ref_set.skipped) + (0 if loop else len(query_set.skipped))
    return PlacesVprSummary(mode="loop" if loop else "traverses", method=cfg.method, sequence=cfg.seqslam.length,
                            queries=len(query_set), references=len(ref_set), skipped=skipped,
                            scores=metrics.get("scores"), results=results.path)
