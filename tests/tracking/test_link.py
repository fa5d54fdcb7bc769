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


def _spurious(sx: np.ndarray, sy: np.ndarray) -> RidgePoints:
    """Bright ridge points at `sx, sy` with a plain normal, width 3 px and full strength."""
    n = sx.size
    return RidgePoints(sx, sy, np.zeros(n), np.ones(n), np.full(n, 3.0), np.full(n, 500.0),
                       np.full(n, 100.0), "bright", SIGMA, 0.0)


def _off_curve_points(rng, curve, n: int, offset_px: tuple[float, float]) -> RidgePoints:
    """`n` isolated noise points `offset_px` (lo, hi) above or below `curve`, x in 20..235."""
    sx = rng.uniform(20, 235, n)
    return _spurious(sx, np.interp(sx, curve.x, curve.y)
                     + rng.choice([-1, 1], n) * rng.uniform(*offset_px, n))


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
    extra = _spurious(sx, sy)
    both = RidgePoints.concatenate([kept, extra], polarity="bright", sigma=SIGMA, threshold=0.0)
    line = link_centreline(both)
    assert line.n_rejected >= sx.size - 2  # spurious points are not in the filament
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
    extra = _off_curve_points(np.random.default_rng(8), full, 15, (3, 8))
    both = RidgePoints.concatenate([pts, extra], polarity="bright", sigma=SIGMA, threshold=0.0)
    noisy = link_along(both, prior_x, prior_y, band_px=10.0)
    assert noisy.n_rejected >= extra.x.size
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


def _apex_points(seed):
    """Points of a filament pushed into a sharp apex (radius ~12 px, as by a vane edge)."""
    u = np.linspace(-140, 140, 1400)
    poly = np.column_stack([128 + u * 0.9, 80 + 20 * np.exp(-0.5 * (u / 17.0) ** 2)])
    return _points(seed, poly=poly)


def test_compiled_smoothing_matches_its_numpy_twin():
    """`_smooth` (one compiled call) against `_smooth_numpy` on chains that exercise every branch.

    A sine at SNR 10 and noise-free, a sharp apex (dense knots), a chain with
    points moved 1.5 px off the curve (the outlier passes), one with 0.3 px
    of noise across it (an outlier limit above 0.5 px: the kernel's robust
    sd is then its median, else it knows the limit is 0.5 px without it),
    one with a bridged 15 px gap (stations without points), with and
    without the curvature correction: the same stations, kept points and
    residual to 1e-9 px.
    """
    from tracking._link import _bridge, _chord, _knots, _smooth, _smooth_numpy, order_chains

    pts = _points(11)[0]
    bad = np.random.default_rng(14).choice(len(pts), 12, replace=False)
    moved = RidgePoints(pts.x, pts.y + np.isin(np.arange(len(pts)), bad) * 1.5, pts.nx, pts.ny,
                        pts.width, pts.strength, pts.response, "bright", SIGMA, 0.0)
    noisy = RidgePoints(pts.x, pts.y + np.random.default_rng(15).normal(0.0, 0.3, len(pts)), pts.nx,
                        pts.ny, pts.width, pts.strength, pts.response, "bright", SIGMA, 0.0)
    cases = [(pts, LinkOptions()), (_points(12, snr=0.0)[0], LinkOptions(curvature_correction=False)),
             (_apex_points(13)[0], LinkOptions()), (moved, LinkOptions(knot_px=15.0)),
             (noisy, LinkOptions()), (pts.subset((pts.x < 100) | (pts.x > 115)), LinkOptions())]
    for k, (p, opts) in enumerate(cases):
        q = pts if p is moved or p is noisy else p  # moved points keep the order of the true ones
        chain = _bridge(np.column_stack([q.x, q.y]), order_chains(q, link_px=1.9, max_turn_deg=30),
                        max_gap_px=24.0, max_turn_deg=30.0)[0]
        a = _smooth(p, chain, options=opts, psf_px=0.7)
        b = _smooth_numpy(p, chain, options=opts, psf_px=0.7)
        assert a.s.size == b.s.size > 40 and a.n_rejected == b.n_rejected
        np.testing.assert_array_equal(a.s, b.s)
        for name in ("x", "y", "fit_x", "fit_y", "width", "strength"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.points.x, b.points.x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.points.y, b.points.y, rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.residual_sd, b.residual_sd, rtol=0, atol=1e-9)
        if k == 2:  # the apex: knots closer than knot_px
            s = _chord(a.points.x, a.points.y)
            assert np.diff(_knots(s, a.points.x, a.points.y, opts.knot_px)).min() < 10.0
        if k == 3:  # the moved points are outliers
            assert a.n_rejected - (len(p) - chain.size) >= 6
        if k == 4:  # a robust sd above 0.5 / 4 px: the limit is 4 sd
            assert a.residual_sd > 0.2
        if k == 5:  # the gap: stations without points take their neighbours' width
            assert np.diff(a.points.x).max() > 12.0


