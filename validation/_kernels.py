"""Compiled (numba) kernels of the validation package.

Private. Each kernel takes arrays only, writes into preallocated outputs and
has a pure-NumPy twin that stays the reference; the tests assert that the two
agree exactly. Kernels are compiled lazily on first call and cached on disk
(``cache=True``); they are kept to plain loops over float64 / int64
arrays so that the one-off compilation in a fresh process stays short.
"""

from __future__ import annotations

import numba
import numpy as np

__all__: list[str] = []


@numba.njit(cache=True)
def _dtw_band_cost(x, y, w, D):  # pragma: no cover - jitted
    """Cumulative cost of the banded DTW of `x` (rows) against `y` (columns).

    Compiled twin of :func:`validation._iso18571._dtw_band_numpy`: the same
    band layout and the same floating-point operations in the same order,
    hence a bit-identical `D`.

    Parameters
    ----------
    x, y : float64 arrays of shape (n,)
        The two series; local cost (x_i - y_j)^2 (in the units of x squared).
    w : int
        radius - 1: the cells with |i - j| <= w are searched.
    D : float64 array of shape (n, 2 w + 2), output
        ``D[i, b]`` is the cost-to-come of cell (i, j = i - w + b); cells off
        the grid and the last column are inf. Every entry is written.

    Notes
    -----
    Within a row the recursion D_j = c_j + min(m_j, D_{j-1}), m_j =
    min(D^{i-1}_j, D^{i-1}_{j-1}) is evaluated in the twin's closed form
    D_j = C_j + min_{k<=j}(m_k - (C_k - c_k)), C the running sum of the row
    costs, in the order of ``numpy.cumsum`` and ``numpy.minimum.accumulate``.
    The twin's off-grid cells cost nothing, so on the grid the running sum
    and minimum start at the first on-grid cell exactly as here; left of
    column 0 it is inf by induction, right of column n - 1 it is set to inf.
    """
    n = x.shape[0]
    width = 2 * w + 1
    inf = np.inf
    for i in range(n):
        lo = w - i if w > i else 0                       # first cell with j >= 0
        hi = n - i + w if n - i + w < width else width   # first cell with j >= n
        for b in range(lo):
            D[i, b] = inf
        xi = x[i]
        csum = 0.0
        run = inf
        if i == 0:
            for b in range(lo, hi):                      # lo == w: j = b - w
                d = xi - y[b - w]
                c = d * d
                csum = csum + c
                m = 0.0 if b == w else inf
                t = m - (csum - c)
                if t < run or b == lo:
                    run = t
                D[i, b] = run + csum
        else:
            for b in range(lo, hi):
                d = xi - y[i - w + b]
                c = d * d
                csum = csum + c
                v = D[i - 1, b + 1]                      # above (i-1, j)
                g = D[i - 1, b]                          # diagonal (i-1, j-1)
                m = v if v < g else g
                t = m - (csum - c)
                if t < run or b == lo:
                    run = t
                D[i, b] = run + csum
        for b in range(hi, width + 1):
            D[i, b] = inf


@numba.njit(cache=True)
def _dtw_band_path(D, w, path_i, path_j):  # pragma: no cover - jitted
    """Backtrack the DTW path through the band costs `D` from (n-1, n-1).

    Compiled twin of :func:`validation._iso18571._dtw_path`: ties prefer the
    vertical step (i-1, j), then the horizontal (i, j-1), then the diagonal.

    Parameters
    ----------
    D : float64 array of shape (n, 2 w + 2)
        Band costs as written by :func:`_dtw_band_cost`.
    w : int
        radius - 1.
    path_i, path_j : int64 arrays of shape (>= 2 n - 1,), output
        Row and column indices of the path, *end to start*.

    Returns
    -------
    int
        Number of path cells written, or -1 if the path met a cell with no
        finite predecessor (or a predecessor off the grid, which only
        non-finite costs can cause).
    """
    n = D.shape[0]
    inf = np.inf
    i = n - 1
    j = n - 1
    k = 0
    path_i[0] = i
    path_j[0] = j
    while i > 0 or j > 0:
        b = j - i + w
        v = D[i - 1, b + 1] if i > 0 else inf
        h = D[i, b - 1] if b > 0 else inf
        g = D[i - 1, b] if i > 0 else inf
        if v == inf and h == inf and g == inf:
            return -1
        if v <= h and v <= g:
            i -= 1
        elif h <= g:
            j -= 1
        else:
            i -= 1
            j -= 1
        if i < 0 or j < 0:
            return -1
        k += 1
        path_i[k] = i
        path_j[k] = j
    return k + 1
