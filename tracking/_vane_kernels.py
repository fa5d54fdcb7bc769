"""Compiled (numba) kernels of the blade measurement (:mod:`tracking._vanes`).

Private. As in :mod:`tracking._kernels`: each kernel takes arrays and
scalars, writes into preallocated outputs, is compiled lazily and cached on
disk, and has a NumPy twin in :mod:`tracking._vanes` that stays the
reference (named in its docstring); the tests assert that the two agree.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ._kernels import _hypot, _polygon_signed_distance

__all__: list[str] = []

#: status codes of a measurement pass (see :func:`tracking._vanes._blade_pass_numpy`)
PASS_OK, PASS_NOT_VISIBLE, PASS_FLAT, PASS_LOST = 0, 1, 2, 3


@numba.njit(cache=True)
def _arc_maps(px, py, theta, rc, rs, w, h, mx, my, rows):  # pragma: no cover - jitted
    """Sample positions of the arcs at angle `theta`, for the arcs wholly inside the frame.

    Compiled twin of :func:`tracking._vanes._arc_maps_numpy` (the
    reference): ``x = float32(px + (cos theta rc - sin theta rs))``, ``y =
    float32(py + (sin theta rc + cos theta rs))`` in the twin's order; an arc
    is kept when all its samples lie in ``[1, w - 2] x [1, h - 2]`` (one
    whose first or last sample lies outside is passed over without the
    others).

    Parameters
    ----------
    px, py, theta : float
        Pivot (px) and axis angle (rad).
    rc, rs : float64 arrays of shape (n, m)
        ``r cos(u / r)`` and ``r sin(u / r)`` of the arcs, px.
    w, h : int
        Frame width and height, px.
    mx, my : float32 arrays of shape (n, m), output
        Rows ``0..k-1``: the kept arcs' sample positions in the frame, px.
    rows : int64 array of shape (n,), output
        ``rows[:k]``: indices of the kept arcs.

    Returns
    -------
    int
        k, the number of kept arcs.
    """
    ct, st = math.cos(theta), math.sin(theta)
    n, m = rc.shape
    one, w2, h2 = np.float32(1.0), np.float32(w - 2), np.float32(h - 2)
    k = 0
    for i in range(n):
        # an end sample outside: not wholly inside, whatever the others (most arcs out of view)
        ok = True
        for j in (0, m - 1):
            x = np.float32(px + (ct * rc[i, j] - st * rs[i, j]))
            y = np.float32(py + (st * rc[i, j] + ct * rs[i, j]))
            ok &= (x >= one) & (x <= w2) & (y >= one) & (y <= h2)
        if not ok:
            continue
        good = 0  # (counts rather than early exits: the loop vectorises)
        for j in range(m):
            x = np.float32(px + (ct * rc[i, j] - st * rs[i, j]))
            y = np.float32(py + (st * rc[i, j] + ct * rs[i, j]))
            mx[k, j] = x
            my[k, j] = y
            good += (x >= one) & (x <= w2) & (y >= one) & (y <= h2)
        if good < m:
            continue
        rows[k] = i
        k += 1
    return k


@numba.njit(cache=True, fastmath={"contract"})
def _bilinear(image, x, y):  # pragma: no cover - jitted
    """Bilinear sample of `image` at ``(x, y)``, float32.

    Compiled twin of :func:`tracking._vanes._bilinear_numpy` (the
    reference): with ``x0 = floor(x)``, ``fx = x - x0`` (exact) and the
    four pixels converted to float32, ``v0 = p00 + fx (p01 - p00)``, ``v1 =
    p10 + fx (p11 - p10)``, ``v0 + fy (v1 - v0)``, each product and sum as
    one fused multiply-add (``contract``): a rounding fewer than the twin's.
    That is OpenCV 5's float ``remap`` (unquantised fractions) of the frame
    converted to float32: on the passes captured from the throughput footage
    the samples equal its bit for bit.

    Parameters
    ----------
    image : 2-D array, shape (h, w)
        Frame, any real dtype (counts).
    x, y : float32
        Position, px, with ``0 <= x <= w - 2`` and ``0 <= y <= h - 2``
        (not checked: the pixel indices are unsigned, which spares numba's
        negative-index wraparound on each of the four reads).

    Returns
    -------
    float32
    """
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    ix, iy = np.uint64(x0), np.uint64(y0)
    one = np.uint64(1)
    p00, p01 = np.float32(image[iy, ix]), np.float32(image[iy, ix + one])
    p10, p11 = np.float32(image[iy + one, ix]), np.float32(image[iy + one, ix + one])
    v0 = p00 + fx * (p01 - p00)
    v1 = p10 + fx * (p11 - p10)
    return v0 + fy * (v1 - v0)


@numba.njit(cache=True)
def _arc_samples_t(image, px, py, theta, rc, rs, mx, my, rows):  # pragma: no cover - jitted
    """Bilinear samples of the arcs wholly inside the frame, a row per arc position.

    Compiled twin of :func:`tracking._vanes._arc_samples_numpy`, transposed:
    the positions and kept arcs of :func:`_arc_maps`, each sampled by
    :func:`_bilinear` straight from the frame (no float32 copy of it).

    Parameters
    ----------
    image : 2-D array, shape (h, w)
        Frame, any real dtype (counts).
    px, py, theta, rc, rs
        As :func:`_arc_maps`.
    mx, my : float32 arrays of shape (n, m), output
        Scratch: :func:`_arc_maps`' positions.
    rows : int64 array of shape (n,), output
        ``rows[:k]``: indices of the kept arcs.

    Returns
    -------
    prof : float32 array, shape (m, k)
        ``prof[j, q]``: the sample of kept arc q (arc ``rows[q]``) at its
        position j, counts (what :func:`_scan_pool` reads a row at a time).
    """
    h, w = image.shape
    k = _arc_maps(px, py, theta, rc, rs, w, h, mx, my, rows)
    m = rc.shape[1]
    prof = np.empty((m, k), np.float32)
    for j in range(m):  # row by row: the output written in order
        for q in range(k):
            prof[j, q] = _bilinear(image, mx[q, j], my[q, j])
    return prof


@numba.njit(cache=True)
def _avoid_test(r, ar, wr, reach, avoid_px, clean_pos, clean_neg):  # pragma: no cover - jitted
    """Which edge windows (``u > 0``, ``u < 0``) of the arcs of radii `r` pass near a point.

    Compiled twin of :func:`tracking._vanes._avoid_numpy` (the reference):
    a point at radius ``ar`` and angle ``wr`` from the axis spoils the arc
    of radius ``r`` when ``|ar - r| <= avoid_px`` and its arc length ``wr
    r`` lies in ``[-avoid_px, reach + avoid_px]`` (``u > 0`` window) or
    ``[-reach - avoid_px, avoid_px]``. `r` (k,) increasing, `ar`, `wr` (p,);
    `clean_pos`, `clean_neg` (k,) bool, output.
    """
    k = r.shape[0]
    clean_pos[:] = True
    clean_neg[:] = True
    if k == 0:
        return
    r_lo, r_hi = r[0], r[k - 1]
    for p in range(ar.shape[0]):
        if not (abs(wr[p]) * r_lo <= reach + avoid_px and ar[p] - r_hi <= avoid_px
                and r_lo - ar[p] <= avoid_px):
            continue  # near no window (the twin's prefilter)
        for q in range(k):
            if abs(ar[p] - r[q]) <= avoid_px:
                au = wr[p] * r[q]
                if au >= -avoid_px and au <= reach + avoid_px:
                    clean_pos[q] = False
                if au <= avoid_px and au >= -reach - avoid_px:
                    clean_neg[q] = False


@numba.njit(cache=True)
def _rows_median(prof, r0, r1, r2, r3):  # pragma: no cover - jitted
    """Median of the rows ``r0:r1`` and ``r2:r3`` of `prof` (float32 (m, k), C order), float32,
    as NumPy's (the blocks copied side by side, then :func:`_median`; one block, ``r2 ==
    r3``, is read in place: :func:`_median` does not write to its input)."""
    k = prof.shape[1]
    flat = prof.ravel()
    if r2 == r3:
        return np.float32(_median(flat[r0 * k:r1 * k]))
    n1 = (r1 - r0) * k
    buf = np.empty(n1 + (r3 - r2) * k, dtype=np.float32)
    buf[:n1] = flat[r0 * k:r1 * k]
    buf[n1:] = flat[r2 * k:r3 * k]
    return np.float32(_median(buf))


@numba.njit(cache=True)
def _coarse_maps(px, py, r, c, s, offsets, w, h, mx, my, ok, box):  # pragma: no cover - jitted
    """Sample positions of :func:`tracking._tracker._coarse_angle` and the box of those in view.

    Row ``k n + i`` holds offset ``offsets[k]`` (K,) beside the axis of
    candidate i (`c`, `s`: its cosine and sine, (n,)), column j radius
    ``r[j]`` (m,): ``x = px + r c - o s``, ``y = py + r s + o c`` in
    float64, in the NumPy expression's order (so the same bits). `ok` (K
    n, m) bool, output: the positions in ``[0, w - 1] x [0, h - 1]``;
    `box` (4,) int64, output: ``x0, y0`` the truncated lowest float32
    positions in view, ``x1, y1`` the highest plus one (at most ``w - 1,
    h - 1``); `mx`, `my` (K n, m) float32, output: the float32 positions
    less ``x0, y0`` (float32 arithmetic). Returns how many lie in view (0:
    `box`, `mx`, `my` not written).
    """
    n, m = c.shape[0], r.shape[0]
    seen = 0
    lx, ly, hx, hy = np.inf, np.inf, -np.inf, -np.inf
    for k in range(offsets.shape[0]):
        o = offsets[k]
        for i in range(n):
            row = k * n + i
            for j in range(m):
                x = px + r[j] * c[i] - o * s[i]
                y = py + r[j] * s[i] + o * c[i]
                inside = x >= 0 and x <= w - 1 and y >= 0 and y <= h - 1
                ok[row, j] = inside
                mx[row, j], my[row, j] = np.float32(x), np.float32(y)
                if inside:
                    seen += 1
                    lx, hx = min(lx, mx[row, j]), max(hx, mx[row, j])
                    ly, hy = min(ly, my[row, j]), max(hy, my[row, j])
    if seen == 0:
        return 0
    x0, y0 = int(lx), int(ly)
    box[0], box[1], box[2], box[3] = x0, y0, min(int(hx) + 1, w - 1), min(int(hy) + 1, h - 1)
    fx, fy = np.float32(x0), np.float32(y0)
    for row in range(mx.shape[0]):
        for j in range(m):
            mx[row, j] = mx[row, j] - fx
            my[row, j] = my[row, j] - fy
    return seen


@numba.njit(cache=True)
def _finite_row_medians(a, out):  # pragma: no cover - jitted
    """Per row of `a` (float (n, m)) the median of its finite values as NumPy's (NaN if none).

    Compiled twin of ``numpy.nanmedian(a, axis=1)`` (the reference) for
    arrays holding NaN but no infinities: :func:`_median` of each row's
    non-NaN values. `out` (n,) float64, output.
    """
    n, m = a.shape
    buf = np.empty(m, dtype=a.dtype)
    for i in range(n):
        k = 0
        for j in range(m):
            buf[k] = a[i, j]
            k += a[i, j] == a[i, j]
        out[i] = _median(buf[:k]) if k else np.nan


@numba.njit(cache=True)
def _median(a):  # pragma: no cover - jitted
    """``numpy.median`` of a 1-d contiguous float32 or float64 array (n >= 1), as float64.

    The middle order statistics, and for even n the mean of the middle pair
    in the array's dtype, as NumPy computes it. A long array is spread over
    up to 1024 buckets (about one per four values) by a monotone map of its
    values first, so that only the middle ranks' bucket is searched (without
    the data-dependent branches of a quickselect over all of it, which
    mispredict on every new frame: :func:`_bucket_select`); the extremes
    come from :func:`_extremes`. NaN gives NaN.
    """
    n = a.shape[0]
    k1, k2 = (n - 1) // 2, n // 2  # the middle ranks (equal for odd n)
    flo, fhi, nan = _extremes(a)
    if nan:
        return np.nan
    if n <= 64 or not math.isfinite(fhi - flo) or flo == fhi:
        x1, x2 = _middle_pair(a.copy(), k1, k2)
    else:
        x1, x2 = _bucket_select(a, flo, fhi, k1, k2)
    if k1 == k2:
        return np.float64(x1)
    return np.float64(x1 + x2) / 2.0  # the sum in the array's dtype, halved exactly


@numba.njit(cache=True)
def _bucket_select(a, flo, fhi, k1, k2):  # pragma: no cover - jitted
    """The `k1`-th and `k2`-th smallest values of `a` (n > 64 finite values in ``[flo, fhi]``,
    ``flo < fhi``; ``k2`` is ``k1`` or ``k1 + 1``).

    The values are spread over ``nb = min(1024, n // 4)`` buckets by ``int((a
    - flo) (nb - 1) / (fhi - flo))`` (monotone), counted in four interleaved
    histograms (fewer store-to-load stalls), which are then added; the
    buckets of the two ranks are found on the running count, and their
    values (a few dozen) gathered and selected by :func:`_middle_pair`. The
    bucket of each value, the sum of the histograms and the gathering are
    branch-free loops.
    """
    n = a.shape[0]
    nb = min(1024, n // 4)
    scale = (nb - 1) / (fhi - flo)
    bucket = np.empty(n, dtype=np.int32)
    for i in range(n):
        bucket[i] = int((np.float64(a[i]) - flo) * scale)
    counts = np.zeros(4 * nb, dtype=np.int32)
    for i in range(n):
        counts[(i & 3) * nb + bucket[i]] += 1
    for b in range(nb):
        counts[b] += counts[nb + b] + counts[2 * nb + b] + counts[3 * nb + b]
    below, b1, b2, base = 0, -1, -1, 0
    for b in range(nb):
        c = counts[b]
        if b1 < 0 and below + c > k1:
            b1, base = b, below
        if below + c > k2:
            b2 = b
            break
        below += c
    cand = np.empty_like(a)
    m = 0
    for i in range(n):
        cand[m] = a[i]
        m += (bucket[i] >= b1) & (bucket[i] <= b2)
    return _middle_pair(cand[:m], k1 - base, k2 - base)


@numba.njit(cache=True)
def _extremes(a):  # pragma: no cover - jitted
    """Smallest and largest value (as float64) and the NaN count of a contiguous float array.

    The extremes are taken over the values' sortable integer keys (the bits,
    the magnitude bits flipped for negative values: the order of the
    floats), a reduction that vectorises, where a float minimum does not
    (NaN); with NaN present (the count) they are meaningless. Float32 or
    float64.
    """
    if a.itemsize == 4:
        return _key_extremes(a, a.view(np.int32), np.int32(31), np.int32(0x7FFFFFFF))
    return _key_extremes(a, a.view(np.int64), np.int64(63), np.int64(0x7FFFFFFFFFFFFFFF))


@numba.njit(cache=True)
def _key_extremes(a, bits, shift, low):  # pragma: no cover - jitted
    """:func:`_extremes` of `a` from `bits`, `a` viewed as signed integers of its width
    (``shift`` = width - 1, ``low`` = all bits but the sign bit)."""
    nan = 0
    for i in range(a.shape[0]):
        nan += a[i] != a[i]
    klo, khi = low, ~low  # the largest key and the smallest
    for i in range(bits.shape[0]):
        key = bits[i] ^ ((bits[i] >> shift) & low)
        klo, khi = min(klo, key), max(khi, key)
    ends = np.empty(2, dtype=bits.dtype)
    ends[0], ends[1] = klo ^ ((klo >> shift) & low), khi ^ ((khi >> shift) & low)
    v = ends.view(a.dtype)
    return np.float64(v[0]), np.float64(v[1]), nan


@numba.njit(cache=True)
def _middle_pair(w, k1, k2):  # pragma: no cover - jitted
    """The `k1`-th and `k2`-th smallest values of `w` (``k2`` is ``k1`` or ``k1 + 1``).

    Hoare's selection in place (median-of-three pivots); afterwards every
    value right of ``k1`` is at least ``w[k1]``, so the next rank is their
    minimum.
    """
    lo, hi = 0, w.shape[0] - 1
    while hi > lo:
        x, y, z = w[lo], w[(lo + hi) // 2], w[hi]
        pivot = max(min(x, y), min(max(x, y), z))
        i, j = lo, hi
        while i <= j:
            while w[i] < pivot:
                i += 1
            while w[j] > pivot:
                j -= 1
            if i <= j:
                w[i], w[j] = w[j], w[i]
                i += 1
                j -= 1
        if k1 <= j:
            hi = j
        elif k1 >= i:
            lo = i
        else:
            break
    x1 = w[k1]
    if k2 == k1:
        return x1, x1
    x2 = w[k2]
    for i in range(k2, w.shape[0]):
        x2 = min(x2, w[i])
    return x1, x2


@numba.njit(cache=True)
def _edge_scan(prof, u, r, ar, wr, half_width, search_px, reach, avoid_px, up, un, clean_pos,
               clean_neg):  # pragma: no cover - jitted
    """Contrast, clean edge windows, edge crossings and half width of one pass.

    Compiled twin of :func:`tracking._vanes._edge_scan_numpy` (the
    reference; parameters and returns there) on the transposed samples:
    `prof` (m, k), row j the samples of all arcs at ``u[j]`` (`u`
    increasing). :func:`_avoid_test`, the two medians (selections of the
    same values: the centre positions are a block of rows, the outer ones
    two; their float32 difference), the edge centroids by
    :func:`_edge_centroids_t` and the median half width.
    """
    _avoid_test(r, ar, wr, reach, avoid_px, clean_pos, clean_neg)
    m = u.shape[0]
    centre, outer = 0.5 * half_width, half_width + 0.5 * search_px + 2.0
    c0, c1, o1, o2 = m, 0, 0, m  # rows |u| <= centre: c0:c1; |u| >= outer: 0:o1 and o2:m
    for j in range(m):
        if abs(u[j]) <= centre:
            c0, c1 = min(c0, j), j + 1
        o1 += u[j] <= -outer
        o2 -= u[j] >= outer
    contrast = np.float64(_rows_median(prof, c0, max(c0, c1), 0, 0)
                          - _rows_median(prof, 0, o1, o2, m))
    if contrast == 0:
        return contrast, half_width
    _edge_centroids_t(prof, u, -math.copysign(1.0, contrast), 2.0, up, un)
    k = r.shape[0]
    both = np.empty(k)
    nb = 0
    for q in range(k):
        if (math.isfinite(up[q]) and math.isfinite(un[q]) and up[q] - un[q] > half_width
                and clean_pos[q] and clean_neg[q]):
            both[nb] = r[q] * math.sin(0.5 * (up[q] - un[q]) / r[q])
            nb += 1
    if nb < 8:
        return contrast, half_width
    return contrast, _median(both[:nb])


@numba.njit(cache=True)
def _edge_centroids_t(prof, u, sign, half_px, up, un):  # pragma: no cover - jitted
    """Both long-edge crossings of a blade on each arc, from the transposed profiles.

    Compiled twin of :func:`tracking._vanes._edge_centroids_numpy` (the
    reference) for ``prof.T``: `prof` (m, n) float32, column i the
    intensity of arc i at the arc positions `u` (m,) (increasing, px; m >=
    3), counts. Per arc the gradient along `u` (``numpy.gradient``'s
    second-order formula, rounded to float32 like it), times `sign` (-1 for
    a blade brighter than the background); on the ``u > 0`` side the
    centroid of the gradient, on the ``u < 0`` side of its negative, over
    ``+-half_px`` about the maximum (its first occurrence), the window's
    floor subtracted; NaN when the window carries no gradient. Sums are
    accumulated in float64 (the twin sums float32), so the centroids agree
    to ~1e-6 px. Each step runs over all arcs at once (a row of `prof`): the
    gradient (a float32 multiplication by ``sign / (2 du)`` when ``2 du`` is
    a power of two, where it equals the division and the sign), the running
    maximum (in float32, where the signed values are exact) and its first
    index (they vectorise); then per arc its window, floor and sums. `up`,
    `un` (n,) float64, output.
    """
    m, n = prof.shape
    du = u[1] - u[0]
    uniform = True
    for j in range(1, m - 1):
        if u[j + 1] - u[j] != du:
            uniform = False
    nwin = int(math.ceil(half_px / du))
    # u increases: the u > 0 side is the rows [jp, m), the u < 0 side [0, jn)
    jp, jn = m, 0
    for j in range(m):
        jn += u[j] < 0
        jp -= u[j] > 0
    g = np.empty((m, n), dtype=np.float32)
    d0, d1 = u[1] - u[0], u[m - 1] - u[m - 2]
    for i in range(n):
        g[0, i] = np.float32((prof[1, i] - prof[0, i]) / d0) * sign
        g[m - 1, i] = np.float32((prof[m - 1, i] - prof[m - 2, i]) / d1) * sign
    two = 2.0 * du
    mant, expo = math.frexp(two)
    exact = uniform and mant == 0.5 and abs(expo) < 100
    # float32(d / two) sign = d float32(sign / two) when two is a power of two (well inside
    # float32's range): both scale the float32 difference d exactly (or round the exact
    # value once), so the product stays in float32 (and vectorises)
    inv = np.float32(sign / two)
    for j in range(1, m - 1):
        a, b, out = prof[j + 1], prof[j - 1], g[j]
        if exact:
            for i in range(n):
                out[i] = (a[i] - b[i]) * inv
        elif uniform:
            for i in range(n):
                out[i] = np.float32((a[i] - b[i]) / two) * sign
        else:
            h1, h2 = u[j] - u[j - 1], u[j + 1] - u[j]
            wa, wb, wc = -h2 / (h1 * (h1 + h2)), (h2 - h1) / (h1 * h2), h1 / (h2 * (h1 + h2))
            c = prof[j]
            for i in range(n):
                out[i] = np.float32(wa * b[i] + wb * c[i] + wc * a[i]) * sign
    nw = 2 * nwin + 1
    best, at = np.empty(n, dtype=np.float32), np.empty(n, dtype=np.int64)
    wv, wu = np.empty(nw), np.empty(nw)  # one arc's window: gradient and u
    for side, lo_j, hi_j, res in ((1.0, jp, m, up), (-1.0, 0, jn, un)):
        best[:] = -np.inf
        at[:] = -1
        fside = np.float32(side)  # (the float32 products are exact: the maximum in float32)
        for j in range(lo_j, hi_j):  # the first maximum: replaced only by a larger value
            row = g[j]
            for i in range(n):
                v = fside * row[i]
                more = v > best[i]
                best[i] = v if more else best[i]
                at[i] = j if more else at[i]
        # per arc the window +-nwin about it (clamped to the rows, this side's rows only)
        for i in range(n):
            j0 = at[i] - nwin
            if lo_j <= j0 and j0 + nw <= hi_j:  # inside this side's rows: no clamping
                for o in range(nw):
                    wv[o] = side * g[j0 + o, i]
                    wu[o] = u[j0 + o]
            else:
                for o in range(nw):
                    j = min(max(j0 + o, 0), m - 1)
                    wv[o] = side * g[j, i] if lo_j <= j < hi_j else 0.0
                    wu[o] = u[j]
            floor = wv[0]
            for o in range(1, nw):
                floor = wv[o] if wv[o] < floor else floor
            tot, mom = 0.0, 0.0
            for o in range(nw):
                w = max(wv[o] - floor, 0.0)
                tot += w
                mom += w * wu[o]
            res[i] = mom / tot if tot > 0 else np.nan


@numba.njit(cache=True)
def _scan_pool(prof, u, r, dx, dy, aphi, theta, half_width, search_px, reach, avoid_px,
               arc_step_px, out):  # pragma: no cover - jitted
    """The edges and the angle of one pass from its samples, in one call.

    Compiled twin of :func:`tracking._vanes._scan_pool_numpy` (the
    reference; parameters and status there) on the transposed samples,
    `prof` (m, k) as :func:`_edge_scan`: the avoid points' radii (by
    :func:`tracking._kernels._hypot`: glibc's ``hypot``, which NumPy's
    calls) and angles from the axis (wrapped by :func:`_wrapped`),
    :func:`_edge_scan`, the edge
    offsets ``asin(h / r)`` and :func:`_pool_edges`. Angles agree with the
    twin's to a few ulp (libm against NumPy's vectorised ``arctan2`` and
    ``arcsin``).
    """
    k = r.shape[0]
    p = dx.shape[0]
    ar, wr = np.empty(p), np.empty(p)
    for i in range(p):
        ar[i] = _hypot(dx[i], dy[i])
    for i in range(p):
        wr[i] = _wrapped(aphi[i] - theta)
    up, un = np.empty(k), np.empty(k)
    clean_pos, clean_neg = np.empty(k, np.bool_), np.empty(k, np.bool_)
    contrast, hh = _edge_scan(prof, u, r, ar, wr, half_width, search_px, reach, avoid_px, up, un,
                              clean_pos, clean_neg)
    out[2] = contrast
    if contrast == 0:
        return PASS_FLAT
    off = np.empty(k)
    for q in range(k):
        off[q] = math.asin(min(max(hh / r[q], -1.0), 1.0))
    return _pool_edges(theta, r, up, un, off, clean_pos, clean_neg, arc_step_px, out)


@numba.njit(cache=True)
def _blade_pass_t(image, px, py, theta, radii, u, rc, rs, dx, dy, aphi, half_width, search_px,
                  reach, avoid_px, arc_step_px, out):  # pragma: no cover - jitted
    """One measurement pass in one call: :func:`_arc_samples_t`, then :func:`_scan_pool`.

    Compiled twin of :func:`tracking._vanes._blade_pass_numpy` (the
    reference; parameters and status there), on the transposed samples of
    the arcs wholly inside the frame (their scratch maps allocated here, so
    that threads measuring at once do not share them).
    """
    n, m = rc.shape
    mx, my = np.empty((n, m), np.float32), np.empty((n, m), np.float32)
    rows = np.empty(n, np.int64)
    prof = _arc_samples_t(image, px, py, theta, rc, rs, mx, my, rows)
    k = prof.shape[1]
    if k < 8:
        return PASS_NOT_VISIBLE
    return _scan_pool(prof, u, radii[rows[:k]], dx, dy, aphi, theta, half_width, search_px,
                      reach, avoid_px, arc_step_px, out)


@numba.njit(cache=True)
def _wrapped(a):  # pragma: no cover - jitted
    """Angle `a` (rad) wrapped to ``[-pi, pi)``."""
    if -math.pi <= a < math.pi:
        return a
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


@numba.njit(cache=True)
def _pool_edges(theta, r, up, un, off, clean_pos, clean_neg, arc_step_px,
                out):  # pragma: no cover - jitted
    """Angle from the clean edge crossings, pooled with a 4-MAD rejection.

    Compiled twin of :func:`tracking._vanes._pool_edges_numpy` (the
    reference; parameters and status there), equal to it bit for bit: the
    same estimates in the same order, medians by selection (:func:`_median`),
    the mean and the standard deviation summed in NumPy's pairwise order
    (:func:`_pairwise_sum`).
    """
    k = r.shape[0]
    e = np.empty(2 * k)
    ne = 0
    for q in range(k):
        est = theta + up[q] / r[q] - off[q]
        if math.isfinite(est) and clean_pos[q]:
            e[ne] = est
            ne += 1
    for q in range(k):
        est = theta + un[q] / r[q] + off[q]
        if math.isfinite(est) and clean_neg[q]:
            e[ne] = est
            ne += 1
    out[3] = ne
    if ne < 8:
        return PASS_LOST
    e = e[:ne]
    med = _median(e)
    mad = 1.4826 * _median(np.abs(e - med))
    lim = max(4.0 * mad, 1e-9)
    kept = np.empty(ne)
    nk = 0
    for q in range(ne):
        if abs(e[q] - med) <= lim:
            kept[nk] = e[q]
            nk += 1
    mean = _pairwise_sum(kept, 0, nk) / nk
    for q in range(nk):
        d = kept[q] - mean
        kept[q] = d * d
    ss = _pairwise_sum(kept, 0, nk)
    n_eff = max(nk * min(arc_step_px / 2.0, 1.0), 1.0)
    out[0] = mean
    out[1] = math.sqrt(ss / (nk - 1)) / math.sqrt(n_eff) if nk > 1 else np.nan
    out[3] = nk
    return PASS_OK


@numba.njit(cache=True)
def _pairwise_sum(a, lo, n):  # pragma: no cover - jitted
    """Sum of ``a[lo:lo + n]`` (float64) in NumPy's order (``numpy.add.reduce``, pairwise).

    NumPy halves a range longer than 128 at a multiple of eight and sums the
    halves' sums; a block of up to 128 values is :func:`_pairwise_block`. The
    same tree, walked with an explicit stack (numba's on-disk cache does not
    hold recursive functions), so the mean and the standard deviation equal
    NumPy's bit for bit.
    """
    start = np.empty(64, dtype=np.int64)  # depth <= log2(n)
    length = np.empty(64, dtype=np.int64)
    left = np.empty(64)
    stage = np.empty(64, dtype=np.int64)  # 0: left half pending, 1: right half pending
    top = 0
    start[0], length[0], stage[0] = lo, n, 0
    while True:
        if length[top] > 128:  # descend into the left half
            half = length[top] // 2
            half -= half % 8
            start[top + 1], length[top + 1], stage[top + 1] = start[top], half, 0
            top += 1
            continue
        v = _pairwise_block(a, start[top], length[top])
        top -= 1
        while top >= 0 and stage[top] == 1:  # both halves known: combine, go up
            v = left[top] + v
            top -= 1
        if top < 0:
            return v
        half = length[top] // 2
        half -= half % 8
        left[top], stage[top] = v, 1
        start[top + 1], length[top + 1], stage[top + 1] = start[top] + half, length[top] - half, 0
        top += 1


@numba.njit(cache=True)
def _pairwise_block(a, lo, n):  # pragma: no cover - jitted
    """NumPy's sum of ``a[lo:lo + n]``, ``n <= 128``: in order below 8, else 8 interleaved sums."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    for i in range(lo + 8, lo + n - n % 8, 8):
        r0, r1, r2, r3 = r0 + a[i], r1 + a[i + 1], r2 + a[i + 2], r3 + a[i + 3]
        r4, r5, r6, r7 = r4 + a[i + 4], r5 + a[i + 5], r6 + a[i + 6], r7 + a[i + 7]
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    for i in range(lo + n - n % 8, lo + n):
        res += a[i]
    return res