def test_compiled_ordering_along_a_prior_matches_its_numpy_twin():
    """`_order_along` against `_order_along_numpy`: same status, order, runs and joins."""
    from tracking._kernels import _order_along
    from tracking._link import _order_along_numpy

    pts, _ = _points(15)
    full = link_centreline(pts)
    noise = _off_curve_points(np.random.default_rng(15), full, 25, (2, 9))
    cat = lambda *p: RidgePoints.concatenate(list(p), polarity="bright", sigma=SIGMA,  # noqa: E731
                                             threshold=0.0)
    cases = [(cat(pts, noise), 2.0, 0), (pts.subset((pts.x < 90) | (pts.x > 130)), 0.0, 0),
             (pts.subset((pts.x < 100) | (pts.x > 103)), 1.0, 0),
             (cat(pts, pts.shifted(0.0, 4.0)), 2.0, 2), (pts, 15.0, 1)]
    o = LinkOptions()
    cos_max, sin_max = np.cos(np.radians(o.max_turn_deg)), np.sin(np.radians(o.max_turn_deg))
    for p, dy, status in cases:
        px, py = full.x + 1.0, full.y + dy
        got = _order_along(p.x, p.y, p.nx, p.ny, px, py, 10.0, sin_max, o.link_px, cos_max,
                           o.min_points)
        ref = _order_along_numpy(p, px, py, band_px=10.0, options=o)
        assert got[0] == ref[0] == status
        np.testing.assert_array_equal(got[1], ref[1])
        np.testing.assert_allclose(got[2], ref[2], rtol=0, atol=1e-12)
    assert ref[1].size == 0 and got[2].shape == (0, 6)
    gap = _order_along_numpy(cases[1][0], full.x + 1.0, full.y, band_px=10.0, options=o)[2]
    assert gap.shape == (1, 6) and 40 < gap[0, 0] < 50 and gap[0, 1] == 1.0  # one long join


def test_prediction_at_constant_velocity_and_its_numpy_twin():
    """Concentric arcs growing 2 px per frame: the next arc is predicted, the error measured.

    Stations 4 px apart on arcs of radius 100 and 102 px: the prediction
    lies on radius 104 (to the 0.02 px sagitta of the 4 px chords), the
    current arc is 0.5 px from a prediction of radius 101.5, and the
    added end vertices continue the end segments for `extend_px`. The
    compiled kernel equals its NumPy twin (noisy stations, 1e-12 px).
    """
    from types import SimpleNamespace

    from tracking._kernels import _predict_along
    from tracking._link import _predict_numpy, predict_next

    ang = np.arange(0.3, 2.6, 4.0 / 101.0)
    arc = lambda r: SimpleNamespace(x=128 + r * np.cos(ang), y=200 - r * np.sin(ang))  # noqa: E731
    old, cur, guess = arc(100.0), arc(102.0), arc(101.5)
    err, x, y = predict_next(old, cur, (guess.x, guess.y), extend_px=6.0)
    assert abs(err - 0.5) <= 0.03
    assert x.size == ang.size + 4  # two vertices (3 and 6 px) beyond each end
    np.testing.assert_allclose(np.hypot(x[2:-2] - 128, y[2:-2] - 200), 104.0, atol=0.02)
    np.testing.assert_allclose(np.hypot(x[0] - x[2], y[0] - y[2]), 6.0, atol=1e-9)
    np.testing.assert_allclose(np.hypot(x[-1] - x[-3], y[-1] - y[-3]), 6.0, atol=1e-9)
    assert predict_next(old, cur)[0] == 0.0  # nothing predicted: no error
    rng = np.random.default_rng(47)
    jitter = lambda a: a + rng.normal(0, 0.2, a.size)  # noqa: E731
    args = (jitter(old.x), jitter(old.y), jitter(cur.x), jitter(cur.y), guess.x, guess.y)
    for extend in (0.0, 6.0, 9.0):
        got, ref = _predict_along(*args, extend), _predict_numpy(*args, extend)
        assert abs(got[0] - ref[0]) <= 1e-12
        np.testing.assert_allclose(got[1], ref[1], rtol=0, atol=1e-12)
        np.testing.assert_allclose(got[2], ref[2], rtol=0, atol=1e-12)


