"""Link ridge points into one ordered filament centreline and smooth it.

Steps, per frame:

1. **Chains.** Points closer than `link_px` whose normals agree within
   `max_turn_deg` are neighbours; each connected component is reduced to the
   longest path of its minimum spanning tree (the tree diameter), which
   orders the points and drops side branches (noise points, duplicates on
   pixel-boundary ties).
2. **Gap bridging.** Chain ends are joined greedily, shortest first, when the
   gap is at most `max_gap_px` and the joining vector deviates from both end
   tangents by at most `max_turn_deg` (a filament under tension does not
   kink inside a gap). The longest joined chain is the filament; the rest
   are rejected (counted).
3. **Smoothing spline.** ``x(s), y(s)`` are least-squares cubic splines in
   the chord length ``s`` with a knot every `knot_px` (every 4 px over a
   kink, such as the apex a vane pushes); points farther than
   ``max(k sd, 0.5 px)`` from the fit are outliers and the fit is repeated
   once without them. The points are then moved back by the curvature bias
   of the smoothing (``(sigma^2 + psf^2) kappa / 2``) and fitted again. The
   curve is resampled at stations every `station_px` of true arc length.

Orientation: the polyline runs from its end with the smaller ``x`` (or the
smaller ``y`` when the curve spans more rows than columns), so that ``s_px``
grows the same way in every frame.

Assumptions: one filament per frame; it neither crosses itself nor turns by
more than `max_turn_deg` between neighbouring points; the spline's knot
spacing is longer than the noise correlation length (about 2 sigma) and
shorter than the radius of curvature of the filament.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra, minimum_spanning_tree
from scipy.spatial import cKDTree

from filwind import UserError

from ._kernels import _bspline_eval, _bspline_lsq, _order_along, _predict_along, _smooth_chain
from ._ridge import RidgePoints

__all__ = ["LinkOptions", "Centreline", "link_centreline", "link_along", "order_chains",
           "predict_next"]


@dataclass(frozen=True)
class LinkOptions:
    """Options of :func:`link_centreline` (lengths in px).

    Attributes
    ----------
    link_px : float
        Neighbour distance of ridge points (> 1: points of adjacent pixels).
    max_turn_deg : float
        Largest normal/tangent disagreement between linked points or across a
        bridged gap, degrees.
    max_gap_px : float
        Largest gap bridged between chain ends (occlusion by a vane, dropouts).
    max_hidden_gap_px : float
        Largest gap bridged when the join runs through masked pixels (a
        filament lying along a blade edge).
    min_points : int
        Fewest points of a filament; fewer means ``no_filament``.
    knot_px : float
        Knot spacing of the smoothing spline along arc length.
    station_px : float
        Spacing of the output stations along the spline.
    outlier_sd : float
        Residual, in robust standard deviations, beyond which a point is an
        outlier.
    curvature_correction : bool
        Remove the curvature bias of the ridge points before the final fit:
        a curved line smoothed by a Gaussian of variance ``S = sigma^2 +
        psf^2`` peaks ``S kappa / 2`` towards its centre of curvature
        (measured coefficient within 3 % of this on rendered sine curves);
        ``kappa`` is taken from the first spline fit.
    """

    link_px: float = 1.9
    max_turn_deg: float = 30.0
    max_gap_px: float = 24.0
    max_hidden_gap_px: float = 200.0
    min_points: int = 20
    knot_px: float = 20.0
    station_px: float = 4.0
    outlier_sd: float = 4.0
    curvature_correction: bool = True

    def __post_init__(self) -> None:
        for name in ("link_px", "max_turn_deg", "knot_px", "station_px", "outlier_sd"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0 and math.isfinite(value)):
                raise UserError("must be a positive number", field=name, value=value)
        if not (self.max_gap_px >= 0 and math.isfinite(self.max_gap_px)):
            raise UserError("must be a non-negative number", field="max_gap_px",
                            value=self.max_gap_px)
        if not (isinstance(self.min_points, int) and self.min_points >= 4):
            raise UserError("must be an integer >= 4", field="min_points", value=self.min_points)


@dataclass(frozen=True, init=False)
class Centreline:
    """The filament of one frame: ordered points and the smoothed curve.

    Attributes
    ----------
    points : RidgePoints
        The ordered ridge points kept (outliers removed), shape (n,).
    fit_x, fit_y : ndarray, shape (n,)
        The spline at each kept point (same order).
    s : ndarray, shape (m,)
        Arc length of the stations from the start of the curve, px.
    x, y : ndarray, shape (m,)
        Stations on the spline, px.
    width, strength : ndarray, shape (m,)
        Mean width (px) and contrast (counts) of the points nearest each station.
    residual_sd : float
        Robust standard deviation of the point residuals across the curve, px.
    n_rejected : int
        Points not in the filament (other chains, side branches, outliers).
    """

    points: RidgePoints
    fit_x: np.ndarray
    fit_y: np.ndarray
    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    width: np.ndarray
    strength: np.ndarray
    residual_sd: float
    n_rejected: int

    def __init__(self, points: RidgePoints, fit_x: np.ndarray, fit_y: np.ndarray, s: np.ndarray,
                 x: np.ndarray, y: np.ndarray, width: np.ndarray, strength: np.ndarray,
                 residual_sd: float, n_rejected: int) -> None:
        # as RidgePoints.__init__: the instance dict at once, once a frame or twice
        self.__dict__.update(points=points, fit_x=fit_x, fit_y=fit_y, s=s, x=x, y=y, width=width,
                             strength=strength, residual_sd=residual_sd, n_rejected=n_rejected)


def order_chains(points: RidgePoints, *, link_px: float, max_turn_deg: float) -> list[np.ndarray]:
    """Ordered index chains, one per connected group of compatible points.

    Returns
    -------
    list of ndarray of int
        Each chain's point indices in order along the curve, longest first.
    """
    n = len(points)
    if n == 0:
        return []
    xy = np.column_stack([points.x, points.y])
    tree = cKDTree(xy)
    pairs = tree.query_pairs(link_px, output_type="ndarray")
    if pairs.size:
        i, j = pairs[:, 0], pairs[:, 1]
        cosang = np.abs(points.nx[i] * points.nx[j] + points.ny[i] * points.ny[j])
        ok = cosang >= math.cos(math.radians(max_turn_deg))
        i, j = i[ok], j[ok]
        dist = np.hypot(xy[i, 0] - xy[j, 0], xy[i, 1] - xy[j, 1]) + 1e-9
    else:
        i = j = np.empty(0, dtype=np.intp)
        dist = np.empty(0)
    # the tree of scipy's Kruskal, whose ties follow the entry order of this (canonical) matrix
    mst = minimum_spanning_tree(_csr(i, j, dist, n), overwrite=True)
    rows = np.repeat(np.arange(n), np.diff(mst.indptr))
    # both directions of each tree edge, so that dijkstra need not transpose the graph
    forest = _csr(np.concatenate([rows, mst.indices]), np.concatenate([mst.indices, rows]),
                  np.concatenate([mst.data, mst.data]), n)
    # a symmetric graph's strong components are its components, found without a transpose
    ncomp, labels = connected_components(forest, directed=True, connection="strong")
    _, first = np.unique(labels, return_index=True)  # labels run 0..ncomp-1
    # pairs and single points are noise; the rest in the order of their lowest nodes
    starts = np.sort(first[np.bincount(labels, minlength=ncomp) >= 3])
    if starts.size == 0:
        return []
    far = _farthest(forest, starts)[0]
    ends, pred = _farthest(forest, far)
    chains = []
    for k in range(starts.size):
        pk = pred[k].tolist()  # plain ints: the walk below is a Python loop
        node, stop = int(ends[k]), int(far[k])
        path = [node]
        while node != stop:
            node = pk[node]
            path.append(node)
        chains.append(np.array(path[::-1], dtype=np.intp))
    chains.sort(key=len, reverse=True)
    return chains


def _farthest(forest: csr_matrix, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per start node, the node farthest along `forest` (symmetric) and the predecessors
    of the paths from the start (one row per start)."""
    dist, pred = dijkstra(forest, directed=True, indices=starts, return_predecessors=True)
    dist[~np.isfinite(dist)] = -1.0
    return np.argmax(dist, axis=1), pred


