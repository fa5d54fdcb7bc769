"""_edge_correction_at (outlines placed in the kernel) against _edge_correction of Blade.corners."""

import math

import numpy as np

from tracking._ridge import _TABLE_D, _TABLE_Q, _edge_bias_table, detect_ridges, sigma_for_width
from tracking._vane_kernels import _edge_correction, _edge_correction_at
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
        _edge_correction_at(pts.x, pts.y, pts.strength, pivot, corners,
                            np.array(which, dtype=np.int64), np.array(angles, dtype=float),
                            np.array(contrasts, dtype=float), 1.0, *table, x, y)
        assert np.array_equal(x, ref_x) and np.array_equal(y, ref_y)
        assert (np.hypot(x - pts.x, y - pts.y) > 0.01).any() == bool(which)  # edges near
