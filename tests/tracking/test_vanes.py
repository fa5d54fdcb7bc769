"""Vane angle, gap and sub-frame contact times."""

import math
from dataclasses import replace

import numpy as np
import pytest

from _track_scenes import render, renderer, straight_line
from filwind import UserError
from tracking._vanes import (Blade, _signed_distance_numpy, blade_gap, contact_events,
                             contact_state, fit_angle, measure_blade)

BLADE = Blade(vane=1, pivot_x_px=20.0, pivot_y_px=240.0, hub_px=40.0, tip_px=230.0,
              half_width_px=6.0)


def test_signed_distance_of_the_blade_outline():
    b = Blade(vane=2, pivot_x_px=0.0, pivot_y_px=0.0, hub_px=10.0, tip_px=50.0,
              half_width_px=4.0)
    x = np.array([30.0, 30.0, 60.0, 53.0, 5.0, 30.0])
    y = np.array([10.0, 1.0, 0.0, 8.0, 0.0, -4.0])
    d, bx, by = b.signed_distance(0.0, x, y)
    np.testing.assert_allclose(d, [6.0, -3.0, 10.0, 5.0, 5.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(np.c_[bx, by][:3], [[30, 4], [30, 4], [50, 0]], atol=1e-12)
    # rotating points and blade together changes nothing
    th = 0.7
    c, s = math.cos(th), math.sin(th)
    d2, _, _ = b.signed_distance(th, c * x - s * y, s * x + c * y)
    np.testing.assert_allclose(d2, d, atol=1e-12)
    with pytest.raises(UserError, match="hub_px"):
        Blade(vane=3, pivot_x_px=0, pivot_y_px=0, hub_px=5, tip_px=5, half_width_px=1)
    # a chamfered trailing tip (omega > 0: leading side +n = +y, trailing side -y)
    bev = Blade(vane=4, pivot_x_px=0.0, pivot_y_px=0.0, hub_px=10.0, tip_px=50.0,
                half_width_px=4.0, tip_bevel_px=6.0, omega_rad_s=1.0)
    np.testing.assert_allclose(bev.corners(0.0), [[10, 4], [50, 4], [44, -4], [10, -4]])
    d, _, _ = bev.signed_distance(0.0, np.array([49.0, 49.0]), np.array([3.0, -3.5]))
    assert d[0] < 0 < d[1]  # the chamfer cut off the trailing tip corner
    grown = bev.corners(0.0, grow_px=1.0)
    dg, _, _ = bev.signed_distance(0.0, grown[:, 0], grown[:, 1])
    assert np.all(dg >= 1.0 - 1e-9)
    # at any angle and pivot: corner = pivot + r (cos, sin) + side h (-sin, cos)
    moved = Blade(vane=5, pivot_x_px=7.0, pivot_y_px=-3.0, hub_px=10.0, tip_px=50.0,
                  half_width_px=4.0, tip_bevel_px=6.0, omega_rad_s=-1.0)
    d_, n_ = np.array([c, s]), -np.array([-s, c])  # omega < 0: leading side is -n
    expect = [np.array([7.0, -3.0]) + r * d_ + side * 4.0 * n_
              for r, side in ((10, 1), (50, 1), (44, -1), (10, -1))]
    np.testing.assert_allclose(moved.corners(th), expect, atol=1e-12)
    grown = moved.corners(th, grow_px=1.5)
    dg, _, _ = moved.signed_distance(th, grown[:, 0], grown[:, 1])
    assert np.all(dg >= 1.5 - 1e-9)


def test_blade_mask_with_a_hole_is_a_band_along_the_outline():
    """mask(grow, hole) = mask(grow) minus mask(hole); centres >= 1 px inside the band set."""
    theta, origin, shape = -0.9, (15, 40), (200, 180)
    full = BLADE.mask(theta, shape, grow_px=2.9, origin=origin)
    band = BLADE.mask(theta, shape, grow_px=2.9, origin=origin, hole_px=-0.5)
    np.testing.assert_array_equal(band, full & ~BLADE.mask(theta, shape, grow_px=-0.5,
                                                           origin=origin))
    yy, xx = np.mgrid[:shape[0], :shape[1]]
    x, y = xx.ravel() + origin[0], yy.ravel() + origin[1]
    # distances to the grown and to the shrunk (mitred) outlines
    d_out, d_in = (_signed_distance_numpy(BLADE.corners(theta, grow_px=g), x, y)[0].reshape(shape)
                   for g in (2.9, -0.5))
    inner, outer = (d_out < -1.0) & (d_in > 1.0), (d_out > 1.0) | (d_in < -1.0)
    assert inner.sum() > 500 and band[inner].all() and not band[outer].any()


def test_blade_angle_per_frame_at_snr10():
    """Vane SNR 5 (600 DN on 120 DN noise); with a filament crossing the blade."""
    rng = np.random.default_rng(3)
    rend = renderer(snr=10)
    line = straight_line(y0=120.0, slope=0.04)
    errs, stated = [], []
    for _ in range(8):
        th = -math.radians(rng.uniform(45, 65))
        img = render(rend, line, rng=rng, vanes=[BLADE.corners(th)])
        pose = measure_blade(img, BLADE, th + math.radians(rng.uniform(-2, 2)))
        assert pose.status == "ok" and pose.n_arcs >= 100
        assert pose.contrast == pytest.approx(600.0, rel=0.05)
        errs.append(pose.theta_rad - th)
        stated.append(pose.theta_err_rad)
    rms = math.sqrt(np.mean(np.square(errs)))
    assert math.degrees(rms) <= 0.06  # ~0.2 px at the tip (r = 230 px)
    assert 0.3 <= rms / math.sqrt(np.mean(np.square(stated))) <= 3.0  # honest error bars
    assert measure_blade(img, BLADE, math.radians(90)).status == "not_visible"


def test_angle_fit_recovers_constant_rotation():
    rng = np.random.default_rng(4)
    t = np.arange(40) / 4000.0
    omega = 120.0  # rad/s
    theta = 0.3 + omega * t + rng.normal(0, 4e-4, t.size)
    fit = fit_angle(t, theta, np.full(t.size, 4e-4), window_s=8 / 4000.0)
    val, slope, err = fit(0.00501)
    assert val == pytest.approx(0.3 + omega * 0.00501, abs=4 * err)
    assert err < 4e-4  # pooling over the window beats one frame
    assert slope == pytest.approx(omega, rel=0.02)


def _contact_state_loop(gap_px, band_px):
    """:func:`contact_state` frame by frame: the reference of the array version."""
    out = np.zeros(len(gap_px), dtype=bool)
    state = False
    for k, g in enumerate(np.asarray(gap_px, float)):
        if math.isfinite(g):
            state = g <= band_px if state else g <= 0.0
        out[k] = state
    return out


def test_contact_state_on_arrays_is_the_frame_by_frame_state():
    rng = np.random.default_rng(11)
    cases = [np.zeros(0), np.array([np.nan]), np.array([-0.5]), np.array([0.5]),
             np.array([0.0, np.nan, 0.7, np.inf, 1.5, -np.inf, 0.3])]
    for n in (2, 7, 50, 3000):
        g = np.cumsum(rng.normal(0, 0.6, n)) + rng.normal(0, 0.2, n)
        g[rng.random(n) < 0.1] = np.nan
        g[rng.random(n) < 0.05] = rng.choice([0.0, 1.0, -1.0, np.inf, -np.inf])
        cases.append(g)
    for g in cases:
        # the documented band, none, and the bands where a gap swaps the state
        for band in (1.0, 0.0, 0.3, -0.4, np.nan, np.inf):
            got = contact_state(g, band_px=band)
            assert got.dtype == bool and got.shape == g.shape
            np.testing.assert_array_equal(got, _contact_state_loop(g, band))


def _events(gap, t, noise, rng):
    g = gap(t) + rng.normal(0, noise, t.size)
    return contact_events(1, t, g, np.full(t.size, noise), n_fit=4)


def test_contact_time_overlapping_blade_and_pushing_blade():
    """Target: RMS <= 0.05 frame. Gap noise 0.03 px, gap speed 1.5 px/frame."""
    rng = np.random.default_rng(5)
    fps = 4000.0
    t = np.arange(60) / fps
    err_cross, err_push, stated = [], [], []
    for _ in range(20):
        t1 = rng.uniform(15, 20) / fps
        t2 = t1 + rng.uniform(15, 25) / fps
        v = 1.5 * fps  # px/s
        # blade sweeps across the filament (overlap): gap keeps falling, then rises
        cross = lambda tt: np.where(tt < 0.5 * (t1 + t2), v * (t1 - tt), v * (tt - t2))  # noqa: E731
        ev = _events(cross, t, 0.03, rng)
        assert [e.kind for e in ev] == ["contact_start", "contact_end"]
        err_cross += [(ev[0].t_s - t1) * fps, (ev[1].t_s - t2) * fps]
        stated += [ev[0].t_err_s * fps, ev[1].t_err_s * fps]
        # filament riding on the vane: gap pinned at zero while in contact
        push = lambda tt: np.where((tt > t1) & (tt < t2), 0.0,  # noqa: E731
                                   np.where(tt <= t1, v * (t1 - tt), v * (tt - t2)) + 0.0)
        g = push(t) + rng.normal(0, 0.03, t.size)
        g[(t > t1) & (t < t2)] = -np.abs(g[(t > t1) & (t < t2)])  # in contact: <= 0
        ev = contact_events(1, t, g, np.full(t.size, 0.03), n_fit=4)
        assert [e.kind for e in ev] == ["contact_start", "contact_end"]
        err_push += [(ev[0].t_s - t1) * fps, (ev[1].t_s - t2) * fps]
    assert math.sqrt(np.mean(np.square(err_cross))) <= 0.05
    assert math.sqrt(np.mean(np.square(err_push))) <= 0.05
    rms, typical = math.sqrt(np.mean(np.square(err_cross))), np.median(stated)
    assert 0.3 <= rms / typical <= 3.0


def test_gap_of_a_filament_curve_is_refined_between_stations():
    blade = Blade(vane=1, pivot_x_px=100.0, pivot_y_px=200.0, hub_px=10.0,
                  tip_px=95.5, half_width_px=5.0)
    s = np.arange(0.0, 200.0, 4.0)  # stations 4 px apart on the line y = 100
    x, y = s, np.full(s.size, 100.0)
    # blade pointing up (theta = -pi/2): tip edge at y = 104.5, 4.5 px below the line
    gap, bx, by = blade_gap(blade, -math.pi / 2, s, x + 1.3, y, radius_px=1.5)
    assert gap == pytest.approx(4.5 - 1.5, abs=1e-6)
    assert by == pytest.approx(104.5) and abs(bx - 100.0) <= 5.0
    # tilted: the nearest blade point is a tip corner, between two stations
    theta = -math.pi / 2 + 0.1
    gap, bx, by = blade_gap(blade, theta, s, x + 1.3, y, radius_px=1.5)
    corner = blade.corners(theta)
    k = int(np.argmin(corner[:, 1]))
    assert (bx, by) == pytest.approx(tuple(corner[k]), abs=1e-9)
    assert gap == pytest.approx(corner[k, 1] - 100.0 - 1.5, abs=1e-3)


def test_gap_spline_is_scipys_cubic_spline_bit_for_bit():
    from scipy.interpolate import CubicSpline

    from tracking._vanes import _cubic_spline

    rng = np.random.default_rng(6)
    for n in (3, 4, 5, 17, 126):
        s = np.cumsum(rng.uniform(0.5, 5.0, n))
        for v in (rng.normal(0, 50, n), rng.normal(0, 50, (n, 2))):
            ref, got = CubicSpline(s, v), _cubic_spline(s, v)
            t = np.linspace(s[0] - 3.0, s[-1] + 3.0, 500)
            np.testing.assert_array_equal(got.c, ref.c)
            np.testing.assert_array_equal(got(t), ref(t))
            np.testing.assert_array_equal(got(t, 1), ref(t, 1))
            if v.ndim == 1:
                np.testing.assert_array_equal(got.solve(0.0, extrapolate=False),
                                              ref.solve(0.0, extrapolate=False))
    with pytest.raises(ValueError, match="increasing"):
        _cubic_spline(np.array([0.0, 1.0, 1.0, 2.0]), np.zeros(4))


def test_frame_outline_is_none_exactly_when_the_outline_box_is_beyond_a_side():
    """Blade._frame_outline (which skips the corners when the padded axis is beyond a side)
    gives the corners and their box, and None exactly when that box lies beyond one side
    of [0, w] x [0, h], also for boxes just beyond or just inside a side."""
    rng = np.random.default_rng(74)
    w, h = 256, 200
    blades = (BLADE, Blade(vane=6, pivot_x_px=128.0, pivot_y_px=330.0, hub_px=60.0,
                           tip_px=200.0, half_width_px=6.0, tip_bevel_px=20.0,
                           omega_rad_s=-2.0))
    outcomes = []
    for blade in blades:
        for grow in (-4.0, 0.0, 0.5, 3.1):
            for theta in rng.uniform(-math.pi, math.pi, 300):
                pts = blade.corners(theta, grow_px=grow)
                lo, hi = pts.min(axis=0), pts.max(axis=0)
                # shift the pivot so that the box just touches a side (+-1e-9 px) now and then
                moved = blade
                if rng.uniform() < 0.3:
                    edge = rng.integers(4)
                    gap = [hi[0], lo[0] - w, hi[1], lo[1] - h][edge] + rng.choice([-1e-9, 1e-9])
                    dx, dy = [(-gap, 0), (-gap, 0), (0, -gap), (0, -gap)][edge]
                    moved = replace(blade, pivot_x_px=blade.pivot_x_px + dx,
                                    pivot_y_px=blade.pivot_y_px + dy)
                    pts = moved.corners(theta, grow_px=grow)
                    lo, hi = pts.min(axis=0), pts.max(axis=0)
                beyond = hi[0] < 0 or lo[0] > w or hi[1] < 0 or lo[1] > h
                got = moved._frame_outline(theta, grow, w, h)
                assert (got is None) == beyond
                if got is not None:
                    np.testing.assert_array_equal(np.array(got[0]), pts)
                    assert got[1] == tuple(lo) and got[2] == tuple(hi)
                outcomes.append(beyond)
    assert 0.2 < np.mean(outcomes) < 0.8


def _catch_errors(gaps, seed: int) -> np.ndarray:
    """`contact_start` errors (frames) of 20 catches at random phases.

    Gaps from ``gaps(t, t1, rng)`` (t: frame times, t1: the catch, s); stated gap
    errors 0.03 px, 4000 frames/s, the catch between frames 12 and 13.
    """
    rng = np.random.default_rng(seed)
    fps = 4000.0
    t = np.arange(30) / fps
    errs = []
    for _ in range(20):
        t1 = rng.uniform(12, 13) / fps
        ev = [e for e in contact_events(1, t, gaps(t, t1, rng), np.full(t.size, 0.03), n_fit=4,
                                        band_px=1.0) if e.kind == "contact_start"]
        errs.append((ev[0].t_s - t1) * fps)
    return np.array(errs)


def test_fast_catch_with_riding_scatter_is_extrapolated_not_interpolated():
    """A caught filament's riding gaps scatter more than stated: no overlap is read into them.

    The blade approaches at 14.7 px/frame and catches the filament, which
    then rides it with a scatter of 0.15 px against stated errors of 0.03 px;
    the first two riding frames fall by 0.13-0.3 px (more than 3 stated
    errors), which an overlap interpolation would take for the blade moving
    on over the filament, putting the catch up to a frame late. The
    free-side extrapolation stays within 0.1 frame (the catch of
    `filwind synth --example` is 0.03 frame late).
    """
    def gaps(t, t1, rng):
        g = np.where(t <= t1, 14.7 * 4000.0 * (t1 - t), rng.normal(0.1, 0.15, t.size))
        k = int(np.flatnonzero(t > t1)[0])  # the first riding frame
        g[k] = -rng.uniform(0.0, 0.05)
        g[k + 1] = g[k] - rng.uniform(0.13, 0.3)
        return g

    assert np.max(np.abs(_catch_errors(gaps, 11))) <= 0.1


def test_overlap_saturating_at_the_blade_width_is_interpolated():
    """A blade overlapping the filament drives the gap to minus its half width and stays there.

    Approach at 5.4 px/frame, the gap saturating at -7.5 px (the throughput
    footage's blades): the contact side falls slower than the approach, yet
    deeper than the hysteresis band, so the crossing is interpolated; a
    riding-filament extrapolation to the contact level (-4 px there) would
    put it 0.8 frame late.
    """
    def gaps(t, t1, rng):
        return np.maximum(5.4 * 4000.0 * (t1 - t), -7.5) + rng.normal(0.0, 0.03, t.size)

    assert np.max(np.abs(_catch_errors(gaps, 12))) <= 0.1
