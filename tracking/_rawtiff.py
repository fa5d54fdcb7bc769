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

import struct
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np

__all__ = ["RawLayout", "parse_strips", "read_raw"]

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
    with open(path, "rb") as f:
        layout = parse_strips(f)
        if layout is None:
            return None
        image = np.empty(layout.shape, dtype=layout.dtype)
        f.seek(layout.offset)
        if f.readinto(image.reshape(-1).view(np.uint8)) != image.nbytes:
            return None
    return image if image.dtype.isnative else image.astype(image.dtype.newbyteorder("="))
