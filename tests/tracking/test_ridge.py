"""Steger ridge points against rendered ground truth (tracking.synthetic)."""

import math

import numpy as np
import pytest
from scipy import stats

from _track_scenes import Truth, interior, render, renderer, sine_curve, straight_line
from filwind import UserError
from tracking._ridge import (DETECTORS, correct_edge_bias, detect_ridges, edge_bias,
                             integrated_kernels, sigma_for_width, _responses)
from tracking.synthetic import Optics, Renderer, SceneGeometry

SHAPE = (256, 256)
SIGMA = sigma_for_width(3.0)


def _errors(poly, rend, seeds, *, sigma=SIGMA, **kw):
    truth = Truth(poly)
    errs, comp, fracs = [], [], []
    for seed in seeds:
        pts = detect_ridges(render(rend, poly, rng=np.random.default_rng(seed)), sigma=sigma, **kw)
        sel = interior(pts.x, pts.y, SHAPE)
        errs.append(truth.signed(pts.x[sel], pts.y[sel]))
        comp.append(truth.completeness(pts.x, pts.y, region=(12, 12, 243, 243)))
        fracs.append(pts.y[sel] % 1.0)
    return np.concatenate(errs), min(comp), np.concatenate(fracs), pts


def test_kernels_sum_and_differentiate_exactly():
    k0, k1, k2 = integrated_kernels(1.4)
    assert abs(k0.sum() - 1) < 1e-6 and abs(k2.sum()) < 1e-6
    np.testing.assert_allclose(k1, -k1[::-1], atol=1e-7)
    yy, xx = np.mgrid[0:64, 0:64].astype(np.float32)
    # constant level: no second-derivative leak (sampled 4-sigma kernels leak ~0.4)
    r = _responses(np.full((64, 64), 1000, np.float32), 1.4)
    assert np.abs(r[3][20:44, 20:44]).max() < 2e-3
    # quadratic 0.1 x^2 + 0.05 y: r_xx = 0.2, r_y = 0.05, r_xy = 0 (pixel integration is exact
    # for quadratics up to the box variance, which only shifts r)
    r = _responses((0.1 * (xx - 32) ** 2 + 0.05 * yy).astype(np.float32), 1.4)
    np.testing.assert_allclose(r[3][20:44, 20:44], 0.2, rtol=2e-3)
    np.testing.assert_allclose(r[2][20:44, 20:44], 0.05, rtol=2e-3)
    assert np.abs(r[4][20:44, 20:44]).max() < 1e-3


def test_sigma_rule_and_bad_input():
    assert sigma_for_width(3.0) == pytest.approx(3 / (2 * math.sqrt(3)) + 0.5)
    assert sigma_for_width(3.0, blur_px=8.0) == pytest.approx(11 / (2 * math.sqrt(3)) + 0.5)
    with pytest.raises(UserError, match="width_px"):
        sigma_for_width(0.0)
    with pytest.raises(UserError, match="polarity"):
        detect_ridges(np.zeros((16, 16)), sigma=1.0, polarity="grey")


def test_snr10_curved_line_accuracy_and_completeness():
    """Target (512^2 bench): RMS <= 0.06 px per point; here 256^2, 3 seeds, same bound."""
    err, comp, _, pts = _errors(sine_curve(), renderer(snr=10), (1, 2, 3))
    assert np.sqrt(np.mean(err ** 2)) <= 0.06
    assert abs(err.mean()) <= 0.01
    assert comp >= 0.99
    assert pts.polarity == "bright"  # chosen automatically


def _physical_line(y0, *, size=128, oversample=8):
    """Noise-free straight line with the PSF applied *before* pixel integration.

    The Renderer is run on an `oversample`-times finer grid (width, PSF scaled)
    and block-averaged, as a camera integrates the optical image over each
    pixel. (At native resolution the Renderer blurs the already pixel-averaged
    coverage, which leaves a +-0.016 px phase-dependent error of its own.)
    """
    s = oversample
    rend = Renderer((size * s, size * s), width_px=3.0 * s, optics=Optics(psf_sigma_px=0.7 * s),
                    bit_depth=16)
    yy = (y0 + 0.5) * s - 0.5
    line = np.array([[-20.0, yy], [size * s + 20.0, yy]])
    img = rend.clean(lambda t: SceneGeometry(filaments=(line,)), 0.0)
    return img.reshape(size, s, size, s).mean(axis=(1, 3))


