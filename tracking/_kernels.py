"""Compiled (numba) kernels of the tracking package.

Private. Each kernel takes arrays only, writes into preallocated outputs (or,
where the output length is only known inside, returns new arrays) and has a
pure-NumPy twin that stays the reference (named in its docstring); the tests
assert that the two agree. Kernels are compiled lazily on first call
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
    orient = _polygon_orientation(poly)
    for i in range(x.shape[0]):
        d[i], bx[i], by[i] = _polygon_distance_at(poly, orient, x[i], y[i])


@numba.njit(cache=True, inline="always")
def _polygon_orientation(poly):  # pragma: no cover - jitted
    """The sign of a polygon's orientation from its first three vertices (0: degenerate)."""
    c = ((poly[1, 0] - poly[0, 0]) * (poly[2, 1] - poly[1, 1])
         - (poly[1, 1] - poly[0, 1]) * (poly[2, 0] - poly[1, 0]))
    return 1.0 if c > 0 else (-1.0 if c < 0 else 0.0)


@numba.njit(cache=True, inline="always")
def _polygon_distance_at(poly, orient, qx, qy):  # pragma: no cover - jitted
    """:func:`_polygon_signed_distance` of one point ``(qx, qy)``: ``(d, bx, by)``.

    `orient` is :func:`_polygon_orientation` of `poly`. Inlined where it is
    called (no arrays per point), for the batch kernel and the gap kernel's
    bounded search alike.
    """
    m = poly.shape[0]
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
    return (-best if inside else best), nx, ny


#: glibc's hypot constants: inputs scaled by 2^-600 above 2^511 (by 2^600 below 2^-459),
#: and the smaller part negligible below 2^-54 of the larger
_HYPOT_LARGE, _HYPOT_TINY, _HYPOT_SCALE, _HYPOT_EPS = 2.0 ** 511, 2.0 ** -459, 2.0 ** -600, 2.0 ** -54


@numba.njit(cache=True, inline="always", error_model="numpy")
def _hypot(x, y):  # pragma: no cover - jitted
    """``math.hypot(x, y)`` without the libm call: inlined, branch-free (loops of it vectorise).

    Borges' corrected algorithm ("An improved algorithm for hypot(a, b)",
    2019) in the operations of glibc's ``__hypot`` (2.35 and later, built
    without FMA): ``h = sqrt(ax^2 + ay^2)`` (``ax >= ay``) corrected by
    one Newton step with the rounding error of the squares, the inputs
    scaled by a power of two where their squares would over- or underflow,
    ``ax + ay`` where ``ay`` is negligible; infinite if either part is.
    The result is within one ulp of the exact ``sqrt(x^2 + y^2)`` (tested
    against 80-digit decimals) and, being glibc's operations in glibc's
    order, the same double as glibc's (tested where the C library is glibc
    >= 2.35); the selects replace the library's branches.
    """
    x, y = abs(x), abs(y)
    ax = y if x < y else x
    ay = x if x < y else y
    big = ax > _HYPOT_LARGE
    tiny = ay < _HYPOT_TINY
    sc = _HYPOT_SCALE if big else (1.0 / _HYPOT_SCALE if tiny else 1.0)
    bx, by = ax * sc, ay * sc  # exact (powers of two)
    h = math.sqrt(bx * bx + by * by)
    d1 = h - by
    d2 = h - bx
    c = h <= 2.0 * by
    t1 = bx * (2.0 * d1 - bx) if c else 2.0 * d2 * (bx - 2.0 * by)
    t2 = (d1 - 2.0 * (bx - by)) * d1 if c else (4.0 * d2 - by) * by + d2 * d2
    r = (h - (t1 + t2) / (2.0 * h)) / sc
    # glibc's negligibility tests: ay <= ax eps, or ax >= ay / eps when ay is tiny
    small = ax >= ay / _HYPOT_EPS if (tiny and not big) else ay <= ax * _HYPOT_EPS
    r = ax + ay if small else r
    return math.inf if (ax == math.inf or ay == math.inf) else r


@numba.njit(cache=True, error_model="numpy")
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


@numba.njit(cache=True, error_model="numpy")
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


@numba.njit(cache=True, error_model="numpy")
def _basis_at(t, k, x, out, left, right):  # pragma: no cover - jitted
    """Knot interval of `x` (returned) and the B-splines nonzero there (into `out`)."""
    i = _span(t, k, x)
    _basis(t, k, i, x, out, left, right)
    return i


@numba.njit(cache=True, error_model="numpy")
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
    chol, basis, span = _lsq_factor(t, x)
    for q in range(v.shape[1]):
        _lsq_solve(chol, basis, span, v[:, q], coef[:, q])


@numba.njit(cache=True, inline="always", error_model="numpy")
def _cubic_basis(t, i, x):  # pragma: no cover - jitted
    """The four cubic B-splines nonzero on knot interval `i` at `x` (:func:`_cubic_basis_of`)."""
    return _cubic_basis_of(t[i - 2], t[i - 1], t[i], t[i + 1], t[i + 2], t[i + 3], x)


@numba.njit(cache=True, inline="always", error_model="numpy")
def _cubic_basis_of(t0, t1, t2, t3, t4, t5, x):  # pragma: no cover - jitted
    """The four cubic B-splines nonzero on the interval ``t2 <= x < t3`` of the knots ``t0 .. t5``.

    :func:`_basis` for ``k = 3`` on locals: the same operations in the same
    order (Cox-de Boor), so the same values, without scratch arrays; the
    knots as scalars, so that a loop over the points of one interval
    vectorises.
    """
    left1, right1 = x - t2, t3 - x
    tmp = 1.0 / (right1 + left1)
    b0, b1 = 0.0 + right1 * tmp, left1 * tmp
    left2, right2 = x - t1, t4 - x
    tmp = b0 / (right1 + left2)
    b0, saved = 0.0 + right1 * tmp, left2 * tmp
    tmp = b1 / (right2 + left1)
    b1, b2 = saved + right2 * tmp, left1 * tmp
    left3, right3 = x - t0, t5 - x
    tmp = b0 / (right1 + left3)
    b0, saved = 0.0 + right1 * tmp, left3 * tmp
    tmp = b1 / (right2 + left2)
    b1, saved = saved + right2 * tmp, left2 * tmp
    tmp = b2 / (right3 + left1)
    b2, b3 = saved + right3 * tmp, left1 * tmp
    return b0, b1, b2, b3


