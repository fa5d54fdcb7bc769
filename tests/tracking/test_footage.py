"""open_footage: sidecar keys, metadata priority, warnings, streaming memory bound."""

import json
import tracemalloc
import warnings

import numpy as np
import pytest
import tifffile

from filwind import UserError
from tracking import DEFAULT_FPS_HZ, ScaleCalibration, open_footage, save_calibration
from tracking.synthetic import hxlink_header


def _folder(path, n=4, shape=(16, 20), dtype=np.uint16, seed=1):
    rng = np.random.default_rng(seed)
    path.mkdir(exist_ok=True)
    frames = [rng.integers(0, 4096, shape, dtype=dtype) for _ in range(n)]
    for i, img in enumerate(frames):
        tifffile.imwrite(path / f"img_{i:04d}.tif", img)
    return frames


def test_without_frame_rate_assume_4000_hz_and_warn(tmp_path):
    _folder(tmp_path)
    with pytest.warns(UserWarning, match="assuming 4000 Hz"):
        seq = open_footage(tmp_path)
    assert seq.fps_hz == DEFAULT_FPS_HZ == 4000.0
    np.testing.assert_allclose(seq.times_s, np.arange(4) / 4000.0)


def test_sidecar_keys_reach_the_sequence(tmp_path):
    _folder(tmp_path)
    (tmp_path / "footage.toml").write_text(
        'fps_hz = 5000.0\nexposure_s = 1e-4\nt0_s = -0.01\ntimestamp = "exposure-start"\n'
        'bit_depth = 12\npixel_size_m = 4.7e-5\nroi_px = [4, 2, 100, 8]\npolarity = "dark"\n'
        'vanes_in_view = false\ncamera = "NAC GX-3"\nnotes = "run 17"\n')
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        seq = open_footage(tmp_path)
    assert seq.fps_hz == 5000.0 and seq.exposure_s == 1e-4 and seq.bit_depth == 12
    # exposure-start stamps are moved to mid-exposure
    assert seq.t0_s == pytest.approx(-0.01 + 0.5e-4, abs=1e-15)
    assert seq[1].t_s == pytest.approx(-0.01 + 0.5e-4 + 1 / 5000, abs=1e-15)
    assert seq.roi == (4, 2, 16, 8)  # clipped to the 20 px wide image
    assert seq.polarity == "dark" and seq.vanes_in_view is False
    assert (seq.camera, seq.notes) == ("NAC GX-3", "run 17")
    assert isinstance(seq.calibration, ScaleCalibration) and seq.calibration.pixel_size_m == 4.7e-5
    json.dumps(seq.describe())  # plain data for summaries


@pytest.mark.parametrize("text, match", [
    ("fps_hz = 4000.0\nframe_rate = 4000\n", "frame_rate: unknown key"),
    ("fps_hz = -4000.0\n", "fps_hz: must be positive"),
    ('polarity = "shiny"\n', "polarity"),
    ("bit_depth = 20\n", "bit_depth"),
    ('pixel_size_m = 1e-4\ncalibration = "c.toml"\n', "not both"),
    ("fps_hz = 4000.0\nroi_px = [100, 0, 5, 5]\n", "roi_px starts outside"),
])
def test_unknown_or_bad_sidecar_keys_are_named(tmp_path, text, match):
    _folder(tmp_path)
    (tmp_path / "footage.toml").write_text(text)
    with pytest.raises(UserError, match=match):
        open_footage(tmp_path)


def test_calibration_file_from_sidecar(tmp_path):
    _folder(tmp_path)
    save_calibration(ScaleCalibration(pixel_size_m=2e-5, origin_px=(10.0, 8.0)), tmp_path / "cal.json")
    (tmp_path / "footage.toml").write_text('fps_hz = 4000.0\ncalibration = "cal.json"\n')
    seq = open_footage(tmp_path)
    np.testing.assert_allclose(seq.calibration.pixels_to_plane([[20.0, 8.0]]), [[2e-4, 0.0]])