def _bridge_by_pairs(xy, chains, *, max_gap_px, max_turn_deg, hidden, max_hidden_gap_px):
    """Reference of :func:`tracking._link._bridge`: every end pair of every chain pair
    tested in the loop order ``a, b, ra, rb``, a join kept when its gap is shorter."""
    from tracking._link import _end_state

    chains = [c for c in chains if len(c) >= 2]
    cos_max = np.cos(np.radians(max_turn_deg))
    while len(chains) > 1:
        best = None
        for a in range(len(chains)):
            for b in range(len(chains)):
                for ra in (False, True):
                    for rb in (False, True):
                        ca = chains[a][::-1] if ra else chains[a]
                        cb = chains[b][::-1] if rb else chains[b]
                        pa, ta = _end_state(xy, ca, True)
                        pb, tb = _end_state(xy, cb, False)
                        gap = float(np.hypot(*(pb - pa)))
                        u = (pb - pa) / gap if gap > 0 else ta
                        if (a == b or (best is not None and gap >= best[0])
                                or (gap > max_gap_px and not (gap <= max_hidden_gap_px
                                                              and hidden(pa, pb)))
                                or (len(ca) >= 3 and np.dot(u, ta) < cos_max)
                                or (len(cb) >= 3 and np.dot(u, -tb) < cos_max)):
                            continue
                        best = (gap, a, b, ca, cb)
        if best is None:
            break
        chains = [c for k, c in enumerate(chains) if k not in best[1:3]] + [
            np.concatenate(best[3:])]
    chains.sort(key=len, reverse=True)
    return chains


def test_bridging_takes_the_join_of_the_pairwise_greedy_rule():
    """:func:`_bridge` joins what testing every end pair in loop order joins.

    Random straight chains, half of them on the integer grid in the eight
    grid directions (many equal gaps: the tie order decides), ends hidden by
    a rule on their coordinates; `hidden` is asked once per end pair at most
    (checked off the grid, where no two ends coincide).
    """
    from tracking._link import _bridge

    rng = np.random.default_rng(53)
    joined = hidden_joins = 0
    for trial in range(400):
        grid = trial % 2 == 0
        xy, chains = [], []
        for _ in range(int(rng.integers(2, 8))):
            n = int(rng.integers(1, 10))
            ang = rng.integers(0, 8) * np.pi / 4 if grid else rng.uniform(0, 2 * np.pi)
            step = np.array([np.cos(ang), np.sin(ang)])
            start = rng.integers(0, 30, 2) if grid else rng.uniform(0, 50, 2)
            line = start + np.arange(n)[:, None] * (np.round(step) if grid else step)
            chains.append(sum(map(len, xy)) + np.arange(n))
            xy.append(line if grid else line + rng.normal(0, 0.2, line.shape))
        xy = np.concatenate(xy)
        order = rng.permutation(len(xy))  # chains of scattered point indices
        xy, chains = xy[order], [np.argsort(order)[c] for c in chains]
        asked = []

        def hidden(p, q):
            asked.append((*p, *q))
            return bool((p[0] + q[1]) % 5.0 < 2.5)

        kw = dict(max_gap_px=float(rng.choice([2.0, 6.0])), max_turn_deg=float(rng.choice([30, 60])),
                  max_hidden_gap_px=30.0)
        got = _bridge(xy, chains, hidden=hidden, **kw)
        assert grid or len(set(asked)) == len(asked)  # (grid chains share positions)
        ref = _bridge_by_pairs(xy, chains, hidden=hidden, **kw)
        assert len(got) == len(ref) and all(np.array_equal(g, r) for g, r in zip(got, ref))
        joined += len(chains) - len(got)
        hidden_joins += any(np.hypot(*np.diff(xy[g], axis=0).T).max() > kw["max_gap_px"]
                            for g in got)
    assert joined > 400 and hidden_joins > 50  # the rules were exercised