def test_noise_free_floor_and_no_pixel_locking():
    # noise-free: a straight line swept through all sub-pixel phases; the cubic
    # Taylor-residual correction keeps every phase within 0.005 px (0.027 without it)
    worst = 0.0
    for y0 in 50.0 + np.linspace(0, 1, 11)[:-1]:
        pts = detect_ridges(_physical_line(y0), sigma=SIGMA)
        sel = (pts.x > 12) & (pts.x < 115)
        assert sel.sum() >= 100  # also on the pixel boundary (y0 = 50.5)
        worst = max(worst, np.abs(pts.y[sel] - y0).max())
    assert worst <= 0.005
    # noisy gently sloped line: fractional positions uniform (KS), errors independent of phase
    poly = straight_line(slope=0.13)
    err, _, frac, _ = _errors(poly, renderer(snr=10), range(4))
    assert stats.kstest(frac, "uniform").pvalue > 0.01
    bins = np.digitize(frac, np.linspace(0, 1, 6)[1:-1])
    means = np.array([err[bins == b].mean() for b in range(5)])
    assert np.abs(means).max() <= 0.015


def test_dark_filament_detected_automatically():
    rend = renderer(snr=10, polarity="dark", background=1800.0)
    err, comp, _, pts = _errors(sine_curve(), rend, (4, 5))
    assert pts.polarity == "dark"
    assert np.sqrt(np.mean(err ** 2)) <= 0.06 and comp >= 0.99


def test_background_gradient_does_not_bias():
    err, comp, _, _ = _errors(sine_curve(), renderer(snr=10, gradient=(2.0, 1.0)), (1, 2))
    assert np.sqrt(np.mean(err ** 2)) <= 0.06 and abs(err.mean()) <= 0.01 and comp >= 0.99


def test_eight_bit_matches_sixteen_bit():
    poly = sine_curve()
    e16, _, _, _ = _errors(poly, renderer(snr=10, bit_depth=16), (7, 8))
    e8, c8, _, pts = _errors(poly, renderer(snr=10, bit_depth=8, background=40.0,
                                            contrast=120.0), (7, 8))
    r16, r8 = np.sqrt(np.mean(e16 ** 2)), np.sqrt(np.mean(e8 ** 2))
    assert abs(r8 - r16) <= 0.01 and c8 >= 0.99
    assert np.median(pts.strength) == pytest.approx(120 * 0.8, rel=0.15)  # PSF lowers the peak


def test_motion_blur_needs_sigma_from_blurred_width():
    """8 px blur across a horizontal filament moving down at 8 px per exposure."""
    rend = renderer(snr=10, exposure_s=1.0, subsamples=33)
    base = straight_line(y0=128.3)

    def geometry(t):
        return SceneGeometry(filaments=(base + [0.0, 8.0 * t],))

    truth = Truth(base)  # mid-exposure position (t = 0)
    res = {}
    for name, sigma in (("w", SIGMA), ("w+L", sigma_for_width(3.0, blur_px=8.0))):
        errs, comp = [], []
        for seed in (1, 2):
            img = render(rend, None, rng=np.random.default_rng(seed), geometry_at=geometry)
            pts = detect_ridges(img, sigma=sigma, width_px=11.0)
            sel = interior(pts.x, pts.y, SHAPE)
            errs.append(truth.signed(pts.x[sel], pts.y[sel]))
            comp.append(truth.completeness(pts.x, pts.y, region=(12, 12, 243, 243)))
        e = np.concatenate(errs)
        res[name] = (np.sqrt(np.mean(e ** 2)), abs(e.mean()), min(comp))
    rms, bias, comp = res["w+L"]
    # the blur spreads the contrast over 11 px: peak SNR 10 * 3 / 11 = 2.7; the noise
    # term of the error is ~0.5 / SNR px (vision.md, CRLB over the smoothing length)
    assert comp >= 0.99 and rms <= 0.5 / (10 * 3 / 11) and bias <= 0.05
    assert res["w"][2] < comp  # the control: sigma for the unblurred width loses points