@numba.njit(cache=True, error_model="numpy")
def _lsq_factor(t, x):  # pragma: no cover - jitted
    """The basis values at `x` and the Cholesky factor of :func:`_bspline_lsq`'s normal equations.

    Returns ``chol`` (m + 4, 4) with ``chol[j, 0] = L[j, j]``, ``chol[j, d]
    = L[j + d, j]``; ``basis`` (4, n), the cubic B-splines nonzero at each
    ``x[p]``, and ``span`` (n,), its knot interval ``i`` (those B-splines are
    ``i - 3 .. i``): what :func:`_lsq_solve` needs for any data at the same `x`.
    The normal equations are summed point by point in the order of `x`.
    """
    nc = t.shape[0] - 4
    n = x.shape[0]
    band = np.zeros((nc, 4))  # band[j, d] = (B^T B)[j, j + d]
    basis = np.empty((4, n))
    span = np.empty(n, dtype=np.int64)
    i = 3
    for p in range(n):
        if not (t[i] <= x[p] < t[i + 1]) or i >= nc:  # increasing x: walk, else search
            i = _span(t, 3, x[p])
        span[p] = i
    p = 0
    while p < n:  # each run of points in one interval: its basis, then its ten entries
        i = span[p]
        e = p + 1
        while e < n and span[e] == i:
            e += 1
        # views from 0 and the knots in locals: the loop vectorises (no index wraparound)
        t0, t1, t2, t3, t4, t5 = t[i - 2], t[i - 1], t[i], t[i + 1], t[i + 2], t[i + 3]
        xs, o0, o1, o2, o3 = x[p:e], basis[0, p:e], basis[1, p:e], basis[2, p:e], basis[3, p:e]
        for q in range(e - p):
            o0[q], o1[q], o2[q], o3[q] = _cubic_basis_of(t0, t1, t2, t3, t4, t5, xs[q])
        r = i - 3  # the sums in registers
        e00, e01, e02, e03 = band[r, 0], band[r, 1], band[r, 2], band[r, 3]
        e11, e12, e13 = band[r + 1, 0], band[r + 1, 1], band[r + 1, 2]
        e22, e23, e33 = band[r + 2, 0], band[r + 2, 1], band[r + 3, 0]
        for q in range(p, e):
            b0, b1, b2, b3 = basis[0, q], basis[1, q], basis[2, q], basis[3, q]
            e00 += b0 * b0
            e01 += b0 * b1
            e02 += b0 * b2
            e03 += b0 * b3
            e11 += b1 * b1
            e12 += b1 * b2
            e13 += b1 * b3
            e22 += b2 * b2
            e23 += b2 * b3
            e33 += b3 * b3
        band[r, 0], band[r, 1], band[r, 2], band[r, 3] = e00, e01, e02, e03
        band[r + 1, 0], band[r + 1, 1], band[r + 1, 2] = e11, e12, e13
        band[r + 2, 0], band[r + 2, 1], band[r + 3, 0] = e22, e23, e33
        p = e
    # banded Cholesky: band[j, 0] = L[j, j], band[j, d] = L[j + d, j]
    for j in range(nc):
        s = band[j, 0]
        for d in range(1, 4):
            if j - d >= 0:
                s -= band[j - d, d] ** 2
        ljj = math.sqrt(s)
        band[j, 0] = ljj
        for d in range(1, 4):
            if j + d < nc:
                s = band[j, d]
                for e in range(1, 4 - d):
                    if j - e >= 0:
                        s -= band[j - e, e] * band[j - e, e + d]
                band[j, d] = s / ljj
    return band, basis, span


@numba.njit(cache=True, error_model="numpy")
def _lsq_solve(chol, basis, span, v, coef):  # pragma: no cover - jitted
    """Coefficients (m + 4,) into `coef` for data `v` (n,) at the abscissae of :func:`_lsq_factor`."""
    nc = chol.shape[0]
    n = v.shape[0]
    rhs = np.zeros(nc)
    p = 0
    while p < n:  # B^T v, a run of points of one interval at a time, in registers
        r = span[p] - 3
        e0, e1, e2, e3 = rhs[r], rhs[r + 1], rhs[r + 2], rhs[r + 3]
        q = p
        while q < n and span[q] == r + 3:
            e0 += basis[0, q] * v[q]
            e1 += basis[1, q] * v[q]
            e2 += basis[2, q] * v[q]
            e3 += basis[3, q] * v[q]
            q += 1
        rhs[r], rhs[r + 1], rhs[r + 2], rhs[r + 3] = e0, e1, e2, e3
        p = q
    for j in range(nc):  # forward: L y = rhs
        s = rhs[j]
        for d in range(1, 4):
            if j - d >= 0:
                s -= chol[j - d, d] * coef[j - d]
        coef[j] = s / chol[j, 0]
    for j in range(nc - 1, -1, -1):  # back: L^T c = y
        s = coef[j]
        for d in range(1, 4):
            if j + d < nc:
                s -= chol[j, d] * coef[j + d]
        coef[j] = s / chol[j, 0]


@numba.njit(cache=True, error_model="numpy")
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


@numba.njit(cache=True, error_model="numpy")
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
    seg = np.empty(m - 1)  # segment lengths, once per polyline rather than twice per point
    for j in range(m - 1):
        seg[j] = max(_hypot(px[j + 1] - px[j], py[j + 1] - py[j]), 1e-12)
    n = x.shape[0]
    # the two segments' vertices gathered first, so that the arithmetic below vectorises
    g = np.empty((10, n))
    for i in range(n):
        ja, jb = min(max(k[i] - 1, 0), m - 2), min(max(k[i], 0), m - 2)
        g[0, i], g[1, i], g[2, i], g[3, i], g[4, i] = px[ja], py[ja], px[ja + 1], py[ja + 1], seg[ja]
        g[5, i], g[6, i], g[7, i], g[8, i], g[9, i] = px[jb], py[jb], px[jb + 1], py[jb + 1], seg[jb]
    jv = np.empty(n, dtype=np.int64)
    for i in range(n):  # both segments, then the winner's values (selects, no branches)
        ta, da = _segment_projection(g[0, i], g[1, i], g[2, i], g[3, i], g[4, i], x[i], y[i])
        tb, db = _segment_projection(g[5, i], g[6, i], g[7, i], g[8, i], g[9, i], x[i], y[i])
        later = db < da
        ax, ay = (g[5, i], g[6, i]) if later else (g[0, i], g[1, i])
        ex = (g[7, i] if later else g[2, i]) - ax
        ey = (g[8, i] if later else g[3, i]) - ay
        ln = g[9, i] if later else g[4, i]
        t = tb if later else ta
        jv[i] = 1 if later else 0
        out[0, i] = t * ln
        out[1, i] = (ex * (y[i] - ay) - ey * (x[i] - ax)) / ln
        out[2, i] = ex / ln
        out[3, i] = ey / ln
    for i in range(n):
        j = min(max(k[i] - 1 + jv[i], 0), m - 2)
        out[0, i] = arc[j] + out[0, i]


@numba.njit(cache=True, inline="always", error_model="numpy")
def _segment_projection(ax, ay, bx, by, ln, x, y):  # pragma: no cover - jitted
    """Parameter (0..1) of the point of segment ``a b`` (length `ln`) nearest ``(x, y)``, and the distance to it."""
    ex, ey = bx - ax, by - ay
    t = ((x - ax) * ex + (y - ay) * ey) / (ln * ln)
    t = min(max(t, 0.0), 1.0)
    return t, _hypot(x - ax - t * ex, y - ay - t * ey)


# -- smoothing spline of an ordered chain (twin: tracking._link._smooth_numpy) --------------

