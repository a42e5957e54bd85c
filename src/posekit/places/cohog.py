"""CoHOG (Zaffar et al., RA-L 2020): entropy-selected regions, HOG per region, region matching.

Every image is turned grey and resized to ``size × size`` px.  Its HOG blocks
(:func:`posekit.places.hog.hog_blocks`: ``block × block`` cells of ``cell`` px, stride one cell)
are its *regions*, each an L2-normalised vector.  A region is informative when the grey levels
under it have a high entropy: the Shannon entropy of a ``levels``-bin histogram of the block's
pixels, divided by the largest block entropy of that image, is its *goodness* in [0, 1]; the
regions with goodness ≥ ``entropy_threshold`` are the image's selected regions (regions of
interest).

Matching a query against a reference is convolutional: each selected query region is compared
with *every* region of the reference (cosine similarity, a dot product of unit vectors), so a
region that moved across the image still finds its match; the score is the mean, over the
selected query regions, of each region's best similarity.  For many references this is one
matrix product of the query's selected regions with all reference regions, a maximum over each
reference's regions and a mean (:func:`cohog_similarity`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from posekit.errors import ConfigError
from posekit.places.hog import HogConfig, hog_blocks, resize_grey

__all__ = ["CohogConfig", "CohogDescriptors", "block_entropy", "cohog_descriptors", "cohog_similarity"]


@dataclass(frozen=True, kw_only=True)
class CohogConfig:
    """CoHOG settings.

    Attributes
    ----------
    size : side of the square the image is resized to, px.
    cell : HOG cell side, px; a region is a block of ``block × block`` cells.
    block : region side in cells.
    bins : orientation bins per cell.
    levels : grey-level bins of the entropy histogram.
    entropy_threshold : goodness (block entropy / largest block entropy) a region needs to be used.
    chunk : references matched per matrix product (memory ``≈ regions² · chunk`` floats).
    """

    size: int = 128
    cell: int = 16
    block: int = 2
    bins: int = 8
    levels: int = 32
    entropy_threshold: float = 0.5
    chunk: int = 256

    def hog(self) -> HogConfig:
        """The HOG settings of the regions."""
        return HogConfig(width=self.size, height=self.size, cell=self.cell, block=self.block, bins=self.bins)

    def check(self) -> None:
        """Raise :class:`ConfigError` for settings that cannot work."""
        self.hog().check()
        if not 0.0 <= self.entropy_threshold <= 1.0:
            raise ConfigError(f"CoHOG entropy_threshold must be in [0, 1], got {self.entropy_threshold}")
        if not 2 <= self.levels <= 256 or self.chunk < 1:
            raise ConfigError(f"CoHOG levels must be in 2..256 and chunk ≥ 1, got {self.levels}, {self.chunk}")


@dataclass(frozen=True, kw_only=True)
class CohogDescriptors:
    """The regions of N images.

    Attributes
    ----------
    regions : ``(N, B, D)`` float32, unit HOG vector of each of the B regions of each image.
    selected : ``(N, B)`` bool, the regions of interest (entropy goodness ≥ threshold).
    """

    regions: NDArray[np.float32]
    selected: NDArray[np.bool_]

    def __len__(self) -> int:
        return len(self.regions)


def block_entropy(grey: NDArray[np.uint8], cell: int, block: int, levels: int) -> NDArray[np.float64]:
    """Entropy (nats) of the grey-level histogram under each block, ``(rows, cols)``.

    ``grey`` ``(H, W)`` uint8 with ``H`` and ``W`` multiples of ``cell``; block ``(r, c)``
    covers cells ``r … r + block − 1`` × ``c … c + block − 1``, as in :func:`hog_blocks`.
    """
    h, w = grey.shape[0] // cell, grey.shape[1] // cell
    quantised = (grey[: h * cell, : w * cell].astype(np.int64) * levels) // 256
    cell_id = (np.arange(h * cell)[:, None] // cell) * w + np.arange(w * cell)[None, :] // cell
    hist = np.bincount((cell_id * levels + quantised).ravel(), minlength=h * w * levels).reshape(h, w, levels)
    summed = np.zeros((h - block + 1, w - block + 1, levels))
    for dr in range(block):
        for dc in range(block):
            summed += hist[dr: dr + h - block + 1, dc: dc + w - block + 1]
    p = summed / summed.sum(axis=2, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(p > 0, -p * np.log(p), 0.0)
    return terms.sum(axis=2)


def cohog_descriptors(images: Sequence[NDArray], config: CohogConfig | None = None) -> CohogDescriptors:
    """Regions and regions of interest of each image (grey or BGR arrays of any size)."""
    cfg = config or CohogConfig()
    cfg.check()
    hog = cfg.hog()
    regions, selected = [], []
    for image in images:
        grey = resize_grey(image, cfg.size, cfg.size)
        blocks = hog_blocks(grey, hog)
        entropy = block_entropy(grey, cfg.cell, cfg.block, cfg.levels)
        top = float(entropy.max())
        goodness = entropy / top if top > 0 else np.ones_like(entropy)
        vectors = blocks.reshape(-1, blocks.shape[-1])
        vectors = vectors / np.maximum(np.linalg.norm(vectors, axis=1, keepdims=True), 1e-12)
        regions.append(vectors)
        selected.append((goodness >= cfg.entropy_threshold).ravel())
    return CohogDescriptors(regions=np.stack(regions).astype(np.float32), selected=np.stack(selected))


def cohog_similarity(query: CohogDescriptors, reference: CohogDescriptors,
                     config: CohogConfig | None = None) -> NDArray[np.float64]:
    """CoHOG score of every query against every reference, ``(Q, R)`` in [-1, 1] (higher: more alike)."""
    cfg = config or CohogConfig()
    n_ref, n_blocks, dim = reference.regions.shape
    if query.regions.shape[1:] != (n_blocks, dim):
        raise ConfigError("query and reference CoHOG regions were computed with different settings")
    out = np.zeros((len(query), n_ref))
    flat = reference.regions.reshape(n_ref * n_blocks, dim)
    for q in range(len(query)):
        rois = query.regions[q][query.selected[q]]
        if len(rois) == 0:
            continue
        for start in range(0, n_ref, cfg.chunk):
            stop = min(start + cfg.chunk, n_ref)
            sims = rois @ flat[start * n_blocks: stop * n_blocks].T
            out[q, start:stop] = sims.reshape(len(rois), stop - start, n_blocks).max(axis=2).mean(axis=0)
    return out
