"""Ground truth of a place-recognition run: which reference images each query may match.

``--truth`` takes one of

- ``aligned``: frame-aligned traverses, query image k ↔ reference image k (Nordland, Gardens
  Point);
- a CSV or text file of 1-based ``query,reference`` image numbers (``#`` comments and one header
  line, the first, are skipped; a third column, if any, is ignored): the numbers are positions among the
  folder's image files in natural order (``1.jpg`` = 1), in loop mode both in the one folder;
- a ``.npy`` array or an image (non-zero = match) of shape (query files × reference files), e.g.
  RTAB-Map's ``samples_GT.bmp``.

Pairs (``aligned`` and CSV) accept every reference within ± ``tolerance`` frames of the listed
one, VPR-Bench's frame tolerance; a matrix is used as it is.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from posekit.errors import FormatError
from posekit.places.vpr_metrics import truth_from_pairs

__all__ = ["ALIGNED", "read_vpr_truth"]

#: The ``--truth`` value for frame-aligned traverses.
ALIGNED = "aligned"


def _pairs_from_csv(path: Path, n_query: int, n_reference: int) -> NDArray[np.int64]:
    pairs = []
    header_allowed = True
    for number, line in enumerate(path.read_text(errors="replace").splitlines(), start=1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        if header_allowed and not text[0].isdigit():
            header_allowed = False  # only the first content line may be a header
            continue
        header_allowed = False
        parts = text.replace(",", " ").replace(";", " ").split()
        try:
            q, r = int(parts[0]), int(parts[1])
        except (ValueError, IndexError):
            raise FormatError(path, f"expected 'query,reference' image numbers, got {text!r}", line=number) from None
        if not (1 <= q <= n_query and 1 <= r <= n_reference):
            raise FormatError(path, f"pair {q},{r} is outside query images 1..{n_query} / reference images "
                                    f"1..{n_reference}", line=number)
        pairs.append((q - 1, r - 1))
    if not pairs:
        raise FormatError(path, "holds no 'query,reference' pairs")
    return np.asarray(pairs, dtype=np.int64)


def _matrix(path: Path) -> NDArray[np.bool_]:
    if path.suffix.lower() == ".npy":
        try:
            return np.asarray(np.load(path, allow_pickle=False)) != 0
        except (OSError, ValueError) as exc:
            raise FormatError(path, f"not a readable .npy ground-truth matrix ({exc})") from None
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise FormatError(path, "not a readable ground-truth image, .npy matrix, CSV of pairs or 'aligned'")
    return np.asarray(image > 0)


def read_vpr_truth(truth: str | os.PathLike[str], n_query: int, n_reference: int, *,
                   tolerance: int = 2) -> NDArray[np.bool_]:
    """Accepted references ``(n_query, n_reference)`` over the folders' image files (see module notes).

    Raises
    ------
    FormatError
        The file is missing or unreadable, a pair lies outside the folders, or a matrix has
        another shape.
    """
    if str(truth) == ALIGNED and not Path(truth).exists():
        n = min(n_query, n_reference)
        return truth_from_pairs(np.c_[np.arange(n), np.arange(n)], n_query, n_reference, tolerance=tolerance)
    path = Path(truth)
    if not path.is_file():
        raise FormatError(path, f"no such ground-truth file (or use --truth {ALIGNED} for aligned traverses)")
    if path.suffix.lower() in (".csv", ".txt"):
        return truth_from_pairs(_pairs_from_csv(path, n_query, n_reference), n_query, n_reference,
                                tolerance=tolerance)
    matrix = _matrix(path)
    if matrix.shape != (n_query, n_reference):
        raise FormatError(path, f"ground truth is {matrix.shape[0]}×{matrix.shape[1]} but there are {n_query} "
                                f"query and {n_reference} reference image files")
    return matrix