@numba.njit(cache=True)
def _axis_in_view(px, py, c, s, r, w, h):  # pragma: no cover - jitted
    """How many of the axis samples ``(px + r c, py + r s)`` lie in ``[0, w-1] x [0, h-1]``.

    Compiled twin of the count in :func:`tracking._vanes._axis_in_view_numpy`.
    """
    k = 0
    for i in range(r.shape[0]):
        x = px + r[i] * c
        y = py + r[i] * s
        if x >= 0 and x <= w - 1 and y >= 0 and y <= h - 1:
            k += 1
    return k


@numba.njit(cache=True)
def _edge_correction(x, y, strength, outlines, contrasts, sign, reach, table, d_step, q_lo, q_step,
                     width_px, out_x, out_y):  # pragma: no cover - jitted
    """Line points moved back by the pull of the nearest blade edge.

    Compiled twin of :func:`tracking._tracker._edge_correction_numpy` (the
    reference; the same operations in the same order, so the same bits):
    per point the nearest outline within `reach` (strictly closer wins,
    blades in order), the edge direction and the edge-to-line contrast ratio
    ``sign(d) sign contrast / median(strength)``; then two fixed-point
    passes of the shift interpolated in `table` (as
    :func:`tracking._ridge.edge_bias`) and the move along the edge direction.

    Parameters
    ----------
    x, y, strength : float64 arrays of shape (n,)
        Line points (px) and their contrast (counts).
    outlines : float64 array of shape (b, 4, 2)
        Blade outlines, px.
    contrasts : float64 array of shape (b,)
        Blade contrasts, counts (signed).
    sign : float
        +1 for a bright line, -1 for a dark one.
    reach : float
        Largest point-to-edge distance corrected, px.
    table : float64 array of shape (nd, nq)
        Shift (px) at clear gap ``i d_step`` and ratio ``q_lo + j q_step``.
    d_step, q_lo, q_step, width_px : float
        Table axes and the filament width, px.
    out_x, out_y : float64 arrays of shape (n,), output
        Corrected points, px (the input where no edge is near).
    """
    n = x.shape[0]
    line_c = max(_median(strength), 1e-9) if n else 1.0
    best = np.full(n, np.inf)
    ex, ey, ratio = np.zeros(n), np.zeros(n), np.zeros(n)
    d, bx, by = np.empty(n), np.empty(n), np.empty(n)
    idx, cx, cy = np.empty(n, np.int64), np.empty(n), np.empty(n)
    for b in range(outlines.shape[0]):
        # only the points within reach of every edge's line can be within reach
        # of the outline (the margin covers rounding): their distances exactly
        nc = _near_outline(outlines[b], x, y, reach + 1e-6, idx)
        for c in range(nc):
            cx[c], cy[c] = x[idx[c]], y[idx[c]]
        _polygon_signed_distance(outlines[b], cx[:nc], cy[:nc], d[:nc], bx[:nc], by[:nc])
        for c in range(nc):
            i, dist = idx[c], abs(d[c])
            if dist > 0 and dist < reach and dist < best[i]:
                best[i] = dist
                ex[i] = (bx[c] - x[i]) / dist
                ey[i] = (by[c] - y[i]) / dist
                ratio[i] = (1.0 if d[c] > 0 else -1.0) * sign * contrasts[b] / line_c
    nd, nq = table.shape
    d_hi, q_hi = (nd - 1) * d_step, q_lo + (nq - 1) * q_step
    for i in range(n):
        out_x[i], out_y[i] = x[i], y[i]
        if not math.isfinite(best[i]):
            continue
        q = ratio[i]
        qi = min(max((q - q_lo) / q_step, 0.0), nq - 1.0)
        j0 = min(int(qi), nq - 2)
        fj = qi - j0
        bias = 0.0
        for _ in range(2):
            gap = best[i] + bias - 0.5 * width_px
            gi = min(max(gap / d_step, 0.0), nd - 1.0)
            i0 = min(int(gi), nd - 2)
            fi = gi - i0
            val = ((table[i0, j0] * (1 - fj) + table[i0, j0 + 1] * fj) * (1 - fi)
                   + (table[i0 + 1, j0] * (1 - fj) + table[i0 + 1, j0 + 1] * fj) * fi)
            bias = val if gap >= 0 and gap <= d_hi and abs(q) <= q_hi else 0.0
        out_x[i] = x[i] - bias * ex[i]
        out_y[i] = y[i] - bias * ey[i]


