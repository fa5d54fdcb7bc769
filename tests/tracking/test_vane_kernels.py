"""Compiled blade-measurement kernels (tracking._vane_kernels) against their NumPy twins."""

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import numpy as np
import pytest

from _track_scenes import render, renderer, straight_line
from tracking._ridge import _TABLE_D, _TABLE_Q, _edge_bias_table, detect_ridges, sigma_for_width
from tracking._tracker import _edge_correction_numpy
from tracking._vane_kernels import (PASS_LOST, PASS_OK, _arc_maps, _arc_samples_t, _avoid_test,
                                    _axis_in_view, _bilinear, _blade_guesses, _blade_outlines,
                                    _edge_centroids_t, _edge_correction, _edge_scan, _extremes,
                                    _finite_row_medians, _median, _pairwise_sum, _pool_edges,
                                    _record, _region_vertices, _wrapped)
from tracking._vanes import (_COMPILED, _NUMPY, Blade, _arc_grid, _arc_maps_numpy,
                             _arc_samples_numpy, _avoid_numpy, _axis_in_view_numpy,
                             _axis_samples, _bilinear_numpy, _edge_centroids_numpy,
                             _edge_scan_numpy, _measure_blade, _outline_tables, _pool_edges_numpy,
                             measure_blade)

BLADE = Blade(vane=1, pivot_x_px=20.0, pivot_y_px=240.0, hub_px=40.0, tip_px=230.0,
              half_width_px=6.0, tip_bevel_px=12.0, omega_rad_s=30.0)
REACH = BLADE.half_width_px + 6.0 + 4.0  # measure_blade's arc half length at search_px = 6


def _grid(step=2.0):
    return _arc_grid(BLADE.hub_px, BLADE.tip_px - BLADE.tip_bevel_px, BLADE.half_width_px, REACH,
                     step)


def _frame(rng, theta, *, bit_depth=12, line_y=120.0):
    """A 256 x 256 frame at SNR 10: the blade at `theta`, a filament across it and its points."""
    line = straight_line(y0=line_y, slope=0.04)
    levels = (dict(background=40.0, contrast=120.0, vane_contrast=60.0) if bit_depth == 8
              else {})  # 8 bits: the throughput bench's levels
    img = render(renderer(snr=10, bit_depth=bit_depth, **levels), line, rng=rng,
                 vanes=[BLADE.corners(theta)])
    x = np.linspace(0.0, 255.0, 300)
    return img, (x, line_y + 0.04 * (x - 128.0))


def _polar(avoid, theta):
    """The avoid points about the pivot as measure_blade passes them: radius, wrapped angle."""
    dx, dy = avoid[0] - BLADE.pivot_x_px, avoid[1] - BLADE.pivot_y_px
    z = np.exp(1j * (np.arctan2(dy, dx) - theta))
    return np.hypot(dx, dy), np.arctan2(z.imag, z.real)


def test_arc_maps_match_numpy_twin():
    rng = np.random.default_rng(61)
    radii, u, rc, rs = _grid()
    n, m = rc.shape
    for theta in np.concatenate([rng.uniform(-1.6, 0.2, 12), [-3.0, 1.5]]):  # some arcs outside
        mx0, my0, inside = _arc_maps_numpy(BLADE.pivot_x_px, BLADE.pivot_y_px, theta, rc, rs,
                                           256, 256)
        mx, my = np.empty((n, m), np.float32), np.empty((n, m), np.float32)
        rows = np.empty(n, np.int64)
        k = _arc_maps(BLADE.pivot_x_px, BLADE.pivot_y_px, theta, rc, rs, 256, 256, mx, my, rows)
        assert k == inside.sum()
        np.testing.assert_array_equal(rows[:k], np.flatnonzero(inside))
        np.testing.assert_array_equal(mx[:k], mx0[inside])
        np.testing.assert_array_equal(my[:k], my0[inside])
        # the sampling kernel's positions are these, bit for bit (fused multiply-adds in its
        # sampler only)
        mx[:], my[:], rows[:] = 0, 0, -1
        prof = _arc_samples_t(np.zeros((256, 256), np.uint8), BLADE.pivot_x_px, BLADE.pivot_y_px,
                              theta, rc, rs, mx, my, rows)
        assert prof.shape == (m, k)
        np.testing.assert_array_equal(rows[:k], np.flatnonzero(inside))
        np.testing.assert_array_equal(mx[:k], mx0[inside])
        np.testing.assert_array_equal(my[:k], my0[inside])


