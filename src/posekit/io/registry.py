"""Format registry: detection, summaries and conversion between formats.

A format module (any ``posekit.io.<name>`` module) exposes ``FORMATS = [FormatSpec(...)]``.
A spec says which file names and contents it recognises, how to summarise a file (for
``posekit info``) and which *kinds* of object it can read or write, e.g. ``"trajectory"``,
``"posegraph"``, ``"pointcloud"``, ``"mesh"``, ``"laserlog"``.  ``posekit convert IN OUT``
picks the first kind that IN's format reads and OUT's format writes.
"""

from __future__ import annotations

import bz2
import gzip
import importlib
import pkgutil
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from posekit.errors import FormatError, PosekitError
from posekit.util.limits import require_regular_file
from posekit.util.progress import Progress

__all__ = ["FormatSpec", "all_formats", "convert", "detect", "get_format", "read_head"]

Summary = dict[str, Any]


@dataclass(frozen=True)
class FormatSpec:
    """One file format.

    Attributes
    ----------
    name
        Short name used on the command line (``--from``/``--to``), e.g. ``"carmen"``.
    description
        One line for help texts.
    suffixes
        File-name endings (lower case, compression suffix included where it matters),
        e.g. ``(".clf", ".clf.gz", ".clf.bz2")``.
    sniff
        ``sniff(path, head) -> bool`` decides from the first bytes (decompressed) whether a
        file is of this format; used when several formats share a suffix.  ``None``: the
        suffix alone decides.
    summarize
        ``summarize(path, progress) -> dict`` of counts, fields, time span, bounds.
    readers / writers
        ``{kind: read(path, **options) -> object}`` and ``{kind: write(obj, path) -> None}``.
    priority
        Higher wins when several formats claim one file.
    folder
        The format is a folder of files rather than one file.
    """

    name: str
    description: str
    suffixes: tuple[str, ...]
    summarize: Callable[[Path, Progress | None], Summary]
    sniff: Callable[[Path, bytes], bool] | None = None
    readers: dict[str, Callable[..., Any]] = field(default_factory=dict)
    writers: dict[str, Callable[..., object]] = field(default_factory=dict)  # return value unused
    priority: int = 0
    folder: bool = False  # the "file" is a folder (e.g. NAME.uavlog/)


_FORMATS: list[FormatSpec] | None = None


def all_formats() -> list[FormatSpec]:
    """Every registered format (format modules are imported on first use)."""
    global _FORMATS
    if _FORMATS is None:
        import posekit.io as package

        found: list[FormatSpec] = []
        for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda m: m.name):
            if info.name in ("registry",) or info.name.startswith("_"):
                continue
            module = importlib.import_module(f"posekit.io.{info.name}")
            found.extend(getattr(module, "FORMATS", []))
        names = [spec.name for spec in found]
        duplicates = {n for n in names if names.count(n) > 1}
        if duplicates:
            raise PosekitError(f"format names registered twice: {sorted(duplicates)}")
        _FORMATS = found
    return list(_FORMATS)


def get_format(name: str) -> FormatSpec:
    """The format called ``name``; raises FormatError listing the known names."""
    for spec in all_formats():
        if spec.name == name:
            return spec
    known = ", ".join(sorted(s.name for s in all_formats()))
    raise FormatError(None, f"unknown format '{name}'; known formats: {known}")


def read_head(path: Path, size: int = 4096) -> bytes:
    """The first ``size`` bytes of a file, transparently decompressing .gz and .bz2.

    Only a regular file is read (a device such as ``/dev/zero`` never ends); a corrupt or cut-off
    compressed stream is a :class:`FormatError`.
    """
    name = path.name.lower()
    require_regular_file(path)
    try:
        if name.endswith(".gz"):
            with gzip.open(path, "rb") as handle:
                return handle.read(size)
        if name.endswith(".bz2"):
            with bz2.open(path, "rb") as handle:
                return handle.read(size)
        with open(path, "rb") as handle:
            return handle.read(size)
    except (OSError, zlib.error) as exc:
        raise FormatError(path, f"cannot read file ({getattr(exc, 'strerror', None) or exc})") from exc
    except EOFError as exc:
        raise FormatError(path, f"compressed stream is truncated ({exc})") from exc