@numba.njit(cache=True)
def _edge_correction_at(x, y, strength, pivot, local, which, latest, sign, reach, table, d_step,
                        q_lo, q_step, width_px, out_x, out_y):  # pragma: no cover - jitted
    """:func:`_edge_correction` of blades ``which`` (k,) at their latest measured angles.

    Blade ``which[j]``'s outline is its ``local`` (B, 4, 2) corners, px (at
    angle 0 about a pivot at the origin), rotated by its angle about its
    ``pivot`` (B, 2), px: the operations of
    :meth:`tracking._vanes.Blade._corner_points` (so the same bits), without
    a per-frame array of Python tuples. ``latest`` (B, 3): per blade ``t,
    theta, contrast`` (s, rad, counts) of its latest measurement (the
    tracker's history), read for the blades ``which``.
    """
    k = which.shape[0]
    outlines, contrasts = np.empty((k, 4, 2)), np.empty(k)
    for j in range(k):
        b = which[j]
        theta = latest[b, 1]
        _placed(local[b], pivot[b, 0], pivot[b, 1], math.cos(theta), math.sin(theta), 1.0,
                outlines[j])
        contrasts[j] = latest[b, 2]
    _edge_correction(x, y, strength, outlines, contrasts, sign, reach, table, d_step, q_lo,
                     q_step, width_px, out_x, out_y)


