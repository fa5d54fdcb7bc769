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
