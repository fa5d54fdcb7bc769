"""Compiled (numba) gap kernel of the gap stage (:mod:`tracking._gapstage`).

Private. :func:`_gaps` computes, for many (blade, frame) requests at once,
what :func:`tracking._vanes.blade_gap` computes for one -- its NumPy twin and
the tested reference: the not-a-knot cubic spline of the frame's stations
(SciPy's arithmetic in SciPy's order, including LAPACK ``dgtsv``'s
elimination, so the coefficients agree bit for bit), the rail crossings or the
station nearest the blade refined on the 0.05 px grid of ``numpy.arange``,
and the signed distance to the blade outline
(:func:`tracking._kernels._polygon_signed_distance`, inlined point by point:
:func:`tracking._kernels._polygon_distance_at`). The rail crossings are
the one place where the arithmetic differs: SciPy takes each piece's roots
from the eigenvalues of its companion matrix (LAPACK ``dgeev``), this kernel
brackets them between the piece's turning points and bisects; both then take
SciPy's one Newton step, so simple crossings agree to rounding (a crossing
where the centreline only touches the rail row, a double root, may be kept
by one and not the other).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ._kernels import _polygon_distance_at, _polygon_orientation

__all__: list[str] = []

#: spacing of the refinement grid of the nearest filament point, px (as in
#: :func:`tracking._vanes._blade_gap_splines`)
FINE_PX = 0.05
#: request status written by :func:`_gaps`
GAP_OK, GAP_NAN, GAP_FALLBACK = 0, 1, 2


@numba.njit(cache=True)
def _dgtsv(dl, d, du, b):  # pragma: no cover - jitted
    """Solve a tridiagonal system in place like LAPACK ``dgtsv``.

    The same elimination with partial pivoting, operation for operation,
    for each right-hand side (column of `b`). `dl`, `du` (n-1,), `d` (n,),
    `b` (n, k) are overwritten; the solution is left in `b`. Returns False
    where ``dgtsv`` reports a singular matrix.
    """
    n, k = b.shape
    for i in range(n - 1):
        if abs(d[i]) >= abs(dl[i]):
            if d[i] == 0.0:
                return False
            fact = dl[i] / d[i]
            d[i + 1] = d[i + 1] - fact * du[i]
            for j in range(k):
                b[i + 1, j] = b[i + 1, j] - fact * b[i, j]
            dl[i] = 0.0
        else:
            fact = d[i] / dl[i]
            d[i] = dl[i]
            temp = d[i + 1]
            d[i + 1] = du[i] - fact * temp
            if i < n - 2:
                dl[i] = du[i + 1]
                du[i + 1] = -fact * dl[i]
            du[i] = temp
            for j in range(k):
                temp = b[i, j]
                b[i, j] = b[i + 1, j]
                b[i + 1, j] = temp - fact * b[i + 1, j]
    if d[n - 1] == 0.0:
        return False
    for j in range(k):
        b[n - 1, j] = b[n - 1, j] / d[n - 1]
        if n > 1:
            b[n - 2, j] = (b[n - 2, j] - du[n - 2] * b[n - 1, j]) / d[n - 2]
    for i in range(n - 3, -1, -1):
        for j in range(k):
            b[i, j] = (b[i, j] - du[i] * b[i + 1, j] - dl[i] * b[i + 2, j]) / d[i]
    return True


@numba.njit(cache=True)
def _spline(s, v, c):  # pragma: no cover - jitted
    """Not-a-knot cubic splines of the columns of ``v(s)``, as :func:`tracking._vanes._cubic_spline`.

    `s` (n,) strictly increasing, ``n >= 4``; `v` (n, k). `c` (k, 4, n-1)
    receives each column's power-basis coefficients per piece, highest
    first (``PPoly.c``). One elimination serves all columns, as in
    ``dgtsv``. Returns False when the tridiagonal solve fails (the caller
    falls back to SciPy).
    """
    n, k = v.shape
    dx = np.empty(n - 1)
    slope = np.empty((n - 1, k))
    for i in range(n - 1):
        dx[i] = s[i + 1] - s[i]
        for j in range(k):
            slope[i, j] = (v[i + 1, j] - v[i, j]) / dx[i]
    dl, d, du, b = np.empty(n - 1), np.empty(n), np.empty(n - 1), np.empty((n, k))
    for i in range(1, n - 1):
        d[i] = 2 * (dx[i - 1] + dx[i])
        du[i] = dx[i - 1]
        for j in range(k):
            b[i, j] = 3 * (dx[i] * slope[i - 1, j] + dx[i - 1] * slope[i, j])
    for i in range(n - 2):
        dl[i] = dx[i + 1]
    d[0] = dx[1]
    e0 = s[2] - s[0]
    du[0] = e0
    d[n - 1] = dx[n - 3]
    e1 = s[n - 1] - s[n - 3]
    dl[n - 2] = e1
    for j in range(k):
        b[0, j] = ((dx[0] + 2 * e0) * dx[1] * slope[0, j] + dx[0] * dx[0] * slope[1, j]) / e0
        b[n - 1, j] = ((dx[n - 2] * dx[n - 2] * slope[n - 3, j]
                        + (2 * e1 + dx[n - 2]) * dx[n - 3] * slope[n - 2, j]) / e1)
    if not _dgtsv(dl, d, du, b):
        return False
    for j in range(k):
        for i in range(n - 1):
            t = (b[i, j] + b[i + 1, j] - 2 * slope[i, j]) / dx[i]
            c[j, 0, i] = t / dx[i]
            c[j, 1, i] = (slope[i, j] - b[i, j]) / dx[i] - t
            c[j, 2, i] = b[i, j]
            c[j, 3, i] = v[i, j]
    return True


@numba.njit(cache=True)
def _piece(s, u):  # pragma: no cover - jitted
    """Piece of the breakpoints `s` that ``PPoly`` evaluates `u` with (extrapolating)."""
    n = s.shape[0]
    if u >= s[n - 1]:
        return n - 2
    if u < s[0]:
        return 0
    return min(np.searchsorted(s, u, "right") - 1, n - 2)


@numba.njit(cache=True)
def _piece_from(s, i, u):  # pragma: no cover - jitted
    """:func:`_piece` of ``u >= s[i]``, by a walk up from piece `i` (few steps on a short grid)."""
    n = s.shape[0]
    while i + 1 <= n - 2 and s[i + 1] <= u:
        i += 1
    return i


@numba.njit(cache=True)
def _value(c, i, u):  # pragma: no cover - jitted
    """Piece `i` of `c` at local abscissa `u`, in SciPy's ``evaluate_poly1`` order."""
    z = u * u
    return c[3, i] + c[2, i] * u + c[1, i] * z + c[0, i] * (z * u)