def _end_state(xy: np.ndarray, chain: np.ndarray, at_end: bool) -> tuple[np.ndarray, np.ndarray]:
    """Position and outward unit tangent (from up to 6 points) of a chain end."""
    k = min(len(chain), 6)
    seg = chain[-k:] if at_end else chain[:k][::-1]
    p = xy[seg[-1]]
    d = p - xy[seg[0]]
    norm = float(np.hypot(*d))
    return p, (d / norm if norm > 0 else d)


def _bridge(xy: np.ndarray, chains: list[np.ndarray], *, max_gap_px: float,
            max_turn_deg: float, hidden: Callable[[np.ndarray, np.ndarray], bool] | None = None,
            max_hidden_gap_px: float = 0.0) -> list[np.ndarray]:
    """Join chain ends greedily (shortest admissible gap first).

    A gap longer than `max_gap_px` (up to `max_hidden_gap_px`) is admissible
    when ``hidden(p, q)`` says the straight join runs through masked pixels.
    `hidden` must be a pure function: it is asked only about joins that pass
    every other test, at most once per pair of ends.
    """
    chains = [c for c in chains if len(c) >= 2]
    cos_max = math.cos(math.radians(max_turn_deg))
    # (head, tail) states per chain, kept across joins; a reversed chain's tail is its head
    ends = [(_end_state(xy, c, False), _end_state(xy, c, True)) for c in chains]
    asked: dict[tuple[int, int], bool] = {}
    while len(chains) > 1:
        best = _best_join(chains, ends, max_gap_px=max_gap_px, cos_max=cos_max, hidden=hidden,
                          max_hidden_gap_px=max_hidden_gap_px, asked=asked)
        if best is None:
            break
        a, b, ra, rb = best
        joined = np.concatenate([chains[a][::-1] if ra else chains[a],
                                 chains[b][::-1] if rb else chains[b]])
        kept = [k for k in range(len(chains)) if k not in (a, b)]
        chains = [chains[k] for k in kept] + [joined]
        ends = [ends[k] for k in kept] + [(_end_state(xy, joined, False),
                                           _end_state(xy, joined, True))]
    chains.sort(key=len, reverse=True)
    return chains


