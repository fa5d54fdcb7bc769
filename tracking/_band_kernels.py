"""Compiled (numba) kernels of the band search: Steger line points about a predicted curve.

Private; split from :mod:`tracking._kernels` (same conventions: arrays in,
preallocated outputs, cached on disk). The reference of
:func:`_band_ridges` is the whole-image detector ``tracking._ridge._points``
restricted to the band's pixels (the tests assert that the two agree).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ._kernels import _interp_from

__all__: list[str] = []

#: px beyond the background sampling distance that the smoothed image must cover
#: (the samples' bilinear corners and rounding)
_SAMPLE_SLACK = 2.5


# -- ridge points in the band around a predicted curve (twin: whole-frame _ridge._points) ---

@numba.njit(cache=True, inline="always")
def _reflect(i, n):  # pragma: no cover - jitted
    """Index `i` reflected into ``0..n-1`` as OpenCV's ``BORDER_REFLECT`` (``cba|abc``)."""
    while i < 0 or i >= n:
        i = -i - 1 if i < 0 else 2 * n - i - 1
    return i


@numba.njit(cache=True)
def _band_spans(vx, vy, step, radius, grow, h, w):  # pragma: no cover - jitted
    """Per band and image row, the column interval of the band's pixels.

    Band 0 is the union of the discs of `radius` about the vertices and
    about points added on the segments so that none is longer than
    `step` (image rows only), taken row by row from its first to its last
    column (where a row crosses the curve twice, the columns between are
    included: a superset). Band ``q >= 1`` is band 0 grown by ``grow[q - 1]`` px along
    rows and columns (a square about every pixel, a superset of the disc),
    so a pixel of band ``p`` has all pixels up to ``grow[q - 1] -
    grow[p - 1]`` away in band ``q``. Rows of a grown band beyond the image
    are folded back in (``BORDER_REFLECT``), so that a vertical filter pass
    over a band reads only rows of the wider band.

    Parameters
    ----------
    vx, vy : float64 arrays (m,)
        Vertices, px.
    step : float
        Longest spacing of the disc centres along the polyline, px.
    radius : float
        Disc radius of band 0, px.
    grow : int64 array (nb - 1,)
        Growth of the other bands, px (each < h).
    h, w : int
        Image shape.

    Returns
    -------
    lo, hi : int64 arrays (nb, h)
        First and last column (inclusive, inside the image); ``lo > hi`` for
        an empty row.
    """
    nb = grow.shape[0] + 1
    lo = np.full((nb, h), w, dtype=np.int64)
    hi = np.full((nb, h), -1, dtype=np.int64)
    big = w + 1  # unclamped band-0 columns, "empty" sentinels beyond any growth
    # the rows the discs can reach; their chords in floats there (min and max vectorise;
    # ceil and floor, monotone, once a row)
    m = vx.shape[0]
    y_lo, y_hi = h, -1
    for k in range(m):
        y_lo = min(y_lo, max(int(math.ceil(vy[k] - radius)), 0))
        y_hi = max(y_hi, min(int(math.floor(vy[k] + radius)), h - 1))
    n_rows = max(y_hi - y_lo + 1, 0)
    lof = np.full(n_rows, np.inf)
    hif = np.full(n_rows, -np.inf)
    r2 = radius * radius
    for k in range(m):
        parts = 1
        if k + 1 < m:
            parts = max(int(math.ceil(math.hypot(vx[k + 1] - vx[k], vy[k + 1] - vy[k]) / step)), 1)
        for p in range(parts):  # the vertex, then the points inside its segment
            f = p / parts
            cx = vx[k] + f * (vx[k + 1] - vx[k]) if p else vx[k]
            cy = vy[k] + f * (vy[k + 1] - vy[k]) if p else vy[k]
            top = max(int(math.ceil(cy - radius)), 0)
            bottom = min(int(math.floor(cy + radius)), h - 1)
            lo_s, hi_s = lof[top - y_lo:bottom - y_lo + 1], hif[top - y_lo:bottom - y_lo + 1]
            for j in range(bottom - top + 1):
                d = top + j - cy
                half = math.sqrt(max(r2 - d * d, 0.0))
                lo_s[j] = min(lo_s[j], cx - half)
                hi_s[j] = max(hi_s[j], cx + half)
    lo0 = np.full(n_rows, big + w, dtype=np.int64)
    hi0 = np.full(n_rows, -big, dtype=np.int64)
    ya, yb = h, -1  # the rows band 0 reaches: the growth works on those alone
    for j in range(n_rows):
        if lof[j] < big + w:
            lo0[j] = int(math.ceil(lof[j]))
        if hif[j] > -big:
            hi0[j] = int(math.floor(hif[j]))
        if lo0[j] <= hi0[j]:
            y = y_lo + j
            lo[0, y], hi[0, y] = max(lo0[j], 0), min(hi0[j], w - 1)
            ya, yb = min(ya, y), y
    for q in range(1, nb):
        g = grow[q - 1]
        wlo, whi = _window_extremes(lo0[ya - y_lo:yb - y_lo + 1], hi0[ya - y_lo:yb - y_lo + 1], g,
                                    big + w, -big)
        for y in range(ya - g, yb + g + 1):  # grown row y from band-0 rows y-g..y+g
            a, b = wlo[y - ya + g], whi[y - ya + g]
            if a > b:
                continue
            yy = _reflect(y, h)
            lo[q, yy] = min(lo[q, yy], max(a - g, 0))
            hi[q, yy] = max(hi[q, yy], min(b + g, w - 1))
    return lo, hi