@numba.njit(cache=True)
def _slope(c, i, u):  # pragma: no cover - jitted
    """First derivative of piece `i` at local abscissa `u` (``evaluate_poly1``, dx = 1)."""
    return c[2, i] + c[1, i] * u * 2.0 + c[0, i] * (u * u) * 3.0


@numba.njit(cache=True)
def _bisect(c, i, a, b, fa):  # pragma: no cover - jitted
    """Root of piece `i` in ``[a, b]`` (local abscissae) where its sign changes, to rounding."""
    for _ in range(200):
        m = 0.5 * (a + b)
        if m <= a or m >= b:
            break
        fm = _value(c, i, m)
        if fm == 0.0:
            return m
        if (fm < 0.0) == (fa < 0.0):
            a, fa = m, fm
        else:
            b = m
    return a if abs(fa) <= abs(_value(c, i, b)) else b


@numba.njit(cache=True)
def _piece_roots(c, i, h, out):  # pragma: no cover - jitted
    """Real roots of the cubic piece `i` on ``[0, h]`` (local abscissae), ascending, into `out`.

    A piece whose constant term exceeds the bound of the others on ``[0, h]``
    has none. Otherwise it is split at its turning points; each part whose
    ends differ in sign (or end at zero) holds one root, found by bisection;
    a turning point whose value is zero to rounding is a (double) root.
    Returns the count.
    """
    a3, a2, a1, a0 = c[0, i], c[1, i], c[2, i], c[3, i]
    scale = abs(a1) * h + abs(a2) * h * h + abs(a3) * h * h * h
    if abs(a0) > (1.0 + 1e-6) * scale:
        return 0
    cut1, cut2 = h, h  # the turning points inside (0, h), ascending
    disc = a2 * a2 - 3.0 * a3 * a1  # turning points: 3 a3 u^2 + 2 a2 u + a1 = 0
    if disc >= 0.0:
        q = -(a2 + math.copysign(math.sqrt(disc), a2))
        u1 = q / (3.0 * a3)
        u2 = a1 / q if q != 0.0 else u1
        for u in (min(u1, u2), max(u1, u2)):
            if 0.0 < u < h:
                if cut1 == h:
                    cut1 = u
                else:
                    cut2 = u
    m = 0
    last = np.nan
    lo, flo = 0.0, a0
    for hi in (cut1, cut2, h):
        if hi <= lo:
            continue
        fhi = _value(c, i, hi)
        r = np.nan
        if flo == 0.0:
            r = lo
        elif fhi != 0.0 and (flo < 0.0) != (fhi < 0.0):
            r = _bisect(c, i, lo, hi, flo)
        elif lo > 0.0 and abs(flo) <= 8e-16 * (abs(a0) + scale):  # touching zero
            r = lo
        if r == r and r != last:
            out[m] = r
            m += 1
            last = r
        lo, flo = hi, fhi
    if flo == 0.0 and lo != last:
        out[m] = lo
        m += 1
    return m


