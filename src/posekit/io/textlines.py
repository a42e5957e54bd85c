"""Shared helpers for line-oriented text formats (CARMEN, DP-SLAM, Mines, g2o, TUM...).

Three pieces, usable separately:

:func:`open_binary`
    Opens a file for reading and transparently decompresses ``.gz`` / ``.bz2``; reports the
    *compressed* bytes consumed, so a progress bar over the file size is exact.
:func:`iter_line_chunks`
    Streams a file as :class:`LineChunk` objects (a list of ``bytes`` lines plus the 1-based
    number of the first one), a few MiB at a time, so huge logs never sit in memory whole.
    A cut-off compressed stream or an unreadable file becomes a :class:`~posekit.errors.FormatError`.
:class:`TokenBatch`
    Collects the numeric tokens of many lines and converts them to one float64 array in a
    single numpy call (no per-number Python loop).  When a token is not a number, the slow
    path finds it and raises a ``FormatError`` naming the file, the line and the field.

Example
-------
::

    batch = TokenBatch(path)
    for chunk in iter_line_chunks(path, progress=progress):
        for line_no, line in chunk.numbered():
            tokens = line.split()
            batch.add(line_no, tokens[1:4], fields=("x", "y", "theta"), label="ODOM")
    xyt = batch.floats().reshape(-1, 3)

The scalar helpers :func:`to_float` and :func:`to_int` give the same messages for single values.
"""

from __future__ import annotations

import bz2
import gzip
import io
import logging
import os
import re
import zlib
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np

from posekit.errors import FormatError
from posekit.util.limits import max_decompressed_bytes, require_regular_file
from posekit.util.progress import Progress, report

__all__ = [
    "DEFAULT_CHUNK_BYTES",
    "TRUNCATED_LAST_LINE",
    "CompressedReader",
    "LineChunk",
    "TokenBatch",
    "iter_line_chunks",
    "open_binary",
    "parse_last_line",
    "to_float",
    "to_int",
]

DEFAULT_CHUNK_BYTES = 2 << 20

#: Key under which readers count a final line the file ends in the middle of (see
#: :attr:`LineChunk.unterminated_last`) when they drop it instead of raising.
TRUNCATED_LAST_LINE = "truncated last line"

_log = logging.getLogger(__name__)


def parse_last_line(parse: Callable[[], list], truncated_tail: str, skipped: dict) -> list:
    """Parse a final line the file ends inside of, with the readers' shared policy.

    ``parse()`` parses that line (raising :class:`FormatError` when it is incomplete).  With
    ``truncated_tail="error"`` the error is re-raised saying the file looks cut off; otherwise the
    line is dropped with a warning and counted in ``skipped[TRUNCATED_LAST_LINE]``.
    """
    try:
        return parse()
    except FormatError as exc:
        if truncated_tail == "error":
            raise FormatError(exc.path, f"{exc.detail} (the file ends inside this line: cut off?)",
                              line=exc.line) from exc
        skipped[TRUNCATED_LAST_LINE] += 1
        _log.warning("%s:%s: the file ends inside this line (%s); dropped it", exc.path, exc.line, exc.detail)
        return []


#: How a :class:`TokenBatch` names the tokens of one line in messages.
FieldNames = Sequence[str] | Callable[[int], str] | None


