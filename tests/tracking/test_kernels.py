"""Compiled tracking kernels against their NumPy twins."""

import math

import numpy as np

from tracking._kernels import _polygon_signed_distance
from tracking._vanes import Blade, _signed_distance_numpy


def test_polygon_signed_distance_matches_numpy_twin():
    rng = np.random.default_rng(41)
    for sense in (1.0, -1.0):
        blade = Blade(vane=0, pivot_x_px=256.0, pivot_y_px=600.0, hub_px=50.0, tip_px=400.0,
                      half_width_px=6.0, tip_bevel_px=15.0, theta0_rad=-1.3,
                      omega_rad_s=sense * 30.0)
        for _ in range(20):
            theta = rng.uniform(-math.pi, math.pi)
            poly = blade.corners(theta, grow_px=rng.choice([0.0, 1.5, -2.0]))
            x = rng.uniform(-50, 560, 3000)
            y = rng.uniform(-50, 700, 3000)
            # points on and next to the outline (ties between edges, zero distance)
            x[:4], y[:4] = poly[:, 0], poly[:, 1]
            d, bx, by = np.empty(x.size), np.empty(x.size), np.empty(x.size)
            _polygon_signed_distance(poly, x, y, d, bx, by)
            d0, bx0, by0 = _signed_distance_numpy(poly, x, y)
            np.testing.assert_allclose(d, d0, rtol=0, atol=1e-9)
            np.testing.assert_allclose(bx, bx0, rtol=0, atol=1e-9)
            np.testing.assert_allclose(by, by0, rtol=0, atol=1e-9)
            assert np.array_equal(d < 0, d0 < 0)


def test_angle_fit_window_lookup_selects_the_same_frames():
    from tracking._vanes import AngleFit

    rng = np.random.default_rng(42)
    fps = 4000.0
    t = np.arange(3000) / fps
    keep = rng.uniform(size=t.size) > 0.2
    t = t[keep]
    th = 0.3 + 20.0 * t + rng.normal(0, 1e-3, t.size)
    er = rng.uniform(5e-4, 2e-3, t.size)
    fit = AngleFit(t, th, er, 8 / fps)
    ref = AngleFit(t[::-1].copy(), th[::-1].copy(), er[::-1].copy(), 8 / fps)  # unsorted: full scan
    assert fit._sorted and not ref._sorted
    for tq in np.concatenate([t[::37], np.arange(0, 3000, 53) / fps, [-1.0, 10.0]]):
        a, b = fit(tq), ref(tq)
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12, equal_nan=True)