@numba.njit(cache=True)
def _local_roots(c, i, h, out):  # pragma: no cover - jitted
    """Candidate roots of piece `i` (local abscissae) as SciPy's ``croots_poly1`` orders them.

    Below third order SciPy's closed forms, bit for bit; a cubic by
    :func:`_piece_roots` (only roots in ``[0, h]`` can pass the caller's
    interval test). Returns the count, or -1 for a piece that is
    identically zero.
    """
    a0, a1, a2, a3 = c[0, i], c[1, i], c[2, i], c[3, i]
    if a0 != 0.0:
        return _piece_roots(c, i, h, out)
    if a1 != 0.0:  # a1 u^2 + a2 u + a3
        d = a2 * a2 - 4 * a1 * a3
        if d < 0:
            return 0
        d = math.sqrt(d)
        if d == 0:
            out[0] = -a2 / (2 * a1)
            out[1] = out[0]
        elif a2 < 0:
            out[0] = (2 * a3) / (-a2 + d)
            out[1] = (-a2 + d) / (2 * a1)
        else:
            out[0] = (-a2 - d) / (2 * a1)
            out[1] = (2 * a3) / (-a2 - d)
        return 2
    if a2 != 0.0:
        out[0] = -a3 / a2
        return 1
    return -1 if a3 == 0.0 else 0