def detect(path: str | Path, *, kind: str | None = None, for_writing: bool = False) -> FormatSpec:
    """The format of ``path`` from its name (and, when reading, its first bytes).

    Parameters
    ----------
    kind
        Only consider formats that read (or, with ``for_writing``, write) this kind.
    """
    path = Path(path)
    name = path.name.lower()
    candidates = [s for s in all_formats() if any(name.endswith(suf) for suf in s.suffixes)]
    if kind is not None:
        candidates = [s for s in candidates if kind in (s.writers if for_writing else s.readers)]
    if not for_writing:
        if not path.exists():
            raise FormatError(path, "no such file")
        if path.is_dir():
            sniffed = [s for s in all_formats() if s.folder and (s.sniff is None or s.sniff(path, b""))]
            if not sniffed:
                raise FormatError(path, "is a folder, and no format reads folders like it")
            # a folder format that reads the kind asked for wins (a planar scan folder for a laser log)
            sniffed = [s for s in sniffed if kind is not None and kind in s.readers] or sniffed
            return max(sniffed, key=lambda s: s.priority)
        if path.stat().st_size == 0:
            raise FormatError(path, "file is empty")
        head = read_head(path)
        sniffed = [s for s in candidates if s.sniff is not None and s.sniff(path, head)]
        if not sniffed and not candidates:
            sniffed = [s for s in all_formats() if s.sniff is not None and s.sniff(path, head)]
        if sniffed:
            candidates = sniffed
        else:
            candidates = [s for s in candidates if s.sniff is None]
    if not candidates:
        what = f" that can {'write' if for_writing else 'read'} a {kind}" if kind else ""
        raise FormatError(path, f"cannot tell the file format{what} from its name or contents; "
                                 "pass --from/--to with one of: "
                                 + ", ".join(sorted(s.name for s in all_formats())))
    candidates.sort(key=lambda s: -s.priority)
    return candidates[0]


def convert(src: Path, dst: Path, *, src_format: str | None = None, dst_format: str | None = None,
            progress: Progress | None = None,
            prepare: Callable[[str, Any], Any] | None = None) -> tuple[FormatSpec, FormatSpec, str]:
    """Read ``src`` and write it to ``dst`` in another format; returns (from, to, kind).

    ``prepare(kind, obj)`` may change what was read before it is written (the ``convert``
    command chains the poses of a pose graph whose file has none).
    """
    src_spec = get_format(src_format) if src_format else detect(src)
    if dst_format:
        dst_spec = get_format(dst_format)
    else:
        # choose among formats claiming dst's suffix one that writes a kind src can read
        name = dst.name.lower()
        options = [s for s in all_formats() if any(name.endswith(suf) for suf in s.suffixes)]
        options = [s for s in options if set(s.writers) & set(src_spec.readers)] or options
        if not options:
            raise FormatError(dst, "cannot tell the output format from the file name; pass --to")
        options.sort(key=lambda s: -s.priority)
        dst_spec = options[0]
    kinds = [k for k in src_spec.readers if k in dst_spec.writers]
    if not kinds:
        raise FormatError(src, f"{src_spec.name} files hold {sorted(src_spec.readers)}, but {dst_spec.name} "
                               f"writes {sorted(dst_spec.writers)}: no conversion between them")
    kind = kinds[0]
    reader = src_spec.readers[kind]
    try:
        obj = reader(src, progress=progress)
    except TypeError as exc:
        if "progress" not in str(exc):
            raise
        obj = reader(src)
    if prepare is not None:
        obj = prepare(kind, obj)
    dst_spec.writers[kind](obj, dst)
    return src_spec, dst_spec, kind
