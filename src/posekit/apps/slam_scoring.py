"""Scoring a SLAM run on its ground truth: what ``posekit slam --truth`` and ``eval-slam`` share.

Two kinds of truth file, told apart by name (:func:`is_relations_file`: ``*.relations[.gz|.bz2]``
is a relations file, anything else a laser log), both read before the run so that a bad file
fails at once, naming its line:

* a Kümmerle et al. (2009) ``.relations`` file -- the field's ground truth, the headline score
  (:func:`posekit.slam.evaluate.score_kummerle`);
* a GMapping-corrected log of the same run -- relations drawn from GMapping's poses, their
  ICP-verified subset and the loop closures' precision/recall, a diagnostic (:func:`score_slam`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from posekit.errors import DataError
from posekit.eval.trajectory_metrics import relation_error
from posekit.io.carmen import read_carmen
from posekit.io.registry import get_format
from posekit.io.relations import read_relations
from posekit.odometry.pipeline import OdometryInputs
from posekit.slam.closure_evidence import plot_closure_checks
from posekit.slam.evaluate import (
    closure_truth,
    icp_verified_relations,
    reference_from_corrected,
    score_kummerle,
)
from posekit.slam.pipeline import SlamResult
from posekit.types.laserlog import LaserLog, PoseRelations

__all__ = ["SlamTruth", "is_relations_file", "read_truth", "score_slam"]

#: metrics key of each kind of truth
KUMMERLE_KEY = "kummerle"
EVALUATION_KEY = "evaluation"


def is_relations_file(path: str | os.PathLike[str]) -> bool:
    """True for a Kümmerle ``.relations`` file (by the relations format's suffixes,
    ``.relations[.gz|.bz2]``), False for a GMapping-corrected log."""
    name = Path(path).name.lower()
    return name.endswith(get_format("relations").suffixes)


@dataclass(frozen=True, kw_only=True)
class SlamTruth:
    """A truth file, checked before the run.

    Attributes
    ----------
    path
        The file as given.
    relations
        The Kümmerle relations; ``None`` for a GMapping-corrected log.
    corrected
        The GMapping-corrected log; ``None`` for relations.
    """

    path: Path
    relations: PoseRelations | None
    corrected: LaserLog | None = None

    @property
    def key(self) -> str:
        """Where its score goes in the metrics: ``kummerle`` or ``evaluation``."""
        return KUMMERLE_KEY if self.relations is not None else EVALUATION_KEY

    def score(self, inputs: OdometryInputs, result: SlamResult, *, window: float = 20.0) -> dict[str, Any]:
        """The score of ``result`` on this truth, without figures (what an ``eval-slam`` task keeps)."""
        if self.relations is not None:
            return score_kummerle(result, self.relations, window=window, source=str(self.path))
        return score_slam(inputs, result, self.corrected if self.corrected is not None else self.path,
                          window=window, source=str(self.path))


def read_truth(path: str | os.PathLike[str], *, what: str = "") -> SlamTruth:
    """Check the truth file ``path`` and read it when it holds relations.

    ``what`` names the run it belongs to in the message of a missing file (``"given for LOG"``).

    Raises
    ------
    DataError
        The file is missing.
    FormatError
        A relations file that does not parse.
    """
    p = Path(path)
    relations = is_relations_file(p)
    if not p.is_file():
        kind = "relations file" if relations else "reference log"
        raise DataError(f"{p}: {kind} not found" + (f" ({what})" if what else ""))
    if relations:
        return SlamTruth(path=p, relations=read_relations(p))
    return SlamTruth(path=p, relations=None, corrected=read_carmen(p))


def score_slam(inputs: OdometryInputs, result: SlamResult, reference: str | os.PathLike[str] | LaserLog, *,
               window: float = 20.0, closures_figure: str | os.PathLike[str] | None = None,
               source: str | None = None) -> dict[str, Any]:
    """Score ``result`` on the GMapping-corrected log ``reference`` (a diagnostic, not ground truth).

    Parameters
    ----------
    inputs
        The odometry inputs the run processed (their scans are matched to the reference's).
    result
        The SLAM result.
    reference
        The GMapping-corrected log of the same run (its file, or the log read already).
    window
        Relations drawn from the reference's keyframes at most this far apart (s).
    closures_figure
        Where to draw the raw scans around every closure that disagrees with the reference
        (:func:`posekit.slam.closure_evidence.plot_closure_checks`; nothing is written when none does).
    source
        The name ``reference`` goes by in the result (default: its path).

    Returns
    -------
    dict
        Kümmerle relation error against the reference's relations and against their ICP-verified
        subset, and the loop closures' precision/recall (see :mod:`posekit.slam.evaluate`).
    """
    n = len(result.times)
    corrected = reference if isinstance(reference, LaserLog) else read_carmen(reference)
    ref = reference_from_corrected(inputs.scans[:n], inputs.times[:n], corrected, window=window)
    trajectory = result.trajectory()
    r = relation_error(trajectory, ref.relations, max_difference=1e-6, missing="skip")
    verified = icp_verified_relations(ref, inputs.scans)
    closures = closure_truth(result, ref, scans=inputs.scans)
    name = source if source is not None else ("<log>" if isinstance(reference, LaserLog) else str(reference))
    out = {"reference": name, "relations": len(r.used), "window_s": window,
           "matched_reference_keyframes": len(ref.raw_index),
           "trans_mean": r.translation.mean, "trans_std": r.translation.std,
           "rot_mean_deg": float(np.degrees(r.rotation.mean)), "rot_std_deg": float(np.degrees(r.rotation.std)),
           "verified_relations": verified.summary(), "closures": closures}
    if verified.relations:
        rv = relation_error(trajectory, verified.relations, max_difference=1e-6, missing="skip")
        out.update({"verified_trans_mean": rv.translation.mean, "verified_trans_std": rv.translation.std})
    off = closures["wrong"] + closures["disputed"]
    if closures_figure is not None and off:
        plot_closure_checks(result, ref, inputs.scans, off, closures_figure)
    return out