class CompressedReader(io.RawIOBase):
    """A readable binary stream over a plain, gzip or bzip2 file.

    ``compressed_position`` is how many bytes of the file on disk have been consumed,
    ``size`` the file size: together they drive a progress bar.

    Parameters
    ----------
    path
        The file; ``.gz`` and ``.bz2`` endings (any case) select decompression.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        super().__init__()
        self.path = Path(path)
        require_regular_file(self.path, verb="open")
        try:
            self._raw: BinaryIO = open(self.path, "rb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise FormatError(self.path, f"cannot open file ({exc.strerror or exc})") from exc
        self.size = os.fstat(self._raw.fileno()).st_size
        name = self.path.name.lower()
        self._stream: BinaryIO
        self.compression: str | None
        if name.endswith(".gz"):
            self._stream = gzip.GzipFile(fileobj=self._raw, mode="rb")  # type: ignore[assignment]
            self.compression = "gzip"
        elif name.endswith(".bz2"):
            self._stream = bz2.BZ2File(self._raw, mode="rb")  # type: ignore[assignment]
            self.compression = "bzip2"
        else:
            self._stream = self._raw
            self.compression = None
        self.decompressed_position = 0
        self.limit = max_decompressed_bytes() if self.compression else None

    @property
    def compressed_position(self) -> int:
        return self._raw.tell() if not self._raw.closed else self.size

    def readable(self) -> bool:
        return True

    def read(self, size: int = -1) -> bytes:
        """Up to ``size`` decompressed bytes; a broken compressed stream raises FormatError."""
        try:
            data = self._stream.read(size)
        except EOFError as exc:
            raise FormatError(self.path, f"{self.compression} stream is cut off after "
                                         f"{self.decompressed_position} decompressed bytes "
                                         f"(expected the end-of-stream marker)",
                              offset=self.compressed_position) from exc
        except (OSError, zlib.error) as exc:  # corrupt gzip/bz2 data (BadGzipFile, "Invalid data stream")
            raise FormatError(self.path, f"{self.compression or 'file'} data cannot be read after "
                                         f"{self.decompressed_position} bytes ({exc})",
                              offset=self.compressed_position) from exc
        self.decompressed_position += len(data)
        if self.limit is not None and self.decompressed_position > self.limit:
            raise FormatError(self.path, f"{self.compression} stream decompresses to more than {self.limit} bytes "
                                         "(the limit POSEKIT_MAX_DECOMPRESSED_BYTES guards against compression "
                                         "bombs; raise it for a larger legitimate file)",
                              offset=self.compressed_position)
        return data

    def readinto(self, buffer: bytearray | memoryview) -> int:  # type: ignore[override]
        """Fill ``buffer`` (what :class:`io.BufferedReader` and text wrappers call)."""
        view = memoryview(buffer).cast("B")
        data = self.read(len(view))
        view[:len(data)] = data
        return len(data)

    def close(self) -> None:
        if not self.closed:
            try:
                if self._stream is not self._raw:
                    self._stream.close()
            finally:
                self._raw.close()
        super().close()


def open_binary(path: str | os.PathLike[str]) -> CompressedReader:
    """Open ``path`` for binary reading, decompressing ``.gz``/``.bz2`` on the fly.

    Use as a context manager; errors are :class:`~posekit.errors.FormatError`.  Only regular
    files are opened, and a compressed stream may decompress to at most
    :func:`posekit.util.limits.max_decompressed_bytes`.
    """
    return CompressedReader(path)


@dataclass(frozen=True)
class LineChunk:
    """Consecutive lines of a file.

    Attributes
    ----------
    first_line
        1-based line number of ``lines[0]``.
    lines
        The lines as ``bytes`` without their ``\\n`` (a trailing ``\\r`` is removed too).
    unterminated_last
        True when ``lines[-1]`` is the file's final line and no newline ended it -- the
        typical sign of a file cut off while it was being written or copied.
    """

    first_line: int
    lines: list[bytes]
    unterminated_last: bool = False

    def numbered(self) -> Iterator[tuple[int, bytes]]:
        """``(line_number, line)`` pairs."""
        return zip(range(self.first_line, self.first_line + len(self.lines)), self.lines)


def iter_line_chunks(path: str | os.PathLike[str], *, chunk_bytes: int = DEFAULT_CHUNK_BYTES,
                     progress: Progress | None = None) -> Iterator[LineChunk]:
    """Stream the lines of a (possibly compressed) text file in chunks of about ``chunk_bytes``.

    Parameters
    ----------
    path
        Plain, ``.gz`` or ``.bz2`` file.
    chunk_bytes
        Decompressed bytes read per chunk; memory use stays about three times this (the
        next chunk is read ahead in a helper thread while the current one is parsed).
    progress
        Receives ``(compressed bytes consumed, file size)`` after every chunk.

    Raises
    ------
    FormatError
        The file cannot be opened, or its compressed stream is cut off or corrupt (the
        message gives the line reached).
    """
    line_no = 1
    # One block is read (and decompressed, which releases the GIL) in a helper thread while
    # the caller parses the previous one.
    with open_binary(path) as reader, ThreadPoolExecutor(1, thread_name_prefix="posekit-read") as pool:
        pending = b""

        def read_block() -> tuple[bytes, int]:
            return reader.read(chunk_bytes), reader.compressed_position

        ahead = pool.submit(read_block)
        while True:
            try:
                block, position = ahead.result()
            except FormatError as exc:
                reached = line_no + pending.count(b"\n")
                raise FormatError(exc.path, f"{exc.detail}; reading stopped in line {reached}",
                                  offset=exc.offset) from exc
            if not block:
                break
            ahead = pool.submit(read_block)
            data = pending + block
            cut = data.rfind(b"\n")
            if cut < 0:
                pending = data
                continue
            pending = data[cut + 1:]
            report(progress, position, reader.size)
            for first, lines in _split_blank_runs(data[:cut], line_no):
                yield LineChunk(first, lines)
            line_no += data.count(b"\n", 0, cut) + 1
        report(progress, reader.size, reader.size)
        if pending:
            yield LineChunk(line_no, [pending.rstrip(b"\r")], unterminated_last=True)


#: A stretch of blank lines (at least 64 whitespace bytes from one newline to another) is skipped
#: without a line object per line.
_BLANK_RUN = re.compile(rb"\n[\n\r \t]{64,}\n")  # one character class: linear and fast in ``re``


def _split_blank_runs(data: bytes, first_line: int) -> Iterator[tuple[int, list[bytes]]]:
    """``(first line number, lines)`` of ``data`` (no final newline), long runs of blank lines left out.

    A file of millions of blank lines (a compressed one is tiny) would otherwise cost one Python
    object and one parser step per line; readers ignore blank lines anyway.
    """
    start, line_no = 0, first_line
    for match in _BLANK_RUN.finditer(data):
        lines = _lines(data[start:match.start()])
        yield line_no, lines
        line_no += len(lines) + data.count(b"\n", match.start() + 1, match.end())
        start = match.end()
    yield line_no, _lines(data[start:])


def _lines(data: bytes) -> list[bytes]:
    lines = data.split(b"\n")
    if b"\r" in data:
        lines = [ln.rstrip(b"\r") for ln in lines]
    return lines


def _describe(token: bytes | str) -> str:
    text = token.decode("utf-8", "replace") if isinstance(token, bytes) else token
    return repr(text if len(text) <= 40 else text[:37] + "...")


def to_float(token: bytes | str, path: str | os.PathLike[str] | None, line: int | None, what: str) -> float:
    """``float(token)`` or a FormatError ``"expected a number for <what>, got 'abc'"``."""
    try:
        return float(token)
    except ValueError:
        raise FormatError(path, f"expected a number for {what}, got {_describe(token)}", line=line) from None


def to_int(token: bytes | str, path: str | os.PathLike[str] | None, line: int | None, what: str) -> int:
    """``int(token)`` or a FormatError ``"expected an integer for <what>, got '1.5'"``."""
    try:
        return int(token)
    except ValueError:
        raise FormatError(path, f"expected an integer for {what}, got {_describe(token)}", line=line) from None


class TokenBatch:
    """Numeric tokens from many lines, converted to float64 in one vectorised call.

    Parameters
    ----------
    path
        File named in error messages.

    Notes
    -----
    ``numpy.array(list_of_bytes, dtype=float64)`` parses in C; it accepts what Python's
    ``float`` accepts (``nan``, ``inf``, exponents).  Only when it fails does the batch walk
    the tokens in Python to find the culprit.
    """

    def __init__(self, path: str | os.PathLike[str] | None) -> None:
        self.path = path
        self.tokens: list[bytes] = []
        self._starts: list[int] = []
        self._lines: list[int] = []
        self._labels: list[str] = []
        self._fields: list[FieldNames] = []

    def __len__(self) -> int:
        return len(self.tokens)

    @property
    def line_numbers(self) -> list[int]:
        """The line number of every ``add`` call, in order."""
        return self._lines

    def add(self, line: int, tokens: Sequence[bytes], *, label: str = "",
            fields: FieldNames = None) -> None:
        """Queue ``tokens`` (from ``line``) for conversion.

        ``label`` (e.g. ``"FLASER"``) and ``fields`` only shape the error message: a name per
        token, a function ``k -> name`` (cheap for long lines), or ``None`` for "value k+1".
        """
        self._starts.append(len(self.tokens))
        self._lines.append(line)
        self._labels.append(label)
        self._fields.append(fields)
        self.tokens.extend(tokens)

    def floats(self) -> np.ndarray:
        """All queued tokens as a flat float64 array (in the order added).

        Raises
        ------
        FormatError
            Naming the line, the field and the offending token.
        """
        try:
            return np.array(self.tokens, dtype=np.float64)
        except ValueError:
            pass
        for index, token in enumerate(self.tokens):
            try:
                float(token)
            except ValueError:
                row = int(np.searchsorted(self._starts, index, side="right")) - 1
                k = index - self._starts[row]
                names = self._fields[row]
                if callable(names):
                    field = names(k)
                elif names is not None and k < len(names):
                    field = names[k]
                else:
                    field = f"value {k + 1}"
                label = f" of {self._labels[row]}" if self._labels[row] else ""
                raise FormatError(self.path, f"expected a number for {field}{label}, got {_describe(token)}",
                                  line=self._lines[row]) from None
        raise FormatError(self.path, "numbers could not be converted")  # pragma: no cover - unreachable