def _best_join(chains: list[np.ndarray], ends: list[tuple], *, max_gap_px: float,
               cos_max: float, hidden: Callable[[np.ndarray, np.ndarray], bool] | None,
               max_hidden_gap_px: float, asked: dict[tuple[int, int], bool]
               ) -> tuple[int, int, int, int] | None:
    """The join ``(a, b, ra, rb)`` of :func:`_bridge`: chain `a`'s tail (its head if `ra`)
    to chain `b`'s head (its tail if `rb`), or None.

    It is the admissible join of the shortest gap, ties going to the first in the
    order of the loops over ``a, b, ra, rb``: the joins are tested in that order
    (a stable sort of the gaps), the first to pass every test is taken.
    `asked` keeps `hidden`'s answers by the ends' point indices.
    """
    m = len(chains)
    pos = np.array([[head[0], tail[0]] for head, tail in ends])  # (m, end, xy)
    v = pos[None, :, None, :, :] - pos[:, None, ::-1, None, :]  # v[a, b, ra, rb]
    gaps = np.hypot(v[..., 0], v[..., 1]).ravel()
    ok = ~(gaps > max_gap_px)
    if hidden is not None:
        ok |= gaps <= max_hidden_gap_px
    ok.reshape(m, m, 4)[np.arange(m), np.arange(m)] = False  # a == b
    cand = np.flatnonzero(ok)
    for k in cand[np.argsort(gaps[cand], kind="stable")].tolist():
        a, b, ra, rb = k // (4 * m), k // 4 % m, k >> 1 & 1, k & 1
        pa, ta = ends[a][1 - ra]
        pb, tb = ends[b][rb]
        gap = float(gaps[k])
        u = (pb - pa) / gap if gap > 0 else ta
        if len(chains[a]) >= 3 and np.dot(u, ta) < cos_max:
            continue
        if len(chains[b]) >= 3 and np.dot(u, -tb) < cos_max:
            continue
        if gap > max_gap_px:
            key = (int(chains[a][0 if ra else -1]), int(chains[b][-1 if rb else 0]))
            if key not in asked:
                asked[key] = bool(hidden(pa, pb))
            if not asked[key]:
                continue
        return a, b, ra, rb
    return None


def _csr(i: np.ndarray, j: np.ndarray, w: np.ndarray, n: int) -> csr_matrix:
    """The (n, n) matrix of entries ``w`` at distinct ``(i, j)`` in canonical CSR form (the
    rows' columns increasing), as ``coo_matrix(...).tocsr()`` gives it but with less checking."""
    order = np.lexsort((j, i))
    indptr = np.zeros(n + 1, dtype=np.int32)
    np.cumsum(np.bincount(i, minlength=n), out=indptr[1:])
    return csr_matrix((w[order], j[order].astype(np.int32), indptr), shape=(n, n))