@numba.njit(cache=True)
def _rail_roots(s, c, out):  # pragma: no cover - jitted
    """Zeros of the spline `c` on ``[s[0], s[-1]]``, as ``PPoly.solve(0, extrapolate=False)``.

    SciPy's rules: sign changes across breakpoints are roots, an identically
    zero piece contributes its start, each candidate root takes one Newton
    step, must lie in its closed piece and differ from the previous root.
    Returns the count written to `out` (length >= 4 (n - 1)).
    """
    n = s.shape[0]
    cand = np.empty(3)
    last = np.nan
    m = 0
    for i in range(n - 1):
        h = s[i + 1] - s[i]
        if i > 0:
            va = _value(c, i - 1, s[i] - s[i - 1])
            vb = _value(c, i, 0.0)
            if (va < 0 and vb > 0) or (va > 0 and vb < 0):
                if s[i] != last:
                    last = s[i]
                    out[m] = last
                    m += 1
        k = _local_roots(c, i, h, cand)
        if k == -1:
            out[m] = s[i]
            m += 1
            last = np.nan
            continue
        for j in range(k):
            w = cand[j]
            f, df = _value(c, i, w), _slope(c, i, w)
            if df != 0:
                step = f / df
                if abs(step) < abs(w):
                    w = w - step
            w += s[i]
            if not (s[i] <= w <= s[i + 1]):
                continue
            if w != last:
                last = w
                out[m] = w
                m += 1
    return m


@numba.njit(cache=True)
def _corners(outline, px, py, theta, poly):  # pragma: no cover - jitted
    """:meth:`tracking._vanes.Blade.corners` from the blade's local outline (4, 2), same arithmetic."""
    c, sn = math.cos(theta), math.sin(theta)
    for k in range(outline.shape[0]):
        x, y = outline[k, 0], outline[k, 1]
        poly[k, 0] = px + c * x - sn * y
        poly[k, 1] = py + sn * x + c * y


#: block length of the refinement grid in :func:`_fine_min`
_STRIDE = 8
#: slack of the lower bounds against rounding, px
_SLACK = 1e-6


@numba.njit(cache=True)
def _planes(poly, planes):  # pragma: no cover - jitted
    """Outward unit normals and offsets of the edges of a convex `poly` into `planes` (m, 3).

    ``n . q - offset`` is the signed distance of `q` to edge `k`'s line; its
    maximum over the edges is a lower bound of the signed distance to the
    outline (equal inside it), the orientation as in ``_polygon_signed_distance``.
    """
    m = poly.shape[0]
    c = ((poly[1, 0] - poly[0, 0]) * (poly[2, 1] - poly[1, 1])
         - (poly[1, 1] - poly[0, 1]) * (poly[2, 0] - poly[1, 0]))
    orient = 1.0 if c > 0 else -1.0
    for k in range(m):
        k2 = k + 1 if k + 1 < m else 0
        ex, ey = poly[k2, 0] - poly[k, 0], poly[k2, 1] - poly[k, 1]
        norm = math.hypot(ex, ey)
        nx, ny = orient * ey / norm, -orient * ex / norm
        planes[k, 0], planes[k, 1] = nx, ny
        planes[k, 2] = nx * poly[k, 0] + ny * poly[k, 1]


@numba.njit(cache=True)
def _lower(planes, qx, qy):  # pragma: no cover - jitted
    """Lower bound of the signed distance of ``(qx, qy)`` to the outline of `planes`, px."""
    out = -np.inf
    for k in range(planes.shape[0]):
        out = max(out, planes[k, 0] * qx + planes[k, 1] * qy - planes[k, 2])
    return out


@numba.njit(cache=True)
def _pick(poly, x, y, lb, m, j0, res):  # pragma: no cover - jitted
    """First smallest signed distance of points ``(x, y)[:m]`` with lower bounds `lb`.

    The same index, value and outline point as ``numpy.argmin`` over
    :func:`tracking._kernels._polygon_signed_distance` of all `m` points
    (finite, as the stations and the splines are). `res` holds ``(d, bx,
    by)`` of point `j0` on entry (any point; one of small bound leaves the
    fewest distances to take); the distance is then taken at the points
    whose bound does not exceed the best distance found so far (+
    `_SLACK`): a point whose bound exceeds it cannot be closer or as close
    (each bound is its point's distance or less, to rounding). Leaves the
    winner's ``(d, bx, by)`` in `res` and returns its index.
    """
    orient = _polygon_orientation(poly)
    best = j0
    for j in range(m):
        if lb[j] <= res[0] + _SLACK and j != j0:
            d, bx, by = _polygon_distance_at(poly, orient, x[j], y[j])
            if d < res[0] or (d == res[0] and j < best):
                best = j
                res[0], res[1], res[2] = d, bx, by
    return best