def test_vane_edge_bias_is_corrected():
    """A bright vane edge parallel to the filament, 3 px from its centreline."""
    y0 = 120.4
    poly = straight_line(y0=y0)
    edge = y0 + 3.0
    vane = np.array([[-5.0, edge], [261.0, edge], [261.0, 300.0], [-5.0, 300.0]])
    rend = renderer(snr=10)
    raw, fixed = [], []
    for seed in range(3):
        img = render(rend, poly, rng=np.random.default_rng(seed), vanes=[vane])
        pts = detect_ridges(img, sigma=SIGMA, polarity="bright")
        sel = interior(pts.x, pts.y, SHAPE) & (np.abs(pts.y - y0) < 1.5)
        pts = pts.subset(sel)
        d = edge - pts.y
        out = correct_edge_bias(pts, edge_distance_px=d, edge_dir=(np.zeros(len(pts)),
                                                                   np.ones(len(pts))),
                                edge_ratio=np.full(len(pts), 600.0 / 1200.0), width_px=3.0,
                                psf_px=0.7)
        raw.append(pts.y - y0)
        fixed.append(out.y - y0)
    raw, fixed = np.concatenate(raw), np.concatenate(fixed)
    assert raw.mean() >= 0.06  # the pull towards the edge exists (+0.09 px here)
    assert abs(fixed.mean()) <= 0.05  # issue target after correction
    # the modelled shift falls off with distance, vanishes past 10 px of clear gap,
    # and changes sign with the edge polarity
    b = edge_bias(np.array([3.0, 5.0, 14.0]), width_px=3.0, edge_ratio=0.5, sigma=SIGMA)
    assert b[0] > 5 * abs(b[1]) and b[2] == 0.0
    assert edge_bias(np.array([3.0]), width_px=3.0, edge_ratio=-0.5, sigma=SIGMA)[0] < -0.05


def test_edge_bias_table_is_the_detector_on_one_image_per_profile():
    """`_edge_bias_table` (profiles side by side, a masked image per gap) against its definition.

    The reference detects each profile alone, in an image of its own
    (constant columns, reflected border: every column alike), and takes the
    median shift of the points within 1 px of the bar's centre, averaged over
    the four phases. Same table entries to 1e-9 px, at gaps and edge ratios
    across the table (shifts from -0.65 to +0.6 px, and an entry where the
    bar has no point left near its centre, 0 in both).
    """
    from tracking._ridge import (_PHASES, _TABLE_D, _TABLE_Q, _edge_bias_table, _edge_profiles,
                                 _points)

    sigma, width, psf = 1.3, 3.0, 0.6
    table = _edge_bias_table(sigma, width, psf)
    rows = 2 * int(np.ceil(10.0 + 6.0 * sigma)) + 16
    yc = np.arange(rows, dtype=float)
    for i, j in ((0, 0), (1, 9), (2, 12), (3, 11), (4, 3), (6, 9), (20, 6)):
        shifts = []
        for ph in _PHASES:
            c = rows / 2.0 - 8.0 + ph
            prof = _edge_profiles(yc, np.array([c]), np.array([_TABLE_Q[j]]), width_px=width,
                                  gap_px=_TABLE_D[i], psf_px=psf)
            pts, _ = _points(np.repeat(prof, 27, axis=1), sigma=sigma, polarity="bright",
                             threshold=1e-6, known_noise=0.0, psf_px=psf, width_px=width,
                             mask=None)
            near = np.abs(pts.y - c) < 1.0
            shifts.append(float(np.median(pts.y[near] - c)) if near.any() else 0.0)
        assert table[i, j] == pytest.approx(np.mean(shifts), abs=1e-9)


def test_group_medians_are_numpys_median_per_group():
    """`_group_medians` (one sort) against ``numpy.median`` group by group, bit for bit:
    groups of a few values (odd and even counts), ties, and empty groups."""
    from tracking._ridge import _group_medians

    rng = np.random.default_rng(58)
    for _ in range(20):
        group = rng.integers(0, 12, size=int(rng.integers(1, 40)))
        values = np.round(rng.normal(0.0, 0.4, group.size), int(rng.integers(1, 4)))  # ties
        got = _group_medians(group, values, 12)
        want = np.array([np.median(values[group == g]) if np.any(group == g) else 0.0
                         for g in range(12)])
        np.testing.assert_array_equal(got, want)


