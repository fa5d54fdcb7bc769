"""Vane pose per frame, smooth angle versus time, filament gap and contact times.

Model assumptions
-----------------
* A vane blade is a rigid straight bar in the image plane: the points whose
  distance from the pivot along the blade axis lies in ``[r_inner, r_outer]``
  and whose distance from the axis is at most ``half_width`` (px). Its pose
  is one angle ``theta`` (rad) of the axis, measured from the image ``+x``
  axis towards ``+y`` (clockwise on screen, since ``y`` points down).
* The pivot is fixed in the image (the camera does not move relative to the
  traverse housing) and known from the set-up (vane TOML, see
  ``docs/tracking.md``); so is a kinematic first guess ``theta0 + omega t``
  good to a few degrees.
* The blade's two long edges are symmetric about its axis, so on every arc
  about the pivot their angles are ``theta +- asin(h / r)`` and their mean is
  ``theta`` whatever ``h`` is; the edge positions are found with
  sub-pixel centroids of the intensity gradient along each arc, and
  hundreds of arcs are pooled with a median/MAD outlier rejection (the
  filament crossing an arc spoils only that arc).
* Between frames the angle is smooth: a local quadratic in time over
  ``+-window`` frames (weighted least squares) gives ``theta(t)`` at any
  instant, which is what the gap and the contact times use.

Gap sign convention (also in :mod:`tracking.schema`): ``gap_px`` is the
signed distance from the blade outline to the nearest filament station,
positive outside the blade, negative inside it (the blade overlaps the
filament in the image), minus the filament radius ``filament_width_px / 2``;
``gap_px <= 0`` is contact. Event kinds are ``"contact_start"`` (gap falls
through zero) and ``"contact_end"`` (gap rises through zero).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.interpolate import CubicSpline

from filwind import UserError

__all__ = ["Blade", "BladePose", "measure_blade", "fit_angle", "AngleFit", "blade_gap",
           "contact_events", "ContactEvent", "EVENT_KINDS"]

EVENT_KINDS = ("contact_start", "contact_end")


@dataclass(frozen=True)
class Blade:
    """Geometry and first-guess kinematics of one vane blade (px, rad, s).

    Attributes
    ----------
    vane : int
        Vane identifier written to ``vanes.parquet``.
    pivot_x_px, pivot_y_px : float
        Rotation centre in the image, px.
    r_inner_px, r_outer_px : float
        Radial extent of the blade from the pivot, px.
    half_width_px : float
        Half the blade thickness across its axis, px.
    theta0_rad : float
        Axis angle at ``t0_s`` (first guess), rad.
    omega_rad_s : float
        Angular velocity (first guess), rad/s; sign as ``theta``.
    t0_s : float
        Time of ``theta0_rad``, s.
    """

    vane: int
    pivot_x_px: float
    pivot_y_px: float
    r_inner_px: float
    r_outer_px: float
    half_width_px: float
    theta0_rad: float = 0.0
    omega_rad_s: float = 0.0
    t0_s: float = 0.0

    def __post_init__(self) -> None:
        if not (0 <= self.r_inner_px < self.r_outer_px):
            raise UserError("need 0 <= r_inner_px < r_outer_px", field=f"vane {self.vane}",
                            value=(self.r_inner_px, self.r_outer_px))
        if not self.half_width_px > 0:
            raise UserError("must be > 0", field=f"vane {self.vane}.half_width_px",
                            value=self.half_width_px)

    def predict(self, t_s: float) -> float:
        """Kinematic first-guess angle at `t_s`, rad."""
        return self.theta0_rad + self.omega_rad_s * (t_s - self.t0_s)

    def corners(self, theta: float, *, grow_px: float = 0.0) -> np.ndarray:
        """Blade outline (grown by `grow_px`) as a (4, 2) array of x, y, px."""
        c, s = math.cos(theta), math.sin(theta)
        a = np.array([self.r_inner_px - grow_px, self.r_outer_px + grow_px])
        b = self.half_width_px + grow_px
        pts = [(a[0], -b), (a[1], -b), (a[1], b), (a[0], b)]
        return np.array([[self.pivot_x_px + u * c - v * s, self.pivot_y_px + u * s + v * c]
                         for u, v in pts])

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
        c, s = math.cos(theta), math.sin(theta)
        dx, dy = np.asarray(x) - self.pivot_x_px, np.asarray(y) - self.pivot_y_px
        a = dx * c + dy * s
        b = -dx * s + dy * c
        ca = 0.5 * (self.r_inner_px + self.r_outer_px)
        la = 0.5 * (self.r_outer_px - self.r_inner_px)
        h = self.half_width_px
        qa, qb = np.abs(a - ca) - la, np.abs(b) - h
        outside = np.hypot(np.maximum(qa, 0), np.maximum(qb, 0))
        d = outside + np.minimum(np.maximum(qa, qb), 0.0)
        # nearest outline point: clamp outside; inside, push to the nearer side
        na = np.clip(a, ca - la, ca + la)
        nb = np.clip(b, -h, h)
        inside = d < 0
        to_side = inside & (qb >= qa)
        to_end = inside & ~to_side
        nb = np.where(to_side, np.sign(b + 1e-300) * h, nb)
        na = np.where(to_end, np.where(a >= ca, ca + la, ca - la), na)
        return d, self.pivot_x_px + na * c - nb * s, self.pivot_y_px + na * s + nb * c

    def mask(self, theta: float, shape: tuple[int, int], *, grow_px: float) -> np.ndarray:
        """Boolean image of the blade grown by `grow_px`."""
        m = np.zeros(shape, dtype=np.uint8)
        cv2.fillConvexPoly(m, np.round(self.corners(theta, grow_px=grow_px) * 16).astype(np.int32),
                           1, lineType=cv2.LINE_8, shift=4)
        return m.astype(bool)

    def visible(self, theta: float, shape: tuple[int, int], *, min_fraction: float = 0.3) -> bool:
        """Whether at least `min_fraction` of the blade axis lies in the image."""
        r = np.linspace(self.r_inner_px, self.r_outer_px, 32)
        x = self.pivot_x_px + r * math.cos(theta)
        y = self.pivot_y_px + r * math.sin(theta)
        inside = (x >= 0) & (x <= shape[1] - 1) & (y >= 0) & (y <= shape[0] - 1)
        return bool(inside.mean() >= min_fraction)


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


def measure_blade(image: np.ndarray, blade: Blade, theta_guess: float, *,
                  search_px: float = 6.0, arc_step_px: float = 1.0) -> BladePose:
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

    Returns
    -------
    BladePose
    """
    shape = image.shape
    if not blade.visible(theta_guess, shape):
        return BladePose(math.nan, math.nan, math.nan, 0, "not_visible")
    img = np.ascontiguousarray(image, dtype=np.float32)
    h = blade.half_width_px
    radii = np.arange(blade.r_inner_px + 3.0, blade.r_outer_px - 3.0 + 1e-9, arc_step_px)
    radii = radii[radii > 2.0 * h]  # near the pivot the edges are not on one arc
    reach = h + search_px + 4.0
    u = np.arange(-reach, reach + 1e-9, 0.25)
    theta = theta_guess
    pose = BladePose(math.nan, math.nan, math.nan, 0, "lost")
    for _ in range(2):
        phi = theta + u[None, :] / radii[:, None]
        mx = (blade.pivot_x_px + radii[:, None] * np.cos(phi)).astype(np.float32)
        my = (blade.pivot_y_px + radii[:, None] * np.sin(phi)).astype(np.float32)
        inside = ((mx >= 1) & (mx <= shape[1] - 2) & (my >= 1) & (my <= shape[0] - 2)).all(axis=1)
        if inside.sum() < 8:
            return BladePose(math.nan, math.nan, math.nan, 0, "not_visible")
        prof = cv2.remap(img, mx[inside], my[inside], cv2.INTER_LINEAR)
        r = radii[inside]
        centre = np.abs(u) <= 0.5 * h
        outer = np.abs(u) >= h + 0.5 * search_px + 2.0
        contrast = float(np.median(prof[:, centre]) - np.median(prof[:, outer]))
        if contrast == 0:
            return pose
        grad = np.gradient(prof, u, axis=1) * (-math.copysign(1.0, contrast))
        # leading edge (u > 0): intensity falls outward for a bright blade
        ul = _edge_centroids(grad, u, u > 0, 2.0)
        ut = _edge_centroids(-grad, u, u < 0, 2.0)
        est = theta + 0.5 * (ul + ut) / r
        ok = np.isfinite(est) & (ul - ut > h)  # both edges, plausibly far apart
        if ok.sum() < 8:
            return BladePose(math.nan, math.nan, contrast, int(ok.sum()), "lost")
        e = est[ok]
        med = float(np.median(e))
        mad = 1.4826 * float(np.median(np.abs(e - med)))
        keep = np.abs(e - med) <= max(4.0 * mad, 1e-9)
        e = e[keep]
        theta = float(np.mean(e))
        err = float(np.std(e, ddof=1) / math.sqrt(e.size)) if e.size > 1 else math.nan
        pose = BladePose(theta, err, contrast, int(e.size), "ok")
    return pose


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

    def __call__(self, t: float) -> tuple[float, float, float]:
        """``theta(t)``, ``dtheta/dt`` and the standard error of ``theta(t)``."""
        sel = np.abs(self.t_s - t) <= self.window_s
        n = int(sel.sum())
        if n == 0:
            return math.nan, math.nan, math.nan
        deg = min(2, n - 1)
        tau = (self.t_s[sel] - t) / self.window_s
        w = 1.0 / np.maximum(self.theta_err_rad[sel], 1e-9)
        A = np.vander(tau, deg + 1, increasing=True)
        coef, *_ = np.linalg.lstsq(A * w[:, None], self.theta_rad[sel] * w, rcond=None)
        cov = np.linalg.pinv((A * w[:, None]).T @ (A * w[:, None]))
        dof = n - deg - 1
        if dof > 0:  # scale by the observed scatter when it exceeds the stated errors
            chi2 = float(np.sum(((A @ coef - self.theta_rad[sel]) * w) ** 2)) / dof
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
              radius_px: float) -> tuple[float, float, float]:
    """Gap between the blade outline and a filament curve given by stations.

    The stations are interpolated with a cubic spline in arc length and the
    minimum is refined at 0.05 px spacing around the nearest station, so the
    gap does not step with the station spacing.

    Parameters
    ----------
    blade : Blade
    theta : float
        Blade angle, rad.
    s, x, y : ndarray, shape (m,)
        Filament stations: arc length and position, px.
    radius_px : float
        Filament radius, px (subtracted: contact is surface touching).

    Returns
    -------
    gap_px : float
        ``min(signed distance) - radius_px`` (NaN without stations).
    x_px, y_px : float
        Blade outline point nearest the filament.
    """
    if len(x) == 0 or not math.isfinite(theta):
        return math.nan, math.nan, math.nan
    d, bx, by = blade.signed_distance(theta, x, y)
    k = int(np.argmin(d))
    if len(x) >= 4:
        lo, hi = max(k - 3, 0), min(k + 4, len(x))
        cs = CubicSpline(s, np.column_stack([x, y]))
        fine = np.arange(s[max(k - 1, 0)], s[min(k + 1, len(s) - 1)] + 1e-9, 0.05)
        if lo < hi and fine.size:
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


