"""The direct TIFF reader against tifffile, and its fallback for every other layout."""

import struct

import numpy as np
import pytest
import tifffile

from tracking._rawtiff import parse_strips, read_raw
from tracking._readers import _decode_image, _probe_image


def _image(dtype, shape=(37, 53), seed=0):
    hi = 255 if dtype == np.uint8 else 65535
    return np.random.default_rng(seed).integers(0, hi + 1, shape).astype(dtype)


def _strip_tiff(path, image, order, strip_order):
    """A hand-made classic TIFF with one strip per row half, stored in `strip_order`."""
    rows = image.shape[0] // 2
    strips = [image[:rows], image[rows:]]
    data = [strips[k].astype(image.dtype.newbyteorder(order)).tobytes() for k in strip_order]
    n_tags, head = 9, 8
    first = head + 2 + 12 * n_tags + 4 + 16  # two LONG arrays of 2 after the IFD
    offsets, pos = [0, 0], first
    for k, blob in zip(strip_order, data):
        offsets[k], pos = pos, pos + len(blob)
    counts = [len(s.astype(image.dtype).tobytes()) for s in strips]
    arr = head + 2 + 12 * n_tags + 4
    short = lambda tag, v: struct.pack(order + "HHIHH", tag, 3, 1, v, 0)  # noqa: E731
    ifd = b"".join([short(256, image.shape[1]), short(257, image.shape[0]),
                    short(258, 8 * image.itemsize), short(259, 1), short(262, 1),
                    struct.pack(order + "HHII", 273, 4, 2, arr), short(277, 1), short(278, rows),
                    struct.pack(order + "HHII", 279, 4, 2, arr + 8)])
    blob = ((b"II" if order == "<" else b"MM") + struct.pack(order + "HI", 42, head)
            + struct.pack(order + "H", n_tags) + ifd + struct.pack(order + "I", 0)
            + struct.pack(order + "2I", *offsets) + struct.pack(order + "2I", *counts)
            + b"".join(data))
    path.write_bytes(blob)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
@pytest.mark.parametrize("order", ["<", ">"])
@pytest.mark.parametrize("rows_per_strip", [None, 5])
def test_direct_read_equals_tifffile(tmp_path, dtype, order, rows_per_strip):
    img = _image(dtype)
    path = tmp_path / "f.tif"
    tifffile.imwrite(path, img, byteorder=order, rowsperstrip=rows_per_strip)
    with open(path, "rb") as f:
        assert parse_strips(f) is not None  # the direct path is taken
    raw = read_raw(path)
    assert raw.dtype == np.dtype(dtype) and raw.dtype.isnative
    np.testing.assert_array_equal(raw, tifffile.imread(path))
    assert _probe_image(path) == (img.shape, np.dtype(dtype))


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
@pytest.mark.parametrize("order", ["<", ">"])
def test_hand_made_strips_contiguous_read_scattered_fall_back(tmp_path, dtype, order):
    img = _image(dtype, shape=(20, 9), seed=1)
    for strip_order, direct in (((0, 1), True), ((1, 0), False)):
        path = tmp_path / f"s{strip_order[0]}.tif"
        _strip_tiff(path, img, order, strip_order)
        with open(path, "rb") as f:
            assert (parse_strips(f) is not None) == direct
        ref = tifffile.imread(path)
        np.testing.assert_array_equal(ref, img)
        image, reason = _decode_image(path)
        assert reason is None
        np.testing.assert_array_equal(image, ref)


@pytest.mark.parametrize("kind", ["zlib", "predictor", "rgb", "float32", "int16", "bigtiff",
                                  "tiled", "truncated"])
def test_other_layouts_fall_back_to_tifffile(tmp_path, kind):
    img = _image(np.uint16, shape=(32, 48), seed=2)
    path = tmp_path / "f.tif"
    kw = {"zlib": dict(compression="zlib"),
          "predictor": dict(compression="zlib", predictor=True),
          "bigtiff": dict(bigtiff=True), "tiled": dict(tile=(16, 16))}.get(kind, {})
    data = {"rgb": np.repeat(img[..., None] // 257, 3, axis=2).astype(np.uint8),
            "float32": img.astype(np.float32), "int16": (img // 2).astype(np.int16)}.get(kind, img)
    tifffile.imwrite(path, data, **kw)
    if kind == "truncated":
        path.write_bytes(path.read_bytes()[:-100])
    with open(path, "rb") as f:
        assert parse_strips(f) is None
    assert read_raw(path) is None
    image, reason = _decode_image(path)
    if kind == "truncated":
        assert reason is not None and reason.startswith("corrupt")
    else:
        assert reason is None
        np.testing.assert_array_equal(image, tifffile.imread(path, key=0))


def test_not_a_tiff_is_refused(tmp_path):
    path = tmp_path / "f.tif"
    path.write_bytes(b"P5 not a tiff at all")
    with open(path, "rb") as f:
        assert parse_strips(f) is None
    assert isinstance(_probe_image(path), str)


def test_reader_reusing_a_proven_layout_reads_what_read_raw_reads(tmp_path, monkeypatch):
    """A sequence with one layout, then files that differ where the parser looks, or are short.

    Every file: RawReader.read / probe give read_raw's / parse_strips' answer
    (the proof of the previous file is reused only where it holds).
    """
    from tracking import _rawtiff
    from tracking._rawtiff import RawReader

    paths = []
    for k in range(4):  # the same layout: the proof is reused
        paths.append(tmp_path / f"a{k}.tif")
        tifffile.imwrite(paths[-1], _image(np.uint8, seed=k))
    paths.append(tmp_path / "wide.tif")  # another size: the header differs
    tifffile.imwrite(paths[-1], _image(np.uint8, shape=(37, 54), seed=9))
    paths.append(tmp_path / "big_endian.tif")
    tifffile.imwrite(paths[-1], _image(np.uint16, seed=3), byteorder=">")
    paths.append(tmp_path / "zlib.tif")  # not a direct layout: None
    tifffile.imwrite(paths[-1], _image(np.uint16, seed=4), compression="zlib")
    paths.append(tmp_path / "b0.tif")
    tifffile.imwrite(paths[-1], _image(np.uint8, seed=5))
    paths.append(tmp_path / "truncated.tif")  # the proven header, the pixels cut short
    paths[-1].write_bytes(paths[-2].read_bytes()[:-100])
    paths.append(tmp_path / "b1.tif")
    tifffile.imwrite(paths[-1], _image(np.uint8, seed=6))
    scattered = tmp_path / "scattered.tif"
    _strip_tiff(scattered, _image(np.uint8, shape=(20, 9), seed=7), "<", (1, 0))
    paths.append(scattered)
    parses = []
    monkeypatch.setattr(_rawtiff, "parse_strips",
                        lambda f: parses.append(1) or parse_strips(f))
    reader = RawReader()
    for path in paths[:4]:
        reader.read(path)
    assert len(parses) == 1  # the first file proved the layout of the next three
    reader = RawReader()
    for path in paths:
        ref, got = read_raw(path), reader.read(path)
        assert (ref is None) == (got is None), path.name
        if ref is not None:
            assert got.dtype == ref.dtype and got.dtype.isnative
            np.testing.assert_array_equal(got, ref)
    probe = RawReader()
    for path in paths:
        with open(path, "rb") as f:
            assert probe.probe(path) == parse_strips(f), path.name
    assert reader._proof is None  # the last file is not a direct layout: no proof kept
