"""Closest points between cubic ANCF cable elements and body geometry.

A gradient-deficient ANCF cable element carries ``e = [r_i, r'_i, r_j, r'_j]``
(positions [m] and slopes ``dr/dx`` [-]) and interpolates
``r(xi) = N1 r_i + N2 r'_i + N3 r_j + N4 r'_j`` on ``xi = x / l`` in [0, 1]
with the cubic Hermite functions of :func:`hermite_basis` (physics.md §2.1).
Arrays of elements have shape ``(n_el, 4, 3)`` in that order.

Contact is detected along the element, not at the nodes: for every element
whose bounding box overlaps the body's, the parameter ``xi`` of the point
nearest to the body is found by sampling (to pick the right basin) and a
safeguarded Newton iteration on ``g(xi) = |r(xi) - c(r(xi))|^2``, where
``c(p)`` is the point of the body nearest to ``p``. Bodies are *targets*:
:class:`PointTarget`, :class:`SegmentsTarget` (a polyline, or the axis of a
cylinder), :class:`ArcTarget`. A target knows its nearest point to any query
point and the projector on its tangent space there (used for the Newton
curvature); a body's thickness (edge or cylinder radius) is handled by the
caller as an offset of the distance.

Broad phase: the element lies in the convex hull of its four Bézier control
points ``r_i, r_i + l r'_i / 3, r_j - l r'_j / 3, r_j``, so their bounding box
bounds it; elements whose box does not overlap the body's box (inflated by the
contact radii) cost no narrow-phase work.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "hermite_basis", "evaluate_elements", "element_aabbs", "boxes_overlap",
    "PointTarget", "SegmentsTarget", "ArcTarget", "ClosestPoints", "closest_on_elements",
    "closest_on_elements_fast",
]


def hermite_basis(xi: np.ndarray, l: np.ndarray | float):
    """Cubic Hermite shape functions and their ``xi``-derivatives.

    Parameters
    ----------
    xi : ndarray of shape (k,)
        Element parameters in [0, 1].
    l : float or ndarray of shape (k,)
        Element lengths [m] (scale the slope functions N2, N4).

    Returns
    -------
    N, dN, ddN : ndarray of shape (k, 4)
        ``N``, ``dN/dxi`` and ``d2N/dxi2``; ``dr/dx = (dN/dxi) e / l``.
    """
    xi = np.asarray(xi, dtype=float)
    l = np.broadcast_to(np.asarray(l, dtype=float), xi.shape)
    x2, x3 = xi * xi, xi * xi * xi
    N = np.stack([1 - 3 * x2 + 2 * x3, l * (xi - 2 * x2 + x3), 3 * x2 - 2 * x3, l * (x3 - x2)], -1)
    dN = np.stack([-6 * xi + 6 * x2, l * (1 - 4 * xi + 3 * x2), 6 * xi - 6 * x2, l * (3 * x2 - 2 * xi)], -1)
    ddN = np.stack([-6 + 12 * xi, l * (-4 + 6 * xi), 6 - 12 * xi, l * (6 * xi - 2)], -1)
    return N, dN, ddN


def evaluate_elements(E: np.ndarray, l, xi: np.ndarray, *, derivatives: int = 0):
    """Positions (and ``xi``-derivatives) on elements.

    Parameters
    ----------
    E : ndarray of shape (k, 4, 3)
        Element coordinates, one row per query.
    l : float or ndarray of shape (k,)
        Element lengths [m].
    xi : ndarray of shape (k,)
    derivatives : {0, 1, 2}

    Returns
    -------
    tuple of ndarray of shape (k, 3)
        ``r`` and, if asked, ``dr/dxi`` [m] and ``d2r/dxi2`` [m].
    """
    N, dN, ddN = hermite_basis(xi, l)
    out = [np.einsum("ka,kai->ki", N, E)]
    if derivatives >= 1:
        out.append(np.einsum("ka,kai->ki", dN, E))
    if derivatives >= 2:
        out.append(np.einsum("ka,kai->ki", ddN, E))
    return tuple(out)


def element_aabbs(E: np.ndarray, l) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned boxes ``(lo, hi)``, each ``(n_el, 3)`` [m], containing each element."""
    l = np.asarray(l, dtype=float).reshape(-1, 1) if np.ndim(l) else float(l)
    b1 = E[:, 0] + l * E[:, 1] / 3.0
    b2 = E[:, 2] - l * E[:, 3] / 3.0
    pts = np.stack([E[:, 0], b1, b2, E[:, 2]], axis=1)
    return pts.min(axis=1), pts.max(axis=1)


