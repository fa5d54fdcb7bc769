"""Vane pose per frame, smooth angle versus time, filament gap and contact times.

Model assumptions
-----------------
* A vane blade is a rigid straight bar in the image plane, from ``hub`` to
  ``tip`` along its axis and ``2 half_width`` across it, with an optional
  chamfer of the trailing tip corner (:class:`Blade`, the same outline as
  :class:`tracking.synthetic.VaneBlade`). Its pose is one angle ``theta``
  (rad) of the axis, pivot to tip, measured from the image ``+x`` axis
  towards ``+y`` (clockwise on screen, since ``y`` points down).
* The pivot is fixed in the image (the camera does not move relative to the
  traverse housing) and known from the set-up (vane TOML, see
  ``docs/tracking.md``); so is a kinematic first guess ``theta0 + omega t``
  good to a few degrees.
* The blade's two long edges are symmetric about its axis, so on every arc
  about the pivot they lie at ``theta +- asin(h / r)``; each edge crossing
  (a sub-pixel centroid of the intensity gradient along the arc) gives one
  estimate of ``theta``, with ``h`` measured from the arcs where both edges
  are clean. Edge crossings near the filament (which may run along a
  pushing edge) are left out, and the rest, hundreds per frame, are pooled
  with a median/MAD outlier rejection.
* Between frames the angle is smooth: a local quadratic in time over
  ``+-window`` frames (weighted least squares) gives ``theta(t)`` at any
  instant, which is what the gap and the contact times use.

Gap sign convention (also in :mod:`tracking.schema`): ``gap_px`` is the
signed distance from the blade outline to the filament, positive outside the
blade, negative inside it (the blade overlaps the filament in the image),
minus the filament radius ``filament_width_px / 2``; ``gap_px <= 0`` is
contact. The filament point is the *rail point* (the centreline's crossing
of the rail row ``rail_y_px``, as in ``filwind synth``'s truth) when a rail
is given, else the filament point nearest the blade. Event kinds are
``"contact_start"`` (gap falls to zero) and ``"contact_end"`` (gap rises
from zero).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from scipy.interpolate import CubicSpline, PPoly
from scipy.linalg.lapack import dgtsv

from filwind import UserError

from ._kernels import _polygon_signed_distance
from ._vane_kernels import (PASS_FLAT, PASS_LOST, PASS_NOT_VISIBLE, PASS_OK, _axis_in_view,
                            _blade_pass_t)

__all__ = ["Blade", "BladePose", "measure_blade", "fit_angle", "AngleFit", "blade_gap",
           "contact_events", "contact_state", "ContactEvent", "EVENT_KINDS"]

EVENT_KINDS = ("contact_start", "contact_end")


#: share of a blade's axis samples that must lie in the image for it to count as in view
VISIBLE_FRACTION = 0.3


@dataclass(frozen=True)
class Blade:
    """Geometry and first-guess kinematics of one vane blade (px, rad, s).

    The outline is the convex quadrilateral of :class:`tracking.synthetic.VaneBlade`:
    hub and tip corners on the *leading* side (the long side facing the
    rotation, which pushes the filament), and on the trailing side the tip
    corner is shortened by `tip_bevel_px` (a chamfered tip).

    Attributes
    ----------
    vane : int
        Vane identifier written to ``vanes.parquet``.
    pivot_x_px, pivot_y_px : float
        Rotation centre in the image, px (may lie outside the image).
    hub_px, tip_px : float
        Radii of the blade's inner and outer ends, px.
    half_width_px : float
        Half the blade width across its axis, px.
    tip_bevel_px : float
        Trailing side shorter than the leading side by this, px.
    theta0_rad : float
        Axis angle (pivot to tip, from +x towards +y) at ``t0_s``: first guess, rad.
    omega_rad_s : float
        Angular velocity, first guess, rad/s; its sign sets the leading side.
    t0_s : float
        Time of ``theta0_rad``, s.
    """

    vane: int
    pivot_x_px: float
    pivot_y_px: float
    hub_px: float
    tip_px: float
    half_width_px: float
    tip_bevel_px: float = 0.0
    theta0_rad: float = 0.0
    omega_rad_s: float = 0.0
    t0_s: float = 0.0

    def __post_init__(self) -> None:
        if not (0 <= self.hub_px < self.tip_px):
            raise UserError("need 0 <= hub_px < tip_px", field=f"vane {self.vane}",
                            value=(self.hub_px, self.tip_px))
        if not self.half_width_px > 0:
            raise UserError("must be > 0", field=f"vane {self.vane}.half_width_px",
                            value=self.half_width_px)
        if not 0 <= self.tip_bevel_px < self.tip_px - self.hub_px:
            raise UserError("must lie in [0, tip_px - hub_px)", field=f"vane {self.vane}.tip_bevel_px",
                            value=self.tip_bevel_px)

    def predict(self, t_s: float) -> float:
        """Kinematic first-guess angle at `t_s`, rad."""
        return self.theta0_rad + self.omega_rad_s * (t_s - self.t0_s)

    def corners(self, theta: float, *, grow_px: float = 0.0) -> np.ndarray:
        """Blade outline as a (4, 2) array of x, y, px, grown outwards by `grow_px`
        (shrunk when negative; mitred corners).

        Order: hub-leading, tip-leading, tip-trailing, hub-trailing.
        """
        return np.array(self._corner_points(theta, grow_px))

    def _corner_points(self, theta: float, grow_px: float = 0.0) -> list[tuple[float, float]]:
        """:meth:`corners` as four ``(x, y)`` tuples, px (what the per-frame masks need)."""
        c, s = math.cos(theta), math.sin(theta)
        px, py = self.pivot_x_px, self.pivot_y_px
        # the outline at theta = 0 about the pivot, rotated (four points: Python floats are quickest)
        return [(px + c * x - s * y, py + s * x + c * y) for x, y in self._local(grow_px)[0]]

    def _frame_outline(self, theta: float, grow_px: float, w: int, h: int
                       ) -> tuple[list[tuple[float, float]], tuple[float, float],
                                  tuple[float, float]] | None:
        """:meth:`_corner_points` and their bounding box ``(x, y)`` low and high corners, px,
        or None when the box lies wholly beyond one side of ``[0, w] x [0, h]``.

        Most blades of a frame are far out of view: their axis (hub to tip),
        padded by the largest distance of the outline's corners from it, is
        already beyond one side (the box is then too, whatever the
        rounding), and their corners are not computed.
        """
        local, pad = self._local(grow_px)
        c, s = math.cos(theta), math.sin(theta)
        px, py = self.pivot_x_px, self.pivot_y_px
        xa, xb = px + self.hub_px * c, px + self.tip_px * c
        ya, yb = py + self.hub_px * s, py + self.tip_px * s
        if (max(xa, xb) + pad < 0 or min(xa, xb) - pad > w or max(ya, yb) + pad < 0
                or min(ya, yb) - pad > h):
            return None
        outline = [(px + c * x - s * y, py + s * x + c * y) for x, y in local]
        xs, ys = zip(*outline)
        lo, hi = (min(xs), min(ys)), (max(xs), max(ys))
        if hi[0] < 0 or lo[0] > w or hi[1] < 0 or lo[1] > h:
            return None
        return outline, lo, hi

    def _local(self, grow_px: float) -> tuple[tuple[tuple[float, float], ...], float]:
        """:func:`_local_outline` of this blade and the largest distance of its corners from
        the axis segment ``[hub, tip] x {0}`` (plus 1e-6 px for rounding), px.

        Kept on the instance, not a field (looking it up in :func:`_local_outline`'s cache
        would hash all ten fields).
        """
        grow = float(grow_px)
        got = self.__dict__.setdefault("_local_outlines", {}).get(grow)
        if got is None:
            local = _local_outline(self, grow)
            pad = max(math.hypot(max(self.hub_px - x, 0.0, x - self.tip_px), y) for x, y in local)
            got = self.__dict__["_local_outlines"][grow] = (local, pad + 1e-6)
        return got

    def signed_distance(self, theta: float, x: np.ndarray, y: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Signed distance of points to the outline and the nearest outline point.

        Returns
        -------
        d : ndarray
            px, positive outside the blade, negative inside.
        bx, by : ndarray
            Nearest point of the outline, px.
        """
        poly = self.corners(theta)
        xs = np.ascontiguousarray(np.ravel(x), dtype=float)
        ys = np.ascontiguousarray(np.ravel(y), dtype=float)
        d, bx, by = np.empty(xs.size), np.empty(xs.size), np.empty(xs.size)
        _polygon_signed_distance(poly, xs, ys, d, bx, by)
        return d, bx, by

    def mask(self, theta: float, shape: tuple[int, int], *, grow_px: float,
             origin: tuple[int, int] = (0, 0), hole_px: float | None = None) -> np.ndarray:
        """Boolean image of the blade grown by `grow_px` (shrunk if negative).

        The image has `shape` (rows, columns) and its pixel (0, 0) is the
        frame pixel ``origin = (x0, y0)`` (a region of the frame). With
        `hole_px`, the pixels of the blade grown by `hole_px` are left out
        (drawn over with 0: a band along the outline).
        """
        polys = [self._corner_points(theta, grow_px)]
        if hole_px is not None:
            polys.append(self._corner_points(theta, hole_px))
        return _outline_mask(np.array(polys) * 16.0, shape, origin)

    def visible(self, theta: float, shape: tuple[int, int], *,
                min_fraction: float = VISIBLE_FRACTION) -> bool:
        """Whether at least `min_fraction` of the blade axis lies in the image.

        The axis is sampled at 32 radii from hub to tip; ``min_fraction <=
        0`` holds for any angle (NaN included).
        """
        if min_fraction <= 0:
            return True
        c, s = math.cos(theta), math.sin(theta)
        px, py, w, h = self.pivot_x_px, self.pivot_y_px, shape[1], shape[0]
        # a sample's x = px + r c and y are monotone in r: with both ends of the axis beyond
        # one side of the frame none of it is in view (most blades of a frame, at no call)
        xa, xb = px + self.hub_px * c, px + self.tip_px * c
        ya, yb = py + self.hub_px * s, py + self.tip_px * s
        if max(xa, xb) < 0 or min(xa, xb) > w - 1 or max(ya, yb) < 0 or min(ya, yb) > h - 1:
            return False
        r = _axis_samples(self.hub_px, self.tip_px)
        return _axis_in_view(px, py, c, s, r, w, h) / r.size >= min_fraction


