"""Whole-image HOG descriptors for visual place recognition (training-free).

Each image is turned grey, resized to ``width × height`` pixels (aspect ratio not kept: every
descriptor has the same length) and described by OpenCV's ``cv2.HOGDescriptor`` over the whole
image: ``bins`` gradient-orientation bins per ``cell × cell`` pixel cell, blocks of
``block × block`` cells L2-Hys normalised with a stride of one cell, all blocks concatenated.
The descriptor is then L2-normalised, so the similarity of two images is a dot product and a
query × reference similarity matrix is one matrix product (:mod:`posekit.places.similarity`).

:func:`hog_blocks` returns the same blocks on a grid ``(rows, cols, D)``, the regions CoHOG
(:mod:`posekit.places.cohog`) selects and matches.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from posekit.errors import ConfigError

__all__ = ["HogConfig", "hog_blocks", "hog_descriptors", "resize_grey"]


@dataclass(frozen=True, kw_only=True)
class HogConfig:
    """Whole-image HOG settings (pixels of the resized image).

    Attributes
    ----------
    width, height : size the image is resized to, px.
    cell : HOG cell side, px.
    block : block side in cells (``block × block`` cells normalised together).
    bins : orientation bins per cell (unsigned gradients, 0–180°).
    """

    width: int = 32
    height: int = 32
    cell: int = 8
    block: int = 2
    bins: int = 9

    def check(self) -> None:
        """Raise :class:`ConfigError` unless the cells tile the image and a block fits."""
        if min(self.width, self.height, self.cell, self.block, self.bins) < 1:
            raise ConfigError(f"HOG sizes must be positive, got {self}")
        if self.width % self.cell or self.height % self.cell:
            raise ConfigError(f"HOG image {self.width}x{self.height} px is not a whole number of "
                              f"{self.cell} px cells")
        if self.block * self.cell > min(self.width, self.height):
            raise ConfigError(f"a HOG block of {self.block}x{self.block} cells of {self.cell} px does not fit "
                              f"a {self.width}x{self.height} image")


def resize_grey(image: NDArray, width: int, height: int) -> NDArray[np.uint8]:
    """``image`` (grey ``(H, W)`` or BGR ``(H, W, 3)``) as grey ``uint8`` ``(height, width)``."""
    import cv2

    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    shrinking = img.shape[0] > height and img.shape[1] > width
    interpolation = cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR
    return np.asarray(cv2.resize(img.astype(np.uint8), (width, height), interpolation=interpolation),
                      dtype=np.uint8)


def _descriptor(cfg: HogConfig):
    import cv2

    side = cfg.block * cfg.cell
    return cv2.HOGDescriptor((cfg.width, cfg.height), (side, side), (cfg.cell, cfg.cell), (cfg.cell, cfg.cell),
                             cfg.bins)


def hog_blocks(image: NDArray, config: HogConfig | None = None) -> NDArray[np.float32]:
    """The HOG blocks of one image on their grid, ``(rows, cols, block² · bins)`` float32.

    Block ``(r, c)`` covers pixels ``[r·cell, r·cell + block·cell)`` × ``[c·cell, …)`` of the
    resized image.  OpenCV orders blocks column by column; this returns them row-major.
    """
    cfg = config or HogConfig()
    cfg.check()
    grey = resize_grey(image, cfg.width, cfg.height)
    rows = cfg.height // cfg.cell - cfg.block + 1
    cols = cfg.width // cfg.cell - cfg.block + 1
    flat = np.asarray(_descriptor(cfg).compute(grey), dtype=np.float32)
    return np.ascontiguousarray(flat.reshape(cols, rows, -1).transpose(1, 0, 2))


def hog_descriptors(images: Sequence[NDArray], config: HogConfig | None = None) -> NDArray[np.float32]:
    """L2-normalised whole-image HOG of each image, ``(N, D)`` float32 (``D`` from the config)."""
    cfg = config or HogConfig()
    cfg.check()
    hog = _descriptor(cfg)
    out = np.empty((len(images), int(hog.getDescriptorSize())), dtype=np.float32)
    for k, image in enumerate(images):
        out[k] = np.asarray(hog.compute(resize_grey(image, cfg.width, cfg.height)), dtype=np.float32).ravel()
    norms = np.linalg.norm(out, axis=1, keepdims=True)
    return out / np.maximum(norms, 1e-12)