def boxes_overlap(lo: np.ndarray, hi: np.ndarray, body_lo: np.ndarray, body_hi: np.ndarray,
                  pad: float) -> np.ndarray:
    """Mask ``(n_el,)`` of element boxes overlapping the body box inflated by `pad` [m]."""
    return np.all((lo <= body_hi + pad) & (hi >= body_lo - pad), axis=1)


class PointTarget:
    """A single point ``p`` (3,) [m]."""

    def __init__(self, p) -> None:
        self.p = np.asarray(p, dtype=float).reshape(3)

    def aabb(self):
        return self.p.copy(), self.p.copy()

    def nearest(self, P: np.ndarray):
        """Nearest target points ``C`` (k, 3), tangent projectors (k, 3, 3), parameters (k,)."""
        k = len(P)
        return np.broadcast_to(self.p, (k, 3)).copy(), np.zeros((k, 3, 3)), np.zeros(k)


class SegmentsTarget:
    """A polyline (or a set of segments) ``A[m] -> B[m]``, each (m, 3) [m].

    The parameter returned by :meth:`nearest` is the arc length along the
    polyline [m] from ``A[0]`` (segments taken in order).
    """

    def __init__(self, A, B) -> None:
        self.A = np.atleast_2d(np.asarray(A, dtype=float))
        self.B = np.atleast_2d(np.asarray(B, dtype=float))
        self.D = self.B - self.A
        self.len2 = np.einsum("mi,mi->m", self.D, self.D)
        if np.any(self.len2 <= 0):
            raise ValueError("segments must have positive length")
        self.length = np.sqrt(self.len2)
        self.s0 = np.concatenate([[0.0], np.cumsum(self.length)[:-1]])

    @classmethod
    def polyline(cls, points) -> "SegmentsTarget":
        points = np.asarray(points, dtype=float)
        return cls(points[:-1], points[1:])

    def aabb(self):
        pts = np.concatenate([self.A, self.B])
        return pts.min(axis=0), pts.max(axis=0)

    def nearest(self, P: np.ndarray):
        rel = P[:, None, :] - self.A[None]                                 # (k, m, 3)
        s = np.clip(np.einsum("kmi,mi->km", rel, self.D) / self.len2, 0.0, 1.0)
        C = self.A[None] + s[..., None] * self.D[None]
        d2 = np.einsum("kmi,kmi->km", P[:, None] - C, P[:, None] - C)
        j = np.argmin(d2, axis=1)
        idx = np.arange(len(P))
        s_j = s[idx, j]
        t = self.D[j] / self.length[j, None]
        interior = ((s_j > 0.0) & (s_j < 1.0))[:, None, None]
        T = np.where(interior, np.einsum("ki,kj->kij", t, t), 0.0)
        return C[idx, j], T, self.s0[j] + s_j * self.length[j]


