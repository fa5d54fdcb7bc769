"""Closest point on cubic ANCF elements against brute-force dense sampling."""

import numpy as np
import pytest

from simulator._geometry import (
    ArcTarget, PointTarget, SegmentsTarget, boxes_overlap, closest_on_elements, element_aabbs,
    evaluate_elements, hermite_basis,
)

L = 0.01


def _random_elements(rng, n):
    """Curved elements of length ~L: nodes L apart, slopes tilted up to ~35 deg."""
    ri = rng.normal(scale=0.02, size=(n, 3))
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    rj = ri + L * d
    si = d + 0.7 * rng.normal(size=(n, 3)) / np.sqrt(3)
    sj = d + 0.7 * rng.normal(size=(n, 3)) / np.sqrt(3)
    return np.stack([ri, si, rj, sj], axis=1)


def _dense(E, xi_n=20001):
    xi = np.linspace(0, 1, xi_n)
    return np.stack([evaluate_elements(np.repeat(E[i:i + 1], xi_n, 0), L, xi)[0] for i in range(len(E))])


def _point_segment_dist(P, A, B):
    D = B - A
    s = np.clip(((P - A) @ D) / (D @ D), 0, 1)
    return np.linalg.norm(P - (A + s[:, None] * D), axis=1)


def test_hermite_basis_partition_and_endpoint_slopes():
    xi = np.linspace(0, 1, 7)
    N, dN, _ = hermite_basis(xi, L)
    np.testing.assert_allclose(N[:, 0] + N[:, 2], 1.0, atol=1e-15)
    rng = np.random.default_rng(1)
    E = _random_elements(rng, 1)
    r0, r0p = evaluate_elements(E, L, np.array([0.0]), derivatives=1)
    r1, r1p = evaluate_elements(E, L, np.array([1.0]), derivatives=1)
    np.testing.assert_allclose(r0[0], E[0, 0])
    np.testing.assert_allclose(r1[0], E[0, 2])
    np.testing.assert_allclose(r0p[0] / L, E[0, 1], rtol=1e-13)
    np.testing.assert_allclose(r1p[0] / L, E[0, 3], rtol=1e-13)


def test_closest_to_point_matches_brute_force():
    rng = np.random.default_rng(11)
    E = _random_elements(rng, 40)
    dense = _dense(E)
    for trial in range(5):
        p = rng.normal(scale=0.02, size=3)
        cp = closest_on_elements(E, L, PointTarget(p))
        brute = np.linalg.norm(dense - p, axis=2).min(axis=1)
        # ours is a true minimum: never worse than the samples, and within the
        # sampling resolution (|dr/dxi| dxi)^2 / (8 d) of them
        assert np.all(cp.dist <= brute + 1e-13)
        np.testing.assert_allclose(cp.dist, brute, atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(cp.r - cp.c, axis=1), cp.dist)


def test_closest_to_polyline_matches_brute_force():
    rng = np.random.default_rng(12)
    E = _random_elements(rng, 25)
    dense = _dense(E, 8001)
    pts = rng.normal(scale=0.02, size=(5, 3))
    target = SegmentsTarget.polyline(pts)
    cp = closest_on_elements(E, L, target)
    brute = np.full(len(E), np.inf)
    for a, b in zip(pts[:-1], pts[1:]):
        for i in range(len(E)):
            brute[i] = min(brute[i], _point_segment_dist(dense[i], a, b).min())
    assert np.all(cp.dist <= brute + 1e-13)
    np.testing.assert_allclose(cp.dist, brute, atol=5e-9)
    # the parameter is the arc length along the polyline to the contact point
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert np.all((cp.param >= 0) & (cp.param <= seg.sum() + 1e-15))


def test_closest_to_arc_matches_brute_force():
    rng = np.random.default_rng(13)
    E = _random_elements(rng, 25)
    dense = _dense(E, 8001)
    e1 = np.array([1.0, 0, 0])
    e2 = np.array([0, np.sqrt(0.5), np.sqrt(0.5)])
    arc = ArcTarget(rng.normal(scale=0.01, size=3), 0.015, e1, e2, -0.4, 1.9)
    cp = closest_on_elements(E, L, arc)
    a = np.linspace(-0.4, 1.9, 20001)
    arc_pts = arc.c + arc.R * (np.cos(a)[:, None] * e1 + np.sin(a)[:, None] * e2)
    brute = np.array([np.min(np.linalg.norm(dense[i][::8, None] - arc_pts[None, ::4], axis=2))
                      for i in range(len(E))])
    # the brute force is on two grids; its resolution bounds the agreement
    assert np.all(cp.dist <= brute + 1e-12)
    np.testing.assert_allclose(cp.dist, brute, atol=2e-7)


def test_straight_element_crossing_a_segment_is_exact():
    """A straight element along x at y=z=0 and a segment along z at x=0.3L, y=h."""
    h = 1e-4
    E = np.array([[[0, 0, 0], [1, 0, 0], [L, 0, 0], [1, 0, 0]]], dtype=float)
    target = SegmentsTarget([[0.3 * L, h, -1.0]], [[0.3 * L, h, 1.0]])
    cp = closest_on_elements(E, L, target)
    assert cp.xi[0] == pytest.approx(0.3, abs=1e-12)
    assert cp.dist[0] == pytest.approx(h, rel=1e-12)


def test_aabb_contains_element_and_broad_phase_skips_far_bodies():
    rng = np.random.default_rng(14)
    E = _random_elements(rng, 30)
    lo, hi = element_aabbs(E, L)
    dense = _dense(E, 2001)
    assert np.all(dense >= lo[:, None] - 1e-15) and np.all(dense <= hi[:, None] + 1e-15)
    far = np.array([1.0, 1.0, 1.0])
    assert not boxes_overlap(lo, hi, far, far, 1e-3).any()
    assert boxes_overlap(lo, hi, E[3, 0], E[3, 0], 0.0)[3]


def test_compiled_kernel_matches_reference_on_points_and_polylines():
    """The numba narrow phase used by the contact bodies equals the numpy reference."""
    from simulator._geometry import closest_on_elements_fast
    rng = np.random.default_rng(15)
    E = _random_elements(rng, 30)
    pts = rng.normal(scale=0.02, size=(4, 3))
    p = rng.normal(scale=0.02, size=3)
    sub = np.array([0, 3, 7, 29])
    for (A, B), target in (((pts[:-1], pts[1:]), SegmentsTarget.polyline(pts)),
                           ((p[None], p[None]), PointTarget(p))):
        ref = closest_on_elements(E, L, target, elements=sub)
        fast = closest_on_elements_fast(E, L, A, B, sub)
        np.testing.assert_allclose(fast.dist, ref.dist, atol=1e-15)
        np.testing.assert_allclose(fast.xi, ref.xi, atol=1e-10)
        np.testing.assert_allclose(fast.param, ref.param, atol=1e-12)
        assert fast.element.tolist() == sub.tolist()