@numba.njit(cache=True)
def _window_extremes(lo0, hi0, g, empty_lo, empty_hi):  # pragma: no cover - jitted
    """Minimum of `lo0` and maximum of `hi0` over rows ``y - g .. y + g``, for ``y = -g .. n + g - 1``.

    Rows outside ``0..n-1`` count as `empty_lo`, `empty_hi`. Van Herk's
    block prefix and suffix extremes: linear in ``n``, whatever `g`.
    Returns two int64 arrays of length ``n + 2 g`` (entry ``y + g``).
    """
    n = lo0.shape[0]
    width = 2 * g + 1
    size = n + 4 * g
    pad_lo = np.full(size, empty_lo, dtype=np.int64)
    pad_hi = np.full(size, empty_hi, dtype=np.int64)
    pad_lo[2 * g:2 * g + n] = lo0
    pad_hi[2 * g:2 * g + n] = hi0
    pre_lo, pre_hi = pad_lo.copy(), pad_hi.copy()
    suf_lo, suf_hi = pad_lo.copy(), pad_hi.copy()
    for i in range(1, size):
        if i % width:
            pre_lo[i] = min(pre_lo[i - 1], pad_lo[i])
            pre_hi[i] = max(pre_hi[i - 1], pad_hi[i])
    for i in range(size - 2, -1, -1):
        if (i + 1) % width:
            suf_lo[i] = min(suf_lo[i + 1], pad_lo[i])
            suf_hi[i] = max(suf_hi[i + 1], pad_hi[i])
    out_lo = np.empty(n + 2 * g, dtype=np.int64)
    out_hi = np.empty(n + 2 * g, dtype=np.int64)
    for j in range(n + 2 * g):  # window j .. j + 2g of the padded rows
        out_lo[j] = min(suf_lo[j], pre_lo[j + 2 * g])
        out_hi[j] = max(suf_hi[j], pre_hi[j + 2 * g])
    return out_lo, out_hi


@numba.njit(cache=True)
def _copy_spans(src, row0, lo, hi, rad, out):  # pragma: no cover - jitted
    """``out = float32(src)`` on the rows' intervals grown by `rad` columns.

    `src` holds rows ``row0 .. row0 + len(src) - 1`` of the image in the
    kernel's orientation (with ``flip``, a transposed strip of image
    columns). Row slices with plain indices, so the copy vectorises.
    Raises ValueError when a row with pixels lies outside `src` (a caller
    that cut the strip too narrow).
    """
    w = out.shape[1]
    for y in range(out.shape[0]):
        a, b = max(lo[y] - rad, 0), min(hi[y] + rad, w - 1)
        if a > b:
            continue
        if not 0 <= y - row0 < src.shape[0]:
            raise ValueError("band row outside the strip of image rows passed")
        o, s = out[y, a:b + 1], src[y - row0, a:b + 1]
        for x in range(b - a + 1):
            o[x] = s[x]