class ArcTarget:
    """A circular arc: ``centre + radius (cos a e1 + sin a e2)``, ``a`` in [a0, a1].

    Parameters
    ----------
    centre : (3,) [m]
    radius : float [m]
    e1, e2 : (3,)
        Orthonormal in-plane axes.
    a0, a1 : float
        Angle range [rad], ``a0 < a1``.
    """

    def __init__(self, centre, radius: float, e1, e2, a0: float, a1: float) -> None:
        self.c = np.asarray(centre, dtype=float).reshape(3)
        self.R = float(radius)
        self.e1 = np.asarray(e1, dtype=float).reshape(3)
        self.e2 = np.asarray(e2, dtype=float).reshape(3)
        if not (self.R > 0 and a1 > a0):
            raise ValueError("arc needs radius > 0 and a1 > a0")
        self.a0, self.a1 = float(a0), float(a1)

    def _point(self, a):
        return self.c + self.R * (np.cos(a)[..., None] * self.e1 + np.sin(a)[..., None] * self.e2)

    def aabb(self):
        a = np.linspace(self.a0, self.a1, 65)
        pts = self._point(a)
        # the chord polygon lies inside the arc's hull up to the sagitta of one step
        sag = self.R * (1 - np.cos(0.5 * (self.a1 - self.a0) / 64))
        return pts.min(axis=0) - sag, pts.max(axis=0) + sag

    def nearest(self, P: np.ndarray):
        rel = P - self.c
        a = np.arctan2(rel @ self.e2, rel @ self.e1)
        mid = 0.5 * (self.a0 + self.a1)
        a = mid + (a - mid + np.pi) % (2 * np.pi) - np.pi                 # nearest branch
        inside = (a >= self.a0) & (a <= self.a1)
        # outside the angle range the nearest point is the nearer of the two ends
        e0, e1p = self._point(np.full(len(P), self.a0)), self._point(np.full(len(P), self.a1))
        d0 = np.einsum("ki,ki->k", P - e0, P - e0)
        d1 = np.einsum("ki,ki->k", P - e1p, P - e1p)
        ends = np.where(d0 <= d1, self.a0, self.a1)
        a = np.where(inside, a, ends)
        C = self._point(a)
        t = -np.sin(a)[:, None] * self.e1 + np.cos(a)[:, None] * self.e2
        T = np.where(inside[:, None, None], np.einsum("ki,kj->kij", t, t), 0.0)
        return C, T, self.R * (a - self.a0)


@dataclass(frozen=True)
class ClosestPoints:
    """Nearest points between elements and a target (one per queried element).

    Attributes
    ----------
    element : ndarray of shape (k,)
        0-based element indices queried (those passing the broad phase).
    xi : ndarray of shape (k,)
        Element parameter of the nearest filament point.
    r : ndarray of shape (k, 3)
        Nearest filament point [m].
    c : ndarray of shape (k, 3)
        Nearest target point [m].
    dist : ndarray of shape (k,)
        ``|r - c|`` [m].
    param : ndarray of shape (k,)
        Target parameter at ``c`` (arc length along a polyline/arc [m]).
    """

    element: np.ndarray
    xi: np.ndarray
    r: np.ndarray
    c: np.ndarray
    dist: np.ndarray
    param: np.ndarray