@numba.njit(cache=True)
def _paths(x, y, paths):  # pragma: no cover - jitted
    """L1 length of the polyline ``(x, y)`` over each block of `_STRIDE` points into `paths`.

    Block `b` runs from point ``b * _STRIDE`` to ``min((b + 1) * _STRIDE, n - 1)``.
    Returns the number of blocks.
    """
    n = x.shape[0]
    nb = (n + _STRIDE - 2) // _STRIDE
    for b in range(nb):
        total = 0.0
        for j in range(b * _STRIDE, min((b + 1) * _STRIDE, n - 1)):
            total += abs(x[j + 1] - x[j]) + abs(y[j + 1] - y[j])
        paths[b] = total
    return nb


@numba.njit(cache=True)
def _ends_bound(poly, planes, x, y, n, nb, lb, res):  # pragma: no cover - jitted
    """Lower bounds at the block ends, and the distance of the end with the smallest.

    Fills ``lb[j]`` (:func:`_lower`) for the ends ``j = min(b * _STRIDE, n - 1)``,
    ``b = 0 .. nb``, of the points ``(x, y)``; writes the exact ``(d, bx,
    by)`` of the end with the smallest bound into `res` (its ``d`` bounds
    the smallest distance from above) and returns that end.
    """
    top = 0
    for b in range(nb + 1):
        j = min(b * _STRIDE, n - 1)
        lb[j] = _lower(planes, x[j], y[j])
        if lb[j] < lb[top]:
            top = j
    res[0], res[1], res[2] = _polygon_distance_at(poly, _polygon_orientation(poly), x[top], y[top])
    return top


@numba.njit(cache=True)
def _first_min(poly, planes, x, y, paths, res, lb):  # pragma: no cover - jitted
    """Index of the first smallest signed distance of the points ``(x, y)`` to `poly`.

    As ``numpy.argmin`` over :func:`tracking._kernels._polygon_signed_distance`
    of all points (see :func:`_pick`). With the blocks' path lengths `paths`
    (:func:`_paths`; empty: no blocks) the lower bound is first taken at the
    block ends only: it is 1-Lipschitz, so a block whose end bounds, less
    its path length, average above the exact distance of the best end (+
    `_SLACK`) holds no winner and its points get no bound. `lb` (>= n) is
    work space.
    """
    n = x.shape[0]
    nb = paths.shape[0]
    if nb == 0:
        for j in range(n):
            lb[j] = _lower(planes, x[j], y[j])
        res[0], res[1], res[2] = _polygon_distance_at(poly, _polygon_orientation(poly), x[0], y[0])
        return _pick(poly, x, y, lb, n, 0, res)
    top = _ends_bound(poly, planes, x, y, n, nb, lb, res)
    bound = res[0] + _SLACK
    for b in range(nb):
        p0, p1 = b * _STRIDE, min((b + 1) * _STRIDE, n - 1)
        if 0.5 * (lb[p0] + lb[p1] - paths[b]) > bound:
            lb[p0 + 1:p1] = np.inf
            continue
        for j in range(p0 + 1, p1):
            lb[j] = _lower(planes, x[j], y[j])
    return _pick(poly, x, y, lb, n, top, res)


@numba.njit(cache=True)
def _grid(start, delta, j):  # pragma: no cover - jitted
    """Point `j` of ``numpy.arange(start, stop, FINE_PX)`` (its fill: ``start + j * delta``)."""
    if j == 0:
        return start
    return start + FINE_PX if j == 1 else start + j * delta


@numba.njit(cache=True)
def _speed(c, i, h):  # pragma: no cover - jitted
    """Bound of ``|x'| + |y'|`` of the pieces `i` of the splines ``c[0], c[1]`` on ``[0, h]``."""
    out = 0.0
    for q in range(2):
        out += abs(c[q, 2, i]) + 2.0 * abs(c[q, 1, i]) * h + 3.0 * abs(c[q, 0, i]) * h * h
    return out


