"""LZF compression (the codec inside PCD ``DATA binary_compressed``), in pure Python + numpy.

LZF (Marc Lehmann's liblzf) is a byte-oriented LZ77 variant.  The compressed stream is a
sequence of tokens, each starting with a control byte ``c``:

* ``c < 32``: a *literal run* of ``c + 1`` bytes that follow the control byte;
* otherwise a *back-reference*: length ``(c >> 5) + 2`` (when ``c >> 5 == 7`` one more
  byte is added to the length), distance ``((c & 31) << 8) + next_byte + 1`` back from the
  current end of the output.  A reference may overlap the bytes it produces (distance
  smaller than length), which repeats the last ``distance`` bytes.

The reference decoder walks the tokens and copies whole slices (never byte by byte): about
0.3 µs a token, 0.25–0.3 s for a 640×480 Kinect cloud (≈ 5 MB, 720 k tokens).  Large blocks
go through :mod:`posekit.io._lzf_deflate` instead: numpy finds the tokens and re-encodes them
as one DEFLATE block, and the standard library's zlib does the copies in C.  The encoder
finds, for every position, the nearest earlier position holding the same three bytes with one
vectorised sort and then walks only the matches, emitting the literals between them in
32-byte runs.
Both check their input: a corrupt stream raises :class:`~posekit.errors.FormatError` with the
byte offset of the bad token.

When the optional C binding ``python-lzf`` (module ``lzf``) is installed, :func:`lzf_decompress`
and :func:`lzf_compress` use it (about 50× faster); the pure-Python codec stays the reference,
is used otherwise, and always produces the error message for a stream the binding rejects.
Tests run both against each other.  Without the binding :func:`lzf_compress` runs
:func:`hash_compress_kernel` compiled by numba (liblzf's hash-table parse; 5 MB in ~15 ms);
the pure-Python encoder works in 1 MiB segments, so its memory stays bounded on any cloud.

Hostile input: :func:`lzf_decompress` refuses, before allocating, a declared size above
:data:`MAX_EXPANSION` × the compressed size (no LZF stream expands more) or above
:func:`posekit.util.limits.max_decompressed_bytes`.
"""

from __future__ import annotations

from bisect import bisect_left
from os import PathLike
from typing import Any

import numpy as np

from posekit.errors import ArgumentError, FormatError
from posekit.io._lzf_deflate import decompress_via_deflate
from posekit.util.limits import max_decompressed_bytes

__all__ = [
    "MAX_OFFSET",
    "MAX_REF_LENGTH",
    "accelerated_backend",
    "hash_compress_kernel",
    "lzf_compress",
    "lzf_compress_python",
    "lzf_decompress",
    "lzf_decompress_python",
    "set_decoder",
]

_VECTORISED_MIN_SIZE = 65536  # below this the token loop is as fast as the numpy set-up
MAX_LITERAL = 32
MAX_OFFSET = 8192  # largest back-reference distance (13 bits + 1)
MAX_REF_LENGTH = 264  # 7 + 255 + 2


def _load_backend() -> Any:
    try:
        import lzf  # python-lzf, optional C accelerator
    except ModuleNotFoundError:
        return None
    if not (hasattr(lzf, "decompress") and hasattr(lzf, "compress")):
        return None  # an unrelated module called ``lzf`` (e.g. the lzf-python file codec)
    return lzf


_BACKEND = _load_backend()


def accelerated_backend() -> str | None:
    """Name of the C accelerator in use (``"python-lzf"``) or None for pure Python."""
    return None if _BACKEND is None or _MODE != "auto" else "python-lzf"


_MODE = "auto"
_MODES = ("auto", "numpy", "python")


def set_decoder(mode: str) -> str:
    """Choose the decoder process-wide (benchmarks, tests); returns the previous choice.

    ``"auto"``: python-lzf if installed, else numpy + zlib, else the token loop;
    ``"numpy"``: never python-lzf; ``"python"``: only the reference token loop.
    """
    global _MODE
    if mode not in _MODES:
        raise ArgumentError(f"decoder mode must be one of {_MODES}, got {mode!r}")
    previous, _MODE = _MODE, mode
    return previous