def _ulp(top):
    """float32 spacing at the largest value `top`: the rounding unit of the bilinear samples.

    Interpolating values in ``[0, top]`` as ``v0 = p00 + fx (p01 - p00)``,
    ``v1`` alike, ``v0 + fy (v1 - v0)``, each rounding (at most half a unit)
    adds to what it inherits: at most 4.5 units from the exact interpolation
    of the float32 pixels with a rounding per product and per sum
    (:func:`_bilinear_numpy`), 2.5 with one per fused multiply-add
    (:func:`_bilinear`).
    """
    return float(np.spacing(np.float32(top)))


def _arc_samples(img, px, py, theta, radii, rc, rs):
    """The compiled pass's samples (_arc_samples_t, a row per arc position) and the radii of
    the arcs kept, None for fewer than 8 (as _arc_samples_numpy)."""
    mx, my, rows = np.empty(rc.shape, np.float32), np.empty(rc.shape, np.float32), np.empty(
        rc.shape[0], np.int64)
    prof = _arc_samples_t(img, px, py, theta, rc, rs, mx, my, rows)
    return None if prof.shape[1] < 8 else (prof, radii[rows[:prof.shape[1]]])


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32, np.float64])
def test_arc_samples_match_numpy_twin(dtype):
    """The compiled samples, transposed, are the twin's to 7 float32 units of the largest count
    (4.5 + 2.5, see _ulp: the kernel rounds a product and its sum once); the same arcs."""
    rng = np.random.default_rng(62)
    radii, u, rc, rs = _grid()
    top = 255 if dtype == np.uint8 else 4095
    img = rng.integers(0, top + 1, (256, 256)).astype(dtype)
    for theta in np.concatenate([rng.uniform(-1.6, 0.2, 6), [-3.0]]):  # -3: too few inside
        got = _arc_samples(img, BLADE.pivot_x_px, BLADE.pivot_y_px, theta, radii, rc, rs)
        ref = _arc_samples_numpy(img, BLADE.pivot_x_px, BLADE.pivot_y_px, theta, radii, rc, rs)
        assert (got is None) == (ref is None)
        if ref is not None:  # the compiled samples transposed: a row per arc position
            assert got[0].dtype == ref[0].dtype == np.float32
            np.testing.assert_allclose(got[0], ref[0].T, rtol=0, atol=7 * _ulp(top))
            np.testing.assert_array_equal(got[1], ref[1])
    assert ref is None


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32, np.float64])
def test_bilinear_samples_are_exact_on_a_plane(dtype):
    """Bilinear interpolation reproduces a plane: both samplers at random positions (and
    pixels, the domain's corners) to 4.5 float32 units of the largest value (see _ulp)."""
    rng = np.random.default_rng(74)
    h, w = 40, 50
    # coefficients that make every pixel exact in its dtype (integers; dyadic for floats)
    a, b, c = {np.uint8: (3.0, 2.0, 3.0), np.uint16: (100.0, 37.0, 51.0)}.get(
        dtype, (1000.25, -3.75, 2.5))
    yy, xx = np.mgrid[0:h, 0:w]
    img = (a + b * xx + c * yy).astype(dtype)
    assert np.array_equal(img, a + b * xx + c * yy)
    x = np.concatenate([rng.uniform(0, w - 2, 2000), [0, w - 2, 0, w - 2, 7, 12.5]])
    y = np.concatenate([rng.uniform(0, h - 2, 2000), [0, 0, h - 2, h - 2, 9, 30]])
    x, y = x.astype(np.float32), y.astype(np.float32)
    plane = a + b * x.astype(float) + c * y.astype(float)
    tol = 4.5 * _ulp(img.max())
    got = np.array([_bilinear(img, xi, yi) for xi, yi in zip(x, y)])  # (float32 values)
    ref = _bilinear_numpy(img, x, y)
    assert ref.dtype == np.float32
    np.testing.assert_allclose(got, plane, rtol=0, atol=tol)
    np.testing.assert_allclose(ref, plane, rtol=0, atol=tol)