@numba.njit(cache=True, inline="always", error_model="numpy")
def _interp_from(xq, xp, fp, lo):  # pragma: no cover - jitted
    """``numpy.interp(xq, xp, fp)`` for one abscissa, walking from interval `lo`.

    `xp` non-decreasing, ``xp[lo] <= xq`` or ``lo = 0``; clamped ends.
    Returns the value and the interval to start the next (larger) one
    from: the one interval with ``xp[lo] <= xq < xp[lo + 1]``, the one a
    binary search finds.
    """
    n = xp.shape[0]
    if xq <= xp[0]:
        return fp[0], 0
    if xq >= xp[n - 1]:
        return fp[n - 1], lo
    while xp[lo + 1] <= xq:
        lo += 1
    return fp[lo] + (xq - xp[lo]) * ((fp[lo + 1] - fp[lo]) / (xp[lo + 1] - xp[lo])), lo


@numba.njit(cache=True, error_model="numpy")
def _searchsorted(a, v, right):  # pragma: no cover - jitted
    """``numpy.searchsorted(a, v, "right" if right else "left")`` for one value."""
    lo, hi = 0, a.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if a[mid] < v or (right and a[mid] == v):
            lo = mid + 1
        else:
            hi = mid
    return lo


@numba.njit(cache=True, error_model="numpy")
def _supported_knots(s, knots):  # pragma: no cover - jitted
    """Compiled twin of ``tracking._link._supported``: knots with >= 2 points per interval."""
    kept = np.empty(knots.shape[0], dtype=np.int64)
    nk = 0
    last = _searchsorted(s, s[0], True)
    for k in range(knots.shape[0]):
        if _searchsorted(s, knots[k], False) - last >= 2:
            kept[nk] = k
            nk += 1
            last = _searchsorted(s, knots[k], True)
    while nk > 0 and s.shape[0] - _searchsorted(s, knots[kept[nk - 1]], True) < 2:
        nk -= 1
    return knots[kept[:nk]]


@numba.njit(cache=True, error_model="numpy")
def _smoothed_tangent(s, x, y, k):  # pragma: no cover - jitted
    """The chain's gradient ``d(x, y)/ds``, box-smoothed over ``2k + 1`` points: tx, ty (n,).

    The steps of ``tracking._link._knots``: ``numpy.gradient(x, s)``
    (second order inside, first order at the ends) and ``numpy.convolve(..,
    box, "same")``, each point's window summed in order from its first
    point (the loops run over the points for each offset: they vectorise).
    """
    n = s.shape[0]
    gx, gy = np.empty(n), np.empty(n)
    gx[0] = (x[1] - x[0]) / (s[1] - s[0])
    gy[0] = (y[1] - y[0]) / (s[1] - s[0])
    gx[n - 1] = (x[n - 1] - x[n - 2]) / (s[n - 1] - s[n - 2])
    gy[n - 1] = (y[n - 1] - y[n - 2]) / (s[n - 1] - s[n - 2])
    for i in range(1, n - 1):
        dx1, dx2 = s[i] - s[i - 1], s[i + 1] - s[i]
        a = -dx2 / (dx1 * (dx1 + dx2))
        b = (dx2 - dx1) / (dx1 * dx2)
        c = dx1 / (dx2 * (dx1 + dx2))
        gx[i] = a * x[i - 1] + b * x[i] + c * x[i + 1]
        gy[i] = a * y[i - 1] + b * y[i] + c * y[i + 1]
    w = 1.0 / (2 * k + 1)
    tx, ty = np.zeros(n), np.zeros(n)
    for o in range(-k, k + 1):
        lo, hi = max(-o, 0), min(n - o, n)
        # views indexed from 0: no index wraparound test, so the loop vectorises
        ax, ay, bx, by = tx[lo:hi], ty[lo:hi], gx[lo + o:hi + o], gy[lo + o:hi + o]
        for i in range(hi - lo):
            ax[i] += bx[i] * w
            ay[i] += by[i] * w
    return tx, ty


@numba.njit(cache=True, error_model="numpy")
def _unwrapped_angle(tx, ty):  # pragma: no cover - jitted
    """``numpy.unwrap(numpy.arctan2(ty, tx))``."""
    n = tx.shape[0]
    ang = np.empty(n)
    for i in range(n):
        ang[i] = math.atan2(ty[i], tx[i])
    corr = 0.0
    prev = ang[0]
    for i in range(1, n):
        dd = ang[i] - prev
        prev = ang[i]
        ddmod = (dd + math.pi) % (2.0 * math.pi) - math.pi
        if ddmod == -math.pi and dd > 0:
            ddmod = math.pi
        if abs(dd) >= math.pi:
            corr += ddmod - dd
        ang[i] = ang[i] + corr
    return ang


@numba.njit(cache=True, error_model="numpy")
def _turns_below(s, tx, ty, ng, limit):  # pragma: no cover - jitted
    """Whether :func:`_chain_knots` surely finds no grid point bent, without the angles.

    The test there compares the unwrapped direction interpolated 4 px
    ahead of and behind each grid point ``s[0] + 4 + i`` (i < `ng`); each
    interpolated value lies between the angles of the two points about it,
    so their difference is at most the sum of the turns ``|dtheta|`` from
    the point behind to the one ahead. Each turn is bounded by ``tan
    |dtheta| = |t_i x t_i+1| / (t_i . t_i+1)`` (infinite when the tangents
    are 90 degrees apart or more); True when every grid point's sum stays
    1e-6 rad under `limit` (far above the rounding of the angles).
    """
    n = s.shape[0]
    bound = np.empty(n)
    bound[0] = 0.0
    for i in range(n - 1):
        cross = tx[i] * ty[i + 1] - ty[i] * tx[i + 1]
        dot = tx[i] * tx[i + 1] + ty[i] * ty[i + 1]
        bound[i + 1] = abs(cross) / dot if dot > 0 else np.inf
    for i in range(1, n):  # running sum: the bound of the turn from point 0 to point i
        bound[i] += bound[i - 1]
    ahead = behind = 0
    for i in range(ng):
        g = s[0] + 4.0 + i * 1.0
        while ahead + 1 < n and s[ahead + 1] <= g + 4.0:
            ahead += 1
        while behind + 1 < n and s[behind + 1] <= g - 4.0:
            behind += 1
        if not bound[min(ahead + 1, n - 1)] - bound[behind] <= limit - 1e-6:
            return False
    return True