def band_rows(lo: float, hi: float, *, band_px: float, reach: float, rad: int, n: int
              ) -> tuple[int, int]:
    """Rows ``r0, r1`` (end exclusive, within ``0..n``) that :func:`_band_ridges` may read.

    For a polyline whose vertices' row coordinates span ``lo .. hi`` (px),
    examined to `band_px`, with background samples at `reach` px and
    kernels of radius `rad`: the band's discs, grown by the filters'
    and samples' reach (rows beyond the image fold back inside, so the
    range only needs clipping), one row of slack each side.
    """
    grow = int(math.ceil(reach + _SAMPLE_SLACK)) + rad  # as _band_ridges' widest band
    r = math.hypot(band_px, 2.25) + grow + 1.0
    return max(int(math.floor(lo - r)), 0), min(int(math.ceil(hi + r)) + 1, n)


@numba.njit(cache=True)
def _padded_row(src, y, a, b, rad, buf):  # pragma: no cover - jitted
    """Columns ``a - rad .. b + rad`` of row `y` of `src` (reflected at the border: a copy in `buf`)."""
    w = src.shape[1]
    if a >= rad and b + rad < w:
        return src[y, a - rad:b + rad + 1]
    n = b - a + 1 + 2 * rad
    for i in range(n):
        buf[i] = src[y, _reflect(a - rad + i, w)]
    return buf[:n]


@numba.njit(cache=True)
def _row_pass(src, lo, hi, k, out, buf, k_odd, out_odd):  # pragma: no cover - jitted
    """Horizontal correlation of the rows' intervals with the symmetric kernel `k` (reflected border).

    `src` (h, w) float32, valid on the intervals grown by R columns; `lo, hi`
    (h,) inclusive columns per row; `k` (2R+1,) float32 with ``k[t] ==
    k[2R - t]``; `out` (h, w) float32, written on the intervals only; `buf`
    float32 scratch of at least ``w + 2R``. Mirrored taps are added first
    (``k[t] (s[x + t] + s[x + 2R - t])``): the float32 sums differ from a
    tap-by-tap correlation by rounding only. With a non-empty odd kernel
    `k_odd` (``k_odd[2R - t] == -k_odd[t]``) its correlation goes into
    `out_odd` in the same sweep (else `out_odd` is not touched).
    """
    rad = k.shape[0] // 2
    odd = k_odd.shape[0] > 0
    for y in range(src.shape[0]):
        a, b = lo[y], hi[y]
        if a > b:
            continue
        n = b - a + 1
        row = _padded_row(src, y, a, b, rad, buf)
        o, c = out[y, a:b + 1], row[rad:rad + n]
        o1 = out_odd[y, a:b + 1] if odd else o
        kc = k[rad]
        for x in range(n):
            o[x] = kc * c[x]
        if odd:
            o1[:] = 0.0
        for t in range(rad):  # views: plain indices, so the loops vectorise
            kt, p, q = k[t], row[t:t + n], row[2 * rad - t:2 * rad - t + n]
            if odd:
                ka = k_odd[t]
                for x in range(n):
                    o1[x] += ka * (p[x] - q[x])
                    o[x] += kt * (p[x] + q[x])
            else:
                for x in range(n):
                    o[x] += kt * (p[x] + q[x])


@numba.njit(cache=True)
def _col_row(hq, k, y, a, b, out):  # pragma: no cover - jitted
    """Vertical correlation of the row-filtered `hq` with the even `k` at row `y`, columns ``a..b``.

    Written into ``out[:b - a + 1]`` (mirrored taps first, as :func:`_row_pass`).
    """
    h = hq.shape[0]
    rad = k.shape[0] // 2
    n = b - a + 1
    o = out[:n]
    src = hq[y, a:b + 1]
    kc = k[rad]
    for x in range(n):
        o[x] = kc * src[x]
    for t in range(rad):
        kt = k[t]
        s1, s2 = hq[_reflect(y - rad + t, h), a:b + 1], hq[_reflect(y + rad - t, h), a:b + 1]
        for x in range(n):
            o[x] += kt * (s1[x] + s2[x])