@numba.njit(cache=True)
def _fine_min(s, cxy, k, poly, planes, res, lb, fx, fy):  # pragma: no cover - jitted
    """Nearest point on the grid ``numpy.arange(s[k-1], s[k+1] + 1e-9, 0.05)`` of the spline.

    As :func:`_first_min` over all grid points. The spline is evaluated
    every `_STRIDE` points first; the lower bound is 1-Lipschitz, so a
    block between two of those whose bounds, less the spline's L1 speed
    times the block length, exceed the smallest bound (+ `_SLACK`) holds
    no winner and is not evaluated. Writes ``(d, bx, by)`` into `res`.
    """
    n = s.shape[0]
    i0, i1 = max(k - 1, 0), min(k + 1, n - 1)
    start, stop = s[i0], s[i1] + 1e-9
    m = max(int(math.ceil((stop - start) / FINE_PX)), 0)
    delta = (start + FINE_PX) - start
    speed = 0.0
    for i in range(i0, min(i1 + 1, n - 1)):
        speed = max(speed, _speed(cxy, i, s[i + 1] - s[i] + 1e-9))
    nb = (m - 1) // _STRIDE + 1  # blocks j*S .. (j+1)*S (the last one shorter)
    for blk in range(nb + 1):
        j = min(blk * _STRIDE, m - 1)
        u = _grid(start, delta, j)
        i = _piece_from(s, i0, u)
        fx[j], fy[j] = _value(cxy[0], i, u - s[i]), _value(cxy[1], i, u - s[i])
    top = _ends_bound(poly, planes, fx, fy, m, nb, lb, res)
    bound = res[0] + _SLACK
    for blk in range(nb):
        p0, p1 = blk * _STRIDE, min((blk + 1) * _STRIDE, m - 1)
        span = speed * (_grid(start, delta, p1) - _grid(start, delta, p0))
        if 0.5 * (lb[p0] + lb[p1] - span) > bound:
            lb[p0 + 1:p1] = np.inf
            continue
        for j in range(p0 + 1, p1):
            u = _grid(start, delta, j)
            i = _piece_from(s, i0, u)
            fx[j], fy[j] = _value(cxy[0], i, u - s[i]), _value(cxy[1], i, u - s[i])
            lb[j] = _lower(planes, fx[j], fy[j])
    _pick(poly, fx, fy, lb, m, top, res)


@numba.njit(cache=True)
def _rail_points(s, x, y, cxy, rail, extend, fx, fy):  # pragma: no cover - jitted
    """Filament points of one frame where a gap to the rail is taken, into `fx`, `fy`.

    The spline's crossings of the rail row, else the ends within `extend`
    rows of it extended along their tangents; returns how many (0: none).
    """
    n = s.shape[0]
    roots = np.empty(4 * n)
    m = _rail_roots(s, cxy[2], roots)
    for j in range(m):
        i = _piece(s, roots[j])
        fx[j] = _value(cxy[0], i, roots[j] - s[i])
        fy[j] = _value(cxy[1], i, roots[j] - s[i])
    if m:
        return m
    for k, sign in ((0, -1.0), (n - 1, 1.0)):
        i = _piece(s, s[k])
        tx, ty = _slope(cxy[0], i, s[k] - s[i]), _slope(cxy[1], i, s[k] - s[i])
        dy = rail - y[k]
        if abs(dy) <= extend and ty * dy * sign > 0:
            fx[m], fy[m] = x[k] + tx / ty * dy, rail
            m += 1
    return m


#: frames fitted in one call of :func:`_frame_splines`, at most
_GROUP = 8


