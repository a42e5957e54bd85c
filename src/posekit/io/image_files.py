"""Image files read into arrays, with a :class:`~posekit.errors.FormatError` naming the file.

:func:`read_image` reads through OpenCV (BGR or grayscale ``uint8``, what the vision commands
work on); :func:`read_image_array` keeps the file's own layout (RGB, 16-bit depth PNGs, or a
``.npy`` array), what the object-pose command reads colour, depth and masks with.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from posekit.errors import FormatError

__all__ = ["read_image", "read_image_array"]


def read_image(path: str | os.PathLike[str], *, gray: bool = False) -> np.ndarray:
    """An image as OpenCV reads it: ``(H, W, 3)`` BGR, or ``(H, W)`` with ``gray``.

    Raises
    ------
    FormatError
        OpenCV cannot read the file as an image.
    """
    import cv2  # here: the format registry imports every io module, and most commands read no image

    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE if gray else cv2.IMREAD_COLOR)
    if image is None:
        raise FormatError(path, "not an image OpenCV can read")
    return image


def read_image_array(path: str | os.PathLike[str]) -> np.ndarray:
    """The array a ``.npy`` file holds, or the pixels of an image file (PNG/JPEG) in their own
    type and channel order (RGB; a 16-bit PNG stays 16-bit).

    Raises
    ------
    FormatError
        The file is neither a readable ``.npy`` array nor an image.
    """
    from PIL import Image, UnidentifiedImageError  # here: see read_image

    path = Path(path)
    if path.suffix.lower() == ".npy":
        try:
            return np.load(path)
        except (OSError, ValueError) as exc:
            raise FormatError(path, f"expected a numpy .npy array: {exc}") from exc
    try:
        with Image.open(path) as im:
            return np.asarray(im)
    except (OSError, UnidentifiedImageError) as exc:
        raise FormatError(path, f"expected an image file (PNG/JPEG): {exc}") from exc