def test_edge_scan_and_pooling_match_numpy_twins():
    """Avoid flags and contrast equal; edges to the centroid kernel's 1e-5 px; pooling bit-equal."""
    rng = np.random.default_rng(63)
    radii, u, rc, rs = _grid()
    for _ in range(4):
        theta = -math.radians(rng.uniform(45, 65))
        img, avoid = _frame(rng, theta)
        prof, r = _arc_samples(img, BLADE.pivot_x_px, BLADE.pivot_y_px, theta, radii, rc, rs)
        ar, wr = _polar(avoid, theta)
        k = r.size
        res = []
        for scan, p in ((_edge_scan, prof), (_edge_scan_numpy, prof.T)):  # (m, k) and (k, m)
            up, un = np.empty(k), np.empty(k)
            cp, cn = np.empty(k, bool), np.empty(k, bool)
            contrast, hh = scan(p, u, r, ar, wr, BLADE.half_width_px, 6.0, REACH, 7.0, up, un,
                                cp, cn)
            res.append((contrast, hh, up, un, cp, cn))
        (c1, h1, up1, un1, cp1, cn1), (c0, h0, up0, un0, cp0, cn0) = res
        assert c1 == c0 and c0 > 0  # bright blade
        np.testing.assert_array_equal(cp1, cp0)
        np.testing.assert_array_equal(cn1, cn0)
        assert not cp0.all() and cp0.any()  # the filament spoils some windows, not all
        np.testing.assert_allclose(up1, up0, rtol=0, atol=1e-5, equal_nan=True)
        np.testing.assert_allclose(un1, un0, rtol=0, atol=1e-5, equal_nan=True)
        assert h1 == pytest.approx(h0, abs=1e-5) and h0 == pytest.approx(6.0, abs=0.3)
        # pooling the same crossings (some made unusable) gives the same bits
        up1[::17] = np.nan
        cn1[::5] = False
        off = np.arcsin(np.minimum(h1 / r, 1.0))
        outs = [np.full(4, -1.0), np.full(4, -1.0)]
        codes = [pool(theta, r, up1, un1, off, cp1, cn1, 2.0, o)
                 for pool, o in zip((_pool_edges, _pool_edges_numpy), outs)]
        assert codes == [PASS_OK, PASS_OK]
        np.testing.assert_array_equal(outs[0], outs[1])
        assert outs[0][0] == pytest.approx(theta, abs=math.radians(0.05))


def test_edge_centroids_of_the_transposed_profiles_match_numpy_twin():
    """Edges of blurred bars on 150 arcs: the twin's to 1e-5 px (float64 against float32
    sums), for a spacing of 0.25 px (2 du a power of two: multiplied), 0.375 (divided) and a
    non-uniform one (by rounding); a flat arc gives NaN."""
    rng = np.random.default_rng(75)
    for u in (np.arange(-16.0, 16.0 + 1e-9, 0.25), (np.arange(87) - 43) * 0.375,
              np.arange(-16.3, 16.3 + 1e-9, 0.25)):
        n = 150
        lo, hi = rng.uniform(-8, -4, n), rng.uniform(4, 8, n)
        blade = 1.0 / (1 + np.exp(-(u[None, :] - lo[:, None]) / 0.6)) \
            - 1.0 / (1 + np.exp(-(u[None, :] - hi[:, None]) / 0.6))
        for contrast in (60.0, -60.0):
            prof = (40 + contrast * blade + rng.normal(0, 0.5, blade.shape)).astype(np.float32)
            prof[0] = 40.0  # a flat arc: no gradient, NaN
            sign = -math.copysign(1.0, contrast)
            up, un = np.empty(n), np.empty(n)
            _edge_centroids_t(np.ascontiguousarray(prof.T), u, sign, 2.0, up, un)
            up0, un0 = _edge_centroids_numpy(prof, u, sign, 2.0)
            np.testing.assert_allclose(up, up0, rtol=0, atol=1e-5, equal_nan=True)
            np.testing.assert_allclose(un, un0, rtol=0, atol=1e-5, equal_nan=True)
            assert np.isnan(up[0]) and np.isfinite(up[1:]).all()
            np.testing.assert_allclose(up[1:], hi[1:], atol=0.3)  # near the true edges
            np.testing.assert_allclose(un[1:], lo[1:], atol=0.3)