def _chains_by_scipy_defaults(points, *, link_px, max_turn_deg):
    """Reference of :func:`tracking._link.order_chains` built with scipy's own conversions
    (``coo_matrix.tocsr``, ``mst + mst.T``, undirected dijkstra)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components, dijkstra, minimum_spanning_tree
    from scipy.spatial import cKDTree

    n, xy = len(points), np.column_stack([points.x, points.y])
    i, j = cKDTree(xy).query_pairs(link_px, output_type="ndarray").reshape(-1, 2).T
    ok = (np.abs(points.nx[i] * points.nx[j] + points.ny[i] * points.ny[j])
          >= np.cos(np.radians(max_turn_deg)))
    i, j = i[ok], j[ok]
    w = np.hypot(xy[i, 0] - xy[j, 0], xy[i, 1] - xy[j, 1]) + 1e-9
    mst = minimum_spanning_tree(coo_matrix((w, (i, j)), shape=(n, n)).tocsr())
    mst = (mst + mst.T).tocsr()
    _, labels = connected_components(mst, directed=False)
    comps = np.flatnonzero(np.bincount(labels) >= 3)
    if comps.size == 0:
        return []

    def farthest(starts):
        dist, pred = dijkstra(mst, directed=False, indices=starts, return_predecessors=True)
        return np.argmax(np.where(np.isfinite(dist), dist, -1.0), axis=1), pred

    far = farthest(np.unique(labels, return_index=True)[1][comps])[0]
    ends, pred = farthest(far)
    chains = []
    for k in range(comps.size):
        path = [ends[k]]
        while path[-1] != far[k]:
            path.append(pred[k, path[-1]])
        chains.append(np.array(path[::-1], dtype=np.intp))
    return sorted(chains, key=len, reverse=True)


def test_chains_equal_those_of_scipys_own_conversions():
    """:func:`order_chains` (its own CSR matrices, directed dijkstra over both edge
    directions) gives the chains of scipy's conversions, tied weights included:
    points on a 12 px integer grid (many equal distances, coincident points) and
    scattered points, normals of three directions."""
    from tracking._link import order_chains

    rng = np.random.default_rng(59)
    for trial in range(150):
        n = int(rng.integers(0, 300))
        grid = trial % 2 == 0
        x, y = (rng.integers(0, 12, (2, n)).astype(float) if grid
                else rng.uniform(0, 25, (2, n)))
        ang = rng.choice([0.0, 0.4, np.pi / 2], n)
        pts = RidgePoints(x, y, np.cos(ang), np.sin(ang), np.ones(n), np.ones(n), np.ones(n),
                          "bright", SIGMA, 0.0)
        for link_px, turn in ((1.9, 30.0), (1.5, 60.0)):
            got = order_chains(pts, link_px=link_px, max_turn_deg=turn)
            ref = _chains_by_scipy_defaults(pts, link_px=link_px, max_turn_deg=turn)
            assert len(got) == len(ref)
            assert all(np.array_equal(g, r) for g, r in zip(got, ref))