def closest_on_elements(E: np.ndarray, l, target, *, elements: np.ndarray | None = None,
                        n_samples: int = 9, n_newton: int = 8, tol: float = 1e-12) -> ClosestPoints:
    """Nearest point of each element to `target`.

    Parameters
    ----------
    E : ndarray of shape (n_el, 4, 3)
        Element coordinates.
    l : float or ndarray of shape (n_el,)
        Element lengths [m].
    target : PointTarget, SegmentsTarget or ArcTarget
    elements : ndarray of int, optional
        Subset of elements to query (from the broad phase); all by default.
    n_samples : int
        Uniform samples of ``xi`` that pick the basin of the global minimum;
        the Newton iteration is confined to the sample interval around the
        best sample, so a minimum narrower than ``1/(n_samples-1)`` could be
        missed (elements are near-straight; 9 samples is ample).
    n_newton : int
        Maximum Newton iterations.
    tol : float
        Stop when the ``xi`` update is below `tol`.

    Returns
    -------
    ClosestPoints
    """
    idx = np.arange(len(E)) if elements is None else np.asarray(elements, dtype=int)
    Ek = E[idx]
    lk = np.broadcast_to(np.asarray(l, dtype=float), (len(E),))[idx]
    k = len(idx)
    if k == 0:
        z = np.zeros(0)
        return ClosestPoints(idx, z, np.zeros((0, 3)), np.zeros((0, 3)), z, z)
    grid = np.linspace(0.0, 1.0, n_samples)
    Es = np.repeat(Ek, n_samples, axis=0)
    ls = np.repeat(lk, n_samples)
    (rs,) = evaluate_elements(Es, ls, np.tile(grid, k))
    cs, _, _ = target.nearest(rs)
    d2 = np.einsum("ki,ki->k", rs - cs, rs - cs).reshape(k, n_samples)
    # refine the two lowest sampled local minima of each element (an element can
    # have two basins of nearly equal depth) and keep the better
    pad = np.pad(d2, ((0, 0), (1, 1)), constant_values=np.inf)
    local = (d2 <= pad[:, :-2]) & (d2 <= pad[:, 2:])
    order = np.argsort(np.where(local, d2, np.inf), axis=1)[:, :2]
    second_ok = local[np.arange(k), order[:, 1]]
    order[:, 1] = np.where(second_ok, order[:, 1], order[:, 0])
    Ek = np.concatenate([Ek, Ek])
    lk = np.concatenate([lk, lk])
    xi = grid[np.concatenate([order[:, 0], order[:, 1]])]
    h = 1.0 / (n_samples - 1)
    lo, hi = np.clip(xi - h, 0.0, 1.0), np.clip(xi + h, 0.0, 1.0)
    for _ in range(n_newton):
        r, r1, r2 = evaluate_elements(Ek, lk, xi, derivatives=2)
        c, T, _ = target.nearest(r)
        d = r - c
        g1 = np.einsum("ki,ki->k", d, r1)
        Pr1 = r1 - np.einsum("kij,kj->ki", T, r1)
        g2 = np.einsum("ki,ki->k", r1, Pr1) + np.einsum("ki,ki->k", d, r2)
        g2 = np.where(g2 > 1e-30, g2, np.einsum("ki,ki->k", r1, r1) + 1e-30)
        step = -g1 / g2
        new = np.clip(xi + step, lo, hi)
        done = np.max(np.abs(new - xi)) < tol
        xi = new
        if done:
            break
    r, = evaluate_elements(Ek, lk, xi)
    c, _, param = target.nearest(r)
    dist = np.sqrt(np.einsum("ki,ki->k", r - c, r - c))
    pick = np.where(dist[k:] < dist[:k], np.arange(k) + k, np.arange(k))
    return ClosestPoints(idx, xi[pick], r[pick], c[pick], dist[pick], param[pick])


# --- compiled narrow phase for points and polylines (the hot path of every contact) ---------

import numba as _nb  # noqa: E402  (declared dependency; the numpy path above stays the reference)

#: layout of the result row of :func:`_closest_element`
CP_XI, CP_R, CP_C, CP_DIST, CP_PARAM, CP_SEGMENT, CP_S = 0, 1, 4, 7, 8, 9, 10
CP_SIZE = 11