def test_bspline_least_squares_and_evaluation_match_scipy():
    """The compiled cubic least-squares spline against FITPACK (its reference twin)."""
    from scipy.interpolate import BSpline, LSQUnivariateSpline

    from tracking._kernels import _bspline_eval, _bspline_lsq
    from tracking._link import _Curve, _supported

    rng = np.random.default_rng(43)
    for n in (12, 60, 400):
        s = np.sort(rng.uniform(0, 300, n))
        xy = np.column_stack([np.sin(s / 30), np.cos(s / 17) * 5]) + rng.normal(0, 0.05, (n, 2))
        knots = _supported(s, np.linspace(s[0], s[-1], n // 6 + 2)[1:-1])
        t = np.concatenate([np.full(4, s[0]), knots, np.full(4, s[-1])])
        coef = np.empty((t.size - 4, 2))
        _bspline_lsq(t, s, xy, coef)
        u = np.concatenate([np.linspace(s[0], s[-1], 333), knots, s[[0, -1]]])
        curve = _Curve(s, xy, knots)
        for j in range(2):
            ref = LSQUnivariateSpline(s, xy[:, j], knots, k=3)
            np.testing.assert_allclose(coef[:, j], ref.get_coeffs(), rtol=0, atol=1e-9)
            for nu in range(3):
                np.testing.assert_allclose(curve(u, nu)[:, j], ref.derivative(nu)(u) if nu else ref(u),
                                           rtol=0, atol=1e-8 * 10 ** nu)
        out = np.empty((u.size, 2))
        _bspline_eval(t, 3, coef, u, out)
        np.testing.assert_allclose(out, BSpline(t, coef, 3)(u), rtol=0, atol=1e-12)


def test_supported_knots_keep_two_points_per_interval():
    from tracking._link import _supported

    s = np.r_[np.arange(0.0, 10.0), np.arange(30.0, 40.0)]  # a 20 px gap without points
    knots = np.arange(2.0, 40.0, 3.0)
    kept = _supported(s, knots)
    edges = np.concatenate([[s[0]], kept, [np.inf]])
    counts = [np.count_nonzero((s > a) & (s < b)) for a, b in zip(edges[:-1], edges[1:])]
    assert min(counts) >= 2 and kept.size >= 4
    assert not np.any((kept > 11.0) & (kept < 30.0))  # no knot alone inside the gap


def test_steger_candidates_match_numpy_twin():
    from _track_scenes import render, renderer, sine_curve

    from tracking._kernels import _steger_candidates
    from tracking._ridge import _candidates_numpy, _responses, sigma_for_width

    sigma = sigma_for_width(3.0)
    for polarity, sign in (("bright", 1.0), ("dark", -1.0)):
        img = render(renderer(snr=10, polarity=polarity), sine_curve(),
                     rng=np.random.default_rng(45)).astype(np.float32)
        _, rx, ry, rxx, rxy, ryy = _responses(img, sigma)
        mask = np.zeros(img.shape, dtype=bool)
        mask[100:140, 60:120] = True
        for m in (None, mask):
            ref = _candidates_numpy(rx, ry, rxx, rxy, ryy, sign, 20.0, m, 5)
            out = np.empty((6, img.size), dtype=np.float32)
            n = _steger_candidates(rx, ry, rxx, rxy, ryy, sign, 20.0,
                                   np.zeros((0, 0), bool) if m is None else m, 5, out)
            assert n == ref[0].size > 300
            np.testing.assert_array_equal(out[0, :n], ref[0])
            np.testing.assert_array_equal(out[1, :n], ref[1])
            for k in range(2, 6):  # normal, step, eigenvalue (libm rounding)
                np.testing.assert_allclose(out[k, :n], ref[k], rtol=1e-5, atol=1e-6)


def _project(x, y, px, py):
    """The compiled projection: nearest vertices by branch and bound, then the segments."""
    from tracking._kernels import _nearest_vertices, _project_on_polyline

    arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(px), np.diff(py)))])
    out = np.empty((4, x.size))
    _project_on_polyline(px, py, arc, x, y, _nearest_vertices(px, py, x, y), out)
    return out


def test_projection_on_a_polyline_matches_numpy_twin():
    from scipy.spatial import cKDTree

    from tracking._kernels import _nearest_vertices
    from tracking._link import _project_numpy

    rng = np.random.default_rng(46)
    s = np.arange(0.0, 400.0, 4.0)
    for px, py in ((30 + s, 200 + 60 * np.sin(s / 60)),  # stations 4 px apart along arc
                   (200 + 60 * np.sin(s / 60), 30 + s),  # the taller way round
                   (200 + 150 * np.cos(s / 64), 200 + 150 * np.sin(s / 64))):  # a closed loop
        x = rng.uniform(px.min() - 12, px.max() + 12, 2000)
        y = rng.uniform(py.min() - 12, py.max() + 12, 2000)
        _, k_ref = cKDTree(np.column_stack([px, py])).query(np.column_stack([x, y]))
        np.testing.assert_array_equal(_nearest_vertices(px, py, x, y), k_ref)
        got, ref = _project(x, y, px, py), _project_numpy(x, y, px, py)
        for a, b in zip(got, ref):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    # a point on the curve projects onto itself: offset 0, arc parameter along it
    px, py = 30 + s, 200 + 60 * np.sin(s / 60)
    u, d, tx, ty = _project(px[10:12] * 0.5 + px[11:13] * 0.5, py[10:12] * 0.5 + py[11:13] * 0.5,
                            px, py)
    np.testing.assert_allclose(d, 0.0, atol=1e-12)
    seg = np.hypot(np.diff(px), np.diff(py))
    np.testing.assert_allclose(u, np.cumsum(seg)[9:11] + 0.5 * seg[10:12], atol=1e-9)
    np.testing.assert_allclose(np.hypot(tx, ty), 1.0)