def lzf_decompress(data: bytes | bytearray | memoryview, expected_size: int, *,
                   path: str | PathLike[str] | None = None, base_offset: int = 0,
                   accelerated: bool = True) -> bytes:
    """Decompress an LZF stream that must expand to exactly ``expected_size`` bytes.

    Order of attempts: python-lzf when installed (and ``accelerated``); then, for blocks of
    64 KiB and more, the numpy + zlib re-encoding of :mod:`posekit.io._lzf_deflate`; then the
    token-by-token reference :func:`lzf_decompress_python`, which also produces the error
    message (with byte offset) whenever a faster path rejects the stream.
    """
    _check_expansion(data, expected_size, path, base_offset)
    if accelerated and _MODE == "auto" and _BACKEND is not None and expected_size > 0 and len(data) > 0:
        try:
            result = _BACKEND.decompress(bytes(data), expected_size)
        except ValueError:  # python-lzf: "error in compressed data"
            result = None
        if result is not None and len(result) == expected_size:
            return result
        # fall through: the pure decoder raises a FormatError that says where the stream breaks
    if _MODE != "python" and expected_size >= _VECTORISED_MIN_SIZE:
        fast = decompress_via_deflate(bytes(data), expected_size)
        if fast is not None:
            return fast
    return lzf_decompress_python(data, expected_size, path=path, base_offset=base_offset)


#: The most an LZF stream can expand: a 3-byte back-reference yields 264 bytes.
MAX_EXPANSION = 88


def _check_expansion(data: bytes | bytearray | memoryview, expected_size: int, path: str | PathLike[str] | None,
                     base_offset: int) -> None:
    """Refuse, before allocating, an expected size the stream cannot reach or the limit forbids."""
    if expected_size < 0:
        raise FormatError(path, f"LZF block declares a negative size {expected_size}", offset=base_offset)
    possible = MAX_EXPANSION * len(data) + MAX_LITERAL
    if expected_size > possible:
        raise FormatError(path, f"LZF block of {len(data)} bytes declares {expected_size} uncompressed bytes; "
                                f"LZF expands at most {MAX_EXPANSION}x ({possible} bytes)", offset=base_offset)
    limit = max_decompressed_bytes()
    if expected_size > limit:
        raise FormatError(path, f"LZF block declares {expected_size} uncompressed bytes, more than the limit "
                                f"{limit} (POSEKIT_MAX_DECOMPRESSED_BYTES)", offset=base_offset)


