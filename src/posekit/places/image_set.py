"""A folder of place images read for whole-image descriptors, with bad files counted, not fatal.

:func:`read_image_set` lists a folder in natural order (``2.jpg`` before ``10.jpg``), reads each
image as 8-bit grey through :func:`posekit.io.image_files.read_image` and keeps each image's
*number*: its 1-based position among the folder's image files, which is what a ground-truth file
refers to.  What cannot be used is skipped and counted, never a traceback:

- files without an image suffix (``notes.txt``) are ignored and counted in ``ignored``;
- empty, truncated or corrupt images are skipped and listed in ``skipped`` with the reason, so the
  numbers of the images after them do not shift;
- images of different sizes are fine (every descriptor resizes to its own size) and counted in
  ``sizes``.

An empty folder, a folder with only unreadable images, or fewer than ``minimum`` usable images
is a :class:`~posekit.errors.FormatError` naming the folder.
"""

from __future__ import annotations

import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from posekit.errors import FormatError
from posekit.io.image_files import read_image

__all__ = ["IMAGE_SUFFIXES", "ImageSet", "read_image_set"]

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".pgm", ".ppm", ".tif", ".tiff")


@dataclass(frozen=True, kw_only=True)
class ImageSet:
    """The usable images of a folder.

    Attributes
    ----------
    folder : the folder read.
    paths : the usable image files, in natural order.
    numbers : ``(N,)`` int, 1-based position of each usable file among the folder's image files.
    images : N grey ``uint8`` arrays ``(H, W)`` (sizes may differ).
    skipped : ``(file, reason)`` of every image file that could not be read.
    ignored : how many files without an image suffix were left out.
    sizes : how many distinct ``(H, W)`` sizes the usable images have.
    """

    folder: Path
    paths: list[Path]
    numbers: NDArray[np.int64]
    images: list[NDArray[np.uint8]]
    skipped: list[tuple[str, str]]
    ignored: int
    sizes: int

    def __len__(self) -> int:
        return len(self.paths)

    def counts(self) -> dict[str, int]:
        """What was read: usable images, skipped image files, ignored files, distinct sizes."""
        return {"images": len(self.paths), "skipped": len(self.skipped), "ignored": self.ignored,
                "sizes": self.sizes}


def _natural_key(path: Path) -> list:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name)]


def _read_grey(path: Path) -> NDArray[np.uint8] | str:
    """The grey image, or why it cannot be used."""
    try:
        if path.stat().st_size == 0:
            return "empty file"
        image = read_image(path, gray=True)
    except (FormatError, OSError) as exc:
        return str(exc)
    if image.size == 0 or min(image.shape[:2]) < 2:
        return f"image of {image.shape[1]}x{image.shape[0]} pixels is too small"
    return np.ascontiguousarray(image, dtype=np.uint8)


def read_image_set(folder: str | os.PathLike[str], *, minimum: int = 1) -> ImageSet:
    """Read the images of ``folder`` (see the module notes); at least ``minimum`` must be usable.

    Raises
    ------
    FormatError
        ``folder`` is not a folder, holds no image files, or fewer than ``minimum`` usable ones.
    """
    root = Path(folder)
    if not root.is_dir():
        raise FormatError(root, "not a folder of images")
    entries = sorted((p for p in root.iterdir() if p.is_file()), key=_natural_key)
    candidates = [p for p in entries if p.suffix.lower() in IMAGE_SUFFIXES]
    ignored = len(entries) - len(candidates)
    if not candidates:
        raise FormatError(root, f"holds no image files ({', '.join(IMAGE_SUFFIXES)}); "
                                f"{ignored} other file(s) ignored")
    paths, numbers, images, skipped = [], [], [], []
    for number, path in enumerate(candidates, start=1):
        image = _read_grey(path)
        if isinstance(image, str):
            skipped.append((str(path), image))
            continue
        paths.append(path)
        numbers.append(number)
        images.append(image)
    if skipped:
        log.warning("%s: skipped %d unreadable image file(s), e.g. %s (%s)", root, len(skipped), skipped[0][0],
                    skipped[0][1])
    if ignored:
        log.info("%s: ignored %d file(s) without an image suffix", root, ignored)
    if len(paths) < minimum:
        raise FormatError(root, f"has {len(paths)} usable image(s) but at least {minimum} are needed "
                                f"({len(skipped)} unreadable, {ignored} not images)")
    sizes = len({im.shape for im in images})
    return ImageSet(folder=root, paths=paths, numbers=np.asarray(numbers, dtype=np.int64), images=images,
                    skipped=skipped, ignored=ignored, sizes=sizes)
