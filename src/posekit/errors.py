"""The one exception hierarchy of posekit.

Every error that posekit raises on purpose derives from :class:`PosekitError`, so a caller
can catch the whole family with one ``except PosekitError``.  Messages name the file, the line
(or byte offset) and what was expected, so a user can fix the input without reading code.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path

__all__ = [
    "ArgumentError",
    "ArgumentTypeError",
    "ConfigError",
    "ConvergenceError",
    "DataError",
    "DependencyError",
    "FormatError",
    "OutputError",
    "PosekitError",
    "UsageError",
    "clip_message",
]


class PosekitError(Exception):
    """Base class of every error posekit raises deliberately."""


class FormatError(PosekitError):
    """A file does not follow the format it claims (or that was asked for).

    Parameters
    ----------
    path
        The file being read (``"<stream>"`` for an anonymous stream).
    message
        What was expected and what was found, e.g. ``"expected 3 numbers after ODOM, got 2"``.
    line
        1-based line number, for text formats.
    offset
        0-based byte offset, for binary formats.
    """

    def __init__(
        self,
        path: str | PathLike[str] | None,
        message: str,
        *,
        line: int | None = None,
        offset: int | None = None,
    ) -> None:
        self.path = str(path) if path is not None else "<stream>"
        self.line = line
        self.offset = offset
        self.detail = message
        where = self.path
        if line is not None:
            where += f":{line}"
        if offset is not None:
            where += f" (byte {offset})"
        super().__init__(f"{where}: {message}")


class ConfigError(PosekitError):
    """A configuration value or YAML file is invalid (unknown key, wrong type, out of range)."""


class DataError(PosekitError):
    """Input data are unusable for an algorithm (too few points, NaN poses, size mismatch...)."""


class DependencyError(PosekitError):
    """An optional extra needed for the requested operation is not installed.

    Only raised when the import failed with :class:`ModuleNotFoundError` for the package
    itself; any other import failure is re-raised unchanged so real bugs are not hidden.
    """

    def __init__(self, package: str, extra: str, purpose: str) -> None:
        super().__init__(
            f"{purpose} needs the optional package '{package}': "
            f"install it with  pip install 'posekit[{extra}]'"
        )
        self.package = package
        self.extra = extra


class ConvergenceError(PosekitError):
    """An iterative solver could not produce a usable answer (and a flagged result is impossible)."""


class ArgumentError(PosekitError, ValueError):
    """An argument of a library function is outside its domain: an array of the wrong shape, an
    unknown mode name, a zero quaternion.  Also a :class:`ValueError`, as numpy's own are."""


class ArgumentTypeError(ArgumentError, TypeError):
    """An argument of a library function has a type it cannot take.  Also a :class:`TypeError`."""


class OutputError(PosekitError):
    """Where the results go cannot take them: ``-o`` names a file, a read-only folder, a full disk."""


class UsageError(PosekitError):
    """A command was called with arguments that do not fit together (the CLI exits with 2)."""


def display_path(path: str | PathLike[str] | None) -> str:
    """Path text used in messages (keeps what the user typed, resolves nothing)."""
    return "<stream>" if path is None else str(Path(path))


#: The most characters of a message (and so of any input it quotes) that reach a user or a file.
MESSAGE_LIMIT = 300


def clip_message(text: str, limit: int = MESSAGE_LIMIT) -> str:
    """``text`` cut to about ``limit`` characters: its start and end, and how much was left out
    (a message quoting a 16 MB line of input stays readable)."""
    if len(text) <= limit:
        return text
    tail = min(80, limit // 4)
    head = limit - tail
    return f"{text[:head]} … [{len(text) - head - tail} characters left out] … {text[-tail:]}"