def _knots(s: np.ndarray, x: np.ndarray, y: np.ndarray, knot_px: float) -> np.ndarray:
    """Interior knots: every `knot_px`, and every 4 px where the filament kinks.

    A cubic with knots ``L`` apart misses a bend of radius ``R`` by about
    ``L^4 / (384 R^3)``; where the chain turns by more than 0.32 rad over 8 px
    (``R < 25`` px, e.g. the apex a vane edge pushes) knots are added 4 px
    apart over the bend and 8 px either side.
    """
    n_int = max(int(math.floor((s[-1] - s[0]) / knot_px)) - 1, 0)
    regular = _supported(s, np.linspace(s[0], s[-1], n_int + 2)[1:-1])
    if s[-1] - s[0] < 24.0:
        return regular
    k = min(5, max(len(s) // 10, 1))
    box = np.ones(2 * k + 1) / (2 * k + 1)
    tx = np.convolve(np.gradient(x, s), box, mode="same")
    ty = np.convolve(np.gradient(y, s), box, mode="same")
    ang = np.unwrap(np.arctan2(ty, tx))
    grid = np.arange(s[0] + 4.0, s[-1] - 4.0, 1.0)
    turn = np.abs(np.interp(grid + 4.0, s, ang) - np.interp(grid - 4.0, s, ang))
    bent = grid[turn > 0.32]
    if bent.size == 0:
        return regular
    dense = np.unique(np.concatenate([np.arange(b - 8.0, b + 8.0 + 1e-9, 4.0) for b in bent]))
    dense = dense[(dense > s[0] + 2.0) & (dense < s[-1] - 2.0)]
    dense = dense[np.concatenate([[True], np.diff(dense) >= 3.0])]
    far = regular[np.min(np.abs(regular[:, None] - dense[None, :]), axis=1) > 6.0] \
        if regular.size and dense.size else regular
    return _supported(s, np.sort(np.concatenate([far, dense])))


def _supported(s: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """The knots with at least two data points in every knot interval.

    A bridged gap has no points; a knot inside it would break the
    Schoenberg-Whitney condition of the least-squares fit.
    """
    below = np.searchsorted(s, knots, "left").tolist()  # points < knot (s increasing)
    upto = np.searchsorted(s, knots, "right").tolist()  # points <= knot
    kept, last = [], int(np.searchsorted(s, s[0], "right"))
    for k, t in enumerate(knots.tolist()):
        if below[k] - last >= 2:  # points in (last knot, t)
            kept.append(k)
            last = upto[k]
    while kept and s.size - upto[kept[-1]] < 2:
        kept.pop()
    return knots[kept]


class _Curve:
    """Least-squares cubic spline ``(x(s), y(s))`` (compiled, :mod:`tracking._kernels`).

    Parameters
    ----------
    s : ndarray, shape (n,)
        Increasing parameter, px.
    xy : ndarray, shape (n, 2)
        Points, px.
    knots : ndarray, shape (m,)
        Interior knots meeting the Schoenberg-Whitney condition (:func:`_supported`).
    """

    def __init__(self, s: np.ndarray, xy: np.ndarray, knots: np.ndarray) -> None:
        t = np.concatenate([np.full(4, s[0]), knots, np.full(4, s[-1])])
        coef = np.empty((t.size - 4, 2))
        _bspline_lsq(t, np.ascontiguousarray(s, dtype=float),
                     np.ascontiguousarray(xy, dtype=float), coef)
        self._t = [t]
        self._c = [coef]

    def __call__(self, u: np.ndarray, nu: int = 0) -> np.ndarray:
        """Derivative `nu` (0, 1, 2) at `u`, shape (len(u), 2)."""
        while len(self._c) <= nu:  # differentiate the coefficients once per order
            t, c, k = self._t[-1], self._c[-1], 4 - len(self._c)
            self._c.append(k * np.diff(c, axis=0) / (t[k + 1:-1] - t[1:-k - 1])[:, None])
            self._t.append(t[1:-1])
        u = np.ascontiguousarray(u, dtype=float)
        out = np.empty((u.size, 2))
        _bspline_eval(self._t[nu], 3 - nu, self._c[nu], u, out)
        return out


def _chord(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    # coincident points (ties) would make s non-increasing; nudge them apart
    return s + np.arange(s.size) * 1e-6


def link_centreline(points: RidgePoints, *, options: LinkOptions = LinkOptions(),
                    psf_px: float = 0.0,
                    hidden: Callable[[np.ndarray, np.ndarray], bool] | None = None
                    ) -> Centreline | None:
    """Order, bridge, smooth and resample the filament of one frame.

    Parameters
    ----------
    points : RidgePoints
        Unordered line points of the frame (frame coordinates, px).
    options : LinkOptions
    psf_px : float
        Optical blur sigma, px, if known (adds to the curvature bias).
    hidden : callable ``(p, q) -> bool``, optional
        Whether the straight line between points `p` and `q` (each (2,), px)
        runs through pixels where points were masked (a blade edge); such
        gaps are bridged up to ``options.max_hidden_gap_px``. It must be a pure
        function: it is asked only about the joins that pass the other tests,
        at most once each.

    Returns
    -------
    Centreline or None
        None when no chain of at least ``options.min_points`` points exists
        (the frame is ``no_filament``).
    """
    chains = order_chains(points, link_px=options.link_px, max_turn_deg=options.max_turn_deg)
    xy = np.column_stack([points.x, points.y])
    chains = _bridge(xy, chains, max_gap_px=options.max_gap_px, max_turn_deg=options.max_turn_deg,
                     hidden=hidden, max_hidden_gap_px=options.max_hidden_gap_px)
    if not chains or len(chains[0]) < options.min_points:
        return None
    return _smooth(points, chains[0], options=options, psf_px=psf_px)


def link_along(points: RidgePoints, prior_x: np.ndarray, prior_y: np.ndarray, *,
               band_px: float, options: LinkOptions = LinkOptions(), psf_px: float = 0.0,
               hidden: Callable[[np.ndarray, np.ndarray], bool] | None = None
               ) -> Centreline | None:
    """Order the points by the predicted curve and smooth them (linear time).

    The fast linker of a followed filament: each point is projected on the
    prior polyline (the previous frame's stations), points are ordered by
    the arc parameter of their projection, and the curve is smoothed as in
    :func:`link_centreline`. Points are rejected when their normal deviates
    from the prior's by more than ``options.max_turn_deg``, when they lie
    farther than `band_px` from the prior, or when their offset from it
    differs by more than 1.5 px from the running median of the offsets of
    their 9 neighbours in order (noise points, a blade edge's response).
    The ordered points are cut into runs where neighbours are more than
    ``options.link_px`` apart (runs of fewer than 3 points are dropped) and
    every join of runs must pass the full linker's bridge rules. Ordering
    and runs are one compiled call (:func:`tracking._kernels._order_along`,
    twin :func:`_order_along_numpy`).

    Parameters
    ----------
    points : RidgePoints
        Unordered line points (frame coordinates, px), found near the prior.
    prior_x, prior_y : ndarray, shape (m,)
        The predicted curve, ordered, px (m >= 2).
    band_px : float
        Largest distance of a filament point from the prior, px.
    options : LinkOptions
    psf_px : float
        Optical blur sigma, px, if known (curvature bias).
    hidden : callable ``(p, q) -> bool``, optional
        As in :func:`link_centreline`: a join longer than
        ``options.max_gap_px`` is admissible, up to
        ``options.max_hidden_gap_px``, when it runs through masked pixels.

    Returns
    -------
    Centreline or None
        None when the prediction fails a check -- fewer than
        ``options.min_points`` points, a join that is too long or turns too
        much, or more than 1.6 points per pixel of arc (two parallel lines)
        -- and the caller should link the frame with :func:`link_centreline`.
    """
    if len(points) < options.min_points or prior_x.size < 2:
        return None
    f = np.ascontiguousarray  # as float64: no copy of the tracker's arrays (no lambda: ~70 ns)
    status, idx, joins = _order_along(
        f(points.x, float), f(points.y, float), f(points.nx, float), f(points.ny, float),
        f(prior_x, float), f(prior_y, float),
        float(band_px), math.sin(math.radians(options.max_turn_deg)), float(options.link_px),
        math.cos(math.radians(options.max_turn_deg)), options.min_points)
    if status or idx.size < options.min_points or not _joins_pass(joins, options, hidden):
        return None
    return _smooth(points, idx, options=options, psf_px=psf_px)


def predict_next(previous: Centreline, current: Centreline,
                 predicted: tuple[np.ndarray, np.ndarray] | None = None, *,
                 extend_px: float = 0.0) -> tuple[float, np.ndarray, np.ndarray]:
    """The next frame's centreline at constant velocity, and how well the current one was predicted.

    Each station of `current` is moved along the curve's normal by its
    displacement since `previous` (the previous curve's offset along the
    current normal, interpolated in arc length): a filament moving across
    itself at a steady speed, whatever its shape. One compiled call
    (:func:`tracking._kernels._predict_along`, twin :func:`_predict_numpy`).

    Parameters
    ----------
    previous, current : Centreline
        The centrelines of two consecutive frames.
    predicted : (ndarray, ndarray), optional
        The curve that was predicted for `current` (x, y, px).
    extend_px : float
        Length added to the predicted curve beyond both ends, along the
        end segments, px (the stations stop short of the curve's ends by up
        to a station spacing, and the ends move along the view's border).

    Returns
    -------
    error_px : float
        Largest distance of a station of `current` from `predicted` (over
        the stations that project inside its ends), px; 0 without it, inf
        for a curve of one station.
    x, y : ndarray, shape (m + 2 e,)
        The predicted curve, px (the stations of `current`, moved, and
        ``e = ceil(extend_px / 4)`` vertices beyond each end).
    """
    f = np.ascontiguousarray  # as float64, as in link_along
    qx, qy = (current.x, current.y) if predicted is None else predicted
    if min(previous.x.size, current.x.size, qx.size) < 2:  # a point: no normal
        return math.inf, f(current.x, float), f(current.y, float)
    err, x, y = _predict_along(f(previous.x, float), f(previous.y, float), f(current.x, float),
                               f(current.y, float), f(qx, float), f(qy, float), float(extend_px))
    return (float(err) if predicted is not None else 0.0), x, y


def _joins_pass(joins: np.ndarray, options: LinkOptions,
                hidden: Callable[[np.ndarray, np.ndarray], bool] | None) -> bool:
    """Whether every join of runs passes :func:`_bridge`'s rules.

    `joins`: rows ``gap_px, turn_ok, ax, ay, bx, by`` (:func:`_order_along_numpy`).
    """
    for gap, turn_ok, ax, ay, bx, by in joins.tolist():
        if not turn_ok:
            return False
        if gap > options.max_gap_px and not (
                hidden is not None and gap <= options.max_hidden_gap_px
                and hidden(np.array([ax, ay]), np.array([bx, by]))):
            return False
    return True


def _order_along_numpy(points: RidgePoints, prior_x: np.ndarray, prior_y: np.ndarray, *,
                       band_px: float, options: LinkOptions
                       ) -> tuple[int, np.ndarray, np.ndarray]:
    """NumPy twin of :func:`tracking._kernels._order_along` (the reference).

    Returns ``status`` (0 ordered, 1 too few points, 2 two lines, 3 no run),
    the ordered indices of the runs of >= 3 points, and one row ``gap_px,
    turn_ok, ax, ay, bx, by`` per join of consecutive runs.
    """
    none = (np.empty(0, dtype=np.int64), np.empty((0, 6)))
    u, d, tx, ty = _project_numpy(points.x, points.y, prior_x, prior_y)
    sin_max = math.sin(math.radians(options.max_turn_deg))  # |normal . tangent| bound
    ok = (np.abs(d) <= band_px) & (np.abs(points.nx * tx + points.ny * ty) <= sin_max)
    idx = np.flatnonzero(ok)
    idx = idx[np.argsort(u[idx], kind="stable")]
    if idx.size >= 9:
        run = np.median(np.lib.stride_tricks.sliding_window_view(
            np.pad(d[idx], 4, mode="edge"), 9), axis=1)
        idx = idx[np.abs(d[idx] - run) <= 1.5]
    if idx.size < options.min_points:
        return 1, *none
    uu = u[idx]
    if idx.size > 1.6 * (uu[-1] - uu[0]) + 4:
        return 2, *none
    xy = np.column_stack([points.x[idx], points.y[idx]])
    step = np.hypot(*np.diff(xy, axis=0).T)
    cuts = np.flatnonzero(step > options.link_px) + 1
    bounds = np.concatenate([[0], cuts, [idx.size]])
    runs = [np.arange(a, b) for a, b in zip(bounds[:-1], bounds[1:]) if b - a >= 3]
    if not runs:
        return 3, *none
    cos_max = math.cos(math.radians(options.max_turn_deg))
    joins = []
    for ra, rb in zip(runs[:-1], runs[1:]):
        pa, ta = _end_state(xy, ra, True)
        pb, tb = _end_state(xy, rb, False)
        v = pb - pa
        gap = float(np.hypot(*v))
        turn_ok = not (gap > 0 and (np.dot(v, ta) < cos_max * gap
                                    or np.dot(v, -tb) < cos_max * gap))
        joins.append([gap, float(turn_ok), *pa, *pb])
    return 0, idx[np.concatenate(runs)], np.array(joins).reshape(-1, 6)


def _predict_numpy(old_x: np.ndarray, old_y: np.ndarray, cur_x: np.ndarray, cur_y: np.ndarray,
                   pred_x: np.ndarray, pred_y: np.ndarray, extend_px: float
                   ) -> tuple[float, np.ndarray, np.ndarray]:
    """NumPy twin of :func:`tracking._kernels._predict_along` (the reference).

    Returns the largest distance (px) of the current stations from the
    curve predicted for them (over the stations that project inside its
    ends), and the next frame's curve: the current stations moved along
    the normal by their displacement since the previous frame (constant
    velocity), with vertices up to `extend_px` beyond each end along its
    end segment, at most 4 px apart.
    """
    e = math.ceil(extend_px / 4.0)
    step = extend_px * np.arange(1, e + 1) / e

    def extended(x, y):
        ends = []
        for end, inner in ((0, 1), (-1, -2)):
            t = np.array([x[end] - x[inner], y[end] - y[inner]])
            t /= max(float(np.hypot(*t)), 1e-12)
            ends.append(np.array([x[end], y[end]]) + step[:, None] * t)
        return (np.concatenate([ends[0][::-1, 0], x, ends[1][:, 0]]),
                np.concatenate([ends[0][::-1, 1], y, ends[1][:, 1]]))

    def offsets(px, py, x, y):
        arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(px), np.diff(py)))])
        u, d, _, _ = _project_numpy(x, y, px, py)
        return u, d, (u > 0.0) & (u < arc[-1]), arc

    _, d, inside, _ = offsets(pred_x, pred_y, cur_x, cur_y)
    err = float(np.abs(d[inside]).max(initial=0.0))
    u, d, inside, arc = offsets(cur_x, cur_y, old_x, old_y)
    if not inside.any():
        return err, *extended(cur_x, cur_y)
    order = np.argsort(u[inside], kind="stable")
    shift = np.interp(arc, u[inside][order], d[inside][order])
    idx = np.arange(cur_x.size)
    a, b = np.maximum(idx - 1, 0), np.minimum(idx + 1, cur_x.size - 1)
    tx, ty = cur_x[b] - cur_x[a], cur_y[b] - cur_y[a]
    tn = np.hypot(tx, ty)
    ok = tn > 0
    tn = np.where(ok, tn, 1.0)
    return err, *extended(np.where(ok, cur_x + shift * ty / tn, cur_x),
                          np.where(ok, cur_y - shift * tx / tn, cur_y))