def lzf_decompress_python(data: bytes | bytearray | memoryview, expected_size: int, *,
                          path: str | PathLike[str] | None = None, base_offset: int = 0) -> bytes:
    """Decompress an LZF stream that must expand to exactly ``expected_size`` bytes (pure Python).

    Parameters
    ----------
    data
        The compressed bytes.
    expected_size
        Size of the decompressed data (PCD stores it in the block header).
    path, base_offset
        Used in error messages: the file and the file offset of ``data[0]``, so a reported
        offset points into the file.

    Raises
    ------
    FormatError
        A literal run or reference runs past the end of the input, a reference points
        before the start of the output, or the output size differs from ``expected_size``.
    """
    src = bytes(data)
    n = len(src)
    out = bytearray(expected_size)
    ip = 0
    op = 0
    while ip < n:
        ctrl = src[ip]
        if ctrl < 32:
            length = ctrl + 1
            end = ip + 1 + length
            if end > n:
                raise FormatError(path, f"LZF literal run of {length} bytes at token byte {ip} runs past the end "
                                        f"of the {n}-byte compressed block", offset=base_offset + ip)
            if op + length > expected_size:
                raise FormatError(path, f"LZF data expand beyond the declared uncompressed size {expected_size}",
                                  offset=base_offset + ip)
            out[op:op + length] = src[ip + 1:end]
            op += length
            ip = end
            continue
        length = ctrl >> 5
        token = ip
        ip += 1
        if length == 7:
            if ip >= n:
                raise FormatError(path, "LZF back-reference is cut off by the end of the compressed block",
                                  offset=base_offset + token)
            length += src[ip]
            ip += 1
        if ip >= n:
            raise FormatError(path, "LZF back-reference is cut off by the end of the compressed block",
                              offset=base_offset + token)
        distance = ((ctrl & 31) << 8) + src[ip] + 1
        ip += 1
        length += 2
        ref = op - distance
        if ref < 0:
            raise FormatError(path, f"corrupt LZF back-reference: distance {distance} reaches before the start "
                                    f"of the output (only {op} bytes decoded)", offset=base_offset + token)
        if op + length > expected_size:
            raise FormatError(path, f"LZF data expand beyond the declared uncompressed size {expected_size}",
                              offset=base_offset + token)
        if distance >= length:
            out[op:op + length] = out[ref:ref + length]
        else:  # overlapping copy: repeat the last `distance` bytes
            pattern = out[ref:op]
            out[op:op + length] = (pattern * (length // distance + 1))[:length]
        op += length
    if op != expected_size:
        raise FormatError(path, f"LZF data expand to {op} bytes, but the header declares {expected_size}",
                          offset=base_offset + n)
    return bytes(out)


def _previous_same_triple(a: np.ndarray) -> np.ndarray:
    """For each position i, the nearest j < i with a[j:j+3] == a[i:i+3] (or -1)."""
    m = a.size - 2
    prev = np.full(max(m, 0), -1, dtype=np.int64)
    if m <= 1:
        return prev
    key = (a[:-2].astype(np.int64) << 16) | (a[1:-1].astype(np.int64) << 8) | a[2:].astype(np.int64)
    # one sort of (key, position) pairs packed in int64: equal keys end up adjacent, by position
    packed = np.sort(key * m + np.arange(m, dtype=np.int64))
    keys, order = np.divmod(packed, m)
    same = keys[1:] == keys[:-1]
    prev[order[1:][same]] = order[:-1][same]
    return prev


def lzf_compress(data: bytes | bytearray | memoryview, *, accelerated: bool = True) -> bytes:
    """Compress ``data`` into an LZF stream.

    python-lzf when installed; else the numba-compiled hash compressor (numba is a core
    dependency; linear time, memory of the output plus a 512 KiB table); else (numba does not
    import, or ``set_decoder("python")``) the pure-Python reference :func:`lzf_compress_python`.
    """
    if accelerated and _MODE == "auto" and _BACKEND is not None and len(data) > 0:
        # python-lzf returns None when the data do not shrink; allow the LZF worst case
        result = _BACKEND.compress(bytes(data), len(data) + len(data) // 32 + 16)
        if result is not None:
            return result
    kernel = _compiled_compressor() if accelerated and _MODE != "python" else None
    if kernel is not None and len(data) > 0:
        src = np.frombuffer(bytes(data), dtype=np.uint8)
        out = np.empty(len(src) + len(src) // MAX_LITERAL + 16, dtype=np.uint8)
        used = kernel(src, out, np.full(1 << _HASH_BITS, -1, dtype=np.int64))
        return out[:used].tobytes()
    return lzf_compress_python(data)


_HASH_BITS = 16
_COMPILED: Any = None


def _compiled_compressor() -> Any:
    """:func:`hash_compress_kernel` compiled by numba, or None when numba does not import."""
    global _COMPILED
    if _COMPILED is None:
        try:
            import numba
        except ImportError:  # a broken numba install: the pure-Python codec still works
            _COMPILED = False
        else:
            _COMPILED = numba.njit(cache=True, nogil=True)(hash_compress_kernel)
    return _COMPILED or None


def hash_compress_kernel(src: np.ndarray, out: np.ndarray, table: np.ndarray) -> int:
    """LZF-compress ``src`` (uint8) into ``out``; returns the bytes written (liblzf's greedy parse).

    ``table`` (int64, ``2**16`` entries, -1 filled) maps a hash of three bytes to the last position
    they were seen at; a candidate is used when its three bytes really match and it lies within the
    8 KiB window, then extended up to 264 bytes.  ``out`` must hold ``n + n // 32 + 16`` bytes
    (the worst case: all literals).  Written for numba (:func:`lzf_compress` compiles it); it
    runs as plain Python too, slowly, and must decode to ``src`` with :func:`lzf_decompress`.
    """
    n = src.shape[0]
    ip = 0
    op = 0
    lit = 0
    shift = 32 - _HASH_BITS
    while ip + 2 < n:
        value = (np.int64(src[ip]) << 16) | (np.int64(src[ip + 1]) << 8) | np.int64(src[ip + 2])
        h = ((value * 2654435761) & 0xFFFFFFFF) >> shift
        ref = table[h]
        table[h] = ip
        if ref >= 0 and ip - ref <= MAX_OFFSET and src[ref] == src[ip] and src[ref + 1] == src[ip + 1] \
                and src[ref + 2] == src[ip + 2]:
            while lit < ip:  # pending literals, in runs of at most 32
                run = min(MAX_LITERAL, ip - lit)
                out[op] = run - 1
                out[op + 1:op + 1 + run] = src[lit:lit + run]
                op += run + 1
                lit += run
            limit = min(MAX_REF_LENGTH, n - ip)
            length = 3
            while length < limit and src[ref + length] == src[ip + length]:
                length += 1
            distance = ip - ref - 1
            code = length - 2
            if code < 7:
                out[op] = (code << 5) | (distance >> 8)
                op += 1
            else:
                out[op] = 0xE0 | (distance >> 8)
                out[op + 1] = code - 7
                op += 2
            out[op] = distance & 0xFF
            op += 1
            ip += length
            lit = ip
        else:
            ip += 1
    while lit < n:
        run = min(MAX_LITERAL, n - lit)
        out[op] = run - 1
        out[op + 1:op + 1 + run] = src[lit:lit + run]
        op += run + 1
        lit += run
    return op


def _match_length(src: bytes, i: int, j: int, limit: int) -> int:
    """Length of the common prefix of ``src[i:]`` and ``src[j:]`` (≥ 3 known), at most ``limit``."""
    if src[i:i + limit] == src[j:j + limit]:
        return limit
    if src[i:i + 8] != src[j:j + 8]:
        k = 3
        while src[i + k] == src[j + k]:
            k += 1
        return k
    lo, hi = 8, limit  # prefix lo matches, prefix hi does not
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if src[i:i + mid] == src[j:j + mid]:
            lo = mid
        else:
            hi = mid
    return lo


#: Input bytes compressed at a time by :func:`lzf_compress_python` (bounds its memory).
COMPRESS_SEGMENT = 1 << 20


def lzf_compress_python(data: bytes | bytearray | memoryview) -> bytes:
    """Compress ``data`` into an LZF stream that :func:`lzf_decompress` (and liblzf) can read.

    The input is compressed in segments of :data:`COMPRESS_SEGMENT` bytes whose streams are
    concatenated (an LZF back-reference is relative to the output position, so the joined
    stream decodes to the joined input): time is linear in the size and memory is bounded by
    the segment (about 60 bytes per segment byte), whatever the size of the cloud.  A
    reference never crosses a segment boundary, which costs a few bytes per MiB.
    """
    view = memoryview(bytes(data))
    if len(view) <= COMPRESS_SEGMENT:
        return _compress_segment(bytes(view))
    return b"".join(_compress_segment(bytes(view[k:k + COMPRESS_SEGMENT]))
                    for k in range(0, len(view), COMPRESS_SEGMENT))


def _compress_segment(data: bytes) -> bytes:
    """One LZF stream for ``data`` (see :func:`lzf_compress_python`).

    Greedy parse: at each position the nearest earlier occurrence of the next three bytes
    (within the 8 KiB window) is extended as far as it matches (up to 264 bytes); match
    candidates for every position are found at once with numpy, so the Python loop only
    visits the matches it emits (and compares bytes slices, never single bytes in bulk).  The result is a valid LZF stream with a ratio close to
    liblzf's on point-cloud data.
    """
    src = bytes(data)
    n = len(src)
    if n == 0:
        return b""
    a = np.frombuffer(src, dtype=np.uint8)
    prev = _previous_same_triple(a)
    positions = np.arange(prev.size, dtype=np.int64)
    usable = (prev >= 0) & (positions - prev <= MAX_OFFSET)
    match_positions = np.flatnonzero(usable)
    match_prev = prev[match_positions]
    mpos = match_positions.tolist()
    mref = match_prev.tolist()
    out = bytearray()
    lit_start = 0
    count = len(mpos)
    k = 0
    ip = 0
    while k < count:
        i = mpos[k]
        if i < ip:  # inside the previous match: jump to the first candidate at or after ip
            k = bisect_left(mpos, ip, k)
            continue
        while lit_start < i:  # literals before the match, in runs of at most 32
            chunk = min(MAX_LITERAL, i - lit_start)
            out.append(chunk - 1)
            out += src[lit_start:lit_start + chunk]
            lit_start += chunk
        j = mref[k]
        length = _match_length(src, i, j, min(MAX_REF_LENGTH, n - i))
        if length < 3:  # only near the end of the data
            k += 1
            continue
        distance = i - j - 1
        code = length - 2
        if code < 7:
            out.append((code << 5) | (distance >> 8))
        else:
            out.append(0xE0 | (distance >> 8))
            out.append(code - 7)
        out.append(distance & 0xFF)
        ip = i + length
        lit_start = ip
        k += 1
    while lit_start < n:
        chunk = min(MAX_LITERAL, n - lit_start)
        out.append(chunk - 1)
        out += src[lit_start:lit_start + chunk]
        lit_start += chunk
    return bytes(out)