def test_width_estimate_with_known_psf():
    _, _, _, pts = _errors(sine_curve(), renderer(snr=10), (3,), psf_px=0.7)
    assert np.median(pts.width) == pytest.approx(3.0, abs=0.25)
    assert np.median(pts.strength) == pytest.approx(1200.0, rel=0.1)


def test_registry_builds_steger():
    det = DETECTORS["steger"](sigma=SIGMA, polarity="bright", threshold=None, psf_px=0.0,
                              width_px=3.0)
    img = render(renderer(snr=10), sine_curve(), rng=np.random.default_rng(11))
    assert len(det(img)) == len(detect_ridges(img, sigma=SIGMA, polarity="bright"))


def test_band_search_finds_the_whole_image_points_near_the_prior():
    """`StegerDetector.band` (one compiled pass over the band) against `detect_ridges` on the whole image.

    The points within the band of a prior 1.5 px off the true curve are the
    same, in the same order, to float32 filter rounding (positions 1e-4 px), for a
    bright and a dark line, with a masked region, and for lines 6 px from
    the top and the left border (rows and columns folded back by the
    reflected border; the tall ones are searched in a transposed strip of
    image columns).
    """
    from tracking._link import _project_numpy
    from tracking._ridge import StegerDetector

    mask = np.zeros(SHAPE, dtype=bool)
    mask[100:160, 40:90] = True
    tall_mask = np.zeros(SHAPE, dtype=bool)
    tall_mask[200:260, 280:340] = True  # across the tall curve
    cases = [("bright", sine_curve(), None), ("dark", sine_curve(), mask),
             ("bright", straight_line(y0=6.3, slope=0.02), None),
             ("dark", sine_curve()[:, ::-1], tall_mask),  # taller than wide: transposed search
             ("bright", straight_line(y0=5.7, slope=0.03)[:, ::-1], None)]  # ... 6 px from the left
    for k, (polarity, poly, m) in enumerate(cases):
        eight = dict(bit_depth=8, background=40.0, contrast=120.0) if k == 2 else {}
        img = render(renderer(snr=10, polarity=polarity, **eight), poly,
                     rng=np.random.default_rng(50 + k))
        noise = 12.0 if k == 2 else 120.0  # contrast / SNR
        full = detect_ridges(img, sigma=SIGMA, polarity=polarity, noise_sigma=noise, mask=m)
        det = StegerDetector(sigma=SIGMA, polarity=polarity, threshold=None, psf_px=0.0,
                             width_px=3.0)
        s = np.arange(0.0, 1.0, 1 / 80)
        px = np.interp(s, np.linspace(0, 1, len(poly)), poly[:, 0])
        py = np.interp(s, np.linspace(0, 1, len(poly)), poly[:, 1]) + 1.5
        keep = (px > -3) & (px < SHAPE[1] + 3)
        px, py = px[keep], py[keep]
        mask_of = lambda box: None if m is None else m[box[1]:box[3], box[0]:box[2]]  # noqa: E731
        band = det.band(img, px, py, band_px=12.5, mask_of=mask_of, noise_sigma=noise)

        def near(p):
            return np.abs(_project_numpy(p.x, p.y, px, py)[1]) <= 10.0

        a, b = full.subset(near(full)), band.subset(near(band))
        assert len(a) == len(b) > 150
        for name in ("x", "y", "nx", "ny"):
            np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=0, atol=1e-4)
        # width and strength where they are well conditioned (next to the border the
        # background samples are clamped, the bar's contrast is ~0 and so is its width)
        ok = a.width > 1.0
        assert ok.mean() > 0.9
        np.testing.assert_allclose(b.width[ok], a.width[ok], rtol=0, atol=1e-3)
        np.testing.assert_allclose(b.strength[ok], a.strength[ok], rtol=1e-3)
        assert band.threshold == pytest.approx(full.threshold)
        if m is not None:
            assert not np.any(m[np.rint(band.y).astype(int), np.rint(band.x).astype(int)] &
                              (np.abs(band.x - np.rint(band.x)) < 0.45)
                              & (np.abs(band.y - np.rint(band.y)) < 0.45))