def contact_events(vane: int, t_s: np.ndarray, gap_px: np.ndarray, gap_err_px: np.ndarray,
                   *, n_fit: int = 4) -> list[ContactEvent]:
    """Sub-frame contact start/end times from zero crossings of a fitted gap.

    For every change of ``gap <= 0`` between consecutive measured frames, a
    polynomial (degree 2 when interpolating with four or more points or
    extrapolating with six or more, else 1) is fitted by weighted least
    squares and solved for zero. When the gap on the contact side keeps
    falling (by more than 3 standard errors over the frames used: the blade
    overlaps the filament in the image) the fit takes
    ``max(2, n_fit // 2)`` frames on each side and interpolates; otherwise
    (a filament riding on the vane, gap pinned near zero) it uses up to
    `n_fit` frames on the free side (``gap > 0``) and extrapolates. The
    standard error is
    ``sd(g(t*)) / |g'(t*)|`` from the fit covariance (scaled by the residual
    scatter when that exceeds the stated errors).

    Parameters
    ----------
    vane : int
    t_s, gap_px, gap_err_px : ndarray, shape (n,)
        Frame times, gaps and gap standard errors (NaN = not measured).
    n_fit : int
        Frames used on the free side (>= 2).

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
    contact = g <= 0
    events = []
    for k in np.flatnonzero(contact[1:] != contact[:-1]):
        start = bool(contact[k + 1])
        kind = "contact_start" if start else "contact_end"
        # free-side frames, contiguous, nearest first
        if start:
            idx = np.arange(k, max(k - n_fit, -1), -1)
        else:
            idx = np.arange(k + 1, min(k + 1 + n_fit, t.size))
        stop = np.flatnonzero(contact[idx])
        free = idx[:stop[0]] if stop.size else idx
        # contact side: usable when the gap keeps falling (the blade overlaps
        # the filament) rather than sitting at zero on a vane that pushes
        side = max(2, n_fit // 2)
        cidx = np.arange(k + 1, min(k + 1 + side, t.size)) if start else \
            np.arange(k, max(k - side, -1), -1)
        stop = np.flatnonzero(~contact[cidx])
        cidx = cidx[:stop[0]] if stop.size else cidx
        two_sided = bool(cidx.size >= 2 and g[cidx[-1]] - g[cidx[0]] < -3.0 * math.hypot(
            ge[cidx[0]], ge[cidx[-1]]))
        if two_sided:
            free = np.concatenate([free[:side], cidx])
        lo, hi = t[k], t[k + 1]
        dt = hi - lo
        t_mid, t_half = 0.5 * (lo + hi), 0.5 * dt
        if free.size < 2:
            events.append(ContactEvent(vane, kind, t_mid, t_half))
            continue
        deg = 2 if free.size >= (4 if two_sided else 6) else 1  # extrapolate with lines
        tau = (t[free] - t_mid) / dt
        w = 1.0 / ge[free]
        A = np.vander(tau, deg + 1, increasing=True)
        coef, *_ = np.linalg.lstsq(A * w[:, None], g[free] * w, rcond=None)
        cov = np.linalg.pinv((A * w[:, None]).T @ (A * w[:, None]))
        dof = free.size - deg - 1
        if dof > 0:
            chi2 = float(np.sum(((A @ coef - g[free]) * w) ** 2)) / dof
            cov = cov * max(chi2, 1.0)
        roots = np.roots(coef[::-1]) if deg > 0 else np.array([])
        roots = roots[np.isreal(roots)].real
        roots = roots[np.abs(roots) <= 1.5]  # within +-1 frame of the bracket
        if roots.size == 0:
            events.append(ContactEvent(vane, kind, t_mid, t_half))
            continue
        r = float(roots[np.argmin(np.abs(roots))])
        jac = r ** np.arange(deg + 1)
        slope = float(sum(i * coef[i] * r ** (i - 1) for i in range(1, deg + 1)))
        sd_g = math.sqrt(max(float(jac @ cov @ jac), 0.0))
        t_err = sd_g / abs(slope) * dt if slope != 0 else t_half
        events.append(ContactEvent(vane, kind, t_mid + r * dt, t_err))
    return events
