"""Following the centreline from frame to frame (``tracking._tracker``): prediction and band."""

import numpy as np

from _track_scenes import render, renderer, straight_line
from tracking._pipeline import TrackOptions
from tracking._tracker import _FrameTracker


def test_a_hard_accelerating_filament_is_followed_with_the_whole_frame_points():
    """Narrow band about the constant-velocity prediction, widened when the filament jerks.

    A sloped line moves across the frame at 0-3 px/frame and reverses at
    once (-3 px/frame: 6 px off the prediction, outside the narrow band),
    twice. Every frame must give the whole-frame path's centreline
    (``predict=False``: every frame searched whole, full linker): the same
    number of points and stations within 0.01 px (the same points, the
    same spline); the narrow band must have been used, and left for the
    full band at the reversals.
    """
    velocity = [0, 1, 2, 3, 3, 3, 3, -3, -3, -3, -3, -1, 0, 0, 0, 3, 3, 3, -3, -3, 0, 0]
    rend = renderer(snr=10)
    rng = np.random.default_rng(61)
    y0 = 100.2 + np.cumsum(velocity)
    frames = [render(rend, straight_line(y0=y, slope=0.12), rng=rng) for y in y0]
    trackers = [_FrameTracker(TrackOptions(predict=p), polarity="bright", shape=frames[0].shape,
                              roi=None, blades=()) for p in (True, False)]
    narrow = 0
    for k, img in enumerate(frames):
        fast, whole = (tr.step(img, k / 4000.0)[1] for tr in trackers)
        narrow += trackers[0].narrow
        assert len(fast.points) == len(whole.points) > 200
        assert fast.s.size == whole.s.size
        np.testing.assert_allclose(fast.x, whole.x, rtol=0, atol=0.01)
        np.testing.assert_allclose(fast.y, whole.y, rtol=0, atol=0.01)
    assert narrow >= len(frames) // 2
    assert trackers[0].n_widened >= 3  # the three reversals


def test_a_reversal_next_to_a_blade_is_searched_about_the_previous_curve():
    """A filament reversing next to a blade is found where the prediction is far off.

    Near a blade the band is widened about the constant-velocity prediction;
    at a reversal of 10 px/frame the prediction is 20 px off (beyond the
    full band) while the previous curve is 10 px away. The frame must then
    be searched about the previous curve and give the whole-frame path's
    centreline (stations within 0.1 px of its curve); searching only about the
    prediction lost the filament in that frame.
    """
    from tracking._vanes import Blade

    blade = Blade(vane=1, pivot_x_px=60.0, pivot_y_px=400.0, hub_px=100.0, tip_px=250.0,
                  half_width_px=6.0, theta0_rad=-np.pi / 2, omega_rad_s=1e-6)
    velocity = [0, 4, 8, 10, 10, 10, -10, -10, -10, 0, 0]
    rend = renderer(snr=10)
    rng = np.random.default_rng(67)
    y0 = 100.2 + np.cumsum(velocity)
    frames = [render(rend, straight_line(y0=y, slope=0.12), rng=rng,
                     vanes=(blade.corners(blade.theta0_rad),)) for y in y0]
    trackers = [_FrameTracker(TrackOptions(predict=p, blades=(blade,)), polarity="bright",
                              shape=frames[0].shape, roi=None, blades=(blade,))
                for p in (True, False)]
    for k, img in enumerate(frames):
        fast, whole = (tr.step(img, k / 4000.0)[1] for tr in trackers)
        assert fast is not None and whole is not None, f"frame {k}"
        assert fast.s[-1] > 0.95 * whole.s[-1], f"frame {k}"
        inner = (fast.x > 20) & (fast.x < 236)  # the ends may differ by a point
        # the two paths' point sets differ next to the blade (outliers), so their splines
        # agree to the spline's noise (0.03 px RMS at SNR 10), not to the digit
        np.testing.assert_allclose(fast.y[inner], np.interp(fast.x[inner], whole.x, whole.y),
                                   rtol=0, atol=0.1, err_msg=f"frame {k}")


def _points_at(x, y):
    from tracking._ridge import RidgePoints
    x, y = np.asarray(x, float), np.asarray(y, float)
    one = np.ones_like(x)
    return RidgePoints(x, y, one, 0 * one, 3 * one, 50 * one, 20 * one, "bright", 1.5, 5.0)