def test_band_search_without_a_noise_level_searches_the_bounding_box():
    """No noise level given (threshold from the image): the band's bounding box is searched.

    On a noise-free frame the points within the band are the whole-image
    detector's (the line's responses are far above either estimated
    threshold), and the mask is asked for that box.
    """
    from tracking._link import _project_numpy
    from tracking._ridge import StegerDetector

    poly = sine_curve()
    img = render(renderer(snr=0.0), poly, rng=np.random.default_rng(55))
    det = StegerDetector(sigma=SIGMA, polarity="bright", threshold=None, psf_px=0.0, width_px=3.0)
    px, py = poly[::20, 0], poly[::20, 1] - 1.0
    keep = (px > -3) & (px < SHAPE[1] + 3)
    px, py = px[keep], py[keep]
    boxes = []
    band = det.band(img, px, py, band_px=12.5, mask_of=lambda box: boxes.append(box),
                    noise_sigma=None)
    full = detect_ridges(img, sigma=SIGMA, polarity="bright")
    x0, y0, x1, y1 = boxes[0]
    assert len(boxes) == 1 and x0 == 0 and x1 == SHAPE[1] and y0 > 40 and y1 < SHAPE[0] - 40

    def near(p):
        return p.subset(np.abs(_project_numpy(p.x, p.y, px, py)[1]) <= 10.0)

    a, b = near(full), near(band)
    assert len(a) == len(b) > 200
    np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-4)
    np.testing.assert_allclose(b.y, a.y, rtol=0, atol=1e-4)


def test_band_search_widens_next_to_a_masked_pixel():
    """`wide_px`: the narrow band unless a rejected pixel lies within `wide_px` of the curve.

    The prior runs 3 px off a line. With a masked block 27 px away the
    points are those of the narrow band (2.5 px: only part of the line);
    with the block next to the prior the wide band is examined, and the
    points are the wide band's (the whole line).
    """
    from tracking._ridge import StegerDetector

    poly = straight_line(y0=128.3, slope=0.05)
    img = render(renderer(snr=10), poly, rng=np.random.default_rng(56))
    det = StegerDetector(sigma=SIGMA, polarity="bright", threshold=None, psf_px=0.0, width_px=3.0)
    px = np.arange(-10.0, 266.0, 4.0)
    py = np.interp(px, poly[:, 0], poly[:, 1])
    for offset, expect in ((30, 2.5), (6, 12.5)):
        mask = np.zeros(SHAPE, dtype=bool)
        mask[128 + offset:140 + offset, 100:140] = True
        mask_of = lambda box: mask[box[1]:box[3], box[0]:box[2]]  # noqa: E731
        got = det.band(img, px, py + 3.0, band_px=2.5, wide_px=12.5, mask_of=mask_of,
                       noise_sigma=120.0)
        assert det.band_used == expect
        ref = det.band(img, px, py + 3.0, band_px=expect, mask_of=mask_of, noise_sigma=120.0)
        np.testing.assert_array_equal(got.x, ref.x)
        np.testing.assert_array_equal(got.y, ref.y)
        assert (len(got) > 200) == (expect > 3)  # the line is 3 px off: only the wide band has it


def test_band_search_without_a_mask_reads_a_narrower_strip_with_the_same_points():
    """A tall curve with no mask cannot widen: the transposed strip is sized by `band_px`.

    Its points are bit for bit those of the same call with an empty mask
    (which may widen, so reads the strip of `wide_px`), for a curve across
    the view and one 6 px from the left border (columns folded back).
    """
    from tracking._ridge import StegerDetector

    for k, poly in enumerate((sine_curve()[:, ::-1], straight_line(y0=5.7, slope=0.03)[:, ::-1])):
        img = render(renderer(snr=10), poly, rng=np.random.default_rng(57 + k))
        det = StegerDetector(sigma=SIGMA, polarity="bright", threshold=None, psf_px=0.0,
                             width_px=3.0)
        py = np.arange(-10.0, SHAPE[0] + 10.0, 4.0)
        px = np.interp(py, poly[:, 1], poly[:, 0]) + 0.8
        empty = np.zeros(SHAPE, dtype=bool)
        got = det.band(img, px, py, band_px=2.5, wide_px=12.5, mask_of=lambda box: None,
                       noise_sigma=120.0)
        ref = det.band(img, px, py, band_px=2.5, wide_px=12.5,
                       mask_of=lambda box: empty[box[1]:box[3], box[0]:box[2]], noise_sigma=120.0)
        assert det.band_used == 2.5 and len(got) > 100
        for name in ("x", "y", "nx", "ny", "width", "strength", "response"):
            np.testing.assert_array_equal(getattr(got, name), getattr(ref, name))