@numba.njit(cache=True)
def _derivs_row(h0, h1, h2, k0, k1, k2, y, a, b, out):  # pragma: no cover - jitted
    """``rx, ry, rxx, rxy, ryy`` of row `y`, columns ``a..b``, into ``out[:, :b - a + 1]``.

    The column passes (:func:`_col_row`, all five in one sweep; `k1` odd,
    the others even) of ``h1`` with ``k0`` and ``h0`` with ``k1``, ``h2``
    with ``k0``, ``h1`` with ``k1``, ``h0`` with ``k2``.
    """
    h = h0.shape[0]
    rad = k0.shape[0] // 2
    n = b - a + 1
    ox, oy, oa, ob, oc = out[0, :n], out[1, :n], out[2, :n], out[3, :n], out[4, :n]
    sa, sb, sc = h2[y, a:b + 1], h1[y, a:b + 1], h0[y, a:b + 1]
    ka, kc = k0[rad], k2[rad]
    for x in range(n):
        ox[x] = ka * sb[x]
        oy[x] = 0.0
        oa[x] = ka * sa[x]
        ob[x] = 0.0
        oc[x] = kc * sc[x]
    for t in range(rad):
        up, dn = _reflect(y - rad + t, h), _reflect(y + rad - t, h)
        a1, a2 = h2[up, a:b + 1], h2[dn, a:b + 1]
        b1, b2 = h1[up, a:b + 1], h1[dn, a:b + 1]
        c1, c2 = h0[up, a:b + 1], h0[dn, a:b + 1]
        ka, kb, kc = k0[t], k1[t], k2[t]
        for x in range(n):
            ox[x] += ka * (b1[x] + b2[x])
            oy[x] += kb * (c1[x] - c2[x])
            oa[x] += ka * (a1[x] + a2[x])
            ob[x] += kb * (b1[x] - b2[x])
            oc[x] += kc * (c1[x] + c2[x])


@numba.njit(cache=True, inline="always")
def _bilinear_at(r, x, y):  # pragma: no cover - jitted
    """Bilinear sample of `r` at a float position (clamped), as ``tracking._ridge._bilinear``."""
    h, w = r.shape
    x = min(max(x, 0.0), w - 1.000001)
    y = min(max(y, 0.0), h - 1.000001)
    x0, y0 = int(x), int(y)
    fx, fy = x - x0, y - y0
    return ((r[y0, x0] * (1 - fx) + r[y0, x0 + 1] * fx) * (1 - fy)
            + (r[y0 + 1, x0] * (1 - fx) + r[y0 + 1, x0 + 1] * fx) * fy)


@numba.njit(cache=True, inline="always")
def _line_normal(hd, b, neg_root):  # pragma: no cover - jitted
    """Unit eigenvector of ``[[c + 2 hd, b], [b, c]]`` for its smaller eigenvalue, ``ny >= 0``.

    `neg_root` is ``-sqrt(hd^2 + b^2)`` (float32). The vector of the
    whole-image detector, ``(-sin phi, cos phi)`` with ``phi = atan2(2 b,
    2 hd) / 2``, without the trigonometry (to float32 rounding): from the
    better conditioned of the two rows of ``A - lam I``.
    """
    if hd >= 0:
        vx, vy = -b, hd - neg_root
    else:
        vx, vy = hd + neg_root, b
        if b < 0:
            vx, vy = -vx, -vy
    norm = np.float32(math.sqrt(vx * vx + vy * vy))
    if norm == 0:
        return np.float32(0.0), np.float32(1.0)
    return vx / norm, vy / norm