def test_pooling_too_few_edges_is_lost_in_both():
    r = np.linspace(50.0, 60.0, 6)
    off = np.arcsin(6.0 / r)
    up, un = r * off, -r * off  # edges of a 12 px wide blade at angle 0.3 (arc length from it)
    clean = np.ones(6, bool)
    for pool in (_pool_edges, _pool_edges_numpy):
        out = np.zeros(4)
        clean_neg = clean.copy()
        clean_neg[2:] = False  # 6 + 2 = 8 estimates: ok; one fewer: lost
        assert pool(0.3, r, up, un, off, clean, clean_neg, 2.0, out) == PASS_OK
        assert out[0] == pytest.approx(0.3, abs=1e-12) and out[3] == 8
        clean_neg[1] = False
        assert pool(0.3, r, up, un, off, clean, clean_neg, 2.0, out) == PASS_LOST
        assert out[3] == 7


def test_avoid_flags_match_numpy_twin_on_random_points():
    rng = np.random.default_rng(64)
    r = np.arange(50.0, 200.0, 2.0)
    for _ in range(20):
        ar = rng.uniform(30, 220, 200)
        wr = rng.uniform(-0.3, 0.3, 200)
        ar[:5] = r[rng.integers(0, r.size, 5)] + 7.0  # exactly at the radial limit
        wr[5:10] = (REACH + 7.0) / r[rng.integers(0, r.size, 5)]
        cp, cn = np.empty(r.size, bool), np.empty(r.size, bool)
        _avoid_test(r, ar, wr, REACH, 7.0, cp, cn)
        cp0, cn0 = _avoid_numpy(r, ar, wr, REACH, 7.0)
        np.testing.assert_array_equal(cp, cp0)
        np.testing.assert_array_equal(cn, cn0)


@pytest.mark.parametrize("refine", [True, False])
def test_measure_blade_matches_the_numpy_passes(refine):
    rng = np.random.default_rng(65)
    for bit_depth in (8, 12):
        for _ in range(3):
            theta = -math.radians(rng.uniform(40, 70))
            img, avoid = _frame(rng, theta, bit_depth=bit_depth, line_y=rng.uniform(90, 150))
            guess = theta + math.radians(rng.uniform(-1.0, 1.0))
            opts = dict(search_px=6.0, arc_step_px=2.0, avoid=avoid, avoid_px=7.0, refine=refine)
            got = measure_blade(img, BLADE, guess, **opts)
            ref = _measure_blade(_NUMPY, img, BLADE, guess, **opts)
            assert got.status == ref.status == "ok" and got.n_arcs == ref.n_arcs > 100
            assert got.contrast == ref.contrast
            # the edge centroids differ by float32 vs float64 sums (<= 1e-5 px at r >= 50 px)
            assert got.theta_rad == pytest.approx(ref.theta_rad, abs=1e-7)
            assert got.theta_err_rad == pytest.approx(ref.theta_err_rad, rel=1e-3)
            assert got.theta_rad == pytest.approx(theta, abs=math.radians(0.1))
            # the caller's Blade.visible stands for the check
            assert measure_blade(img, BLADE, guess, visible=True, **opts) == got
            assert measure_blade(img, BLADE, guess, visible=False, **opts).status == "not_visible"
    assert _measure_blade(_COMPILED, img, BLADE, math.radians(90), **opts).status == "not_visible"


