"""Compiled (numba) kernels of the tracking package.

Private. Each kernel takes arrays only, writes into preallocated outputs and
has a pure-NumPy twin that stays the reference (named in its docstring); the
tests assert that the two agree. Kernels are compiled lazily on first call
and cached on disk (``cache=True``); they are plain loops over float64
arrays so that the one-off compilation in a fresh process stays short.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__: list[str] = []


@numba.njit(cache=True)
def _polygon_signed_distance(poly, x, y, d, bx, by):  # pragma: no cover - jitted
    """Signed distance of points to a convex polygon and the nearest outline point.

    Compiled twin of :func:`tracking._vanes._signed_distance_numpy`: the same
    operations per point and edge (edges in order, a later edge wins only
    when strictly closer), so the results agree to rounding of the
    projection dot product.

    Parameters
    ----------
    poly : float64 array of shape (m, 2)
        Outline vertices, px (convex, either orientation).
    x, y : float64 arrays of shape (n,)
        Points, px.
    d, bx, by : float64 arrays of shape (n,), output
        Signed distance (positive outside, negative inside), px, and the
        nearest outline point, px. Every entry is written.
    """
    m = poly.shape[0]
    c = ((poly[1, 0] - poly[0, 0]) * (poly[2, 1] - poly[1, 1])
         - (poly[1, 1] - poly[0, 1]) * (poly[2, 0] - poly[1, 0]))
    orient = 1.0 if c > 0 else (-1.0 if c < 0 else 0.0)
    for i in range(x.shape[0]):
        qx, qy = x[i], y[i]
        best = np.inf
        nx = 0.0
        ny = 0.0
        inside = True
        for k in range(m):
            ax, ay = poly[k, 0], poly[k, 1]
            k2 = k + 1 if k + 1 < m else 0
            ex, ey = poly[k2, 0] - ax, poly[k2, 1] - ay
            wx, wy = qx - ax, qy - ay
            u = (wx * ex + wy * ey) / (ex * ex + ey * ey)
            if u < 0.0:
                u = 0.0
            elif u > 1.0:
                u = 1.0
            fx, fy = ax + u * ex, ay + u * ey
            dist = math.hypot(qx - fx, qy - fy)
            if dist < best:
                best = dist
                nx, ny = fx, fy
            if not orient * (ex * wy - ey * wx) > 0:
                inside = False
        d[i] = -best if inside else best
        bx[i] = nx
        by[i] = ny


@numba.njit(cache=True)
def _span(t, k, x):  # pragma: no cover - jitted
    """Knot interval ``t[i] <= x < t[i+1]`` with ``k <= i < len(t) - k - 1`` (clamped)."""
    n = t.shape[0] - k - 1  # number of coefficients
    if x >= t[n]:
        return n - 1
    if x <= t[k]:
        return k
    lo, hi = k, n
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if x < t[mid]:
            hi = mid
        else:
            lo = mid
    return lo


@numba.njit(cache=True)
def _basis(t, k, i, x, out, left, right):  # pragma: no cover - jitted
    """The ``k + 1`` B-splines of degree `k` nonzero on interval `i` at `x` (Cox-de Boor).

    `out`, `left`, `right`: float64 arrays of shape (k + 1,); `out` is the
    result, the others scratch.
    """
    out[0] = 1.0
    for j in range(1, k + 1):
        left[j] = x - t[i + 1 - j]
        right[j] = t[i + j] - x
        saved = 0.0
        for r in range(j):
            tmp = out[r] / (right[r + 1] + left[j - r])
            out[r] = saved + right[r + 1] * tmp
            saved = left[j - r] * tmp
        out[j] = saved


@numba.njit(cache=True)
def _basis_at(t, k, x, out, left, right):  # pragma: no cover - jitted
    """Knot interval of `x` (returned) and the B-splines nonzero there (into `out`)."""
    i = _span(t, k, x)
    _basis(t, k, i, x, out, left, right)
    return i


@numba.njit(cache=True)
def _bspline_lsq(t, x, v, coef):  # pragma: no cover - jitted
    """Least-squares cubic spline coefficients on the full knot vector `t`.

    Compiled twin of ``scipy.interpolate.LSQUnivariateSpline(x, v[:, j],
    t[4:-4], k=3)`` (FITPACK, Givens rotations; the reference in the tests):
    the same problem solved by its banded normal equations (bandwidth 4,
    Cholesky), which for knots meeting the Schoenberg-Whitney condition (see
    ``tracking._link._supported``) agree to rounding.

    Parameters
    ----------
    t : float64 array of shape (m + 8,)
        Knots: ``x[0]`` four times, the m interior knots, ``x[-1]`` four times.
    x : float64 array of shape (n,)
        Increasing abscissae.
    v : float64 array of shape (n, r)
        Data, r right-hand sides fitted with the same basis.
    coef : float64 array of shape (m + 4, r), output
    """
    k = 3
    nc = t.shape[0] - k - 1
    r = v.shape[1]
    band = np.zeros((nc, k + 1))  # band[j, d] = (B^T B)[j, j + d]
    rhs = np.zeros((nc, r))
    b, left, right = np.empty(k + 1), np.empty(k + 1), np.empty(k + 1)
    for p in range(x.shape[0]):
        i = _basis_at(t, k, x[p], b, left, right)
        for a in range(k + 1):
            ja = i - k + a
            for c in range(a, k + 1):
                band[ja, c - a] += b[a] * b[c]
            for q in range(r):
                rhs[ja, q] += b[a] * v[p, q]
    # banded Cholesky: band[j, 0] = L[j, j], band[j, d] = L[j + d, j]
    for j in range(nc):
        s = band[j, 0]
        for d in range(1, k + 1):
            if j - d >= 0:
                s -= band[j - d, d] ** 2
        ljj = math.sqrt(s)
        band[j, 0] = ljj
        for d in range(1, k + 1):
            if j + d < nc:
                s = band[j, d]
                for e in range(1, k + 1 - d):
                    if j - e >= 0:
                        s -= band[j - e, e] * band[j - e, e + d]
                band[j, d] = s / ljj
    for q in range(r):
        for j in range(nc):  # forward: L y = rhs
            s = rhs[j, q]
            for d in range(1, k + 1):
                if j - d >= 0:
                    s -= band[j - d, d] * coef[j - d, q]
            coef[j, q] = s / band[j, 0]
        for j in range(nc - 1, -1, -1):  # back: L^T c = y
            s = coef[j, q]
            for d in range(1, k + 1):
                if j + d < nc:
                    s -= band[j, d] * coef[j + d, q]
            coef[j, q] = s / band[j, 0]


@numba.njit(cache=True)
def _bspline_eval(t, k, coef, x, out):  # pragma: no cover - jitted
    """Values of the degree-`k` spline ``(t, coef)`` at `x` (clamped to its interval).

    Compiled twin of ``scipy.interpolate.BSpline(t, coef, k)(x)`` (the
    reference in the tests). Shapes: `coef` (len(t) - k - 1, r), `x` (n,),
    `out` (n, r), output.
    """
    b, left, right = np.empty(k + 1), np.empty(k + 1), np.empty(k + 1)
    for p in range(x.shape[0]):
        i = _basis_at(t, k, x[p], b, left, right)
        for q in range(coef.shape[1]):
            s = 0.0
            for a in range(k + 1):
                s += b[a] * coef[i - k + a, q]
            out[p, q] = s


@numba.njit(cache=True)
def _arc_edge_centroids(prof, u, sign, half_px, up, un):  # pragma: no cover - jitted
    """Both long-edge crossings of a blade on each arc, from its intensity profile.

    Compiled twin of ``tracking._vanes._edge_centroids_numpy`` (the
    reference): per row the gradient along `u` (``numpy.gradient``'s
    second-order formula, rounded to float32 like it), times `sign`; on the
    ``u > 0`` side the centroid of the gradient, on the ``u < 0`` side of its
    negative, over ``+-half_px`` about the maximum, the window's floor
    subtracted. Sums are accumulated in float64 (the twin sums float32), so
    the centroids agree to ~1e-6 px.

    Parameters
    ----------
    prof : float32 array of shape (n, m)
        Intensity sampled on n arcs at arc positions `u`, counts.
    u : float64 array of shape (m,)
        Increasing arc positions, px (m >= 3).
    sign : float
        -1 for a blade brighter than the background, +1 for a darker one.
    half_px : float
        Half window of the centroid, px.
    up, un : float64 arrays of shape (n,), output
        Edge positions on the ``u > 0`` and ``u < 0`` sides, px (NaN when the
        window carries no gradient).
    """
    n, m = prof.shape
    du = u[1] - u[0]
    uniform = True
    for j in range(1, m - 1):
        if u[j + 1] - u[j] != du:
            uniform = False
    nwin = int(math.ceil(half_px / du))
    g = np.empty(m, dtype=np.float32)
    for i in range(n):
        f = prof[i]
        g[0] = np.float32((f[1] - f[0]) / (u[1] - u[0])) * sign
        g[m - 1] = np.float32((f[m - 1] - f[m - 2]) / (u[m - 1] - u[m - 2])) * sign
        for j in range(1, m - 1):
            if uniform:
                v = (f[j + 1] - f[j - 1]) / (2.0 * du)
            else:
                h1, h2 = u[j] - u[j - 1], u[j + 1] - u[j]
                v = (-h2 / (h1 * (h1 + h2)) * f[j - 1] + (h2 - h1) / (h1 * h2) * f[j]
                     + h1 / (h2 * (h1 + h2)) * f[j + 1])
            g[j] = np.float32(v) * sign
        for side in (1.0, -1.0):
            best, k = -np.inf, -1
            for j in range(m):
                if side * u[j] > 0 and side * g[j] > best:
                    best, k = side * g[j], j
            lo = 0.0
            first = True
            for o in range(-nwin, nwin + 1):
                j = min(max(k + o, 0), m - 1)
                w = side * g[j] if side * u[j] > 0 else 0.0
                if first or w < lo:
                    lo, first = w, False
            tot = 0.0
            mom = 0.0
            for o in range(-nwin, nwin + 1):
                j = min(max(k + o, 0), m - 1)
                w = side * g[j] if side * u[j] > 0 else 0.0
                w = max(w - lo, 0.0)
                tot += w
                mom += w * u[j]
            c = mom / tot if tot > 0 else np.nan
            if side > 0:
                up[i] = c
            else:
                un[i] = c


@numba.njit(cache=True)
def _steger_candidates(rx, ry, rxx, rxy, ryy, sign, thr, mask, edge, out):  # pragma: no cover
    """Pixels of a line and their Steger step, in one pass over a region.

    Compiled twin of ``tracking._ridge._candidates_numpy`` (the reference):
    per pixel (row-major, not within `edge` px of the border, not in `mask`)
    the most negative Hessian eigenvalue ``lam`` of the responses times
    `sign` (+1 bright, -1 dark line); where ``lam < -thr`` the unit normal
    and the step ``t`` along it to the zero of the first derivative; pixels
    with ``|t| <= 1`` are kept. float32 arithmetic as in the twin (libm
    ``atan2f``/``sinf`` may differ from NumPy's in the last bit).

    Parameters
    ----------
    rx, ry, rxx, rxy, ryy : float32 arrays of shape (h, w)
        Gaussian-derivative responses, counts/px^k.
    sign : float
    thr : float
        Threshold on ``-lam``, counts/px^2.
    mask : bool array of shape (h, w), or (0, 0) for none
        Pixels whose points are rejected.
    edge : int
    out : float32 array of shape (6, h * w), output
        Rows ``iy, ix, nx, ny, t, lam`` of the kept pixels.

    Returns
    -------
    int
        Number of kept pixels (the first columns of `out`).
    """
    h, w = rx.shape
    sg = np.float32(sign)
    half = np.float32(0.5)
    neg_thr = np.float32(-thr)
    use_mask = mask.shape[0] > 0
    n = 0
    for i in range(edge, h - edge):
        for j in range(edge, w - edge):
            a, b, c = sg * rxx[i, j], sg * rxy[i, j], sg * ryy[i, j]
            hd = half * (a - c)
            lam = half * (a + c) - np.float32(math.sqrt(hd * hd + b * b))
            if not lam < neg_thr or (use_mask and mask[i, j]):
                continue
            phi = half * np.float32(math.atan2(np.float32(2.0) * b, a - c))
            nx = -np.float32(math.sin(phi))
            ny = np.float32(math.cos(phi))
            t = -(sg * rx[i, j] * nx + sg * ry[i, j] * ny) / lam
            if abs(t) <= 1.0:
                out[0, n], out[1, n], out[2, n] = i, j, nx
                out[3, n], out[4, n], out[5, n] = ny, t, lam
                n += 1
    return n


@numba.njit(cache=True)
def _project_on_polyline(px, py, arc, x, y, k, out):  # pragma: no cover - jitted
    """Projection of points on a polyline near their nearest vertex.

    Compiled twin of ``tracking._link._project_numpy`` (the reference): for
    point i the segments ``k[i] - 1`` and ``k[i]`` (clamped) are tried, in
    that order, and the nearer projection wins (the later one only when
    strictly nearer).

    Parameters
    ----------
    px, py : float64 arrays of shape (m,)
        Polyline vertices, px (m >= 2).
    arc : float64 array of shape (m,)
        Arc length at the vertices, px.
    x, y : float64 arrays of shape (n,)
        Points, px.
    k : int64 array of shape (n,)
        Nearest vertex of each point.
    out : float64 array of shape (4, n), output
        Rows: arc parameter of the projection, signed offset (positive to the
        left of the direction of travel in image axes, i.e. ``e x (q - a)``),
        unit tangent x and y of the segment used.
    """
    m = px.shape[0]
    for i in range(x.shape[0]):
        best = np.inf
        for j in (k[i] - 1, k[i]):
            j = min(max(j, 0), m - 2)
            ex, ey = px[j + 1] - px[j], py[j + 1] - py[j]
            ln = max(math.hypot(ex, ey), 1e-12)
            t = ((x[i] - px[j]) * ex + (y[i] - py[j]) * ey) / (ln * ln)
            t = min(max(t, 0.0), 1.0)
            dist = math.hypot(x[i] - px[j] - t * ex, y[i] - py[j] - t * ey)
            if dist < best:
                best = dist
                out[0, i] = arc[j] + t * ln
                out[1, i] = (ex * (y[i] - py[j]) - ey * (x[i] - px[j])) / ln
                out[2, i] = ex / ln
                out[3, i] = ey / ln