def test_sidecar_overrides_header_with_a_warning(tmp_path):
    (tmp_path / "s_bmp.txt").write_text(hxlink_header(top_frame=0, bottom_frame=1, fps_hz=2000.0,
                                                      exposure_s=1e-4))
    import cv2

    for i in range(2):
        cv2.imwrite(str(tmp_path / f"s_{i:08d}.bmp"), np.zeros((8, 8), np.uint8))
    (tmp_path / "footage.toml").write_text("fps_hz = 4000.0\n")
    with pytest.warns(UserWarning, match="overrides 2000"):
        seq = open_footage(tmp_path)
    assert seq.fps_hz == 4000.0
    # an explicit argument beats both
    assert open_footage(tmp_path, fps_hz=1000.0).fps_hz == 1000.0


def test_frames_iterate_lazily_in_bounded_memory(tmp_path):
    shape = (256, 256)
    _folder(tmp_path, n=120, shape=shape)
    (tmp_path / "footage.toml").write_text("fps_hz = 4000.0\n")
    seq = open_footage(tmp_path)
    frame_bytes = shape[0] * shape[1] * 2
    tracemalloc.start()
    total = 0
    for f in seq:
        total += int(f.image[0, 0])
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    # 120 frames = 15.7 MB; streaming keeps at most a couple of frames alive
    assert peak < 4 * frame_bytes, peak


def test_random_access_ranges_and_context_manager(tmp_path):
    frames = _folder(tmp_path, n=10)
    with open_footage(tmp_path, fps_hz=4000.0) as seq:
        assert seq.random_access
        np.testing.assert_array_equal(seq[7].image, frames[7])
        np.testing.assert_array_equal(seq[-1].image, frames[-1])
        assert [f.index for f in seq.iter_frames(start=2, stop=9, step=3)] == [2, 5, 8]
        with pytest.raises(UserError, match="out of range"):
            seq[10]
        with pytest.raises(UserError, match="step"):
            list(seq.iter_frames(step=0))


def test_video_is_sequential_only(tmp_path):
    from tracking.synthetic import FOOTAGE_WRITERS

    w = FOOTAGE_WRITERS["avi"](tmp_path, n_frames=3, fps_hz=4000.0, t0_s=0.0, exposure_s=0.0,
                               shot="s", layout="original")
    for i in range(3):
        w.write(i, np.full((16, 16), 10 * i, np.uint8))
    w.close()
    with pytest.warns(UserWarning, match="container says 25 fps"):
        seq = open_footage(tmp_path / "footage.avi")
    assert not seq.random_access
    with pytest.raises(UserError, match="sequentially"):
        seq[0]
    assert [int(f.image[0, 0]) for f in seq.iter_frames(start=1)] == [10, 20]


def test_msb_aligned_data_is_shifted_down(tmp_path):
    rng = np.random.default_rng(8)
    data = rng.integers(0, 4096, (16, 20), dtype=np.uint16)
    tifffile.imwrite(tmp_path / "f0.tif", data << 4)  # 12-bit data in the top bits
    (tmp_path / "footage.toml").write_text('fps_hz = 4000.0\nbit_depth = 12\nbit_side = "higher"\n')
    seq = open_footage(tmp_path)
    np.testing.assert_array_equal(seq[0].image, data)
    assert seq.bit_depth == 12


def test_per_frame_timestamps_table(tmp_path):
    import pandas as pd

    _folder(tmp_path, n=4)
    times = np.array([0.0, 2.4e-4, 5.1e-4, 7.5e-4])  # auto-exposure: uneven spacing
    pd.DataFrame({"frame": np.arange(4), "t_s": times}).to_csv(tmp_path / "times.csv", index=False)
    side = tmp_path / "footage.toml"
    side.write_text('timestamps = "times.csv"\n')
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the table gives the rate: no default-rate warning
        seq = open_footage(tmp_path)
    np.testing.assert_allclose(seq.times_s, times)
    assert [f.t_s for f in seq] == list(times)
    assert seq.fps_hz == pytest.approx(1 / 2.4e-4)  # the median spacing
    pd.DataFrame({"frame": [0, 1, 2], "t_s": times[:3]}).to_csv(tmp_path / "times.csv", index=False)
    with pytest.raises(UserError, match="one row for each of the 4"):
        open_footage(tmp_path)
    side.write_text('timestamps = "times.csv"\nt0_s = 0.0\n')
    with pytest.raises(UserError, match="not both"):
        open_footage(tmp_path)
