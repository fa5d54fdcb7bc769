"""A direct reader for the simplest TIFF layout: one uncompressed grey page.

High-speed cameras and ``filwind synth`` write each frame as a classic TIFF
whose first page holds uncompressed 8- or 16-bit grey pixels in contiguous
strips. For those files the pixels are one block of bytes at a known offset,
and reading them directly costs a header parse and one ``readinto``
(about 0.02 ms for 512 x 512 px, against 0.2-0.5 ms through ``tifffile``).

:func:`parse_strips` accepts a file only when it can prove that layout from
the first IFD; for anything else (BigTIFF, compression, a predictor, tiles,
colour or several samples, floating point or signed samples, WhiteIsZero,
bit-reversed fill order, a non-default orientation, strips that are not one
contiguous block, a file shorter than its pixel data) it returns ``None``
and the caller decodes with ``tifffile``, which also reports damaged files.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np

__all__ = ["RawLayout", "RawReader", "parse_strips", "read_raw"]

#: TIFF field type -> (struct code, size in bytes) for the integer types a
#: layout tag may use (BYTE, SHORT, LONG)
_TYPES = {1: ("B", 1), 3: ("H", 2), 4: ("I", 4)}
#: tags and the only values this reader accepts when they are present
_REQUIRED = {259: (1,),  # Compression: none
             262: (1,),  # PhotometricInterpretation: BlackIsZero
             277: (1,),  # SamplesPerPixel
             266: (1,),  # FillOrder: MSB first
             274: (1,),  # Orientation: top-left
             284: (1,),  # PlanarConfiguration: chunky
             317: (1,),  # Predictor: none
             339: (1,)}  # SampleFormat: unsigned integer
#: tags whose presence alone rules the direct read out (tiles, extra samples)
_REFUSED = (322, 323, 324, 325, 338)


@dataclass(frozen=True)
class RawLayout:
    """Where the pixels of a provably simple TIFF page are.

    Attributes
    ----------
    shape : tuple of int
        ``(height, width)`` [px].
    dtype : numpy.dtype
        ``uint8`` or ``uint16`` in the file's byte order.
    offset : int
        File offset of the first pixel byte.
    """

    shape: tuple[int, int]
    dtype: np.dtype
    offset: int


def _values(f: BinaryIO, order: str, entry: bytes) -> tuple[int, ...] | None:
    """The integer values of one 12-byte IFD entry (``None`` for other types)."""
    _, typ, count = struct.unpack(order + "HHI", entry[:8])
    if typ not in _TYPES or count == 0:
        return None
    code, size = _TYPES[typ]
    if count * size <= 4:
        data = entry[8:8 + count * size]
    else:
        f.seek(struct.unpack(order + "I", entry[8:12])[0])
        data = f.read(count * size)
        if len(data) < count * size:
            return None
    return struct.unpack(f"{order}{count}{code}", data)


def _tags(f: BinaryIO) -> tuple[str, dict[int, tuple[int, ...] | None]] | None:
    """Byte order and the tags of the first IFD of a classic TIFF, else ``None``."""
    head = f.read(8)
    if len(head) < 8 or head[:2] not in (b"II", b"MM"):
        return None
    order = "<" if head[:2] == b"II" else ">"
    magic, ifd = struct.unpack(order + "HI", head[2:])
    if magic != 42:  # 43 is BigTIFF
        return None
    f.seek(ifd)
    raw = f.read(2)
    if len(raw) < 2:
        return None
    n = struct.unpack(order + "H", raw)[0]
    entries = f.read(12 * n)
    if len(entries) < 12 * n:
        return None
    tags = {}
    for k in range(n):
        entry = entries[12 * k:12 * k + 12]
        tags[struct.unpack(order + "H", entry[:2])[0]] = _values(f, order, entry)
    return order, tags


def parse_strips(f: BinaryIO) -> RawLayout | None:
    """Layout of the first page of an open TIFF file when it is provably simple.

    Parameters
    ----------
    f : binary file
        Positioned anywhere; read from the start.

    Returns
    -------
    RawLayout or None
        ``None`` unless the first page is uncompressed 8/16-bit unsigned grey
        (BlackIsZero, one sample, no predictor, default fill order and
        orientation) stored in strips that form one contiguous block of
        exactly ``height * width * bytes`` bytes lying inside the file.
    """
    f.seek(0)
    found = _tags(f)
    if found is None:
        return None
    order, tags = found
    if any(t in tags for t in _REFUSED):
        return None
    if 262 not in tags or any(tags.get(t, ok) != ok for t, ok in _REQUIRED.items()):
        return None
    width, height, bits = (tags.get(t) for t in (256, 257, 258))
    offsets, counts = tags.get(273), tags.get(279)
    if (width is None or height is None or bits is None or offsets is None or counts is None
            or len(width) != 1 or len(height) != 1 or len(bits) != 1
            or bits[0] not in (8, 16) or len(offsets) != len(counts)):
        return None
    shape = (height[0], width[0])
    nbytes = shape[0] * shape[1] * bits[0] // 8
    if nbytes == 0 or sum(counts) != nbytes:
        return None
    if any(o + c != o2 for o, c, o2 in zip(offsets[:-1], counts[:-1], offsets[1:])):
        return None
    f.seek(0, 2)
    if offsets[0] + nbytes > f.tell():
        return None
    dtype = np.dtype(np.uint8) if bits[0] == 8 else np.dtype(order + "u2")
    return RawLayout(shape=shape, dtype=dtype, offset=offsets[0])


def read_raw(path: str | Path) -> np.ndarray | None:
    """The pixels of a provably simple TIFF (native byte order), else ``None``.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    ndarray or None
        Shape ``(height, width)``, ``uint8`` or ``uint16``; ``None`` when
        :func:`parse_strips` does not accept the file (decode it otherwise).
    """
    return _read_parsed(path, parse_strips)


def _read_parsed(path: str | Path, parse: Callable[[BinaryIO], RawLayout | None]
                 ) -> np.ndarray | None:
    """The pixels at the layout `parse` finds in the file (native byte order), else ``None``."""
    with open(path, "rb") as f:
        layout = parse(f)
        if layout is None:
            return None
        image = np.empty(layout.shape, dtype=layout.dtype)
        f.seek(layout.offset)
        if f.readinto(image.reshape(-1).view(np.uint8)) != image.nbytes:
            return None
    return _native(image)


class _Recorder:
    """A binary file that notes the byte ranges read from it (for :class:`RawReader`)."""

    def __init__(self, f: BinaryIO) -> None:
        self._f = f
        self.ranges: list[tuple[int, int]] = []

    def read(self, n: int = -1) -> bytes:
        pos = self._f.tell()
        data = self._f.read(n)
        self.ranges.append((pos, pos + len(data)))
        return data

    def seek(self, offset: int, whence: int = 0) -> int:
        return self._f.seek(offset, whence)

    def tell(self) -> int:
        return self._f.tell()


class RawReader:
    """:func:`read_raw` for a sequence of files that share one layout, one system call each.

    :func:`parse_strips` decides from the bytes it reads (the header, the
    IFD entries, the integer arrays they point to) and from the file being
    long enough. When all of those bytes lie before the pixel data, the
    next file whose bytes at the same places are equal has the same layout:
    its header block and pixels are read together (one ``os.preadv``), the
    recorded bytes compared, and only a file that differs there (or is too
    short) is parsed again. The result is :func:`read_raw`'s for every file.
    """

    def __init__(self) -> None:
        #: (layout, the byte ranges the parse read, the file's first ``offset`` bytes)
        self._proof: tuple[RawLayout, list[tuple[int, int]], bytes] | None = None

    def read(self, path: str | Path) -> np.ndarray | None:
        """The pixels of a provably simple TIFF (native byte order), else ``None``."""
        if self._proof is not None:
            image = self._read_proven(path)
            if image is not None:
                return image
        return _read_parsed(path, self._parse)

    def probe(self, path: str | Path) -> RawLayout | None:
        """:func:`parse_strips` of the file at `path` (its header block only, when proven)."""
        if self._proof is not None:
            layout, ranges, head = self._proof
            fd = os.open(path, os.O_RDONLY)
            try:
                block = os.pread(fd, layout.offset, 0)
                size = os.fstat(fd).st_size
            finally:
                os.close(fd)
            if size >= layout.offset + _nbytes(layout) and _same(block, head, ranges):
                return layout
        with open(path, "rb") as f:
            return self._parse(f)

    def _parse(self, f: BinaryIO) -> RawLayout | None:
        """:func:`parse_strips`, keeping the proof for the next files when it allows one."""
        rec = _Recorder(f)
        layout = parse_strips(rec)
        self._proof = None
        if layout is not None and hasattr(os, "preadv") and all(
                b <= layout.offset for _, b in rec.ranges):
            f.seek(0)
            self._proof = (layout, rec.ranges, f.read(layout.offset))
        return layout

    def _read_proven(self, path: str | Path) -> np.ndarray | None:
        layout, ranges, head = self._proof
        image = np.empty(layout.shape, dtype=layout.dtype)
        block = bytearray(layout.offset)
        fd = os.open(path, os.O_RDONLY)
        try:
            n = os.preadv(fd, [block, image.reshape(-1).view(np.uint8)], 0)
        finally:
            os.close(fd)
        if n != layout.offset + image.nbytes or not _same(block, head, ranges):
            return None
        return _native(image)


def _nbytes(layout: RawLayout) -> int:
    return layout.shape[0] * layout.shape[1] * layout.dtype.itemsize


def _same(block: bytes | bytearray, head: bytes, ranges: list[tuple[int, int]]) -> bool:
    """Whether `block` equals `head` at every byte range of `ranges`."""
    return all(block[a:b] == head[a:b] for a, b in ranges)


def _native(image: np.ndarray) -> np.ndarray:
    return image if image.dtype.isnative else image.astype(image.dtype.newbyteorder("="))
