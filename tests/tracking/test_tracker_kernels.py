"""The tracker's compiled per-frame steps against the NumPy and Python they replace, bit for bit."""

import math

import numpy as np

from tracking._ridge import _TABLE_D, _TABLE_Q, _edge_bias_table, detect_ridges, sigma_for_width
from tracking._vane_kernels import _coarse_maps, _edge_correction, _edge_correction_at
from tracking._vanes import Blade, _outline_tables

from test_vane_kernels import BLADE, _frame


def test_edge_correction_at_is_edge_correction_of_the_corner_points_bit_for_bit():
    """The same corrected points, bit for bit, for any subset and order of blades."""
    rng = np.random.default_rng(71)
    sigma = sigma_for_width(3.0)
    theta = -math.radians(50.0)
    img, _ = _frame(rng, theta)
    pts = detect_ridges(img, sigma=sigma, polarity="bright")
    blades = (BLADE, Blade(vane=2, pivot_x_px=240.0, pivot_y_px=240.0, hub_px=40.0, tip_px=230.0,
                           half_width_px=6.0, omega_rad_s=-30.0))
    pivot, _, corners, _ = _outline_tables(blades, (0.0,))
    corners = corners.reshape(-1, 4, 2)
    table = (3.0 * sigma + 3.5, _edge_bias_table(float(sigma), 3.0, 0.7),
             _TABLE_D[1] - _TABLE_D[0], _TABLE_Q[0], _TABLE_Q[1] - _TABLE_Q[0], 3.0)
    for which, angles, contrasts in (([0, 1], [theta, -math.radians(120.0)], [600.0, -450.0]),
                                     ([1, 0], [-2.1, theta + 1e-3], [-450.0, 600.0]),
                                     ([0], [theta], [600.0]), ([], [], [])):
        outlines = np.array([blades[b]._corner_points(a) for b, a in zip(which, angles)],
                            dtype=float).reshape(-1, 4, 2)
        ref_x, ref_y = np.empty(len(pts)), np.empty(len(pts))
        _edge_correction(pts.x, pts.y, pts.strength, outlines, np.array(contrasts, dtype=float),
                         1.0, *table, ref_x, ref_y)
        x, y = np.empty(len(pts)), np.empty(len(pts))
        latest = np.full((2, 2, 3), np.nan)  # the tracker's history: t, theta, contrast
        latest[which, 1, 1], latest[which, 1, 2] = angles, contrasts
        _edge_correction_at(pts.x, pts.y, pts.strength, pivot, corners,
                            np.array(which, dtype=np.int64), latest[:, 1], 1.0, *table, x, y)
        assert np.array_equal(x, ref_x) and np.array_equal(y, ref_y)
        assert (np.hypot(x - pts.x, y - pts.y) > 0.01).any() == bool(which)  # edges near


def test_coarse_maps_are_numpys_positions_and_box():
    """_coarse_maps: the positions, in-view flags and box of _coarse_angle's NumPy expressions."""
    rng = np.random.default_rng(72)
    r = np.linspace(62.0, 238.0, 24)
    for px, py, guess in ((128.0, 330.0, -1.6), (20.0, 240.0, -0.3), (128.0, 330.0, 1.7),
                          (-50.0, 100.0, rng.uniform(-3.0, 3.0))):
        cand = guess + np.arange(-0.35, 0.35 + 1e-12, 0.0115)
        c, s = np.cos(cand)[:, None], np.sin(cand)[:, None]
        offsets = (0.0, 15.0, -15.0)
        x = np.concatenate([px + r * c - o * s for o in offsets])
        y = np.concatenate([py + r * s + o * c for o in offsets])
        ok = (x >= 0) & (x <= 255) & (y >= 0) & (y <= 255)
        mx, my = np.empty(x.shape, np.float32), np.empty(x.shape, np.float32)
        got_ok, box = np.empty(x.shape, bool), np.empty(4, np.int64)
        seen = _coarse_maps(px, py, r, np.cos(cand), np.sin(cand), np.array(offsets), 256, 256,
                            mx, my, got_ok, box)
        assert seen == ok.sum() and np.array_equal(got_ok, ok)
        if not seen:
            continue
        x, y = x.astype(np.float32), y.astype(np.float32)
        x0, y0 = int(x[ok].min()), int(y[ok].min())
        assert box.tolist() == [x0, y0, min(int(x[ok].max()) + 1, 255),
                                min(int(y[ok].max()) + 1, 255)]
        assert np.array_equal(mx, x - np.float32(x0)) and np.array_equal(my, y - np.float32(y0))
