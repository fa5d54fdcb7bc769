"""The gap stage's compiled and vectorised parts against their references."""

import math

import numpy as np
import pytest

from tracking._gap_kernels import GAP_FALLBACK, GAP_NAN, GAP_OK, _gaps
from tracking._gapstage import _fitted, _slide
from tracking._vanes import AngleFit, Blade, _local_outline, blade_gap

BLADES = (Blade(vane=0, pivot_x_px=150.0, pivot_y_px=400.0, hub_px=40.0, tip_px=300.0,
                half_width_px=6.0, tip_bevel_px=12.0, omega_rad_s=40.0),
          Blade(vane=1, pivot_x_px=300.0, pivot_y_px=420.0, hub_px=30.0, tip_px=330.0,
                half_width_px=5.0, omega_rad_s=-35.0))


def _curves(rng, n_frames):
    """Stations of wavy filaments (4 px apart in s, ~130 per frame), sorted by frame."""
    frames, s, x, y = [], [], [], []
    for f in range(n_frames):
        m = int(rng.integers(3, 140))
        ss = np.cumsum(rng.uniform(3.5, 4.5, m))
        amp, ph = rng.uniform(0, 60), rng.uniform(0, 2 * math.pi)
        frames.append(np.full(m, f))
        s.append(ss)
        x.append(150 + rng.uniform(-40, 40) + amp * np.sin(ss / 90 + ph))
        y.append(ss * rng.uniform(0.6, 1.0) + rng.normal(0, 0.3, m))
    return tuple(np.concatenate(v) for v in (frames, s, x, y))


def _kernel(stations, requests, rail):
    frame, s, x, y = stations
    f, k, theta = requests
    lo, hi = np.searchsorted(frame, f), np.searchsorted(frame, f, "right")
    out, status = np.empty((f.size, 3)), np.empty(f.size, np.int8)
    _gaps(s, x, y, lo, hi, k, theta, np.array([_local_outline(b, 0.0) for b in BLADES]),
          np.array([(b.pivot_x_px, b.pivot_y_px) for b in BLADES]), 1.5,
          math.nan if rail is None else rail, 6.0, out, status)
    return out, status, (lo, hi)


@pytest.mark.parametrize("rail", [None, 160.0, 330.0])
def test_gap_kernel_matches_blade_gap(rail):
    """Every request: the NumPy blade_gap's gap and blade point to 1e-9 px, NaN where it is NaN.

    Blades swept over the curves (overlapping, touching, far), curves that
    cross the rail row several times, stop short of it (the end extended)
    or miss it, frames with fewer than four stations.
    """
    rng = np.random.default_rng(61)
    stations = _curves(rng, 150)
    f = np.repeat(np.arange(150), 3)
    k = rng.integers(0, 2, f.size)
    theta = np.array([-math.pi / 2 + rng.uniform(-0.8, 0.8) for _ in f])
    theta[::17] = np.nan
    out, status, (lo, hi) = _kernel(stations, (f, k, theta), rail)
    _, s, x, y = stations
    ref = np.array([blade_gap(BLADES[kk], t, s[a:b], x[a:b], y[a:b], radius_px=1.5, rail_y_px=rail)
                    for a, b, kk, t in zip(lo, hi, k, theta)])
    assert not np.any(status == GAP_FALLBACK)
    np.testing.assert_array_equal(status == GAP_OK, np.isfinite(ref[:, 0]))
    assert np.all(np.isnan(out[status == GAP_NAN]))
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-9, equal_nan=True)
    assert (status == GAP_OK).sum() > 0.2 * f.size  # enough compared cases