@numba.njit(cache=True)
def _band_ridges(src, row0, flip, vx, vy, band_px, wide_px, reach, k0, k1, k2, sign, thr_noise,
                 thr_floor, img_bound, mask, mx0, my0, edge, s2, ftab, ztab, fidx, scratch,
                 owner):  # pragma: no cover - jitted
    """Steger line points of the pixels within `band_px` of a polyline, in one pass.

    Compiled twin of the whole-image detector ``tracking._ridge._points``
    restricted to those pixels (the reference in the tests): the same
    pixel-integrated kernels (row pass, then column pass, reflected at the
    image border, float32) evaluated only on per-row intervals around the
    polyline, the same eigenvalue test, Steger step, contrast and width from
    the smoothed image ``r`` (bilinear, sampled at ``+-reach`` along the
    normal), Taylor-residual correction, inside test and removal of
    duplicates on pixel-boundary ties. Pixels farther than `band_px` (plus
    rounding of the intervals) are not examined; points are in row-major
    pixel order as in the reference.

    With `flip` the kernel works on the transposed image (rows and columns
    exchanged; the same sums of the same pixels, as the kernels are
    separable and the same along both axes), which for a curve taller than
    wide gives long row intervals -- the filter loops are then long
    enough to vectorise; the points are returned in image coordinates,
    row-major, with the reference's normal sign (``ny >= 0``).

    Parameters
    ----------
    src : 2-D array (r, W), or (r, H) with `flip`; any real dtype, C-contiguous
        Rows ``row0 .. row0 + r - 1`` of the image (counts), or of the
        transposed image with `flip`, covering :func:`band_rows` (a
        transposed strip of image columns costs ``cv2.transpose``, a few
        us, where gathering the band's pixels down the image's columns
        cost ~30 us).
    row0 : int
        The first row held by `src`.
    flip : bool
        Work on the transposed image: then `vx, vy` are the vertices' image
        rows and columns, and `scratch`, `owner` have the transposed shape.
    vx, vy : float64 arrays of shape (m,)
        Polyline vertices, px (of the transposed image with `flip`).
    band_px : float
        Half width of the band of examined pixels, px.
    wide_px : float
        The half width used instead where `mask` rejects a pixel within
        `wide_px` of the polyline (``<= band_px``: no such test).
    reach : float
        Background sampling distance along the normal, px.
    k0, k1, k2 : float32 arrays (2R+1,)
        The kernels of ``tracking._ridge.integrated_kernels``.
    sign : float
        +1 bright, -1 dark line.
    thr_noise, thr_floor : float
        Threshold on ``-lambda``: ``max(thr_noise, thr_floor * max|img|)``
        with the maximum over the row-filtered pixels.
    img_bound : float
        Largest ``|value|`` the image can hold (its integer dtype's range;
        ``inf`` for floats): where ``thr_floor * img_bound <= thr_noise`` the
        threshold is `thr_noise` whatever the pixels, and the maximum is not
        taken (a scan of every row-filtered pixel, ~5 % of the call).
    mask : bool array (mh, mw), or (0, 0)
        Rejected pixels of the region with its pixel (0, 0) at image pixel
        ``(mx0, my0)`` (image axes, also with `flip`); pixels outside it are
        not masked.
    edge : int
        No points within `edge` px of the image border.
    s2 : float
        ``sigma^2 + psf^2 + 1/6``, px^2.
    ftab, ztab : float64 arrays
        Width table ``f(z)`` (increasing) and ``z``.
    fidx : int64 array (b + 1,)
        Per bucket ``q`` of ``b`` equal buckets over ``ftab[0] .. ftab[-1]``
        the last ``j`` with ``ftab[j] <= ftab[0] + q (ftab[-1] - ftab[0]) /
        b``: where the interpolation starts looking (the same values as
        ``numpy.interp``).
    scratch : float32 array (5, h, w), (h, w) = (H, W), or (W, H) with `flip`
        The image as float32, its row passes with ``k0, k1, k2`` and ``r``
        (written on the band's intervals only).
    owner : int64 array (h, w)
        Scratch, all -1 on entry and on return.

    Returns
    -------
    pts : float64 array (7, n)
        Rows ``x, y, nx, ny, width, strength, response``.
    thr : float
        The threshold used.
    used_px : float
        The half width of the band examined (`band_px` or `wide_px`).
    """
    h, w = owner.shape
    imf, h0, h1, h2, r = scratch[0], scratch[1], scratch[2], scratch[3], scratch[4]
    rad = k0.shape[0] // 2
    grow = int(math.ceil(reach + _SAMPLE_SLACK))  # background samples and their bilinear corners
    # bands: examined pixels; row passes of k1, k2 (their column reach); r (the
    # background samples and their bilinear corners); the row pass of k0 (r's reach)
    if wide_px > band_px and mask.shape[0] > 0 and _masked_within(
            mask, flip, mx0, my0, *_band_spans(vx, vy, 4.5, math.hypot(wide_px, 2.25),
                                               np.empty(0, dtype=np.int64), h, w)):
        band_px = wide_px
    # discs at most 4.5 px apart along the polyline cover its band of band_px
    lo, hi = _band_spans(vx, vy, 4.5, math.hypot(band_px, 2.25), np.array([rad, grow, grow + rad]),
                         h, w)
    buf = np.empty(w + 2 * rad + 2, dtype=np.float32)
    _copy_spans(src, row0, lo[3], hi[3], rad, imf)
    _row_pass(imf, lo[3], hi[3], k0, h0, buf, k0[:0], h0)
    _row_pass(imf, lo[1], hi[1], k2, h2, buf, k1, h1)
    for y in range(h):
        if lo[2, y] <= hi[2, y]:
            _col_row(h0, k0, y, lo[2, y], hi[2, y], buf)
            r[y, lo[2, y]:hi[2, y] + 1] = buf[:hi[2, y] - lo[2, y] + 1]
    big = 0.0
    if thr_floor * img_bound > thr_noise:  # else the floor cannot raise the threshold
        for y in range(h):
            for x in range(lo[1, y], hi[1, y] + 1):
                big = max(big, abs(imf[y, x]))
    thr = max(thr_noise, thr_floor * big)
    sg = np.float32(sign)
    half = np.float32(0.5)
    neg_thr = np.float32(-thr)
    use_mask = mask.shape[0] > 0
    d = np.empty((6, w), np.float32)  # rx, ry, rxx, rxy, ryy and lambda of a row
    fscale = (fidx.shape[0] - 1) / (ftab[ftab.shape[0] - 1] - ftab[0])
    cap = 1024
    raw = np.empty((9, cap))  # iy, ix, nx, ny, lam, z, contrast, px, py
    n = 0
    for i in range(edge, h - edge):
        xa, xb = max(lo[0, i], edge), min(hi[0, i], w - 1 - edge)
        if xa > xb:
            continue
        _derivs_row(h0, h1, h2, k0, k1, k2, i, xa, xb, d)
        lams = d[5]
        for x in range(xb - xa + 1):  # the eigenvalue of the whole row first: it vectorises
            a, b, c = sg * d[2, x], sg * d[3, x], sg * d[4, x]
            hd = half * (a - c)
            lams[x] = half * (a + c) - np.float32(math.sqrt(hd * hd + b * b))
        for x in range(xa, xb + 1):
            lam = lams[x - xa]
            if not lam < neg_thr:
                continue
            a, b, c = sg * d[2, x - xa], sg * d[3, x - xa], sg * d[4, x - xa]
            hd = half * (a - c)
            if use_mask:
                my, mx = (x - my0, i - mx0) if flip else (i - my0, x - mx0)
                if 0 <= my < mask.shape[0] and 0 <= mx < mask.shape[1] and mask[my, mx]:
                    continue
            nx, ny = _line_normal(hd, b, lam - half * (a + c))
            rx, ry = sg * d[0, x - xa], sg * d[1, x - xa]
            t = -(rx * nx + ry * ny) / lam
            if not abs(t) <= 1.0:
                continue
            # contrast of the bar above the background, from r (negated for a dark line)
            x0, y0 = x + float(t * nx), i + float(t * ny)  # float32 products, as the twin
            fnx, fny = float(nx), float(ny)
            centre = sign * _bilinear_at(r, x0, y0)
            bg = 0.5 * (sign * _bilinear_at(r, x0 + reach * fnx, y0 + reach * fny)
                        + sign * _bilinear_at(r, x0 - reach * fnx, y0 - reach * fny))
            contrast = centre - bg
            ratio = float(lam * np.float32(s2)) / contrast if contrast > 0 else -1.0
            fq = min(max(ratio, ftab[0]), ftab[ftab.shape[0] - 1])
            j = fidx[int((fq - ftab[0]) * fscale)]  # start of the bucket, then exact
            while j > 0 and ftab[j] > fq:
                j -= 1
            z, _ = _interp_from(fq, ftab, ztab, j)
            tc = float(t) - (3.0 - z * z) / (3.0 * s2) * float(t * t * t)
            px, py = tc * fnx, tc * fny
            if not (abs(px) <= 0.55 and abs(py) <= 0.55):
                continue
            if n == cap:
                cap *= 2
                grown = np.empty((9, cap))
                grown[:, :n] = raw[:, :n]
                raw = grown
            raw[0, n], raw[1, n], raw[2, n], raw[3, n] = i, x, fnx, fny
            raw[4, n], raw[5, n], raw[6, n], raw[7, n], raw[8, n] = lam, z, contrast, px, py
            n += 1
    if flip:  # the reference's order: image rows (here columns) first
        raw = _by_column(raw, n, w)
    keep = _tie_duplicates(raw, n, owner)
    s = math.sqrt(s2)
    m = 0
    for k in range(n):
        m += keep[k]
    pts = np.empty((7, m))
    m = 0
    for k in range(n):
        if keep[k]:
            z = raw[5, k]
            pts[0, m] = raw[1, k] + raw[7, k]
            pts[1, m] = raw[0, k] + raw[8, k]
            pts[2, m], pts[3, m] = raw[2, k], raw[3, k]
            if flip:  # back to image axes, normal with ny >= 0
                pts[0, m], pts[1, m] = pts[1, m], pts[0, m]
                sn = -1.0 if raw[2, k] < 0 else 1.0
                pts[2, m], pts[3, m] = sn * raw[3, k], sn * raw[2, k]
            pts[4, m] = 2.0 * z * s
            pts[5, m] = max(raw[6, k], 0.0) / math.erf(z / math.sqrt(2.0))
            pts[6, m] = -raw[4, k]
            m += 1
    return pts, thr, band_px