@numba.njit(cache=True)
def _next_frames(s, x, y, lo, hi, r, first):  # pragma: no cover - jitted
    """The frames of the requests from `r` on whose splines one call can fit: their count.

    Request `r`'s frame and, if its positions are finite, the frames after it
    (up to ``first.size``) with the same arc lengths ``s`` and finite
    positions (a frame that fails :func:`_frame_splines`' tests fails
    alone); their first stations into `first`. Requests ``lo, hi`` as in
    :func:`_gaps`.
    """
    a, n = lo[r], hi[r] - lo[r]
    first[0] = a
    g = 1
    if not _finite(x, y, a, n):
        return g
    for r2 in range(r + 1, lo.shape[0]):
        a2 = lo[r2]
        if a2 == first[g - 1]:
            continue  # another request of the same frame
        if g == first.shape[0] or hi[r2] - a2 != n:
            break
        for j in range(n):
            if s[a2 + j] != s[a + j]:
                return g
        if not _finite(x, y, a2, n):
            break
        first[g] = a2
        g += 1
    return g


@numba.njit(cache=True)
def _finite(x, y, a, n):  # pragma: no cover - jitted
    """Whether the positions ``x, y`` of stations ``a:a + n`` are all finite."""
    for j in range(a, a + n):
        if not (math.isfinite(x[j]) and math.isfinite(y[j])):
            return False
    return True


@numba.njit(cache=True)
def _frame_splines(s, x, y, first, n, rail):  # pragma: no cover - jitted
    """The splines of the frames with stations ``first[q]:first[q] + n``: ``(ok, c (k g, 4, n-1))``.

    The frames share the arc lengths ``s`` (:func:`_next_frames`), so one
    elimination of the spline system serves them all and their columns'
    substitutions interleave (20,000 frames of ~127 stations: 67 -> 34 ms
    in groups of eight against one frame a call; each column's arithmetic
    is its own: the same values). Frame `q`'s ``x(s), y(s)`` are ``c[k q],
    c[k q + 1]``, with a rail ``c[k q + 2]`` is ``y(s) - rail`` (its own
    spline, as :func:`tracking._vanes._gap_splines` fits it; ``k = 3``,
    else 2). ``ok`` is False when the stations are not finite and strictly
    increasing in `s` or the spline system is singular (SciPy's own code
    then decides).
    """
    k = 3 if rail == rail else 2
    g = first.shape[0]
    v = np.empty((n, k * g))
    c = np.empty((k * g, 4, n - 1))
    a = first[0]
    for j in range(n):
        if not math.isfinite(s[a + j]) or (j and not s[a + j] > s[a + j - 1]):
            return False, c
        for q in range(g):
            xq, yq = x[first[q] + j], y[first[q] + j]
            if not (math.isfinite(xq) and math.isfinite(yq)):
                return False, c
            v[j, k * q], v[j, k * q + 1] = xq, yq
            if k == 3:
                v[j, k * q + 2] = yq - rail
    return _spline(s[a:a + n], v, c), c