@numba.njit(cache=True)
def _near_outline(poly, x, y, reach, idx):  # pragma: no cover - jitted
    """Indices (into `idx`) of the points less than `reach` outside every edge line of `poly`.

    A point farther than `reach` outside one edge's line of the convex
    outline `poly` (m, 2) is farther than that from the outline; the others,
    in order, are written to ``idx[:k]``. Returns k.
    """
    m = poly.shape[0]
    c = ((poly[1, 0] - poly[0, 0]) * (poly[2, 1] - poly[1, 1])
         - (poly[1, 1] - poly[0, 1]) * (poly[2, 0] - poly[1, 0]))
    orient = 1.0 if c > 0 else -1.0
    nx, ny, off = np.empty(m), np.empty(m), np.empty(m)
    for e in range(m):
        e2 = e + 1 if e + 1 < m else 0
        ex, ey = poly[e2, 0] - poly[e, 0], poly[e2, 1] - poly[e, 1]
        norm = math.hypot(ex, ey)
        nx[e], ny[e] = orient * ey / norm, -orient * ex / norm  # outward unit normal
        off[e] = nx[e] * poly[e, 0] + ny[e] * poly[e, 1]
    k = 0
    for i in range(x.shape[0]):
        out = -np.inf
        for e in range(m):
            out = max(out, nx[e] * x[i] + ny[e] * y[i] - off[e])
        if out < reach:
            idx[k] = i
            k += 1
    return k


