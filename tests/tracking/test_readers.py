"""Frame readers: every format round-trips, HXLink headers, natural sort, damaged files."""

import warnings

import cv2
import numpy as np
import pytest
import tifffile

from filwind import UserError
from tracking import open_footage, parse_hxlink_header
from tracking._readers import READERS, detect_reader, natural_key
from tracking.synthetic import FOOTAGE_WRITERS, hxlink_header

SHAPE = (24, 40)


def _frames(dtype, n=5, seed=0):
    rng = np.random.default_rng(seed)
    top = np.iinfo(dtype).max
    return [rng.integers(0, top + 1, SHAPE, dtype=dtype) for _ in range(n)]


def _read_all(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        seq = open_footage(path, **kw)
    return seq, [f for f in seq]


@pytest.mark.parametrize("suffix,dtype", [(".tif", np.uint16), (".tif", np.uint8),
                                          (".png", np.uint16), (".png", np.uint8),
                                          (".bmp", np.uint8)])
def test_image_folder_round_trip_is_pixel_exact(tmp_path, suffix, dtype):
    frames = _frames(dtype)
    for i, img in enumerate(frames):
        path = tmp_path / f"f{i:03d}{suffix}"
        if suffix == ".tif":
            tifffile.imwrite(path, img)
        else:
            assert cv2.imwrite(str(path), img)
    seq, got = _read_all(tmp_path)
    assert seq.format == "folder" and seq.shape == SHAPE and seq.dtype == dtype
    assert seq.bit_depth == 8 * np.dtype(dtype).itemsize
    for f, img in zip(got, frames):
        assert f.status == "ok"
        np.testing.assert_array_equal(f.image, img)


def test_jpeg_folder_reads_lossy_frames(tmp_path):
    img = np.tile(np.linspace(0, 255, SHAPE[1]).astype(np.uint8), (SHAPE[0], 1))
    cv2.imwrite(str(tmp_path / "a1.jpg"), img, [cv2.IMWRITE_JPEG_QUALITY, 95])
    seq, got = _read_all(tmp_path)
    assert got[0].status == "ok" and got[0].image.dtype == np.uint8
    assert np.abs(got[0].image.astype(int) - img).max() <= 4  # JPEG q95 on a smooth ramp


@pytest.mark.parametrize("fmt", ["tiff", "png", "tiff-stack", "avi", "hxlink"])
def test_our_writers_round_trip(tmp_path, fmt):
    writer_cls = FOOTAGE_WRITERS[fmt]
    dtype = np.uint8 if writer_cls.max_bits == 8 or fmt == "png" else np.uint16
    frames = _frames(dtype, n=6, seed=3)
    writer = writer_cls(tmp_path, n_frames=len(frames), fps_hz=4000.0, t0_s=-0.001,
                        exposure_s=1e-4, shot="s42", layout="original")
    for i, img in enumerate(frames):
        writer.write(i, img)
    name = writer.close()
    path = tmp_path if name == "." else tmp_path / name
    seq, got = _read_all(path, fps_hz=None if fmt == "hxlink" else 4000.0)
    assert seq.format == {"tiff": "folder", "png": "folder", "avi": "video"}.get(fmt, fmt)
    assert len(seq) == len(frames)
    for f, img in zip(got, frames):
        assert f.status == "ok", f.reason
        np.testing.assert_array_equal(f.image, img)  # lossless: FFV1, BMP, PNG, TIFF
    if fmt == "hxlink":
        assert seq.fps_hz == 4000.0 and seq.t0_s == pytest.approx(-0.001, abs=1e-12)
        assert seq.exposure_s == pytest.approx(1e-4)


def test_tiff_stack_imagej_frame_interval(tmp_path):
    stack = np.stack(_frames(np.uint16, n=4))
    tifffile.imwrite(tmp_path / "s.tif", stack, imagej=True, metadata={"finterval": 1 / 5000})
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the rate is known: no default-rate warning
        seq = open_footage(tmp_path / "s.tif")
    assert seq.fps_hz == pytest.approx(5000.0)
    np.testing.assert_array_equal(seq[2].image, stack[2])


def test_natural_sort_and_non_images_listed(tmp_path):
    for name in ["frame10.png", "frame2.png", "frame1.png"]:
        cv2.imwrite(str(tmp_path / name), np.full(SHAPE, int(name[5:-4]), np.uint8))
    (tmp_path / "notes.txt").write_text("shot log")
    (tmp_path / ".DS_Store").write_bytes(b"\0")
    (tmp_path / "sub").mkdir()
    assert sorted(["frame10", "frame2", "Frame1"], key=natural_key) == ["Frame1", "frame2", "frame10"]
    seq, got = _read_all(tmp_path)
    ok = [f for f in got if f.status == "ok"]
    assert [f.source for f in ok] == ["frame1.png", "frame2.png", "frame10.png"]
    assert [int(f.image[0, 0]) for f in ok] == [1, 2, 10]
    # frames 3..9 are missing from the numbering: dropped, keeping the frame clock
    assert len(seq) == 10 and [f.status for f in got].count("dropped") == 7
    assert got[9].t_s == pytest.approx(9 / 4000)
    assert dict(seq.skipped) == {"notes.txt": "not an image", ".DS_Store": "hidden file", "sub": "folder"}


def test_corrupt_and_truncated_frames_are_reported_and_skipped(tmp_path):
    good = _frames(np.uint16, n=4)
    for i, img in enumerate(good):
        tifffile.imwrite(tmp_path / f"f{i}.tif", img)
    cv2.imwrite(str(tmp_path / "f4.png"), good[0].astype(np.uint16))
    raw = (tmp_path / "f4.png").read_bytes()
    (tmp_path / "f4.png").write_bytes(raw[: len(raw) // 2])           # truncated PNG
    data = (tmp_path / "f1.tif").read_bytes()
    (tmp_path / "f1.tif").write_bytes(data[:200])                      # truncated TIFF
    (tmp_path / "f5.tif").write_bytes(b"not a tiff at all")             # garbage
    seq, got = _read_all(tmp_path)
    status = {f.source: (f.status, f.reason) for f in got}
    assert status["f0.tif"][0] == "ok" and status["f2.tif"][0] == "ok" and status["f3.tif"][0] == "ok"
    for bad in ("f1.tif", "f4.png", "f5.tif"):
        assert status[bad][0] == "corrupt" and status[bad][1], bad
    np.testing.assert_array_equal(got[3].image, good[3])
    eight = tmp_path / "eight"
    eight.mkdir()
    for i, suffix in ((0, ".bmp"), (1, ".bmp"), (2, ".jpg")):            # truncated BMP, JPEG
        cv2.imwrite(str(eight / f"g{i}{suffix}"), (good[i] >> 8).astype(np.uint8))
        if i:
            raw = (eight / f"g{i}{suffix}").read_bytes()
            (eight / f"g{i}{suffix}").write_bytes(raw[: len(raw) // 2])
    _, got = _read_all(eight)
    assert [f.status for f in got] == ["ok", "corrupt", "corrupt"]


def test_mixed_sizes_or_depths_name_the_first_offender(tmp_path):
    tifffile.imwrite(tmp_path / "a1.tif", np.zeros(SHAPE, np.uint16))
    tifffile.imwrite(tmp_path / "a2.tif", np.zeros(SHAPE, np.uint16))
    tifffile.imwrite(tmp_path / "a3.tif", np.zeros((10, 10), np.uint16))
    tifffile.imwrite(tmp_path / "a4.tif", np.zeros((10, 10), np.uint16))
    with pytest.raises(UserError, match=r"a3\.tif.*differs from 40 x 24 px of a1\.tif"):
        open_footage(tmp_path)
    for p in tmp_path.iterdir():
        p.unlink()
    tifffile.imwrite(tmp_path / "b1.tif", np.zeros(SHAPE, np.uint16))
    tifffile.imwrite(tmp_path / "b2.tif", np.zeros(SHAPE, np.uint8))
    with pytest.raises(UserError, match=r"b2\.tif.*bit depth differs"):
        open_footage(tmp_path)


def test_empty_or_imageless_folder_and_missing_path(tmp_path):
    with pytest.raises(UserError, match="no image files"):
        open_footage(tmp_path)
    (tmp_path / "readme.md").write_text("x")
    with pytest.raises(UserError, match="no image files"):
        open_footage(tmp_path)
    with pytest.raises(UserError, match="not found"):
        open_footage(tmp_path / "nope.avi")
    with pytest.raises(UserError, match="unknown footage type"):
        open_footage(tmp_path / "readme.md")


def test_absurdly_large_frames_are_refused(tmp_path):
    tifffile.imwrite(tmp_path / "big.tif", np.zeros((64, 64), np.uint8))
    with pytest.raises(UserError, match="exceeds the limit of 1000 pixels"):
        open_footage(tmp_path, max_pixels=1000)


ORIGINAL = """[Camera Information]
Camera Type: GX-3
Frames: 21
Record Rate: 4000
ShutterSpeed: 4000k(19.1us)
TriggerSelect: CENTER
[File Information]
Top Frame,-10,00000000,-0.002500
Bottom Frame,+10,00000020,+0.002500
"""

BATCHCONV2 = """[HEADER]
Type: GX-8
TopFrame: 700
BottomFrame: 719
Frame_Rate: 2500
Frame_SRC_Rate: 2500
Shutter_SRC_Speed: 200k
[CONV_PARAM]
BEGIN_TIME=+0.280000
END_TIME=+0.340000
"""


def test_hxlink_original_layout(tmp_path):
    path = tmp_path / "s_bmp.txt"
    path.write_text(ORIGINAL)
    h = parse_hxlink_header(path)
    assert h["layout"] == "original" and h["trigger"] == "CENTER"
    assert (h["top_frame"], h["bottom_frame"], h["fps_hz"]) == (-10, 10, 4000.0)
    assert h["t_top_s"] == pytest.approx(-0.0025, abs=1e-15)
    assert h["exposure_s"] == pytest.approx(19.1e-6)
    # without a rate line the rate comes from the rows (printed to 1 us), snapped to whole Hz
    rows = "Top Frame,+700,00000000,+0.100000\nBottom Frame,+1699,00000999,+0.242714\n"
    text = ORIGINAL.replace("Record Rate: 4000\n", "").replace("4000k(19.1us)", "OPEN(19.1us)")
    path.write_text(text.split("Top Frame")[0] + rows)
    h = parse_hxlink_header(path)
    assert 999 / (0.242714 - 0.1) != 7000.0  # the rows alone give 7000.014 Hz
    assert (h["top_frame"], h["fps_hz"]) == (700, 7000.0)
    assert h["t_top_s"] == pytest.approx(0.1, abs=1e-15) and h["exposure_s"] == pytest.approx(19.1e-6)


def test_hxlink_batchconv2_layout_ignores_template_times(tmp_path):
    path = tmp_path / "s_bmp.txt"
    path.write_text(BATCHCONV2)
    h = parse_hxlink_header(path)
    assert h["layout"] == "batchconv2" and h["camera"] == "GX-8"
    assert (h["top_frame"], h["bottom_frame"], h["fps_hz"]) == (700, 719, 2500.0)
    assert h["t_top_s"] == pytest.approx(0.28)          # frame / rate, not BEGIN_TIME
    assert h["exposure_s"] == pytest.approx(1 / 200000)
    path.write_text(BATCHCONV2.replace("TopFrame: 700\n", ""))
    with pytest.raises(UserError, match="TopFrame"):
        parse_hxlink_header(path)


@pytest.mark.parametrize("layout", ["original", "batchconv2"])
def test_hxlink_folder_times_from_frame_numbers(tmp_path, layout):
    (tmp_path / "shot7_bmp.txt").write_text(
        hxlink_header(top_frame=-3, bottom_frame=2, fps_hz=2000.0, exposure_s=5e-5, layout=layout))
    frames = _frames(np.uint8, n=6, seed=9)
    for i, img in enumerate(frames):
        if i != 4:  # frame number +1 was not exported: dropped
            cv2.imwrite(str(tmp_path / f"shot7_{i:08d}.bmp"), img)
    cv2.imwrite(str(tmp_path / "other_00000000.bmp"), frames[0])
    assert detect_reader(tmp_path) == "hxlink"
    seq, got = _read_all(tmp_path)
    assert seq.fps_hz == 2000.0 and len(seq) == 6
    np.testing.assert_allclose(seq.times_s, np.arange(-3, 3) / 2000.0, atol=1e-15)
    assert [f.status for f in got] == ["ok"] * 4 + ["dropped", "ok"]
    np.testing.assert_array_equal(got[5].image, frames[5])
    assert ("other_00000000.bmp", "image of another shot than 'shot7'") in seq.skipped


def test_registry_lists_every_reader():
    assert set(READERS) == {"folder", "tiff-stack", "video", "hxlink"}


def test_hxlink_files_numbered_by_header_frame_numbers(tmp_path):
    (tmp_path / "s9_bmp.txt").write_text(BATCHCONV2)  # frames 700..719 at 2500 Hz
    frames = _frames(np.uint8, n=20, seed=4)
    for k, img in enumerate(frames):
        if k not in (0, 7):  # frame 700 (the first) and 707 were not exported
            cv2.imwrite(str(tmp_path / f"s9_{700 + k:08d}.bmp"), img)
    seq, got = _read_all(tmp_path)
    assert len(seq) == 20 and seq.t0_s == pytest.approx(0.28)
    assert [k for k, f in enumerate(got) if f.status == "dropped"] == [0, 7]
    np.testing.assert_array_equal(got[8].image, frames[8])
    assert got[8].t_s == pytest.approx(708 / 2500)


def test_mp4_is_read_sequentially(tmp_path):
    path = tmp_path / "clip.mp4"
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, (64, 48), isColor=False)
    ramp = np.tile(np.linspace(20, 230, 64).astype(np.uint8), (48, 1))
    for _ in range(4):
        vw.write(ramp)
    vw.release()
    seq, got = _read_all(path)
    assert seq.format == "video" and len(seq) == 4 and seq.shape == (48, 64)
    assert all(f.status == "ok" for f in got)
    assert np.abs(got[2].image.astype(int) - ramp).mean() < 3  # lossy MPEG-4 on a smooth ramp


def test_sparse_numbering_is_not_a_flood_of_dropped_frames(tmp_path):
    for n in (1, 2, 900_000):
        cv2.imwrite(str(tmp_path / f"img{n}.png"), np.full(SHAPE, n % 256, np.uint8))
    with pytest.warns(UserWarning, match="too sparse"):
        seq = open_footage(tmp_path, fps_hz=4000.0)
    assert len(seq) == 3 and [f.status for f in seq] == ["ok"] * 3
