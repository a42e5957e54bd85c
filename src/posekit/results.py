"""Results folders: every run writes ``<root>/<command>/<YYYYmmdd-HHMMSS>/`` and a ``latest`` link
(set when the run ends, unless it failed).

A :class:`ResultsDir` holds the resolved config (``config.yml``), metrics (``metrics.json``),
trajectories, maps and plots.  Every file is written atomically, so a run stopped with Ctrl-C
leaves only complete files behind; ``status.json`` says whether the run finished.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from posekit.config import dump_config
from posekit.errors import ArgumentError, OutputError
from posekit.util.atomic import atomic_write_text

__all__ = ["STATES", "ResultsDir", "to_jsonable"]

#: What ``status.json`` says of a run (``incomplete``: finished, but some of a batch's tasks failed).
STATES = ("running", "complete", "incomplete", "interrupted", "failed")

_MAX_SUFFIX = 10_000


def to_jsonable(value: Any) -> Any:
    """Convert numpy scalars/arrays and paths inside ``value`` to JSON-friendly types."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, float) and not np.isfinite(value):
        return None if np.isnan(value) else ("inf" if value > 0 else "-inf")
    return value


@dataclass
class ResultsDir:
    """A run's output folder (``settings``: the run's resolved settings, for its report)."""

    path: Path
    settings: Any = field(default=None, repr=False, compare=False)

    @classmethod
    def create(cls, root: str | os.PathLike[str], command: str, *, stamp: str | None = None) -> ResultsDir:
        """Make ``root/command/<stamp>`` (``<stamp>-2``, ``-3``, … when taken, also by a process
        starting at the same moment: the folder is claimed by ``mkdir``, which only one can win).

        ``root/command/latest`` points at the run once it ends ``complete`` or ``interrupted``
        (:meth:`finish`); a failed run never takes it over.

        Raises
        ------
        OutputError
            ``root`` (or ``root/command``) is a file, or the folder cannot be created there.
        """
        base = Path(root) / command
        _make_folder(base, root)
        stamp = stamp or _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        names = (stamp if suffix == 1 else f"{stamp}-{suffix}" for suffix in range(1, _MAX_SUFFIX + 1))
        for name in names:  # stamp, stamp-2, ..., stamp-_MAX_SUFFIX
            path = base / name
            try:
                path.mkdir()
                break
            except FileExistsError:
                continue
            except OSError as exc:
                raise OutputError(f"{path}: cannot create the run folder ({exc.strerror or exc})") from exc
        else:
            raise OutputError(f"{base}: run folders {stamp} and {stamp}-2 to {stamp}-{_MAX_SUFFIX} already exist")
        results = cls(path)
        results.write_json("status.json", {"state": "running", "started": _dt.datetime.now().isoformat()})
        return results

    def _point_latest(self) -> None:
        """``latest`` → this run (a symlink replaced atomically; ``latest.txt`` where links fail)."""
        base = self.path.parent
        latest = base / "latest"
        tmp_link = base / f".latest.{os.getpid()}.{threading.get_ident()}"
        try:
            if tmp_link.is_symlink() or tmp_link.exists():
                tmp_link.unlink()
            tmp_link.symlink_to(self.path.name, target_is_directory=True)
            os.replace(tmp_link, latest)
        except OSError:  # filesystems without symlinks (or a folder named latest): write the name instead
            with contextlib.suppress(OSError):
                tmp_link.unlink()
            self._write(base / "latest.txt", self.path.name + "\n")

    def file(self, name: str) -> Path:
        """Path of a file inside the folder (subfolders are created)."""
        target = self.path / name
        target.parent.mkdir(parents=True, exist_ok=True)
        return target

    def write_text(self, name: str, text: str) -> Path:
        target = self.file(name)
        self._write(target, text)
        return target

    @staticmethod
    def _write(target: Path, text: str) -> None:
        try:
            atomic_write_text(target, text)
        except OSError as exc:  # a read-only folder, a full disk: the user's output, not a bug
            raise OutputError(f"{target}: cannot write ({exc.strerror or exc})") from exc

    def write_json(self, name: str, data: Any) -> Path:
        return self.write_text(name, json.dumps(to_jsonable(data), indent=2, sort_keys=False) + "\n")

    def write_config(self, config: Any) -> Path:
        self.settings = config
        return self.write_text("config.yml", dump_config(config))

    def finish(self, state: str = "complete", **extra: Any) -> None:
        """Mark the run ``state`` (one of :data:`STATES`) in ``status.json``; a run that did not
        fail becomes ``latest``."""
        if state not in STATES:
            raise ArgumentError(f"run state must be one of {', '.join(STATES)}, got {state!r}")
        self.write_json("status.json", {"state": state, "finished": _dt.datetime.now().isoformat(), **extra})
        if state != "failed":
            self._point_latest()


def _make_folder(base: Path, root: str | os.PathLike[str]) -> None:
    """``base`` as a folder (parents created), or an :class:`OutputError` saying why not."""
    existing = next((p for p in (base, *base.parents) if p.exists()), None)
    if existing is not None and not existing.is_dir():
        if existing == Path(root):
            raise OutputError(f"{root}: the results root must be a folder (-o/--output DIR), but this is a file")
        raise OutputError(f"{root}: cannot create the results folder there ({existing} is a file)")
    try:
        base.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{base}: cannot create the results folder ({exc.strerror or exc})") from exc