@numba.njit(cache=True)
def _blade_outlines(pivot, ends, local, pad, grow, theta, contrast, sign, w, h, polys16, box,
                    count):  # pragma: no cover - jitted
    """The grown outlines (and holes) of many blades in a frame, x 16, and their boxes.

    Compiled twin of :meth:`tracking._vanes.Blade._frame_outline` (the
    reference) and :meth:`tracking._vanes.Blade._corner_points` for the
    hole, the same operations in the same order (so the same bits): blade
    b's outline at ``theta[b]``, grown by the growth its contrast selects
    (``grow[b, case, 0]``; the case 0 for a non-finite ``contrast[b]``, 1
    where ``sign contrast[b] > 0``, else 2); none (``count[b] = 0``) when
    its padded axis or the outline's box lies beyond one side of ``[0, w] x
    [0, h]`` or ``theta[b]`` is NaN; and the hole grown by ``grow[b, case,
    1]`` (none if negative).

    Parameters
    ----------
    pivot, ends : float64 arrays of shape (B, 2)
        Pivots (px) and the hub and tip radii (px) of B blades.
    local : float64 array of shape (B, G, 4, 2)
        :meth:`tracking._vanes.Blade._local` outlines of G growths, px.
    pad : float64 array of shape (B, G)
        Their corners' largest distance from the axis (plus 1e-6), px.
    grow : int64 array of shape (B, 3, 2)
        Per contrast case the growth indices of the outline and of the hole (-1: none).
    theta, contrast : float64 arrays of shape (B,)
        Axis angles (rad; NaN: no outline) and contrasts (counts; NaN: unknown).
    sign : float
        +1 or -1 (the detected polarity).
    w, h : int
        Frame width and height, px.
    polys16 : float64 array of shape (B, 2, 4, 2), output
        ``polys16[b, :count[b]]``: the outline and the hole, frame px x 16.
    box : float64 array of shape (B, 4), output
        The outline's box ``x_lo, y_lo, x_hi, y_hi``, px (where ``count[b] > 0``).
    count : int64 array of shape (B,), output
        0 (none), 1 (outline) or 2 (outline and hole).
    """
    for b in range(theta.shape[0]):
        count[b] = 0
        t = theta[b]
        if not math.isfinite(t):
            continue
        case = 0 if not math.isfinite(contrast[b]) else (1 if sign * contrast[b] > 0 else 2)
        g = grow[b, case, 0]
        p = pad[b, g]
        c, s = math.cos(t), math.sin(t)
        px, py = pivot[b, 0], pivot[b, 1]
        xa, xb = px + ends[b, 0] * c, px + ends[b, 1] * c
        ya, yb = py + ends[b, 0] * s, py + ends[b, 1] * s
        if (max(xa, xb) + p < 0 or min(xa, xb) - p > w or max(ya, yb) + p < 0
                or min(ya, yb) - p > h):
            continue
        lx, ly, hx, hy = _placed(local[b, g], px, py, c, s, 16.0, polys16[b, 0])
        if hx < 0 or lx > w or hy < 0 or ly > h:
            continue
        box[b, 0], box[b, 1], box[b, 2], box[b, 3] = lx, ly, hx, hy
        count[b] = 1
        g = grow[b, case, 1]
        if g < 0:
            continue
        _placed(local[b, g], px, py, c, s, 16.0, polys16[b, 1])
        count[b] = 2