@numba.njit(cache=True, nogil=True)  # run on parts of the requests in threads
def _gaps(s, x, y, lo, hi, blade, theta, outlines, pivots, radius, rail, extend,
          out, status):  # pragma: no cover - jitted
    """Gap and blade point for every (blade, frame) request, as :func:`tracking._vanes.blade_gap`.

    Parameters
    ----------
    s, x, y : float64 arrays of shape (n,)
        Centreline stations of all frames, sorted by frame: arc length and
        position, px.
    lo, hi : int64 arrays of shape (r,)
        Stations ``lo:hi`` of each request's frame; requests of one frame are
        consecutive (the frame's splines are computed once, with those of
        the next frames on the same arc lengths: :func:`_next_frames`).
    blade : int64 array of shape (r,)
        Row of `outlines` / `pivots` of each request.
    theta : float64 array of shape (r,)
        Blade angle of each request, rad.
    outlines : float64 array of shape (b, 4, 2)
        Each blade's outline at angle 0 about its pivot, px (``_local_outline``).
    pivots : float64 array of shape (b, 2)
        Pivot of each blade, px.
    radius : float
        Filament radius, px.
    rail : float
        Rail row, px; NaN for none (gap at the nearest filament point).
    extend : float
        ``rail_extrapolate_px`` of :func:`tracking._vanes.blade_gap`.
    out : float64 array of shape (r, 3), output
        ``gap_px, x_px, y_px`` (NaN unless the status is `GAP_OK`).
    status : int8 array of shape (r,), output
        `GAP_OK`; `GAP_NAN` (fewer than 4 stations, no angle, no rail
        crossing: NaN as ``blade_gap`` gives); `GAP_FALLBACK` (stations not
        strictly increasing or not finite, or a singular spline system: the
        caller computes these with the NumPy code).
    """
    poly = np.empty((4, 2))
    res = np.empty(3)
    frame_lo, frame_hi, ok, m_rail = -1, -1, False, 0
    kc = 3 if rail == rail else 2  # spline columns per frame
    first, g, q = np.empty(_GROUP, np.int64), 0, 0  # the frames of the splines `c`
    c = np.empty((3, 4, 1))
    fx, fy = np.empty(16), np.empty(16)
    lb = np.empty(16)
    planes = np.empty((4, 3))
    paths, no_blocks = np.empty(16), np.empty(0)
    nb = 0
    for r in range(lo.shape[0]):
        out[r, 0] = out[r, 1] = out[r, 2] = np.nan
        a, b = lo[r], hi[r]
        if b - a < 4 or not math.isfinite(theta[r]):
            status[r] = GAP_NAN
            continue
        ss, xs, ys = s[a:b], x[a:b], y[a:b]
        if a != frame_lo or b != frame_hi:  # a new frame: its splines and rail points
            frame_lo, frame_hi = a, b
            while q < g and first[q] != a:
                q += 1
            if q == g:  # fitted with the next frames of the same arc lengths
                g, q = _next_frames(s, x, y, lo, hi, r, first), 0
                ok, c = _frame_splines(s, x, y, first[:g], b - a, rail)
            cxy = c[kc * q:kc * q + kc]
            # the refinement grid spans two station intervals
            need = max(4 * (b - a) + 2, int((ss[-1] - ss[0]) / FINE_PX) + 4)
            if fx.shape[0] < need:
                fx, fy = np.empty(need), np.empty(need)
                lb, paths = np.empty(need), np.empty(need)
            nb = _paths(xs, ys, paths)
            if ok and rail == rail:
                m_rail = _rail_points(ss, xs, ys, cxy, rail, extend, fx, fy)
        if not ok:
            status[r] = GAP_FALLBACK
            continue
        k = blade[r]
        _corners(outlines[k], pivots[k, 0], pivots[k, 1], theta[r], poly)
        _planes(poly, planes)
        if rail == rail:
            if m_rail == 0:
                status[r] = GAP_NAN
                continue
            _first_min(poly, planes, fx[:m_rail], fy[:m_rail], no_blocks, res, lb)
        else:
            k = _first_min(poly, planes, xs, ys, paths[:nb], res, lb)
            _fine_min(ss, cxy, k, poly, planes, res, lb, fx, fy)
        status[r] = GAP_OK
        out[r, 0], out[r, 1], out[r, 2] = res[0] - radius, res[1], res[2]


def _load_gaps() -> None:
    """Load :func:`_gaps` from numba's cache (or compile it) for the gap stage's argument types.

    A call without requests. The first call of a process otherwise pays it
    (~9 ms) inside pass 2, after the last chunk; the pipeline calls this
    when a chunk worker has no chunk left (its core is free until the last
    chunk is done).
    """
    f, i = np.zeros(0), np.zeros(0, np.int64)
    _gaps(f, f, f, i, i, i, f, np.zeros((0, 4, 2)), np.zeros((0, 2)), 0.0, math.nan, 0.0,
          np.zeros((0, 3)), np.zeros(0, np.int8))