def test_running_median_of_nine_is_the_median_of_the_padded_window():
    """`_median9` (a median network) against `numpy.median` of the edge-padded window.

    Random lengths 1-40, normal values and small integers (many ties), every
    position: the same value exactly.
    """
    from tracking._kernels import _median9

    rng = np.random.default_rng(47)
    for trial in range(600):
        n = int(rng.integers(1, 41))
        v = rng.normal(size=n) if trial % 2 else rng.integers(0, 4, size=n).astype(float)
        padded = np.pad(v, 4, mode="edge")
        for i in range(n):
            assert _median9(v, i, n) == np.median(padded[i:i + 9])


def test_median_of_absolute_values_is_numpys():
    """`_abs_median` (a three-way quickselect) against `numpy.median(numpy.abs(v[pos]))`.

    Random lengths 1-600 (odd and even, above and below the insertion-sort
    size), subsets in any order, normal values, small integers (many ties),
    constants, sorted values and values over ten decades: the same value
    exactly; NaN gives NaN.
    """
    from tracking._kernels import _abs_median

    rng = np.random.default_rng(53)
    for trial in range(3000):
        n = int(rng.integers(1, 601))
        kind = trial % 5
        v = (rng.normal(size=n), rng.integers(-3, 4, n).astype(float), np.full(n, -0.5),
             np.sort(rng.normal(size=n)), rng.normal(size=n) * 10.0 ** rng.integers(-5, 5, n))[kind]
        pos = rng.permutation(n)[:int(rng.integers(1, n + 1))].astype(np.int64)
        assert _abs_median(v, pos) == np.median(np.abs(v[pos]))
    assert np.isnan(_abs_median(np.array([1.0, np.nan, 2.0]), np.arange(3)))


def _hypots(x, y):
    """`_hypot` over arrays, in a compiled loop (the way the kernels use it)."""
    import numba

    from tracking._kernels import _hypot

    @numba.njit(error_model="numpy")
    def run(x, y):
        out = np.empty(x.shape[0])
        for i in range(x.shape[0]):
            out[i] = _hypot(x[i], y[i])
        return out

    return run(x, y)