def _nearest_vertex(x, y, px, py) -> tuple[np.ndarray, np.ndarray]:
    """Arc length at the polyline's vertices (m,) and each point's nearest vertex (n,)."""
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(px), np.diff(py)))])
    _, k = cKDTree(np.column_stack([px, py])).query(np.column_stack([x, y]))
    return arc, k.astype(np.int64)


def _project_numpy(x: np.ndarray, y: np.ndarray, px: np.ndarray, py: np.ndarray
                   ) -> tuple[np.ndarray, ...]:
    """NumPy twin of :func:`tracking._kernels._project_on_polyline` (the reference)."""
    arc, k = _nearest_vertex(x, y, px, py)
    best = None
    for j in (np.clip(k - 1, 0, px.size - 2), np.clip(k, 0, px.size - 2)):
        ex, ey = px[j + 1] - px[j], py[j + 1] - py[j]
        ln = np.maximum(np.hypot(ex, ey), 1e-12)
        t = np.clip(((x - px[j]) * ex + (y - py[j]) * ey) / (ln * ln), 0.0, 1.0)
        dist = np.hypot(x - px[j] - t * ex, y - py[j] - t * ey)
        cand = (dist, arc[j] + t * ln, (ex * (y - py[j]) - ey * (x - px[j])) / ln, ex / ln, ey / ln)
        best = cand if best is None else tuple(np.where(dist < best[0], c, b)
                                               for c, b in zip(cand, best))
    return best[1], best[2], best[3], best[4]