@numba.njit(cache=True, error_model="numpy")
def _chain_knots(s, x, y, knot_px):  # pragma: no cover - jitted
    """Compiled twin of ``tracking._link._knots`` (same rules, same order of operations)."""
    s0, s1 = s[0], s[s.shape[0] - 1]
    n_int = max(int(math.floor((s1 - s0) / knot_px)) - 1, 0)
    step = (s1 - s0) / (n_int + 1)
    reg = np.empty(n_int)
    for i in range(n_int):
        reg[i] = (i + 1) * step + s0
    regular = _supported_knots(s, reg)
    if s1 - s0 < 24.0:
        return regular
    k = min(5, max(s.shape[0] // 10, 1))
    tx, ty = _smoothed_tangent(s, x, y, k)
    ng = max(int(math.ceil((s1 - 4.0 - (s0 + 4.0)) / 1.0)), 0)
    if _turns_below(s, tx, ty, ng, 0.32):
        return regular
    ang = _unwrapped_angle(tx, ty)
    bent = np.empty(ng)
    nb = 0
    ahead = behind = 0
    for i in range(ng):
        g = s0 + 4.0 + i * 1.0
        a_ahead, ahead = _interp_from(g + 4.0, s, ang, ahead)
        a_behind, behind = _interp_from(g - 4.0, s, ang, behind)
        if abs(a_ahead - a_behind) > 0.32:
            bent[nb] = g
            nb += 1
    if nb == 0:
        return regular
    cand = np.empty(5 * nb)
    for i in range(nb):
        for j in range(5):
            cand[5 * i + j] = bent[i] - 8.0 + j * 4.0
    cand = np.unique(cand)
    inside = cand[(cand > s0 + 2.0) & (cand < s1 - 2.0)]
    dense = np.empty(inside.shape[0])
    nd = 0
    for i in range(inside.shape[0]):  # a value closer than 3 px to its predecessor is dropped
        if i == 0 or inside[i] - inside[i - 1] >= 3.0:
            dense[nd] = inside[i]
            nd += 1
    dense = dense[:nd]
    both = np.empty(regular.shape[0] + nd)
    nf = 0
    for i in range(regular.shape[0]):
        near = np.inf
        for j in range(nd):
            near = min(near, abs(regular[i] - dense[j]))
        if nd == 0 or near > 6.0:
            both[nf] = regular[i]
            nf += 1
    both[nf:nf + nd] = dense
    return _supported_knots(s, np.sort(both[:nf + nd]))


@numba.njit(cache=True, error_model="numpy")
def _knot_vector(s, knots):  # pragma: no cover - jitted
    """The cubic spline's full knot vector on ``s[0] .. s[-1]``: ends four times, `knots` inside."""
    nk = knots.shape[0]
    t = np.empty(nk + 8)
    t[:4] = s[0]
    t[4:4 + nk] = knots
    t[4 + nk:] = s[s.shape[0] - 1]
    return t


@numba.njit(cache=True, error_model="numpy")
def _pp_basis(t):  # pragma: no cover - jitted
    """The cubic B-splines of the knots `t` at four points of each interval, for :func:`_curve_fit`.

    Shape (p, 4, 4): interval ``q`` (``t[q + 3] .. t[q + 4]``, of p), point
    ``j`` (a third of the interval apart), the B-splines ``q .. q + 3``.
    They depend on the knots only: one table serves every fit on them.
    """
    nk = t.shape[0] - 8
    out = np.empty((nk + 1, 4, 4))
    for q in range(nk + 1):
        lo, ln = t[q + 3], t[q + 4] - t[q + 3]
        for j in range(4):
            out[q, j, 0], out[q, j, 1], out[q, j, 2], out[q, j, 3] = _cubic_basis(
                t, q + 3, lo + j * ln / 3.0)
    return out


@numba.njit(cache=True, error_model="numpy")
def _curve_fit(t, chol, basis, span, ppb, px, py):  # pragma: no cover - jitted
    """Least-squares cubic ``x(s), y(s)`` on the knots `t` as piecewise cubics (:func:`_pp_eval`).

    ``chol, basis, span`` are :func:`_lsq_factor` of ``t`` and the
    abscissae ``s`` of `px`, `py`, ``ppb`` is :func:`_pp_basis` of ``t``
    (one factor and table serve every fit at the same ``s``). Returns
    ``bp`` (p + 1,) breakpoints (``s[0]``, the knots, ``s[-1]``) and ``a``
    (p, 4, 2): per interval the power coefficients in ``h = u - bp[i]``,
    from the B-spline of :func:`_bspline_lsq` sampled at four points of the
    interval (rounding ~1e-12 px against its de Boor evaluation).
    """
    nk = t.shape[0] - 8
    c = np.empty((2, t.shape[0] - 4))
    _lsq_solve(chol, basis, span, px, c[0])
    _lsq_solve(chol, basis, span, py, c[1])
    bp = t[3:t.shape[0] - 3].copy()
    a = np.empty((nk + 1, 4, 2))
    val = np.empty(4)
    for q in range(nk + 1):
        g = 3.0 / (bp[q + 1] - bp[q])
        for d in range(2):
            for j in range(4):
                acc = 0.0
                for e in range(4):
                    acc += ppb[q, j, e] * c[d, q + e]
                val[j] = acc
            d1 = val[1] - val[0]
            d2 = val[2] - 2.0 * val[1] + val[0]
            d3 = val[3] - 3.0 * val[2] + 3.0 * val[1] - val[0]
            a[q, 0, d] = val[0]
            a[q, 1, d] = (d1 - 0.5 * d2 + d3 / 3.0) * g
            a[q, 2, d] = (0.5 * d2 - 0.5 * d3) * g * g
            a[q, 3, d] = d3 / 6.0 * g * g * g
    return bp, a


@numba.njit(cache=True, error_model="numpy")
def _pp_eval(bp, a, u, nu):  # pragma: no cover - jitted
    """Derivative `nu` (0, 1, 2) of the piecewise cubic ``(bp, a)`` at `u`: x and y, each (len(u),).

    Outside ``[bp[0], bp[-1]]`` the end pieces are extrapolated (as a
    B-spline evaluation does). Each run of consecutive `u` in one piece is
    evaluated in a loop of its own (it vectorises); fastest for increasing
    `u` (the piece is walked, not searched).
    """
    nint = a.shape[0]
    n = u.shape[0]
    ox, oy = np.empty(n), np.empty(n)
    q = 0
    p = 0
    while p < n:
        x = u[p]
        if not (bp[q] <= x < bp[q + 1]):
            if q + 2 <= nint and bp[q + 1] <= x < bp[q + 2]:
                q += 1
            elif x < bp[1]:
                q = 0
            elif x >= bp[nint - 1]:
                q = nint - 1
            else:
                q = _searchsorted(bp, x, True) - 1
        lo = bp[q] if q > 0 else -np.inf  # the piece's points: the end pieces extrapolate
        hi = bp[q + 1] if q < nint - 1 else np.inf
        e = p + 1
        while e + 8 <= n:  # eight at a time while all are in the piece (a test that vectorises)
            w = u[e:e + 8]
            inside = True
            for j in range(8):
                inside &= (lo <= w[j]) & (w[j] < hi)
            if not inside:
                break
            e += 8
        while e < n and lo <= u[e] < hi:
            e += 1
        b = bp[q]
        ax0, ax1, ax2, ax3 = a[q, 0, 0], a[q, 1, 0], a[q, 2, 0], a[q, 3, 0]
        ay0, ay1, ay2, ay3 = a[q, 0, 1], a[q, 1, 1], a[q, 2, 1], a[q, 3, 1]
        uu, xx, yy = u[p:e], ox[p:e], oy[p:e]  # views from 0: the loops vectorise
        if nu == 0:
            for r in range(e - p):
                h = uu[r] - b
                xx[r] = ax0 + h * (ax1 + h * (ax2 + h * ax3))
                yy[r] = ay0 + h * (ay1 + h * (ay2 + h * ay3))
        elif nu == 1:
            for r in range(e - p):
                h = uu[r] - b
                xx[r] = ax1 + h * (2.0 * ax2 + h * 3.0 * ax3)
                yy[r] = ay1 + h * (2.0 * ay2 + h * 3.0 * ay3)
        else:
            for r in range(e - p):
                h = uu[r] - b
                xx[r] = 2.0 * ax2 + h * 6.0 * ax3
                yy[r] = 2.0 * ay2 + h * 6.0 * ay3
        p = e
    return ox, oy


@numba.njit(cache=True, error_model="numpy")
def _extent(x, y):  # pragma: no cover - jitted
    """``min x, min y, max x, max y`` of points (n >= 1), in one pass."""
    x0, y0, x1, y1 = x[0], y[0], x[0], y[0]
    for i in range(1, x.shape[0]):
        x0, x1 = min(x0, x[i]), max(x1, x[i])
        y0, y1 = min(y0, y[i]), max(y1, y[i])
    return x0, y0, x1, y1


@numba.njit(cache=True, error_model="numpy")
def _steps_covered_kernel(kx, ky, px, py, limit):  # pragma: no cover - jitted
    """Whether the points ``(px, py)`` leave no step of the chain ``(kx, ky)`` > `limit` px empty.

    Compiled twin of ``tracking._tracker._steps_covered_numpy`` (the
    reference; the rule is :func:`tracking._tracker._steps_covered`'s): each
    step of the chain longer than `limit` px (:func:`_hypot`) is covered
    when the points within 1 px of its straight join, projected on it, leave
    no interval longer than `limit` (the same operations, so the same
    decisions). Shapes: (n,) and (m,), px.
    """
    n = kx.shape[0]
    steps = np.empty(max(n - 1, 0))
    for k in range(n - 1):  # all steps first: a loop that vectorises
        steps[k] = _hypot(kx[k + 1] - kx[k], ky[k + 1] - ky[k])
    u = np.empty(px.shape[0])
    for k in range(n - 1):
        step = steps[k]
        if not step > limit:
            continue
        dx, dy = kx[k + 1] - kx[k], ky[k + 1] - ky[k]
        ux, uy = dx / step, dy / step
        m = 0
        for i in range(px.shape[0]):
            rx, ry = px[i] - kx[k], py[i] - ky[k]
            along = rx * ux + ry * uy
            if abs(rx * uy - ry * ux) <= 1.0 and along > 0.0 and along < step:
                u[m] = along
                m += 1
        cover = np.sort(u[:m])
        last = 0.0
        for j in range(m):
            if cover[j] - last > limit:
                return False
            last = cover[j]
        if step - last > limit:
            return False
    return True


@numba.njit(cache=True, error_model="numpy")
def _chord_length(x, y):  # pragma: no cover - jitted
    """Chord length along the points, nudged by ``1e-6 i`` (twin: ``tracking._link._chord``)."""
    s = _arc_along(x, y)
    for i in range(s.shape[0]):
        s[i] += i * 1e-6
    return s


@numba.njit(cache=True, error_model="numpy")
def _arc_along(x, y):  # pragma: no cover - jitted
    """Length along the points (n >= 1) from the first, px: the steps summed in order.

    The steps first (:func:`_hypot`, a loop that vectorises), then their
    running sum.
    """
    n = x.shape[0]
    arc = np.empty(n)
    arc[0] = 0.0
    for i in range(1, n):
        arc[i] = _hypot(x[i] - x[i - 1], y[i] - y[i - 1])
    acc = 0.0
    for i in range(1, n):
        acc += arc[i]
        arc[i] = acc
    return arc


@numba.njit(cache=True, error_model="numpy")
def _across(rx, ry, tx, ty):  # pragma: no cover - jitted
    """Residual components across the tangents ``(tx, ty)`` (twin: ``tracking._link._perp``)."""
    out = np.empty(rx.shape[0])
    for i in range(rx.shape[0]):
        tn = _hypot(tx[i], ty[i])
        out[i] = (rx[i] * ty[i] - ry[i] * tx[i]) / (tn if tn > 0 else 1.0)
    return out


@numba.njit(cache=True, error_model="numpy")
def _abs_median(v, pos):  # pragma: no cover - jitted
    """``numpy.median(numpy.abs(v[pos]))`` (`pos` int64 (n,), n >= 1), by :func:`_select_rank`.

    The median is an order statistic (the mean of the two middle ones for
    even n), the same values whichever way they are found; NaN gives way to
    ``numpy.median``.
    """
    n = pos.shape[0]
    w = np.empty(n)
    nan = False
    for i in range(n):
        w[i] = abs(v[pos[i]])
        nan |= w[i] != w[i]
    if nan:
        return np.median(w)
    half = n >> 1
    a = _select_rank(w, half if n % 2 else half - 1)
    if n % 2:
        return a
    # the next order statistic: `a` again if it is repeated, else the smallest value above it
    count, above = 0, np.inf
    for i in range(n):
        x = abs(v[pos[i]])
        count += x <= a
        above = min(above, x) if x > a else above
    return (a + (a if count > half else above)) / 2


@numba.njit(cache=True, error_model="numpy")
def _select_rank(w, k):  # pragma: no cover - jitted
    """The `k`-th smallest (0-based) of the NaN-free `w` (overwritten): three-way quickselect.

    Each round partitions the values about the median of three into a
    second buffer without branches (every value is written at both ends
    and kept by the count of one); runs of 16 or fewer are insertion-sorted.
    About twice as fast as ``numpy.median``'s quickselect (~2.4 vs ~4.4 us
    for 500 values).
    """
    n = w.shape[0]
    a, b = w, np.empty(n)
    lo, hi = 0, n
    while hi - lo > 16:
        m = hi - lo
        x0, x1, x2 = a[lo], a[lo + m // 2], a[hi - 1]
        p = max(min(x0, x1), min(max(x0, x1), x2))
        nl = ng = 0
        for i in range(lo, hi):
            x = a[i]
            b[lo + nl] = x
            b[hi - 1 - ng] = x
            nl += x < p
            ng += x > p
        if k < lo + nl:
            hi = lo + nl
        elif k >= hi - ng:
            lo = hi - ng
        else:  # k falls among the values equal to the pivot
            return p
        a, b = b, a
    for i in range(lo + 1, hi):
        x = a[i]
        j = i
        while j > lo and a[j - 1] > x:
            a[j] = a[j - 1]
            j -= 1
        a[j] = x
    return a[k]


@numba.njit(cache=True, error_model="numpy")
def _smooth_chain(x, y, width, strength, idx, min_points, outlier_sd, knot_px, station_px,
                  curv_c):  # pragma: no cover - jitted
    """Spline, outliers, curvature correction and stations of an ordered chain.

    Compiled twin of ``tracking._link._smooth_numpy`` (the reference; the
    same steps and decisions, see its docstring and ``tracking._link``).

    Parameters
    ----------
    x, y, width, strength : float64 arrays of shape (n,)
        Ridge points (px, px, px, counts).
    idx : int64 array of shape (m,)
        The chain: point indices in order along the curve.
    min_points : int
    outlier_sd, knot_px, station_px : float
    curv_c : float
        Curvature-bias coefficient ``(sigma^2 + psf^2) / 2``, px^2; < 0: no
        correction.

    Returns
    -------
    sel : int64 array (k,)
        Kept point indices, in order.
    kx, ky : float64 arrays (k,)
        Kept points after the curvature correction, px.
    fx, fy : float64 arrays (k,)
        The spline at the kept points, px.
    st, sx, sy, sw, ss : float64 arrays (p,)
        Stations: arc length, x, y (px), mean width (px) and strength.
    residual_sd : float
        Robust sd of the final residuals across the curve, px.
    """
    m = idx.shape[0]
    lo0, hi0, lo1, hi1 = np.inf, -np.inf, np.inf, -np.inf
    for i in range(m):
        lo0, hi0 = min(lo0, x[idx[i]]), max(hi0, x[idx[i]])
        lo1, hi1 = min(lo1, y[idx[i]]), max(hi1, y[idx[i]])
    along = x if hi0 - lo0 >= hi1 - lo1 else y
    if along[idx[m - 1]] < along[idx[0]]:
        idx = idx[::-1].copy()
    keep = np.ones(m, dtype=np.bool_)
    # the robust sd only sets the outlier limit max(outlier_sd sd, 0.5): a median at most
    # `small` gives 0.5 (float products are monotone), so the median is needed only when
    # half the residuals or more exceed `small` (0 when the margin does not hold)
    small = 0.5 / (1.4826 * outlier_sd) * (1.0 - 1e-9)
    small = small if outlier_sd * (1.4826 * small) <= 0.5 else 0.0
    knots = np.empty(0)
    ix, iy = x[idx], y[idx]
    for attempt in range(3):
        pos = np.flatnonzero(keep)
        sel = idx[pos]
        every = pos.shape[0] == m  # all kept: the chain itself (read only below)
        px, py = (ix, iy) if every else (x[sel], y[sel])
        s = _chord_length(px, py)
        # knots placed once; later passes keep those with points either side
        knots = _chain_knots(s, px, py, knot_px) if attempt == 0 else _supported_knots(s, knots)
        t = _knot_vector(s, knots)
        chol, basis, span = _lsq_factor(t, s)
        ppb = _pp_basis(t)
        bp, a = _curve_fit(t, chol, basis, span, ppb, px, py)
        slope = None  # the fit's slope at s, when evaluated below
        if attempt == 2:
            break
        if every:
            s_all = s  # every point kept: the interpolation below would give s itself
        else:
            s_all = np.empty(m)
            posf = pos.astype(np.float64)
            lo = 0
            for i in range(m):
                s_all[i], lo = _interp_from(float(i), posf, s, lo)
        fx, fy = _pp_eval(bp, a, s_all, 0)
        tx, ty = _pp_eval(bp, a, s_all, 1)
        res = _across(ix - fx, iy - fy, tx, ty)
        n_small, nan = 0, False
        for i in range(pos.shape[0]):  # pos: the kept points
            r = abs(res[pos[i]])
            n_small += r <= small
            nan |= r != r
        if n_small > pos.shape[0] >> 1 and not nan:  # the median (or both middle values) <= small
            lim = 0.5
        else:
            lim = max(outlier_sd * (1.4826 * _abs_median(res, pos)), 0.5)
        new_keep = np.abs(res) <= lim
        if np.array_equal(new_keep, keep) or new_keep.sum() < min_points:
            # s_all is s at the kept points (interpolation nodes)
            slope = (tx, ty) if every else (tx[pos], ty[pos])
            break
        keep = new_keep
    kx, ky = px.copy(), py.copy()
    if curv_c >= 0:
        d1x, d1y = _pp_eval(bp, a, s, 1) if slope is None else slope
        d2x, d2y = _pp_eval(bp, a, s, 2)
        for i in range(s.shape[0]):
            t2n = max(d1x[i] * d1x[i] + d1y[i] * d1y[i], 1e-12)
            proj = (d2x[i] * d1x[i] + d2y[i] * d1y[i]) / t2n
            kx[i] -= curv_c * ((d2x[i] - proj * d1x[i]) / t2n)
            ky[i] -= curv_c * ((d2y[i] - proj * d1y[i]) / t2n)
        bp, a = _curve_fit(t, chol, basis, span, ppb, kx, ky)  # same s and knots: same factor
    n_s = s.shape[0]
    nf = max(int((s[n_s - 1] - s[0]) * 4), 2)
    fine = np.empty(nf)
    step = (s[n_s - 1] - s[0]) / (nf - 1)
    for i in range(nf):
        fine[i] = i * step + s[0]
    fine[nf - 1] = s[n_s - 1]
    arc = _arc_along(*_pp_eval(bp, a, fine, 0))
    n_st = int(math.ceil((arc[nf - 1] + 1e-9) / station_px))
    st = np.empty(n_st)
    u = np.empty(n_st)
    per = arc[nf - 1] / (nf - 1)  # the arc is nearly uniform along the fine grid: the walk to
    for i in range(n_st):  # each station starts at the node its arc length suggests, stepped back
        st[i] = i * station_px  # while above it, rather than at the last station's (16 nodes away)
        j = min(max(int(st[i] / per) if per > 0 else 0, 0), nf - 1)
        while j > 0 and arc[j] > st[i]:
            j -= 1
        u[i], _ = _interp_from(st[i], arc, fine, j)
    stx, sty = _pp_eval(bp, a, u, 0)
    cnt, sw, ss = np.zeros(n_st), np.zeros(n_st), np.zeros(n_st)
    for i in range(n_s):
        # the fine grid is uniform: the walk starts at the node below s[i] (found by
        # rounding, then stepped back while above it) rather than at the last point's
        j = min(max(int((s[i] - s[0]) / step), 0), nf - 1)
        while j > 0 and fine[j] > s[i]:
            j -= 1
        pos_i, _ = _interp_from(s[i], fine, arc, j)
        b = int(np.rint(pos_i / station_px))
        b = min(max(b, 0), n_st - 1)
        cnt[b] += 1.0
        sw[b] += width[sel[i]]
        ss[b] += strength[sel[i]]
    all_filled = True
    for i in range(n_st):
        all_filled &= (cnt[i] > 0) & (abs(sw[i]) < 1e300) & (abs(ss[i]) < 1e300)
    if all_filled:  # every station has points: the interpolation below would give each its mean
        for i in range(n_st):  # (at a node, x + 0 * slope = x for a finite slope)
            sw[i] /= cnt[i]
            ss[i] /= cnt[i]
    else:
        filled = np.flatnonzero(cnt)
        fb = filled.astype(np.float64)
        mw, ms = sw[filled] / cnt[filled], ss[filled] / cnt[filled]
        lo = 0
        for i in range(n_st):
            sw[i], _ = _interp_from(float(i), fb, mw, lo)
            ss[i], lo = _interp_from(float(i), fb, ms, lo)
    fx, fy = _pp_eval(bp, a, s, 0)
    res = _across(kx - fx, ky - fy, *_pp_eval(bp, a, s, 1))
    return sel, kx, ky, fx, fy, st, stx, sty, sw, ss, 1.4826 * _abs_median(res, np.arange(n_s))


# -- ordering along a predicted curve (twin: tracking._link._order_along_numpy) -------------

@numba.njit(cache=True, error_model="numpy")
def _nearest_vertices(px, py, x, y):  # pragma: no cover - jitted
    """Index of the nearest polyline vertex of every point (ties: the lower index).

    Branch and bound along the polyline's wider axis: vertices sorted by that
    coordinate are scanned outwards from the point's position and a side
    stops once the coordinate difference alone exceeds the best distance
    (exact; ``scipy.spatial.cKDTree.query`` is the reference).
    """
    m = px.shape[0]
    wide_x = px.max() - px.min() >= py.max() - py.min()
    key = px if wide_x else py
    order = _stable_argsort(key)
    ks = key[order]
    out = np.empty(x.shape[0], dtype=np.int64)
    for i in range(x.shape[0]):
        q = x[i] if wide_x else y[i]
        start = _searchsorted(ks, q, False)
        best, bi = np.inf, -1
        for direction in (-1, 1):
            j = start - 1 if direction < 0 else start
            while 0 <= j < m:
                gap = abs(ks[j] - q)
                if gap * gap > best:
                    break
                v = order[j]
                d2 = (px[v] - x[i]) ** 2 + (py[v] - y[i]) ** 2
                if d2 < best or (d2 == best and v < bi):
                    best, bi = d2, v
                j += direction
        out[i] = bi
    return out


@numba.njit(cache=True, error_model="numpy")
def _stable_argsort(v):  # pragma: no cover - jitted
    """``numpy.argsort(v, kind="stable")`` of finite `v`, fast when `v` is nearly ordered.

    Insertion sort (stable: an element moves only past strictly greater
    ones), which costs a step per inversion; past ``8 n`` steps, or for
    NaN, it gives way to numpy's merge sort. The stable order is unique, so
    either gives the same indices.
    """
    n = v.shape[0]
    order = np.arange(n)
    budget = 8 * n
    for i in range(n):
        vi = v[i]
        if vi != vi:
            return np.argsort(v, kind="mergesort")
        j = i
        while j > 0 and v[order[j - 1]] > vi:
            order[j] = order[j - 1]
            j -= 1
        order[j] = i
        budget -= i - j
        if budget < 0:
            return np.argsort(v, kind="mergesort")
    return order


@numba.njit(cache=True, error_model="numpy")
def _median9(v, i, n):  # pragma: no cover - jitted
    """Median of ``v[clip(i - 4 .. i + 4, 0, n - 1)]`` (edge-padded window of 9, :func:`_median9_of`)."""
    return _median9_of(v[max(i - 4, 0)], v[max(i - 3, 0)], v[max(i - 2, 0)], v[max(i - 1, 0)], v[i],
                       v[min(i + 1, n - 1)], v[min(i + 2, n - 1)], v[min(i + 3, n - 1)],
                       v[min(i + 4, n - 1)])


@numba.njit(cache=True, inline="always", error_model="numpy")
def _median9_of(p0, p1, p2, p3, p4, p5, p6, p7, p8):  # pragma: no cover - jitted
    """Median of nine values: Paeth's 19-exchange median network on locals (no array per call)."""
    p1, p2 = min(p1, p2), max(p1, p2)
    p4, p5 = min(p4, p5), max(p4, p5)
    p7, p8 = min(p7, p8), max(p7, p8)
    p0, p1 = min(p0, p1), max(p0, p1)
    p3, p4 = min(p3, p4), max(p3, p4)
    p6, p7 = min(p6, p7), max(p6, p7)
    p1, p2 = min(p1, p2), max(p1, p2)
    p4, p5 = min(p4, p5), max(p4, p5)
    p7, p8 = min(p7, p8), max(p7, p8)
    p3 = max(p0, p3)
    p5 = min(p5, p8)
    p4, p7 = min(p4, p7), max(p4, p7)
    p6 = max(p3, p6)
    p4 = max(p1, p4)
    p2 = min(p2, p5)
    p4 = min(p4, p7)
    p4, p2 = min(p4, p2), max(p4, p2)
    p4 = max(p6, p4)
    return min(p4, p2)


@numba.njit(cache=True, error_model="numpy")
def _end_tangent(x, y, lo, hi, at_end):  # pragma: no cover - jitted
    """End point and outward unit tangent of the run ``lo..hi-1`` (twin: ``_link._end_state``)."""
    k = min(hi - lo, 6)
    if at_end:
        a, b = hi - k, hi - 1
    else:
        a, b = lo + k - 1, lo
    dx, dy = x[b] - x[a], y[b] - y[a]
    nrm = _hypot(dx, dy)
    if nrm > 0:
        dx, dy = dx / nrm, dy / nrm
    return x[b], y[b], dx, dy


@numba.njit(cache=True, error_model="numpy")
def _order_along(x, y, nx, ny, px, py, band_px, sin_max, link_px, cos_max, min_points
                 ):  # pragma: no cover - jitted
    """Points near a predicted curve, ordered along it and cut into runs.

    Compiled twin of ``tracking._link._order_along_numpy`` (the reference;
    see it and :func:`tracking._link.link_along` for the rules).

    Parameters
    ----------
    x, y, nx, ny : float64 arrays of shape (n,)
        Ridge points and unit normals, px.
    px, py : float64 arrays of shape (m,)
        The predicted curve (ordered vertices), px, m >= 2.
    band_px, sin_max, link_px, cos_max : float
        Largest offset from the curve, px; bound on ``|normal . tangent|``;
        largest step inside a run, px; cosine of the largest turn of a join.
    min_points : int

    Returns
    -------
    status : int
        0 ordered; 1 fewer than `min_points` points; 2 more than 1.6 points
        per pixel of arc (two lines); 3 no run of 3 points.
    idx : int64 array (k,)
        Point indices, ordered, the runs of >= 3 points concatenated.
    joins : float64 array (r - 1, 6)
        Per join of consecutive runs: gap length (px), 1.0 if it turns by
        at most the largest turn from both end tangents (else 0.0), and the
        two end points (x, y of the earlier run's end, of the later run's start).
    """
    n = x.shape[0]
    empty_i, empty_j = np.empty(0, dtype=np.int64), np.empty((0, 6))
    arc = _arc_along(px, py)
    proj = np.empty((4, n))
    _project_on_polyline(px, py, arc, x, y, _nearest_vertices(px, py, x, y), proj)
    cand = np.empty(n, dtype=np.int64)
    nc = 0
    for i in range(n):
        if abs(proj[1, i]) <= band_px and abs(nx[i] * proj[2, i] + ny[i] * proj[3, i]) <= sin_max:
            cand[nc] = i
            nc += 1
    cand = cand[:nc]
    cand = cand[_stable_argsort(proj[0, cand])]
    if nc >= 9:
        d = proj[1, cand]
        keep = np.empty(nc, dtype=np.bool_)
        for i in (0, 1, 2, 3, nc - 4, nc - 3, nc - 2, nc - 1):  # the ends' windows are padded
            keep[i] = abs(d[i] - _median9(d, i, nc)) <= 1.5
        # inside, the window of point j + 4 is element j of nine shifted views: a loop that vectorises
        w0, w1, w2, w3, w4 = d[0:nc - 8], d[1:nc - 7], d[2:nc - 6], d[3:nc - 5], d[4:nc - 4]
        w5, w6, w7, w8, inner = d[5:nc - 3], d[6:nc - 2], d[7:nc - 1], d[8:nc], keep[4:nc - 4]
        for j in range(nc - 8):
            med = _median9_of(w0[j], w1[j], w2[j], w3[j], w4[j], w5[j], w6[j], w7[j], w8[j])
            inner[j] = abs(w4[j] - med) <= 1.5
        cand = cand[keep]
        nc = cand.shape[0]
    if nc < min_points:
        return 1, empty_i, empty_j
    if nc > 1.6 * (proj[0, cand[nc - 1]] - proj[0, cand[0]]) + 4:
        return 2, empty_i, empty_j
    cx, cy = x[cand], y[cand]
    cut = np.empty(nc + 1, dtype=np.bool_)  # whether a run ends before point i
    for i in range(1, nc):  # all steps first: a loop that vectorises
        cut[i] = _hypot(cx[i] - cx[i - 1], cy[i] - cy[i - 1]) > link_px
    cut[nc] = True
    starts = np.empty(nc + 1, dtype=np.int64)
    nr = 0
    lo = 0
    for i in range(1, nc + 1):
        if cut[i]:
            if i - lo >= 3:
                starts[nr] = lo
                starts[nr + 1] = i  # run nr is lo..i-1; kept as (start, stop) pairs
                nr += 2
            lo = i
    if nr == 0:
        return 3, empty_i, empty_j
    runs = starts[:nr].reshape((nr // 2, 2))
    total = 0
    for r in range(runs.shape[0]):
        total += runs[r, 1] - runs[r, 0]
    idx = np.empty(total, dtype=np.int64)
    joins = np.empty((runs.shape[0] - 1, 6))
    k = 0
    for r in range(runs.shape[0]):
        for i in range(runs[r, 0], runs[r, 1]):
            idx[k] = cand[i]
            k += 1
        if r > 0:
            ax, ay, tax, tay = _end_tangent(cx, cy, runs[r - 1, 0], runs[r - 1, 1], True)
            bx, by, tbx, tby = _end_tangent(cx, cy, runs[r, 0], runs[r, 1], False)
            vx, vy = bx - ax, by - ay
            gap = _hypot(vx, vy)
            turn_ok = not (gap > 0 and (vx * tax + vy * tay < cos_max * gap
                                        or -(vx * tbx + vy * tby) < cos_max * gap))
            joins[r - 1, 0] = gap
            joins[r - 1, 1] = 1.0 if turn_ok else 0.0
            joins[r - 1, 2], joins[r - 1, 3], joins[r - 1, 4], joins[r - 1, 5] = ax, ay, bx, by
    return 0, idx, joins


# -- the next frame's curve from the last two (twin: tracking._link._predict_numpy) ---------

@numba.njit(cache=True, error_model="numpy")
def _offsets_on(px, py, x, y):  # pragma: no cover - jitted
    """Arc parameter and signed offset of points on a polyline, and whether inside its ends.

    :func:`_project_on_polyline` after :func:`_nearest_vertices`; a point
    whose projection is an end vertex of the polyline is not inside.
    """
    m = px.shape[0]
    arc = _arc_along(px, py)
    proj = np.empty((4, x.shape[0]))
    _project_on_polyline(px, py, arc, x, y, _nearest_vertices(px, py, x, y), proj)
    inside = (proj[0] > 0.0) & (proj[0] < arc[m - 1])
    return proj[0], proj[1], inside, arc


@numba.njit(cache=True, error_model="numpy")
def _predict_along(ox, oy, cx, cy, qx, qy, extend_px):  # pragma: no cover - jitted
    """Prediction error of the current curve and the next frame's curve (constant velocity).

    Compiled twin of ``tracking._link._predict_numpy`` (the reference).

    Parameters
    ----------
    ox, oy : float64 arrays (k,)
        The previous frame's stations, px (k >= 2).
    cx, cy : float64 arrays (m,)
        The current frame's stations, px (m >= 2).
    qx, qy : float64 arrays (p,)
        The curve predicted for the current frame, px (p >= 2).
    extend_px : float
        Length added at both ends of the next frame's curve, px (``e``
        vertices ``extend_px / e <= 4`` px apart).

    Returns
    -------
    err : float
        Largest distance of a current station from the predicted curve, px,
        over the stations that project inside its ends (0 if none).
    nx, ny : float64 arrays (m + 2 e,)
        The next frame's curve: every current station moved along the
        curve's normal by its displacement since the previous frame (the
        previous curve's offset from the current one, interpolated in arc
        length from the previous stations that project inside its ends;
        unmoved if none do), and `e` vertices up to `extend_px` beyond each
        end along the end segment.
    """
    _, d, inside, _ = _offsets_on(qx, qy, cx, cy)
    err = 0.0
    for i in range(cx.shape[0]):
        if inside[i]:
            err = max(err, abs(d[i]))
    u, d, inside, arc = _offsets_on(cx, cy, ox, oy)
    sel = np.flatnonzero(inside)
    m = cx.shape[0]
    e = int(math.ceil(extend_px / 4.0))
    nx, ny = np.empty(m + 2 * e), np.empty(m + 2 * e)
    nx[e:m + e], ny[e:m + e] = cx, cy
    if sel.size:
        order = _stable_argsort(u[sel])
        us, ds = u[sel][order], d[sel][order]
        lo = 0
        for j in range(m):
            a, b = max(j - 1, 0), min(j + 1, m - 1)
            tx, ty = cx[b] - cx[a], cy[b] - cy[a]
            tn = _hypot(tx, ty)
            if tn == 0:
                continue
            # the previous curve lies at +shift along the normal (arc increases: walked)
            shift, lo = _interp_from(arc[j], us, ds, lo)
            nx[j + e] = cx[j] + shift * ty / tn  # normal (-ty, tx) / tn, moved by -shift
            ny[j + e] = cy[j] - shift * tx / tn
    for end, inner, step in ((e, e + 1, -1), (m + e - 1, m + e - 2, 1)):
        tx, ty = nx[end] - nx[inner], ny[end] - ny[inner]
        tn = max(_hypot(tx, ty), 1e-12)
        for i in range(1, e + 1):
            nx[end + step * i] = nx[end] + extend_px * i / e * tx / tn
            ny[end + step * i] = ny[end] + extend_px * i / e * ty / tn
    return err, nx, ny