def test_hypot_is_within_an_ulp_and_equals_the_c_library():
    """`_hypot` against exact arithmetic and, with glibc >= 2.35, against its ``hypot``.

    Random pairs over wide ranges of size and ratio, near-equal parts, a
    negligible part, parts whose squares would under- or overflow, zeros and
    non-finite values. Exact reference: ``sqrt(x^2 + y^2)`` in 80-digit
    decimals; the error stays below one unit in the last place (and is
    mostly nought). glibc's ``hypot`` (what numba's ``math.hypot`` and
    ``numpy.hypot`` call there) computes the same operations, so the two
    are the same double -- the property that keeps the kernels' outputs
    those of ``math.hypot``.
    """
    import platform
    from decimal import Decimal, localcontext

    rng = np.random.default_rng(48)
    n = 4000
    size = 10.0 ** rng.uniform(-3, 3, n)
    x = rng.normal(size=n) * size
    y = np.concatenate([rng.normal(size=n // 4) * size[:n // 4],
                        x[n // 4:n // 2] * rng.uniform(0.99, 1.01, n // 4),  # near-equal
                        x[n // 2:3 * n // 4] * 10.0 ** rng.uniform(-20, -7, n // 4),  # negligible
                        np.round(x[3 * n // 4:] * 4) / 4])  # quarter pixels, ties of sizes
    x[3 * n // 4:] = np.round(x[3 * n // 4:] * 4) / 4
    scales = (1.0, 1e-150, 2.0 ** -470, 1e-300, 1e150, 2.0 ** 520, 1e300)
    xs = np.concatenate([x * k for k in scales])
    ys = np.concatenate([y * k for k in scales])
    h = _hypots(xs, ys)
    with localcontext() as ctx:
        ctx.prec, ctx.Emin, ctx.Emax = 80, -99999, 99999
        for a, b, v in zip(xs[::7].tolist(), ys[::7].tolist(), h[::7].tolist()):
            exact = (Decimal(a) ** 2 + Decimal(b) ** 2).sqrt()
            if exact > Decimal(np.finfo(float).max):
                assert v == np.inf
                continue
            ulp = Decimal(np.spacing(v)) if v > 0 else Decimal(5e-324)
            assert abs(Decimal(v) - exact) < ulp
    special = np.array([0.0, -0.0, 5e-324, 2.0 ** -1022, 1.0, -3.0, 1.7e308, np.inf, -np.inf, np.nan])
    sx, sy = (a.ravel() for a in np.meshgrid(special, special))
    got = _hypots(sx, sy)
    with np.errstate(over="ignore"):
        np.testing.assert_array_equal(got, np.hypot(sx, sy))  # inf, nan, zeros: IEEE rules
        libc = platform.libc_ver()
        if libc[0] == "glibc" and tuple(int(p) for p in libc[1].split(".")[:2]) >= (2, 35):
            np.testing.assert_array_equal(h, np.hypot(xs, ys))


def test_chain_knots_equal_the_numpy_rules_about_the_bend_threshold():
    """`_chain_knots` against `_link._knots` about the 0.32 rad per 8 px bend threshold.

    The kernel skips the angles when a bound on the turns rules out a bend
    (`_turns_below`); noisy arcs turning 0.28-0.36 rad per 8 px and straight
    or gently curved chains take both branches and give the same knots exactly.
    """
    from tracking._kernels import _chain_knots, _chord_length, _smoothed_tangent, _turns_below
    from tracking._link import _knots

    rng = np.random.default_rng(49)
    skipped = []
    for radius in (1e6, 200.0, 8 / 0.36, 8 / 0.33, 8 / 0.321, 8 / 0.319, 8 / 0.31, 8 / 0.28):
        for noise in (0.0, 0.05, 0.3):
            arc = np.arange(0.0, min(180.0, 5.0 * radius), 0.9)
            x = 20 + radius * np.sin(arc / radius) + rng.normal(0, noise, arc.size)
            y = 40 + radius * (1 - np.cos(arc / radius)) + rng.normal(0, noise, arc.size)
            s = _chord_length(x, y)
            np.testing.assert_array_equal(_chain_knots(s, x, y, 20.0), _knots(s, x, y, 20.0))
            tx, ty = _smoothed_tangent(s, x, y, 5)
            skipped.append(_turns_below(s, tx, ty, int(np.ceil(s[-1] - s[0] - 8.0)), 0.32))
    assert 3 <= sum(skipped) <= len(skipped) - 3  # both branches taken


def test_stable_argsort_equals_numpys_on_near_ordered_reversed_and_tied_keys():
    """`_stable_argsort` (insertion sort, merge sort past a budget) is numpy's stable argsort."""
    from tracking._kernels import _stable_argsort

    rng = np.random.default_rng(50)
    base = np.cumsum(rng.uniform(0.0, 1.0, 500))
    near = base.copy()
    swap = rng.choice(499, 6, replace=False)
    near[swap], near[swap + 1] = base[swap + 1], base[swap]  # a few neighbours swapped
    ties = np.round(base / 20.0)  # runs of equal keys
    for v in (near, ties, base[::-1].copy(), ties[::-1].copy(), rng.normal(size=500),
              rng.integers(0, 5, 500).astype(float), np.array([2.0, np.nan, 1.0, 1.0]),
              np.empty(0), np.array([3.0])):
        np.testing.assert_array_equal(_stable_argsort(v), np.argsort(v, kind="stable"))


def _band_spans_reference(vx, vy, step, radius, grow, h, w):
    """Pixel sets of `tracking._band_kernels._band_spans`' docstring, built pixel by pixel.

    Band 0: the pixels within `radius` of the vertices and of the points
    dividing each segment into parts of at most `step`, on image rows,
    filled from each row's first to its last column (unclamped; a row's
    chord may hold no pixel); band q: per row, the extreme columns of the
    chords of band 0's rows within ``grow[q - 1]`` (between its first and
    last row with a pixel), when they hold a column, grown by ``grow[q -
    1]``, rows beyond the image folded back (BORDER_REFLECT), columns
    clipped.
    """
    centres = []
    for k in range(len(vx)):
        parts = max(math.ceil(math.hypot(vx[k + 1] - vx[k], vy[k + 1] - vy[k]) / step), 1
                    ) if k + 1 < len(vx) else 1
        centres += [(vx[k] + p / parts * (vx[k + 1] - vx[k]) if p else vx[k],
                     vy[k] + p / parts * (vy[k + 1] - vy[k]) if p else vy[k]) for p in range(parts)]
    big = w + 1
    lo0, hi0 = np.full(h, big + w), np.full(h, -big)
    for cx, cy in centres:
        for y in range(max(math.ceil(cy - radius), 0), min(math.floor(cy + radius), h - 1) + 1):
            half = math.sqrt(max(radius ** 2 - (y - cy) ** 2, 0.0))
            lo0[y], hi0[y] = min(lo0[y], math.ceil(cx - half)), max(hi0[y], math.floor(cx + half))
    lo, hi = np.full((len(grow) + 1, h), w), np.full((len(grow) + 1, h), -1)
    rows = np.flatnonzero(lo0 <= hi0)
    lo[0, rows], hi[0, rows] = np.maximum(lo0[rows], 0), np.minimum(hi0[rows], w - 1)
    if not rows.size:
        return lo, hi
    ya, yb = rows[0], rows[-1]
    for q, g in enumerate(grow, start=1):
        for y in range(ya - g, yb + g + 1):  # the extremes of the rows ya..yb within g
            near = slice(max(y - g, ya), min(y + g, yb) + 1)
            a, b = lo0[near].min(), hi0[near].max()
            if a <= b:
                r = -y - 1 if y < 0 else (2 * h - y - 1 if y >= h else y)
                lo[q, r], hi[q, r] = min(lo[q, r], max(a - g, 0)), max(hi[q, r], min(b + g, w - 1))
    return lo, hi


def test_band_spans_equal_the_pixel_by_pixel_discs_and_growth():
    """Random polylines (vertices beyond the image, short and long segments, small and large
    radii, rows folded at both borders): the compiled spans are the reference's exactly."""
    from tracking._band_kernels import _band_spans

    rng = np.random.default_rng(43)
    for k in range(300):
        m, h, w = int(rng.integers(1, 10)), int(rng.integers(8, 70)), int(rng.integers(8, 70))
        vx, vy = rng.uniform(-20, w + 20, m), rng.uniform(-20, h + 20, m)
        if k % 3 == 0:  # a curve along the rows, as the band search's
            vx, vy = np.sort(vx), rng.uniform(0.3 * h, 0.7 * h) + rng.normal(0, 2, m)
        radius = float(rng.choice([0.4, rng.uniform(1, 4), rng.uniform(8, 14)]))
        grow = np.sort(rng.integers(1, h // 2, int(rng.integers(0, 4))))
        got = _band_spans(vx, vy, 4.5, radius, grow, h, w)
        ref = _band_spans_reference(vx, vy, 4.5, radius, grow.tolist(), h, w)
        np.testing.assert_array_equal(got[0], ref[0])
        np.testing.assert_array_equal(got[1], ref[1])


def test_masked_within_finds_exactly_the_masked_band_pixels():
    """`_masked_within` against the pixel test, for masks anywhere about the band (both axes)."""
    from tracking._band_kernels import _masked_within

    rng = np.random.default_rng(44)
    found = 0
    for k in range(400):
        h = w = 60
        lo = rng.integers(-5, 65, (1, h)).clip(0, w - 1)
        hi = (lo + rng.integers(-3, 25, (1, h))).clip(-1, w - 1)
        mask = rng.random((int(rng.integers(1, 40)), int(rng.integers(1, 40)))) < 0.01
        flip, mx0, my0 = bool(k % 2), int(rng.integers(-30, 60)), int(rng.integers(-30, 60))
        want = False
        for i in range(h):
            for x in range(lo[0, i], hi[0, i] + 1):
                my, mx = (x - my0, i - mx0) if flip else (i - my0, x - mx0)
                want |= bool(0 <= my < mask.shape[0] and 0 <= mx < mask.shape[1] and mask[my, mx])
        assert _masked_within(mask, flip, mx0, my0, lo, hi) == want
        found += want
    assert 40 < found < 360  # both answers are exercised