def _smooth(points: RidgePoints, idx: np.ndarray, *, options: LinkOptions, psf_px: float
            ) -> Centreline:
    """Spline, outliers, curvature correction and stations of the ordered points `idx`.

    One compiled call (:func:`tracking._kernels._smooth_chain`); its NumPy
    twin :func:`_smooth_numpy` is the tested reference.
    """
    c = 0.5 * (points.sigma ** 2 + psf_px ** 2) if options.curvature_correction else -1.0
    f = np.ascontiguousarray  # as float64, as in link_along
    sel, kx, ky, fx, fy, st, sx, sy, sw, ss, sd = _smooth_chain(
        f(points.x, float), f(points.y, float), f(points.width, float), f(points.strength, float),
        f(idx, np.int64), options.min_points, float(options.outlier_sd),
        float(options.knot_px), float(options.station_px), float(c))
    kept = RidgePoints(kx, ky, points.nx[sel], points.ny[sel], points.width[sel],
                       points.strength[sel], points.response[sel], points.polarity, points.sigma,
                       points.threshold)  # the kept points, moved by the curvature correction
    return Centreline(points=kept, fit_x=fx, fit_y=fy, s=st, x=sx, y=sy, width=sw, strength=ss,
                      residual_sd=float(sd), n_rejected=len(points) - sel.size)