def test_a_chain_step_counts_as_a_gap_only_where_the_band_has_no_points():
    """``_steps_covered``: the narrow band's gap check on the band's points, not the kept ones.

    Kept points every 1 px along x = 0.3 y, but none for y in (10, 16)
    (a 6.3 px step, longer than the 3.8 px limit). Covered: the band also
    holds the points the spline rejected there (0.4 px off the join, as at
    a sharp bend), or one point in the middle (two 3.1 px halves). Not
    covered: the band holds nothing there (a masked piece), points 2 px
    off the join (another line), or one point that leaves 5.2 px empty.
    """
    from tracking._tracker import _steps_covered
    y = np.r_[np.arange(0.0, 11.0), np.arange(16.0, 30.0)]
    kept = _points_at(0.3 * y, y)
    gap_y = np.arange(11.0, 16.0)
    bend = _points_at(np.r_[0.3 * y, 0.3 * gap_y + 0.4], np.r_[y, gap_y])
    assert _steps_covered(bend, bend, 3.8)  # nothing longer than the limit in the band
    assert _steps_covered(kept, bend, 3.8)
    assert not _steps_covered(kept, kept, 3.8)
    assert _steps_covered(kept, _points_at(np.r_[0.3 * y, 3.9], np.r_[y, 13.0]), 3.8)
    off = _points_at(np.r_[0.3 * y, 0.3 * gap_y + 2.0], np.r_[y, gap_y])
    assert not _steps_covered(kept, off, 3.8)
    sparse = _points_at(np.r_[0.3 * y, 3.3], np.r_[y, 11.0])  # leaves 15 - 11 = 5 px empty
    assert not _steps_covered(kept, sparse, 3.8)


def test_the_compiled_gap_check_decides_as_its_numpy_twin():
    """``_steps_covered`` (compiled) equals ``_steps_covered_numpy`` on chains with long steps.

    Random chains along a line with pieces removed, and band points near
    them (some removed too, some off the line): both cases occur, and the
    decisions agree on every one.
    """
    from tracking._tracker import _steps_covered, _steps_covered_numpy
    rng = np.random.default_rng(7)
    got = []
    for _ in range(300):
        t = np.sort(rng.uniform(0.0, 60.0, 80))
        cut = rng.uniform(5.0, 55.0)
        keep = (t < cut) | (t > cut + rng.uniform(0.0, 10.0))
        kept = _points_at(0.5 * t[keep] + rng.normal(0, 0.2, keep.sum()), t[keep])
        band_t = np.r_[t, rng.uniform(0.0, 60.0, 10)]
        band_t = band_t[rng.uniform(size=band_t.size) > 0.3]
        band = _points_at(0.5 * band_t + rng.normal(0, 0.6, band_t.size), band_t)
        limit = rng.uniform(2.0, 5.0)
        want = _steps_covered_numpy(kept, band, limit)
        assert _steps_covered(kept, band, limit) == want
        got.append(want)
    assert 30 < sum(got) < 270  # both outcomes tested


def _coarse_angle_reference(image, blade, guess, span):
    """_coarse_angle's definition: three remaps of the whole float32 frame, numpy.nanmedian."""
    import cv2

    r = np.linspace(blade.hub_px + 2, blade.tip_px - blade.tip_bevel_px - 2, 24)
    cand = guess + np.arange(-span, span + 1e-12, 0.5 * blade.half_width_px / blade.tip_px)
    img = image.astype(np.float32)
    h, w = img.shape

    def sample(offset):
        x = blade.pivot_x_px + r * np.cos(cand)[:, None] - offset * np.sin(cand)[:, None]
        y = blade.pivot_y_px + r * np.sin(cand)[:, None] + offset * np.cos(cand)[:, None]
        ok = (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)
        v = cv2.remap(img, x.astype(np.float32), y.astype(np.float32), cv2.INTER_LINEAR)
        return np.where(ok, v, np.nan)

    off = 2.0 * blade.half_width_px + 3.0
    diff = np.abs(sample(0.0) - 0.5 * (sample(off) + sample(-off)))
    seen = np.isfinite(diff).any(axis=1)
    if not seen.any():
        return guess
    score = np.full(cand.size, -np.inf)
    score[seen] = np.nanmedian(diff[seen], axis=1)
    return float(cand[int(np.argmax(score))])


def test_coarse_angle_is_its_definition_and_finds_the_blade():
    """The blade's angle from a guess 8 deg off (within two search steps, 1.3 deg: 6 px at
    the tip, the blade pass's search range), and the same angle as the definition (one remap
    of the pixels covered instead of three of the frame), also for blades partly or wholly
    out of view."""
    from tracking._tracker import _coarse_angle
    from tracking._vanes import Blade

    blade = Blade(vane=1, pivot_x_px=128.0, pivot_y_px=330.0, hub_px=60.0, tip_px=260.0,
                  half_width_px=6.0, tip_bevel_px=20.0, omega_rad_s=30.0)
    rend = renderer(snr=10)
    rng = np.random.default_rng(76)
    span = np.radians(20.0)
    for theta in np.radians([-90.0, -60.0, -130.0, -20.0, 10.0, 100.0]):  # the last two: out
        img = render(rend, straight_line(y0=60.0, slope=0.05), rng=rng,
                     vanes=(blade.corners(theta),))
        for guess in (theta + np.radians(8.0), theta - np.radians(8.0)):
            got = _coarse_angle(img, blade, guess, span)
            assert got == _coarse_angle_reference(img, blade, guess, span)
            if np.sin(theta) < -0.5:  # mostly in view
                assert abs(got - theta) <= 2 * 0.5 * blade.half_width_px / blade.tip_px