def _closest_element_py(Ee, l, A, B, n_samples, n_newton, res):
    """Nearest point of one element `Ee` (4, 3) to the segments A[m] -> B[m] (m, 3).

    Same algorithm as :func:`closest_on_elements` (samples, two best local minima,
    bracketed Newton with the target's tangent projector), written as scalar loops;
    a point target is a segment with ``A == B``. Writes ``res`` (:data:`CP_SIZE`,):
    ``xi``, ``r`` (3), ``c`` (3), distance, arc length along the segments, index of
    the nearest segment and the segment parameter ``s`` in [0, 1] there.
    """
    m = A.shape[0]
    h = 1.0 / (n_samples - 1)
    r = np.empty(3)
    r1 = np.empty(3)
    r2 = np.empty(3)
    cpt = np.empty(3)
    tan = np.empty(3)
    best_val = np.empty(2)
    best_xi = np.empty(2)
    best_val[:] = 1e300
    best_xi[:] = 0.0
    prev2 = 1e300
    prev = 1e300
    for si in range(n_samples + 1):
        if si < n_samples:
            xi = si * h
            x2 = xi * xi
            x3 = x2 * xi
            n1, n2, n3, n4 = 1 - 3 * x2 + 2 * x3, l * (xi - 2 * x2 + x3), 3 * x2 - 2 * x3, l * (x3 - x2)
            d2min = 1e300
            for j in range(m):
                dx = B[j, 0] - A[j, 0]
                dy = B[j, 1] - A[j, 1]
                dz = B[j, 2] - A[j, 2]
                rx = n1 * Ee[0, 0] + n2 * Ee[1, 0] + n3 * Ee[2, 0] + n4 * Ee[3, 0]
                ry = n1 * Ee[0, 1] + n2 * Ee[1, 1] + n3 * Ee[2, 1] + n4 * Ee[3, 1]
                rz = n1 * Ee[0, 2] + n2 * Ee[1, 2] + n3 * Ee[2, 2] + n4 * Ee[3, 2]
                ll = dx * dx + dy * dy + dz * dz
                s = 0.0
                if ll > 0:
                    s = ((rx - A[j, 0]) * dx + (ry - A[j, 1]) * dy + (rz - A[j, 2]) * dz) / ll
                    s = min(max(s, 0.0), 1.0)
                cx, cy, cz = A[j, 0] + s * dx, A[j, 1] + s * dy, A[j, 2] + s * dz
                d2 = (rx - cx) ** 2 + (ry - cy) ** 2 + (rz - cz) ** 2
                d2min = min(d2min, d2)
            cur = d2min
        else:
            cur = 1e300
        # sample si-1 is a local minimum if prev <= prev2 and prev <= cur
        if si >= 1 and prev <= prev2 and prev <= cur:
            xi_prev = (si - 1) * h
            if prev < best_val[0]:
                best_val[1], best_xi[1] = best_val[0], best_xi[0]
                best_val[0], best_xi[0] = prev, xi_prev
            elif prev < best_val[1]:
                best_val[1], best_xi[1] = prev, xi_prev
        prev2, prev = prev, cur
    if best_val[1] >= 1e299:
        best_xi[1] = best_xi[0]
    final_d = 1e300
    for start in range(2):
        xi = best_xi[start]
        lo, hi = max(xi - h, 0.0), min(xi + h, 1.0)
        converged = False
        for it in range(n_newton + 1):
            x2 = xi * xi
            x3 = x2 * xi
            n1, n2, n3, n4 = 1 - 3 * x2 + 2 * x3, l * (xi - 2 * x2 + x3), 3 * x2 - 2 * x3, l * (x3 - x2)
            d1, d2_, d3, d4 = -6 * xi + 6 * x2, l * (1 - 4 * xi + 3 * x2), 6 * xi - 6 * x2, l * (3 * x2 - 2 * xi)
            e1, e2, e3, e4 = -6 + 12 * xi, l * (-4 + 6 * xi), 6 - 12 * xi, l * (6 * xi - 2)
            for c in range(3):
                r[c] = n1 * Ee[0, c] + n2 * Ee[1, c] + n3 * Ee[2, c] + n4 * Ee[3, c]
                r1[c] = d1 * Ee[0, c] + d2_ * Ee[1, c] + d3 * Ee[2, c] + d4 * Ee[3, c]
                r2[c] = e1 * Ee[0, c] + e2 * Ee[1, c] + e3 * Ee[2, c] + e4 * Ee[3, c]
            bd = 1e300
            bs = 0.0
            bj = 0
            for j in range(m):
                ll = 0.0
                dot = 0.0
                for c in range(3):
                    dc = B[j, c] - A[j, c]
                    ll += dc * dc
                    dot += (r[c] - A[j, c]) * dc
                s = 0.0
                if ll > 0:
                    s = min(max(dot / ll, 0.0), 1.0)
                d2 = 0.0
                for c in range(3):
                    dc = r[c] - (A[j, c] + s * (B[j, c] - A[j, c]))
                    d2 += dc * dc
                if d2 < bd:
                    bd, bs, bj = d2, s, j
            tan[:] = 0.0
            ll = 0.0
            for c in range(3):
                cpt[c] = A[bj, c] + bs * (B[bj, c] - A[bj, c])
                ll += (B[bj, c] - A[bj, c]) ** 2
            if it == n_newton or converged:
                break
            if 0.0 < bs < 1.0 and ll > 0:
                for c in range(3):
                    tan[c] = (B[bj, c] - A[bj, c]) / np.sqrt(ll)
            g1 = 0.0
            g2 = 0.0
            r1t = r1[0] * tan[0] + r1[1] * tan[1] + r1[2] * tan[2]
            r11 = 0.0
            for c in range(3):
                g1 += (r[c] - cpt[c]) * r1[c]
                g2 += r1[c] * (r1[c] - r1t * tan[c]) + (r[c] - cpt[c]) * r2[c]
                r11 += r1[c] * r1[c]
            if g2 <= 1e-30:
                g2 = r11 + 1e-30
            new = min(max(xi - g1 / g2, lo), hi)
            converged = abs(new - xi) < 1e-13     # one more pass evaluates r, c there
            xi = new
        d = np.sqrt(bd)
        if d < final_d:
            final_d = d
            s0 = 0.0
            for j in range(bj):
                s0 += np.sqrt((B[j, 0] - A[j, 0]) ** 2 + (B[j, 1] - A[j, 1]) ** 2 + (B[j, 2] - A[j, 2]) ** 2)
            res[CP_XI] = xi
            res[CP_DIST] = d
            res[CP_PARAM] = s0 + bs * np.sqrt(ll)
            res[CP_SEGMENT] = bj
            res[CP_S] = bs
            for c in range(3):
                res[CP_R + c] = r[c]
                res[CP_C + c] = cpt[c]


