"""Frame-to-frame state of one chunk: blade guesses and poses, then the centreline.

:class:`_FrameTracker` carries the previous centreline and blade angles from
frame to frame: the band searched for line points follows the previous
curve, the blade angle is extrapolated from the last two measurements, and
the whole region is searched when there is nothing to follow (see
:mod:`tracking._pipeline`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import cv2
import numpy as np

from ._kernels import _steps_covered_kernel
from ._link import Centreline, link_along, link_centreline, predict_next
from ._ridge import (_TABLE_D, _TABLE_Q, DETECTORS, RidgePoints, _edge_bias_table,
                     _kernel_radius, correct_edge_bias, noise_sigma)
from ._vane_kernels import (_blade_guesses, _blade_outlines, _coarse_maps, _edge_correction_at,
                            _finite_row_medians, _record, _region_vertices)
from ._vanes import (_POSE_NOT_VISIBLE, VISIBLE_FRACTION, Blade, _axis_samples, _coarse_grid,
                     _fill_outline, _outline_tables, _signed_distance_numpy, measure_blade)

if TYPE_CHECKING:
    from ._pipeline import TrackOptions

#: frames between whole-ROI searches while the filament is followed in a band (one
#: per chunk of the default 1000 frames: a followed curve that spans the view at
#: 0.9 of its searched length is what a whole search would find, see _search_whole)
REFRESH_FRAMES = 1000
#: half width of the band searched about the predicted curve: a filament
#: pixel lies within 0.8 px of the curve, plus 1.2 px of slack, plus
#: NARROW_GROWTH times the last frame's prediction error (px)
NARROW_PX = 2.0
NARROW_GROWTH = 2.0



class _FrameTracker:
    """State carried from frame to frame inside one chunk."""

    # centreline following (:meth:`_points`, :meth:`_follow`, :meth:`_predict`): the
    # curve predicted for this frame and the band about it, whether this frame's
    # band is that narrow one, frames searched again in the full band after it
    prior: tuple[np.ndarray, np.ndarray] | None = None
    band_px = math.inf
    narrow = False
    n_widened = 0
    next_prior: tuple = (None,)  # (line, its predict_next) once computed by _follow
    decided = False  # whether this frame's search (whole or band) is decided
    searched_about: tuple = ()  # the curve this frame's band was searched about

    def __init__(self, options: TrackOptions, *, polarity: str, shape: tuple[int, int],
                 roi: tuple[int, int, int, int] | None, blades: tuple[Blade, ...]) -> None:
        self.o = options
        self.sigma = options.sigma
        self.detector = DETECTORS[options.detector](
            sigma=self.sigma, polarity=polarity, threshold=options.threshold,
            psf_px=options.psf_px, width_px=options.filament_width_px)
        self.shape = shape
        self.roi = roi or (0, 0, shape[1], shape[0])
        self.blades = blades
        self.prev: Centreline | None = None
        self._blade_index = {b.vane: k for k, b in enumerate(blades)}  # vane -> its tables' row
        self.pad = _kernel_radius(self.sigma) + 2
        self.vane_s = 0.0  # time spent on blade guesses and measurements
        self.noise_sigma: float | None = None
        self.full_len = 0.0  # filament length found by the last whole-ROI search
        self.since_full = 0
        self.searched_full = True
        self.n_fast = 0  # frames linked along the previous curve

    # vanes ---------------------------------------------------------------------------
    def _guess(self, image: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray, list[int]]:
        """Per blade: predicted angle and contrast (NaN: unknown); the blades in view there.

        Extrapolated from the last two frames, else searched about the
        kinematic guess if that is in view (else not measured). In view is
        :meth:`Blade.visible` at the predicted angle (what
        :func:`measure_blade` checks first); both for all blades in one
        compiled call (:func:`tracking._vane_kernels._blade_guesses`, which
        also drops the history of the blades out of view); a searched guess
        is checked again at the angle found. Returns ``theta, contrast``
        (B,) and the indices of the blades in view, in order.
        """
        hist, n_hist, _ = self._blade_state()
        tables = self._blade_tables()
        n = len(self.blades)
        theta, contrast, state = np.empty(n), np.empty(n), np.empty(n, np.int64)
        if _blade_guesses(hist, n_hist, tables[7], t, tables[0], tables[5], self.shape[1],
                          self.shape[0], VISIBLE_FRACTION, theta, contrast, state):
            span = math.radians(self.o.vane_search_deg)
            for b in np.flatnonzero(state == 2).tolist():
                blade = self.blades[b]
                theta[b] = guess = _coarse_angle(image, blade, float(theta[b]), span)
                state[b] = blade.visible(guess, self.shape)
        return theta, contrast, [b for b, s in enumerate(state.tolist()) if s]

    def _blade_state(self) -> tuple[np.ndarray, np.ndarray, list]:
        """``hist, n_hist, unseen``: the blades' measurement history and the poses of a frame
        with none in view (created once).

        ``hist`` (B, 2, 3) and ``n_hist`` (B,) as
        :func:`tracking._vane_kernels._blade_guesses` reads them (the last two
        ``t, theta, contrast`` of "ok" poses, the latest in row 1, and how many
        hold); ``unseen``: ``(blade, not_visible pose)`` per blade, copied by
        :meth:`step` before it places the measured poses.
        """
        got = self.__dict__.get("_state")
        if got is None:
            n = len(self.blades)
            got = self.__dict__["_state"] = (np.zeros((n, 2, 3)), np.zeros(n, np.int64),
                                             [(b, _POSE_NOT_VISIBLE) for b in self.blades])
        return got

    def _mask(self, theta: np.ndarray, contrast: np.ndarray
              ) -> Callable[[tuple[int, int, int, int]], np.ndarray | None]:
        """For a region ``(x0, y0, x1, y1)``: pixels whose line points are blade edges.

        `theta` and `contrast` (B,) hold every blade's angle (rad; NaN: none)
        and contrast (counts; NaN: unknown), in the tracker's order. A step edge gives
        a ridge response on its side that is brighter in the detected
        polarity, within about ``sigma + 1`` px of the edge. The mask is the
        band from ``0.5`` px on the other side to ``sigma + 1.5`` px on that
        side of every blade edge; the blade interior stays searchable,
        because a filament that overlaps a blade in the image (light adds)
        is still a line there. Of unknown contrast (first frame of a chunk),
        both sides get ``sigma + 1.5`` px. The grown outlines of all blades
        in one compiled call (:func:`tracking._vane_kernels._blade_outlines`,
        the bits of :meth:`Blade._frame_outline`).
        """
        sign = 1.0 if self.detector.polarity == "bright" else -1.0
        h, w = self.shape
        pivot, ends, local, pad, grow = self._blade_tables()[:5]
        n = len(theta)
        polys16, boxes, count = np.empty((n, 2, 4, 2)), np.empty((n, 4)), np.empty(n, np.int64)
        _blade_outlines(pivot, ends, local, pad, grow, theta, contrast, sign, w, h, polys16,
                        boxes, count)
        # the outlines once per frame (x 16, as _outline_mask draws them); each region draws
        # those that reach it (as Blade.mask would), each into its own plane, and their union
        verts, n_verts = np.empty((n, 2, 4, 2), np.int32), np.empty(n, np.int64)

        def region(box: tuple[int, int, int, int]) -> np.ndarray | None:
            x0, y0, x1, y1 = box
            k = _region_vertices(polys16, count, boxes, x0, y0, x1, y1, verts, n_verts)
            if not k:
                return None
            planes = np.zeros((k, y1 - y0, x1 - x0), np.uint8)
            for j, c in enumerate(n_verts[:k].tolist()):
                _fill_outline(planes[j], verts[j, :c])
                if j:
                    np.bitwise_or(planes[0], planes[j], out=planes[0])
            return planes[0].view(bool)

        return region

    def _blade_tables(self) -> tuple[np.ndarray, ...]:
        """``pivot, ends, local, pad, grow, axis, corners, kin``: the tracker's blade geometry
        and kinematics for :meth:`_mask`, :meth:`_guess` and :meth:`_correct` (computed once).

        ``pivot, ends, local, pad`` of :func:`tracking._vanes._outline_tables`
        for the growths ``wide, 0.5, -wide, -0.5`` (``wide = sigma + 1.5``,
        px); ``grow`` (B, 3, 2): per contrast case of
        :func:`tracking._vane_kernels._blade_outlines` (unknown, responses
        inside the edges, outside them) the growth indices of the outline
        and of the hole (``-g_in``, where ``g_in < half_width - 0.5``; else
        -1); ``axis`` (B, 32): :meth:`Blade.visible`'s axis radii, px;
        ``corners`` (B, 4, 2): the outlines of :meth:`Blade._corner_points`
        at angle 0 about the origin, px; ``kin`` (B, 3): ``theta0, omega, t0``
        of :meth:`Blade.predict` (rad, rad/s, s).
        """
        got = self.__dict__.get("_tables")
        if got is None:
            wide = self.sigma + 1.5
            tables = _outline_tables(self.blades, (wide, 0.5, -wide, -0.5))
            # (g_out, g_in) per case: (wide, wide), (0.5, wide), (wide, 0.5)
            grow = np.array([[(0, 2 if wide < b.half_width_px - 0.5 else -1),
                              (1, 2 if wide < b.half_width_px - 0.5 else -1),
                              (0, 3 if 0.5 < b.half_width_px - 0.5 else -1)] for b in self.blades],
                            dtype=np.int64).reshape(-1, 3, 2)
            axis = np.array([_axis_samples(b.hub_px, b.tip_px) for b in self.blades],
                            dtype=float).reshape(-1, 32)
            corners = _outline_tables(self.blades, (0.0,))[2].reshape(-1, 4, 2)
            kin = np.array([(b.theta0_rad, b.omega_rad_s, b.t0_s) for b in self.blades],
                           dtype=float).reshape(-1, 3)
            got = self.__dict__["_tables"] = (*tables, grow, axis, corners, kin)
        return got

    def step(self, image: np.ndarray, t: float) -> tuple[list, Centreline | None]:
        """Blade poses and filament centreline of one frame."""
        tic = time.perf_counter()
        theta_g, contrast_g, seen = self._guess(image, t)
        self.vane_s += time.perf_counter() - tic
        pts = self._points(image, self._mask(theta_g, contrast_g))
        tic = time.perf_counter()
        hist, n_hist, unseen = self._blade_state()
        poses, active, moved = list(unseen), [], False
        avoid = (pts.x[::3], pts.y[::3])
        avoid_px = 0.5 * self.o.filament_width_px + 3.0 * self.sigma
        for b in seen:  # the others keep the not_visible pose (their history dropped by _guess)
            blade, guess = self.blades[b], float(theta_g[b])
            pose = measure_blade(image, blade, guess, avoid=avoid, avoid_px=avoid_px,
                                 arc_step_px=self.o.arc_step_px, refine=n_hist[b] < 2,
                                 visible=True)
            poses[b] = (blade, pose)
            if pose.status != "ok":
                n_hist[b] = 0
                continue
            _record(hist, n_hist, b, t, pose.theta_rad, pose.contrast)
            active.append((blade, pose))
            moved = (moved or abs(pose.theta_rad - guess) * blade.tip_px > 0.5
                     or not math.isfinite(contrast_g[b]))
        self.vane_s += time.perf_counter() - tic
        if moved:  # the mask was drawn at a poor guess: detect again at the measured pose
            theta = np.array([p.theta_rad if p.status == "ok" else math.nan for _, p in poses])
            pts = self._points(image, self._mask(theta, np.array([p.contrast for _, p in poses])))
        if active and self.o.edge_correction and len(pts):
            pts = self._correct(pts, active)
        line = None
        hidden = self._hidden(active) if active else None
        if not self.searched_full:  # followed in a band: order the points by the prediction
            line, pts = self._follow(image, pts, hidden, active)
        if line is None:
            line = link_centreline(pts, options=self.o.link, psf_px=self.o.psf_px, hidden=hidden)
        self._predict(line)
        self.prev, self.decided = line, False
        if line is not None and self.searched_full:
            self.full_len = float(line.s[-1])
        return poses, line

    # filament ------------------------------------------------------------------------
    def _search_whole(self) -> bool:
        """Whether to search the whole ROI (else a band about the predicted or previous curve).

        A frame followed in a band has the whole-ROI detector's points
        there, linked only if :func:`tracking._link.link_along`'s checks
        pass; the next frame is searched whole when that curve lost a tenth
        of the length found by the last whole search or has an end inside
        the view. What a whole search could add to such a curve is a longer
        line elsewhere in the view, a second filament, which the model of
        one filament per frame excludes: so besides those cases the whole
        ROI is searched once per ``REFRESH_FRAMES`` (1000) frames, the
        first frame of a chunk (every 200 frames before).
        """
        self.since_full += 1
        # search everything when there is nothing to follow, when the filament
        # followed has lost a piece (a tenth of its length, or an end inside
        # the view), and every REFRESH_FRAMES frames
        self.searched_full = (not self.o.predict or self.prev is None
                              or self.prev.s[-1] < 0.9 * self.full_len
                              or self.since_full >= REFRESH_FRAMES or not self._ends_at_border())
        if self.searched_full:
            self.since_full = 0
        return self.searched_full

    def _ends_at_border(self) -> bool:
        """Whether both ends of the followed filament lie near the ROI border.

        A filament crosses the field of view; an end well inside it means a
        piece was lost (masked next to a blade, or not linked) and must be
        searched for again.
        """
        x0, y0, w, h = self.roi
        reach = self.o.roi_margin_px + self.pad
        px, py = self.prev.x, self.prev.y
        # Python floats: the same arithmetic as NumPy's scalars, in half the time
        for x, y in ((px.item(0), py.item(0)), (px.item(-1), py.item(-1))):
            if min(x - x0, x0 + w - 1 - x, y - y0, y0 + h - 1 - y) > reach:
                return False
        return True

    def _points(self, image: np.ndarray, mask: Callable, *, wide: bool = False) -> RidgePoints:
        """Line points of the ROI, or of a band about the predicted or the previous curve.

        The band (:meth:`tracking._ridge.RidgeDetector.band`: the whole-ROI
        detector's points there) is ``band_px`` about the curve predicted
        from the last two frames (:meth:`_predict`), or, with `wide` or
        without a prediction, ``roi_margin_px`` about the previous curve
        (and the duplicates' partners next to them, 2.5 px more). Where a
        blade edge is masked within that full band of the predicted curve,
        the full band is searched about it: a vane may push the filament
        out of the narrow band there, and the blade measurement avoids the
        filament points near it.
        """
        if not self.noise_sigma:  # once per chunk, from its first frame that has noise
            self.noise_sigma = noise_sigma(image) or None
        self.mask_of = mask
        x0, y0, w, h = self.roi
        sub = image[y0:y0 + h, x0:x0 + w]
        offset = bool(x0 or y0)  # the ROI's pixel (0, 0) is not the image's

        def region(box: tuple[int, int, int, int]) -> np.ndarray | None:
            return mask((box[0] + x0, box[1] + y0, box[2] + x0, box[3] + y0))

        if not self.decided:  # once per frame (a second call re-detects at the measured poses)
            self.decided = True
            self._search_whole()
        if not wide and self.searched_full:
            self.narrow = False
            pts = self.detector(sub, mask=region((0, 0, w, h)), noise_sigma=self.noise_sigma)
        else:
            full = self.o.roi_margin_px + 2.5
            narrow = not wide and self.band_px < self.o.roi_margin_px
            (px, py), band = ((self.prior, self.band_px) if narrow else
                              ((self.prev.x, self.prev.y), full))
            pts = self.detector.band(sub, *((px - x0, py - y0) if offset else (px, py)),
                                     band_px=band, mask_of=region if offset else mask,
                                     noise_sigma=self.noise_sigma, wide_px=full)
            # next to a blade (a masked pixel within the full band) the full band is searched
            self.narrow = narrow and self.detector.band_used < full
            self.searched_about = (px, py)
        return pts.shifted(x0, y0) if offset else pts

    def _follow(self, image: np.ndarray, pts: RidgePoints, hidden: Callable | None,
                active: list) -> tuple[Centreline | None, RidgePoints]:
        """The band's points linked along the prediction (None: the full linker must run), and the points.

        A narrow band stands when the fitted curve stays within ``band_px -
        1.2`` px of the prediction (so the filament, and every pixel with a
        point of it, lay inside the band) and the band's points leave no
        stretch of it longer than ``2 link_px`` empty (a piece of filament
        missing -- masked next to a blade, or outside the band where a vane
        pushes it -- which the band cannot tell apart; points the spline
        rejected at a sharp bend do not make a gap, :func:`_steps_covered`);
        otherwise -- a jerk, a reversal, a gap, too few points -- the frame
        is searched again in the band of ``roi_margin_px`` about the previous
        curve, as without a prediction.
        The full band (next to a blade: :meth:`_points`) is linked along the
        curve it was searched about; when that was the prediction and the
        linking fails, the band about the previous curve is searched too.
        """
        def along(p: RidgePoints, prior: tuple[np.ndarray, np.ndarray], band: float):
            return link_along(p, *prior, band_px=band, options=self.o.link,
                              psf_px=self.o.psf_px, hidden=hidden)

        if self.narrow:
            line = along(pts, self.prior, self.band_px + 1.0)
            if line is not None and _steps_covered(line.points, pts, 2.0 * self.o.link.link_px):
                self.next_prior = (line, *predict_next(self.prev, line, self.prior,
                                                       extend_px=self._extend_px))
                if self.next_prior[1] <= self.band_px - 1.2:
                    self.n_fast += 1
                    return line, pts
            pts = self._search_wide(image, active)
        line = along(pts, self.searched_about, self.o.roi_margin_px)
        if line is None and self.searched_about[0] is not self.prev.x:
            # widened next to a blade about a prediction that was off (a vane's kink):
            # the band about the previous curve, as without a prediction
            pts = self._search_wide(image, active)
            line = along(pts, self.searched_about, self.o.roi_margin_px)
        self.n_fast += line is not None
        return line, pts

    def _search_wide(self, image: np.ndarray, active: list) -> RidgePoints:
        """The points of the band of ``roi_margin_px`` about the previous curve, corrected."""
        self.n_widened += 1
        pts = self._points(image, self.mask_of, wide=True)
        if active and self.o.edge_correction and len(pts):
            pts = self._correct(pts, active)
        return pts

    @property
    def _extend_px(self) -> float:
        """Length of the predicted curve beyond the last stations: a station spacing and 2 px."""
        return self.o.link.station_px + 2.0

    def _predict(self, line: Centreline | None) -> None:
        """The curve and band for the next frame (``prior``, ``band_px``) from this one and the last.

        Constant velocity across the filament (:func:`tracking._link.predict_next`);
        the band is ``NARROW_PX`` plus ``NARROW_GROWTH`` times how far this
        frame's curve was from its own prediction, so that it widens after
        a poorly predicted frame; without two consecutive curves the next
        frame is searched about this one in the full band.
        """
        full = self.o.roi_margin_px
        if line is None or self.prev is None or not self.o.predict:
            self.prior, self.band_px = (None, full) if line is None else ((line.x, line.y), full)
            return
        known = self.next_prior
        err, x, y = known[1:] if known[0] is line else predict_next(
            self.prev, line, self.prior, extend_px=self._extend_px)
        self.band_px = full if self.prior is None else min(NARROW_PX + NARROW_GROWTH * err, full)
        self.prior = (x, y)

    def _hidden(self, active: list) -> Callable[[np.ndarray, np.ndarray], bool]:
        """Whether a straight join runs (80 % of it) within the masked band of a blade edge."""
        band = self.sigma + 2.0

        def hidden(p: np.ndarray, q: np.ndarray) -> bool:
            u = np.linspace(0.0, 1.0, 21)[1:-1, None]
            xy = p + u * (q - p)
            near = np.zeros(len(xy), dtype=bool)
            for blade, pose in active:
                d, _, _ = blade.signed_distance(pose.theta_rad, xy[:, 0], xy[:, 1])
                near |= np.abs(d) <= band
            return bool(near.mean() >= 0.8)

        return hidden

    def _correct(self, pts: RidgePoints, active: list) -> RidgePoints:
        """The points with the pull of the nearest blade edge removed (one compiled call,
        :func:`tracking._vane_kernels._edge_correction_at`: the outlines of the
        :meth:`Blade._corner_points` at the angles measured in this frame, which
        :meth:`step` has just put in the history, placed in it)."""
        tables, index, hist = self._blade_tables(), self._blade_index, self._blade_state()[0]
        n = len(pts)
        x, y = np.empty(n), np.empty(n)
        _edge_correction_at(
            np.ascontiguousarray(pts.x, float), np.ascontiguousarray(pts.y, float),
            np.ascontiguousarray(pts.strength, float), tables[0], tables[6],
            np.array([index[blade.vane] for blade, _ in active], dtype=np.int64), hist[:, 1],
            1.0 if pts.polarity == "bright" else -1.0, *self._edge_table(float(pts.sigma)), x, y)
        return RidgePoints(x, y, pts.nx, pts.ny, pts.width, pts.strength, pts.response,
                           pts.polarity, pts.sigma, pts.threshold)

    def _edge_table(self, sigma: float) -> tuple:
        """``reach, table, d_step, q_lo, q_step, width_px`` of the edge correction kernel
        for line points of scale `sigma` (px; computed once per tracker and scale)."""
        tables = self.__dict__.setdefault("_edge_tables", {})
        got = tables.get(sigma)
        if got is None:
            width = float(self.o.filament_width_px)
            got = tables[sigma] = (
                self._edge_reach(), _edge_bias_table(sigma, width, float(self.o.psf_px)),
                float(_TABLE_D[1] - _TABLE_D[0]), float(_TABLE_Q[0]),
                float(_TABLE_Q[1] - _TABLE_Q[0]), width)
        return got

    def _edge_reach(self) -> float:
        """Largest point-to-blade-edge distance whose pull is corrected, px."""
        return 0.5 * self.o.filament_width_px + 3.0 * self.sigma + 2.0


def _steps_covered(kept: RidgePoints, pts: RidgePoints, limit: float) -> bool:
    """Whether the band's points leave no stretch of the kept chain longer than `limit` px empty.

    A step between consecutive kept points longer than `limit` is covered
    when the band's points within 1 px of its straight join, projected on
    it, leave no interval longer than `limit`: points the smoothing spline
    rejected as outliers at a sharp bend still show that the filament lay
    in the band there, while a masked or pushed-out piece has none. One
    compiled call (:func:`tracking._kernels._steps_covered_kernel`, twin
    :func:`_steps_covered_numpy`).
    """
    f = np.ascontiguousarray  # as float64, as in tracking._link.link_along
    return _steps_covered_kernel(f(kept.x, float), f(kept.y, float), f(pts.x, float),
                                 f(pts.y, float), float(limit))


def _steps_covered_numpy(kept: RidgePoints, pts: RidgePoints, limit: float) -> bool:
    """NumPy twin of :func:`tracking._kernels._steps_covered_kernel` (reference of :func:`_steps_covered`)."""
    dx, dy = np.diff(kept.x), np.diff(kept.y)
    step = np.hypot(dx, dy)
    for k in np.flatnonzero(step > limit):
        ux, uy = dx[k] / step[k], dy[k] / step[k]
        rx, ry = pts.x - kept.x[k], pts.y - kept.y[k]
        u = rx * ux + ry * uy
        near = (np.abs(rx * uy - ry * ux) <= 1.0) & (u > 0.0) & (u < step[k])
        cover = np.concatenate(([0.0], np.sort(u[near]), [step[k]]))
        if np.diff(cover).max() > limit:
            return False
    return True


def _edge_correction_numpy(pts: RidgePoints, outlines: np.ndarray, contrasts: np.ndarray, *,
                           reach: float, width_px: float, psf_px: float) -> RidgePoints:
    """NumPy twin of :func:`tracking._vane_kernels._edge_correction` (the reference).

    Each point is corrected for its nearest blade edge within `reach` px
    (outlines (b, 4, 2), px; contrasts (b,), counts) by
    :func:`tracking._ridge.correct_edge_bias`.
    """
    best_d = np.full(len(pts), np.inf)
    ex, ey, ratio = np.zeros(len(pts)), np.zeros(len(pts)), np.zeros(len(pts))
    line_c = float(np.median(pts.strength)) if len(pts) else 1.0
    sign = 1.0 if pts.polarity == "bright" else -1.0
    for outline, contrast in zip(outlines, contrasts):
        d, bx, by = _signed_distance_numpy(outline, pts.x, pts.y)
        dist = np.abs(d)
        near = (dist > 0) & (dist < reach) & (dist < best_d)
        if not near.any():
            continue
        best_d[near] = dist[near]
        ex[near] = (bx[near] - pts.x[near]) / dist[near]
        ey[near] = (by[near] - pts.y[near]) / dist[near]
        # towards the edge the level rises by the blade contrast from outside,
        # and falls by it from inside the blade
        ratio[near] = np.sign(d[near]) * sign * contrast / max(line_c, 1e-9)
    return correct_edge_bias(pts, edge_distance_px=best_d, edge_dir=(ex, ey), edge_ratio=ratio,
                             width_px=width_px, psf_px=psf_px)


def _coarse_angle(image: np.ndarray, blade: Blade, guess: float, span: float) -> float:
    """Angle within ``guess +- span`` whose blade axis differs most from its sides.

    Per candidate angle (every half a half width at the tip), 24 bilinear
    samples along the axis and along both lines ``2 h + 3`` px beside it;
    the score is the median over the samples in view of ``|axis - mean of
    the sides|`` (the radii and the offsets: :func:`tracking._vanes._coarse_grid`,
    cached per blade). The positions and the box of those in view in one
    compiled call (:func:`tracking._vane_kernels._coarse_maps`, NumPy's
    arithmetic); all samples in one ``cv2.remap`` of the frame pixels they
    cover (converted to float32; the integer shift of the positions is
    exact); the medians of the rows' finite values by
    :func:`tracking._vane_kernels._finite_row_medians` (``numpy.nanmedian``).
    """
    r, steps, sides = _coarse_grid(blade, span)
    cand = guess + steps
    h, w = image.shape
    n = cand.size
    shape = (3 * n, r.size)  # the axis, then its two sides
    mx, my, ok = np.empty(shape, np.float32), np.empty(shape, np.float32), np.empty(shape, bool)
    box = np.empty(4, np.int64)
    if not _coarse_maps(blade.pivot_x_px, blade.pivot_y_px, r, np.cos(cand), np.sin(cand),
                        sides, w, h, mx, my, ok, box):
        return guess
    x0, y0, x1, y1 = box.tolist()
    sub = np.ascontiguousarray(image[y0:y1 + 1, x0:x1 + 1], dtype=np.float32)
    v = np.where(ok, cv2.remap(sub, mx, my, cv2.INTER_LINEAR), np.nan)
    on, left, right = v[:n], v[n:2 * n], v[2 * n:]
    diff = np.abs(on - 0.5 * (left + right))
    score = np.empty(n)
    _finite_row_medians(diff, score)
    if np.isnan(score).all():  # no candidate with some of the axis in view
        return guess
    return float(cand[int(np.argmax(np.where(np.isnan(score), -np.inf, score)))])
