"""The ``posekit info`` job: what a file is, and a summary of what it holds."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from posekit.io.registry import FormatSpec, all_formats, detect, get_format
from posekit.results import to_jsonable
from posekit.util.progress import Progress

__all__ = ["FileSummary", "formats", "summarize_file"]


@dataclass(frozen=True, kw_only=True)
class FileSummary:
    """A file's format and summary (counts, fields, time span, bounds)."""

    path: Path
    format: FormatSpec
    summary: dict[str, Any]

    def to_jsonable(self) -> dict[str, Any]:
        """What ``posekit info --json`` prints."""
        return to_jsonable({"file": str(self.path), "format": self.format.name, **self.summary})


def summarize_file(path: str | os.PathLike[str], fmt: str | None = None,
                   progress: Progress | None = None) -> FileSummary:
    """Detect the format of ``path`` (or take ``fmt``) and summarise the file."""
    p = Path(path)
    spec = get_format(fmt) if fmt else detect(p)
    return FileSummary(path=p, format=spec, summary=spec.summarize(p, progress))


def formats() -> list[FormatSpec]:
    """Every format posekit reads or writes, by name."""
    return sorted(all_formats(), key=lambda s: s.name)