_closest_element = _nb.njit(cache=True)(_closest_element_py)


@_nb.njit(cache=True)
def _segments_kernel(E, l, A, B, n_samples, n_newton, out_xi, out_r, out_c, out_d, out_p):  # pragma: no cover
    """:func:`_closest_element` for every element of `E` (k, 4, 3); writes the outputs (k,), (k, 3)."""
    res = np.empty(CP_SIZE)
    for e in range(E.shape[0]):
        _closest_element(E[e], l, A, B, n_samples, n_newton, res)
        out_xi[e] = res[CP_XI]
        out_d[e] = res[CP_DIST]
        out_p[e] = res[CP_PARAM]
        for c in range(3):
            out_r[e, c] = res[CP_R + c]
            out_c[e, c] = res[CP_C + c]


def closest_on_elements_fast(E: np.ndarray, l: float, A: np.ndarray, B: np.ndarray,
                             elements: np.ndarray, *, n_samples: int = 9, n_newton: int = 8) -> ClosestPoints:
    """:func:`closest_on_elements` for a point (``A == B``) or segments, compiled (numba).

    Uniform element length `l` [m]; `A`, `B` (m, 3) segment ends; returns the
    same :class:`ClosestPoints` (``param`` = arc length along the segments).
    """
    idx = np.asarray(elements, dtype=np.int64)
    k = idx.size
    Ek = np.ascontiguousarray(E[idx])
    xi, d, p = np.empty(k), np.empty(k), np.empty(k)
    r, c = np.empty((k, 3)), np.empty((k, 3))
    _segments_kernel(Ek, float(l), np.ascontiguousarray(A, dtype=float), np.ascontiguousarray(B, dtype=float),
                     n_samples, n_newton, xi, r, c, d, p)
    return ClosestPoints(idx, xi, r, c, d, p)
