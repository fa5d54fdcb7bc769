"""Linking ridge points into one smoothed centreline."""

import numpy as np
import pytest

from _track_scenes import Truth, interior, render, renderer, sine_curve, straight_line
from filwind import UserError
from tracking._link import LinkOptions, link_along, link_centreline
from tracking._ridge import RidgePoints, detect_ridges, sigma_for_width

SHAPE = (256, 256)
SIGMA = sigma_for_width(3.0)


def _points(seed, *, snr=10.0, poly=None):
    poly = sine_curve() if poly is None else poly
    return detect_ridges(render(renderer(snr=snr), poly, rng=np.random.default_rng(seed)),
                         sigma=SIGMA), Truth(poly)


def _spline_error(line, truth):
    sel = interior(line.fit_x, line.fit_y, SHAPE)
    return truth.signed(line.fit_x[sel], line.fit_y[sel])


def test_spline_halves_the_point_error_at_snr10():
    """Issue target <= 0.03 px after the spline (512^2 bench); 256^2 here: <= 0.035 px."""
    raw, fit = [], []
    for seed in (1, 2, 3, 4):
        pts, truth = _points(seed)
        line = link_centreline(pts)
        sel = interior(line.points.x, line.points.y, SHAPE)
        raw.append(truth.signed(line.points.x[sel], line.points.y[sel]))
        fit.append(_spline_error(line, truth))
        assert line.n_rejected <= 5
    rms_raw = np.sqrt(np.mean(np.concatenate(raw) ** 2))
    rms_fit = np.sqrt(np.mean(np.concatenate(fit) ** 2))
    assert rms_fit <= 0.035 and rms_fit <= 0.65 * rms_raw


def test_curvature_correction_lowers_the_noise_free_floor():
    """Bias (sigma^2 + psf^2) kappa / 2 towards the centre of curvature: 0.014 -> < 0.008 px."""
    pts, truth = _points(0, snr=0.0)
    off = link_centreline(pts, options=LinkOptions(knot_px=15, curvature_correction=False))
    on = link_centreline(pts, options=LinkOptions(knot_px=15), psf_px=0.7)
    rms_off = np.sqrt(np.mean(_spline_error(off, truth) ** 2))
    rms_on = np.sqrt(np.mean(_spline_error(on, truth) ** 2))
    assert rms_off >= 0.012 and rms_on <= 0.008


def test_stations_are_ordered_equally_spaced_and_on_the_curve():
    pts, truth = _points(5)
    line = link_centreline(pts, options=LinkOptions(station_px=2.0))
    assert np.all(np.diff(line.s) == pytest.approx(2.0))
    step = np.hypot(np.diff(line.x), np.diff(line.y))
    np.testing.assert_allclose(step, 2.0, rtol=2e-3)  # chords of 2 px arcs (radius >= 41 px)
    assert line.x[0] < line.x[-1]  # runs left to right
    sel = interior(line.x, line.y, SHAPE)
    assert np.abs(truth.signed(line.x[sel], line.y[sel])).max() <= 0.15
    seg = np.hypot(*np.diff(truth.pts, axis=0).T)
    edge = np.ceil(3 * SIGMA)  # no points where the kernels leave the image
    in_view = (truth.pts[1:, 0] >= edge) & (truth.pts[1:, 0] <= SHAPE[1] - 1 - edge)
    assert line.s[-1] == pytest.approx(seg[in_view].sum(), abs=3.0)
    np.testing.assert_allclose(np.median(line.width), np.median(pts.width), rtol=0.02)


def test_gaps_are_bridged_and_far_points_rejected():
    pts, truth = _points(6)
    rng = np.random.default_rng(6)
    gap = (pts.x > 100) & (pts.x < 115)  # a 15 px dropout (occlusion)
    kept = pts.subset(~gap)
    # 30 spurious points: a short parallel streak 6 px away and isolated noise points
    sx = np.r_[np.arange(30.0, 40.0), rng.uniform(0, 255, 20)]
    sy = np.r_[np.interp(np.arange(30.0, 40.0), kept.x, kept.y) + 6.0, rng.uniform(0, 255, 20)]
    n = sx.size
    extra = RidgePoints(sx, sy, np.zeros(n), np.ones(n), np.full(n, 3.0), np.full(n, 500.0),
                        np.full(n, 100.0), "bright", SIGMA, 0.0)
    both = RidgePoints.concatenate([kept, extra], polarity="bright", sigma=SIGMA, threshold=0.0)
    line = link_centreline(both)
    assert line.n_rejected >= n - 2  # spurious points are not in the filament
    assert np.abs(truth.signed(line.points.x, line.points.y)).max() <= 0.5
    inside = (line.x > 100) & (line.x < 115)
    assert inside.sum() >= 3  # the stations run through the gap
    assert np.abs(truth.signed(line.x[inside], line.y[inside])).max() <= 0.3
    # a gap longer than max_gap_px splits the filament: the longer piece is kept
    wide = pts.subset(~((pts.x > 100) & (pts.x < 140)))
    short = link_centreline(wide, options=LinkOptions(max_gap_px=20.0))
    assert short.points.x.min() > 138 or short.points.x.max() < 102