@numba.njit(cache=True)
def _masked_within(mask, flip, mx0, my0, lo, hi):  # pragma: no cover - jitted
    """Whether `mask` (image axes, origin ``(mx0, my0)``) rejects a pixel of band ``lo[0], hi[0]``.

    The band's rows and columns are those of the transposed image with `flip`.
    Each band row is clipped to the mask first, so the scan has no test per pixel
    but the mask's.
    """
    mh, mw = mask.shape
    # band row i is mask row i - my0 (flip: mask column i - mx0); its columns x, mask
    # columns x - mx0 (flip: mask rows x - my0)
    r0, n_r, c0, n_c = (mx0, mw, my0, mh) if flip else (my0, mh, mx0, mw)
    for i in range(max(r0, 0), min(r0 + n_r, lo.shape[1])):
        a, b = max(lo[0, i], c0), min(hi[0, i], c0 + n_c - 1)
        for x in range(a, b + 1):
            if mask[x - my0, i - mx0] if flip else mask[i - my0, x - mx0]:
                return True
    return False


@numba.njit(cache=True)
def _by_column(raw, n, w):  # pragma: no cover - jitted
    """The first `n` columns of `raw` (rows ``iy, ix, ...``) stably sorted by ``ix`` in ``0..w-1``."""
    count = np.zeros(w + 1, dtype=np.int64)
    for k in range(n):
        count[int(raw[1, k]) + 1] += 1
    for c in range(w):
        count[c + 1] += count[c]
    out = np.empty((raw.shape[0], n))
    for k in range(n):
        c = int(raw[1, k])
        out[:, count[c]] = raw[:, k]
        count[c] += 1
    return out