def test_measure_blade_from_threads_equals_one_thread():
    """Threads measuring at once keep their own scratch maps (another thread's pass may run
    between a pass's compiled sampling and its read of the kept rows)."""
    rng = np.random.default_rng(73)
    jobs = []
    for _ in range(6):
        theta = -math.radians(rng.uniform(40, 70))
        img, avoid = _frame(rng, theta, bit_depth=8, line_y=rng.uniform(90, 150))
        jobs.append((img, theta + math.radians(rng.uniform(-1.0, 1.0)), avoid))

    def run(job):
        img, guess, avoid = job
        return measure_blade(img, BLADE, guess, arc_step_px=1.0, avoid=avoid, avoid_px=7.0)

    ref = [run(job) for job in jobs]
    with ThreadPoolExecutor(4) as pool:
        for _ in range(5):
            assert list(pool.map(run, jobs * 4)) == ref * 4


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_median_is_numpys_median(dtype):
    rng = np.random.default_rng(66)
    for n in [1, 2, 3, 7, 8, 64, 65, 129, 1000, 4200, 7057]:
        for a in (rng.normal(40.0, 3.0, n), rng.integers(0, 4, n).astype(float),  # many ties
                  np.concatenate([rng.normal(40, 1, n - n // 3), rng.normal(1e4, 1, n // 3)]),
                  np.full(n, 7.25), -np.abs(rng.normal(size=n)),  # negative: keys flipped
                  np.where(rng.uniform(size=n) < 0.1, np.inf, rng.normal(size=n)),
                  np.where(rng.uniform(size=n) < 0.1, -np.inf, rng.normal(size=n))):
            a = a.astype(dtype)
            assert _median(a) == np.median(a)
            assert _extremes(a) == (a.min(), a.max(), 0)
    assert math.isnan(_median(np.array([1.0, np.nan, 3.0], dtype)))
    assert _extremes(np.array([1.0, np.nan, 3.0, np.nan], dtype))[2] == 2


def test_finite_row_medians_are_numpys_nanmedian():
    rng = np.random.default_rng(77)
    for dtype in (np.float32, np.float64):
        a = rng.normal(10.0, 3.0, (40, 97)).astype(dtype)
        a[rng.uniform(size=a.shape) < 0.4] = np.nan
        a[3] = np.nan  # a row without values
        a[5, :90] = np.nan  # few values
        a[7, ::2] = 2.5  # ties
        out = np.empty(40)
        _finite_row_medians(a, out)
        with np.errstate(invalid="ignore"), pytest.warns(RuntimeWarning):  # the empty row
            ref = np.nanmedian(a, axis=1)
        np.testing.assert_array_equal(out, ref)
        assert np.isnan(out[3]) and np.isfinite(np.delete(out, 3)).all()


def test_pairwise_sum_is_numpys_sum():
    rng = np.random.default_rng(67)
    for n in list(range(0, 300, 7)) + [1000, 1031, 4096]:
        a = rng.normal(-2.1, 1e-3, n + 3) * rng.uniform(0.5, 2.0)
        assert _pairwise_sum(a, 3, n) == np.add.reduce(a[3:])


def test_axis_in_view_matches_numpy_twin():
    rng = np.random.default_rng(68)
    r = np.linspace(BLADE.hub_px, BLADE.tip_px, 32)
    for theta in rng.uniform(-math.pi, math.pi, 50):
        c, s = math.cos(theta), math.sin(theta)
        args = (BLADE.pivot_x_px, BLADE.pivot_y_px, c, s, r, 256, 256)
        assert _axis_in_view(*args) == _axis_in_view_numpy(*args)
    # an axis ending exactly on the last column counts that sample
    args = (0.0, 10.0, 1.0, 0.0, np.array([100.0, 255.0, 255.5]), 256, 256)
    assert _axis_in_view(*args) == _axis_in_view_numpy(*args) == 2


def test_blade_visible_is_the_counted_fraction_of_its_axis():
    """Blade.visible (which skips the count when both axis ends lie beyond one frame side)
    equals the fraction of the 32 axis samples the NumPy twin counts in view, >= 0.3."""
    rng = np.random.default_rng(71)
    r = np.linspace(BLADE.hub_px, BLADE.tip_px, 32)
    thetas = np.concatenate([rng.uniform(-math.pi, math.pi, 400), [math.nan]])
    seen = []
    for blade in (BLADE, replace(BLADE, pivot_x_px=128.0, pivot_y_px=300.0),
                  replace(BLADE, pivot_x_px=-50.0, pivot_y_px=128.0)):  # pivots in and out of view
        for theta in thetas:
            n = _axis_in_view_numpy(blade.pivot_x_px, blade.pivot_y_px, math.cos(theta),
                                    math.sin(theta), r, 256, 256)
            seen.append(blade.visible(theta, (256, 256)))
            assert seen[-1] == (n / 32 >= 0.3)
    assert 0.2 < np.mean(seen) < 0.8  # both outcomes, often


@pytest.mark.parametrize("polarity", ["bright", "dark"])
def test_edge_correction_matches_numpy_twin(polarity):
    """Line points next to two blades (one brighter, one darker): the twin's shifts to 1e-9 px."""
    rng = np.random.default_rng(69)
    sigma = sigma_for_width(3.0)
    theta = -math.radians(50.0)
    img, _ = _frame(rng, theta)
    # the sign of the ratio flips with the line polarity
    pts = replace(detect_ridges(img, sigma=sigma, polarity="bright"), polarity=polarity)
    other = Blade(vane=2, pivot_x_px=240.0, pivot_y_px=240.0, hub_px=40.0, tip_px=230.0,
                  half_width_px=6.0, omega_rad_s=-30.0)
    outlines = np.array([BLADE.corners(theta), other.corners(-math.radians(120.0))])
    contrasts = np.array([600.0, -450.0])
    reach = 0.5 * 3.0 + 3.0 * sigma + 2.0
    ref = _edge_correction_numpy(pts, outlines, contrasts, reach=reach, width_px=3.0, psf_px=0.7)
    x, y = np.empty(len(pts)), np.empty(len(pts))
    _edge_correction(pts.x, pts.y, pts.strength, outlines, contrasts,
                     1.0 if polarity == "bright" else -1.0, reach,
                     _edge_bias_table(float(sigma), 3.0, 0.7), _TABLE_D[1] - _TABLE_D[0],
                     _TABLE_Q[0], _TABLE_Q[1] - _TABLE_Q[0], 3.0, x, y)
    np.testing.assert_allclose(x, ref.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(y, ref.y, rtol=0, atol=1e-9)
    moved = np.hypot(x - pts.x, y - pts.y)
    assert (moved > 0.01).sum() >= 5 and (moved == 0).sum() > len(pts) // 2  # near edges only


def test_wrapped_angle_is_numpys_angle():
    """Angles up to ~300 rad (a vane turning for seconds) wrap as numpy.angle does, to 1e-12."""
    rng = np.random.default_rng(70)
    for a in np.concatenate([rng.uniform(-300.0, 300.0, 200), [0.0, 3.0, -3.1, 7.0]]):
        assert _wrapped(a) == pytest.approx(np.angle(np.exp(1j * a)), abs=1e-12)
        assert -math.pi <= _wrapped(a) < math.pi


def test_blade_outlines_are_the_frame_outlines_and_holes_of_each_blade():
    """_blade_outlines equals Blade._frame_outline (None where it is None) and the hole's
    Blade._corner_points, x 16, bit for bit, for each contrast case (also NaN angles and
    boxes just beyond or inside a side)."""
    rng = np.random.default_rng(75)
    w, h = 256, 200
    grows = (3.1, 0.5, -3.1, -0.5)
    case_grow = np.array([[(0, 2), (1, 2), (0, -1)], [(0, 2), (1, -1), (0, 3)]])
    contrasts = (math.nan, 30.0, -30.0)
    n_seen = 0
    for _ in range(300):
        blades = []
        for _ in range(3):  # a pivot now and then moved so that a box just touches a side
            blade = replace(BLADE, pivot_x_px=rng.uniform(-150, 400),
                            pivot_y_px=rng.uniform(-150, 350),
                            omega_rad_s=rng.choice([-30.0, 30.0]))
            blades.append(blade)
        theta = rng.uniform(-math.pi, math.pi, 3)
        theta[rng.uniform(size=3) < 0.1] = math.nan
        for b in range(3):
            if rng.uniform() < 0.3 and math.isfinite(theta[b]):
                pts = blades[b].corners(theta[b], grow_px=grows[0])
                lo, hi = pts.min(axis=0), pts.max(axis=0)
                edge = rng.integers(4)
                gap = [hi[0], lo[0] - w, hi[1], lo[1] - h][edge] + rng.choice([-1e-9, 1e-9])
                dx, dy = [(-gap, 0), (-gap, 0), (0, -gap), (0, -gap)][edge]
                blades[b] = replace(blades[b], pivot_x_px=blades[b].pivot_x_px + dx,
                                    pivot_y_px=blades[b].pivot_y_px + dy)
        blades = tuple(blades)
        pivot, ends, local, pad = _outline_tables(blades, grows)
        grow = case_grow[rng.integers(2, size=3)]
        contrast = np.array([contrasts[k] for k in rng.integers(3, size=3)])
        sign = rng.choice([-1.0, 1.0])
        polys16, box, count = np.empty((3, 2, 4, 2)), np.empty((3, 4)), np.empty(3, np.int64)
        _blade_outlines(pivot, ends, local, pad, grow, theta, contrast, sign, w, h, polys16, box,
                        count)
        for b, blade in enumerate(blades):
            case = 0 if not math.isfinite(contrast[b]) else (1 if sign * contrast[b] > 0 else 2)
            g_out, g_hole = grow[b, case]
            ref = (None if not math.isfinite(theta[b])
                   else blade._frame_outline(theta[b], grows[g_out], w, h))
            assert count[b] == (0 if ref is None else 1 if g_hole < 0 else 2)
            if ref is None:
                continue
            n_seen += 1
            outline, lo, hi = ref
            np.testing.assert_array_equal(polys16[b, 0], np.array(outline) * 16.0)
            assert tuple(box[b]) == (*lo, *hi)
            if g_hole >= 0:
                hole = blade._corner_points(theta[b], grows[g_hole])
                np.testing.assert_array_equal(polys16[b, 1], np.array(hole) * 16.0)
    assert 200 < n_seen < 700  # in view and out of view, often


def test_record_keeps_the_last_two_measurements():
    """_record: a blade's history as a list appended to, of which the last two are kept (the
    latest in row 1), the other blades' untouched."""
    hist, n_hist = np.zeros((3, 2, 3)), np.zeros(3, np.int64)
    kept = []
    for k in range(4):
        row = (k * 2.5e-4, 0.1 * k - 1.0, 50.0 + k)
        _record(hist, n_hist, 1, *row)
        kept = (kept + [row])[-2:]
        assert n_hist.tolist() == [0, len(kept), 0]
        np.testing.assert_array_equal(hist[1, 2 - len(kept):], kept)
    assert not hist[[0, 2]].any()


def test_region_vertices_are_the_outline_masks_vertices():
    """_region_vertices: the blades whose box reaches the region, in order, and their
    vertices as _outline_mask computes them (rint(polys16 - 16 origin) as int32), bit for
    bit, also at halves (rint's ties to even) and for boxes just beyond a side."""
    rng = np.random.default_rng(77)
    n_drawn = 0
    for _ in range(500):
        polys16 = rng.uniform(-3000.0, 9000.0, (4, 2, 4, 2))
        polys16[rng.uniform(size=polys16.shape) < 0.2] = np.round(rng.uniform(-3000, 9000)) + 0.5
        count = rng.integers(0, 3, 4)
        lo = rng.uniform(-100, 500, (4, 2))
        box = np.column_stack([lo, lo + rng.uniform(0, 200, (4, 2))])
        x0, y0 = (int(v) for v in rng.integers(0, 400, 2))
        x1, y1 = x0 + int(rng.integers(0, 200)), y0 + int(rng.integers(0, 200))
        b = rng.integers(4)  # a box just beyond (or at) the region's side
        box[b, 2] = rng.choice([x0, x0 - 1e-9])
        verts, n_verts = np.empty((4, 2, 4, 2), np.int32), np.empty(4, np.int64)
        k = _region_vertices(polys16, count, box, x0, y0, x1, y1, verts, n_verts)
        drawn = [b for b in range(4) if count[b] and not (box[b, 2] < x0 or box[b, 0] > x1
                                                            or box[b, 3] < y0 or box[b, 1] > y1)]
        assert k == len(drawn)
        for j, b in enumerate(drawn):
            assert n_verts[j] == count[b]
            ref = np.rint(polys16[b, :count[b]] - np.array((16.0 * x0, 16.0 * y0)))
            np.testing.assert_array_equal(verts[j, :count[b]], ref.astype(np.int32))
        n_drawn += k
    assert 100 < n_drawn < 1500


def _guess_reference(blade, hist, t, shape):
    """The tracker's guess of one blade from its history (list of ``(t, theta, contrast)``):
    angle, contrast (None: unknown) and Blade.visible there."""
    if len(hist) >= 2:
        (t1, a1, _), (t2, a2, c2) = hist[-2], hist[-1]
        theta, contrast = a2 + (a2 - a1) / (t2 - t1) * (t - t2), c2
    elif hist:
        theta, contrast = hist[-1][1] + blade.omega_rad_s * (t - hist[-1][0]), hist[-1][2]
    else:
        theta, contrast = blade.predict(t), None
    return theta, contrast, blade.visible(theta, shape)


def test_blade_guesses_are_the_extrapolations_and_blade_visible():
    """_blade_guesses: the angles (bit for bit) and contrasts extrapolated from 0, 1 or 2
    measurements, the state (out of view, in view, in view to be searched) and the history
    of the blades out of view dropped."""
    rng = np.random.default_rng(76)
    blades = (BLADE, replace(BLADE, pivot_x_px=128.0, pivot_y_px=300.0, tip_px=180.0,
                             theta0_rad=-1.0, omega_rad_s=-40.0, t0_s=0.01),
              replace(BLADE, pivot_x_px=-50.0, pivot_y_px=128.0, theta0_rad=0.3))
    pivot = np.array([(b.pivot_x_px, b.pivot_y_px) for b in blades])
    axis = np.array([_axis_samples(b.hub_px, b.tip_px) for b in blades])
    kin = np.array([(b.theta0_rad, b.omega_rad_s, b.t0_s) for b in blades])
    states = []
    for _ in range(300):
        t = rng.uniform(0.0, 0.2)
        lists = [[(t - rng.uniform(2e-4, 6e-4) * (2 - k), rng.uniform(-math.pi, math.pi),
                   rng.normal(0.0, 50.0)) for k in range(rng.integers(0, 3))] for _ in blades]
        hist, n_hist = np.zeros((3, 2, 3)), np.array([len(h) for h in lists], dtype=np.int64)
        for b, h in enumerate(lists):  # the latest in row 1
            if h:
                hist[b, 2 - len(h):] = h
        theta, contrast, state = np.empty(3), np.empty(3), np.empty(3, np.int64)
        n_search = _blade_guesses(hist, n_hist, kin, t, pivot, axis, 256, 200, 0.3, theta,
                                  contrast, state)
        for b, blade in enumerate(blades):
            ref_theta, ref_c, seen = _guess_reference(blade, lists[b], t, (200, 256))
            assert theta[b] == ref_theta
            assert (math.isnan(contrast[b]) if ref_c is None else contrast[b] == ref_c)
            assert state[b] == (0 if not seen else 1 if lists[b] else 2)
            assert n_hist[b] == (len(lists[b]) if seen else 0)
            states.append(state[b])
        assert n_search == np.count_nonzero(state == 2)
    assert all(0.05 < np.mean(np.array(states) == s) < 0.8 for s in (0, 1, 2))