def test_no_filament_gives_none_and_options_are_checked():
    img = renderer(snr=10).add_noise(np.full(SHAPE, 400.0, np.float32),
                                     rng=np.random.default_rng(1))
    assert link_centreline(detect_ridges(img, sigma=SIGMA, polarity="bright")) is None
    with pytest.raises(UserError, match="knot_px"):
        LinkOptions(knot_px=0.0)
    with pytest.raises(UserError, match="min_points"):
        LinkOptions(min_points=2)


def test_long_gap_is_bridged_only_through_hidden_pixels():
    pts, truth = _points(7, poly=straight_line(slope=0.15))
    cut = pts.subset(~((pts.x > 80) & (pts.x < 140)))  # 60 px without points
    assert link_centreline(cut).s[-1] < 150  # not bridged: the longer piece only

    def along_blade(p, q):  # the join lies where a blade edge was masked
        return bool(78 <= min(p[0], q[0]) and max(p[0], q[0]) <= 142)

    line = link_centreline(cut, hidden=along_blade)
    assert line.x[0] < 20 and line.x[-1] > 230  # one filament across the frame
    inside = (line.x > 85) & (line.x < 135)
    assert np.abs(truth.signed(line.x[inside], line.y[inside])).max() <= 0.1
    assert link_centreline(cut, hidden=lambda p, q: False).s[-1] < 150


def test_linking_along_a_prior_equals_the_full_linker():
    """The fast linker (points ordered by a prior 3 px off) gives the full linker's curve."""
    pts, truth = _points(8)
    full = link_centreline(pts)
    prior_x, prior_y = full.x + 2.0, full.y - 2.0  # last frame's curve, moved
    fast = link_along(pts, prior_x, prior_y, band_px=10.0)
    assert fast.points.x.size == full.points.x.size
    np.testing.assert_allclose(fast.x, full.x, atol=1e-9)
    np.testing.assert_allclose(fast.y, full.y, atol=1e-9)
    # noise points off the curve are rejected by the running median of the offsets
    rng = np.random.default_rng(8)
    n = 15
    sx = rng.uniform(20, 235, n)
    sy = np.interp(sx, full.x, full.y) + rng.choice([-1, 1], n) * rng.uniform(3, 8, n)
    extra = RidgePoints(sx, sy, np.zeros(n), np.ones(n), np.full(n, 3.0), np.full(n, 500.0),
                        np.full(n, 100.0), "bright", SIGMA, 0.0)
    both = RidgePoints.concatenate([pts, extra], polarity="bright", sigma=SIGMA, threshold=0.0)
    noisy = link_along(both, prior_x, prior_y, band_px=10.0)
    assert noisy.n_rejected >= n
    assert np.abs(truth.signed(noisy.points.x, noisy.points.y)).max() <= 0.5


def test_linking_along_a_prior_defers_to_the_full_linker_when_the_prediction_fails():
    pts, _ = _points(9)
    full = link_centreline(pts)
    gap = pts.subset(~((pts.x > 100) & (pts.x < 130)))  # a 30 px gap > max_gap_px
    assert link_along(gap, full.x, full.y, band_px=10.0) is None
    far = link_along(pts, full.x, full.y + 15.0, band_px=10.0)  # prior beyond the band
    assert far is None
    twin = RidgePoints.concatenate([pts, pts.shifted(0.0, 4.0)], polarity="bright",
                                   sigma=SIGMA, threshold=0.0)
    assert link_along(twin, full.x, full.y + 2.0, band_px=10.0) is None  # two parallel lines