@numba.njit(cache=True)
def _record(hist, n_hist, b, t, theta, contrast):  # pragma: no cover - jitted
    """Append blade b's measurement ``t, theta, contrast`` to the history that
    :func:`_blade_guesses` reads, keeping the last two (the older moved to row 0)."""
    hist[b, 0, 0], hist[b, 0, 1], hist[b, 0, 2] = hist[b, 1, 0], hist[b, 1, 1], hist[b, 1, 2]
    hist[b, 1, 0], hist[b, 1, 1], hist[b, 1, 2] = t, theta, contrast
    n_hist[b] = min(n_hist[b] + 1, 2)


@numba.njit(cache=True)
def _region_vertices(polys16, count, box, x0, y0, x1, y1, verts,
                     n_verts):  # pragma: no cover - jitted
    """The outlines of :func:`_blade_outlines` that reach the region ``[x0, x1] x [y0, y1]``
    (px), as vertices in it for :func:`tracking._vanes._fill_outline`.

    Compiled twin of the vertices of :func:`tracking._vanes._outline_mask`
    at ``origin = (x0, y0)`` (the reference): ``rint(polys16 - 16 origin)``
    as int32, the same bits; blade b is drawn unless ``count[b] = 0`` or its
    box (`box` (B, 4), px) lies beyond one side of the region.

    Parameters
    ----------
    polys16, box, count
        As :func:`_blade_outlines` writes them.
    x0, y0, x1, y1 : int
        The region, px.
    verts : int32 array of shape (B, 2, 4, 2), output
        ``verts[j, :n_verts[j]]``: the outline and the hole of the j-th blade
        drawn, in the region's pixels x 16.
    n_verts : int64 array of shape (B,), output
        1 or 2 (the outline, and the hole).

    Returns
    -------
    int
        How many blades are drawn.
    """
    ox, oy = 16.0 * x0, 16.0 * y0
    k = 0
    for b in range(count.shape[0]):
        c = count[b]
        if c == 0 or box[b, 2] < x0 or box[b, 0] > x1 or box[b, 3] < y0 or box[b, 1] > y1:
            continue
        for p in range(c):
            for i in range(4):
                verts[k, p, i, 0] = np.int32(np.rint(polys16[b, p, i, 0] - ox))
                verts[k, p, i, 1] = np.int32(np.rint(polys16[b, p, i, 1] - oy))
        n_verts[k] = c
        k += 1
    return k