@numba.njit(cache=True)
def _tie_duplicates(raw, n, owner):  # pragma: no cover - jitted
    """Which points to keep: of two within 0.2 px, the one farther outside its pixel goes.

    As the reference (pairs within 0.2 px, the point with the larger offset
    ``max(|px|, |py|)`` of each pair -- the later one on a tie -- is dropped
    when it lies more than 0.5 px from its pixel centre); such pairs are in
    neighbouring pixels, found through `owner` (pixel -> point, reset to -1).
    """
    keep = np.ones(n, dtype=np.bool_)
    for k in range(n):
        owner[int(raw[0, k]), int(raw[1, k])] = k
    hh, ww = owner.shape
    for k in range(n):
        off_k = max(abs(raw[7, k]), abs(raw[8, k]))
        if off_k <= 0.5:
            continue
        iy, ix = int(raw[0, k]), int(raw[1, k])
        xk, yk = ix + raw[7, k], iy + raw[8, k]
        for dy in range(-1, 2):
            for dx in range(-1, 2):
                yy, xx = iy + dy, ix + dx
                if (dy == 0 and dx == 0) or not (0 <= yy < hh and 0 <= xx < ww):
                    continue
                j = owner[yy, xx]
                if j < 0:
                    continue
                if math.hypot(xx + raw[7, j] - xk, yy + raw[8, j] - yk) > 0.2:
                    continue
                off_j = max(abs(raw[7, j]), abs(raw[8, j]))
                # the pair (min, max): its dropped member is the larger offset, else the later
                if off_k > off_j or (off_k == off_j and k > j):
                    keep[k] = False
    for k in range(n):
        owner[int(raw[0, k]), int(raw[1, k])] = -1
    return keep