def test_band_threshold_floor_still_applies_where_it_exceeds_the_noise_threshold():
    """The band kernel skips the image maximum only where its floor cannot matter.

    For 8- and 16-bit frames the floor (``1e-4 / sigma^2`` times the largest
    pixel) is below any noise threshold of a real noise level, so the
    threshold is the noise one; with a noise level of 1e-4 counts it is not,
    and the band's threshold must be the floor of its own pixels: above the
    noise threshold and at most the floor of the dtype's largest value.
    """
    from tracking._ridge import StegerDetector, _dtype_bound, _noise_threshold

    assert (_dtype_bound(np.dtype(np.uint8)), _dtype_bound(np.dtype(np.uint16)),
            _dtype_bound(np.dtype(np.int16)), _dtype_bound(np.dtype(np.float32))) == (
        255.0, 65535.0, 32768.0, np.inf)
    poly = straight_line(y0=60.3, slope=0.05)
    img = render(renderer(snr=10, bit_depth=8, background=40.0, contrast=120.0), poly,
                 rng=np.random.default_rng(7))
    det = StegerDetector(sigma=SIGMA, polarity="bright", threshold=None, psf_px=0.0,
                         width_px=3.0)
    px = np.linspace(0.0, SHAPE[1] - 1.0, 60)
    py = np.interp(px, poly[:, 0], poly[:, 1])
    for noise, floor_rules in ((12.0, False), (1e-4, True)):
        band = det.band(img, px, py, band_px=3.0, mask_of=lambda box: None, noise_sigma=noise)
        thr = _noise_threshold(noise, SIGMA)
        if floor_rules:
            assert thr < band.threshold <= 1e-4 / SIGMA**2 * 255.0
            assert band.threshold >= 1e-4 / SIGMA**2 * 40.0  # at least the background level
        else:
            assert band.threshold == thr


def test_noise_sigma_is_the_float32_mad_of_the_differences_and_the_noise_level():
    """`noise_sigma`: for 8- and 16-bit frames counted from histograms, the same value as
    ``1.4826 median(|d - median(d)|) / sqrt(2)`` of the float32 horizontal differences by
    ``numpy.median`` (exactly: odd and even counts, flat frames, one column); and for
    Gaussian noise of sd 12 counts, 12 within 5 % (the MAD of integer differences moves
    in steps of 1.4826 / sqrt(2) = 1.05 counts, or half that).
    """
    from tracking._ridge import noise_sigma

    def reference(image):
        d = np.diff(image.astype(np.float32), axis=1).ravel()
        if d.size == 0:
            return 0.0
        return float(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(2.0))

    rng = np.random.default_rng(61)
    for k in range(200):
        dtype = (np.uint8, np.uint16)[k % 2]
        top = np.iinfo(dtype).max
        h, w = rng.integers(1, 30, 2)
        level = rng.uniform(0, top)
        img = np.clip(rng.normal(level, rng.choice([0.5, 3.0, 40.0, top]), (h, w)), 0, top)
        img = img.astype(dtype)
        if k % 9 == 0:
            img[:] = img.flat[0]
        assert noise_sigma(img) == reference(img), (k, dtype, h, w)
    floats = rng.normal(100.0, 5.0, (40, 33))
    assert noise_sigma(floats) == reference(floats)
    noisy = np.clip(rng.normal(2000.0, 12.0, (256, 256)), 0, 65535).round().astype(np.uint16)
    assert noise_sigma(noisy) == pytest.approx(12.0, rel=0.05)