@pytest.mark.parametrize("rail", [None, 160.0])
def test_frames_of_one_arc_length_grid_fitted_together_give_one_frames_values(rail):
    """Frames with the same arc lengths share one spline call (up to `_GROUP` of them): the
    same gaps, blade points and statuses, bit for bit, as one call per frame.

    Runs of frames on one grid longer than a group, other station counts and
    grids between them, a frame with a non-finite position (left to NumPy),
    frames whose requests have no angle, frames with one or two requests.
    """
    from tracking._gap_kernels import _GROUP

    rng = np.random.default_rng(64)
    frames, s, x, y = [], [], [], []
    n_frames = 5 * _GROUP
    for f in range(n_frames):
        m = 120 if f % 11 else 97  # every 11th frame another station count
        ss = 4.0 * np.arange(m) + (0.5 if f % 13 == 5 else 0.0)  # and another grid
        amp, ph = rng.uniform(0, 60), rng.uniform(0, 2 * math.pi)
        frames.append(np.full(m, f))
        s.append(ss)
        x.append(150 + rng.uniform(-40, 40) + amp * np.sin(ss / 90 + ph))
        y.append(ss * rng.uniform(0.6, 1.0) + rng.normal(0, 0.3, m))
    x[9][40] = np.nan
    stations = tuple(np.concatenate(v) for v in (frames, s, x, y))
    f = np.sort(np.concatenate([np.arange(n_frames), rng.choice(n_frames, n_frames // 2)]))
    k = rng.integers(0, 2, f.size)
    theta = -math.pi / 2 + rng.uniform(-0.8, 0.8, f.size)
    theta[np.isin(f, [3, 4, 17])] = np.nan
    out, status, _ = _kernel(stations, (f, k, theta), rail)
    assert (status == GAP_FALLBACK).sum() == (f == 9).sum() > 0
    assert (status == GAP_OK).sum() > 0.8 * f.size
    for frame in range(n_frames):
        mine = f == frame
        one, one_status, _ = _kernel(stations, (f[mine], k[mine], theta[mine]), rail)
        np.testing.assert_array_equal(status[mine], one_status)
        np.testing.assert_array_equal(out[mine], one)


def test_gap_kernel_leaves_unsorted_stations_to_numpy():
    rng = np.random.default_rng(62)
    frame, s, x, y = _curves(rng, 3)
    s[np.flatnonzero(frame == 1)[5]] = s[np.flatnonzero(frame == 1)[4]]  # a repeated station
    out, status, _ = _kernel((frame, s, x, y), (np.array([0, 1, 2]), np.array([0, 1, 0]),
                                                np.full(3, -math.pi / 2)), None)
    assert status[1] == GAP_FALLBACK and np.isnan(out[1]).all()
    assert status[0] != GAP_FALLBACK and status[2] != GAP_FALLBACK


def test_nearest_point_of_the_bounds_is_the_argmin_of_all_distances():
    """`_polygon_distance_at` is the batch kernel's distance point by point, bit for bit; `_pick`
    (distances only where the bound allows) and `_first_min` (bounds only where the blocks
    allow) give ``numpy.argmin`` over all the points' distances: the first of equal ones,
    with the kernel's bounds or looser ones.

    Points scattered about a corner (inside, outside, on the outline and its
    corners, repeated) or along an edge at a nearly constant gap (many
    distances within the bounds' slack of each other); one point.
    """
    from tracking._gap_kernels import _first_min, _lower, _paths, _pick, _planes
    from tracking._kernels import (_polygon_distance_at, _polygon_orientation,
                                   _polygon_signed_distance)

    rng = np.random.default_rng(71)
    for trial in range(300):
        blade = BLADES[trial % 2]
        poly = np.ascontiguousarray(blade.corners(rng.uniform(-math.pi, math.pi)))
        n = int(rng.integers(1, 60))
        a = int(rng.integers(0, 4))
        if trial % 2:  # a line along the edge from corner a, ~2 px off it
            edge = poly[(a + 1) % 4] - poly[a]
            out = np.array([edge[1], -edge[0]]) / np.hypot(*edge) * rng.choice([-1.0, 1.0])
            u, gap = np.sort(rng.uniform(-0.2, 1.2, n)), 2.0 + rng.normal(0, 0.02, n)
            x, y = (poly[a, c] + u * edge[c] + gap * out[c] for c in (0, 1))
        else:
            centre = poly[a] + rng.normal(0, 5, 2)
            x, y = centre[0] + rng.normal(0, 8, n), centre[1] + rng.normal(0, 8, n)
        on = rng.random(n) < 0.1  # on a corner or halfway along an edge
        k = rng.integers(0, 4, n)
        x[on] = 0.5 * (poly[k[on], 0] + poly[(k[on] + rng.integers(0, 2, on.sum())) % 4, 0])
        y[on] = 0.5 * (poly[k[on], 1] + poly[(k[on] + rng.integers(0, 2, on.sum())) % 4, 1])
        rep = rng.integers(0, n, n // 4 + 1)  # repeated points: equal distances
        x[rep], y[rep] = x[rep[0]], y[rep[0]]
        d, bx, by = np.empty(n), np.empty(n), np.empty(n)
        _polygon_signed_distance(poly, x, y, d, bx, by)
        orient = _polygon_orientation(poly)
        for i in range(n):
            assert _polygon_distance_at(poly, orient, x[i], y[i]) == (d[i], bx[i], by[i])
        planes = np.empty((4, 3))
        _planes(poly, planes)
        lb = np.array([_lower(planes, xi, yi) for xi, yi in zip(x, y)])
        lb -= rng.uniform(0, (0.0, 0.05, 3.0)[trial % 3], n)  # looser bounds: more candidates
        j = int(np.argmin(d))
        for start in (int(np.argmin(lb)), int(rng.integers(0, n))):  # any start: the same
            res = np.array([d[start], bx[start], by[start]])
            assert _pick(poly, x, y, lb, n, start, res) == j
            assert tuple(res) == (d[j], bx[j], by[j])
        paths = np.empty(n)
        for blocks in (paths[:_paths(x, y, paths)], paths[:0]):
            res[:] = np.nan
            assert _first_min(poly, planes, x, y, blocks, res, np.empty(n)) == j
            assert tuple(res) == (d[j], bx[j], by[j])


def test_piece_walked_up_is_the_searched_piece():
    from tracking._gap_kernels import _piece, _piece_from

    rng = np.random.default_rng(72)
    for _ in range(200):
        s = np.cumsum(rng.uniform(0.5, 4.0, int(rng.integers(2, 12))))
        i = int(rng.integers(0, s.size - 1))
        for u in np.concatenate([s[i:], s[i:] + 1e-9, rng.uniform(s[i], s[-1] + 5, 5)]):
            assert _piece_from(s, i, u) == _piece(s, u)


def test_vectorised_angle_fit_equals_the_scalar_fit():
    """_fitted against AngleFit.__call__ at every frame: windows with 0..17 frames, gaps, ends."""
    rng = np.random.default_rng(63)
    fps = 4000.0
    t = np.arange(4000) / fps
    keep = rng.uniform(size=t.size) > 0.3
    keep[1000:1030] = False  # a blade out of view
    keep[2000:2040:13] = True
    t = t[keep]
    th = 100.0 + 40.0 * t + 3.0 * t ** 2 + rng.normal(0, 2e-3, t.size)  # unwrapped: large angles
    er = rng.uniform(5e-4, 3e-3, t.size)
    fit = AngleFit(t, th, er, 8 / fps)
    query = np.concatenate([np.arange(-20, 4020) / fps, [np.nan]])
    got = _fitted(fit, query)
    ref = np.array([fit(q) for q in query])
    np.testing.assert_allclose(got[:, 0], ref[:, 0], rtol=0, atol=1e-10, equal_nan=True)  # rad
    np.testing.assert_allclose(got[:, 1:], ref[:, 1:], rtol=1e-9, atol=0, equal_nan=True)
    assert np.isnan(got[:, 0]).sum() > 20  # the empty windows stay NaN


def _pandas_angle_task(poses, vane, window_s):
    """Pass 1's task of one blade through a DataFrame: the reference of `_angle_tasks`."""
    p = poses[poses["status"] != "not_visible"]
    p = p[p["vane"] == vane].sort_values("frame")
    return (p["frame"].to_numpy(np.int64), p["t_s"].to_numpy(float), p["theta_rad"].to_numpy(),
            p["theta_err_rad"].to_numpy(), (p["status"] == "ok").to_numpy(), window_s)


def test_angle_tasks_from_arrow_equal_the_dataframe_selection():
    """Per blade: its visible poses in frame order, as filtering and sorting a DataFrame gives.

    Chunks in any order, poses of other vanes and not visible ones between,
    a vane without poses, repeated frames (the sort's order of ties), no
    poses at all.
    """
    import pyarrow as pa

    from tracking._gapstage import _angle_tasks
    from tracking._pipeline import _POSE_COLS, TrackOptions, _rows_table

    rng = np.random.default_rng(67)
    blades = BLADES + (Blade(vane=7, pivot_x_px=0.0, pivot_y_px=0.0, hub_px=10.0, tip_px=50.0,
                             half_width_px=4.0),)
    options = TrackOptions(blades=blades, angle_window_frames=5)
    chunks = []
    for start in rng.permutation(np.arange(0, 600, 100)):
        n = int(rng.integers(0, 300))
        rows = [(int(rng.integers(start, start + 100)), float(rng.uniform()),
                 int(rng.integers(0, 3)), float(rng.normal()), float(rng.uniform()), 1.0,
                 str(rng.choice(["ok", "not_visible", "lost", "flat"]))) for _ in range(n)]
        chunks.append(_rows_table(rows, _POSE_COLS))
    sizes = []
    for table in (pa.concat_tables(chunks), _rows_table([], _POSE_COLS)):
        tasks = _angle_tasks(table, options, 4000.0)
        assert len(tasks) == len(blades)
        for blade, task in zip(blades, tasks):
            ref = _pandas_angle_task(table.to_pandas(), blade.vane, 5 / 4000.0)
            assert task[5] == ref[5]
            for got, want in zip(task[:5], ref[:5]):
                assert got.dtype == want.dtype
                np.testing.assert_array_equal(got, want)
        sizes.append([len(task[0]) for task in tasks])
    assert min(sizes[0][:2]) > 100 and sizes[0][2] == 0 and sizes[1] == [0, 0, 0]


def test_slide_is_the_rail_points_distance_short_of_the_tip():
    """Blade pointing up (theta = -pi/2), leading edge on the +x side (omega < 0)."""
    blade = Blade(vane=0, pivot_x_px=100.0, pivot_y_px=300.0, hub_px=20.0, tip_px=200.0,
                  half_width_px=5.0, tip_bevel_px=10.0, omega_rad_s=-30.0)
    theta = np.full(4, -math.pi / 2)
    corner = blade.corners(-math.pi / 2)  # hub-leading, tip-leading, tip-trailing, hub-trailing
    lead_x = corner[1, 0]
    bx = np.array([lead_x, corner[1, 0], lead_x - 3.0, lead_x])
    by = np.array([300.0 - 150.0, corner[1, 1], 300.0 - 150.0, 300.0 - 150.0])
    gap = np.array([0.0, 0.0, 0.0, -0.4])
    sl, se = _slide(blade, theta, bx, by, gap, np.full(4, 0.1), 250.0)
    assert sl[0] == pytest.approx(50.0, abs=1e-9)  # 150 px along the axis of 200
    assert sl[1] == 0.0 and np.isnan(se[1])  # the tip corner: past the tip
    assert np.isnan(sl[2])  # not on the leading edge
    # the edge normal is along the rail here (n_x = 1): the ride offset does not move it
    assert sl[3] == pytest.approx(50.0, abs=1e-9) and se[3] == pytest.approx(0.0, abs=1e-12)
    assert np.isnan(_slide(blade, theta, bx, by, gap, se, None)[0]).all()


def test_gaps_in_threads_equal_one_call():
    """Pass 2 in ``workers`` threaded parts gives one call's values, bit for bit.

    The parts cut through frames too (a part fits its first frame's splines
    again); `_blade_gaps` with three threads must return the same arrays as
    with one.
    """
    from tracking._gapstage import MIN_THREADED_GAPS, _blade_gaps
    from tracking._pipeline import TrackOptions

    rng = np.random.default_rng(63)
    n_frames = 6 * MIN_THREADED_GAPS // 5
    f, s, x, y = _curves(rng, n_frames)
    first = np.searchsorted(f, np.arange(n_frames))
    last = np.searchsorted(f, np.arange(n_frames), "right")
    stations = {"s_px": s, "x_px": x, "y_px": y, "frame": np.arange(n_frames), "first": first,
                "last": last, "residual_px": np.full(n_frames, 0.05)}
    per_blade = []
    for _ in BLADES:
        fb = np.sort(rng.choice(n_frames, n_frames * 9 // 10, replace=False))
        fit = np.column_stack([-math.pi / 2 + rng.uniform(-0.8, 0.8, fb.size),
                               np.zeros((fb.size, 2))])
        per_blade.append((fb, fb / 4000.0, fit))
    assert sum(len(p[0]) for p in per_blade) >= 2 * MIN_THREADED_GAPS  # two threads at least
    one, three = (_blade_gaps(BLADES, per_blade, stations,
                              TrackOptions(blades=BLADES, workers=w, filament_width_px=3.0))
                  for w in (1, 3))
    assert np.isfinite(one[0][:, 0]).mean() > 0.2  # enough computed gaps
    for a, b in zip(one, three):
        np.testing.assert_array_equal(a, b)
