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