@numba.njit(cache=True, inline="always")
def _placed(corners, px, py, c, s, scale, out):  # pragma: no cover - jitted
    """`corners` (4, 2) rotated by ``(c, s)`` about ``(px, py)``, x `scale` into `out` (4, 2)
    (x 1 leaves the bits); returns their box ``x_lo, y_lo, x_hi, y_hi`` (px, not scaled)."""
    lx, ly, hx, hy = math.inf, math.inf, -math.inf, -math.inf
    for i in range(4):
        x, y = corners[i, 0], corners[i, 1]
        fx, fy = px + c * x - s * y, py + s * x + c * y
        lx, hx = min(lx, fx), max(hx, fx)
        ly, hy = min(ly, fy), max(hy, fy)
        out[i, 0], out[i, 1] = fx * scale, fy * scale
    return lx, ly, hx, hy


@numba.njit(cache=True)
def _blade_guesses(hist, n_hist, kin, t, pivot, axis, w, h, min_fraction, theta, contrast,
                   state):  # pragma: no cover - jitted
    """Every blade's predicted angle and contrast at time `t` and whether it is in view there.

    Compiled twin of the per-blade guesses of
    :meth:`tracking._tracker._FrameTracker._guess` (the reference: the
    Python expressions below, in their order, so the same bits). Blade b's
    angle is extrapolated from its last two measurements (``n_hist[b] >=
    2``: ``a2 + (a2 - a1) / (t2 - t1) (t - t2)``), else from its last one at
    the kinematic rate (``a2 + omega (t - t2)``), else the kinematic guess
    ``theta0 + omega (t - t0)`` (:meth:`tracking._vanes.Blade.predict`); its
    contrast is the last measured one (NaN: none). In view: at least
    `min_fraction` of its axis samples in the frame at that angle
    (:func:`_axis_in_view`, as :meth:`tracking._vanes.Blade.visible`).

    Parameters
    ----------
    hist : float64 array of shape (B, 2, 3)
        Per blade its last two measurements ``t, theta, contrast`` (s, rad,
        counts), the latest in row 1 (the older in row 0).
    n_hist : int64 array of shape (B,)
        How many of them hold (0, 1, 2); set to 0 for the blades out of view
        (their pose is "not_visible").
    kin : float64 array of shape (B, 3)
        ``theta0, omega, t0`` of each blade (rad, rad/s, s).
    t : float
        Frame time, s.
    pivot, axis : float64 arrays of shape (B, 2) and (B, k)
        Pivots (px) and the axis sample radii (px).
    w, h : int
        Frame width and height, px.
    min_fraction : float
        Share of the axis samples that must lie in the frame.
    theta, contrast : float64 arrays of shape (B,), output
        Predicted angle (rad) and contrast (counts; NaN: unknown).
    state : int64 array of shape (B,), output
        0 out of view, 1 in view, 2 in view without a measurement (to be
        searched about the kinematic guess).

    Returns
    -------
    int
        How many blades have state 2.
    """
    n_search = 0
    for b in range(theta.shape[0]):
        n = n_hist[b]
        t2, a2 = hist[b, 1, 0], hist[b, 1, 1]
        if n >= 2:
            t1, a1 = hist[b, 0, 0], hist[b, 0, 1]
            theta[b] = a2 + (a2 - a1) / (t2 - t1) * (t - t2)
        elif n == 1:
            theta[b] = a2 + kin[b, 1] * (t - t2)
        else:
            theta[b] = kin[b, 0] + kin[b, 1] * (t - kin[b, 2])
        contrast[b] = hist[b, 1, 2] if n else np.nan
        count = _axis_in_view(pivot[b, 0], pivot[b, 1], math.cos(theta[b]), math.sin(theta[b]),
                              axis[b], w, h)
        if count / axis.shape[1] < min_fraction:
            state[b] = 0
            n_hist[b] = 0
        elif n:
            state[b] = 1
        else:
            state[b] = 2
            n_search += 1
    return n_search