def _smooth_numpy(points: RidgePoints, idx: np.ndarray, *, options: LinkOptions, psf_px: float
                  ) -> Centreline:
    """NumPy twin of :func:`tracking._kernels._smooth_chain` (the reference of :func:`_smooth`)."""
    xy = np.column_stack([points.x, points.y])
    span = np.ptp(xy[idx], axis=0)
    axis = 0 if span[0] >= span[1] else 1
    if xy[idx[-1], axis] < xy[idx[0], axis]:
        idx = idx[::-1]
    keep = np.ones(idx.size, dtype=bool)
    for attempt in range(3):
        sel = idx[keep]
        s = _chord(points.x[sel], points.y[sel])
        # knots placed once; later passes keep those with points either side
        knots = (_knots(s, points.x[sel], points.y[sel], options.knot_px) if attempt == 0
                 else _supported(s, knots))
        curve = _Curve(s, xy[sel], knots)
        if attempt == 2:  # fitted without the outliers of two passes
            break
        s_all = np.interp(np.arange(idx.size), np.flatnonzero(keep), s)
        # residual across the curve (the along-curve part is the parametrisation)
        res = _perp(xy[idx] - curve(s_all), curve(s_all, 1))
        sd = 1.4826 * float(np.median(np.abs(res[keep])))
        new_keep = np.abs(res) <= max(options.outlier_sd * sd, 0.5)
        if np.array_equal(new_keep, keep) or new_keep.sum() < options.min_points:
            break  # the current fit stands
        keep = new_keep
    kept = points.subset(sel)
    if options.curvature_correction:
        # a curved ridge smoothed by a Gaussian of variance S moves by S kappa / 2
        # towards its centre of curvature (S = sigma^2 + psf^2); move it back
        c = 0.5 * (points.sigma ** 2 + psf_px ** 2)
        d1, d2 = curve(s, 1), curve(s, 2)
        t2 = np.maximum(np.einsum("ij,ij->i", d1, d1), 1e-12)
        # curvature vector: the part of the second derivative normal to the tangent
        proj = np.einsum("ij,ij->i", d2, d1) / t2
        kv = (d2 - proj[:, None] * d1) / t2[:, None]
        kept = RidgePoints(kept.x - c * kv[:, 0], kept.y - c * kv[:, 1], kept.nx, kept.ny,
                           kept.width, kept.strength, kept.response, kept.polarity,
                           kept.sigma, kept.threshold)
        curve = _Curve(s, np.column_stack([kept.x, kept.y]), knots)
    # true arc length of the spline on a fine grid, then equal stations
    fine = np.linspace(s[0], s[-1], max(int((s[-1] - s[0]) * 4), 2))
    f = curve(fine)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(f, axis=0).T))])
    st = np.arange(0.0, arc[-1] + 1e-9, options.station_px)
    stations = curve(np.interp(st, arc, fine))
    # per-station width and contrast: mean over the points nearest each station
    pos = np.interp(s, fine, arc)
    bins = np.clip(np.rint(pos / options.station_px).astype(int), 0, st.size - 1)
    width = _binned_mean(kept.width, bins, st.size)
    strength = _binned_mean(kept.strength, bins, st.size)
    fit = curve(s)
    res_final = _perp(np.column_stack([kept.x, kept.y]) - fit, curve(s, 1))
    return Centreline(points=kept, fit_x=fit[:, 0], fit_y=fit[:, 1], s=st, x=stations[:, 0],
                      y=stations[:, 1], width=width, strength=strength,
                      residual_sd=1.4826 * float(np.median(np.abs(res_final))),
                      n_rejected=len(points) - sel.size)


def _perp(r: np.ndarray, tangent: np.ndarray) -> np.ndarray:
    """Component of the residuals `r` (n, 2) across the tangents (n, 2), px."""
    tn = np.hypot(tangent[:, 0], tangent[:, 1])
    return (r[:, 0] * tangent[:, 1] - r[:, 1] * tangent[:, 0]) / np.where(tn > 0, tn, 1.0)


def _binned_mean(values: np.ndarray, bins: np.ndarray, n: int) -> np.ndarray:
    """Mean of `values` per bin; empty bins take the nearest filled bin."""
    count = np.bincount(bins, minlength=n)
    total = np.bincount(bins, weights=values, minlength=n)
    filled = np.flatnonzero(count)
    out = total[filled] / count[filled]
    return np.interp(np.arange(n), filled, out) if filled.size else np.full(n, np.nan)