def _outline_tables(blades: tuple[Blade, ...], grows: tuple[float, ...]
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The tables of :func:`tracking._vane_kernels._blade_outlines` for `blades` (B) and
    `grows` (G, px).

    Pivots (B, 2) and hub and tip radii (B, 2), px; :meth:`Blade._local`'s
    outlines (B, G, 4, 2) and pads (B, G), px.
    """
    pivot = np.array([(b.pivot_x_px, b.pivot_y_px) for b in blades], dtype=float).reshape(-1, 2)
    ends = np.array([(b.hub_px, b.tip_px) for b in blades], dtype=float).reshape(-1, 2)
    local = np.array([[b._local(g)[0] for g in grows] for b in blades],
                     dtype=float).reshape(-1, len(grows), 4, 2)
    pad = np.array([[b._local(g)[1] for g in grows] for b in blades],
                   dtype=float).reshape(-1, len(grows))
    return pivot, ends, local, pad


def _outline_mask(polys16: np.ndarray, shape: tuple[int, int], origin: tuple[int, int]
                  ) -> np.ndarray:
    """Boolean image of a convex outline, less a convex hole.

    `polys16` (1 or 2, 4, 2) holds the outline and optionally the hole,
    frame px times 16 (so that the vertices in the image are ``rint(polys16
    - 16 origin)``, the same as ``rint(16 (poly - origin))``: scaling by 16
    is exact). The image has `shape` (rows, columns) and its pixel (0, 0)
    is the frame pixel ``origin = (x0, y0)``; drawn by :func:`_fill_outline`.
    """
    m = np.zeros(shape, dtype=np.uint8)
    _fill_outline(m, np.rint(polys16 - np.array((16.0 * origin[0], 16.0 * origin[1])))
                  .astype(np.int32))
    return m.view(bool)


def _fill_outline(m: np.ndarray, v: np.ndarray) -> None:
    """Draw the outline ``v[0]`` with 1 and the hole ``v[1]`` (if any) with 0 into `m`.

    `m` (h, w) uint8; `v` (1 or 2, 4, 2) int32 vertices in pixels times 16:
    pixels are drawn at 1/16 px precision (``cv2.fillConvexPoly``,
    8-connected), the hole over the outline.
    """
    # positional lineType and shift: OpenCV parses keywords by name per call (~0.2 us each)
    cv2.fillConvexPoly(m, v[0], 1, cv2.LINE_8, 4)
    if len(v) > 1:
        cv2.fillConvexPoly(m, v[1], 0, cv2.LINE_8, 4)


@lru_cache(maxsize=256)
def _local_outline(blade: Blade, grow_px: float) -> tuple[tuple[float, float], ...]:
    """The outline of `blade` at angle 0 about a pivot at the origin, grown by `grow_px`.

    Four ``(x, y)`` corners, px, in the order of :meth:`Blade.corners`,
    which rotates them (cached per blade and growth).
    """
    n = 1.0 if blade.omega_rad_s >= 0 else -1.0  # unit normal (0, n) of the axis (1, 0)
    h = blade.half_width_px
    poly = np.array([[blade.hub_px, n * h], [blade.tip_px, n * h],
                     [blade.tip_px - blade.tip_bevel_px, -n * h], [blade.hub_px, -n * h]])
    if grow_px:
        poly = _offset_convex(poly, grow_px)
    return tuple((float(x), float(y)) for x, y in poly)


@lru_cache(maxsize=64)
def _axis_samples(hub_px: float, tip_px: float) -> np.ndarray:
    """32 radii from hub to tip, px (read-only, cached)."""
    r = np.linspace(hub_px, tip_px, 32)
    r.flags.writeable = False
    return r


@lru_cache(maxsize=64)
def _coarse_grid(blade: Blade, span: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``r, steps, sides`` of :func:`tracking._tracker._coarse_angle` for `blade` and `span`
    (rad): 24 radii from ``hub + 2`` to ``tip - bevel - 2`` px, the candidate angles' offsets
    from the guess (every half a half width at the tip over ``+-span``, rad) and the lines'
    offsets from the axis (``0, +-(2 h + 3)``, px). Read-only arrays (cached).
    """
    r = np.linspace(blade.hub_px + 2, blade.tip_px - blade.tip_bevel_px - 2, 24)
    steps = np.arange(-span, span + 1e-12, 0.5 * blade.half_width_px / blade.tip_px)
    off = 2.0 * blade.half_width_px + 3.0
    out = (r, steps, np.array((0.0, off, -off)))
    for arr in out:
        arr.flags.writeable = False
    return out


def _axis_in_view_numpy(px: float, py: float, c: float, s: float, r: np.ndarray, w: int,
                        h: int) -> int:
    """How many points ``(px + r c, py + r s)`` (`r` (n,), px) lie in ``[0, w-1] x [0, h-1]``.

    NumPy twin of :func:`tracking._vane_kernels._axis_in_view`.
    """
    x = px + r * c
    y = py + r * s
    return int(np.count_nonzero((x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)))


def _signed_distance_numpy(poly: np.ndarray, x: np.ndarray, y: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """NumPy twin of :func:`tracking._kernels._polygon_signed_distance` (the reference)."""
    q = np.column_stack([np.ravel(x), np.ravel(y)]).astype(float)
    best = np.full(q.shape[0], np.inf)
    near = np.zeros_like(q)
    inside = np.ones(q.shape[0], dtype=bool)
    orient = np.sign(_cross(poly[1] - poly[0], poly[2] - poly[1]))
    for a, b in zip(poly, np.roll(poly, -1, axis=0)):
        e = b - a
        u = np.clip(((q - a) @ e) / (e @ e), 0.0, 1.0)
        foot = a + u[:, None] * e
        dist = np.hypot(*(q - foot).T)
        closer = dist < best
        best = np.where(closer, dist, best)
        near[closer] = foot[closer]
        inside &= orient * _cross(e, q - a) > 0
    d = np.where(inside, -best, best)
    return d, near[:, 0], near[:, 1]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _offset_convex(poly: np.ndarray, grow: float) -> np.ndarray:
    """Convex polygon with every edge moved outwards by `grow` (mitred corners)."""
    orient = np.sign(_cross(poly[1] - poly[0], poly[2] - poly[1]))
    e = np.roll(poly, -1, axis=0) - poly
    e /= np.hypot(e[:, 0], e[:, 1])[:, None]
    out_n = orient * np.column_stack([e[:, 1], -e[:, 0]])  # outward normal of edge i
    prev_n = np.roll(out_n, 1, axis=0)
    bis = out_n + prev_n
    scale = grow / np.maximum(np.einsum("ij,ij->i", bis, out_n), 1e-6)
    return poly + bis * scale[:, None]


@dataclass(frozen=True)
class BladePose:
    """One frame's measured blade angle.

    Attributes
    ----------
    theta_rad, theta_err_rad : float
        Axis angle and its standard error (from the scatter over arcs), rad;
        NaN when not measured.
    contrast : float
        Blade level minus background, counts (signed).
    n_arcs : int
        Arcs used (after outlier rejection).
    status : str
        ``"ok"``, ``"not_visible"`` or ``"lost"`` (too few arcs with edges).
    """

    theta_rad: float
    theta_err_rad: float
    contrast: float
    n_arcs: int
    status: str


def _edge_centroids(grad: np.ndarray, u: np.ndarray, side: np.ndarray, half_px: float
                    ) -> np.ndarray:
    """Per row, the centroid of `grad` (>= 0) around its maximum where `side` holds."""
    g = np.where(side[None, :], grad, -np.inf)
    k = np.argmax(g, axis=1)
    du = u[1] - u[0]
    nwin = int(math.ceil(half_px / du))
    offs = np.arange(-nwin, nwin + 1)
    idx = np.clip(k[:, None] + offs[None, :], 0, u.size - 1)
    rows = np.arange(grad.shape[0])[:, None]
    w = grad[rows, idx]
    w = np.where(side[idx], w, 0.0)
    # subtract the window's floor so the tails do not pull the centroid
    w = np.maximum(w - np.min(w, axis=1, keepdims=True), 0.0)
    tot = w.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(tot > 0, (w * u[idx]).sum(axis=1) / tot, np.nan)


#: spacing of the bilinear samples along an arc, px. At the pixel pitch: closer samples
#: repeat the interpolant, whose gradient is constant inside a pixel and jumps at its
#: borders, so that the edge's gradient centroid leans to pixel borders (0.25 px gave
#: 0.0083 deg of angle RMS on 16 blade crossings where 1 px gives 0.0054 deg, at a
#: quarter of the samples; contact times the same, BENCHMARKS "Eighth round")
ARC_SAMPLE_PX = 1.0


@lru_cache(maxsize=16)
def _arc_grid(hub_px: float, end_px: float, half_px: float, reach_px: float, step_px: float
              ) -> tuple[np.ndarray, ...]:
    """Arcs on which a blade's edges are located, in the blade's frame.

    Radii (n,) every `step_px` from ``hub + 3`` to ``end - 3`` px (and beyond
    twice the half width: near the pivot the edges are not on one arc), arc
    positions u (m,) every :data:`ARC_SAMPLE_PX` over ``+-reach_px``, and ``r cos(u / r)``,
    ``r sin(u / r)`` (n, m), px. Read-only arrays (cached).
    """
    radii = np.arange(hub_px + 3.0, end_px - 3.0 + 1e-9, step_px)
    radii = radii[radii > 2.0 * half_px]
    u = np.arange(-reach_px, reach_px + 1e-9, ARC_SAMPLE_PX)
    a = u[None, :] / radii[:, None]
    out = (radii, u, radii[:, None] * np.cos(a), radii[:, None] * np.sin(a))
    for arr in out:
        arr.flags.writeable = False
    return out


def _edge_centroids_numpy(prof: np.ndarray, u: np.ndarray, sign: float, half_px: float
                          ) -> tuple[np.ndarray, np.ndarray]:
    """NumPy twin of :func:`tracking._vane_kernels._edge_centroids_t` (the reference).

    Edge positions on the ``u > 0`` and ``u < 0`` sides of every arc, px:
    `prof` (n, m) float32 profiles at arc positions `u` (m,), `sign` -1 for a
    bright blade; returns two (n,) arrays.
    """
    grad = np.gradient(prof, u, axis=1) * sign
    return _edge_centroids(grad, u, u > 0, half_px), _edge_centroids(-grad, u, u < 0, half_px)


def measure_blade(image: np.ndarray, blade: Blade, theta_guess: float, *,
                  search_px: float = 6.0, arc_step_px: float = 1.0,
                  avoid: tuple[np.ndarray, np.ndarray] | None = None,
                  avoid_px: float = 6.0, refine: bool = True,
                  visible: bool | None = None) -> BladePose:
    """Blade angle in one frame from the two long edges on arcs about the pivot.

    Parameters
    ----------
    image : ndarray, shape (h, w)
        Grey frame, counts.
    blade : Blade
    theta_guess : float
        Angle to search around, rad (previous frame or kinematic guess).
    search_px : float
        How far (arc length at each radius, px) an edge may lie beyond the
        guessed outline.
    arc_step_px : float
        Radial spacing of the arcs, px.
    avoid : (x, y) arrays, optional
        Points (the filament) whose neighbourhood spoils an arc: arcs whose
        sampled window passes within `avoid_px` of one are not used (unless
        fewer than eight would remain).
    avoid_px : float
    refine : bool
        Measure twice, the second time about the first result (for a guess
        that may be off by more than a pixel at the tip); a guess
        extrapolated from the last two frames needs one pass.
    visible : bool, optional
        ``blade.visible(theta_guess, image.shape)`` when the caller has it
        (the tracker, for all blades in one call); else computed here.

    Returns
    -------
    BladePose
    """
    return _measure_blade(_COMPILED, image, blade, theta_guess, search_px=search_px,
                          arc_step_px=arc_step_px, avoid=avoid, avoid_px=avoid_px, refine=refine,
                          visible=visible)


def _measure_blade(blade_pass: Callable, image: np.ndarray, blade: Blade, theta_guess: float, *,
                   search_px: float, arc_step_px: float,
                   avoid: tuple[np.ndarray, np.ndarray] | None, avoid_px: float,
                   refine: bool, visible: bool | None = None) -> BladePose:
    """:func:`measure_blade` with its passes computed by `blade_pass` (:data:`_COMPILED` or
    :data:`_NUMPY`, called as :func:`_blade_pass_numpy`; the tests compare both)."""
    if not (blade.visible(theta_guess, image.shape) if visible is None else visible):
        return _POSE_NOT_VISIBLE
    h = blade.half_width_px
    reach = h + search_px + 4.0
    grid = _arc_grid(blade.hub_px, blade.tip_px - blade.tip_bevel_px, h, reach, arc_step_px)
    # the avoid points about the pivot and their polar angle (their radius: the measure step's)
    dx, dy, aphi = _NO_POINTS, _NO_POINTS, _NO_POINTS
    if avoid is not None and len(avoid[0]):
        dx = np.asarray(avoid[0], dtype=float) - blade.pivot_x_px
        dy = np.asarray(avoid[1], dtype=float) - blade.pivot_y_px
        aphi = np.arctan2(dy, dx)
    theta = theta_guess
    pose = _POSE_LOST
    out = np.empty(4)
    px, py = blade.pivot_x_px, blade.pivot_y_px
    for _ in range(2 if refine else 1):
        code = blade_pass(image, px, py, theta, *grid, dx, dy, aphi, h, search_px, reach,
                          avoid_px, arc_step_px, out)
        if code == PASS_NOT_VISIBLE:
            return _POSE_NOT_VISIBLE
        if code == PASS_FLAT:  # no contrast: the previous pass stands
            return pose
        if code == PASS_LOST:
            return BladePose(math.nan, math.nan, float(out[2]), int(out[3]), "lost")
        theta = float(out[0])
        pose = BladePose(theta, float(out[1]), float(out[2]), int(out[3]), "ok")
    return pose


_NO_POINTS = np.zeros(0)
_NO_POINTS.flags.writeable = False
#: the poses without a measurement (frozen: shared rather than built per call)
_POSE_NOT_VISIBLE = BladePose(math.nan, math.nan, math.nan, 0, "not_visible")
_POSE_LOST = BladePose(math.nan, math.nan, math.nan, 0, "lost")


def _blade_pass_numpy(image: np.ndarray, px: float, py: float, theta: float, radii: np.ndarray,
                      u: np.ndarray, rc: np.ndarray, rs: np.ndarray, dx: np.ndarray,
                      dy: np.ndarray, aphi: np.ndarray, half_width: float, search_px: float,
                      reach: float, avoid_px: float, arc_step_px: float, out: np.ndarray) -> int:
    """One pass of :func:`measure_blade` about `theta`, in NumPy (the reference of
    :func:`tracking._vane_kernels._blade_pass_t`): :func:`_arc_samples_numpy`, then
    :func:`_scan_pool_numpy`.

    Parameters
    ----------
    image : ndarray, shape (h, w)
        Frame, counts.
    px, py : float
        The blade's pivot, px.
    theta : float
        Axis angle about which the arcs are laid, rad.
    radii, u, rc, rs : ndarray
        The arcs of :func:`_arc_grid`.
    dx, dy, aphi : ndarray, shape (p,)
        Position (px) and polar angle (rad) about the pivot of the points
        whose neighbourhood spoils an edge window (may be empty).
    half_width, search_px, reach, avoid_px, arc_step_px : float
        Blade half width, search range beyond the outline, arc half length,
        avoid radius, arc spacing, px.
    out : ndarray, shape (4,), output
        ``theta, theta_err`` (rad), ``contrast`` (counts), ``n`` (estimates
        used): all four with ``PASS_OK``; ``contrast`` with ``PASS_FLAT`` and
        ``PASS_LOST``, and ``n`` (estimates found) with ``PASS_LOST``.

    Returns
    -------
    int
        ``PASS_OK``; ``PASS_NOT_VISIBLE`` (fewer than 8 arcs wholly inside
        ``[1, w - 2] x [1, h - 2]``); ``PASS_FLAT`` (zero contrast);
        ``PASS_LOST`` (fewer than 8 edge estimates).
    """
    got = _arc_samples_numpy(image, px, py, theta, radii, rc, rs)
    if got is None:
        return PASS_NOT_VISIBLE
    prof, r = got
    return _scan_pool_numpy(prof, u, r, dx, dy, aphi, theta, half_width, search_px, reach,
                            avoid_px, arc_step_px, out)


def _scan_pool_numpy(prof: np.ndarray, u: np.ndarray, r: np.ndarray, dx: np.ndarray,
                     dy: np.ndarray, aphi: np.ndarray, theta: float, half_width: float,
                     search_px: float, reach: float, avoid_px: float, arc_step_px: float,
                     out: np.ndarray) -> int:
    """The edges and the angle of a pass from its samples: :func:`_edge_scan_numpy`, then
    :func:`_pool_edges_numpy`.

    Twin of :func:`tracking._vane_kernels._scan_pool` (which takes `prof`
    transposed). `prof` (k, m), `u` (m,), `r` (k,) as
    :func:`_edge_scan_numpy`; `dx`, `dy`, `aphi` (p,) the avoid points
    about the pivot (px; their radius ``numpy.hypot(dx, dy)``) and their
    polar angle (rad);
    `theta` the pass's axis angle, rad; writes `out` and returns the status
    as :func:`_blade_pass_numpy`.
    """
    z = np.exp(1j * (aphi - theta))
    wrapped = np.arctan2(z.imag, z.real)  # numpy.angle; times r: arc length from the axis
    up, un = np.empty(r.size), np.empty(r.size)
    clean_pos, clean_neg = np.empty(r.size, dtype=bool), np.empty(r.size, dtype=bool)
    contrast, hh = _edge_scan_numpy(prof, u, r, np.hypot(dx, dy), wrapped, half_width,
                                    search_px, reach, avoid_px, up, un, clean_pos, clean_neg)
    out[2] = contrast
    if contrast == 0:
        return PASS_FLAT
    # the u > 0 edge lies at theta + asin(h / r)
    off = np.arcsin(np.clip(hh / r, -1.0, 1.0))
    return _pool_edges_numpy(theta, r, up, un, off, clean_pos, clean_neg, arc_step_px, out)


def _arc_samples_numpy(image: np.ndarray, px: float, py: float, theta: float, radii: np.ndarray,
                       rc: np.ndarray, rs: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Bilinear samples (float32 (k, m), :func:`_bilinear_numpy`) of the arcs wholly inside
    the frame and their radii (k,); None for fewer than 8 such arcs."""
    mx, my, inside = _arc_maps_numpy(px, py, theta, rc, rs, image.shape[1], image.shape[0])
    if inside.sum() < 8:
        return None
    return _bilinear_numpy(image, mx[inside], my[inside]), radii[inside]


def _bilinear_numpy(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples (float32, the shape of `x`) of `image` (h, w) at ``(x, y)`` (float32, px).

    NumPy twin of :func:`tracking._vane_kernels._bilinear`, which fuses each
    product and sum below into one rounding: the pixels converted to
    float32, ``v0 = p00 + fx (p01 - p00)``, ``v1 = p10 + fx (p11 - p10)``,
    ``v0 + fy (v1 - v0)`` in float32 with ``fx = x - floor(x)`` (exact).
    Positions in ``[0, w - 2] x [0, h - 2]``.
    """
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    ix, iy = x0.astype(np.intp), y0.astype(np.intp)
    p00, p01 = image[iy, ix].astype(np.float32), image[iy, ix + 1].astype(np.float32)
    p10, p11 = image[iy + 1, ix].astype(np.float32), image[iy + 1, ix + 1].astype(np.float32)
    v0 = p00 + fx * (p01 - p00)
    v1 = p10 + fx * (p11 - p10)
    return v0 + fy * (v1 - v0)


def _arc_maps_numpy(px: float, py: float, theta: float, rc: np.ndarray, rs: np.ndarray, w: int,
                    h: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample positions (float32 (n, m), px) of the arcs at `theta` and which arcs lie inside.

    NumPy twin of :func:`tracking._vane_kernels._arc_maps`: an arc is
    inside (bool (n,)) when all its samples lie in ``[1, w - 2] x [1, h - 2]``.
    """
    # r cos(theta + u / r) and r sin(theta + u / r) by the angle-sum rule
    ct, st = math.cos(theta), math.sin(theta)
    mx = (px + (ct * rc - st * rs)).astype(np.float32)
    my = (py + (st * rc + ct * rs)).astype(np.float32)
    inside = ((mx >= 1) & (mx <= w - 2) & (my >= 1) & (my <= h - 2)).all(axis=1)
    return mx, my, inside


def _edge_scan_numpy(prof: np.ndarray, u: np.ndarray, r: np.ndarray, ar: np.ndarray,
                     wrapped: np.ndarray, half_width: float, search_px: float, reach: float,
                     avoid_px: float, up: np.ndarray, un: np.ndarray, clean_pos: np.ndarray,
                     clean_neg: np.ndarray) -> tuple[float, float]:
    """Contrast, clean edge windows, edge crossings and half width of one pass.

    NumPy twin of :func:`tracking._vane_kernels._edge_scan`.

    Parameters
    ----------
    prof : float32 ndarray, shape (k, m)
        Samples of k arcs of radii `r` (k,, increasing) at arc positions `u` (m,), counts, px.
    ar, wrapped : ndarray, shape (p,)
        Avoid points: radius about the pivot (px) and angle from the axis
        wrapped to ``(-pi, pi]`` (rad).
    half_width, search_px, reach, avoid_px : float
        Blade half width, search range, arc half length, avoid radius, px.
    up, un : ndarray, shape (k,), output
        Edge crossings on the ``u > 0`` and ``u < 0`` sides, px (NaN: none);
        written unless the contrast is 0.
    clean_pos, clean_neg : bool ndarray, shape (k,), output
        Whether the ``u > 0`` (``u < 0``) edge window of an arc stays
        `avoid_px` clear of every avoid point.

    Returns
    -------
    contrast : float
        Median of the centre columns minus median of the outer ones (their
        float32 difference), counts.
    hh : float
        Half width (px) from the arcs with both edges clean (median of
        ``r sin((up - un) / 2r)``, at least 8 arcs), else `half_width`.
    """
    clean_pos[:], clean_neg[:] = _avoid_numpy(r, ar, wrapped, reach, avoid_px)
    centre = np.abs(u) <= 0.5 * half_width
    outer = np.abs(u) >= half_width + 0.5 * search_px + 2.0
    contrast = float(np.median(prof[:, centre]) - np.median(prof[:, outer]))
    if contrast == 0:
        return contrast, half_width
    # edge on the u > 0 side: intensity falls outward for a bright blade
    up[:], un[:] = _edge_centroids_numpy(prof, u, -math.copysign(1.0, contrast), 2.0)
    both = np.isfinite(up) & np.isfinite(un) & (up - un > half_width) & clean_pos & clean_neg
    if both.sum() < 8:
        return contrast, half_width
    # the single-edge estimates then need no nominal geometry
    return contrast, float(np.median(r[both] * np.sin(0.5 * (up[both] - un[both]) / r[both])))


def _avoid_numpy(r: np.ndarray, ar: np.ndarray, wrapped: np.ndarray, reach: float,
                 avoid_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Which edge windows (u > 0, u < 0) of the arcs of radii `r` (increasing) pass near a point.

    NumPy twin of :func:`tracking._vane_kernels._avoid_test`; two bool (k,)
    arrays, False where a point (radius `ar`, angle `wrapped` from the axis)
    lies within `avoid_px` radially of the arc and its arc length is within
    `avoid_px` of the window ``[0, reach]`` (``[-reach, 0]``).
    """
    if not ar.size:
        return np.ones(r.size, dtype=bool), np.ones(r.size, dtype=bool)
    # points that cannot be near any arc window (float products and
    # differences are monotonic, so the tests below would all fail)
    r_lo, r_hi = float(r[0]), float(r[-1])
    may = ((np.abs(wrapped) * r_lo <= reach + avoid_px) & (ar - r_hi <= avoid_px)
           & (r_lo - ar <= avoid_px))
    ar, wrapped = ar[may], wrapped[may]
    au = wrapped[None, :] * r[:, None]  # arc length
    near_r = np.abs(ar[None, :] - r[:, None]) <= avoid_px
    clean_pos = ~(near_r & (au >= -avoid_px) & (au <= reach + avoid_px)).any(axis=1)
    clean_neg = ~(near_r & (au <= avoid_px) & (au >= -reach - avoid_px)).any(axis=1)
    return clean_pos, clean_neg


def _pool_edges_numpy(theta: float, r: np.ndarray, up: np.ndarray, un: np.ndarray,
                      off: np.ndarray, clean_pos: np.ndarray, clean_neg: np.ndarray,
                      arc_step_px: float, out: np.ndarray) -> int:
    """Angle from the clean edge crossings, pooled with a 4-MAD rejection.

    NumPy twin of :func:`tracking._vane_kernels._pool_edges`: one estimate
    ``theta + up / r - off`` (``theta + un / r + off``) per finite clean edge
    (``off = asin(h / r)``, (k,)), the median and MAD, the mean of those
    within ``max(4 MAD, 1e-9)`` of the median and its standard error (one
    independent edge per ~2 px). Writes `out` as :func:`_blade_pass_numpy` and
    returns ``PASS_OK`` or ``PASS_LOST``.
    """
    est_pos = theta + up / r - off
    est_neg = theta + un / r + off
    e = np.concatenate([est_pos[np.isfinite(est_pos) & clean_pos],
                        est_neg[np.isfinite(est_neg) & clean_neg]])
    out[3] = e.size
    if e.size < 8:
        return PASS_LOST
    med = float(np.median(e))
    mad = 1.4826 * float(np.median(np.abs(e - med)))
    e = e[np.abs(e - med) <= max(4.0 * mad, 1e-9)]
    # neighbouring arcs share pixels: count independent edges at one per ~2 px
    n_eff = max(e.size * min(arc_step_px / 2.0, 1.0), 1.0)
    out[0] = float(np.mean(e))
    out[1] = float(np.std(e, ddof=1) / math.sqrt(n_eff)) if e.size > 1 else math.nan
    out[3] = e.size
    return PASS_OK


#: the measurement passes: compiled (what :func:`measure_blade` runs) and its NumPy reference
_COMPILED, _NUMPY = _blade_pass_t, _blade_pass_numpy


@dataclass(frozen=True)
class AngleFit:
    """Smooth angle of one vane versus time (local weighted quadratic).

    Attributes
    ----------
    t_s, theta_rad, theta_err_rad : ndarray, shape (n,)
        The measured frames used (finite angles only).
    window_s : float
        Half width of the local fit, s.
    """

    t_s: np.ndarray
    theta_rad: np.ndarray
    theta_err_rad: np.ndarray
    window_s: float

    def __post_init__(self) -> None:
        # sorted times (the usual case): each evaluation looks only at the
        # frames near t instead of all of them (the same frames are selected)
        t = np.asarray(self.t_s, dtype=float)
        object.__setattr__(self, "_sorted", bool(t.size < 2 or np.all(np.diff(t) >= 0)))

    def __call__(self, t: float) -> tuple[float, float, float]:
        """``theta(t)``, ``dtheta/dt`` and the standard error of ``theta(t)``."""
        t_s, th_s, er_s = self.t_s, self.theta_rad, self.theta_err_rad
        if self._sorted and t_s.size and math.isfinite(t):
            slack = 1e-6 * self.window_s + 1e-12 * abs(t)
            lo = int(np.searchsorted(t_s, t - self.window_s - slack, "left"))
            hi = int(np.searchsorted(t_s, t + self.window_s + slack, "right"))
            t_s, th_s, er_s = t_s[lo:hi], th_s[lo:hi], er_s[lo:hi]
        sel = np.abs(t_s - t) <= self.window_s
        n = int(sel.sum())
        if n == 0:
            return math.nan, math.nan, math.nan
        deg = min(2, n - 1)
        tau = (t_s[sel] - t) / self.window_s
        w = 1.0 / np.maximum(er_s[sel], 1e-9)
        A = np.vander(tau, deg + 1, increasing=True)
        coef, *_ = np.linalg.lstsq(A * w[:, None], th_s[sel] * w, rcond=None)
        cov = np.linalg.pinv((A * w[:, None]).T @ (A * w[:, None]))
        dof = n - deg - 1
        if dof > 0:  # scale by the observed scatter when it exceeds the stated errors
            chi2 = float(np.sum(((A @ coef - th_s[sel]) * w) ** 2)) / dof
            cov = cov * max(chi2, 1.0)
        slope = coef[1] / self.window_s if deg >= 1 else 0.0
        return float(coef[0]), float(slope), float(math.sqrt(max(cov[0, 0], 0.0)))


def fit_angle(t_s: np.ndarray, theta_rad: np.ndarray, theta_err_rad: np.ndarray, *,
              window_s: float) -> AngleFit:
    """Build the smooth angle of one vane from per-frame measurements.

    Angles are unwrapped first; non-finite measurements are dropped.
    """
    t = np.asarray(t_s, dtype=float)
    th = np.asarray(theta_rad, dtype=float)
    er = np.asarray(theta_err_rad, dtype=float)
    ok = np.isfinite(th) & np.isfinite(t)
    er = np.where(np.isfinite(er) & (er > 0), er, np.nanmedian(er[ok]) if ok.any() else 1.0)
    return AngleFit(t[ok], np.unwrap(th[ok]), er[ok], float(window_s))


def blade_gap(blade: Blade, theta: float, s: np.ndarray, x: np.ndarray, y: np.ndarray, *,
              radius_px: float, rail_y_px: float | None = None,
              rail_extrapolate_px: float = 6.0) -> tuple[float, float, float]:
    """Gap between the blade outline and the filament, given by its stations.

    Without a rail the gap is taken from the filament point nearest the
    blade; the stations are interpolated with a cubic spline in arc length and
    the minimum is refined at 0.05 px spacing, so the gap does not step with
    the station spacing. With a rail (the image row along which the vanes
    guide the filament) the gap is taken at the *rail point*, where the
    spline crosses ``y = rail_y_px`` (the crossing nearest the blade): a
    filament leg that only overlaps a blade in projection then cannot fake a
    contact.

    Parameters
    ----------
    blade : Blade
    theta : float
        Blade angle, rad.
    s, x, y : ndarray, shape (m,)
        Filament stations: arc length and position, px.
    radius_px : float
        Filament radius, px (subtracted: contact is surface touching).
    rail_y_px : float, optional
        Rail row, px.
    rail_extrapolate_px : float
        When the detected filament stops short of the rail (the apex next to
        a blade edge is masked), its end tangent is extended to the rail if
        the end lies within this many rows of it. For an apex bent over a
        length ``rho`` between legs of slopes ``s1, s2`` this misses the rail
        point by about ``rho |s2 - s1| / 2`` px.

    Returns
    -------
    gap_px : float
        ``signed distance - radius_px`` (NaN without stations or rail crossing).
    x_px, y_px : float
        Blade outline point nearest the filament (rail) point.
    """
    if len(x) < 4 or not math.isfinite(theta):
        return (math.nan, math.nan, math.nan)
    return _blade_gap_splines(blade, theta, s, x, y, _gap_splines(s, x, y, rail_y_px),
                              radius_px=radius_px, rail_y_px=rail_y_px,
                              rail_extrapolate_px=rail_extrapolate_px)


def _gap_splines(s: np.ndarray, x: np.ndarray, y: np.ndarray, rail_y_px: float | None
                 ) -> tuple[PPoly, np.ndarray | None]:
    """The filament spline of :func:`blade_gap` and its rail crossings (shared by all blades)."""
    cs = _cubic_spline(s, np.column_stack([x, y]))
    roots = None
    if rail_y_px is not None:
        roots = _cubic_spline(s, y - rail_y_px).solve(0.0, extrapolate=False)
        roots = roots[np.isfinite(roots)]
    return cs, roots


def _cubic_spline(x: np.ndarray, y: np.ndarray) -> PPoly:
    """``scipy.interpolate.CubicSpline(x, y)`` (not-a-knot), equal to it bit for bit.

    For float64 `x` (n,) strictly increasing, ``n >= 4``, and finite float64
    `y` (n,) or (n, k): SciPy's arithmetic in SciPy's order (its tridiagonal
    system for the slopes, solved by the same LAPACK ``dgtsv``, then its
    Hermite coefficients) without its input handling, which costs ~0.1 ms
    per call here; any other input goes to ``CubicSpline`` itself (its
    special cases and errors).
    """
    dx = np.diff(x)
    if not (x.size >= 4 and x.dtype == y.dtype == np.float64 and np.all(dx > 0)
            and np.isfinite(x).all() and np.isfinite(y).all()):
        return CubicSpline(x, y)
    n = x.size
    dxr = dx.reshape([dx.shape[0]] + [1] * (y.ndim - 1))
    slope = np.diff(y, axis=0) / dxr
    A = np.zeros((3, n))  # banded: upper, main and lower diagonals
    b = np.empty((n,) + y.shape[1:], dtype=y.dtype)
    A[1, 1:-1] = 2 * (dx[:-1] + dx[1:])
    A[0, 2:] = dx[:-1]
    A[-1, :-2] = dx[1:]
    b[1:-1] = 3 * (dxr[1:] * slope[:-1] + dxr[:-1] * slope[1:])
    A[1, 0] = dx[1]  # not-a-knot at both ends
    A[0, 1] = x[2] - x[0]
    d = x[2] - x[0]
    b[0] = ((dxr[0] + 2*d) * dxr[1] * slope[0] + dxr[0]**2 * slope[1]) / d
    A[1, -1] = dx[-2]
    A[-1, -2] = x[-1] - x[-3]
    d = x[-1] - x[-3]
    b[-1] = ((dxr[-1]**2*slope[-2] + (2*d + dxr[-1])*dxr[-2]*slope[-1]) / d)
    *_, m, info = dgtsv(A[2, :-1], A[1, :], A[0, 1:], b.reshape(n, -1), True, True, True, True)
    if info:
        return CubicSpline(x, y)
    m = m.reshape(b.shape)  # the slopes at the knots
    t = (m[:-1] + m[1:] - 2 * slope) / dxr
    return PPoly.construct_fast(np.stack((t / dxr, (slope - m[:-1]) / dxr - t, m[:-1], y[:-1])),
                                x, extrapolate=True)


def _blade_gap_splines(blade: Blade, theta: float, s: np.ndarray, x: np.ndarray, y: np.ndarray,
                       splines: tuple[PPoly, np.ndarray | None], *, radius_px: float,
                       rail_y_px: float | None, rail_extrapolate_px: float = 6.0
                       ) -> tuple[float, float, float]:
    """:func:`blade_gap` from the frame's precomputed :func:`_gap_splines` (``len(x) >= 4``)."""
    nan3 = (math.nan, math.nan, math.nan)
    cs, roots = splines
    if rail_y_px is not None:
        if roots.size:
            fx, fy = cs(roots).T
        else:  # an end within `rail_extrapolate_px` of the rail: extend its tangent
            ends = []
            for k, sign in ((0, -1.0), (len(s) - 1, 1.0)):
                tx, ty = cs(s[k], 1)
                dy = rail_y_px - y[k]
                if abs(dy) <= rail_extrapolate_px and ty * dy * sign > 0:
                    ends.append((x[k] + tx / ty * dy, rail_y_px))
            if not ends:
                return nan3
            fx, fy = np.array(ends, dtype=float).T
    else:
        d, _, _ = blade.signed_distance(theta, x, y)
        k = int(np.argmin(d))
        fine = np.arange(s[max(k - 1, 0)], s[min(k + 1, len(s) - 1)] + 1e-9, 0.05)
        fx, fy = cs(fine).T
    d, bx, by = blade.signed_distance(theta, fx, fy)
    k = int(np.argmin(d))
    return float(d[k] - radius_px), float(bx[k]), float(by[k])


@dataclass(frozen=True)
class ContactEvent:
    """A contact transition of one vane: kind, time and its standard error (s)."""

    vane: int
    kind: str
    t_s: float
    t_err_s: float


def _zero_of_fit(t: np.ndarray, g: np.ndarray, ge: np.ndarray, t_mid: float, dt: float, *,
                 deg: int, level: float = 0.0, level_err: float = 0.0
                 ) -> tuple[float, float] | None:
    """Crossing of a weighted polynomial fit of ``g(t)`` with `level` near `t_mid`, in units of `dt`.

    Returns the root and its standard error ``sqrt(var g(t*) + level_err^2) /
    |g'(t*)|`` (the covariance scaled by the residual scatter when that
    exceeds the stated errors), or None without a root within 1.5 `dt` of
    `t_mid`.
    """
    tau = (t - t_mid) / dt
    w = 1.0 / ge
    A = np.vander(tau, deg + 1, increasing=True)
    coef, *_ = np.linalg.lstsq(A * w[:, None], g * w, rcond=None)
    cov = np.linalg.pinv((A * w[:, None]).T @ (A * w[:, None]))
    dof = t.size - deg - 1
    if dof > 0:
        chi2 = float(np.sum(((A @ coef - g) * w) ** 2)) / dof
        cov = cov * max(chi2, 1.0)
    shifted = coef.copy()
    shifted[0] -= level
    roots = np.roots(shifted[::-1])
    roots = roots[np.isreal(roots)].real
    roots = roots[np.abs(roots) <= 1.5]
    if roots.size == 0:
        return None
    r = float(roots[np.argmin(np.abs(roots))])
    slope = float(sum(i * coef[i] * r ** (i - 1) for i in range(1, deg + 1)))
    if slope == 0:
        return None
    jac = r ** np.arange(deg + 1)
    var = max(float(jac @ cov @ jac), 0.0) + level_err ** 2
    return r, math.sqrt(var) / abs(slope)


def _curved(t: np.ndarray, g: np.ndarray, ge: np.ndarray) -> bool:
    """Whether a weighted quadratic's curvature differs from zero by more than 3 sigma."""
    tau = (t - t.mean()) / max(float(np.ptp(t)), 1e-300)
    w = 1.0 / ge
    A = np.vander(tau, 3, increasing=True) * w[:, None]
    coef, *_ = np.linalg.lstsq(A, g * w, rcond=None)
    cov = np.linalg.pinv(A.T @ A)
    return bool(abs(coef[2]) > 3.0 * math.sqrt(max(cov[2, 2], 0.0)))


def contact_state(gap_px: np.ndarray, *, band_px: float) -> np.ndarray:
    """Per-frame contact with hysteresis: in at ``gap <= 0``, out at ``gap > band_px``.

    A filament riding on a vane measures ``0 +- noise``; the band keeps that
    noise from toggling the state. NaN gaps keep the previous state (False
    at the start).

    On whole arrays: each finite gap maps the previous state to the next
    one (``gap <= band_px`` from contact, ``gap <= 0`` from free). Where
    both agree the state is set whatever it was; elsewhere it is kept
    (between 0 and ``band_px``) or, only for ``band_px < 0`` or NaN,
    swapped. So a frame's state is the last setting gap's, swapped once per
    swapping gap since then.
    """
    g = np.asarray(gap_px, float)
    fin = np.isfinite(g)
    from_contact, from_free = g <= band_px, g <= 0.0
    swaps = np.cumsum(fin & from_free & ~from_contact)
    last = np.maximum.accumulate(np.where(fin & (from_contact == from_free), np.arange(g.size), -1))
    have = last >= 0  # a setting gap so far (else: False at the start)
    at = np.where(have, last, 0)
    return (have & from_free[at]) ^ ((swaps - np.where(have, swaps[at], 0)) % 2 == 1)


def _keeps_falling(g: np.ndarray, ge: np.ndarray, cidx: np.ndarray, deep: np.ndarray,
                   band_px: float) -> bool:
    """Whether the gap keeps falling through a crossing (the blade overlaps the filament).

    `cidx` indexes the contact-side frames used by the fit and `deep` up to
    ``n_fit`` of them, each from the crossing outwards; `g`, `ge` are gaps
    and their standard errors. The gap must fall by more than 3 standard
    errors over `cidx` and go deeper than the hysteresis band (``g <
    -band_px`` in one of `deep`): a blade that overlaps the filament in the
    image drives the gap towards minus its half width, while a caught
    filament riding the blade (or a vane pushing it) keeps it pinned near
    zero, where its scatter can exceed the stated errors (seen: two riding
    frames of the handover's catch fell by 0.14 px, 4 stated standard
    errors, and an interpolation put the catch 0.4 frame late).
    """
    if cidx.size < 2:
        return False
    fall = g[cidx[0]] - g[cidx[-1]]
    return bool(fall > 3.0 * math.hypot(ge[cidx[0]], ge[cidx[-1]])
                and np.min(g[deep]) < -band_px)


def contact_events(vane: int, t_s: np.ndarray, gap_px: np.ndarray, gap_err_px: np.ndarray,
                   *, n_fit: int = 4, band_px: float = 0.5, slide_px: np.ndarray | None = None,
                   slide_err_px: np.ndarray | None = None) -> list[ContactEvent]:
    """Sub-frame contact start/end times from crossings of a fitted gap.

    For every change of :func:`contact_state` (bracketed by the frames where
    the gap itself changes sign) the time is found in one of three ways:

    * *Overlap* (the gap on the contact side keeps falling, by more than 3
      standard errors over the frames used, and goes below ``-band_px``
      within `n_fit` frames: the blade overlaps the filament in the image,
      :func:`_keeps_falling`): a quadratic through ``max(2, n_fit // 2)`` frames on each
      side interpolates the zero crossing (measured on rendered crossings:
      0.032 frame RMS, against 0.04-0.10 for one line per side or free-side
      lines).
    * *Slide-off* (a ``contact_end`` whose first free frame has the filament
      past the blade's tip, ``slide_px == 0``): the filament rode the blade
      until it slid off the tip, so the gap rises from zero with a kink and
      the free side may already be driven by another vane. The release is
      the zero of a fit (quadratic from four frames, else a line) of
      `slide_px` (how far the rail point lies short of the tip, smooth while
      riding) over up to ``max(n_fit, 6)`` contact-side frames.
    * Otherwise (a filament riding on the vane, gap pinned near its contact
      level): up to `n_fit` free-side frames with ``gap > band_px`` (frames
      just above contact are skipped: the filament there is bending onto the
      blade, or blurred over the transition) are extrapolated with a line (a
      quadratic from six frames) to the *contact level*, the mean gap of the
      ``max(2, n_fit // 2)`` contact frames next to the transition (a riding
      filament may measure a small offset from zero).

    The standard error is the crossing's ``sd / |slope|`` from the fit
    covariance (scaled by the residual scatter when that exceeds the stated
    errors), with the contact level's standard error added in quadrature.

    Parameters
    ----------
    vane : int
    t_s, gap_px, gap_err_px : ndarray, shape (n,)
        Frame times, gaps and gap standard errors (NaN = not measured).
    n_fit : int
        Frames used on the free side (>= 2).
    band_px : float
        Hysteresis of the contact state, px.
    slide_px, slide_err_px : ndarray, shape (n,), optional
        Per frame, the distance along the blade axis by which the rail point
        lies short of the leading tip corner (corrected for the ride offset,
        see :mod:`tracking._pipeline`), px, and its standard error; exactly 0
        when the gap's blade point is the tip corner itself (the filament is
        past the tip), NaN when not applicable.

    Returns
    -------
    list of ContactEvent
        In time order; a crossing whose root falls outside the bracketing
        frames (+-1 frame) is reported at the midpoint with the half-interval
        as its error.
    """
    ok = np.isfinite(gap_px) & np.isfinite(t_s)
    t, g = np.asarray(t_s, float)[ok], np.asarray(gap_px, float)[ok]
    ge = np.asarray(gap_err_px, float)[ok]
    ge = np.where(np.isfinite(ge) & (ge > 0), ge, np.nanmedian(ge) if np.isfinite(ge).any() else 1.0)
    if slide_px is not None:
        sl = np.asarray(slide_px, float)[ok]
        se = (np.asarray(slide_err_px, float)[ok] if slide_err_px is not None
              else np.full(sl.size, np.nan))
        se = np.where(np.isfinite(se) & (se > 0), se, np.median(ge) if ge.size else 1.0)
    contact = contact_state(g, band_px=band_px)
    events = []
    side = max(2, n_fit // 2)
    # the walks below step through lists: a NumPy scalar costs ~10x more per step
    g_at, in_contact = g.tolist(), contact.tolist()
    sl_at = sl.tolist() if slide_px is not None else []

    def run(begin: int, step: int, want_free: bool, limit: int) -> np.ndarray:
        """Up to `limit` consecutive frames from `begin` whose gap is > 0 (or <= 0)."""
        out = []
        j = begin
        while 0 <= j < t.size and len(out) < limit and (g_at[j] > 0) == want_free:
            out.append(j)
            j += step
        return np.array(out, dtype=int)

    def run_free(begin: int, step: int) -> np.ndarray:
        """Up to `n_fit` consecutive frames with gap > band_px, after those in (0, band_px]."""
        j = begin
        while 0 <= j < t.size and 0 < g_at[j] <= band_px:
            j += step
        out = []
        while 0 <= j < t.size and len(out) < n_fit and g_at[j] > band_px:
            out.append(j)
            j += step
        return np.array(out, dtype=int)

    def run_contact(begin: int, step: int, limit: int, need=None) -> np.ndarray:
        """Up to `limit` consecutive frames in contact from `begin` (where `need` holds)."""
        out = []
        j = begin
        while (0 <= j < t.size and len(out) < limit and in_contact[j]
               and (need is None or need(j))):
            out.append(j)
            j += step
        return np.array(out, dtype=int)

    for k in np.flatnonzero(contact[1:] != contact[:-1]).tolist():
        start = in_contact[k + 1]
        kind = "contact_start" if start else "contact_end"
        if start:  # entered at k + 1 with gap <= 0 from a free frame k
            lo_i, hi_i = k, k + 1
            free, deep = run(lo_i, -1, True, n_fit), run(hi_i, 1, False, n_fit)
            free_far, level_idx = run_free(lo_i, -1), run_contact(hi_i, 1, side)
        else:  # left at k + 1; the crossing follows the last frame with gap <= 0
            below = np.flatnonzero(g[:k + 1] <= 0)
            lo_i = int(below[-1]) if below.size else k
            hi_i = lo_i + 1
            free, deep = run(hi_i, 1, True, n_fit), run(lo_i, -1, False, n_fit)
            free_far, level_idx = run_free(hi_i, 1), run_contact(lo_i, -1, side)
        cidx = deep[:side]  # the contact-side frames of the fit (side <= n_fit)
        two_sided = _keeps_falling(g, ge, cidx, deep, band_px)
        lo, hi = t[lo_i], t[hi_i]
        dt = hi - lo
        t_mid, t_half = 0.5 * (lo + hi), 0.5 * dt
        fit = None
        if not start and slide_px is not None:
            # frames still in contact but already past the tip, then the riding ones
            j, past = k, k + 1 < t.size and sl_at[k + 1] == 0.0
            while j >= 0 and in_contact[j] and sl_at[j] == 0.0:
                past, j = True, j - 1
            sidx = run_contact(j, -1, max(n_fit, 6),
                               need=lambda i: math.isfinite(sl_at[i]) and sl_at[i] > 0)
            if past and sidx.size >= 2:
                s_lo, s_hi = t[sidx[0]], t[min(sidx[0] + 1, t.size - 1)]
                t_mid, dt = 0.5 * (s_lo + s_hi), s_hi - s_lo
                t_half = 0.5 * dt
                fit = _zero_of_fit(t[sidx], sl[sidx], se[sidx], t_mid, dt,
                                   deg=2 if sidx.size >= 4 else 1)
        if fit is None and two_sided:  # interpolate with a quadratic
            use = np.concatenate([free[:side], cidx])
            if use.size >= 2:
                fit = _zero_of_fit(t[use], g[use], ge[use], t_mid, dt,
                                   deg=2 if use.size >= 4 else 1)
        elif fit is None:
            if free_far.size >= 2:  # extrapolate to the contact level
                f0 = int(free_far[0])
                f1 = f0 + 1 if start else f0 - 1
                if 0 <= f1 < t.size:
                    t_mid, dt = 0.5 * (t[f0] + t[f1]), abs(t[f1] - t[f0])
                    t_half = 0.5 * dt
                if level_idx.size:
                    level = float(np.mean(g[level_idx]))
                    n_l = level_idx.size
                    spread = float(np.std(g[level_idx], ddof=1)) if n_l > 1 else 0.0
                    level_err = max(spread, float(np.median(ge[level_idx]))) / math.sqrt(n_l)
                    if abs(level) <= 3.0 * level_err:  # no measurable ride offset: nominal 0
                        level, level_err = 0.0, max(level_err, abs(level))
                else:
                    level, level_err = 0.0, 0.0
                deg = 2 if free_far.size >= 4 and _curved(t[free_far], g[free_far],
                                                           ge[free_far]) else 1
                fit = _zero_of_fit(t[free_far], g[free_far], ge[free_far], t_mid, dt,
                                   deg=deg, level=level, level_err=level_err)
                if fit is not None and deg == 2:
                    # model error of the extrapolation: how far a line would put it
                    line = _zero_of_fit(t[free_far], g[free_far], ge[free_far], t_mid, dt,
                                        deg=1, level=level, level_err=level_err)
                    if line is not None:
                        fit = (fit[0], math.hypot(fit[1], line[0] - fit[0]))
        if fit is None:
            events.append(ContactEvent(vane, kind, t_mid, t_half))
            continue
        events.append(ContactEvent(vane, kind, t_mid + fit[0] * dt, fit[1] * dt))
    return events
